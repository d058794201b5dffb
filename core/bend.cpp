#include "core/bend.hpp"

#include <cmath>
#include <cstdio>
#include <memory>
#include <numeric>
#include <random>
#include <sstream>

#include "core/curve.hpp"

namespace culm {
using namespace math;

void build_bend(Deck& deck, Simulation& sim, BendSetup& setup, long seed_override) {
  apply_seed(deck, seed_override);
  read_physics(deck, sim, setup.physics, false);
  Section root(deck, deck.root, "");
  for (const char* k : {"model", "simulation", "materials", "contacts", "bonds", "output"}) root.accept(k);
  {
    Section s = root.sub("sample");
    setup.kind = s.text("kind", "internode", {"internode", "node"});
    setup.rings = static_cast<int>(s.integer("rings", 11, 1, 100000));
    setup.node_index = static_cast<int>(s.integer("node_ring", setup.kind == "node" ? setup.rings / 2 : -1, -1, setup.rings - 1));
    if (setup.kind == "internode" && setup.node_index >= 0) s.fail("node_ring", "an internode sample has no node ring: expected -1");
    if (setup.kind == "node" && setup.node_index < 0) s.fail("node_ring", "a node sample needs a ring index in [0, rings)");
    StalkGeometry& g = setup.geometry;
    const Range size = Range::closed(2 * limits::kMinRadius, 1e308);
    g.internode_radius = 0.5 * s.number("internode_diameter", 1.54e-3, size);
    g.node_radius = 0.5 * s.number("node_diameter", 1.58e-3, size);
    g.element_length = s.number("element_length", 10e-3, Range::positive());
    if (g.element_length < 2 * std::max(g.internode_radius, g.node_radius))
      s.fail("element_length", "expected a tip-to-tip length >= the element diameter");
    const std::string rot = s.text("rotation", "random", {"random", "fixed"});
    const double phi_fixed = s.number("phi0_deg", 0.0, Range::closed(0, 360));
    s.done();
    if (rot == "random") {
      std::mt19937_64 rng(setup.physics.seed);
      std::uniform_real_distribution<double> U(0.0, 30.0);
      setup.phi0 = U(rng) * pi / 180.0;
    } else {
      setup.phi0 = phi_fixed * pi / 180.0;
    }
  }
  {
    Section s = root.sub("bending");
    BendingRig& r = setup.rig;
    r.support_span = s.number("support_span", r.support_span, Range::positive());
    r.loading_span = s.number("loading_span", r.support_span / 3.0, Range::positive());
    if (r.loading_span >= r.support_span) s.fail("loading_span", "expected a loading span shorter than the support span");
    r.roller_radius = s.number("roller_radius", r.roller_radius, Range::positive());
    r.roller_length = s.number("roller_length", r.roller_length, Range::positive());
    r.speed = s.number("speed", r.speed, Range::positive());
    r.stroke = s.number("stroke", r.stroke, Range::positive());
    r.settle_time = s.number("settle_time", r.settle_time, Range::nonnegative());
    r.gap = s.number("gap", r.gap, Range::nonnegative());
    r.contact_force = s.number("contact_force", r.contact_force, Range::positive());
    r.smoothing = s.number("smoothing", r.smoothing, Range::nonnegative());
    r.sample_spacing = s.number("sample_spacing", r.sample_spacing, Range::positive());
    if (r.sample_spacing > r.stroke)
      s.fail("sample_spacing", "expected at most the stroke (" + std::to_string(r.stroke) + " m): the curve would have no sample");
    if (s.has("budget")) {
      r.budget = s.numbers("budget", 2, 2);
      if (!(r.budget[0] >= 0 && r.budget[1] > r.budget[0] && r.budget[1] <= r.stroke))
        s.fail("budget", "expected two deflections 0 <= w1 < w2 <= the stroke (m after first contact)");
    }
    if (s.has("stiffness_window")) {
      const auto win = s.numbers("stiffness_window", 2, 2);
      if (!(win[0] >= 0 && win[1] > win[0])) s.fail("stiffness_window", "expected [from, to] with 0 <= from < to (m of travel)");
      r.stiffness_from = win[0];
      r.stiffness_to = win[1];
    }
    if (s.has("force_at")) {
      r.force_at = s.numbers("force_at", 1, 3);
      for (double x : r.force_at)
        if (!(x > 0)) s.fail("force_at", "expected 1 to 3 travels > 0 (m)");
    }
    r.work_to = s.number("work_to", 0.0, Range::nonnegative());
    if (s.has("measured_deflection") || s.has("measured_force")) {
      r.measured_deflection = s.numbers("measured_deflection", 2, 1000000);
      r.measured_force = s.numbers("measured_force", 2, 1000000);
      if (r.measured_force.size() != r.measured_deflection.size())
        s.fail("measured_force", "expected as many forces as measured_deflection has travels (" +
                                     std::to_string(r.measured_deflection.size()) + ")");
      for (std::size_t k = 1; k < r.measured_deflection.size(); ++k)
        if (!(r.measured_deflection[k] > r.measured_deflection[k - 1]))
          s.fail("measured_deflection", "expected increasing travels (m)");
    }
    s.done();
  }
  root.done();
  const int tA = sim.tables.find("internode"), tB = sim.tables.find("node"), tS = sim.tables.find("steel");
  if (tA < 0) throw DeckError(deck.file + ": materials: a bending deck needs [materials.internode]");
  if (tS < 0) throw DeckError(deck.file + ": materials: a bending deck needs [materials.steel] for the rollers");
  if (setup.kind == "node" && tB < 0) throw DeckError(deck.file + ": materials: a node sample needs [materials.node]");
  setup.geometry.internode_type = tA;
  setup.geometry.node_type = tB >= 0 ? tB : tA;
  const double L = setup.geometry.element_length;
  {
    // the elements' masses and inertias, and the sample's far end
    const StalkGeometry& g = setup.geometry;
    const bool long_elements = L > 1e3 * g.internode_radius;
    const auto& mats = sim.tables.materials;
    limits::check_element(deck, long_elements ? "sample.element_length" : "sample.internode_diameter",
                          "materials.internode.density", g.internode_radius, L, mats[tA].density);
    if (setup.kind == "node") {
      const std::string size = long_elements ? "sample.element_length" : "sample.node_diameter";
      limits::check_element(deck, size, "materials.node.density", g.node_radius, L, mats[tB].density);
      limits::check_element(deck, size, "materials.node.density", g.centre_radius(), L, mats[tB].density);
    }
    limits::check_position(deck, "sample.element_length", Vec3{0.5 * (setup.rings - 1) * L, 0, 0}, g.internode_radius);
  }
  if (setup.rig.support_span >= setup.rings * L)
    throw DeckError(deck.file + ": bending.support_span: expected a span shorter than the sample (" +
                    std::to_string(setup.rings * L) + " m)");
  for (const RingSpec& r : sample_rings(setup.rings, setup.node_index, L, setup.phi0))
    add_ring(sim, setup.geometry, r);
  const BendingRig& r = setup.rig;
  // Roller heights from the elements at each roller (a roller is a cylinder along y, an
  // element a capsule along x): a support touches the element reaching lowest there, a
  // loading roller starts `gap` above the highest. Not the extent of the whole sample: in a
  // node sample the node ring (7.69 mm) stands out of the internode rings (7.49 mm) under
  // the rollers, and the sample would hang 0.1 mm above the supports.
  auto roller_z = [&](double xr, bool above) {
    double zc = above ? -1e300 : 1e300;
    for (Index k = 0; k < sim.particles.size(); ++k) {
      const double reach = r.roller_radius + sim.particles.radius[k];
      const double dx = std::max(0.0, std::fabs(sim.particles.x[k].x - xr) - sim.particles.hl[k]);
      if (dx >= reach) continue;
      const double dz = std::sqrt(reach * reach - dx * dx);
      zc = above ? std::max(zc, sim.particles.x[k].z + dz) : std::min(zc, sim.particles.x[k].z - dz);
    }
    return zc;
  };
  auto roller = [&](const char* name, double x, double z, bool loading) {
    Geometry g;
    g.kind = Geometry::Roller;
    g.name = name;
    g.type = tS;
    g.origin = Vec3{x, 0, z};
    g.dir = Vec3{0, 1, 0};
    g.radius = r.roller_radius;
    g.length = r.roller_length;
    if (loading) {
      g.velocity = Vec3{0, 0, -r.speed};
      g.move_start = r.settle_time;
    }
    sim.geometries.push_back(g);
    setup.physics.velocity_keys.push_back(loading ? "bending.speed" : "");
  };
  roller("support_left", -0.5 * r.support_span, roller_z(-0.5 * r.support_span, false), false);
  roller("support_right", 0.5 * r.support_span, roller_z(0.5 * r.support_span, false), false);
  roller("load_left", -0.5 * r.loading_span, roller_z(-0.5 * r.loading_span, true) + r.gap, true);
  roller("load_right", 0.5 * r.loading_span, roller_z(0.5 * r.loading_span, true) + r.gap, true);
  finish_physics(deck, sim, setup.physics);
}

limits::RunLength run_length(const BendSetup& setup) {
  const BendingRig& r = setup.rig;
  const double travel = r.gap + BendingRig::kSearch + r.stroke;
  limits::RunLength out;
  out.duration = r.settle_time + travel / r.speed;
  // settling, or the travel: at too low a speed where it is no longer than the sample
  if (r.settle_time >= travel / r.speed) out.key = "bending.settle_time";
  else if (travel <= setup.rings * setup.geometry.element_length) out.key = "bending.speed";
  else out.key = r.stroke >= r.gap ? "bending.stroke" : "bending.gap";
  std::ostringstream os;
  os.precision(3);
  os << "the bending test (settle_time " << r.settle_time << " s, then (gap + " << BendingRig::kSearch * 1e3
     << " mm + stroke) / speed = " << travel / r.speed << " s of roller travel)";
  out.words = os.str();
  return out;
}

void check_sampling(const Deck& deck, const BendSetup& setup, double dt) {
  const BendingRig& r = setup.rig;
  if (r.sample_spacing >= r.speed * dt) return;
  std::ostringstream os;
  os << "expected at least the plunger's travel in one time step, speed x dt = " << r.speed * dt << " m (dt = " << dt
     << " s): a curve cannot be sampled finer than once a step";
  deck.fail_at("bending.sample_spacing", os.str());
}

void smooth_and_max(const std::vector<double>& w, const std::vector<double>& f, int window, double stroke,
                    std::vector<double>& smoothed, double& fmax, double& w_at_max) {
  const int n = static_cast<int>(f.size());
  smoothed.assign(f.size(), 0.0);
  const int h = std::max(0, window / 2);
  fmax = 0;
  w_at_max = 0;
  for (int k = 0; k < n; ++k) {
    const int a = std::max(0, k - h), b = std::min(n - 1, k + h);
    double s = 0;
    for (int m = a; m <= b; ++m) s += f[m];
    smoothed[k] = s / (b - a + 1);
    if (w[k] <= stroke * (1 + 1e-9) && smoothed[k] > fmax) { fmax = smoothed[k]; w_at_max = w[k]; }
  }
}

std::string bond_pair_name(const std::vector<std::string>& names, int T, int t) { return names[t / T] + "-" + names[t % T]; }

namespace {

/// Largest sigma/sigma_max and tau/tau_max per bond type index, merged into `peak`.
void peak_utilisation(Simulation& sim, std::vector<BondUtilisation>& peak) {
  sim.bonds.state.to_host();
  const int T = sim.tables.ntypes();
  peak.resize(static_cast<std::size_t>(T) * T);
  sim.bonds.status.to_host();
  for (Index k = 0; k < sim.bonds.size(); ++k) {
    BondUtilisation& u = peak[static_cast<std::size_t>(sim.bonds.type[k])];
    if (sim.bonds.status[k] == kernels::kBondBrokenTension) { u.tension = std::max(u.tension, 1.0); continue; }
    if (sim.bonds.status[k] == kernels::kBondBrokenShear) { u.shear = std::max(u.shear, 1.0); continue; }
    const kernels::BondParams& p = sim.bonds.params_of(k);
    double sigma = 0, tau = 0;
    kernels::BondV2Law::stresses(p, sim.bonds.state_of(k), sigma, tau);
    u.tension = std::max(u.tension, sigma / p.sigma_max);
    u.shear = std::max(u.shear, tau / p.tau_max);
  }
}

std::map<std::string, BondUtilisation> by_pair_name(Simulation& sim, std::vector<BondUtilisation> peak) {
  const auto names = type_names(sim);
  const int T = sim.tables.ntypes();
  peak.resize(static_cast<std::size_t>(T) * T);
  std::vector<char> present(peak.size(), 0);
  for (Index k = 0; k < sim.bonds.size(); ++k) present[static_cast<std::size_t>(sim.bonds.type[k])] = 1;
  std::map<std::string, BondUtilisation> out;
  for (std::size_t t = 0; t < peak.size(); ++t)
    if (present[t]) out[bond_pair_name(names, T, static_cast<int>(t))] = peak[t];
  return out;
}

int count_pieces(Simulation& sim) {
  const Index n = sim.particles.size();
  std::vector<Index> parent(static_cast<std::size_t>(n));
  std::iota(parent.begin(), parent.end(), 0);
  auto findp = [&](Index a) {
    while (parent[a] != a) { parent[a] = parent[parent[a]]; a = parent[a]; }
    return a;
  };
  sim.bonds.to_host();
  for (Index k = 0; k < sim.bonds.size(); ++k)
    if (sim.bonds.status[k] == kernels::kBondIntact) parent[findp(sim.bonds.i[k])] = findp(sim.bonds.j[k]);
  int pieces = 0;
  for (Index k = 0; k < n; ++k) pieces += findp(k) == k;
  return pieces;
}
/// The budget's parts for the stalk sample (core/budget.hpp): each interface's bonds, the
/// ring bonds' shear and their other channels, the centre element's bonds, the contacts of
/// tips (elements of neighbouring rings) and of ring neighbours, the loading and support
/// rollers. Rings from the elements' positions along the sample at the start.
BudgetLabels stalk_budget_labels(Simulation& sim, const BendSetup& setup) {
  const ParticleStore& P = sim.particles;
  const double L = setup.geometry.element_length, x0 = -0.5 * (setup.rings - 1) * L;
  const double r_ring = std::max(setup.geometry.internode_radius, setup.geometry.node_radius);
  auto ring = std::make_shared<std::vector<int>>();
  auto centre = std::make_shared<std::vector<char>>();
  for (Index k = 0; k < P.size(); ++k) {
    ring->push_back(static_cast<int>(std::lround((P.x[k].x - x0) / L)));
    centre->push_back(P.radius[k] > 1.01 * r_ring);
  }
  BudgetLabels b;
  const auto names = type_names(sim);
  const int T = sim.tables.ntypes();
  std::vector<std::string> kind(static_cast<std::size_t>(std::max(0, setup.rings - 1)), "");
  for (Index k = 0; k < sim.bonds.size(); ++k) {
    const int a = (*ring)[sim.bonds.i[k]], c = (*ring)[sim.bonds.j[k]];
    if (a != c && kind[std::min(a, c)].empty()) kind[std::min(a, c)] = bond_pair_name(names, T, sim.bonds.type[k]);
  }
  for (int m = 0; m + 1 < setup.rings; ++m) {
    char x[32];
    std::snprintf(x, sizeof x, "%+.0f", 1e3 * (x0 + (m + 0.5) * L));
    b.names.push_back(std::string("interface bonds x = ") + x + " mm (" + kind[m] + ")");
  }
  const int ring_shear = static_cast<int>(b.names.size()), ring_other = ring_shear + 1, centre_bonds = ring_shear + 2;
  const int tips = ring_shear + 3, ring_contacts = ring_shear + 4, loading = ring_shear + 5, supports = ring_shear + 6;
  for (const char* n : {"ring bonds: shear", "ring bonds: normal, twist, bending", "centre element's bonds",
                        "tip contacts", "ring contacts", "loading rollers", "support rollers"})
    b.names.emplace_back(n);
  const BondStore* B = &sim.bonds;
  b.bond = [=](Index k, int channel) {
    const int i = B->i[k], j = B->j[k];
    if ((*ring)[i] != (*ring)[j]) return std::min((*ring)[i], (*ring)[j]);
    if ((*centre)[i] || (*centre)[j]) return centre_bonds;
    return channel == 1 ? ring_shear : ring_other;
  };
  b.contact = [=](int i, int j) { return (*ring)[i] != (*ring)[j] ? tips : ring_contacts; };
  b.wall = [=](int, int g) { return g >= 2 ? loading : supports; };
  return b;
}
}  // namespace

std::map<std::string, BondUtilisation> bond_utilisation(Simulation& sim) {
  std::vector<BondUtilisation> peak;
  peak_utilisation(sim, peak);
  return by_pair_name(sim, peak);
}

BendResult run_bend(Deck& deck, const RunOptions& opt) {
  Simulation sim;
  BendSetup setup;
  build_bend(deck, sim, setup, run_seed(opt));
  limits::check_run(deck, sim, run_length(setup), setup.physics.velocity_keys);
  Checkpointer ck(opt.checkpoint, opt.out_dir, "bend", deck, setup.physics.seed,
                  opt.write_output && setup.physics.output_enabled, opt.quiet);
  ProtocolState restored;
  if (ck.restarting()) restored = ck.restore(sim);
  else initialize_from_deck(deck, sim);
  check_sampling(deck, setup, sim.dt());
  const BendingRig& rig = setup.rig;
  const double dt = sim.dt();
  const std::int64_t settle_steps = static_cast<std::int64_t>(std::llround(rig.settle_time / dt));
  const std::int64_t sample_every = std::max<std::int64_t>(1, std::llround(rig.sample_spacing / rig.speed / dt));
  // longest run: settle, the gap plus 5 mm to find first contact, then the stroke
  const double max_travel = rig.gap + BendingRig::kSearch + rig.stroke;
  const std::int64_t max_steps = settle_steps + static_cast<std::int64_t>(std::ceil(max_travel / rig.speed / dt));
  const std::int64_t estimate = settle_steps + static_cast<std::int64_t>(std::ceil((rig.gap + rig.stroke) / rig.speed / dt));
  const double out_interval = setup.physics.output_interval > 0 ? setup.physics.output_interval
                                                                 : (rig.settle_time + (rig.gap + rig.stroke) / rig.speed) / 24.0;
  const std::int64_t out_every = frame_every(out_interval, dt);

  std::unique_ptr<output::ResultWriter> w =
      open_output(setup.physics, opt, ck, deck, sim);
  const int gl = 2, gr = 3;  // loading rollers
  SeriesRecorder series;
  Progress progress(estimate, !opt.quiet, setup.kind);
  BendResult res;
  res.sample_kind = setup.kind;
  res.phi0_deg = setup.phi0 * 180.0 / pi;
  double contact_travel = -1;
  double fsum = 0;
  std::int64_t fcount = 0;
  // Side of each broken bond, decided when the break is first seen (at every curve sample
  // and at the end): tension side = bond midpoint below the local axis of the bent sample,
  // the mean height of the elements within 0.75 element lengths along x (its own ring, or
  // the two rings of a tip-to-tip bond). Not the whole sample's mean height, which the
  // middle sags below by up to the stroke, and not after the run, when a broken sample has
  // fallen apart.
  std::vector<unsigned char> seen(static_cast<std::size_t>(sim.bonds.size()), 0);   // by bond number
  const auto seen_at = [&](Index k) -> unsigned char& { return seen[static_cast<std::size_t>(sim.bonds.number(k))]; };
  sim.bonds.to_host();  // parameters and types, for the utilisation at each curve sample
  std::vector<BondUtilisation> peak;
  auto note_breaks = [&]() {
    sim.bonds.status.to_host();
    bool fresh = false;
    for (Index k = 0; k < sim.bonds.size() && !fresh; ++k) fresh = sim.bonds.status[k] != kernels::kBondIntact && !seen_at(k);
    if (!fresh) return;
    sim.particles.x.to_host();
    const double reach = 0.75 * setup.geometry.element_length;
    for (Index k = 0; k < sim.bonds.size(); ++k) {
      if (sim.bonds.status[k] == kernels::kBondIntact || seen_at(k)) continue;
      seen_at(k) = 1;
      const Vec3 mid = 0.5 * (sim.particles.x[sim.bonds.i[k]] + sim.particles.x[sim.bonds.j[k]]);
      double zsum = 0;
      Index n = 0;
      for (Index m = 0; m < sim.particles.size(); ++m)
        if (std::fabs(sim.particles.x[m].x - mid.x) <= reach) { zsum += sim.particles.x[m].z; ++n; }
      if (n > 0 && mid.z < zsum / n) res.broken_tension_side++;
    }
  };
  // the compliance budget's two snapshots (bending.budget); they stay out of checkpoints
  const BudgetLabels labels = rig.budget.empty() ? BudgetLabels{} : stalk_budget_labels(sim, setup);
  BudgetSnapshot budget_at[2];
  int budget_taken = 0;
  if (!rig.budget.empty() && ck.restarting())
    throw CheckpointError(opt.checkpoint.restart.string() +
                          ": bending.budget is not kept in checkpoints; run the deck with it straight through");
  // the rig's state between two steps, in and out of a checkpoint
  bool sample_due = false, contact_now = false, missed = false;
  double travel = 0;
  ck.writer = w.get();
  ck.protocol_state = [&](ProtocolState& ps) {
    ps.reals["contact_travel"] = {contact_travel};
    ps.reals["force_sum"] = {fsum};
    ps.reals["travel"] = {travel};
    ps.ints["force_count"] = {fcount};
    ps.reals["curve.deflection"] = res.deflection;
    ps.reals["curve.force"] = res.force;
    ps.ints["broken_tension_side"] = {res.broken_tension_side};
    ps.ints["broken_seen"] = std::vector<std::int64_t>(seen.begin(), seen.end());
    std::vector<double> &tension = ps.reals["peak.tension"], &shear = ps.reals["peak.shear"];
    for (const BondUtilisation& u : peak) {
      tension.push_back(u.tension);
      shear.push_back(u.shear);
    }
    series.save(ps, "series");
  };
  if (ck.restarting()) {
    contact_travel = restored.real("contact_travel");
    fsum = restored.real("force_sum");
    travel = restored.real("travel");
    fcount = restored.integer("force_count");
    res.deflection = restored.reals_of("curve.deflection");
    res.force = restored.reals_of("curve.force");
    res.broken_tension_side = restored.integer("broken_tension_side");
    const auto& sn = restored.ints_of("broken_seen");
    if (sn.size() != seen.size())
      throw CheckpointError(opt.checkpoint.restart.string() + ": its bonds are not the deck's");
    seen.assign(sn.begin(), sn.end());
    const auto &pt = restored.reals_of("peak.tension"), &ps = restored.reals_of("peak.shear");
    peak.resize(pt.size());
    for (std::size_t k = 0; k < pt.size() && k < ps.size(); ++k) peak[k] = BondUtilisation{pt[k], ps[k]};
    series.load(restored, "series");
  }
  const double t0 = wall_time();
  std::int64_t s = sim.step_count();
  const std::int64_t s0 = s;
  const std::int64_t series_every = std::max<std::int64_t>(1, out_every / 10);
  // after every step, from the roller force and the time (valid while the particles run
  // ahead): first contact, the force summed into the curve's samples. It ends the steps
  // where the plan of the reads below changes (first contact), where a sample is complete
  // (a planned read) and where the rollers pass the sample untouched.
  const auto observe = [&]() {
    ++s;
    travel = (sim.time() - rig.settle_time) * rig.speed;
    const double F = sim.geometry_force(gl).z + sim.geometry_force(gr).z;
    if (s > settle_steps) {
      if (contact_travel < 0 && F > rig.contact_force) {
        contact_travel = travel;
        contact_now = true;
      }
      if (contact_travel >= 0) {
        fsum += F;
        sample_due = ++fcount == sample_every;
      } else if (travel > rig.gap + BendingRig::kSearch) {
        missed = true;
      }
    }
    return !(sample_due || contact_now || missed);
  };
  // a restart first ends the advance its checkpoint interrupted
  std::int64_t pending = ck.take_pending_end();
  while (pending >= 0 || s < max_steps) {
    // The next step after which the particles are read: a curve sample's last step (breaks
    // are located by the elements' heights; once contact is found, every sample_every
    // steps, and before it, with samples of one step, each step after settling, which may
    // be the first), series, frames, the last step. The steps up to it go in one advance:
    // each but the last lets the simulation begin the next one in its last pass.
    std::int64_t next = std::min(max_steps, (s / series_every + 1) * series_every);
    if (w) next = std::min(next, (s / out_every + 1) * out_every);
    if (contact_travel >= 0) next = std::min(next, s + (sample_every - fcount));
    else if (sample_every == 1) next = std::min(next, std::max(s + 1, settle_steps + 1));
    if (pending >= 0) next = pending;
    pending = -1;
    contact_now = false;
    ck.advance(sim, next - s, true, observe);
    progress.update(s);
    if (missed) break;
    if (sample_due) {
      sample_due = false;
      res.deflection.push_back(travel - contact_travel);
      res.force.push_back(fsum / fcount);
      fsum = 0;
      fcount = 0;
      note_breaks();
      peak_utilisation(sim, peak);
      while (budget_taken < static_cast<int>(rig.budget.size()) && travel - contact_travel >= rig.budget[budget_taken]) {
        budget_at[budget_taken] = budget_snapshot(sim, labels, {gl, gr}, Vec3{0, 0, -1}, travel);
        if (++budget_taken == 2) {
          res.budget = compliance_budget(budget_at[0], budget_at[1], labels);
          res.budget_from = budget_at[0].travel - contact_travel;
          res.budget_to = budget_at[1].travel - contact_travel;
        }
      }
      if (travel - contact_travel >= rig.stroke - 1e-12) break;
    }
    if (s < next) continue;   // ended at first contact: the particles are ahead, and no read is due
    if (s % series_every == 0) series.sample(sim);
    if (w && s % out_every == 0) write_frame(*w, sim);
  }
  res.wall_s = wall_time() - t0;
  progress.finish();
  if (contact_travel < 0)
    throw NumericalError("the loading rollers never touched the sample (force stayed below " +
                         std::to_string(rig.contact_force) + " N over " + std::to_string(rig.gap + BendingRig::kSearch) +
                         " m of travel): the sample fell through or the rig is misplaced");
  res.steps = sim.step_count();
  res.dt = dt;
  res.elements = sim.particles.size();
  res.bonds = sim.bonds.size();
  res.bytes = sim.bytes();
  res.phases = sim.phase_times();
  res.split = sim.thread_split();
  res.rebuilds = sim.rebuilds();
  res.shifts = sim.reference_shifts();
  res.element_steps_per_s = res.wall_s > 0 ? static_cast<double>(res.elements) * (res.steps - s0) / res.wall_s : 0;
  Index intact;
  sim.bonds.count(intact, res.broken_tension, res.broken_shear);
  // where the broken bonds are: pair type (and side, classified above when each broke)
  note_breaks();
  {
    const auto names = type_names(sim);
    const int T = sim.tables.ntypes();
    for (Index k = 0; k < sim.bonds.size(); ++k) {
      if (sim.bonds.status[k] == kernels::kBondIntact) continue;
      const int bt = sim.bonds.type[k];
      res.broken_by_pair[bond_pair_name(names, T, bt)]++;
    }
  }
  res.pieces = count_pieces(sim);
  res.utilisation = by_pair_name(sim, peak);
  // (a window wider than the curve averages the whole curve: kept within an int)
  const int window = static_cast<int>(std::llround(std::min(1e9, rig.smoothing / rig.sample_spacing))) + 1;
  smooth_and_max(res.deflection, res.force, window, rig.stroke, res.force_smoothed, res.F_max_N, res.deflection_at_max_mm);
  res.deflection_at_max_mm *= 1e3;
  for (double f : res.force) res.F_max_raw_N = std::max(res.F_max_raw_N, f);
  // abrupt drops in the sampled curve, from forces of at least 10 % of the curve's maximum:
  // the first-contact bounce of a fast plunger (a few N, back to 0) is not a drop of the
  // loaded sample
  {
    const std::size_t look = static_cast<std::size_t>(std::max(1.0, std::round(std::min(1e15, 1e-4 / rig.sample_spacing))));
    res.force_drops = curve_drops(res.force, look, 0.1 * res.F_max_raw_N, 1.0, 0.05);
  }
  res.stiffness_N_per_mm = 1e-3 * curve_slope(res.deflection, res.force, rig.stiffness_from, rig.stiffness_to);
  for (double x : rig.force_at) res.force_at_N.push_back(curve_value_at(res.deflection, res.force_smoothed, x));
  res.work_mJ = 1e3 * curve_work_to(res.deflection, res.force, rig.work_to > 0 ? rig.work_to : rig.stroke);
  res.rmse_N = curve_rmse(curve_on_grid(res.deflection, res.force_smoothed, rig.measured_deflection), rig.measured_force);
  if (w) {
    if (sim.step_count() % out_every != 0) write_frame(*w, sim);
    series.write(*w);
    w->write_curve(res.deflection, res.force);
    w->set_attribute("F_max_N", res.F_max_N);
    w->set_attribute("deflection_at_max_mm", res.deflection_at_max_mm);
    w->commit();
    res.result = opt.out_dir / "result.h5";
  }
  ck.finish();
  res.checkpoints = CheckpointCost::of(ck);
  return res;
}

}  // namespace culm

namespace culm {
Json bend_json(const BendResult& r) {
  Json j;
  j.num("F_max_N", r.F_max_N).num("F_max_raw_N", r.F_max_raw_N).num("deflection_at_max_mm", r.deflection_at_max_mm)
      .str("sample", r.sample_kind).num("elements", r.elements).num("bonds", r.bonds)
      .num("bonds_broken", r.broken_tension + r.broken_shear).num("bonds_broken_tension", r.broken_tension)
      .num("bonds_broken_shear", r.broken_shear).num("bonds_broken_tension_side", r.broken_tension_side);
  Json bp;
  for (const auto& kv : r.broken_by_pair) bp.num(kv.first, kv.second);
  Json bu;
  for (const auto& kv : r.utilisation) {
    Json u;
    u.num("tension", kv.second.tension).num("shear", kv.second.shear);
    bu.obj(kv.first, u);
  }
  j.obj("bonds_broken_by_pair", bp).obj("bond_utilisation", bu).num("force_drops", r.force_drops).num("pieces", r.pieces)
      .num("stiffness_N_per_mm", r.stiffness_N_per_mm).nums("force_at_N", r.force_at_N).num("work_mJ", r.work_mJ).num("rmse_N", r.rmse_N)
      .num("phi0_deg", r.phi0_deg).num("steps", r.steps).num("dt", r.dt).num("wall_s", r.wall_s)
      .num("element_steps_per_s", r.element_steps_per_s).num("bytes", static_cast<double>(r.bytes))
      .obj("phases", phase_json(r.phases, r.rebuilds, r.shifts, r.split)).str("result", r.result.string());
  if (!r.budget.names.empty()) {
    Json parts, b;
    for (std::size_t k = 0; k < r.budget.names.size(); ++k) parts.num(r.budget.names[k], r.budget.travel[k]);
    b.num("from_m", r.budget_from).num("to_m", r.budget_to).num("travel_m", r.budget.dw).num("force_N", r.budget.dF)
        .num("accounted_m", r.budget.accounted()).obj("parts_m", parts);
    j.obj("budget", b);
  }
  return j;
}
}  // namespace culm
