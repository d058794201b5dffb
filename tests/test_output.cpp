// Result writer: HDF5 layout, commit/abort file handling, XDMF index, and what ParaView sees.
#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "core/output.hpp"

namespace fs = std::filesystem;
using culm::output::Frame;
using culm::output::ResultFile;
using culm::output::ResultWriter;
using culm::output::RunInfo;
using culm::output::StaticData;

namespace {

/// A fresh scratch directory per test case, removed (with its parent when empty) at the end.
struct ScratchDir {
  fs::path path;
  explicit ScratchDir(const std::string& name)
      : path(fs::temp_directory_path() / ("culm_test_output_" + std::to_string(::getpid())) /
             name) {
    fs::remove_all(path);
  }
  ~ScratchDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
    fs::remove(path.parent_path(), ec);  // only succeeds when empty
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

bool on_path(const std::string& program) {
  return std::system(("command -v " + program + " >/dev/null 2>&1").c_str()) == 0;
}

/// Exit code of a shell command (-1 when it did not exit normally).
int run_shell(const std::string& cmd) {
  const int status = std::system(cmd.c_str());
  if (status == -1 || !WIFEXITED(status)) return -1;
  return WEXITSTATUS(status);
}

/// Rotates v by unit quaternion q = (w,x,y,z) as q v q*, independently of the writer's
/// rotation-matrix formula.
std::array<double, 3> rotate(const double* q, std::array<double, 3> v) {
  auto mul = [](const std::array<double, 4>& a, const std::array<double, 4>& b) {
    return std::array<double, 4>{a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                                 a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                                 a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                                 a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]};
  };
  const std::array<double, 4> qq{q[0], q[1], q[2], q[3]}, qc{q[0], -q[1], -q[2], -q[3]};
  const auto r = mul(mul(qq, {0, v[0], v[1], v[2]}), qc);
  return {r[1], r[2], r[3]};
}

/// A small deterministic system: N particles in a row, bonds between neighbours.
struct Sample {
  static constexpr int kFrames = 3;
  std::size_t n, b;
  RunInfo info;
  StaticData data;
  // per frame
  std::vector<std::vector<double>> pos, quat, vel, omega, stress, force;
  std::vector<std::vector<std::uint8_t>> intact;

  Sample(std::size_t n_, std::size_t b_) : n(n_), b(b_) {
    info.culm_version = "0.1.0";
    info.backend = "serial";
    info.threads = 2;
    info.seed = 18446744073709551557ULL;  // needs all 64 bits
    info.deck = "[run]\nname = \"bend \\\"A\\\"\"\nrho = 1200.0 # kg/m³\n\n[solver]\ndt = 1e-7\n";
    for (std::size_t i = 0; i < n; ++i) {
      data.id.push_back(1000 + 7 * static_cast<std::int64_t>(i));
      data.type.push_back(static_cast<int>(i % 2));
      data.world.push_back(i < 3 ? 0 : 1);
      data.radius.push_back(0.001 * static_cast<double>(i + 1));
      data.length.push_back(i == n - 1 ? 0.0 : 0.01 + 0.001 * static_cast<double>(i));
    }
    for (std::size_t k = 0; k < b; ++k) {
      data.bond_pairs.push_back(static_cast<std::int64_t>(k));
      data.bond_pairs.push_back(static_cast<std::int64_t>(k + 1));
      data.bond_type.push_back(static_cast<int>(k % 2) + 3);
    }
    data.type_names = {"internode", "node"};
    for (int f = 0; f < kFrames; ++f) {
      std::vector<double> p, q, v, w, s, fo;
      for (std::size_t i = 0; i < n; ++i) {
        const double t = 0.3 * f + 0.7 * static_cast<double>(i);
        p.insert(p.end(), {0.02 * static_cast<double>(i), 0.001 * f, 0.01 * std::sin(t)});
        // unit quaternion about a tilted axis
        const double ang = 0.4 + t, ax = 1 / std::sqrt(3.0);
        q.insert(q.end(), {std::cos(ang / 2), ax * std::sin(ang / 2), ax * std::sin(ang / 2),
                           ax * std::sin(ang / 2)});
        v.insert(v.end(), {1.0 * f, 2.0 * static_cast<double>(i), -3.0});
        w.insert(w.end(), {0.5, -0.5 * f, 0.25 * static_cast<double>(i)});
        s.push_back(10.0 * f + static_cast<double>(i));
        fo.insert(fo.end(), {0.1 * static_cast<double>(i), 0.2 * f, 0.3});
      }
      std::vector<std::uint8_t> in(b, 1);
      if (f == kFrames - 1 && b > 0) in[b - 1] = 0;  // a bond breaks in the last frame
      pos.push_back(p);
      quat.push_back(q);
      vel.push_back(v);
      omega.push_back(w);
      stress.push_back(s);
      force.push_back(fo);
      intact.push_back(in);
    }
  }

  Frame frame(int f) const {
    Frame fr;
    fr.step = 1000 * f + 1;
    fr.time = 1e-4 * f + 0.5e-4;
    fr.position = pos[f].data();
    fr.quaternion = quat[f].data();
    fr.velocity = vel[f].data();
    fr.angular_velocity = omega[f].data();
    fr.bond_intact = b > 0 ? intact[f].data() : nullptr;
    fr.extra.push_back({"stress", stress[f]});
    fr.extra.push_back({"contact_force", force[f]});
    fr.extra.push_back({"damage <0-1>", std::vector<double>(n, 0.25 * f)});  // needs escaping
    return fr;
  }

  void write_all(ResultWriter& w) const {
    for (int f = 0; f < kFrames; ++f) w.write_frame(frame(f));
  }
};

using Dims = std::vector<std::size_t>;

/// Runs tests/pv_check.py on a committed result; the data checks must pass, and with
/// render the glyph picture must come out.
void check_with_paraview(const fs::path& dir, std::size_t n, std::size_t b, int frames,
                         bool render) {
  if (!on_path("pvpython"))
    FAIL("pvpython not found on PATH: install Debian's paraview package "
         "(apt-get install paraview), which CI installs, to check the XDMF output");
  const std::string script = std::string(CULM_SOURCE_DIR) + "/tests/pv_check.py";
  const std::string args = " \"" + script + "\" \"" + (dir / "result.xdmf").string() + "\" " +
                           std::to_string(n) + " " + std::to_string(b) + " " +
                           std::to_string(frames);
  const std::string cmd = "pvpython --force-offscreen-rendering" + args;
  const fs::path log = dir / "pv_check.log";
  const int rc = run_shell(cmd + " > \"" + log.string() + "\" 2>&1");
  INFO(cmd << "\n" << slurp(log));
  REQUIRE(rc == 0);

  // Rendering needs an X display with Debian's ParaView: check it where xvfb-run exists.
  if (!render) return;
  if (frames > 0 && on_path("xvfb-run")) {
    const fs::path png = dir / "glyphs.png";
    const std::string render_cmd =
        "xvfb-run -a pvpython --force-offscreen-rendering" + args + " \"" + png.string() + "\"";
    const fs::path render_log = dir / "pv_render.log";
    // Xvfb now and then refuses ParaView's connection ("bad X server connection"): retry.
    int render_rc = -1;
    for (int attempt = 0; attempt < 6 && render_rc != 0; ++attempt)
      render_rc = run_shell(render_cmd + " > \"" + render_log.string() + "\" 2>&1");
    INFO(render_cmd << "\n" << slurp(render_log));
    REQUIRE(render_rc == 0);
    REQUIRE(fs::is_regular_file(png));
    REQUIRE(fs::file_size(png) > 1000);
  } else if (frames > 0) {
    WARN("xvfb-run not found: skipped the ParaView glyph rendering check");
  }
}

}  // namespace

TEST_CASE("ResultWriter writes the documented HDF5 layout", "[output]") {
  const ScratchDir scratch("layout");
  const fs::path& dir = scratch.path;
  const Sample s(5, 3);
  {
    ResultWriter w(dir / "nested", s.info, s.data);  // creates missing directories
    REQUIRE(w.dir() == dir / "nested");
    s.write_all(w);
    REQUIRE(w.frame_count() == 3);
    w.write_series("plunger_travel", {0.0, 1e-4, 2e-4}, {0.0, 1e-3, 2.5e-3});
    w.write_series("support_force", {0.0, 1e-4}, {3.0, 4.0});
    w.write_curve({0.0, 0.001, 0.002, 0.0035}, {0.0, 12.5, 20.25, 18.0});
    w.set_attribute("F_max_N", 20.25);
    w.set_attribute("F_max_N", 20.5);  // replaces

    // Before commit only the .part files exist.
    CHECK(fs::exists(dir / "nested/result.h5.part"));
    CHECK_FALSE(fs::exists(dir / "nested/result.h5"));
    CHECK_FALSE(fs::exists(dir / "nested/result.xdmf"));
    CHECK_FALSE(fs::exists(dir / "nested/curve.csv"));
    w.commit();
    w.commit();  // idempotent
    CHECK_THROWS_AS(w.write_frame(s.frame(0)), std::logic_error);
  }
  const fs::path out = dir / "nested";
  REQUIRE(fs::exists(out / "result.h5"));
  REQUIRE(fs::exists(out / "result.xdmf"));
  REQUIRE(fs::exists(out / "curve.csv"));
  CHECK_FALSE(fs::exists(out / "result.h5.part"));
  CHECK_FALSE(fs::exists(out / "result.xdmf.part"));
  CHECK_FALSE(fs::exists(out / "curve.csv.part"));

  ResultFile r(out / "result.h5");
  SECTION("root attributes") {
    CHECK(r.string_attribute("culm_version") == "0.1.0");
    CHECK(r.string_attribute("backend") == "serial");
    CHECK(r.int_attribute("threads") == 2);
    CHECK(r.uint_attribute("seed") == s.info.seed);
    CHECK(r.string_attribute("deck") == s.info.deck);
    CHECK(r.double_attribute("F_max_N") == 20.5);
    CHECK_FALSE(r.has_attribute("no_such"));
    CHECK_THROWS(r.string_attribute("no_such"));
  }
  SECTION("static particle and bond data") {
    const auto id = r.read_int("/particles/id");
    CHECK(id.dims == Dims{5});
    CHECK(id.data == s.data.id);
    const auto type = r.read_int("/particles/type");
    CHECK(type.data == std::vector<std::int64_t>(s.data.type.begin(), s.data.type.end()));
    const auto world = r.read_int("/particles/world");
    CHECK(world.data == std::vector<std::int64_t>(s.data.world.begin(), s.data.world.end()));
    CHECK(r.read_double("/particles/radius").data == s.data.radius);
    CHECK(r.read_double("/particles/length").data == s.data.length);
    CHECK(r.string_array_attribute("type_names", "/particles") == s.data.type_names);
    const auto pairs = r.read_int("/bonds/pairs");
    CHECK(pairs.dims == Dims{3, 2});
    CHECK(pairs.data == s.data.bond_pairs);
    const auto btype = r.read_int("/bonds/type");
    CHECK(btype.dims == Dims{3});
    CHECK(btype.data ==
          std::vector<std::int64_t>(s.data.bond_type.begin(), s.data.bond_type.end()));
  }
  SECTION("frames") {
    const std::vector<std::string> names{"000000", "000001", "000002"};
    REQUIRE(r.frame_names() == names);
    for (int f = 0; f < 3; ++f) {
      const std::string g = "/frames/" + names[f];
      INFO(g);
      CHECK(r.double_attribute("time", g) == s.frame(f).time);
      CHECK(r.int_attribute("step", g) == s.frame(f).step);
      const auto pos = r.read_double(g + "/position");
      CHECK(pos.dims == Dims{5, 3});
      CHECK(pos.data == s.pos[f]);
      const auto q = r.read_double(g + "/quaternion");
      CHECK(q.dims == Dims{5, 4});
      CHECK(q.data == s.quat[f]);
      CHECK(r.read_double(g + "/velocity").data == s.vel[f]);
      CHECK(r.read_double(g + "/velocity").dims == Dims{5, 3});
      CHECK(r.read_double(g + "/angular_velocity").data == s.omega[f]);
      CHECK(r.read_double(g + "/angular_velocity").dims == Dims{5, 3});
      const auto axis = r.read_double(g + "/axis");
      REQUIRE(axis.dims == Dims{5, 3});
      for (std::size_t i = 0; i < 5; ++i) {
        const auto e = rotate(s.quat[f].data() + 4 * i, {0, 0, 1});
        for (int d = 0; d < 3; ++d) CHECK(axis.data[3 * i + d] == Approx(e[d]).margin(1e-14));
      }
      const auto intact = r.read_int(g + "/bond_intact");
      CHECK(intact.dims == Dims{3});
      CHECK(intact.data == std::vector<std::int64_t>(s.intact[f].begin(), s.intact[f].end()));
      const auto stress = r.read_double(g + "/stress");
      CHECK(stress.dims == Dims{5});
      CHECK(stress.data == s.stress[f]);
      const auto force = r.read_double(g + "/contact_force");
      CHECK(force.dims == Dims{5, 3});
      CHECK(force.data == s.force[f]);
    }
    CHECK(r.list("/frames/000000") ==
          std::vector<std::string>{"angular_velocity", "axis", "bond_intact", "contact_force",
                                   "damage <0-1>", "position", "quaternion", "stress",
                                   "velocity"});
    CHECK(r.read_double("/frames/000002/damage <0-1>").data == std::vector<double>(5, 0.5));
  }
  SECTION("series and curve") {
    CHECK(r.list("/series") == std::vector<std::string>{"plunger_travel", "support_force"});
    CHECK(r.read_double("/series/plunger_travel/time").data ==
          std::vector<double>{0.0, 1e-4, 2e-4});
    CHECK(r.read_double("/series/plunger_travel/value").data ==
          std::vector<double>{0.0, 1e-3, 2.5e-3});
    CHECK(r.read_double("/series/support_force/value").data == std::vector<double>{3.0, 4.0});
    CHECK(r.read_double("/curve/deflection").data ==
          std::vector<double>{0.0, 0.001, 0.002, 0.0035});
    CHECK(r.read_double("/curve/force").data == std::vector<double>{0.0, 12.5, 20.25, 18.0});
    CHECK_FALSE(r.exists("/curve/nothing"));
    CHECK_FALSE(r.exists("/nothing/at/all"));
    CHECK_THROWS(r.read_double("/nothing/at/all"));

    std::istringstream csv(slurp(out / "curve.csv"));
    std::string line;
    std::vector<std::string> lines;
    while (std::getline(csv, line)) lines.push_back(line);
    REQUIRE(lines.size() == 5);
    CHECK(lines[0] == "deflection_mm,force_N");
    CHECK(lines[2] == "1,12.5");
    double mm = 0, fN = 0;
    char comma = 0;
    std::istringstream(lines[4]) >> mm >> comma >> fN;
    CHECK(mm == Approx(3.5));
    CHECK(fN == 18.0);
  }
  SECTION("XDMF index references result.h5 relatively") {
    const std::string x = slurp(out / "result.xdmf");
    CHECK(x.find("<Xdmf Version=\"3.0\"") != std::string::npos);
    CHECK(x.find("CollectionType=\"Temporal\"") != std::string::npos);
    CHECK(x.find(out.string()) == std::string::npos);
    CHECK(x.find(".part") == std::string::npos);
    const std::regex item(">([^<>]*):(/[^<>]*)</DataItem>");
    int items = 0;
    for (auto it = std::sregex_iterator(x.begin(), x.end(), item); it != std::sregex_iterator();
         ++it, ++items) {
      INFO((*it)[0].str());
      CHECK((*it)[1].str() == "result.h5");
      const std::string path = std::regex_replace(
          std::regex_replace((*it)[2].str(), std::regex("&lt;"), "<"), std::regex("&gt;"), ">");
      CHECK(r.exists(path));  // every referenced dataset exists
    }
    CHECK(items > 0);
    CHECK(x.find("result.h5:/frames/000002/position") != std::string::npos);
    CHECK(x.find("result.h5:/frames/000002/contact_force") != std::string::npos);
    CHECK(x.find("TopologyType=\"Polyline\"") != std::string::npos);
    CHECK(x.find("Name=\"damage &lt;0-1&gt;\"") != std::string::npos);
    std::size_t times = 0;
    for (auto p = x.find("<Time "); p != std::string::npos; p = x.find("<Time ", p + 1)) ++times;
    CHECK(times == 6);  // 3 frames x (particles, bonds)
  }
  SECTION("ParaView reads it") { check_with_paraview(out, 5, 3, 3, true); }
}

TEST_CASE("ResultWriter handles a run without bonds", "[output]") {
  const ScratchDir scratch("nobonds");
  const fs::path& dir = scratch.path;
  const Sample s(4, 0);
  {
    ResultWriter w(dir, s.info, s.data);
    s.write_all(w);
    w.commit();
  }
  ResultFile r(dir / "result.h5");
  CHECK(r.read_int("/bonds/pairs").dims == Dims{0, 2});
  CHECK(r.read_int("/bonds/type").dims == Dims{0});
  CHECK(r.read_int("/frames/000001/bond_intact").dims == Dims{0});
  CHECK(r.read_double("/frames/000001/position").data == s.pos[1]);
  CHECK_FALSE(r.exists("/curve"));
  CHECK_FALSE(fs::exists(dir / "curve.csv"));
  const std::string x = slurp(dir / "result.xdmf");
  CHECK(x.find("bonds") == std::string::npos);
  check_with_paraview(dir, 4, 0, 3, false);
}

TEST_CASE("ResultWriter without commit leaves no result behind", "[output]") {
  const ScratchDir scratch("abort");
  const fs::path& dir = scratch.path;
  const Sample s(5, 3);
  fs::create_directories(dir);
  // Stale results of an earlier run in the same directory must not survive a new run.
  for (const char* stale : {"result.h5", "result.xdmf", "curve.csv"})
    std::ofstream(dir / stale) << "old";
  {
    ResultWriter w(dir, s.info, s.data);
    CHECK(fs::exists(dir / "result.h5.part"));
    CHECK_FALSE(fs::exists(dir / "result.h5"));
    s.write_all(w);
    w.write_curve({0.0, 1e-3}, {0.0, 1.0});
    CHECK(fs::exists(dir / "curve.csv.part"));
    CHECK_FALSE(fs::exists(dir / "curve.csv"));
  }
  for (const char* name : {"result.h5", "result.h5.part", "result.xdmf", "result.xdmf.part",
                           "curve.csv", "curve.csv.part"}) {
    INFO(name);
    CHECK_FALSE(fs::exists(dir / name));
  }
  CHECK(fs::is_empty(dir));
}

TEST_CASE("ResultWriter cleans up when a run throws", "[output]") {
  const ScratchDir scratch("throw");
  const fs::path& dir = scratch.path;
  const Sample s(5, 3);
  try {
    ResultWriter w(dir, s.info, s.data);
    w.write_frame(s.frame(0));
    throw std::runtime_error("solver diverged");
  } catch (const std::runtime_error&) {
  }
  CHECK(fs::is_empty(dir));
}

TEST_CASE("ResultWriter rejects inconsistent input", "[output]") {
  const ScratchDir scratch("invalid");
  const fs::path& dir = scratch.path;
  const Sample s(5, 3);
  SECTION("static data") {
    StaticData bad = s.data;
    bad.radius.pop_back();
    CHECK_THROWS_AS(ResultWriter(dir, s.info, bad), std::invalid_argument);
    bad = s.data;
    bad.bond_pairs.back() = 5;  // out of range
    CHECK_THROWS_AS(ResultWriter(dir, s.info, bad), std::invalid_argument);
    bad = s.data;
    bad.bond_type.pop_back();
    CHECK_THROWS_AS(ResultWriter(dir, s.info, bad), std::invalid_argument);
  }
  SECTION("frames, series, curve, attributes") {
    ResultWriter w(dir, s.info, s.data);
    Frame fr = s.frame(0);
    fr.extra.push_back({"wrong_size", std::vector<double>(7, 0.0)});
    CHECK_THROWS_AS(w.write_frame(fr), std::invalid_argument);
    fr = s.frame(0);
    fr.extra.push_back({"axis", std::vector<double>(5, 0.0)});  // clashes with a field
    CHECK_THROWS_AS(w.write_frame(fr), std::invalid_argument);
    fr = s.frame(0);
    fr.extra.push_back({"bad/name", std::vector<double>(5, 0.0)});
    CHECK_THROWS_AS(w.write_frame(fr), std::invalid_argument);
    fr = s.frame(0);
    fr.bond_intact = nullptr;
    CHECK_THROWS_AS(w.write_frame(fr), std::invalid_argument);
    CHECK(w.frame_count() == 0);
    CHECK_THROWS_AS(w.write_series("x", {0.0, 1.0}, {0.0}), std::invalid_argument);
    CHECK_THROWS_AS(w.write_series("a/b", {0.0}, {0.0}), std::invalid_argument);
    w.write_series("x", {0.0}, {0.0});
    CHECK_THROWS_AS(w.write_series("x", {0.0}, {0.0}), std::invalid_argument);
    CHECK_THROWS_AS(w.write_curve({0.0}, {}), std::invalid_argument);
    w.write_curve({0.0}, {1.0});
    CHECK_THROWS_AS(w.write_curve({0.0}, {1.0}), std::logic_error);
    CHECK_THROWS_AS(w.set_attribute("deck", 1.0), std::invalid_argument);
  }
}
