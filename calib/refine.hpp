#pragma once
/// \file refine.hpp
/// The local refinement after the steepest ascent (docs/model.md 8.4): a Nelder-Mead simplex
/// search on the ascent factors inside their bounds, capped in evaluations, that stops as
/// soon as a point meets the targets. Points are run in batches (the first simplex, a
/// shrink) through the caller's evaluator, as the ascent's are.
///
/// The search works in unit coordinates u_k = (x_k - lo_k) / (hi_k - lo_k) in [0, 1]; a trial
/// point outside the box is projected onto it (each coordinate clamped), so no evaluated
/// point leaves the bounds. Coefficients are the standard ones (reflection 1, expansion 2,
/// contraction 1/2, shrink 1/2).
#include <functional>
#include <string>
#include <vector>

namespace culm::calib {

/// What one evaluated point gave: the objective (lower is better; NaN for a failed point,
/// which the search treats as worse than any other) and whether the point meets the targets.
struct RefineValue {
  double value = 0;
  bool met = false;
};

/// Runs a batch of points (physical factor values) and returns one RefineValue per point.
using RefineEvaluator = std::function<std::vector<RefineValue>(const std::vector<std::vector<double>>&)>;

/// Options of refine_nelder_mead().
struct RefineOptions {
  int max_evaluations = 24;   ///< most points evaluated (each is one evaluator entry)
  double initial_step = 0.1;  ///< edge of the first simplex, as a fraction of each factor's range
  double x_tolerance = 1e-3;  ///< stop when the simplex is smaller than this (unit coordinates)
};

/// One evaluated point, in evaluation order.
struct RefinePoint {
  int index = 0;               ///< 1-based
  std::string move;            ///< "start", "simplex", "reflect", "expand", "contract", "shrink"
  std::vector<double> values;  ///< physical factor values
  RefineValue result;
};

/// Result of refine_nelder_mead().
struct RefineResult {
  std::vector<RefinePoint> points;
  int best = -1;        ///< index into points of the best evaluated point (the first that met, else the lowest
                        ///< value); -1 when none was evaluated. A given start value is not among them.
  bool met = false;     ///< whether the best point meets the targets
  std::string stop;     ///< "met", "max_evaluations", "converged" (simplex below x_tolerance), "failed"
  int evaluations() const { return static_cast<int>(points.size()); }
};

/// Bounded Nelder-Mead from `start` (clamped into [lower, upper]); the start point is
/// evaluated first (or taken from `start_value` when it is given: not counted). Stops at the
/// first point that meets the targets, after max_evaluations points, or when the simplex
/// has shrunk below x_tolerance.
/// \throws std::invalid_argument for sizes that differ, no factor, lower >= upper, a
/// non-positive cap, step or tolerance; std::runtime_error when the evaluator returns a
/// number of results other than the batch size.
RefineResult refine_nelder_mead(const std::vector<double>& start, const std::vector<double>& lower,
                                const std::vector<double>& upper, const RefineEvaluator& evaluate,
                                const RefineOptions& opt = {}, const RefineValue* start_value = nullptr);

}  // namespace culm::calib
