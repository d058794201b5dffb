// Bonds through `culm run` decks: the [bonds] section creates bonds, result.h5 holds
// /bonds/pairs, /bonds/type and per-frame bond_intact, the --json summary counts broken
// bonds by mode, and bad bond parameters are refused (exit 2, the key named, no output).
#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <regex>
#include <string>
#include <vector>

#include "core/output.hpp"

namespace fs = std::filesystem;
using culm::output::ResultFile;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// A fresh scratch directory per test case, removed at the end.
struct Scratch {
  fs::path path;
  explicit Scratch(const std::string& name)
      : path(fs::temp_directory_path() / ("culm_test_bond_decks_" + std::to_string(::getpid())) / name) {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~Scratch() {
    std::error_code ec;
    fs::remove_all(path, ec);
    fs::remove(path.parent_path(), ec);  // only when empty
  }
};

struct Ran {
  int rc;
  std::string out, err;
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

/// culm with the given arguments; stdout and stderr captured through files in dir.
Ran run_culm(const std::string& args, const fs::path& dir) {
  const fs::path o = dir / "stdout.txt", e = dir / "stderr.txt";
  const std::string cmd = std::string("'") + CULM_BINARY + "' " + args + " >'" + o.string() + "' 2>'" + e.string() + "'";
  const int st = std::system(cmd.c_str());
  Ran r{(st != -1 && WIFEXITED(st)) ? WEXITSTATUS(st) : -1, slurp(o), slurp(e)};
  fs::remove(o);
  fs::remove(e);
  return r;
}

/// A number from the one-line JSON summary (last line of stdout).
double json_number(const std::string& out, const std::string& key) {
  const std::regex re("\"" + key + "\":(-?[0-9.eE+-]+)");
  std::smatch m;
  // the JSON summary is the last line that starts with '{' (it holds nested objects)
  const auto nl = out.rfind("\n{");
  const std::string line = nl == std::string::npos ? out : out.substr(nl + 1);
  if (!std::regex_search(line, m, re)) return std::nan("");
  return std::stod(m[1]);
}

/// A small scene: stalk elements, bonds between (a) a fixed element and one pulled away,
/// (b) a fixed element and one moving sideways. The bond section is `bonds` (text).
std::string two_pair_deck(const std::string& bonds) {
  return R"(
[simulation]
duration = 0.003
gravity = [0.0, 0.0, 0.0]

[materials.internode]
youngs_modulus = 4.0e9
poisson = 0.30
density = 527.87

[contacts.internode-internode]
restitution = 0.4
static_friction = 0.4

[templates.element]
material = "internode"
radius = 0.00077
length = 0.010

)" + bonds + R"(

# pair A (z = 0): the second element is pulled away along the common axis at 1 m/s
[[particles]]
template = "element"
position = [0.0, 0.0, 0.0]
axis = [1.0, 0.0, 0.0]
fixed = true

[[particles]]
template = "element"
position = [0.01005, 0.0, 0.0]
axis = [1.0, 0.0, 0.0]
velocity = [1.0, 0.0, 0.0]
fixed = true

# pair B (z = 0.05): side by side, the second element slides along its axis at 1 m/s
[[particles]]
template = "element"
position = [0.0, 0.0, 0.05]
axis = [1.0, 0.0, 0.0]
fixed = true

[[particles]]
template = "element"
position = [0.0, 0.0016, 0.05]
axis = [1.0, 0.0, 0.0]
velocity = [1.0, 0.0, 0.0]
fixed = true

[output]
interval = 0.0005
)";
}

const char* kGoodBonds = R"([bonds]
contact_radius_factor = 1.1

[bonds.internode-internode]
normal_stiffness = 1.65e11
shear_stiffness = 6.0e10
normal_strength = 1.5e8
shear_strength = 6.0e7
disk_scale = 1.4175
)";

void write(const fs::path& p, const std::string& text) {
  std::ofstream(p) << text;
}

}  // namespace

TEST_CASE("culm run with [bonds]: /bonds/pairs, /bonds/type, bond_intact per frame, broken bonds by mode",
          "[bonds][decks]") {
  Scratch dir("broken");
  const fs::path deck = dir.path / "pairs.toml", out = dir.path / "out";
  write(deck, two_pair_deck(kGoodBonds));
  const Ran r = run_culm("run '" + deck.string() + "' --out '" + out.string() + "' --json --quiet --threads 1", dir.path);
  INFO(r.err);
  REQUIRE(r.rc == 0);
  // two bonds (A: tip to tip, B: side by side); pulled apart at 1 m/s for 2 ms (1 mm), far
  // beyond sigma_max / S_n = 0.9 mm and tau_max / S_t = 1 mm: A fails in tension, B in shear
  CHECK(json_number(r.out, "bonds") == 2);
  CHECK(json_number(r.out, "bonds_broken_tension") == 1);
  CHECK(json_number(r.out, "bonds_broken_shear") == 1);
  CHECK(json_number(r.out, "bonds_broken") == 2);

  ResultFile f(out / "result.h5");
  const auto pairs = f.read_int("/bonds/pairs");
  REQUIRE(pairs.dims == std::vector<std::size_t>{2, 2});
  CHECK(pairs.data == std::vector<std::int64_t>{0, 1, 2, 3});
  const auto type = f.read_int("/bonds/type");
  REQUIRE(type.dims == std::vector<std::size_t>{2});
  CHECK(type.data == std::vector<std::int64_t>{0, 0});  // internode-internode
  const auto frames = f.frame_names();
  REQUIRE(frames.size() >= 4);
  const auto first = f.read_int("/frames/" + frames.front() + "/bond_intact");
  const auto last = f.read_int("/frames/" + frames.back() + "/bond_intact");
  CHECK(first.dims == std::vector<std::size_t>{2});
  CHECK(first.data == std::vector<std::int64_t>{1, 1});
  CHECK(last.data == std::vector<std::int64_t>{0, 0});
  // the series count the broken bonds over time, ending at one of each
  const auto ten = f.read_double("/series/bonds_broken_tension/value");
  const auto sh = f.read_double("/series/bonds_broken_shear/value");
  REQUIRE(!ten.data.empty());
  CHECK(ten.data.front() == 0);
  CHECK(ten.data.back() == 1);
  CHECK(sh.data.back() == 1);
}

TEST_CASE("examples/chain.toml: the bonded cantilever settles at the discrete-beam tip deflection, within 1 %", "[bonds][decks]") {
  Scratch dir("chain");
  const fs::path out = dir.path / "out";
  const Ran r = run_culm(std::string("run '") + CULM_SOURCE_DIR + "/examples/chain.toml' --out '" + out.string() +
                         "' --json --quiet --threads 1",
                     dir.path);
  INFO(r.err);
  REQUIRE(r.rc == 0);
  CHECK(json_number(r.out, "elements") == 5);
  CHECK(json_number(r.out, "bonds") == 4);
  CHECK(json_number(r.out, "bonds_broken_tension") == 0);
  CHECK(json_number(r.out, "bonds_broken_shear") == 0);
  ResultFile f(out / "result.h5");
  const auto pairs = f.read_int("/bonds/pairs");
  CHECK(pairs.data == std::vector<std::int64_t>{0, 1, 1, 2, 2, 3, 3, 4});
  const auto frames = f.frame_names();
  REQUIRE(frames.size() > 2);
  for (const auto& fr : frames) CHECK(f.read_int("/frames/" + fr + "/bond_intact").data == std::vector<std::int64_t>(4, 1));
  // tip deflection (formula in the deck's header): own weight m g at the element centres,
  // bond moments P (x_n - c_j) on S_n I, shear on S_t A
  const double r0 = 0.77e-3, len = 0.010, rho = 527.87, g = 9.81, Lb = 0.01005;
  const double h = len - 2 * r0;
  const double m = rho * (kPi * r0 * r0 * h + 4.0 / 3.0 * kPi * r0 * r0 * r0);
  const double RB = 1.4175 * r0, A = kPi * RB * RB, I = kPi * std::pow(RB, 4) / 4;
  const int N = 4;
  double sum = 0;
  for (int n = 1; n <= N; ++n) sum += n * n * (n - 0.5) / 2;
  const double delta = m * g * Lb * Lb / (1.65e11 * I) * sum + m * g * N * (N + 1) / 2.0 / (6.0e10 * A);
  const auto pos = f.read_double("/frames/" + frames.back() + "/position");
  const double z_tip = pos.data[3 * 4 + 2];
  std::printf("[bond decks] chain.toml: tip z = %.5g m, discrete beam -%.5g m (%+.2f %%)\n", z_tip, delta,
              100 * (-z_tip - delta) / delta);
  CHECK(std::fabs(-z_tip - delta) < 0.01 * delta);
}

TEST_CASE("bad bond parameters: exit 2, the key named, no output", "[bonds][decks]") {
  Scratch dir("bad");
  struct Bad {
    std::string from, to, key;
  };
  const std::vector<Bad> bad = {
      {"normal_stiffness = 1.65e11", "normal_stiffness = -1.65e11", "bonds.internode-internode.normal_stiffness"},
      {"shear_stiffness = 6.0e10", "shear_stiffness = -6.0e10", "bonds.internode-internode.shear_stiffness"},
      {"normal_strength = 1.5e8", "normal_strength = -1.5e8", "bonds.internode-internode.normal_strength"},
      {"shear_strength = 6.0e7", "shear_strength = 0.0", "bonds.internode-internode.shear_strength"},
      {"disk_scale = 1.4175", "disk_scale = 0.0", "bonds.internode-internode.disk_scale"},
      {"disk_scale = 1.4175", "disk_scale = -1.0", "bonds.internode-internode.disk_scale"},
      {"[bonds.internode-internode]", "[bonds.internode-wood]", "bonds.internode-wood"},
      {"[bonds.internode-internode]", "[bonds.internode]", "bonds.internode"},
      {"contact_radius_factor = 1.1", "contact_radius_factor = 0.9", "bonds.contact_radius_factor"},
      {"contact_radius_factor = 1.1", "contact_radius_factor = 1.1\ndamping = -0.5", "bonds.damping"},
      {"disk_scale = 1.4175", "disk_scale = 1.4175\nstrength = 3", "bonds.internode-internode.strength"},
  };
  for (const Bad& b : bad) {
    std::string bonds = kGoodBonds;
    const auto at = bonds.find(b.from);
    REQUIRE(at != std::string::npos);
    bonds.replace(at, b.from.size(), b.to);
    const fs::path deck = dir.path / "bad.toml", out = dir.path / "out";
    write(deck, two_pair_deck(bonds));
    const Ran r = run_culm("run '" + deck.string() + "' --out '" + out.string() + "' --json --quiet", dir.path);
    INFO(b.to << "\n" << r.err);
    CHECK(r.rc == 2);
    CHECK(r.err.find("'" + b.key + "'") != std::string::npos);
    CHECK(!fs::exists(out));
  }
}
