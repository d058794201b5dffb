// `culm bend` of both example decks end to end through the command line, at a coarse
// setting (0.2 m/s, 2 ms settling, 3 mm stroke): the --json summary, its consistency with
// curve.csv and with the step count the rig implies, and the files in --out.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "test_helpers.hpp"

namespace {
using culm::test::json_number;
using culm::test::last_line;
using culm::test::quote;
using culm::test::run_culm;
using culm::test::ScratchDir;

struct Curve {
  std::vector<double> w_mm, f_N;
  std::string header;
};
Curve read_curve(const culm::test::fs::path& p) {
  Curve c;
  std::ifstream in(p);
  std::getline(in, c.header);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream s(line);
    double w, f;
    char comma;
    if (s >> w >> comma >> f) { c.w_mm.push_back(w); c.f_N.push_back(f); }
  }
  return c;
}

}  // namespace

TEST_CASE("culm bend of examples/internode.toml and examples/node.toml through the CLI (coarse: 0.2 m/s, "
          "3 mm stroke): JSON summary, curve.csv, result.h5/.xdmf - F_max_N = max of the 0.1 mm moving average "
          "of curve.csv (1e-6), steps = settle + (gap + stroke)/v over dt (2 %)",
          "[bend][cli]") {
  const double speed = 0.2, settle = 0.002, stroke = 0.003, gap = 1e-4;
  for (const std::string ex : {"internode", "node"}) {
    ScratchDir dir("bend_cli_" + ex);
    const auto out = dir.path / "out";
    const std::string deck = std::string(CULM_SOURCE_DIR) + "/examples/" + ex + ".toml";
    const auto r = run_culm("bend " + quote(deck) + " --set bending.speed=0.2 --set bending.settle_time=0.002" +
                            " --set bending.stroke=0.003 --out " + quote(out.string()) + " --json --quiet");
    INFO(ex << ": " << r.output);
    REQUIRE(r.exit_code == 0);
    const std::string j = last_line(r.output);
    REQUIRE(j.front() == '{');
    for (const char* key : {"F_max_N", "deflection_at_max_mm", "elements", "bonds", "bonds_broken", "steps", "wall_s",
                            "element_steps_per_s"})
      CHECK(std::isfinite(json_number(j, key)));
    const bool node = ex == "node";
    CHECK(json_number(j, "elements") == (node ? 133 : 132));
    CHECK(json_number(j, "bonds") == (node ? 264 : 252));
    CHECK(json_number(j, "bonds_broken") == 0);
    CHECK(j.find("\"sample\":\"" + ex + "\"") != std::string::npos);
    // the summary's throughput is elements x steps / wall time
    const double steps = json_number(j, "steps"), wall = json_number(j, "wall_s"), dt = json_number(j, "dt");
    CHECK(wall > 0);
    CHECK(json_number(j, "element_steps_per_s") == Approx(json_number(j, "elements") * steps / wall).epsilon(1e-6));
    // settling, the gap and the stroke at constant speed (first contact after ~0.1 mm)
    CHECK(steps == Approx((settle + (gap + stroke) / speed) / dt).epsilon(0.02));
    // files in --out
    for (const char* f : {"result.h5", "result.xdmf", "curve.csv"}) {
      INFO(f);
      CHECK(culm::test::fs::exists(out / f));
      CHECK(culm::test::fs::file_size(out / f) > 0);
    }
    // curve.csv: deflection in mm every 0.01 mm up to the stroke; F_B is the maximum of its
    // centred moving average over 0.1 mm (11 samples) (docs/model.md 6 step 5)
    const Curve c = read_curve(out / "curve.csv");
    CHECK(c.header == "deflection_mm,force_N");
    REQUIRE(c.w_mm.size() > 250);
    CHECK(c.w_mm.back() == Approx(stroke * 1e3).margin(0.02));
    CHECK(c.w_mm[1] - c.w_mm[0] == Approx(0.01).epsilon(0.02));
    double fmax = 0, wmax = 0;
    const int n = static_cast<int>(c.f_N.size());
    for (int k = 0; k < n; ++k) {
      if (c.w_mm[k] > stroke * 1e3 * (1 + 1e-9)) continue;  // F_B is taken over 0 <= w <= stroke
      const int a = std::max(0, k - 5), b = std::min(n - 1, k + 5);
      double s = 0;
      for (int m = a; m <= b; ++m) s += c.f_N[m];
      if (s / (b - a + 1) > fmax) { fmax = s / (b - a + 1); wmax = c.w_mm[k]; }
    }
    CHECK(json_number(j, "F_max_N") == Approx(fmax).epsilon(1e-6));
    CHECK(json_number(j, "deflection_at_max_mm") == Approx(wmax).margin(1e-9));
    // elastic range: still rising at the end of the 3 mm stroke, about 12-13 N/mm (test_bend.cpp)
    CHECK(json_number(j, "deflection_at_max_mm") > 2.8);
    CHECK(json_number(j, "F_max_N") > 30);
    CHECK(json_number(j, "F_max_N") < 45);
  }
}

TEST_CASE("culm bend gives the same F_B bit for bit with output on (frames every 1/24 of the run), off, and "
          "frames every 10 s: where the protocol's calls of advance() end does not change the physics "
          "(the look at the bonds' order comes at its own step)",
          "[bend][cli][determinism]") {
  ScratchDir dir("bend_output_invariance");
  const std::string deck = std::string(CULM_SOURCE_DIR) + "/examples/internode.toml";
  const std::string common = " --json --quiet --threads 1 --set bending.settle_time=1e-3 --set bending.stroke=1e-3";
  std::vector<std::string> got;
  for (const std::string set : {"output.enabled=true", "output.enabled=false", "output.interval=10"}) {
    const auto r = run_culm("bend " + quote(deck) + " --out " + quote((dir.path / "out").string()) + common +
                            " --set " + set);
    INFO(set << ": " << r.output);
    REQUIRE(r.exit_code == 0);
    // the number as written (17 significant digits: the double itself)
    const std::string j = last_line(r.output);
    const auto at = j.find("\"F_max_N\":");
    REQUIRE(at != std::string::npos);
    got.push_back(j.substr(at, j.find(',', at) - at));
  }
  CHECK(got[0] == got[1]);
  CHECK(got[0] == got[2]);
}
