#pragma once
/// \file compact.hpp
/// The compaction protocol (docs/bales.md, compaction): a scene deck's particles in a
/// chamber of walls, one of them (a plane, or a mesh) the plunger, which moves into the
/// chamber at a set speed or under a servo to a target pressure until a target bulk density
/// (or pressure), holds its place for a set time (relaxation), then retracts (spring-back).
/// The pressures on the plunger and on each chamber wall against the bulk density, the
/// relaxation, the spring-back, the density profile, the energy and the broken bonds.
#include <map>
#include <string>
#include <vector>

#include "core/run.hpp"

namespace culm {

/// The deck's [compaction] section.
struct CompactionSpec {
  std::string plunger;             ///< the [[planes]] or [[meshes]] entry that moves
  int plunger_g = -1;              ///< its index in sim.geometries
  math::Vec3 axis;                 ///< unit: the plunger's direction of travel into the chamber
  bool servo = false;              ///< mode = "servo": the speed from the pressure error
  double speed = 0.05;             ///< m/s (servo: the largest speed)
  double density = 175.0;          ///< target bulk density (kg/m3; 0: none)
  double pressure = 0;             ///< target pressure (Pa; 0: none; servo: its target)
  double gain = 1.0;               ///< servo: kp of the relative pressure error
  double tolerance = 0.02;         ///< servo: the target is reached within this share of it
  double settle_time = 0;          ///< s at rest before the plunger moves
  double hold_time = 0.05;         ///< s at rest at the target (relaxation)
  double retract_speed = 0;        ///< m/s back out (0: no retraction); default: speed
  double contact_pressure = 100;   ///< Pa: the plunger touches the mass above it
  double sample_interval = 0;      ///< s between the curve's samples (0: about 2000 over the run)
  int profile_bins = 20;           ///< of the density profile along the axis
  // derived from the geometry
  double area = 0;                 ///< m2: the chamber's cross-section
  double floor_at = 0;             ///< the chamber's far end along the axis (m)
  double face_at = 0;              ///< the plunger's face along the axis at t = 0 (m)
  double mass = 0;                 ///< kg in the chamber (centres between face and floor)
  std::vector<int> walls;          ///< the chamber walls: every other geometry
  std::vector<double> wall_width;  ///< a side plane's width across the axis (m; 0: not a side of a box)
  std::vector<int> wall_role;      ///< 0: side, 1: floor, 2: other (a mesh, an oblique plane)
};

/// Whether a deck is a compaction (has a [compaction] section).
bool is_compaction_deck(const Deck& deck);
/// Builds the scene and reads [compaction].
void build_compaction(Deck& deck, Simulation& sim, PhysicsSetup& setup, CompactionSpec& spec, long seed_override = -1);

/// The protocol's expected length (s): settling, the travel to the density target at the
/// speed (half the height without one), the hold and the retraction over a tenth of the
/// travel; and what `culm check` prints of it.
double compaction_length(const CompactionSpec& c);
std::string compaction_summary(const CompactionSpec& c);

/// One sample of the curve: averages over its interval of the steps.
struct CompactionSample {
  double time = 0, height = 0, density = 0, pressure = 0, work = 0, kinetic = 0;
  int phase = 0;                   ///< 0 settle, 1 compress, 2 hold, 3 retract
  std::vector<double> wall_pressure, wall_force;
  std::map<std::string, double> broken;   ///< bonds broken so far, by pair
};

struct CompactResult {
  std::vector<CompactionSample> samples;
  std::vector<std::string> wall_names;
  bool reached = false;            ///< the target was reached before simulation.duration
  double mass_kg = 0, area_m2 = 0, initial_height_m = 0, contact_height_m = 0;
  double peak_pressure_Pa = 0, density_reached = 0, compacted_height_m = 0;
  double relaxation_ratio = 0;     ///< P(end of hold) / P_max (samples)
  double maxwell_time_s = 0, relaxed_pressure_Pa = 0;   ///< P(t) = P_inf + (P0 - P_inf) exp(-t/tau)
  double spring_back = 0;          ///< (release height - compacted height) / compacted height
  double release_height_m = 0;
  double energy_J_per_kg = 0;      ///< the plunger's work in the compression over the mass
  double wall_ratio = 0;           ///< mean side-wall pressure / plunger pressure at the peak
  double floor_ratio = 0;          ///< floor pressure / plunger pressure at the peak
  double fit_a = 0, fit_b = 0;     ///< P = a rho^b over the compression after first contact
  std::vector<double> profile_at, profile_peak, profile_end;   ///< bin centres (m from the floor), kg/m3
  Index elements = 0, bonds = 0, broken_tension = 0, broken_shear = 0;
  std::map<std::string, Index> broken_by_pair;
  std::int64_t steps = 0;
  double dt = 0, wall_s = 0, element_steps_per_s = 0, kinetic_energy = 0;
  std::size_t bytes = 0;
  Simulation::PhaseTimes phases;
  Simulation::Split split;
  Index rebuilds = 0, shifts = 0, pairs = 0, touching = 0;
  std::filesystem::path result;
};

/// `culm compact` (or `culm run` of a deck with [compaction]): the whole protocol, with
/// compaction.csv, profile.csv and result.h5 in opt.out_dir.
CompactResult run_compaction(Deck& deck, const RunOptions& opt);

/// P_inf + (P0 - P_inf) exp(-t/tau) fitted to (t, p) by least squares (tau by golden-section
/// search on log tau, P_inf and P0 linear for each): tau, P_inf; tau = 0 where it cannot be fitted.
void fit_maxwell(const std::vector<double>& t, const std::vector<double>& p, double& tau, double& p_inf);
/// log P = log a + b log rho by least squares over the points with P > 0.
void fit_power_law(const std::vector<double>& rho, const std::vector<double>& p, double& a, double& b);

}  // namespace culm

#include "core/json.hpp"
namespace culm {
/// The `--json` summary of a compaction.
Json compact_json(const CompactResult& r);
}  // namespace culm
