#include "calib/refine.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

namespace culm::calib {

namespace {

constexpr double inf = std::numeric_limits<double>::infinity();

// A vertex of the simplex in unit coordinates, with its objective (inf for a failed point).
struct Vertex {
  std::vector<double> u;
  double f = inf;
};

double score(const RefineValue& v) { return std::isfinite(v.value) ? v.value : inf; }

// The search state: the box, the evaluator, every point so far.
struct Search {
  const std::vector<double>& lo;
  const std::vector<double>& hi;
  const RefineEvaluator& evaluate;
  const RefineOptions& opt;
  RefineResult res;

  std::vector<double> physical(const std::vector<double>& u) const {
    std::vector<double> x(u.size());
    for (std::size_t k = 0; k < u.size(); ++k) x[k] = lo[k] + u[k] * (hi[k] - lo[k]);
    return x;
  }
  int left() const { return opt.max_evaluations - res.evaluations(); }
  bool stopped() const { return res.met || left() <= 0; }

  // Evaluates up to left() of the points (clamped into the box); their vertices.
  std::vector<Vertex> run(std::vector<std::vector<double>> us, const std::string& move) {
    us.resize(std::min<std::size_t>(us.size(), static_cast<std::size_t>(std::max(0, left()))));
    if (us.empty()) return {};
    std::vector<std::vector<double>> xs;
    for (auto& u : us) {
      for (double& c : u) c = std::clamp(c, 0.0, 1.0);
      xs.push_back(physical(u));
    }
    const std::vector<RefineValue> vals = evaluate(xs);
    if (vals.size() != xs.size())
      throw std::runtime_error("refine: the evaluator returned " + std::to_string(vals.size()) + " results for " +
                               std::to_string(xs.size()) + " points");
    std::vector<Vertex> out;
    for (std::size_t n = 0; n < xs.size(); ++n) {
      res.points.push_back({res.evaluations() + 1, move, xs[n], vals[n]});
      note(res.evaluations() - 1);
      out.push_back({us[n], score(vals[n])});
    }
    return out;
  }
  // Keeps the best point: the first that met, else the lowest objective.
  void note(int i) {
    if (res.met) return;
    const RefinePoint& p = res.points[static_cast<std::size_t>(i)];
    if (p.result.met) {
      res.met = true;
      res.best = i;
      return;
    }
    if (res.best < 0 || score(p.result) < score(res.points[static_cast<std::size_t>(res.best)].result)) res.best = i;
  }
};

std::vector<double> affine(const std::vector<double>& c, const std::vector<double>& x, double t) {
  std::vector<double> y(c.size());
  for (std::size_t k = 0; k < c.size(); ++k) y[k] = c[k] + t * (x[k] - c[k]);
  return y;
}

}  // namespace

RefineResult refine_nelder_mead(const std::vector<double>& start, const std::vector<double>& lower,
                                const std::vector<double>& upper, const RefineEvaluator& evaluate,
                                const RefineOptions& opt, const RefineValue* start_value) {
  const std::size_t n = start.size();
  if (n == 0) throw std::invalid_argument("refine: no factor");
  if (lower.size() != n || upper.size() != n) throw std::invalid_argument("refine: start and bounds differ in size");
  for (std::size_t k = 0; k < n; ++k)
    if (!(lower[k] < upper[k])) throw std::invalid_argument("refine: a lower bound is not below its upper bound");
  if (opt.max_evaluations < 1 || !(opt.initial_step > 0 && opt.initial_step <= 1) || !(opt.x_tolerance > 0))
    throw std::invalid_argument("refine: the cap, the step and the tolerance must be positive (step <= 1)");
  if (!evaluate) throw std::invalid_argument("refine: no evaluator");
  Search s{lower, upper, evaluate, opt, {}};
  RefineResult& res = s.res;

  std::vector<Vertex> simplex;
  std::vector<double> u0(n);
  for (std::size_t k = 0; k < n; ++k) u0[k] = std::clamp((start[k] - lower[k]) / (upper[k] - lower[k]), 0.0, 1.0);
  if (start_value) {
    simplex.push_back({u0, score(*start_value)});
    if (start_value->met) {
      res.stop = "met";
      return res;
    }
  } else {
    simplex = s.run({u0}, "start");
  }
  // the first simplex: one step along each axis (inwards at an upper bound)
  std::vector<std::vector<double>> edges;
  for (std::size_t k = 0; k < n; ++k) {
    std::vector<double> u = u0;
    u[k] += u[k] + opt.initial_step <= 1 ? opt.initial_step : -opt.initial_step;
    edges.push_back(u);
  }
  for (auto& v : s.run(edges, "simplex")) simplex.push_back(v);

  while (!s.stopped() && simplex.size() == n + 1) {
    std::sort(simplex.begin(), simplex.end(), [](const Vertex& a, const Vertex& b) { return a.f < b.f; });
    double size = 0;
    for (const auto& v : simplex)
      for (std::size_t k = 0; k < n; ++k) size = std::max(size, std::abs(v.u[k] - simplex.front().u[k]));
    if (size < opt.x_tolerance) {
      res.stop = "converged";
      break;
    }
    std::vector<double> c(n, 0.0);
    for (std::size_t i = 0; i < n; ++i)
      for (std::size_t k = 0; k < n; ++k) c[k] += simplex[i].u[k] / static_cast<double>(n);
    Vertex& worst = simplex.back();
    const auto r = s.run({affine(c, worst.u, -1.0)}, "reflect");
    if (r.empty() || s.res.met) break;
    if (r[0].f < simplex.front().f) {
      const auto e = s.run({affine(c, worst.u, -2.0)}, "expand");
      worst = !e.empty() && e[0].f < r[0].f ? e[0] : r[0];
      continue;
    }
    if (r[0].f < simplex[n - 1].f) {
      worst = r[0];
      continue;
    }
    const bool outside = r[0].f < worst.f;
    const auto k = s.run({affine(c, outside ? r[0].u : worst.u, 0.5)}, "contract");
    if (k.empty() || s.res.met) break;
    if (k[0].f < std::min(r[0].f, worst.f)) {
      worst = k[0];
      continue;
    }
    std::vector<std::vector<double>> shrunk;
    for (std::size_t i = 1; i <= n; ++i) shrunk.push_back(affine(simplex.front().u, simplex[i].u, 0.5));
    const auto sh = s.run(shrunk, "shrink");
    for (std::size_t i = 0; i < sh.size(); ++i) simplex[i + 1] = sh[i];
  }
  if (res.stop.empty()) res.stop = res.met ? "met" : s.left() <= 0 ? "max_evaluations" : "failed";
  if (res.best >= 0 && !std::isfinite(score(res.points[static_cast<std::size_t>(res.best)].result)) && !res.met)
    res.stop = "failed";
  return res;
}

}  // namespace culm::calib
