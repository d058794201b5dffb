#pragma once
/// \file objective.hpp
/// The multi-response objective of a calibration (docs/model.md 8.3): targets for several
/// responses of a run, each with a tolerance and a weight, combined into one number
///
///   J = sum_i w_i ((y_i - t_i) / tol_i)^2 / sum_i w_i,
///
/// the weighted mean of the squared deviations in units of their tolerances (0 at the
/// targets, 1 when every response is one tolerance off). A point meets the targets when the
/// mean of every response over its runs is within its tolerance. The screening and the
/// ascent run on J (the ascent on -J, towards J = 1), the refinement minimises it.
#include <map>
#include <string>
#include <vector>

#include "calib/protocol.hpp"
#include "calib/runner.hpp"
#include "core/deck.hpp"

namespace culm::calib {

/// One target of the objective.
struct ObjectiveTerm {
  ResponseSpec response;
  double target = 0;     ///< NaN until the twin runs give it ([twin] without a target)
  double tolerance = 0;  ///< > 0, in the response's unit
  double weight = 1;     ///< > 0
  std::string ref;       ///< where the term is in the deck
};

/// The objective: its terms (empty: none).
struct Objective {
  std::vector<ObjectiveTerm> terms;

  bool empty() const { return terms.empty(); }
  /// J of a set of responses (one per term, in term order); NaN when one is not finite.
  double value(const std::vector<double>& y) const;
  /// J of one run (NaN unless it is "ok" and has every response).
  double value(const JobResult& r) const;
  /// The responses of one run, in term order (NaN where missing or the run failed).
  std::vector<double> responses(const JobResult& r) const;
  /// Whether every mean is within its tolerance.
  bool met(const std::vector<double>& means) const;
};

/// The number that holds a run's objective in its result values (and in results.csv).
inline const char* objective_value_name() { return "objective"; }

/// Stores J of the run in its values under objective_value_name() (NaN for a failed run).
void add_objective(const Objective& o, JobResult& r);

/// Reads `[[objective]]` tables (response, target, tolerance, weight) of a stage; a missing
/// target is allowed (NaN) only with allow_missing_target (a twin experiment gives it).
/// \throws DeckError naming file, line and key.
Objective read_objective(Section& parent, const Protocol& p, bool allow_missing_target);

/// The mean of each response of the terms over the runs (finite values only; NaN when none).
std::vector<double> mean_responses(const Objective& o, const std::vector<JobResult>& runs);

}  // namespace culm::calib
