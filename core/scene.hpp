#pragma once
/// \file scene.hpp
/// From a deck to a Simulation: the physics sections shared by every deck
/// ([simulation], [materials], [contacts], [bonds], [templates]) and the scene sections of
/// `culm run` ([[particles]], [[blocks]], [[stalk_fill]], [[planes]], [[rollers]], [[meshes]], [output]).
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/deck.hpp"
#include "core/simulation.hpp"
#include "core/stalk_fill.hpp"

namespace culm {

/// An element template: material (type), radius and tip-to-tip length.
struct Template {
  std::string name;
  int type = 0;
  double radius = 0, length = 0;
};

struct PhysicsSetup {
  std::map<std::string, Template> templates;
  double duration = 0;
  double output_interval = 0;
  bool output_enabled = true;
  int output_compression = 0;   ///< [output] compression: the frames' deflate level
  bool output_frames = true;    ///< [output] frames: false, the series and curves only
  std::uint64_t seed = 0;
  std::string bond_creation = "contact";  ///< "contact" or "none"
  double bond_factor = 1.1;
  std::string profile;   ///< [model] profile (core/profile.hpp)
  /// Type pairs (a <= b) whose bonds the deck turned off ([bonds.A-B] enabled = false):
  /// bond creation leaves them unbonded where it meets them.
  std::vector<std::pair<int, int>> unbonded;
  /// The deck key of each geometry's velocity (limits::check_run; "" for none).
  std::vector<std::string> velocity_keys;
  /// [[stalk_fill]]: what each fill placed, and its estimate from the target.
  std::vector<FillResult> fills;
  std::vector<FillEstimate> fill_estimates;
  /// A fill estimated above this many elements is not placed: a sample of a few stalks
  /// stands for it (fill_sampled), so that `culm check` sizes a fill too large to build.
  double fill_build_limit = 1e300;
  std::vector<bool> fill_sampled;
};

/// `--seed N` (N >= 0; -1: none): simulation.seed = N in the deck itself, so that the
/// resolved deck a result file stores repeats the run.
void apply_seed(Deck& deck, long seed);
/// Reads [simulation], [materials], [contacts], [bonds], [templates] and [output] into sim.
/// `required_materials` must exist (the stalk decks need internode, node, steel).
void read_physics(Deck& deck, Simulation& sim, PhysicsSetup& setup, bool scene_keys = true);
/// After particles and geometries are in place: checks that every pair of types in use
/// has contact coefficients, then creates the bonds (creation rule or none); a pair of
/// types the creation rule meets without bond parameters is an error unless the deck
/// turned its bonds off.
void finish_physics(Deck& deck, Simulation& sim, PhysicsSetup& setup);
/// culm run: the whole scene deck.
void build_scene(Deck& deck, Simulation& sim, PhysicsSetup& setup);
/// Particles from a LAMMPS data file (atom_style sphere: id type diameter density x y z,
/// and Velocities), all of material `type`.
void read_lammps_data(const std::string& path, Simulation& sim, int type);
/// Names of the types (materials) of the simulation.
std::vector<std::string> type_names(const Simulation& sim);
/// Geometry from a [[planes]] or [[rollers]] entry.
Geometry read_geometry(Section& s, const Simulation& sim, Geometry::Kind kind);
/// Geometry from a [[meshes]] entry (docs/meshes.md): its STL file relative to the deck.
Geometry read_mesh(Section& s, const Deck& deck, const Simulation& sim);

}  // namespace culm
