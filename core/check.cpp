#include "core/check.hpp"

#include <cmath>
#include <map>
#include <sstream>
#include <tuple>

#include "core/bend.hpp"
#include "core/compact.hpp"
#include "core/limits.hpp"

namespace culm {

bool is_bend_deck(const Deck& deck) {
  // a bending deck may leave [sample] and [bending] to their defaults; a scene has a
  // duration, templates or particles, which a bending deck has not
  if (deck.find("sample") || deck.find("bending")) return true;
  for (const char* k : {"simulation.duration", "templates", "particles", "blocks", "data_files", "stalk_fill"})
    if (deck.find(k)) return false;
  return true;
}

namespace {
/// The most elements of a stalk fill that `culm check` places; a larger one it sizes.
constexpr double kCheckFillLimit = 2e6;
}  // namespace

CheckReport check_deck(Deck& deck, long seed) {
  Simulation sim;
  double duration = 0;
  const bool bend = is_bend_deck(deck);
  BendSetup bs;
  PhysicsSetup ps;
  CompactionSpec compaction;
  // sized and checked before the neighbour lists are built (limits.hpp)
  if (bend) {
    build_bend(deck, sim, bs, seed);
    limits::check_run(deck, sim, run_length(bs), bs.physics.velocity_keys);
    duration = bs.rig.settle_time + (bs.rig.gap + bs.rig.stroke) / bs.rig.speed;
  } else if (is_compaction_deck(deck)) {
    // as below: a stalk fill too large to place is sized (build_compaction counts its mass)
    ps.fill_build_limit = kCheckFillLimit;
    build_compaction(deck, sim, ps, compaction, seed);
    limits::check_run(deck, sim, run_length(ps), ps.velocity_keys);
    duration = std::min(ps.duration, compaction_length(compaction));
  } else {
    apply_seed(deck, seed);
    // a stalk fill above this is sized from its target, not placed (a sample stands for it)
    ps.fill_build_limit = kCheckFillLimit;
    build_scene(deck, sim, ps);
    limits::check_run(deck, sim, run_length(ps), ps.velocity_keys);
    duration = ps.duration;
  }
  initialize_from_deck(deck, sim);
  if (bend) check_sampling(deck, bs, sim.dt());
  const TimeStepInfo ti = sim.time_step_info();
  std::ostringstream os;
  os.precision(6);
  os << "# resolved deck: " << deck.file << "\n" << deck.text() << "\n";
  os << "# derived\n";
  os << "kind: " << (bend ? "bending test (" + bs.kind + " sample, phi0 " + std::to_string(bs.phi0 * 180 / math::pi) + " deg)" : std::string("scene")) << "\n";
  // the elements of the run: a fill too large for the check counts as estimated
  double elements = static_cast<double>(sim.particles.size());
  for (std::size_t f = 0; f < ps.fills.size(); ++f) {
    const FillResult& r = ps.fills[f];
    const FillEstimate& e = ps.fill_estimates[f];
    os << "stalk_fill[" << f << "]: ";
    if (ps.fill_sampled[f]) {
      elements += e.elements - static_cast<double>(r.elements);
      os << "about " << e.stalks << " stalks, " << e.elements << " elements, " << e.mass
         << " kg from its target (not placed: over " << kCheckFillLimit
         << " elements; a sample of " << r.stalks << " stalks stands for it below)\n";
    } else {
      os << r.stalks << " stalks, " << r.elements << " elements, " << r.mass << " kg, solid fraction "
         << r.solid_fraction() << ", bulk density " << r.bulk_density() << " kg/m3 of its region";
      if (r.layers > 0) os << ", " << r.layers << " layers";
      os << "\n";
    }
  }
  os << "elements: " << sim.particles.size();
  if (elements != static_cast<double>(sim.particles.size())) os << " built, " << elements << " in the run";
  os << "\n";
  os << "memory: about " << limits::bytes_text(elements * limits::kBytesPerElement) << " (at most "
     << limits::kBytesPerElement << " bytes per element; this machine has "
     << limits::bytes_text(limits::machine_memory()) << ")\n";
  // a sized fill's run is refused where its elements need more memory than the machine has
  if (limits::machine_memory() > 0 && elements * limits::kBytesPerElement > limits::machine_memory())
    os << "the run needs more memory than this machine has: it would be refused here (a machine of "
       << limits::bytes_text(elements * limits::kBytesPerElement) << " or more runs it)\n";
  // element classes: material, radius, length
  std::map<std::tuple<int, double, double>, std::pair<Index, Index>> classes;
  for (Index k = 0; k < sim.particles.size(); ++k) {
    auto key = std::make_tuple(sim.particles.type[k], sim.particles.radius[k], sim.particles.length(k));
    auto it = classes.find(key);
    if (it == classes.end()) classes[key] = {k, 1};
    else it->second.second++;
  }
  const auto names = type_names(sim);
  for (const auto& kv : classes) {
    const Index k = kv.second.first;
    os << "  " << kv.second.second << " x " << names[std::get<0>(kv.first)] << " r = " << std::get<1>(kv.first)
       << " m, length " << std::get<2>(kv.first) << " m: mass " << sim.particles.mass[k] << " kg, I_axial "
       << sim.particles.inertia_axial(k) << " kg m2, I_transverse " << sim.particles.inertia_transverse(k) << " kg m2\n";
  }
  const int T = sim.tables.ntypes();
  std::map<int, Index> by_type;
  for (Index k = 0; k < sim.bonds.size(); ++k) by_type[sim.bonds.type[k]]++;
  os << "bonds: " << sim.bonds.size() << "\n";
  for (const auto& kv : by_type) os << "  " << names[kv.first / T] << "-" << names[kv.first % T] << ": " << kv.second << "\n";
  os << "geometries: " << sim.geometries.size() << "\n";
  if (compaction.plunger_g >= 0) os << compaction_summary(compaction);
  os << "Rayleigh time step (smallest): " << ti.rayleigh_min << " s\n";
  if (ti.bond_min < 1e299) os << "bond time step 2 sqrt(m*/k) (smallest): " << ti.bond_min << " s\n";
  if (ti.contact_min < 1e299) os << "contact law time step 2 sqrt(m*/k_n) (smallest): " << ti.contact_min << " s\n";
  os << "stable bound: " << ti.stable_bound() << " s\n";
  os << "time step used: " << sim.dt() << " s (" << sim.dt() / ti.rayleigh_min << " of the Rayleigh time)\n";
  const double steps = static_cast<double>(std::llround(duration / sim.dt()));
  os << "simulated time: " << duration << " s, steps: " << static_cast<long long>(steps) << "\n";
  // output frames: the first, one every interval, the last (a bending run: 24 over the test)
  const bool frames_on = bend ? bs.physics.output_enabled : ps.output_enabled;
  const double interval = bend ? bs.physics.output_interval : ps.output_interval;
  const double every = static_cast<double>(interval > 0 ? frame_every(interval, sim.dt()) : bend ? frame_every(duration / 24.0, sim.dt())
                                                                                                : std::max(1.0, steps));
  const double frames = frames_on ? std::floor(steps / every) + 2 : 0;
  os << "output frames: " << frames << " (at most)\n";
  // nominal single-core rate for this kind of work, measured in bench/ (README)
  const double rate = 5e6;
  os << "estimated run time: " << steps * elements / rate << " s on one core (at " << rate
     << " element-steps/s)\n";
  os << "memory built: " << sim.bytes() / 1048576.0 << " MiB (" << static_cast<double>(sim.bytes()) / std::max<Index>(1, sim.particles.size())
     << " bytes an element: stores, neighbour lists, history, buffers after the first build)\n";
  CheckReport r;
  r.text = os.str();
  r.json.str("deck", deck.file).str("kind", bend ? "bend" : compaction.plunger_g >= 0 ? "compaction" : "scene").num("elements", sim.particles.size())
      .num("bonds", sim.bonds.size()).num("rayleigh_dt", ti.rayleigh_min).num("stable_dt", ti.stable_bound())
      .num("dt", sim.dt()).num("steps", steps).num("frames", frames)
      .num("estimated_wall_s", steps * elements / rate).num("run_elements", elements)
      .num("estimated_bytes", elements * limits::kBytesPerElement).num("bytes", static_cast<double>(sim.bytes()));
  return r;
}

}  // namespace culm
