#include "core/simulation.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

#include "core/bond_order.hpp"

namespace culm {
using namespace math;
using kernels::ContactParams;

double TimeStepInfo::stable_bound() const { return std::min(rayleigh_min, std::min(bond_min, contact_min)); }

double TimeStepInfo::recommended(double fraction) const {
  double dt = fraction * rayleigh_min;
  // bond oscillator: 0.1 of the two-body period bound 2 sqrt(m*/k) = 0.2 sqrt(m*/k)
  if (bond_min < 1e299) dt = std::min(dt, 0.1 * bond_min);
  // a contact law's oscillator likewise (the linear law)
  if (contact_min < 1e299) dt = std::min(dt, 0.1 * contact_min);
  return dt;
}

TimeStepInfo Simulation::time_step_info() const {
  TimeStepInfo info;
  info.rayleigh_min = 1e300;
  const int T = tables.ntypes();
  std::vector<double> rmin(static_cast<std::size_t>(T), 1e300);
  for (Index k = 0; k < particles.size(); ++k)
    rmin[particles.type[k]] = std::min(rmin[particles.type[k]], particles.radius[k]);
  for (int a = 0; a < T; ++a) {
    if (rmin[a] >= 1e299) continue;
    const Material& m = tables.materials[a];
    const double tr = pi * rmin[a] * std::sqrt(m.density / m.shear_modulus()) / (0.1631 * m.poisson + 0.8766);
    if (tr < info.rayleigh_min) info.rayleigh_type = a;
    info.rayleigh_min = std::min(info.rayleigh_min, tr);
  }
  // the contact laws that bound the step themselves, for the lightest bodies of each pair of
  // types in use (a wall, immovable, with the body's own mass)
  std::vector<double> mmin(static_cast<std::size_t>(T), 1e300);
  for (Index k = 0; k < particles.size(); ++k)
    mmin[particles.type[k]] = std::min(mmin[particles.type[k]], particles.mass[k]);
  const auto take = [&](int w, int a, int b, double ms) {
    const kernels::ContactParams cp = tables.contact_params(w, a, b);
    kernels::visit_law(kernels::ContactLaws{}, cp.law, [&](auto law) {
      const double t = decltype(law)::stable_period(cp.coef, ms);
      if (t < info.contact_min) info.contact_type = a * T + b;
      info.contact_min = std::min(info.contact_min, t);
    });
  };
  for (int w = 0; w < tables.worlds; ++w)
    for (int a = 0; a < T; ++a) {
      if (mmin[a] >= 1e299) continue;
      for (int b = a; b < T; ++b)
        if (mmin[b] < 1e299) take(w, a, b, mmin[a] * mmin[b] / (mmin[a] + mmin[b]));
      for (const Geometry& g : geometries) take(w, a, g.type, mmin[a]);
    }
  for (Index k = 0; k < bonds.size(); ++k) {
    const int i = bonds.i[k], j = bonds.j[k];
    const double ms = particles.mass[i] * particles.mass[j] / (particles.mass[i] + particles.mass[j]);
    const kernels::BondParams& p = bonds.params_of(k);
    const double kn = std::max(p.Sn, p.St) * p.A();
    if (kn > 0 && 2.0 * std::sqrt(ms / kn) < info.bond_min) info.bond_type = bonds.type[k];
    if (kn > 0) info.bond_min = std::min(info.bond_min, 2.0 * std::sqrt(ms / kn));
  }
  return info;
}

bool Simulation::orders_bonds() const {
  return settings.bonded_contacts && settings.bond_reorder && bonds.size() > 1 && bonds.contacts_derived();
}

void Simulation::order_bonds() { culm::order_bonds(bonds, particles); }

bool Simulation::bonds_out_of_order() { return culm::bonds_out_of_order(bonds); }

void Simulation::rebuild_neighbours() {
  particles.to_host();
  const Index n = particles.size();
  if (orders_bonds()) order_bonds();
  // one contact set for every pair where all particles share a type and a world
  uniform_set_ = n > 0 ? static_cast<Index>(tables.idx(particles.world[0], particles.type[0], particles.type[0])) : -1;
  for (Index k = 1; k < n && uniform_set_ >= 0; ++k)
    if (particles.world[k] != particles.world[0] || particles.type[k] != particles.type[0]) uniform_set_ = -1;
  // an intact bond's pair is no candidate: the bond is its only interaction, or the bond
  // kernel computes its contact (bonded_contacts)
  const PairExclusion excluded = PairExclusion::intact_bonds(bonds, n);
  rebuild_due_ = false;
  bool capsules = false;
  for (Index k = 0; k < n; ++k) capsules = capsules || particles.hl[k] > 0;
  const CellGrid grid(particles, skin_);
  const CandidateRows rows = CandidateList::find(particles, grid, skin_, excluded, capsules);

  const int threads = backend::concurrency();
  // the rest in two parts that touch different members, side by side where there are
  // threads (host loops): the pairs and their carried-over history, the axis end points and
  // the wall candidates; the load lists and the sweep's plan
  const auto pairs_part = [&]() {
    std::vector<Vec3> history = pairs_.carried_history(rows, n);
    if (handover_due_) {
      CandidateList::take_bond_history(bonds, rows, history);
      handover_due_ = false;
    }
    pairs_.assign(rows, history, capsules);
    refs_.reset(particles);
    walls_.build_candidates(geometries, time_, particles, grid, skin_);
  };
  const auto loads_part = [&]() {
    loads_.build(n, rows, bonds);
    sweep_plan_.plan(n, rows.off, rows.si, rows.sj, bonds, threads, sweep_stretches);
  };
  backend::host_both(threads > 1 && n >= backend::kParallelMin, pairs_part, loads_part);
  ++rebuilds_;
}

bool Simulation::shift_references(double geometry_moved) {
  if (!refs_.shift(particles, skin_, geometry_moved)) return false;
  ++shifts_;
  return true;
}

BondIndex Simulation::add_bond(int a, int b) {
  const ParticleStore& P = particles;
  const Vec3 ax = kernels::particle_axis(P.q[a]), bx = kernels::particle_axis(P.q[b]);
  const kernels::Segment sa = kernels::capsule_segment(P.x[a], ax, P.hl[a]);
  const kernels::Segment sb = kernels::capsule_segment(P.x[b], bx, P.hl[b]);
  const kernels::SegmentParams sp = kernels::closest_segment_params(sa.P, sa.d, sb.P, sb.d);
  const int ta = P.type[a], tb = P.type[b];
  BondPairParams bp = tables.bond[tables.idx(P.world[a], ta, tb)];
  if (!bond_scale.empty()) {
    const double f = 0.5 * (bond_scale[static_cast<std::size_t>(a)] + bond_scale[static_cast<std::size_t>(b)]);
    bp.normal_stiffness *= f;
    bp.shear_stiffness *= f;
  }
  // the disk radius from the smaller cap radius, or contact radius (docs/fidelity.md), and
  // the reach of a bond that acts while the contact radii overlap
  const BondModel& bm = settings.bond_model;
  const double fc = bm.contact_radius_factor;
  const double rmin = bm.disk_contact_radius ? fc * std::min(P.radius[a], P.radius[b]) : std::min(P.radius[a], P.radius[b]);
  const kernels::BondParams kp =
      kernels::make_bond_params(bp.normal_stiffness, bp.shear_stiffness, bp.normal_strength, bp.shear_strength,
                                bp.disk_scale * rmin, bm.stress, bm.reach ? fc * (P.radius[a] + P.radius[b]) : 0.0);
  const int T = tables.ntypes();
  const int btype = std::min(ta, tb) * T + std::max(ta, tb);
  // the anchors are the closest axis points, P + s d = x + (2 s - 1) hl axis (capsule_segment),
  // or the centres
  if (bm.anchors_at_centres) return bonds.add(a, b, btype, 0.0, 0.0, kp);
  return bonds.add(a, b, btype, (2.0 * sp.s - 1.0) * P.hl[a], (2.0 * sp.t - 1.0) * P.hl[b], kp);
}

Index Simulation::create_bonds_by_contact(double factor, std::vector<std::pair<int, int>>* untabled) {
  const ParticleStore& P = particles;
  double rmax = 0;
  for (Index k = 0; k < P.size(); ++k) rmax = std::max(rmax, P.radius[k]);
  std::vector<Index> off;
  std::vector<int> nbr;
  find_candidates(P, std::max(0.0, (factor - 1.0)) * 2.0 * rmax * 1.01 + 1e-12, off, nbr);
  Index created = 0;
  for (Index i = 0; i < P.size(); ++i) {
    for (Index e = off[i]; e < off[i + 1]; ++e) {
      const int j = nbr[e];
      if (!bond_group.empty() && bond_group[static_cast<std::size_t>(i)] != bond_group[static_cast<std::size_t>(j)]) continue;
      const bool tabled = tables.bond[tables.idx(P.world[i], P.type[i], P.type[j])].defined;
      if (!tabled && !untabled) continue;
      const Vec3 ai = kernels::particle_axis(P.q[i]), aj = kernels::particle_axis(P.q[j]);
      const kernels::Segment si = kernels::capsule_segment(P.x[i], ai, P.hl[i]);
      const kernels::Segment sj = kernels::capsule_segment(P.x[j], aj, P.hl[j]);
      const kernels::ContactGeom g = kernels::segment_contact(si.P, si.d, P.radius[i], sj.P, sj.d, P.radius[j]);
      const double rsum = P.radius[i] + P.radius[j];
      if (-g.overlap > (factor - 1.0) * rsum) continue;
      if (tabled) {
        add_bond(static_cast<int>(i), j);
        ++created;
      } else {
        const std::pair<int, int> t = std::minmax(P.type[i], P.type[j]);
        if (std::find(untabled->begin(), untabled->end(), t) == untabled->end()) untabled->push_back(t);
      }
    }
  }
  return created;
}

kernels::TableView Simulation::table_view() {
  kernels::TableView v{tables.ntypes(), contact_table_.span()};
  if (uniform_set_ >= 0) v.uniform = v.contact.ptr + uniform_set_;
  v.first_law = first_law_;
  return v;
}

namespace {
kernels::Scheme scheme_of(Integrator i) { return i == Integrator::Euler ? kernels::Scheme::Euler : kernels::Scheme::Verlet; }
}

void Simulation::initialize() {
  const TimeStepInfo info = time_step_info();
  if (settings.dt > 0) {
    if (info.stable_bound() < 1e299 && settings.dt > info.stable_bound()) {
      std::ostringstream os;
      os << "time step " << settings.dt << " s is above the stable bound " << info.stable_bound()
         << " s (Rayleigh time " << info.rayleigh_min << " s";
      if (info.bond_min < 1e299) os << ", bond 2 sqrt(m*/k) " << info.bond_min << " s";
      if (info.contact_min < 1e299) os << ", contact law 2 sqrt(m*/k_n) " << info.contact_min << " s";
      os << "); use at most " << info.stable_bound() << " s, or leave dt = 0 for "
         << settings.dt_fraction << " of it";
      throw std::invalid_argument(os.str());
    }
    dt_ = settings.dt;
  } else {
    dt_ = info.recommended(settings.dt_fraction);
    if (!(dt_ > 0 && dt_ < 1e299)) throw std::invalid_argument("cannot derive a time step: no particles");
  }
  double dmin = 1e300;
  for (Index k = 0; k < particles.size(); ++k) dmin = std::min(dmin, 2.0 * particles.radius[k]);
  skin_ = settings.skin > 0 ? settings.skin : 0.1 * (dmin < 1e299 ? dmin : 1.0);

  upload_contact_table();

  const Index n = particles.size();
  walls_.reset(geometries, n);
  bad_blk_.assign(std::vector<Index>(static_cast<std::size_t>((n + kernels::kSensorBlock - 1) / kernels::kSensorBlock), 0));
  particles.shrink_to_fit();
  bonds.shrink_to_fit();
  for (Index k = 0; k < n; ++k) particles.axis[k] = kernels::particle_axis(particles.q[k]);
  particles.to_device();
  bonds.to_device();
  pairs_ = CandidateList();
  rebuild_neighbours();
  initialized_ = true;
  // forces at t = 0 for the first half kick
  walls_.upload(geometries, time_);
  kernels::ParticleView p = particles.view();
  const kernels::TableView tab = table_view();
  kernels::compute_pair_contacts<kernels::ContactLaws>(p, pairs_.view(), tab, 0.0);
  if (settings.bonded_contacts && bonds.size() > 0) {
    // the bonded pairs' contacts (the bonds' loads are zero at t = 0)
    bonds.derive_contacts(particles);
    kernels::BondOptions o = bond_options(tab);
    o.contacts_only = true;
    o.damping = 0;   // the dashpot's constants are derived at the first step
    kernels::compute_bonds<kernels::BondV2Law>(p, bonds.view(), 0.0, o);
  }
  ahead_ = false;
  kernels::finish_step<kernels::ContactLaws>(p, pairs_.view(), bonds.view(), loads_.view(), walls_.view(), tab,
                                             settings.gravity, 0.0, scheme_of(settings.integrator), settings.max_speed,
                                             kernels::Finish::Store, refs_.span(), bad_blk_.span());
}

void Simulation::upload_contact_table() {
  const int T = tables.ntypes();
  std::vector<ContactParams> ct(static_cast<std::size_t>(tables.worlds) * T * T);
  for (int w = 0; w < tables.worlds; ++w)
    for (int a = 0; a < T; ++a)
      for (int b = 0; b < T; ++b) ct[tables.idx(w, a, b)] = tables.contact_params(w, a, b);
  first_law_ = std::all_of(ct.begin(), ct.end(), [](const ContactParams& s) { return s.law == 0; });
  contact_table_.assign(ct);
}

void Simulation::resume() {
  upload_contact_table();
  bonds.index_sets();
  particles.to_device();
  bonds.to_device();
  walls_.load_meshes(geometries);
  walls_.upload(geometries, time_);
  initialized_ = true;
}

namespace {
/// Seconds since the previous call on the same clock (after the device has finished).
struct PhaseClock {
  std::chrono::steady_clock::time_point t = std::chrono::steady_clock::now();
  double lap() {
    backend::fence();
    const auto now = std::chrono::steady_clock::now();
    const double s = std::chrono::duration<double>(now - t).count();
    t = now;
    return s;
  }
};
}  // namespace

void Simulation::step(bool read_after) { advance(1, read_after); }

std::int64_t Simulation::advance(std::int64_t n, bool read_after, const StepObserver& each) {
  std::int64_t done = 0;
  bool stopped = false;
  pause_ = false;
  while (done < n && !stopped && !pause_) done += advance_some(n - done, read_after, each, stopped);
  paused_ = pause_;
  pause_ = false;
  return done;
}

kernels::BondOptions Simulation::bond_options(const kernels::TableView& tab) const {
  kernels::BondOptions o;
  o.moment_feedback = settings.bond_moment_feedback;
  o.damping = settings.bond_damping;
  o.contacts = settings.bonded_contacts;
  o.contact_rolling = settings.bond_model.contact_rolling;
  o.closest = settings.bond_model.closest;
  o.reach = settings.bond_model.reach;
  o.capsules = pairs_.capsules();
  o.tab = tab;
  return o;
}

void Simulation::bond_broke() {
  rebuild_due_ = true;
  handover_due_ = handover_due_ || settings.bonded_contacts;
}

bool Simulation::build_forced(double moved) const {
  return rebuild_due_ || moved + norm(refs_.shifted()) > 0.5 * skin_;
}

void Simulation::walls_sensed() {
  walls_.sum_forces(particles.size());
  walls_.servo_step(geometries, dt_);
}

double Simulation::walls_moved(double t) const { return geometries.empty() ? 0.0 : walls_.moved(geometries, t); }

std::int64_t Simulation::advance_some(std::int64_t n, bool read_after, const StepObserver& each, bool& stopped) {
  if (!initialized_) initialize();
  PhaseClock clock;
  kernels::ParticleView p = particles.view();
  p.sphere_orientation = settings.sphere_orientation;
  // the displacements from the references, in a large store (pair_bound_from); their array
  // is assigned anew by a build, so taken again after one
  const auto keep_moved = [&]() { if (particles.size() >= pair_bound_from) p.moved = refs_.moved(); };
  keep_moved();
  const kernels::Scheme scheme = scheme_of(settings.integrator);
  // the start of this step may have been done by the last step's final pass
  const double maxd2 = ahead_ ? ahead_maxd2_ : kernels::integrate_first(p, refs_.span(), dt_, scheme, &balance_[0]);
  ahead_ = false;
  phase_.integrate += clock.lap();
  time_ += dt_;
  ++steps_;
  const int G = static_cast<int>(geometries.size());
  // the geometry candidates hold while the particles' displacement (at most a half skin
  // from the references, plus their shift) and the geometries' add up to a skin
  const double moved = walls_moved(time_);
  // a go that a pause interrupted (go_left) goes on here with the checks its own steps make
  const std::int64_t go_left = go_left_;
  go_left_ = 0;
  // a build puts the bonds in order (order_bonds): called for where their contacts' touching
  // has changed enough since
  if (go_left == 0 && orders_bonds() && steps_ >= order_check_at_) {
    order_check_at_ = steps_ + kBondOrderSteps;
    if (bonds_out_of_order()) rebuild_due_ = true;
  }
  if (build_forced(moved) || (SkinReferences::stretched(maxd2, skin_) && !(shift_lists && shift_references(moved))))
    rebuild_neighbours();
  keep_moved();
  walls_.upload(geometries, time_);
  phase_.neighbours += clock.lap();
  const kernels::TableView tab = table_view();
  const kernels::PairView c = pairs_.view();
  // the dashpot's per-bond constants, derived when it is first on (settings may change between steps)
  if (settings.bond_damping > 0 && bonds.sqrt_mstar.size() != bonds.size()) bonds.derive_damping(particles, true);
  if (settings.bonded_contacts && !bonds.contacts_derived()) bonds.derive_contacts(particles);
  const kernels::BondView b = bonds.view();
  const kernels::BondOptions bo = bond_options(tab);
  constexpr double inf = std::numeric_limits<double>::infinity();
  if (sweep && backend::host_execution()) {
    const kernels::SweepPlan plan = sweep_plan_.current(pairs_, bonds, particles.size(), sweep_stretches);
    const std::int64_t steps = std::min(n, go_left > 0 ? go_left : kSweepSteps);
    const kernels::Finish last = read_after && steps == n ? kernels::Finish::Kick : kernels::Finish::KickStart;
    std::int64_t taken = 0;
    bool failed = false;
    // after each step, on one thread: the rest of the step (as in the three passes below),
    // then the next step's start where it builds no lists (a build ends the go, and the
    // next call makes it)
    const auto after = [&](double fin, bool broke) {
      ++taken;
      if (G > 0) walls_sensed();
      // a broken bond's pair joins the contact search at the next step's build
      if (broke) bond_broke();
      if (fin == inf) {
        failed = true;
        return false;
      }
      if (each && !each()) stopped = true;
      if (taken == steps && last == kernels::Finish::Kick) return false;
      ahead_ = true;
      ahead_maxd2_ = fin;
      if (taken == steps || stopped) return false;
      const double t = time_ + dt_;
      if (build_forced(walls_moved(t)) || SkinReferences::stretched(fin, skin_)) return false;
      // the look at the bonds' order is due: the go ends, so that the next call looks at the
      // step it is due whatever the calls' lengths (the results do not depend on them)
      if (orders_bonds() && steps_ + 1 >= order_check_at_) return false;
      if (pause_) {
        go_left_ = steps - taken;
        return false;
      }
      ahead_ = false;
      time_ = t;
      ++steps_;
      walls_.upload(geometries, time_);
      return true;
    };
    kernels::sweep_steps<kernels::ContactLaws, kernels::BondV2Law>(
        p, c, tab, b, bo, loads_.view(), walls_.view(), settings.gravity, dt_, scheme, settings.max_speed,
        refs_.span(), bad_blk_.span(), plan, steps, last, after);
    sweep_plan_.record(taken);
    phase_.sweep += clock.lap();
    if (failed) numerical_failure();
    return taken;
  }
  const bool last_step = n == 1;
  const kernels::Finish mode = read_after && last_step ? kernels::Finish::Kick : kernels::Finish::KickStart;
  kernels::compute_pair_contacts<kernels::ContactLaws>(p, c, tab, dt_, &balance_[1]);
  phase_.pairs += clock.lap();
  const bool broke = kernels::compute_bonds<kernels::BondV2Law>(p, b, dt_, bo, &balance_[2]);
  phase_.bonds += clock.lap();
  const double fin = kernels::finish_step<kernels::ContactLaws>(p, c, b, loads_.view(), walls_.view(), tab,
                                                                settings.gravity, dt_, scheme, settings.max_speed,
                                                                mode, refs_.span(), bad_blk_.span(), &balance_[3]);
  if (G > 0) walls_sensed();
  phase_.finish += clock.lap();
  // a broken bond's pair joins the contact search at the next step's build
  if (broke) bond_broke();
  if (fin == inf) numerical_failure();
  if (mode == kernels::Finish::KickStart) {
    ahead_ = true;
    ahead_maxd2_ = fin;
  }
  if (each && !each()) stopped = true;
  return 1;
}

void Simulation::numerical_failure() {
  particles.to_host();
  bad_blk_.to_host();
  Index bad = 0;
  for (Index e = 0; e < bad_blk_.size(); ++e) bad = std::max(bad, bad_blk_[e]);
  const Index k = bad - 1;
  const Vec3 v = particles.v[k];
  std::ostringstream os;
  os << "numerical failure at step " << steps_ << " (t = " << time_ << " s): particle " << particles.id[k]
     << " has velocity (" << v.x << ", " << v.y << ", " << v.z << ") m/s, beyond the limit of "
     << settings.max_speed << " m/s or not finite. The time step " << dt_
     << " s is probably too large for the contact or bond stiffness: try a smaller simulation.dt_fraction "
        "or simulation.dt, and check for initial overlaps.";
  throw NumericalError(os.str());
}

Simulation::Split Simulation::thread_split() const {
  auto shares = [](const backend::Balance& b) {
    std::vector<double> v;
    if (b.threads() >= 2)
      for (int k = 0; k < b.threads(); ++k) v.push_back(b.share(k));
    return v;
  };
  return Split{shares(balance_[1]), shares(balance_[2]), shares(balance_[3]), sweep_plan_.shares(particles.size())};
}

Index Simulation::touching_pairs() {
  Index c = pairs_.touching();
  if (settings.bonded_contacts && bonds.contacts_derived()) {
    // the bonded pairs' contacts (a bond that broke in the last step included)
    bonds.contact_touching.to_host();
    for (Index k = 0; k < bonds.size(); ++k) c += bonds.contact_touching[k];
  }
  return c;
}

double Simulation::kinetic_energy() {
  if (ahead_) throw std::logic_error("kinetic_energy() after step(false): the particles are half a step ahead");
  kernels::ParticleView p = particles.view();
  return backend::deterministic_sum<double>("culm::kinetic_energy", p.n, [&](Index k) {
    return 0.5 * p.mass(k) * norm2(p.v(k)) + 0.5 * dot(p.w(k), p.L(k));
  });
}

std::size_t Simulation::bytes() const {
  return particles.bytes() + bonds.bytes() + pairs_.bytes() + loads_.bytes() + refs_.bytes() + walls_.bytes() +
         bad_blk_.bytes() + sweep_plan_.bytes();
}

std::vector<std::pair<int, int>> Simulation::candidate_list() { return pairs_.list(); }
}  // namespace culm
