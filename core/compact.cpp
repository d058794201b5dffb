#include "core/compact.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/bend.hpp"

namespace culm {
using namespace math;

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kParallel = 1e-9;   ///< |cos| within this of 0 or 1: perpendicular or parallel

/// The plunger's displacement along the axis at time t (a plane's, or a mesh's translation).
double plunger_travel(const Simulation& sim, const CompactionSpec& c, double t) {
  const Geometry& g = sim.geometries[static_cast<std::size_t>(c.plunger_g)];
  if (g.kind == Geometry::Mesh) return dot(g.motion.pose(t, ServoState{}).s, c.axis);
  return dot(g.displacement(t), c.axis);
}

/// From time t on the plunger moves at `speed` along the axis (negative: back out). A
/// mesh's running segment ends at t and a new one begins there; the servo's calls (`servo`,
/// one a step) replace the servo's own segment instead, so that a mesh keeps its build's
/// segment, one of the servo and one a phase after it.
void move_plunger(Simulation& sim, const CompactionSpec& c, double t, double speed, bool servo = false) {
  Geometry& g = sim.geometries[static_cast<std::size_t>(c.plunger_g)];
  if (g.kind != Geometry::Mesh) {
    g.retarget(t, speed * c.axis);
    return;
  }
  g.motion.steer(t, speed * c.axis, servo && g.motion.segments.size() >= 2);
}
}  // namespace

bool is_compaction_deck(const Deck& deck) { return deck.find("compaction") != nullptr; }

void build_compaction(Deck& deck, Simulation& sim, PhysicsSetup& setup, CompactionSpec& c, long seed_override) {
  apply_seed(deck, seed_override);
  build_scene(deck, sim, setup);
  Section root(deck, deck.root, "");
  Section s = root.sub("compaction");
  c.plunger = s.text("plunger");
  for (std::size_t g = 0; g < sim.geometries.size(); ++g)
    if (sim.geometries[g].name == c.plunger) c.plunger_g = static_cast<int>(g);
  if (c.plunger_g < 0) s.fail("plunger", "the name of a [[planes]] or [[meshes]] entry (no geometry is named \"" + c.plunger + "\")");
  Geometry& P = sim.geometries[static_cast<std::size_t>(c.plunger_g)];
  if (P.kind == Geometry::Roller) s.fail("plunger", "a plane or a mesh, not a roller");
  if (P.kind == Geometry::Plane) {
    if (norm(P.velocity) > 0) s.fail("plunger", "a plane at rest in the deck (the compaction moves it): \"" + c.plunger + "\" has a velocity");
    c.axis = unit(P.dir);
    c.face_at = dot(P.origin, c.axis);
  } else {
    if (P.motion.moves()) s.fail("plunger", "a mesh without motion of its own (the compaction moves it): \"" + c.plunger + "\" has one");
    const Vec3 a = s.vec3("axis");
    if (!(norm(a) > 0)) s.fail("axis", "expected a non-zero direction of the plunger's travel");
    c.axis = unit(a);
    c.face_at = -1e300;
    for (const Vec3& v : P.mesh->vertices) c.face_at = std::max(c.face_at, dot(v, c.axis));
  }
  c.servo = s.text("mode", "speed", {"speed", "servo"}) == "servo";
  c.speed = s.number("speed", c.speed, Range::positive());
  c.density = s.number("density", c.density, Range::nonnegative());
  c.pressure = s.number("pressure", 0.0, Range::nonnegative());
  if (c.servo && !(c.pressure > 0)) s.fail("pressure", "a target pressure > 0 (Pa) for mode = \"servo\"");
  if (!(c.density > 0) && !(c.pressure > 0)) s.fail("density", "a target: density > 0 (kg/m3) or pressure > 0 (Pa)");
  c.gain = s.number("gain", c.gain, Range::positive());
  c.tolerance = s.number("tolerance", c.tolerance, Range::open(0, 1));
  c.settle_time = s.number("settle_time", c.settle_time, Range::nonnegative());
  c.hold_time = s.number("hold_time", c.hold_time, Range::nonnegative());
  c.retract_speed = s.number("retract_speed", c.speed, Range::nonnegative());
  c.contact_pressure = s.number("contact_pressure", c.contact_pressure, Range::positive());
  c.sample_interval = s.number("sample_interval", 0.0, Range::nonnegative());
  c.profile_bins = static_cast<int>(s.integer("profile_bins", c.profile_bins, 1, 100000));
  const bool area_given = s.has("area");
  const double area = s.number("area", 0.0, Range::positive());
  s.done();

  // the chamber: every other geometry; its floor the nearest beyond the plunger's face
  // facing it, its sides the planes along the axis
  const Vec3 a = c.axis;
  double floor_at = 1e300;
  std::vector<int> sides;
  for (std::size_t g = 0; g < sim.geometries.size(); ++g) {
    if (static_cast<int>(g) == c.plunger_g) continue;
    const Geometry& W = sim.geometries[g];
    c.walls.push_back(static_cast<int>(g));
    c.wall_width.push_back(0.0);
    int role = 2;
    double level = -1e300;
    if (W.kind == Geometry::Plane) {
      const Vec3 n = unit(W.dir);
      if (std::fabs(dot(n, a) + 1) < kParallel) { role = 1; level = dot(W.origin, a); }
      else if (std::fabs(dot(n, a)) < kParallel) { role = 0; sides.push_back(static_cast<int>(c.walls.size()) - 1); }
    } else if (W.kind == Geometry::Mesh) {
      for (const Vec3& v : W.mesh->vertices) level = std::max(level, dot(v, a));
    }
    if (level > c.face_at && level < floor_at) floor_at = level;
    c.wall_role.push_back(role);
  }
  if (!(floor_at < 1e300))
    s.fail("plunger", "a chamber with a floor: a plane facing the plunger, or a mesh reaching beyond its face along the axis");
  c.floor_at = floor_at;
  for (std::size_t w = 0; w < c.walls.size(); ++w)
    if (c.wall_role[w] == 1 && std::fabs(dot(sim.geometries[c.walls[w]].origin, a) - floor_at) > 1e-12 * (1 + std::fabs(floor_at)))
      c.wall_role[w] = 2;   // a plane facing the plunger beyond the floor
  // the sides' widths: two planes with opposed normals along e bound the chamber across e,
  // and a side facing e' is as wide as the chamber is across a x e'
  std::vector<std::pair<Vec3, double>> across;   // direction, distance
  for (int i : sides)
    for (int j : sides) {
      const Geometry &A = sim.geometries[c.walls[i]], &B = sim.geometries[c.walls[j]];
      const Vec3 na = unit(A.dir), nb = unit(B.dir);
      if (i < j && std::fabs(dot(na, nb) + 1) < kParallel && dot(B.origin - A.origin, na) > 0)
        across.push_back({na, dot(B.origin - A.origin, na)});
      if (i < j && std::fabs(dot(na, nb) + 1) < kParallel && dot(A.origin - B.origin, nb) > 0 && dot(B.origin - A.origin, na) <= 0)
        across.push_back({nb, dot(A.origin - B.origin, nb)});
    }
  double box_area = 0;
  for (std::size_t p = 0; p < across.size(); ++p)
    for (std::size_t q = p + 1; q < across.size(); ++q)
      if (std::fabs(dot(across[p].first, across[q].first)) < kParallel && box_area == 0)
        box_area = across[p].second * across[q].second;
  for (int i : sides) {
    const Vec3 e = unit(cross(a, unit(sim.geometries[c.walls[i]].dir)));
    for (const auto& ac : across)
      if (std::fabs(std::fabs(dot(ac.first, e)) - 1) < kParallel) c.wall_width[i] = ac.second;
  }
  if (area_given) c.area = area;
  else if (box_area > 0) c.area = box_area;
  else
    deck.fail_at("compaction.plunger", "a chamber whose side walls are two pairs of opposed [[planes]] along the plunger's "
                                       "axis, or compaction.area: its cross-section (m2)");
  // the mass in the chamber: the elements whose centres lie between the face and the floor
  const ParticleStore& X = sim.particles;
  for (Index k = 0; k < X.size(); ++k) {
    const double z = dot(X.x[k], a);
    if (z > c.face_at && z < c.floor_at) c.mass += X.mass[k];
  }
  // a fill too large for `culm check` to place (PhysicsSetup::fill_sampled) counts with its
  // estimated mass in place of its sample's: its region is the chamber's, as the sample's is
  for (std::size_t f = 0; f < setup.fills.size(); ++f)
    if (setup.fill_sampled[f]) c.mass += setup.fill_estimates[f].mass - setup.fills[f].mass;
  if (!(c.mass > 0)) deck.fail_at("compaction.plunger", "particles between the plunger's face and the chamber's floor: none lies there");
  const double h0 = c.floor_at - c.face_at, rho0 = c.mass / (c.area * h0);
  if (c.density > 0 && c.density <= rho0) {
    std::ostringstream os;
    os << "a target above the bulk density at the start, " << rho0 << " kg/m3 (" << c.mass << " kg in " << c.area * h0 << " m3)";
    deck.fail_at("compaction.density", os.str());
  }
  // the plunger moves in from settle_time on (the servo sets its speed after each step)
  if (P.kind == Geometry::Plane) {
    P.velocity = c.speed * a;
    P.move_start = c.settle_time;
  } else {
    MotionSegment seg;
    seg.start = c.settle_time;
    seg.velocity = c.speed * a;
    seg.origin = P.reference;
    P.motion.segments.push_back(seg);
    P.motion.prepare();
  }
  setup.velocity_keys[static_cast<std::size_t>(c.plunger_g)] = "compaction.speed";
}

double compaction_length(const CompactionSpec& c) {
  const double h0 = c.floor_at - c.face_at;
  const double travel = c.density > 0 ? h0 - c.mass / (c.area * c.density) : 0.5 * h0;
  return c.settle_time + travel / c.speed + c.hold_time + (c.retract_speed > 0 ? 0.1 * travel / c.retract_speed : 0.0);
}

std::string compaction_summary(const CompactionSpec& c) {
  const double h0 = c.floor_at - c.face_at;
  std::ostringstream os;
  os.precision(6);
  os << "compaction: plunger " << c.plunger << " along (" << c.axis.x << ", " << c.axis.y << ", " << c.axis.z << "), "
     << (c.servo ? "servo" : "speed") << " " << c.speed << " m/s; " << c.mass << " kg in " << c.area << " m2 x " << h0
     << " m: " << c.mass / (c.area * h0) << " kg/m3 at the start\n";
  if (c.density > 0)
    os << "  to " << c.density << " kg/m3 at a height of " << c.mass / (c.area * c.density) << " m\n";
  if (c.pressure > 0) os << "  to " << c.pressure << " Pa on the plunger\n";
  os << "  expected length: " << compaction_length(c) << " s (settle, compress, hold " << c.hold_time
     << " s, retract); simulation.duration is its limit\n";
  return os.str();
}

void fit_power_law(const std::vector<double>& rho, const std::vector<double>& p, double& a, double& b) {
  double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (std::size_t k = 0; k < rho.size(); ++k) {
    if (!(p[k] > 0) || !(rho[k] > 0)) continue;
    const double x = std::log(rho[k]), y = std::log(p[k]);
    n += 1; sx += x; sy += y; sxx += x * x; sxy += x * y;
  }
  a = b = kNaN;
  const double d = n * sxx - sx * sx;
  if (n < 2 || !(std::fabs(d) > 0)) return;
  b = (n * sxy - sx * sy) / d;
  a = std::exp((sy - b * sx) / n);
}

void fit_maxwell(const std::vector<double>& t, const std::vector<double>& p, double& tau, double& p_inf) {
  tau = 0;
  p_inf = kNaN;
  const std::size_t n = t.size();
  if (n < 3 || !(t.back() > t.front())) return;
  // for a given tau the model is linear in (P_inf, P0 - P_inf): its least-squares error
  const auto sse = [&](double tt, double& c0, double& c1) {
    double s1 = 0, se = 0, see = 0, sp = 0, sep = 0;
    for (std::size_t k = 0; k < n; ++k) {
      const double e = std::exp(-(t[k] - t.front()) / tt);
      s1 += 1; se += e; see += e * e; sp += p[k]; sep += e * p[k];
    }
    const double d = s1 * see - se * se;
    if (!(std::fabs(d) > 1e-300)) { c0 = sp / s1; c1 = 0; }
    else { c0 = (see * sp - se * sep) / d; c1 = (s1 * sep - se * sp) / d; }
    // a pressure does not relax below zero: where the free fit's P_inf is negative, P_inf = 0
    if (c0 < 0) { c0 = 0; c1 = see > 0 ? sep / see : 0; }
    double r = 0;
    for (std::size_t k = 0; k < n; ++k) {
      const double m = c0 + c1 * std::exp(-(t[k] - t.front()) / tt) - p[k];
      r += m * m;
    }
    return r;
  };
  const double span = t.back() - t.front();
  double lo = std::log(span * 1e-3), hi = std::log(span * 1e1), c0, c1;
  const double g = 0.5 * (std::sqrt(5.0) - 1);
  for (int it = 0; it < 100; ++it) {
    const double x1 = hi - g * (hi - lo), x2 = lo + g * (hi - lo);
    if (sse(std::exp(x1), c0, c1) < sse(std::exp(x2), c0, c1)) hi = x2;
    else lo = x1;
  }
  const double tt = std::exp(0.5 * (lo + hi));
  sse(tt, c0, c1);
  // a curve that does not decay (c1 <= 0) has no relaxation time
  if (!(c1 > 0)) return;
  tau = tt;
  p_inf = c0;
}

CompactResult run_compaction(Deck& deck, const RunOptions& opt) {
  if (opt.checkpoint.on())
    throw std::invalid_argument(deck.file + ": a compaction writes and continues no checkpoints (its plunger's state is "
                                            "not kept in them): run it without --checkpoint-every, --checkpoint-at, --restart");
  Simulation sim;
  PhysicsSetup setup;
  CompactionSpec c;
  build_compaction(deck, sim, setup, c, opt.seed);
  limits::check_run(deck, sim, run_length(setup), setup.velocity_keys);
  initialize_from_deck(deck, sim);
  const double dt = sim.dt();
  const std::int64_t nsteps = static_cast<std::int64_t>(std::llround(setup.duration / dt));
  const double h0 = c.floor_at - c.face_at;
  const double nominal = compaction_length(c);
  const std::int64_t sample_every =
      c.sample_interval > 0 ? std::max<std::int64_t>(1, std::llround(c.sample_interval / dt))
                            : std::max<std::int64_t>(1, std::llround(nominal / dt / 2000));
  const std::int64_t out_every = frame_every(setup.output_interval > 0 ? setup.output_interval : nominal / 24.0, dt);
  const bool write = opt.write_output && setup.output_enabled;
  Checkpointer ck(opt.checkpoint, opt.out_dir, "compact", deck, setup.seed, write, opt.quiet);
  std::unique_ptr<output::ResultWriter> w = open_output(setup, opt, ck, deck, sim);
  if (w)
    for (const char* f : {"compaction.csv", "profile.csv"}) {
      std::error_code ec;
      std::filesystem::remove(opt.out_dir / f, ec);
    }

  CompactResult r;
  r.mass_kg = c.mass;
  r.area_m2 = c.area;
  r.initial_height_m = h0;
  for (int g : c.walls) r.wall_names.push_back(sim.geometries[static_cast<std::size_t>(g)].name);
  const std::size_t nw = c.walls.size();
  const auto names = type_names(sim);
  const int T = sim.tables.ntypes();

  // the observer's state: the phase, the sums over the current sample, the work
  int phase = c.settle_time > 0 ? 0 : 1;
  bool done = false, contact = false, profile_due = false;
  double t_hold = 0, work = 0, prev = plunger_travel(sim, c, sim.time());
  double sum_p = 0;
  std::vector<double> sum_wp(nw, 0.0), sum_wf(nw, 0.0);
  std::int64_t nsum = 0;
  MeshMotion servo;   // the servo law of the meshes (core/mesh.hpp), on the plunger
  servo.servo_spec = ServoSpec{c.axis, c.pressure * c.area, c.speed, c.gain, 0.0, 0.0};
  ServoState sv;
  const auto height = [&](double t) { return c.floor_at - (c.face_at + plunger_travel(sim, c, t)); };
  const auto wall_load = [&](std::size_t k, double h, double& force, double& pressure) {
    const Geometry& W = sim.geometries[static_cast<std::size_t>(c.walls[k])];
    const Vec3 F = sim.geometry_force(c.walls[k]);
    force = W.kind == Geometry::Plane ? -dot(F, unit(W.dir)) : norm(F);
    const double A = c.wall_role[k] == 1 ? c.area : c.wall_width[k] > 0 ? c.wall_width[k] * h : kNaN;
    pressure = force / A;
  };
  const auto observe = [&]() {
    const double t = sim.time();
    const double F = -dot(sim.geometry_force(c.plunger_g), c.axis), p = F / c.area;
    const double d = plunger_travel(sim, c, t);
    if (phase == 1) work += F * (d - prev);
    prev = d;
    const double h = height(t);
    sum_p += p;
    for (std::size_t k = 0; k < nw; ++k) {
      double f, q;
      wall_load(k, h, f, q);
      sum_wf[k] += f;
      sum_wp[k] += q;
    }
    ++nsum;
    if (done) return true;
    if (phase == 0 && t >= c.settle_time) phase = 1;
    if (phase == 1) {
      if (!contact && p > c.contact_pressure) {
        contact = true;
        r.contact_height_m = h;
      }
      const double rho = c.mass / (c.area * h);
      const bool reached = (c.density > 0 && rho >= c.density) ||
                           (c.pressure > 0 && contact &&
                            (c.servo ? std::fabs(p - c.pressure) <= c.tolerance * c.pressure : p >= c.pressure));
      if (reached) {
        phase = 2;
        t_hold = t;
        r.reached = true;
        r.compacted_height_m = h;
        r.density_reached = rho;
        profile_due = true;
        move_plunger(sim, c, t, 0.0);
      } else if (c.servo && t >= c.settle_time) {
        servo.servo_step(sv, sim.geometry_force(c.plunger_g), dt);
        move_plunger(sim, c, t, sv.speed, true);
      }
    } else if (phase == 2 && t >= t_hold + c.hold_time) {
      if (c.retract_speed > 0) {
        phase = 3;
        move_plunger(sim, c, t, -c.retract_speed);
      } else {
        done = true;
      }
    } else if (phase == 3 && (p <= c.contact_pressure || h >= h0)) {
      r.release_height_m = h;
      done = true;
      move_plunger(sim, c, t, 0.0);
    }
    return true;
  };
  const auto profile = [&](std::vector<double>& out) {
    const int nb = c.profile_bins;
    const double h = height(sim.time()), dz = h / nb;
    out.assign(static_cast<std::size_t>(nb), 0.0);
    r.profile_at.resize(static_cast<std::size_t>(nb));
    for (int b = 0; b < nb; ++b) r.profile_at[b] = (b + 0.5) * dz;
    sim.particles.to_host();
    const ParticleStore& X = sim.particles;
    for (Index k = 0; k < X.size(); ++k) {
      const double z = c.floor_at - dot(X.x[k], c.axis);
      if (!(z >= 0 && z < h)) continue;
      out[static_cast<std::size_t>(std::min<long>(nb - 1, static_cast<long>(z / dz)))] += X.mass[k];
    }
    for (double& v : out) v /= c.area * dz;
  };
  SeriesRecorder series;
  Progress progress(static_cast<std::int64_t>(std::llround(std::min(setup.duration, nominal) / dt)), !opt.quiet, "compact");
  const double t0 = wall_time();
  std::int64_t s = sim.step_count();
  const std::int64_t s0 = s;
  while (s < nsteps) {
    const auto next_multiple = [s](std::int64_t k) { return (s / k + 1) * k; };
    std::int64_t next = std::min(nsteps, next_multiple(sample_every));
    if (w) next = std::min(next, next_multiple(out_every));
    sim.advance(next - s, true, observe);
    s = next;
    // the sample: the averages over its steps, the state at its end
    CompactionSample cs;
    cs.time = sim.time();
    cs.phase = done ? 4 : phase;
    cs.height = height(cs.time);
    cs.density = c.mass / (c.area * cs.height);
    const double inv = nsum > 0 ? 1.0 / static_cast<double>(nsum) : 0.0;
    cs.pressure = sum_p * inv;
    for (std::size_t k = 0; k < nw; ++k) {
      cs.wall_pressure.push_back(sum_wp[k] * inv);
      cs.wall_force.push_back(sum_wf[k] * inv);
    }
    sum_p = 0;
    std::fill(sum_wp.begin(), sum_wp.end(), 0.0);
    std::fill(sum_wf.begin(), sum_wf.end(), 0.0);
    nsum = 0;
    cs.work = work;
    cs.kinetic = sim.kinetic_energy();
    if (sim.bonds.size() > 0) {
      // by bond type index, then named (every pair with bonds, broken or not)
      sim.bonds.status.to_host();
      sim.bonds.type.to_host();   // the slots move at neighbour builds (bond ordering)
      std::vector<Index> broken(static_cast<std::size_t>(T) * T, 0), present(broken.size(), 0);
      for (Index k = 0; k < sim.bonds.size(); ++k) {
        const auto bt = static_cast<std::size_t>(sim.bonds.type[k]);
        present[bt] = 1;
        if (sim.bonds.status[k] != kernels::kBondIntact) broken[bt]++;
      }
      for (std::size_t bt = 0; bt < broken.size(); ++bt)
        if (present[bt]) cs.broken[bond_pair_name(names, T, static_cast<int>(bt))] = static_cast<double>(broken[bt]);
    }
    r.samples.push_back(std::move(cs));
    series.sample(sim);
    if (profile_due) {
      profile(r.profile_peak);
      profile_due = false;
    }
    if (w && (s % out_every == 0 || s == nsteps || done)) write_frame(*w, sim);
    progress.update(s);
    if (done) break;
  }
  const double wall = wall_time() - t0;
  progress.finish();
  profile(r.profile_end);
  if (r.profile_peak.empty()) r.profile_peak = r.profile_end;

  // the curve's numbers
  std::vector<double> rho, pr, th, ph;
  const CompactionSample* peak = nullptr;
  for (const CompactionSample& cs : r.samples) {
    if ((cs.phase == 1 || cs.phase == 2) && (!peak || cs.pressure > peak->pressure)) peak = &cs;
    if (cs.phase == 1 && cs.pressure > c.contact_pressure) { rho.push_back(cs.density); pr.push_back(cs.pressure); }
    if (cs.phase == 2) { th.push_back(cs.time); ph.push_back(cs.pressure); }
  }
  if (peak) {
    r.peak_pressure_Pa = peak->pressure;
    double side = 0;
    int nside = 0;
    for (std::size_t k = 0; k < nw; ++k) {
      if (c.wall_role[k] == 0 && c.wall_width[k] > 0) { side += peak->wall_pressure[k]; ++nside; }
      if (c.wall_role[k] == 1 && peak->pressure > 0) r.floor_ratio = peak->wall_pressure[k] / peak->pressure;
    }
    if (nside > 0 && peak->pressure > 0) r.wall_ratio = side / nside / peak->pressure;
  }
  if (!r.reached) {
    for (const CompactionSample& cs : r.samples) r.density_reached = std::max(r.density_reached, cs.density);
    if (!opt.quiet)
      std::fprintf(stderr, "culm: the compaction did not reach its target in simulation.duration = %g s (%.4g kg/m3, %.4g Pa)\n",
                   setup.duration, r.density_reached, r.peak_pressure_Pa);
  }
  if (!ph.empty() && r.peak_pressure_Pa > 0) r.relaxation_ratio = ph.back() / r.peak_pressure_Pa;
  fit_maxwell(th, ph, r.maxwell_time_s, r.relaxed_pressure_Pa);
  fit_power_law(rho, pr, r.fit_a, r.fit_b);
  if (r.compacted_height_m > 0 && r.release_height_m > 0)
    r.spring_back = (r.release_height_m - r.compacted_height_m) / r.compacted_height_m;
  r.energy_J_per_kg = work / c.mass;
  fill_run_stats(sim, r);
  if (!r.samples.empty())
    for (const auto& kv : r.samples.back().broken) r.broken_by_pair[kv.first] = static_cast<Index>(kv.second);
  r.steps = s - s0;
  r.dt = dt;
  r.wall_s = wall;
  r.element_steps_per_s = wall > 0 ? static_cast<double>(r.elements) * r.steps / wall : 0;
  if (w) {
    // the series in result.h5, the curve and the profile in CSV files (written as .part
    // and renamed before the result is committed: a failed run leaves none)
    series.write(*w);
    std::vector<double> tt, col;
    for (const CompactionSample& cs : r.samples) tt.push_back(cs.time);
    const auto put = [&](const std::string& name, auto get) {
      col.clear();
      for (const CompactionSample& cs : r.samples) col.push_back(get(cs));
      w->write_series(name, tt, col);
    };
    put("compaction_phase", [](const CompactionSample& x) { return static_cast<double>(x.phase); });
    put("compaction_height", [](const CompactionSample& x) { return x.height; });
    put("compaction_density", [](const CompactionSample& x) { return x.density; });
    put("compaction_pressure", [](const CompactionSample& x) { return x.pressure; });
    put("compaction_work", [](const CompactionSample& x) { return x.work; });
    for (std::size_t k = 0; k < nw; ++k)
      put("compaction_" + r.wall_names[k] + "_pressure", [k](const CompactionSample& x) { return x.wall_pressure[k]; });
    for (const auto& kv : r.samples.empty() ? std::map<std::string, double>{} : r.samples.back().broken)
      put("compaction_broken_" + kv.first, [&kv](const CompactionSample& x) {
        const auto it = x.broken.find(kv.first);
        return it == x.broken.end() ? 0.0 : it->second;
      });
    for (const auto& [key, val] : std::vector<std::pair<std::string, double>>{
             {"peak_pressure_Pa", r.peak_pressure_Pa}, {"density_reached", r.density_reached},
             {"relaxation_ratio", r.relaxation_ratio}, {"maxwell_time_s", r.maxwell_time_s},
             {"spring_back", r.spring_back}, {"energy_J_per_kg", r.energy_J_per_kg}})
      w->set_attribute(key, val);
    const auto fmt = [](double v) {
      char b[32];
      std::snprintf(b, sizeof b, "%.10g", v);
      return std::string(b);
    };
    const std::filesystem::path csv = opt.out_dir / "compaction.csv", prof = opt.out_dir / "profile.csv";
    {
      std::ofstream o(csv.string() + ".part", std::ios::trunc);
      o << "time_s,phase,height_m,density_kg_m3,plunger_pressure_Pa";
      for (const std::string& n : r.wall_names) o << ',' << n << "_pressure_Pa";
      for (const std::string& n : r.wall_names) o << ',' << n << "_force_N";
      o << ",work_J,kinetic_energy_J";
      const std::map<std::string, double> last = r.samples.empty() ? std::map<std::string, double>{} : r.samples.back().broken;
      for (const auto& kv : last) o << ",broken_" << kv.first;
      o << '\n';
      for (const CompactionSample& cs : r.samples) {
        o << fmt(cs.time) << ',' << cs.phase << ',' << fmt(cs.height) << ',' << fmt(cs.density) << ',' << fmt(cs.pressure);
        for (double v : cs.wall_pressure) o << ',' << fmt(v);
        for (double v : cs.wall_force) o << ',' << fmt(v);
        o << ',' << fmt(cs.work) << ',' << fmt(cs.kinetic);
        for (const auto& kv : last) {
          const auto it = cs.broken.find(kv.first);
          o << ',' << fmt(it == cs.broken.end() ? 0.0 : it->second);
        }
        o << '\n';
      }
      if (!o) throw std::runtime_error("cannot write " + csv.string() + ".part");
    }
    {
      std::ofstream o(prof.string() + ".part", std::ios::trunc);
      o << "z_m,density_peak_kg_m3,density_end_kg_m3\n";
      for (std::size_t b = 0; b < r.profile_at.size(); ++b)
        o << fmt(r.profile_at[b]) << ',' << fmt(b < r.profile_peak.size() ? r.profile_peak[b] : kNaN) << ','
          << fmt(r.profile_end[b]) << '\n';
      if (!o) throw std::runtime_error("cannot write " + prof.string() + ".part");
    }
    std::filesystem::rename(csv.string() + ".part", csv);
    std::filesystem::rename(prof.string() + ".part", prof);
    w->commit();
    r.result = opt.out_dir / "result.h5";
  }
  return r;
}

Json compact_json(const CompactResult& r) {
  Json j;
  Json bp;
  for (const auto& kv : r.broken_by_pair) bp.num(kv.first, kv.second);
  j.boolean("reached", r.reached).num("peak_pressure_Pa", r.peak_pressure_Pa).num("density_reached", r.density_reached)
      .num("compacted_height_m", r.compacted_height_m).num("initial_height_m", r.initial_height_m)
      .num("contact_height_m", r.contact_height_m).num("mass_kg", r.mass_kg).num("area_m2", r.area_m2)
      .num("relaxation_ratio", r.relaxation_ratio).num("maxwell_time_s", r.maxwell_time_s)
      .num("relaxed_pressure_Pa", r.relaxed_pressure_Pa).num("spring_back", r.spring_back)
      .num("release_height_m", r.release_height_m).num("energy_J_per_kg", r.energy_J_per_kg)
      .num("wall_to_plunger", r.wall_ratio).num("floor_to_plunger", r.floor_ratio).num("power_law_a", r.fit_a)
      .num("power_law_b", r.fit_b).num("elements", r.elements).num("bonds", r.bonds)
      .num("bonds_broken", r.broken_tension + r.broken_shear).num("bonds_broken_tension", r.broken_tension)
      .num("bonds_broken_shear", r.broken_shear).obj("bonds_broken_by_pair", bp).num("samples", r.samples.size())
      .num("kinetic_energy_J", r.kinetic_energy).num("steps", r.steps).num("dt", r.dt).num("wall_s", r.wall_s)
      .num("element_steps_per_s", r.element_steps_per_s).num("bytes", static_cast<double>(r.bytes))
      .obj("phases", phase_json(r.phases, r.rebuilds, r.shifts, r.split)).num("candidate_pairs", r.pairs)
      .num("pairs_touching", r.touching).str("result", r.result.string());
  return j;
}

}  // namespace culm
