#include "core/run.hpp"

#include "core/json.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <stdexcept>
#include <unistd.h>

#include "core/version.hpp"
#include "culm/config.hpp"

namespace culm {

double wall_time() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

Progress::Progress(std::int64_t total, bool enabled, std::string label)
    : total_(total), enabled_(enabled && isatty(2)), label_(std::move(label)), t0_(wall_time()), last_(t0_) {}

void Progress::update(std::int64_t done) {
  if (!enabled_) return;
  const double now = wall_time();
  if (now - last_ < 0.5) return;
  last_ = now;
  const double rate = done / std::max(1e-9, now - t0_);
  const double left = (total_ - done) / std::max(1e-9, rate);
  std::fprintf(stderr, "\r%s %5.1f%%  %.3g steps/s  %.0f s left   ", label_.c_str(),
               100.0 * done / std::max<std::int64_t>(1, total_), rate, left);
  std::fflush(stderr);
}

void Progress::finish() {
  if (!enabled_) return;
  std::fprintf(stderr, "\r%s 100.0%%  done in %.1f s                    \n", label_.c_str(), wall_time() - t0_);
}

output::StaticData static_data(Simulation& sim) {
  output::StaticData d;
  ParticleStore& P = sim.particles;
  const Index n = P.size();
  for (Index k = 0; k < n; ++k) {
    d.id.push_back(P.id[k]);
    d.type.push_back(P.type[k]);
    d.world.push_back(P.world[k]);
    d.radius.push_back(P.radius[k]);
    d.length.push_back(P.hl[k] > 0 ? P.length(k) : 0.0);
  }
  BondStore& B = sim.bonds;
  // the bonds by number (their slots may have been reordered: BondStore::reorder)
  d.bond_pairs.resize(2 * static_cast<std::size_t>(B.size()));
  d.bond_type.resize(static_cast<std::size_t>(B.size()));
  for (Index k = 0; k < B.size(); ++k) {
    const auto m = static_cast<std::size_t>(B.number(k));
    d.bond_pairs[2 * m] = B.i[k];
    d.bond_pairs[2 * m + 1] = B.j[k];
    d.bond_type[m] = B.type[k];
  }
  d.type_names = type_names(sim);
  for (const Geometry& g : sim.geometries) {
    if (g.kind != Geometry::Mesh) continue;
    output::StaticData::Mesh m;
    m.name = g.name;
    for (const Vec3& v : g.mesh->vertices) m.vertices.insert(m.vertices.end(), {v.x, v.y, v.z});
    for (std::size_t k = 0; k < g.mesh->size(); ++k) {
      for (int a = 0; a < 3; ++a) m.triangles.push_back(g.mesh->triangles[k][a]);
      m.area.push_back(g.mesh->area(k));
    }
    m.moving = g.motion.moves();
    d.meshes.push_back(std::move(m));
  }
  return d;
}

void write_frame(output::ResultWriter& w, Simulation& sim) {
  ParticleStore& P = sim.particles;
  P.to_host();
  sim.bonds.to_host();
  const Index n = P.size();
  std::vector<double> pos(3 * n), quat(4 * n), vel(3 * n), ang(3 * n), force(3 * n);
  for (Index k = 0; k < n; ++k) {
    for (int d = 0; d < 3; ++d) {
      pos[3 * k + d] = P.x[k][d];
      vel[3 * k + d] = P.v[k][d];
      ang[3 * k + d] = P.w[k][d];
      force[3 * k + d] = P.f[k][d];
    }
    const Quat q = P.q[k];
    quat[4 * k] = q.w; quat[4 * k + 1] = q.x; quat[4 * k + 2] = q.y; quat[4 * k + 3] = q.z;
  }
  std::vector<std::uint8_t> intact(static_cast<std::size_t>(sim.bonds.size()));
  for (Index k = 0; k < sim.bonds.size(); ++k)
    intact[static_cast<std::size_t>(sim.bonds.number(k))] = sim.bonds.status[k] == kernels::kBondIntact ? 1 : 0;
  output::Frame f;
  f.step = sim.step_count();
  f.time = sim.time();
  f.position = pos.data();
  f.quaternion = quat.data();
  f.velocity = vel.data();
  f.angular_velocity = ang.data();
  f.bond_intact = intact.empty() ? nullptr : intact.data();
  f.extra.emplace_back("force", std::move(force));
  // the meshes: where they are and each triangle's load of the last step
  std::vector<std::vector<double>> where;
  for (std::size_t g = 0; g < sim.geometries.size(); ++g) {
    const Geometry& geo = sim.geometries[g];
    if (geo.kind != Geometry::Mesh) continue;
    output::Frame::Mesh m;
    sim.triangle_loads(static_cast<int>(g), m.normal_load, m.shear_load);
    if (geo.motion.moves()) {
      const Pose p = geo.motion.pose(sim.time(), sim.servo(static_cast<int>(g)));
      std::vector<double> xyz;
      for (const Vec3& v : geo.mesh->vertices) {
        const Vec3 x = p.apply(v);
        xyz.insert(xyz.end(), {x.x, x.y, x.z});
      }
      where.push_back(std::move(xyz));
      m.vertices = where.back().data();
    }
    f.meshes.push_back(std::move(m));
  }
  w.write_frame(f);
}

output::RunInfo run_info(const Deck& deck, std::uint64_t seed) {
  output::RunInfo r;
  r.culm_version = std::string(CULM_VERSION) + " (" + git_hash() + ")";
  r.backend = backend::name();
  r.threads = backend::concurrency();
  r.seed = seed;
  r.deck = deck.text();
  return r;
}

void SeriesRecorder::sample(Simulation& sim) {
  time.push_back(sim.time());
  for (std::size_t g = 0; g < sim.geometries.size(); ++g) {
    const Vec3 f = sim.geometry_force(static_cast<int>(g));
    const std::string& nm = sim.geometries[g].name;
    values[nm + "_force_x"].push_back(f.x);
    values[nm + "_force_y"].push_back(f.y);
    values[nm + "_force_z"].push_back(f.z);
    const Geometry& geo = sim.geometries[g];
    if (geo.kind != Geometry::Mesh) continue;
    const Vec3 t = sim.geometry_torque(static_cast<int>(g));
    values[nm + "_torque_x"].push_back(t.x);
    values[nm + "_torque_y"].push_back(t.y);
    values[nm + "_torque_z"].push_back(t.z);
    if (geo.motion.servo) {
      const ServoState& sv = sim.servo(static_cast<int>(g));
      values[nm + "_servo_position"].push_back(sv.position);
      values[nm + "_servo_force"].push_back(sv.force);
      values[nm + "_servo_target"].push_back(geo.motion.servo_spec.target);
    }
  }
  if (sim.bonds.size() > 0) {
    Index intact, ten, sh;
    sim.bonds.count(intact, ten, sh);
    values["bonds_broken_tension"].push_back(static_cast<double>(ten));
    values["bonds_broken_shear"].push_back(static_cast<double>(sh));
  }
  values["kinetic_energy"].push_back(sim.kinetic_energy());
}

void SeriesRecorder::write(output::ResultWriter& w) const {
  for (const auto& kv : values) w.write_series(kv.first, time, kv.second);
}

void SeriesRecorder::save(ProtocolState& ps, const std::string& key) const {
  ps.reals[key + ".time"] = time;
  std::vector<std::string> names;
  for (const auto& kv : values) {
    ps.reals[key + ".value." + std::to_string(names.size())] = kv.second;
    names.push_back(kv.first);
  }
  ps.texts[key + ".names"] = names;
}

void SeriesRecorder::load(const ProtocolState& ps, const std::string& key) {
  time = ps.reals_of(key + ".time");
  values.clear();
  const std::vector<std::string>& names = ps.texts_of(key + ".names");
  for (std::size_t k = 0; k < names.size(); ++k) values[names[k]] = ps.reals_of(key + ".value." + std::to_string(k));
}

long run_seed(const RunOptions& opt) {
  if (opt.seed >= 0 || opt.checkpoint.restart.empty()) return opt.seed;
  return static_cast<long>(read_checkpoint_header(opt.checkpoint.restart).seed);
}

std::unique_ptr<output::ResultWriter> open_output(const PhysicsSetup& ps, const RunOptions& opt, const Checkpointer& ck,
                                                  const Deck& deck, Simulation& sim) {
  if (!opt.write_output || !ps.output_enabled) return nullptr;
  if (ck.restarting() && ck.output_state().segments() > 0) {
    auto w = std::make_unique<output::ResultWriter>(output::ResultWriter::resume(opt.out_dir, ck.output_state()));
    w->set_frames(ps.output_compression, ps.output_frames);
    return w;
  }
  auto w = std::make_unique<output::ResultWriter>(opt.out_dir, run_info(deck, ps.seed), static_data(sim));
  w->set_frames(ps.output_compression, ps.output_frames);
  // a restart whose run wrote no output has its frames from here on
  if (!ck.restarting()) write_frame(*w, sim);
  return w;
}

Json checkpoint_json(const CheckpointCost& c) {
  Json j;
  j.num("written", c.written).num("seconds", c.seconds).num("bytes", static_cast<double>(c.bytes));
  return j;
}

void initialize_from_deck(Deck& deck, Simulation& sim) {
  try {
    sim.initialize();
  } catch (const std::invalid_argument& e) {
    Section root(deck, deck.root, "");
    Section s = root.sub("simulation");
    s.fail(sim.settings.dt > 0 ? "dt" : "dt_fraction", e.what());
  }
}

std::int64_t frame_every(double interval, double dt) {
  return std::max<std::int64_t>(1, std::llround(std::min(1e15, interval / dt)));
}

limits::RunLength run_length(const PhysicsSetup& setup) {
  std::ostringstream os;
  os << "simulation.duration = " << setup.duration << " s";
  return {setup.duration, "simulation.duration", os.str()};
}

RunSummary run_scene(Deck& deck, const RunOptions& opt) {
  Simulation sim;
  PhysicsSetup setup;
  // --seed (or a restart's seed) is written into the deck before the scene is made: the
  // blocks' jitter is drawn from it and the stored deck repeats the run
  const long seed = run_seed(opt);
  apply_seed(deck, seed);
  build_scene(deck, sim, setup);
  limits::check_run(deck, sim, run_length(setup), setup.velocity_keys);
  Checkpointer ck(opt.checkpoint, opt.out_dir, "run", deck, setup.seed, opt.write_output && setup.output_enabled,
                  opt.quiet);
  SeriesRecorder series;
  if (ck.restarting()) series.load(ck.restore(sim), "series");
  else initialize_from_deck(deck, sim);
  const std::int64_t nsteps = static_cast<std::int64_t>(std::llround(setup.duration / sim.dt()));
  const std::int64_t every = setup.output_interval > 0 ? frame_every(setup.output_interval, sim.dt())
                                                       : std::max<std::int64_t>(1, nsteps);
  std::unique_ptr<output::ResultWriter> w = open_output(setup, opt, ck, deck, sim);
  ck.writer = w.get();
  ck.protocol_state = [&](ProtocolState& ps) { series.save(ps, "series"); };
  const std::int64_t series_every = std::max<std::int64_t>(1, every / 10);
  Progress progress(nsteps, !opt.quiet, "run");
  const double t0 = wall_time();
  const std::int64_t s0 = sim.step_count();
  // a restart first ends the advance its checkpoint interrupted
  std::int64_t pending = ck.take_pending_end();
  for (std::int64_t s = s0; pending >= 0 || s < nsteps;) {
    // the steps up to the next one after which the series or a frame reads the particles,
    // in one call: those before it let the next one begin in their last pass, and the
    // sweep takes them in one go
    const auto next_multiple = [s](std::int64_t k) { return (s / k + 1) * k; };
    std::int64_t next = std::min(nsteps, next_multiple(series_every));
    if (w) next = std::min(next, next_multiple(every));
    if (pending >= 0) next = pending;
    pending = -1;
    ck.advance(sim, next - s, true);
    s = next;
    if (s % series_every == 0 || s == nsteps) series.sample(sim);
    if (w && (s % every == 0 || s == nsteps)) write_frame(*w, sim);
    progress.update(s);
  }
  const double wall = wall_time() - t0;
  progress.finish();
  RunSummary r;
  r.steps = nsteps;
  r.sim_time = sim.time();
  r.dt = sim.dt();
  r.wall_s = wall;
  fill_run_stats(sim, r);
  r.element_steps_per_s = wall > 0 ? static_cast<double>(r.elements) * (nsteps - s0) / wall : 0;
  if (w) {
    series.write(*w);
    w->commit();
    r.result = opt.out_dir / "result.h5";
  }
  ck.finish();
  r.checkpoints = CheckpointCost::of(ck);
  return r;
}

Json phase_json(const Simulation::PhaseTimes& t, Index rebuilds, Index shifts, const Simulation::Split& split) {
  Json j;
  j.num("integrate_s", t.integrate).num("neighbours_s", t.neighbours).num("pairs_s", t.pairs)
      .num("bonds_s", t.bonds).num("finish_s", t.finish).num("sweep_s", t.sweep).num("neighbour_builds", rebuilds)
      .num("neighbour_shifts", shifts);
  if (!split.pairs.empty() || !split.bonds.empty() || !split.finish.empty() || !split.sweep.empty()) {
    Json s;
    if (!split.pairs.empty()) s.nums("pairs", split.pairs);
    if (!split.bonds.empty()) s.nums("bonds", split.bonds);
    if (!split.finish.empty()) s.nums("finish", split.finish);
    if (!split.sweep.empty()) s.nums("sweep", split.sweep);
    j.obj("split", s);
  }
  return j;
}

}  // namespace culm
