#pragma once
/// \file run.hpp
/// Running a simulation to its end: output frames and series, progress on a terminal,
/// the one-line summary. Used by `culm run`, `culm bend` and the calibration module.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>

#include "core/checkpoint.hpp"
#include "core/deck.hpp"
#include "core/limits.hpp"
#include "core/output.hpp"
#include "core/scene.hpp"
#include "core/simulation.hpp"

namespace culm {

struct RunOptions {
  std::filesystem::path out_dir = "out";
  int threads = 0;          ///< 0: backend default
  bool quiet = false;       ///< no progress
  bool write_output = true; ///< HDF5/XDMF files
  long seed = -1;           ///< >= 0 overrides simulation.seed
  /// Checkpoints (DIR/checkpoint.h5 in out_dir) and the one to continue from.
  CheckpointOptions checkpoint;
};

/// The seed of a run: opt.seed where given, else the checkpoint's where the run continues
/// one (its deck was built with it), else -1 (the deck's).
long run_seed(const RunOptions& opt);

/// What a run's checkpoints cost, for the summaries.
struct CheckpointCost {
  int written = 0;
  double seconds = 0;
  std::uint64_t bytes = 0;   ///< the last one's size
  static CheckpointCost of(const Checkpointer& c) { return {c.written(), c.seconds(), c.bytes()}; }
};

struct RunSummary {
  std::int64_t steps = 0;
  double sim_time = 0, dt = 0, wall_s = 0, element_steps_per_s = 0;
  Index elements = 0, bonds = 0, broken_tension = 0, broken_shear = 0;
  double kinetic_energy = 0;
  std::size_t bytes = 0;
  Simulation::PhaseTimes phases;  ///< wall time per phase of the step (s)
  Simulation::Split split;        ///< the loops' split among threads at the end
  Index rebuilds = 0;             ///< neighbour list builds
  Index shifts = 0;               ///< neighbour list reference shifts instead of a build
  Index pairs = 0, touching = 0;  ///< candidate pairs and pairs in contact at the end
  std::filesystem::path result;
  CheckpointCost checkpoints;
};

/// The solver's end-of-run figures that every protocol's summary carries (RunSummary,
/// CompactResult: members of these names): elements, bonds and their failures, kinetic
/// energy, memory, phase times, the threads' split, neighbour builds and shifts, candidate
/// and touching pairs.
template <class Summary>
void fill_run_stats(Simulation& sim, Summary& r) {
  r.elements = sim.particles.size();
  r.bonds = sim.bonds.size();
  Index intact;
  sim.bonds.count(intact, r.broken_tension, r.broken_shear);
  r.kinetic_energy = sim.kinetic_energy();
  r.bytes = sim.bytes();
  r.phases = sim.phase_times();
  r.split = sim.thread_split();
  r.rebuilds = sim.rebuilds();
  r.shifts = sim.reference_shifts();
  r.pairs = sim.candidate_pairs();
  r.touching = sim.touching_pairs();
}

/// The `--json` object of the per-phase wall times, the neighbour builds and, at 2 threads
/// or more, each loop's split among the threads (shares of its range: "split").
class Json;
Json phase_json(const Simulation::PhaseTimes& t, Index rebuilds, Index shifts, const Simulation::Split& split = {});

/// Shows percent, steps per second and time left on a terminal (stderr), twice a second.
class Progress {
 public:
  Progress(std::int64_t total, bool enabled, std::string label);
  void update(std::int64_t done);
  void finish();
 private:
  std::int64_t total_;
  bool enabled_;
  std::string label_;
  double t0_, last_;
};

/// Wall clock in seconds.
double wall_time();

/// Static particle and bond data for the writer.
output::StaticData static_data(Simulation& sim);
/// One output frame of the current state.
void write_frame(output::ResultWriter& w, Simulation& sim);
/// Run info for the writer.
output::RunInfo run_info(const Deck& deck, std::uint64_t seed);

/// sim.initialize(); a time step the deck cannot have (above the stable bound) becomes a
/// DeckError at the deck's simulation.dt (or dt_fraction) key, so it names file and line.
void initialize_from_deck(Deck& deck, Simulation& sim);

/// `culm run`: build the scene from the deck, run it for its duration with output.
RunSummary run_scene(Deck& deck, const RunOptions& opt);
/// Steps between two output frames for an interval (s) at time step dt: at least 1, and an
/// interval beyond any run (the first and last frames only) kept within a long long.
std::int64_t frame_every(double interval, double dt);
/// A scene's run length: simulation.duration.
limits::RunLength run_length(const PhysicsSetup& setup);

/// Time series sampled during a run (geometry forces, broken bonds, energy).
struct SeriesRecorder {
  std::vector<double> time;
  std::map<std::string, std::vector<double>> values;
  void sample(Simulation& sim);
  void write(output::ResultWriter& w) const;
  /// Into and out of a checkpoint's protocol state, under `key`.
  void save(ProtocolState& ps, const std::string& key) const;
  void load(const ProtocolState& ps, const std::string& key);
};

/// The run's result writer: a new one (with the first frame), or where it continues a
/// checkpoint, the one its output continues in (none where neither writes: null).
/// Its frames as [output] asks (compression, frames: ResultWriter::set_frames).
std::unique_ptr<output::ResultWriter> open_output(const PhysicsSetup& ps, const RunOptions& opt, const Checkpointer& ck,
                                                  const Deck& deck, Simulation& sim);

/// The `--json` object of a run's checkpoints (empty without).
Json checkpoint_json(const CheckpointCost& c);

}  // namespace culm
