// The refinement after the ascent (calib/refine.hpp, docs/model.md 8.4) on analytic
// responses, and the multi-response objective J (calib/objective.hpp, docs/model.md 8.3).
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <vector>

#include "calib/objective.hpp"
#include "calib/refine.hpp"

using namespace culm::calib;

namespace {

// Every evaluated point inside the box.
bool inside(const RefineResult& r, const std::vector<double>& lo, const std::vector<double>& hi) {
  for (const auto& p : r.points)
    for (std::size_t k = 0; k < lo.size(); ++k)
      if (p.values[k] < lo[k] || p.values[k] > hi[k]) return false;
  return true;
}

}  // namespace

TEST_CASE("Refinement meets a target on a smooth two-factor response within 0.5 N in at most 30 points, inside "
          "the bounds",
          "[calib][refine]") {
  // an F_B-like response of a disk scale in [0.9, 1.8] and a bond stiffness in [5e10, 25e10]:
  // F = 40 + 60 b^2 + 2e-10 s (b - 0.5) with the target 160 N, reached at b = 1.3, s = 2e11 among
  // others; the start is the ascent's point b = 1.0, s = 1e11 (F = 110 N), 50 N short of it
  const std::vector<double> lo = {0.9, 5e10}, hi = {1.8, 25e10};
  const double target = 160, tol = 0.5;
  Objective o;
  o.terms.push_back({{"F_B", "F_max_N", "N"}, target, tol, 1.0, ""});
  int calls = 0;
  auto eval = [&](const std::vector<std::vector<double>>& xs) {
    std::vector<RefineValue> out;
    for (const auto& x : xs) {
      ++calls;
      const double f = 40 + 60 * x[0] * x[0] + 2e-10 * x[1] * (x[0] - 0.5);
      out.push_back({o.value(std::vector<double>{f}), o.met({f})});
    }
    return out;
  };
  RefineOptions opt;
  opt.max_evaluations = 30;
  const RefineResult r = refine_nelder_mead({1.0, 1e11}, lo, hi, eval, opt);
  REQUIRE(r.best >= 0);
  CHECK(r.met);
  CHECK(r.stop == "met");
  CHECK(r.evaluations() <= 30);
  CHECK(calls == r.evaluations());
  const auto& x = r.points[static_cast<std::size_t>(r.best)].values;
  CHECK(std::abs(40 + 60 * x[0] * x[0] + 2e-10 * x[1] * (x[0] - 0.5) - target) <= tol);
  CHECK(inside(r, lo, hi));
}

TEST_CASE("Refinement respects the bounds: an optimum outside the box ends on its edge (1e-3 of the range), never "
          "beyond",
          "[calib][refine]") {
  // J = (u1 - 1.5)^2 + (u2 - 0.3)^2 in unit coordinates: the box's best point is u1 = 1, u2 = 0.3
  const std::vector<double> lo = {0.0, 10.0}, hi = {2.0, 20.0};
  auto eval = [&](const std::vector<std::vector<double>>& xs) {
    std::vector<RefineValue> out;
    for (const auto& x : xs) {
      const double u1 = x[0] / 2.0, u2 = (x[1] - 10.0) / 10.0;
      out.push_back({(u1 - 1.5) * (u1 - 1.5) + (u2 - 0.3) * (u2 - 0.3), false});
    }
    return out;
  };
  RefineOptions opt;
  opt.max_evaluations = 200;
  opt.x_tolerance = 1e-4;
  const RefineResult r = refine_nelder_mead({0.5, 19.0}, lo, hi, eval, opt);
  CHECK_FALSE(r.met);
  CHECK(inside(r, lo, hi));
  REQUIRE(r.best >= 0);
  const auto& x = r.points[static_cast<std::size_t>(r.best)].values;
  CHECK(x[0] == Approx(2.0).margin(2e-3));
  CHECK(x[1] == Approx(13.0).margin(1e-2));
  CHECK(r.evaluations() <= 200);
}

TEST_CASE("Refinement stops at its cap, treats failed points as worst, and keeps a given start that meets",
          "[calib][refine]") {
  const std::vector<double> lo = {0.0, 0.0, 0.0}, hi = {1.0, 1.0, 1.0};
  int calls = 0;
  auto eval = [&](const std::vector<std::vector<double>>& xs) {
    std::vector<RefineValue> out;
    for (const auto& x : xs) {
      ++calls;
      // a failed region (NaN) next to a bowl at (0.8, 0.8, 0.8)
      const double v = x[0] < 0.15 ? std::numeric_limits<double>::quiet_NaN()
                                   : std::pow(x[0] - 0.8, 2) + std::pow(x[1] - 0.8, 2) + std::pow(x[2] - 0.8, 2);
      out.push_back({v, false});
    }
    return out;
  };
  RefineOptions opt;
  opt.max_evaluations = 7;
  const RefineResult r = refine_nelder_mead({0.2, 0.2, 0.2}, lo, hi, eval, opt);
  CHECK(r.evaluations() == 7);
  CHECK(calls == 7);
  CHECK(r.stop == "max_evaluations");
  REQUIRE(r.best >= 0);
  CHECK(std::isfinite(r.points[static_cast<std::size_t>(r.best)].result.value));
  // a start value that meets: nothing is evaluated
  const RefineValue met{0.1, true};
  calls = 0;
  const RefineResult m = refine_nelder_mead({0.5, 0.5, 0.5}, lo, hi, eval, opt, &met);
  CHECK(calls == 0);
  CHECK(m.stop == "met");
  CHECK_THROWS_AS(refine_nelder_mead({0.5}, {1.0}, {0.0}, eval, opt), std::invalid_argument);
}

TEST_CASE("Objective J: the weighted mean of squared deviations in tolerances (1e-12), met only when every mean "
          "is within its tolerance",
          "[calib][refine]") {
  Objective o;
  o.terms.push_back({{"F_B", "F_max_N", "N"}, 100, 2, 3.0, ""});
  o.terms.push_back({{"rmse", "rmse_N", "N"}, 0, 5, 1.0, ""});
  // deviations of 1 and 2 tolerances: (3 * 1 + 1 * 4) / 4
  CHECK(o.value(std::vector<double>{102, 10}) == Approx(7.0 / 4).epsilon(1e-12));
  CHECK(o.value(std::vector<double>{100, 0}) == 0);
  CHECK(std::isnan(o.value(std::vector<double>{100, std::nan("")})));
  CHECK(o.met({101.9, 4.9}));
  CHECK_FALSE(o.met({101.9, 5.1}));
  // J <= 1 does not mean met: one term far off with a small weight
  Objective w;
  w.terms.push_back({{"F_B", "F_max_N", "N"}, 100, 1, 99.0, ""});
  w.terms.push_back({{"w_B", "deflection_at_max_mm", "mm"}, 10, 1, 1.0, ""});
  CHECK(w.value(std::vector<double>{100, 13}) < 1);
  CHECK_FALSE(w.met({100, 13}));
  culm::calib::JobResult jr;
  jr.status = "ok";
  jr.values = {{"F_max_N", 104.0}, {"rmse_N", 5.0}};
  CHECK(o.value(jr) == Approx((3 * 4.0 + 1.0) / 4).epsilon(1e-12));
  jr.status = "numerical";
  CHECK(std::isnan(o.value(jr)));
}
