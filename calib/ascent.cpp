#include "calib/ascent.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace culm::calib {

namespace {

constexpr double nan_v = std::numeric_limits<double>::quiet_NaN();
constexpr int coarse_points = 5;  // four intervals over the whole range
constexpr int fine_divisions = 10;

std::string fmt(double v) {
  std::ostringstream s;
  s.precision(6);
  s << v;
  return s.str();
}

// Mean of the finite runs; NaN when all failed. Sets failed to the number of NaN runs.
double finite_mean(const std::vector<double>& runs, int& failed) {
  double sum = 0;
  int n = 0;
  failed = 0;
  for (double v : runs) {
    if (std::isfinite(v)) {
      sum += v;
      ++n;
    } else {
      ++failed;
    }
  }
  return n > 0 ? sum / n : nan_v;
}

std::vector<double> call(const Evaluator& evaluate, const std::vector<AscentPoint>& batch) {
  std::vector<double> y = evaluate(batch);
  if (y.size() != batch.size())
    throw std::runtime_error("steepest ascent: evaluator returned " + std::to_string(y.size()) +
                             " results for a batch of " + std::to_string(batch.size()) + " points");
  return y;
}

}  // namespace

const char* to_string(AscentOutcome o) {
  switch (o) {
    case AscentOutcome::converged: return "converged";
    case AscentOutcome::capped: return "capped";
    case AscentOutcome::target_not_reached: return "target_not_reached";
    case AscentOutcome::failed: return "failed";
  }
  return "unknown";
}

AscentResult steepest_ascent(const std::vector<AscentFactor>& factors, double target, const Evaluator& evaluate,
                             const AscentOptions& opt) {
  if (factors.empty()) throw std::invalid_argument("steepest ascent: no factors");
  for (const auto& f : factors) {
    if (!(std::isfinite(f.low) && std::isfinite(f.high) && f.low < f.high))
      throw std::invalid_argument("steepest ascent: factor '" + f.name + "' needs finite levels with low < high");
    if (!std::isfinite(f.effect) || f.effect == 0)
      throw std::invalid_argument("steepest ascent: factor '" + f.name +
                                  "' has a zero or non-finite effect, so no direction");
  }
  if (!std::isfinite(target) || target == 0)
    throw std::invalid_argument("steepest ascent: target must be finite and non-zero");
  if (opt.fine_cap < 1 || opt.fine_replicates < 1 || opt.fine_batch < 1 || opt.extra_coarse < 0)
    throw std::invalid_argument("steepest ascent: fine_cap, fine_replicates, fine_batch must be >= 1 and "
                                "extra_coarse >= 0");
  if (!evaluate) throw std::invalid_argument("steepest ascent: no evaluator");

  const size_t k = factors.size();
  AscentResult res;
  res.start.resize(k);
  res.coarse_step.resize(k);
  for (size_t j = 0; j < k; ++j) {
    const double s = factors[j].effect > 0 ? 1.0 : -1.0;
    res.start[j] = s > 0 ? factors[j].low : factors[j].high;
    res.coarse_step[j] = s * (factors[j].high - factors[j].low) / 4;
  }
  auto coarse_values = [&](int i) {
    std::vector<double> v(k);
    for (size_t j = 0; j < k; ++j) v[j] = res.start[j] + i * res.coarse_step[j];
    return v;
  };
  auto add_row = [&](const AscentPoint& p, std::vector<double> runs) {
    AscentRow r;
    r.row = p.row;
    r.phase = p.phase;
    r.step = p.step;
    r.values = p.values;
    r.runs = std::move(runs);
    r.mean = finite_mean(r.runs, r.failed);
    res.rows.push_back(std::move(r));
    return res.rows.back();
  };
  auto finish = [&](AscentOutcome o, const std::string& summary) {
    res.outcome = o;
    res.status = std::string(to_string(o)) + ": " + summary;
    for (const auto& n : res.notes) res.status += "; " + n;
    return res;
  };

  // Coarse phase: one batch, one run per point.
  std::vector<AscentPoint> batch;
  for (int i = 0; i < coarse_points; ++i) batch.push_back({coarse_values(i), "coarse", i + 1, 0, i});
  const std::vector<double> yc = call(evaluate, batch);
  int first_reach = -1;
  for (int i = 0; i < coarse_points; ++i) {
    const AscentRow& r = add_row(batch[i], {yc[i]});
    if (r.failed)
      res.notes.push_back("coarse row " + std::to_string(r.row) + " failed (counted as not reaching the target)");
    else if (first_reach < 0 && r.mean >= target)
      first_reach = i;
  }
  for (int e = 0; first_reach < 0 && e < opt.extra_coarse; ++e) {
    const int i = coarse_points + e;
    const AscentPoint p{coarse_values(i), "coarse", i + 1, 0, i};
    const AscentRow& r = add_row(p, call(evaluate, {p}));
    res.notes.push_back("coarse row " + std::to_string(r.row) + " extends beyond the screening range");
    if (r.failed)
      res.notes.push_back("coarse row " + std::to_string(r.row) + " failed (counted as not reaching the target)");
    else if (r.mean >= target)
      first_reach = i;
  }
  if (first_reach < 0) {
    res.final_mean = res.deviation = res.signed_deviation = nan_v;
    return finish(AscentOutcome::target_not_reached,
                  "no coarse point reaches the target " + fmt(target) + "; stopped after the coarse phase");
  }
  if (first_reach == 0) {
    res.start_index = 0;
    res.direction = -1;
    res.notes.push_back("coarse row 1 already reaches the target; fine phase runs from row 1 toward the low end "
                        "(beyond the screening range)");
  } else {
    res.start_index = first_reach - 1;
  }

  // Fine phase: tenth steps from x(i*), replicates per point, stop at the first crossing.
  const std::vector<double> base = coarse_values(res.start_index);
  res.fine_step.resize(k);
  for (size_t j = 0; j < k; ++j) res.fine_step[j] = res.direction * res.coarse_step[j] / fine_divisions;
  const int first_fine_row = static_cast<int>(res.rows.size()) + 1;
  const int reps = opt.fine_replicates;
  auto crossed = [&](double mean) {
    return std::isfinite(mean) && (res.direction > 0 ? mean > target : mean < target);
  };
  int crossing_row = 0;
  for (int m0 = 1; m0 <= opt.fine_cap && crossing_row == 0; m0 += opt.fine_batch) {
    const int m1 = std::min(opt.fine_cap, m0 + opt.fine_batch - 1);
    batch.clear();
    for (int m = m0; m <= m1; ++m) {
      std::vector<double> v(k);
      for (size_t j = 0; j < k; ++j) v[j] = base[j] + m * res.fine_step[j];
      for (int rep = 0; rep < reps; ++rep) batch.push_back({v, "fine", first_fine_row + m - 1, rep, m});
    }
    const std::vector<double> y = call(evaluate, batch);
    for (int m = m0; m <= m1; ++m) {
      const size_t off = static_cast<size_t>(m - m0) * reps;
      if (crossing_row != 0) {
        res.discarded_runs += reps;
        continue;
      }
      const AscentRow& r = add_row(batch[off], std::vector<double>(y.begin() + off, y.begin() + off + reps));
      if (r.failed == reps)
        res.notes.push_back("fine row " + std::to_string(r.row) + ": all " + std::to_string(reps) +
                            " runs failed (counted as not reaching the target, not a candidate)");
      else if (r.failed > 0)
        res.notes.push_back("fine row " + std::to_string(r.row) + ": " + std::to_string(r.failed) + " of " +
                            std::to_string(reps) + " runs failed (mean of the others)");
      if (crossed(r.mean)) crossing_row = r.row;
    }
  }
  if (crossing_row == 0)
    res.notes.push_back("fine phase reached the cap m = " + std::to_string(opt.fine_cap) +
                        " without crossing the target");

  // Choice: smallest |mean - target| (or the largest mean) among the fine rows with a valid mean.
  const AscentRow* chosen = nullptr;
  for (const auto& r : res.rows)
    if (r.phase == "fine" && std::isfinite(r.mean) &&
        (!chosen || (opt.choose_best ? r.mean > chosen->mean
                                     : std::abs(r.mean - target) < std::abs(chosen->mean - target))))
      chosen = &r;
  if (!chosen) {
    res.final_mean = res.deviation = res.signed_deviation = nan_v;
    return finish(AscentOutcome::failed, "no fine point gave a valid run; nothing to choose");
  }
  res.chosen_row = chosen->row;
  res.chosen_values = chosen->values;

  // Verify: one more run of the chosen point.
  const AscentPoint pv{chosen->values, "verify", chosen->row, reps, chosen->step};
  const double yv = call(evaluate, {pv}).front();
  res.final_runs = chosen->runs;
  res.final_runs.push_back(yv);
  if (!std::isfinite(yv))
    res.notes.push_back("verify run of row " + std::to_string(chosen->row) + " failed (mean of the others)");
  int failed_final = 0;
  res.final_mean = finite_mean(res.final_runs, failed_final);
  res.signed_deviation = (res.final_mean - target) / std::abs(target);
  res.deviation = std::abs(res.signed_deviation);

  std::string summary;
  if (crossing_row != 0)
    summary = "fine row " + std::to_string(crossing_row) + " is the first fine mean " +
              (res.direction > 0 ? "above" : "below") + " the target; ";
  summary += "chosen row " + std::to_string(res.chosen_row) + ", " +
             std::to_string(res.final_runs.size() - failed_final) + "-run mean " + fmt(res.final_mean) + " (" +
             fmt(100 * res.deviation) + " % " + (res.signed_deviation < 0 ? "below" : "above") + " target " +
             fmt(target) + ")";
  return finish(crossing_row != 0 ? AscentOutcome::converged : AscentOutcome::capped, summary);
}

}  // namespace culm::calib
