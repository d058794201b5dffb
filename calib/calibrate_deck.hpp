#pragma once
/// \file calibrate_deck.hpp
/// The deck of `culm calibrate`, read and checked: its protocol and base deck, its stages
/// (each a design, factors, equalities, analysis, ascent options and overrides), plots and
/// seeds; the deck a stage starts from; and the dry pass that checks every stage before
/// any run.
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "calib/ascent.hpp"
#include "calib/measured.hpp"
#include "calib/objective.hpp"
#include "calib/sweep_deck.hpp"
#include "core/deck.hpp"

namespace culm::calib {

using Assignments = std::vector<std::pair<std::string, Toml>>;

/// A value fixed after the screening ([overrides]): a number, or a level of a factor.
struct Override {
  std::string path;
  std::string level;  ///< "low", "high", "mid", or "" for a number
  double value = 0;
  std::string ref;
};

/// [refine] of a stage: the bounded Nelder-Mead after the ascent (calib/refine.hpp).
struct RefineSpec {
  bool enabled = false;
  int max_runs = 24;          ///< most runs of the refinement (points x replicates)
  int replicates = 2;         ///< runs per point, with seeds[0], seeds[1], ...
  double step = 0.1;          ///< first simplex edge, a fraction of each factor's range
  int max_factors = 4;        ///< the ascent factors with the largest |t| that move (0: all)
  double tolerance = 0;       ///< without [[objective]]: |mean - target| that counts as met (0: 1 % of the target)
};

/// One stage of a calibration.
struct StageSpec {
  std::string name;
  double target = 0;  ///< NaN with [[objective]] (or until the twin runs give it)
  Objective objective;  ///< [[objective]]: empty for the single target of the paper
  RefineSpec refine;
  std::filesystem::path base;  ///< empty: continue from the previous stage
  std::string base_name;
  Assignments set;
  DesignSpec design;
  std::vector<SweepFactor> factors;
  std::vector<Equality> equalities;
  EffectOptions analysis;
  AscentOptions ascent;
  bool fine_batch_auto = true;
  std::vector<std::string> forced;  ///< [ascent] factors: symbols or paths
  std::string forced_ref;
  std::vector<Override> overrides;
  std::string ref;  ///< where the stage is
};

/// [plots] of a calibration.
struct PlotSpec {
  bool enabled = true;
  std::string python;
  std::filesystem::path script;
};

/// [twin] of a calibration: the twin experiment (docs/calibration.md): the base deck at
/// known parameters, run with several seeds, gives the measured curves and the targets.
struct TwinSpec {
  bool enabled = false;
  Assignments truth;         ///< deck path -> the true value
  std::vector<long> seeds;   ///< one twin run per seed
  double grid_mm = 0.05;     ///< of the mean curve
  std::string ref;
};

/// A whole calibration deck.
struct Calibration {
  const Protocol* protocol = nullptr;
  std::string deck_file;
  std::filesystem::path top_base;  ///< the top-level base deck (may be empty with [[stages]])
  std::string top_base_name;
  Assignments top_set;     ///< with the measured curve's assignments, when there is one
  ResponseSpec response;
  bool has_measured = false;
  MeasuredCurves measured;  ///< [measured], for measured.csv
  PlotSpec plots;
  std::vector<StageSpec> stages;
  std::vector<long> seeds;
  TwinSpec twin;
  bool dry_run = false;
  /// results.csv columns: every factor path of every stage, one symbol per path.
  std::vector<std::string> column_paths, column_symbols;
};

/// Reads a calibration deck (its --set keys that are not its own go to its [set]).
/// \throws DeckError naming file, line and key.
/// seed >= 0 (`--seed`): the replicates' seeds are seed, seed + 1, ... (read_seeds).
Calibration read_calibration(Deck& deck, long seed = -1);

/// The deck of stage `index` before its design: its base (or the previous stage's result
/// `previous`, with `carried` values of earlier stages when it loads a base of its own),
/// its [set], then its equalities.
Deck stage_start(const Calibration& c, std::size_t index, const Deck* previous, const Assignments& carried);

/// The value an override gives (a level of its factor, or its number).
double override_value(const StageSpec& st, const Override& o);
/// The factor of a stage at a deck path, or nullptr.
const SweepFactor* factor_by_path(const StageSpec& st, const std::string& path);

/// What the dry pass found.
struct CalibrationPlan {
  std::vector<std::string> stage_names;
  int screening_runs = 0, max_runs = 0;
};
/// Checks every stage's deck, factors, overrides and design before any run (a later stage
/// is checked on the previous stage's deck with its factors at midpoints); with `print`, a
/// line per stage on stdout.
/// \throws DeckError naming what is wrong.
CalibrationPlan check_calibration(const Calibration& c, bool print);

}  // namespace culm::calib
