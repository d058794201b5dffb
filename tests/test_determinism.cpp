// Determinism: a 2520-element settling run gives bitwise identical positions, velocities,
// orientations and angular velocities with 1 and 2 OpenMP threads and from run to run
// (no atomics, fixed-order gathers and sums); `culm run examples/settle.toml` writes
// identical frame and series data with --threads 1 and --threads 2; the one-thread sweep
// gives the three passes' state bitwise.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "backends/backend.hpp"
#include "core/output.hpp"
#include "test_helpers.hpp"

using namespace culm;
using namespace culm::math;
namespace T = culm::test;

namespace {

struct State {
  std::vector<Vec3> x, v, w, L;
  std::vector<Quat> q;
  Index rebuilds = 0, touching = 0, pairs = 0, bonds = 0, broken = 0;
  std::vector<double> bond_fn;
  std::vector<double> split_pairs, split_finish;   ///< the loops' split among threads at the end
  std::vector<Vec3> walls;   ///< the force on each wall at the last step
  double sweep_s = 0, passes_s = 0;   ///< time in the sweep and in the three passes (pairs, bonds, finish)
};

bool bitwise_equal(const void* a, const void* b, std::size_t n) { return std::memcmp(a, b, n) == 0; }
template <class V>
bool same(const V& a, const V& b) {
  return a.size() == b.size() && bitwise_equal(a.data(), b.data(), a.size() * sizeof(a[0]));
}
/// Every particle's state of a bitwise that of b: positions, velocities, orientations,
/// angular velocities and momenta (each a check of its own).
void check_same_particles(const State& a, const State& b) {
  CHECK(same(a.x, b.x));
  CHECK(same(a.v, b.v));
  CHECK(same(a.q, b.q));
  CHECK(same(a.w, b.w));
  CHECK(same(a.L, b.L));
}

/// 2520 elements in a box under gravity, stepped `steps` times with `threads` threads:
/// layers of spheres (r = 1 mm on a 2.15 mm square grid) alternating with layers of
/// capsules lying along x (tip gaps 0.15 mm), so every element starts within the skin of
/// its neighbours, with random velocities and spins.
/// read_every > 1: only every read_every-th step (and the last) is declared read, the others
/// fuse the next step's start into their last pass (Simulation::step(false)). bonded: bonds
/// between all neighbours within the creation rule (weak: some break). sweep: whether a
/// one-thread step may take the sweep (Simulation::sweep). advance: the steps between reads
/// in one Simulation::advance call each (the sweep takes them in goes of several steps).
void fill_bed(Simulation& sim, bool bonded) {
  const Material grain{"grain", 1.0e7, 0.3, 1000.0}, wall{"wall", 2.1e11, 0.3, 7850.0};
  T::setup_tables(sim, {grain, wall}, T::coefficients(0.4, 0.5, 0.05));
  sim.settings.gravity = Vec3{0, 0, -9.81};
  const int nx = 20, ny = 12, nz = 14;
  const double r = 1e-3, p = 2.15e-3;
  const double bx = nx * p, by = ny * p;
  sim.geometries.push_back(T::plane(1, Vec3{0, 0, 0}, Vec3{0, 0, 1}));
  sim.geometries.push_back(T::plane(1, Vec3{0, 0, 0}, Vec3{1, 0, 0}));
  sim.geometries.push_back(T::plane(1, Vec3{bx, 0, 0}, Vec3{-1, 0, 0}));
  sim.geometries.push_back(T::plane(1, Vec3{0, 0, 0}, Vec3{0, 1, 0}));
  sim.geometries.push_back(T::plane(1, Vec3{0, by, 0}, Vec3{0, -1, 0}));
  std::mt19937_64 rng(11);
  auto U = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  for (int iz = 0; iz < nz; ++iz)
    for (int iy = 0; iy < ny; ++iy)
      for (int ix = 0; ix < nx; ++ix) {
        const bool capsules = iz % 2 == 1;
        if (capsules && ix % 2 == 1) continue;
        const Vec3 v{U(-0.3, 0.3), U(-0.3, 0.3), U(-0.3, 0.3)}, w{U(-100, 100), U(-100, 100), U(-100, 100)};
        const Vec3 x{(ix + (capsules ? 1.0 : 0.5)) * p, (iy + 0.5) * p, (iz + 0.5) * p};
        sim.particles.add(capsules ? T::capsule(sim, 0, x, Vec3{1, 0, 0}, r, 2 * p - 0.15e-3, v, w)
                                   : T::sphere(sim, 0, x, r, v, w));
      }
  if (bonded) {
    sim.tables.set_bond(0, 0, 0, BondPairParams{2e10, 8e9, 1e5, 1e5, 0.8, true});
    sim.create_bonds_by_contact(1.1);
  }
}

State settle(int threads, int steps, int read_every = 1, bool bonded = false, bool sweep = true, int stretches = 0,
             bool advance = false, Index bound_from = Simulation{}.pair_bound_from) {
  const int before = backend::concurrency();
  backend::set_threads(threads);
  Simulation sim;
  fill_bed(sim, bonded);
  sim.sweep = sweep;
  sim.sweep_stretches = stretches;
  sim.pair_bound_from = bound_from;
  sim.initialize();
  State s;
  s.bonds = sim.bonds.size();
  for (int i = 1; i <= steps; ++i) {
    if (advance) {
      const int to = std::min(steps, (i + read_every - 1) / read_every * read_every);
      sim.advance(to - i + 1, true);
      i = to;
    } else {
      sim.step(i % read_every == 0 || i == steps);
    }
    s.touching = std::max(s.touching, sim.touching_pairs());
  }
  if (bonded) {
    Index intact, ten, sh;
    sim.bonds.count(intact, ten, sh);
    s.broken = ten + sh;
    sim.bonds.to_host();
    for (Index k = 0; k < sim.bonds.size(); ++k) s.bond_fn.push_back(sim.bonds.state_of(k).fn);
  }
  sim.particles.to_host();
  const ParticleStore& P = sim.particles;
  for (Index i = 0; i < P.size(); ++i) {
    s.x.push_back(P.x[i]); s.v.push_back(P.v[i]); s.w.push_back(P.w[i]); s.L.push_back(P.L[i]); s.q.push_back(P.q[i]);
  }
  s.rebuilds = sim.rebuilds();
  s.pairs = sim.candidate_pairs();
  s.split_pairs = sim.thread_split().pairs;
  s.split_finish = sim.thread_split().finish;
  for (std::size_t g = 0; g < sim.geometries.size(); ++g) s.walls.push_back(sim.geometry_force(static_cast<int>(g)));
  const Simulation::PhaseTimes& t = sim.phase_times();
  s.sweep_s = t.sweep;
  s.passes_s = t.pairs + t.bonds + t.finish;
  backend::set_threads(before);
  return s;
}

}  // namespace

TEST_CASE("determinism: 2520-element settling, 1 vs 2 threads and run to run, bitwise identical state", "[determinism]") {
  const int steps = 120;
  const State a = settle(1, steps);
  const State b = settle(2, steps);
  const State c = settle(2, steps);
  const State d = settle(2, steps, 1, false, false);   // the three passes, on 2 threads
  INFO("rebuilds " << a.rebuilds << ", candidate pairs " << a.pairs << ", max touching " << a.touching);
  // the run exercised what can break determinism: parallel loops (n >= kParallelMin),
  // contacts, and neighbour rebuilds
  CHECK(a.x.size() >= static_cast<std::size_t>(backend::kParallelMin));
  CHECK(a.pairs >= backend::kParallelMin);
  CHECK(a.touching > 100);
  CHECK(a.rebuilds >= 2);
  check_same_particles(a, b);
  CHECK(same(b.x, c.x));
  CHECK(same(b.v, c.v));
  CHECK(same(b.q, c.q));
  CHECK(same(b.w, c.w));
  CHECK(same(a.x, d.x));
  CHECK(same(a.v, d.v));
  CHECK(same(a.q, d.q));
  CHECK(same(a.w, d.w));
  // the 2-thread passes split their loops by the load balance, refitted while they ran
  CHECK(a.split_pairs.empty());
  if (CULM_BACKEND_ID == CULM_BACKEND_OPENMP) {
    for (const std::vector<double>* sp : {&d.split_pairs, &d.split_finish}) {
      REQUIRE(sp->size() == 2);
      CHECK((*sp)[0] + (*sp)[1] == Approx(1.0).margin(1e-12));
      CHECK((*sp)[0] > 0.05);
      CHECK((*sp)[1] > 0.05);
    }
  }
}

TEST_CASE("a step that fuses the next step's start into its last pass (step(false)) gives the bitwise state of "
          "separate passes, with contacts, walls, bonds (some breaking) and rebuilds, at 1 and 2 threads",
          "[determinism]") {
  for (bool bonded : {false, true}) {
    const int steps = bonded ? 400 : 120;
    const State a = settle(1, steps, 1, bonded);
    const State b = settle(1, steps, 7, bonded);
    const State c = settle(2, steps, 1000, bonded);
    INFO((bonded ? "bonded" : "unbonded") << ": rebuilds " << a.rebuilds << ", max touching " << a.touching
         << ", bonds " << a.bonds << ", broken " << a.broken);
    CHECK(a.rebuilds >= 2);
    // the contacts of the unbonded bed; the bonded one holds together long enough for none
    if (!bonded) CHECK(a.touching > 100);
    if (bonded) {
      CHECK(a.bonds > 1000);
      CHECK(a.broken > 10);
      CHECK(a.broken < a.bonds);
      CHECK(a.broken == b.broken);
      CHECK(same(a.bond_fn, b.bond_fn));
      CHECK(same(a.bond_fn, c.bond_fn));
    }
    check_same_particles(a, b);
    CHECK(same(a.x, c.x));
    CHECK(same(a.v, c.v));
    CHECK(same(a.w, c.w));
  }
}

TEST_CASE("max_speed stops a fused step (step(false)) and advance(20) at the same step as a plain one: at 10.25 g "
          "dt, step 11 (the speed after the kick, g dt s, not half a step on), for spheres and capsules",
          "[determinism]") {
  // A fused step's kick leaves its angular velocities to the next step's start, and checks
  // after it; the speed checked is still the one after the kick, not the one half a step on.
  const double dt = 1e-6, g = 9.81;
  for (bool capsules : {false, true})
    for (int how : {0, 1, 2}) {   // plain steps, fused steps, one advance() call
      const bool read_after = how == 0;
      Simulation sim;
      T::setup_tables(sim, {T::internode()}, T::coefficients(0.5, 0.3, 0.0));
      for (int k = 0; k < 9; ++k) {
        const Vec3 x{0.01 * k, 0, 0};
        if (capsules && k % 2 == 0) sim.particles.add(T::capsule(sim, 0, x, Vec3{0, 0.6, 0.8}, 1e-3, 4e-3, {}, {1, 2, 3}));
        else sim.particles.add(T::sphere(sim, 0, x, 1e-3, {}, {1, 2, 3}));
      }
      sim.settings.dt = dt;
      sim.settings.gravity = Vec3{0, 0, -g};
      sim.settings.max_speed = 10.25 * g * dt;   // exceeded by the kick of step 11 (and half a step before it)
      sim.initialize();
      std::int64_t stopped = 0;
      try {
        if (how == 2) sim.advance(20);
        else
          for (int s = 1; s <= 20; ++s) sim.step(read_after);
      } catch (const NumericalError&) {
        stopped = sim.step_count();
      }
      INFO((capsules ? "spheres and capsules" : "spheres")
           << (how == 0 ? ", plain steps" : how == 1 ? ", fused steps" : ", one advance(20)"));
      CHECK(stopped == 11);
    }
}

// Simulation::advance with an observer (culm bend takes its steps so): called after every
// step, with that step's time and wall forces, bitwise those of single steps; ending the
// advance early leaves the particles ahead as step(false) does, and the run goes on to the
// single steps' state bitwise. With and without the sweep, on 1 and 2 threads, bonded (bonds
// break, so goes end at rebuilds too).
TEST_CASE("advance with an observer: called after each step with the time and wall forces of single steps - ended "
          "early the state is ahead and the run goes on bitwise",
          "[determinism]") {
  const int before = backend::concurrency();
  const int steps = 400, stop_at = 161;
  for (int threads : {1, 2})
    for (bool sweep : {true, false}) {
      INFO(threads << " thread(s), " << (sweep ? "sweep" : "three passes"));
      backend::set_threads(threads);
      std::vector<double> t_ref, t_obs;
      std::vector<Vec3> f_ref, f_obs;
      Simulation a, b;
      for (Simulation* sim : {&a, &b}) {
        fill_bed(*sim, true);
        sim->sweep = sweep;
        sim->initialize();
      }
      for (int i = 1; i <= steps; ++i) {
        a.step(true);
        t_ref.push_back(a.time());
        for (int g = 0; g < 5; ++g) f_ref.push_back(a.geometry_force(g));
      }
      const auto each = [&]() {
        t_obs.push_back(b.time());
        for (int g = 0; g < 5; ++g) f_obs.push_back(b.geometry_force(g));
        return static_cast<int>(t_obs.size()) != stop_at;
      };
      CHECK(b.advance(steps, true, each) == stop_at);
      CHECK(b.state_ahead());
      CHECK(b.step_count() == stop_at);
      CHECK(b.advance(steps - stop_at, true, each) == steps - stop_at);
      CHECK(!b.state_ahead());
      CHECK(same(t_obs, t_ref));
      CHECK(same(f_obs, f_ref));
      CHECK(std::any_of(f_ref.begin(), f_ref.end(), [](Vec3 f) { return norm2(f) > 0; }));
      a.particles.to_host();
      b.particles.to_host();
      CHECK(a.rebuilds() == b.rebuilds());
      CHECK(a.rebuilds() > 1);
      CHECK(same(std::vector<Vec3>(a.particles.x.host(), a.particles.x.host() + a.particles.size()),
                 std::vector<Vec3>(b.particles.x.host(), b.particles.x.host() + b.particles.size())));
      CHECK(same(std::vector<Vec3>(a.particles.L.host(), a.particles.L.host() + a.particles.size()),
                 std::vector<Vec3>(b.particles.L.host(), b.particles.L.host() + b.particles.size())));
    }
  backend::set_threads(before);
}

// kernels::sweep_steps: the pairs, the bonds and the final pass run as one sweep over the
// sensor blocks (each block after the pairs and bonds its particles wait for), a stretch of
// blocks a thread, the blocks that another stretch's pairs or bonds involve after every
// stretch's pairs and bonds that involve them, and several steps in one go where the
// caller takes them in one advance() call. Each element gets the three passes' arithmetic in their order, so the state,
// the bonds' loads and the wall forces are bitwise those of the three passes, whatever the
// stretches (1, 2, 5, 13 of the 2520 elements' 40 blocks), on 1 and 2 threads, and on every
// dispatch path (lanes 1 to 8, the AVX-512 object's bonds and capsule pairs).
TEST_CASE("the sweep (pairs, bonds, final pass per block, a stretch a thread) gives the bitwise state of the three "
          "passes, with contacts, walls, bonds (some breaking) and rebuilds, on every dispatch path, and every path "
          "the state of the first",
          "[determinism]") {
  for (bool bonded : {false, true}) {
    const int steps = bonded ? 300 : 120;
    // the first path's state: every path computes each lane as the scalar code does, so
    // every path's state is this one bit for bit (the gathers and kernels of each width)
    bool first = true;
    State path0;
    const std::string paths = T::on_each_dispatch([&] {
      const State ref = settle(1, steps, 1, bonded, false);
      if (first) path0 = ref;
      first = false;
      {
        INFO("the three passes on the path of " << math::dispatch_lanes() << " lanes against the first path's");
        CHECK(ref.broken == path0.broken);
        CHECK(same(ref.bond_fn, path0.bond_fn));
        CHECK(same(ref.walls, path0.walls));
        check_same_particles(ref, path0);
      }
      CHECK(ref.sweep_s == 0);
      CHECK(ref.passes_s > 0);
      CHECK(ref.rebuilds >= 2);
      if (!bonded) CHECK(ref.touching > 100);
      if (bonded) CHECK(ref.broken > 10);
      // {threads, stretches, read every, advance}: one stretch, one a thread, more than
      // threads (on 1 and on 2), with the fused start; and the steps between reads in one
      // advance() call (goes of many steps, ended by the lists' builds, broken bonds and
      // reads)
      // {.., 1}: with the pair kernel's bound (Simulation::pair_bound_from = 0: the
      // displacements kept by every start, and the batches apart by the build's gaps passed
      // over) on this bed of 2520, whose pairs are mostly apart at the first build
      const int combos[11][5] = {{1, 1, 1, 0, 0}, {2, 2, 7, 0, 0}, {2, 13, 1, 0, 0}, {1, 5, 7, 0, 0},
                                 {1, 1, 1000, 1, 0}, {2, 2, 7, 1, 0}, {2, 2, 1000, 1, 0}, {2, 13, 40, 1, 0},
                                 {1, 1, 1, 0, 1}, {2, 2, 7, 1, 1}, {2, 13, 40, 1, 1}};
      for (const auto& combo : combos) {
        const int threads = combo[0], stretches = combo[1], read_every = combo[2];
        const bool advance = combo[3] != 0, bound = combo[4] != 0;
        const State a = settle(threads, steps, read_every, bonded, true, stretches, advance,
                               bound ? 0 : Simulation{}.pair_bound_from);
        INFO((bonded ? "bonded" : "unbonded") << ", " << threads << " thread(s), " << stretches
             << " stretch(es), read every " << read_every << " steps" << (advance ? " in one advance()" : "")
             << (bound ? ", the pairs' bound" : "") << ", lanes " << math::dispatch_lanes());
        CHECK(a.rebuilds == ref.rebuilds);
        // the sweep ran, the passes did not
        CHECK(a.sweep_s > 0);
        CHECK(a.passes_s == 0);
        CHECK(a.broken == ref.broken);
        CHECK(same(a.bond_fn, ref.bond_fn));
        CHECK(same(a.walls, ref.walls));
        check_same_particles(a, ref);
      }
    });
    std::printf("[sweep] %s bed, %d steps: the sweep (1, 2, 5, 13 stretches on 1 or 2 threads, a step or goes of "
                "steps a call) and the three passes bitwise equal on paths %s, and each path's state the first "
                "path's\n", bonded ? "bonded" : "unbonded", steps, paths.c_str());
  }
}

// build_sweep_plan: per sensor block, the pairs up to the block's row end and the bonds up
// to the last one whose lower-numbered particle lies before the block's end, a running
// maximum, so that bonds in any order are planned right; stretches at multiples of 8 of
// the pairs and bonds, and the blocks their elements reach in other stretches deferred.
TEST_CASE("sweep plan: pairs to each block's row end, bonds to the last one whose first particle is before it, "
          "stretches and the blocks they defer",
          "[determinism]") {
  const Index S = kernels::kSensorBlock, n = 3 * S - 5;   // 3 blocks, the last short
  std::vector<Index> pair_off(static_cast<std::size_t>(n + 1));
  for (Index i = 0; i <= n; ++i) pair_off[i] = 2 * i;   // two pairs a row: (i, i + 1), (i, i + 2) within n
  std::vector<int> pair_i, pair_j;   // in row order
  for (Index i = 0; i < n; ++i) {
    pair_i.insert(pair_i.end(), 2, static_cast<int>(i));
    pair_j.push_back(static_cast<int>(std::min(i + 1, n - 1)));
    pair_j.push_back(static_cast<int>(std::min(i + 2, n - 1)));
  }
  // bonds by lower particle: block 1, block 0, block 2, block 0, block 0 (with block 1)
  const std::vector<int> bi{int(S + 3), 5, int(2 * S), int(S - 1), int(2 * S - 1)};
  const std::vector<int> bj{int(S + 4), 1, int(2 * S + 1), int(S), 7};
  SweepPlanHost h = build_sweep_plan(n, pair_off, pair_i, pair_j, 5, bi.data(), bj.data(), 1);
  CHECK(h.pair_end == std::vector<Index>{2 * S, 4 * S, 2 * n});
  // block 0: bonds 1, 3, 4 (the last: 4, so 0..4); blocks 1, 2: nothing later
  CHECK(h.bond_end == std::vector<Index>{5, 5, 5});
  CHECK(h.stretch_at == std::vector<Index>{0, n});
  CHECK(h.stretch_pair == std::vector<Index>{0, 2 * n});
  CHECK(h.stretch_bond == std::vector<Index>{0, 5});
  CHECK(h.deferred_blocks.empty());
  const std::vector<int> bi2{5, int(S + 3), int(2 * S)}, bj2{1, int(S + 4), int(2 * S + 1)};
  h = build_sweep_plan(n, pair_off, pair_i, pair_j, 3, bi2.data(), bj2.data(), 1);
  CHECK(h.bond_end == std::vector<Index>{1, 2, 3});
  // three stretches: cuts between particles at even shares of the work (2 pairs and 3 for
  // the final pass a particle; the deferred blocks' final passes left out), the pairs and
  // bonds of each at the cuts rounded up to 8
  h = build_sweep_plan(n, pair_off, pair_i, pair_j, 3, bi2.data(), bj2.data(), 3);
  REQUIRE(h.stretch_at.size() == 4);
  CHECK(h.stretch_at.front() == 0);
  CHECK(h.stretch_at.back() == n);
  for (std::size_t s = 1; s < 3; ++s) {
    INFO("cut " << s << " at particle " << h.stretch_at[s]);
    CHECK(h.stretch_at[s] > h.stretch_at[s - 1]);
    CHECK(std::abs(static_cast<double>(h.stretch_at[s]) - static_cast<double>(s * n) / 3.0) < 0.1 * n);
    CHECK(h.stretch_pair[s] == std::min<Index>(2 * n, (pair_off[h.stretch_at[s]] + 7) / 8 * 8));
    // the bonds whose lower particle lies before the cut, rounded up (at most 3)
    Index before = 0;
    for (Index m = 0; m < 3; ++m)
      if (std::min(bi2[m], bj2[m]) < h.stretch_at[s]) before = m + 1;
    CHECK(h.stretch_bond[s] == std::min<Index>(3, (before + 7) / 8 * 8));
  }
  CHECK(h.stretch_pair.front() == 0);
  CHECK(h.stretch_pair.back() == 2 * n);
  CHECK(h.stretch_bond.back() == 3);
  // deferred: each block a cut passes through, and each block outside a stretch that one of
  // its pairs or bonds involves; no other
  const auto deferred_of = [&](const SweepPlanHost& plan) {
    const Index ns = static_cast<Index>(plan.stretch_at.size()) - 1;
    std::vector<unsigned char> d(3, 0);
    const auto stretch_of = [&](Index k) {
      Index s = 0;
      while (k >= plan.stretch_at[s + 1]) ++s;
      return s;
    };
    for (Index s = 1; s < ns; ++s)
      if (plan.stretch_at[s] % S != 0) d[plan.stretch_at[s] / S] = 1;
    for (Index s = 0; s < ns; ++s) {
      for (Index e = plan.stretch_pair[s]; e < plan.stretch_pair[s + 1]; ++e)
        for (Index k : {Index(pair_i[e]), Index(pair_j[e])})
          if (stretch_of(k) != s) d[k / S] = 1;
      for (Index m = plan.stretch_bond[s]; m < plan.stretch_bond[s + 1]; ++m)
        for (Index k : {Index(bi2[m]), Index(bj2[m])})
          if (stretch_of(k) != s) d[k / S] = 1;
    }
    return d;
  };
  const std::vector<unsigned char> want = deferred_of(h);
  CHECK(h.deferred == want);
  std::vector<Index> listed;
  for (Index blk = 0; blk < 3; ++blk)
    if (want[blk]) listed.push_back(blk);
  CHECK(h.deferred_blocks == listed);
  CHECK(!listed.empty());
  // each stretch's inner pairs and bonds: within its ranges, ends at multiples of 8 (or at
  // the range's end), none involving a deferred particle, and the longest such run
  const auto check_inner = [&](const SweepPlanHost& plan, const std::vector<int>& b_i, const std::vector<int>& b_j) {
    const Index ns = static_cast<Index>(plan.stretch_at.size()) - 1;
    REQUIRE(plan.inner_pair.size() == static_cast<std::size_t>(2 * ns));
    REQUIRE(plan.inner_bond.size() == static_cast<std::size_t>(2 * ns));
    const auto deferred_particle = [&](Index k) { return plan.deferred[k / S] != 0; };
    const auto pair_touches = [&](Index e) { return deferred_particle(pair_i[e]) || deferred_particle(pair_j[e]); };
    const auto bond_touches = [&](Index m) { return deferred_particle(b_i[m]) || deferred_particle(b_j[m]); };
    Index inner = 0;
    const auto check_run = [&](Index r0, Index r1, Index b, Index e, const auto& touches) {
      CHECK(r0 <= b);
      CHECK(b <= e);
      CHECK(e <= r1);
      CHECK((b % 8 == 0 || b == e));
      CHECK((e % 8 == 0 || e == r1 || b == e));
      for (Index k = b; k < e; ++k) CHECK(!touches(k));
      // the longest run: every aligned window of the range without a touching element
      Index longest = 0;
      for (Index x = r0; x < r1; x += 8)
        for (Index y = x;;) {
          const Index z = std::min(r1, y + 8);
          bool clear = true;
          for (Index k = y; k < z; ++k) clear = clear && !touches(k);
          if (!clear) break;
          y = z;
          longest = std::max(longest, y - x);
          if (y == r1) break;
        }
      CHECK(e - b == longest);
      inner += e - b;
    };
    for (Index t = 0; t < ns; ++t) {
      INFO("stretch " << t << " of " << ns);
      check_run(plan.stretch_pair[t], plan.stretch_pair[t + 1], plan.inner_pair[2 * t], plan.inner_pair[2 * t + 1],
                pair_touches);
      check_run(plan.stretch_bond[t], plan.stretch_bond[t + 1], plan.inner_bond[2 * t], plan.inner_bond[2 * t + 1],
                bond_touches);
    }
    return inner;
  };
  // three stretches of three blocks: every block deferred, nothing inner
  CHECK(want == std::vector<unsigned char>{1, 1, 1});
  CHECK(check_inner(h, bi2, bj2) == 0);
  // two, pairs only: the cut's block deferred, most pairs of the others inner
  const SweepPlanHost two = build_sweep_plan(n, pair_off, pair_i, pair_j, 0, nullptr, nullptr, 2);
  INFO("cut at " << two.stretch_at[1]);
  CHECK(std::count(two.deferred.begin(), two.deferred.end(), 1) == 1);
  CHECK(check_inner(two, {}, {}) > n);
  // one stretch: nothing deferred, its whole ranges inner
  h = build_sweep_plan(n, pair_off, pair_i, pair_j, 3, bi2.data(), bj2.data(), 1);
  CHECK(h.inner_pair == std::vector<Index>{0, 2 * n});
  CHECK(h.inner_bond == std::vector<Index>{0, 3});
  h = build_sweep_plan(n, pair_off, pair_i, pair_j, 0, nullptr, nullptr, 8);   // more stretches than blocks: one a block
  CHECK(h.bond_end == std::vector<Index>{0, 0, 0});
  CHECK(h.stretch_at.size() == 4);
  // a block's pairs in any order within its rows' slots (the pair arrays' order with
  // capsules, pair_slots): here reversed; the plan reads each slot's particles
  for (Index b = 0; b < n; b += S) {
    const auto e0 = static_cast<std::ptrdiff_t>(pair_off[b]), e1 = static_cast<std::ptrdiff_t>(pair_off[std::min(n, b + S)]);
    std::reverse(pair_i.begin() + e0, pair_i.begin() + e1);
    std::reverse(pair_j.begin() + e0, pair_j.begin() + e1);
  }
  for (int ns : {2, 3}) {
    INFO(ns << " stretches, each block's pairs reversed");
    h = build_sweep_plan(n, pair_off, pair_i, pair_j, 3, bi2.data(), bj2.data(), ns);
    CHECK(h.pair_end == std::vector<Index>{2 * S, 4 * S, 2 * n});
    CHECK(h.deferred == deferred_of(h));
    CHECK(std::count(h.deferred.begin(), h.deferred.end(), 1) >= 1);
    check_inner(h, bi2, bj2);
  }
}

TEST_CASE("kinetic_energy() after step(false) refuses: the particles are half a step ahead", "[determinism]") {
  const Material grain{"grain", 1.0e7, 0.3, 1000.0};
  Simulation sim;
  T::setup_tables(sim, {grain}, T::coefficients(0.4, 0.5, 0.05));
  sim.particles.add(T::sphere(sim, 0, Vec3{0, 0, 0}, 1e-3, Vec3{1, 0, 0}, Vec3{}));
  sim.initialize();
  sim.step(false);
  CHECK(sim.state_ahead());
  CHECK_THROWS_AS(sim.kinetic_energy(), std::logic_error);
  sim.step();
  CHECK_FALSE(sim.state_ahead());
  CHECK(sim.kinetic_energy() > 0);
}

TEST_CASE("determinism through the CLI: culm run examples/settle.toml --threads 1 and 2 write identical frames and series",
          "[determinism][cli]") {
  T::ScratchDir dir("determinism_cli");
  const std::string deck = T::quote(std::string(CULM_SOURCE_DIR) + "/examples/settle.toml");
  // a shortened run: the first impacts on the floor and among the grains
  const std::string common = " --quiet --set simulation.duration=0.1 --set output.interval=0.02";
  const auto r1 = T::run_culm("run " + deck + " --threads 1 --out " + T::quote((dir.path / "t1").string()) + common);
  const auto r2 = T::run_culm("run " + deck + " --threads 2 --out " + T::quote((dir.path / "t2").string()) + common);
  INFO(r1.output << r2.output);
  REQUIRE(r1.exit_code == 0);
  REQUIRE(r2.exit_code == 0);
  output::ResultFile f1(dir.path / "t1" / "result.h5"), f2(dir.path / "t2" / "result.h5");
  CHECK(f1.int_attribute("threads") == 1);
  // only the OpenMP backend runs threads; Debian's Kokkos has the Serial space alone
  CHECK(f2.int_attribute("threads") == (CULM_BACKEND_ID == CULM_BACKEND_OPENMP ? 2 : 1));
  const auto frames = f1.frame_names();
  REQUIRE(frames == f2.frame_names());
  REQUIRE(frames.size() >= 5);
  int datasets = 0;
  for (const auto& fr : frames) {
    const std::string g = "/frames/" + fr;
    const auto names = f1.list(g);
    REQUIRE(names == f2.list(g));
    CHECK(f1.double_attribute("time", g) == f2.double_attribute("time", g));
    for (const auto& n : names) {
      const auto a = f1.read_double(g + "/" + n), b = f2.read_double(g + "/" + n);
      INFO(g << "/" << n);
      CHECK(a.dims == b.dims);
      CHECK(same(a.data, b.data));
      ++datasets;
    }
  }
  for (const auto& s : f1.list("/series")) {
    const auto a = f1.read_double("/series/" + s + "/value"), b = f2.read_double("/series/" + s + "/value");
    INFO("/series/" << s);
    CHECK(same(a.data, b.data));
  }
  // the grains moved: the last frame differs from the first
  const auto p0 = f1.read_double("/frames/" + frames.front() + "/position");
  const auto pn = f1.read_double("/frames/" + frames.back() + "/position");
  CHECK(!same(p0.data, pn.data));
  CHECK(datasets > 20);
}
