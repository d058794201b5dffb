#pragma once
/// \file bend.hpp
/// The virtual four-point bending test (docs/model.md 6, A1-A6, A19, A20): the stalk sample on two
/// support rollers, two loading rollers moving down at constant speed after settling, the
/// force on the loading rollers against plunger travel after first contact, and F_B.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/budget.hpp"
#include "core/limits.hpp"
#include "core/run.hpp"
#include "core/stalk.hpp"

namespace culm {

struct BendingRig {
  double support_span = 0.100;
  double loading_span = 0.100 / 3.0;
  double roller_radius = 5e-3;
  double roller_length = 30e-3;
  double speed = 0.010;          ///< plunger speed (m/s)
  double stroke = 0.012;         ///< travel after first contact (m)
  double settle_time = 0.020;    ///< s, rollers fixed, gravity on
  double gap = 1e-4;             ///< initial gap above the sample (m)
  double contact_force = 0.05;   ///< first contact when the force exceeds this (N)
  double smoothing = 1e-4;       ///< centred moving-average window for F_B (m of travel)
  double sample_spacing = 1e-5;  ///< curve sampling (m of travel)
  /// Two deflections (m after first contact) between which the compliance budget is taken
  /// (core/budget.hpp, `bending.budget`); empty: none.
  std::vector<double> budget;
  // numbers of the curve besides F_B (docs/model.md 6.1)
  double stiffness_from = 2e-4, stiffness_to = 1e-3;  ///< initial stiffness: slope over this travel (m)
  std::vector<double> force_at = {1e-3, 2e-3, 4e-3};  ///< travels of the smoothed force F_at_k (m)
  double work_to = 0;                                 ///< work of the force to this travel (m; 0: the stroke)
  std::vector<double> measured_deflection, measured_force;  ///< a measured curve (m, N), for rmse_N; empty: none
  /// Travel past the gap in which the loading rollers must touch the sample (m): beyond it
  /// the run stops (exit 3).
  static constexpr double kSearch = 5e-3;
};

/// How close the bonds of one type pair came to failure: the largest sigma/sigma_max (Eq. 8)
/// and tau/tau_max (Eq. 9) of any of its intact bonds; a broken bond counts as 1 in the
/// channel that broke it.
struct BondUtilisation {
  double tension = 0, shear = 0;
};

/// "internode-node": the name of bond type index t = a T + b of T types named `names`.
std::string bond_pair_name(const std::vector<std::string>& names, int T, int t);

/// The current utilisation of every bond type pair present, by name ("internode-node").
std::map<std::string, BondUtilisation> bond_utilisation(Simulation& sim);

struct BendResult {
  double F_max_N = 0;             ///< F_B: maximum of the smoothed force (docs/model.md 6 step 5)
  double F_max_raw_N = 0;         ///< maximum of the sampled force
  double deflection_at_max_mm = 0;
  std::vector<double> deflection; ///< m, after first contact
  std::vector<double> force;      ///< N, loading rollers, averaged over each sampling interval
  std::vector<double> force_smoothed;
  Index elements = 0, bonds = 0, broken_tension = 0, broken_shear = 0;
  std::map<std::string, Index> broken_by_pair;   ///< e.g. "internode-node" -> count
  Index broken_tension_side = 0;   ///< broken bonds below the local sample axis (mean z of the elements within 0.75 L in x)
  int force_drops = 0;             ///< abrupt drops: > 5 % (and > 1 N) within 0.1 mm of travel, from >= 10 % of the maximum
  double stiffness_N_per_mm = 0;   ///< least-squares slope of the force over [stiffness_from, stiffness_to]; NaN when the curve is shorter
  std::vector<double> force_at_N;  ///< the smoothed force at each force_at travel; NaN beyond the curve
  double work_mJ = 0;              ///< the integral of the force over the travel to work_to; NaN beyond the curve
  double rmse_N = 0;               ///< RMSE of the smoothed force against the measured curve where both are (NaN: no measured curve)
  int pieces = 1;                  ///< connected pieces of the intact bond graph
  std::map<std::string, BondUtilisation> utilisation;  ///< peak over the curve samples, by pair
  /// The compliance budget between the deflections of `bending.budget` (empty names: none):
  /// each interface's bonds, the ring bonds' shear and their other channels, the centre
  /// element's bonds, the tip and ring contacts, the loading and support rollers.
  ComplianceBudget budget;
  double budget_from = 0, budget_to = 0;   ///< the deflections it was taken at (m)
  std::int64_t steps = 0;
  double dt = 0, wall_s = 0, element_steps_per_s = 0;
  std::size_t bytes = 0;          ///< solver memory: stores, lists, history, buffers
  Simulation::PhaseTimes phases;  ///< wall time per phase of the step (s)
  Simulation::Split split;        ///< the loops' split among threads at the end
  Index rebuilds = 0;             ///< neighbour list builds
  Index shifts = 0;               ///< neighbour list reference shifts instead of a build
  double phi0_deg = 0;
  std::string sample_kind;
  std::filesystem::path result;
  CheckpointCost checkpoints;
};

/// Reads [sample] and [bending], builds the sample and the rig into sim.
struct BendSetup {
  BendingRig rig;
  StalkGeometry geometry;
  std::string kind = "internode";
  int rings = 11, node_index = -1;
  double phi0 = 0;   ///< rad
  PhysicsSetup physics;
};
/// seed_override >= 0 sets simulation.seed in the deck first (apply_seed).
void build_bend(Deck& deck, Simulation& sim, BendSetup& setup, long seed_override = -1);
/// The longest the test can take: settling, then the rollers' travel (gap, kSearch, stroke)
/// at the plunger speed, blamed on the key that makes it long.
limits::RunLength run_length(const BendSetup& setup);
/// The curve's sampling at time step dt: bending.sample_spacing at least the plunger's travel
/// in a step (a finer one would sample every step, and the smoothing window, counted in
/// samples of sample_spacing, would be wider than asked).
void check_sampling(const Deck& deck, const BendSetup& setup, double dt);

/// `culm bend`: the whole test with output in opt.out_dir; with opt.checkpoint, the test's
/// checkpoints, or its continuation from one (core/checkpoint.hpp: the same results).
BendResult run_bend(Deck& deck, const RunOptions& opt);

/// F_B from a sampled curve: max of the centred moving average over `window` samples.
void smooth_and_max(const std::vector<double>& w, const std::vector<double>& f, int window,
                    double stroke, std::vector<double>& smoothed, double& fmax, double& w_at_max);

}  // namespace culm

#include "core/json.hpp"
namespace culm {
/// The `--json` summary of a bending run.
Json bend_json(const BendResult& r);
}  // namespace culm
