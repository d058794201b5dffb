#pragma once
/// \file ascent.hpp
/// Steepest ascent on the significant factors as the paper uses it (docs/model.md 8.1): a coarse
/// pass of five points over the whole range with all factors moving by equal coded
/// fractions, a fine pass of tenth steps with two replicates per point from the last
/// coarse point below the target, a third run of the point closest to the target.
///
/// Simulations are run by the caller through a batch evaluator, so one batch (the five
/// coarse points, the replicates of a fine point, ...) can run concurrently.
#include <functional>
#include <string>
#include <vector>

namespace culm::calib {

/// A significant factor: its levels and the sign of its screening effect.
struct AscentFactor {
  std::string name;
  double low;     ///< coded -1 level
  double high;    ///< coded +1 level
  double effect;  ///< screening effect; only its sign is used (the direction)
};

/// One simulation the evaluator is asked to run.
struct AscentPoint {
  std::vector<double> values;  ///< factor values, in the order of the AscentFactor list
  std::string phase;           ///< "coarse", "fine" or "verify"
  int row = 0;                 ///< 1-based row number as in the paper's Tables 7 and 9 (verify: the chosen row)
  int replicate = 0;           ///< 0, 1 for the fine replicates, 2 for the verify run: (row, replicate) is unique
  int step = 0;                ///< coarse index i (0-based) or fine index m (1-based)
};

/// Runs a batch of points and returns one KPI per point, in order; NaN marks a failed run.
using Evaluator = std::function<std::vector<double>(const std::vector<AscentPoint>&)>;

/// Options of steepest_ascent(). The defaults are the paper's procedure.
struct AscentOptions {
  int fine_cap = 10;         ///< most fine points (m = 10 reaches the next coarse point)
  int fine_replicates = 2;   ///< runs per fine point
  int fine_batch = 1;        ///< fine points per evaluator call; > 1 runs ahead (results past the stop are discarded)
  int extra_coarse = 0;      ///< further coarse steps beyond the range when no coarse point reaches the target
  /// Choose the fine point with the largest mean instead of the one closest to the target:
  /// for a KPI that is the better the larger (the negated objective of docs/model.md 8.3,
  /// whose target is the level at which it counts as met).
  bool choose_best = false;
};

/// One row of the ascent table.
struct AscentRow {
  int row = 0;                 ///< 1-based
  std::string phase;           ///< "coarse" or "fine"
  int step = 0;                ///< coarse i (0-based) or fine m (1-based)
  std::vector<double> values;  ///< factor values
  std::vector<double> runs;    ///< individual KPIs (NaN = failed run)
  double mean = 0;             ///< mean of the finite runs; NaN when all failed
  int failed = 0;              ///< number of failed runs
};

/// How the ascent ended.
enum class AscentOutcome {
  converged,           ///< a fine mean crossed the target; closest point chosen and verified
  capped,              ///< the fine phase reached fine_cap without crossing; closest point chosen and verified
  target_not_reached,  ///< no coarse point reached the target; no fine phase
  failed               ///< no fine point gave a valid run; nothing to choose
};

/// Result of steepest_ascent().
struct AscentResult {
  std::vector<AscentRow> rows;       ///< coarse rows, then fine rows, in row order
  std::vector<double> start;         ///< a_k: coarse start values
  std::vector<double> coarse_step;   ///< Delta_k = s_k (hi_k - lo_k) / 4
  std::vector<double> fine_step;     ///< delta_k = Delta_k / 10, times the fine direction
  int start_index = -1;              ///< i*: coarse index the fine phase starts from (-1: no fine phase)
  int direction = 1;                 ///< +1: fine steps continue the ascent; -1: fallback toward the low end
  int chosen_row = 0;                ///< 1-based row of the chosen fine point; 0 when none
  std::vector<double> chosen_values;
  std::vector<double> final_runs;    ///< the chosen point's fine runs followed by its verify run
  double final_mean = 0;             ///< mean of the finite final_runs (NaN when none)
  double deviation = 0;              ///< |final_mean - target| / |target|
  double signed_deviation = 0;       ///< (final_mean - target) / |target|
  int discarded_runs = 0;            ///< runs evaluated ahead (fine_batch > 1) past the stopping point
  AscentOutcome outcome = AscentOutcome::failed;
  std::string status;                ///< one line: outcome, summary, and every note
  std::vector<std::string> notes;    ///< failed runs, fallbacks taken, cap reached, ...
};

/// Name of an outcome ("converged", "capped", "target_not_reached", "failed").
const char* to_string(AscentOutcome o);

/// Runs the steepest ascent of docs/model.md 8.1 towards target.
///  1. s_k = sign(E_k); a_k = lo_k if s_k > 0 else hi_k.
///  2. Coarse: x_k(i) = a_k + i Delta_k, Delta_k = s_k (hi_k - lo_k)/4, i = 0..4, one run each
///     (one batch of five).
///  3. i* = (first i with y_i >= target) - 1. A failed coarse run counts as below the target.
///  4. Fine: x_k(i*) + m delta_k, delta_k = Delta_k/10, m = 1..fine_cap, fine_replicates runs
///     each, mean of the finite runs; stop at the first mean > target.
///  5. Choose the fine point with the smallest |mean - target| (with choose_best: the largest
///     mean; first on ties); run it once
///     more (replicate fine_replicates); report the mean of all its runs and the deviation.
///  6. Fallbacks: no coarse point reaches the target -> target_not_reached (after up to
///     extra_coarse further coarse steps beyond the range); y_0 >= target -> fine phase from
///     i = 0 with steps -delta_k (beyond the range), stopping at the first mean < target;
///     the cap ends the fine phase (outcome capped). A fine point whose runs all failed has
///     no mean, counts as not crossing the target and cannot be chosen; the status says so.
/// \throws std::invalid_argument for no factors, lo >= hi, a zero or non-finite effect, a
/// zero or non-finite target, bad options or an empty evaluator; std::runtime_error when
/// the evaluator returns a number of results other than the batch size.
AscentResult steepest_ascent(const std::vector<AscentFactor>& factors, double target, const Evaluator& evaluate,
                             const AscentOptions& opt = {});

}  // namespace culm::calib
