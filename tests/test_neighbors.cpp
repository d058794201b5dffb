// Neighbour candidates against a brute-force O(N^2) list (STYLE, tests): at every build
// the list is exactly the pairs (i < j, same world) whose surface gap is below the skin;
// between builds every touching pair is in it. Degenerate inputs: 0 and 1 particle, all
// in one cell, particles exactly on cell faces, several worlds.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "core/grid.hpp"
#include "kernels/capsule.hpp"
#include "test_helpers.hpp"

using namespace culm;
using namespace culm::math;
namespace T = culm::test;
using PairList = std::vector<std::pair<int, int>>;

namespace {

/// Surface gap of particles i and j (negative when they overlap), from their axis segments.
double gap(const ParticleStore& P, Index i, Index j) {
  const auto si = kernels::capsule_segment(P.x[i], rotate(P.q[i], Vec3{0, 0, 1}), P.hl[i]);
  const auto sj = kernels::capsule_segment(P.x[j], rotate(P.q[j], Vec3{0, 0, 1}), P.hl[j]);
  return -kernels::segment_contact(si.P, si.d, P.radius[i], sj.P, sj.d, P.radius[j]).overlap;
}

/// Surface gap of two particle specifications (before they are added).
double spec_gap(const ParticleSpec& a, const ParticleSpec& b) {
  auto seg = [](const ParticleSpec& s) {
    const double hl = s.length > 2 * s.radius ? 0.5 * s.length - s.radius : 0.0;
    return kernels::capsule_segment(s.position, rotate(normalized(s.orientation), Vec3{0, 0, 1}), hl);
  };
  const auto sa = seg(a), sb = seg(b);
  return -kernels::segment_contact(sa.P, sa.d, a.radius, sb.P, sb.d, b.radius).overlap;
}

/// Brute force: pairs i < j of one world with gap < limit, sorted; pairs within a relative
/// 1e-9 of the limit (undecidable in floating point) go to `border` instead.
PairList brute(Simulation& sim, double limit, PairList* border = nullptr) {
  sim.particles.to_host();
  const ParticleStore& P = sim.particles;
  PairList out;
  for (Index i = 0; i < P.size(); ++i)
    for (Index j = i + 1; j < P.size(); ++j) {
      if (P.world[i] != P.world[j]) continue;
      const double g = gap(P, i, j);
      const double eps = 1e-9 * (P.radius[i] + P.radius[j] + P.hl[i] + P.hl[j]);
      if (std::fabs(g - limit) <= eps) { if (border) border->emplace_back(i, j); continue; }
      if (g < limit) out.emplace_back(static_cast<int>(i), static_cast<int>(j));
    }
  return out;
}

/// The simulation's list with borderline pairs removed, after checking it is sorted, i < j.
PairList listed(Simulation& sim, const PairList& border) {
  PairList c = sim.candidate_list();
  CHECK(std::is_sorted(c.begin(), c.end()));
  for (const auto& p : c) CHECK(p.first < p.second);
  CHECK(std::adjacent_find(c.begin(), c.end()) == c.end());
  PairList out;
  for (const auto& p : c)
    if (!std::binary_search(border.begin(), border.end(), p)) out.push_back(p);
  return out;
}

void check_equal_to_brute(Simulation& sim) {
  PairList border;
  const PairList b = brute(sim, sim.skin(), &border);
  std::sort(border.begin(), border.end());
  const PairList c = listed(sim, border);
  INFO(sim.particles.size() << " particles, skin " << sim.skin() << ": " << c.size() << " listed, " << b.size()
                            << " by brute force, " << border.size() << " on the border");
  CHECK(c == b);
}

}  // namespace

TEST_CASE("neighbour list == brute force at every build, touching pairs always listed, over rebuilds (mixed capsules "
          "and spheres in a box, random motion)",
          "[neighbors]") {
  const Material A = T::internode(), S = T::steel();
  Simulation sim;
  T::setup_tables(sim, {A, S}, T::coefficients(0.9, 0.3, 0.05));
  std::mt19937_64 rng(42);
  auto U = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  const double box = 10e-3;
  for (const Vec3& n : {Vec3{1, 0, 0}, Vec3{-1, 0, 0}, Vec3{0, 1, 0}, Vec3{0, -1, 0}, Vec3{0, 0, 1}, Vec3{0, 0, -1}})
    sim.geometries.push_back(T::plane(1, (n.x + n.y + n.z < 0) ? Vec3{box, box, box} : Vec3{0, 0, 0}, n));
  // random non-overlapping placement: half spheres, half capsules, random axes
  std::vector<ParticleSpec> specs;
  for (int tries = 0; specs.size() < 150 && tries < 200000; ++tries) {
    const bool cap = specs.size() % 2 == 1;
    const double r = U(0.5e-3, 0.8e-3), len = cap ? U(2.2 * r, 6e-3) : 0.0;
    const double reach = cap ? 0.5 * len : r;
    const Vec3 x{U(reach, box - reach), U(reach, box - reach), U(reach, box - reach)};
    const Vec3 axis = unit(Vec3{U(-1, 1), U(-1, 1), U(-1, 1)});
    ParticleSpec s = cap ? T::capsule(sim, 0, x, axis, r, len) : T::sphere(sim, 0, x, r);
    s.velocity = Vec3{U(-2, 2), U(-2, 2), U(-2, 2)};
    s.angular_velocity = Vec3{U(-1500, 1500), U(-1500, 1500), U(-1500, 1500)};
    bool clash = false;
    for (const auto& o : specs) clash = clash || spec_gap(o, s) < 0.02e-3;
    if (!clash) specs.push_back(s);
  }
  const int placed = static_cast<int>(specs.size());
  for (const auto& s : specs) sim.particles.add(s);
  REQUIRE(placed == 150);
  sim.initialize();
  check_equal_to_brute(sim);
  Index last_build = sim.rebuilds();
  int builds_checked = 0, max_touching = 0;
  long touching_total = 0;
  for (int s = 0; s < 2500; ++s) {
    sim.step();
    if (sim.rebuilds() != last_build) {  // rebuilt during this step, at the current positions
      last_build = sim.rebuilds();
      check_equal_to_brute(sim);
      ++builds_checked;
    }
    const PairList touching = brute(sim, 0.0);
    const PairList c = sim.candidate_list();
    int missing = 0;
    for (const auto& p : touching)
      if (!std::binary_search(c.begin(), c.end(), p)) ++missing;
    if (missing) FAIL_CHECK("step " << s << ": " << missing << " touching pairs are not candidates");
    CHECK(sim.touching_pairs() == static_cast<Index>(touching.size()));
    max_touching = std::max<int>(max_touching, static_cast<int>(touching.size()));
    touching_total += static_cast<long>(touching.size());
  }
  INFO("rebuilds checked " << builds_checked << ", max touching pairs " << max_touching);
  if (std::getenv("CULM_TEST_VERBOSE"))
    std::printf("neighbours: %d builds checked, %ld touching pair-steps, at most %d at once, %lld candidates now\n",
                builds_checked, touching_total, max_touching, static_cast<long long>(sim.candidate_pairs()));
  CHECK(builds_checked >= 10);
  CHECK(touching_total > 100);  // the motion did bring particles into contact
}

TEST_CASE("neighbour list degenerate inputs: 0 and 1 particle", "[neighbors]") {
  const Material A = T::internode();
  SECTION("no particle") {
    Simulation sim;
    T::setup_tables(sim, {A}, T::coefficients(0.5, 0.5, 0.0));
    sim.settings.dt = 1e-7;
    sim.settings.skin = 1e-4;
    sim.initialize();
    CHECK(sim.candidate_list().empty());
    for (int s = 0; s < 5; ++s) sim.step();
    sim.rebuild_neighbours();
    CHECK(sim.candidate_list().empty());
    CHECK(sim.touching_pairs() == 0);
  }
  SECTION("one particle, moving across many skins") {
    Simulation sim;
    T::setup_tables(sim, {A}, T::coefficients(0.5, 0.5, 0.0));
    sim.particles.add(T::capsule(sim, 0, Vec3{0, 0, 0}, Vec3{1, 1, 0}, 0.5e-3, 3e-3, Vec3{5, 0, 0}, Vec3{0, 0, 2000}));
    sim.initialize();
    CHECK(sim.candidate_list().empty());
    for (int s = 0; s < 500; ++s) sim.step();
    CHECK(sim.rebuilds() > 2);
    CHECK(sim.candidate_list().empty());
  }
}

TEST_CASE("neighbour list == brute force: all in one cell, particles exactly on cell faces, several worlds",
          "[neighbors]") {
  const Material A = T::internode();
  std::mt19937_64 rng(5);
  auto U = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  SECTION("all in one cell: one long capsule sets the cell size, 40 small spheres inside it") {
    Simulation sim;
    T::setup_tables(sim, {A}, T::coefficients(0.5, 0.5, 0.0));
    sim.settings.skin = 0.05e-3;
    sim.particles.add(T::capsule(sim, 0, Vec3{0, 0, 0}, Vec3{1, 0, 0}, 0.5e-3, 20e-3));
    for (int k = 0; k < 40; ++k)
      sim.particles.add(T::sphere(sim, 0, Vec3{U(-2e-3, 2e-3), U(-2e-3, 2e-3), U(-2e-3, 2e-3)}, U(0.1e-3, 0.3e-3)));
    sim.initialize();
    check_equal_to_brute(sim);
    CHECK(!sim.candidate_list().empty());
  }
  SECTION("on cell faces: coordinates at exact multiples of the cell size 2 r_bound + skin") {
    for (bool capsules : {false, true}) {
      Simulation sim;
      T::setup_tables(sim, {A}, T::coefficients(0.5, 0.5, 0.0));
      const double r = 0.5e-3, len = capsules ? 2e-3 : 0.0, skin = 0.1e-3;
      const double rb = capsules ? 0.5 * len : r;
      const double cell = 2 * rb + skin;  // find_candidates' cell edge; the lowest particle is at 0
      sim.settings.skin = skin;
      sim.particles.add(T::sphere(sim, 0, Vec3{0, 0, 0}, r));
      for (int k = 0; k < 300; ++k) {
        Vec3 x;
        for (int d = 0; d < 3; ++d) {
          const double c = U(0, 1);
          // on a face, at half a cell (the middle of a cell), or anywhere
          x[d] = c < 0.6 ? std::floor(U(0, 6)) * cell : (c < 0.8 ? (std::floor(U(0, 6)) + 0.5) * cell : U(0, 6 * cell));
        }
        sim.particles.add(capsules ? T::capsule(sim, 0, x, Vec3{U(-1, 1), U(-1, 1), U(-1, 1)}, r, len)
                                   : T::sphere(sim, 0, x, r));
      }
      sim.initialize();
      INFO((capsules ? "capsules" : "spheres"));
      check_equal_to_brute(sim);
    }
  }
  SECTION("two worlds on top of each other: no pair across worlds") {
    Simulation sim;
    sim.tables.materials = {A};
    sim.tables.resize(2);
    sim.tables.set_contact(0, 0, 0, T::coefficients(0.5, 0.5, 0.0));
    sim.tables.set_contact(1, 0, 0, T::coefficients(0.5, 0.5, 0.0));
    sim.settings.gravity = Vec3{0, 0, 0};
    for (int k = 0; k < 200; ++k) {
      ParticleSpec s = T::capsule(sim, 0, Vec3{U(0, 8e-3), U(0, 8e-3), U(0, 8e-3)}, Vec3{U(-1, 1), U(-1, 1), U(-1, 1)},
                                  0.4e-3, U(0.8e-3, 3e-3));
      s.world = k % 2;
      sim.particles.add(s);
    }
    sim.initialize();
    check_equal_to_brute(sim);
    sim.particles.to_host();
    for (const auto& p : sim.candidate_list()) CHECK(sim.particles.world[p.first] == sim.particles.world[p.second]);
  }
}

TEST_CASE("geometry candidates: a plane and a roller moving onto resting particles from 30 skins away touch them "
          "at the analytic time gap / speed, to one step",
          "[neighbors][geometry]") {
  // The geometry list is built with the pairs and kept while geometries move less than
  // half the skin: a geometry approaching from far must still be met on time.
  const Material A = T::internode(), S = T::steel();
  const double r = 0.8e-3, speed = 0.5;
  const double skin = 0.1 * 2 * r;  // the default: 0.1 of the smallest diameter
  const double start = 30 * skin;
  for (int kind = 0; kind < 2; ++kind) {
    Geometry g;
    if (kind == 0) {
      g = T::plane(1, Vec3{0, 0, -r - start}, Vec3{0, 0, 1});  // under both, rising
    } else {
      g = T::roller(1, Vec3{0, 0, -r - 2e-3 - start}, Vec3{0, 1, 0}, 2e-3, 40 * r);  // along y, under both
    }
    g.velocity = Vec3{0, 0, speed};
    Simulation fresh;
    T::setup_tables(fresh, {A, S}, T::coefficients(0.5, 0.5, 0.0));
    fresh.particles.add(T::sphere(fresh, 0, Vec3{0, 0, 0}, r));
    fresh.particles.add(T::capsule(fresh, 0, Vec3{0, 10 * r, 0}, Vec3{1, 0, 0}, r, 8 * r));
    fresh.geometries.push_back(g);
    fresh.initialize();
    REQUIRE(fresh.skin() == Approx(skin));
    const double t_contact = start / speed;
    const Index builds0 = fresh.rebuilds();
    double t_first = -1;
    while (fresh.time() < 1.5 * t_contact) {
      fresh.step();
      if (t_first < 0 && norm(fresh.geometry_force(0)) > 0) t_first = fresh.time();
    }
    INFO((kind == 0 ? "plane" : "roller") << ": first force at " << t_first << " s, analytic " << t_contact
                                         << " s, dt " << fresh.dt());
    REQUIRE(t_first > 0);
    CHECK(std::fabs(t_first - t_contact) <= 1.01 * fresh.dt());
    // the list was rebuilt because the geometry moved (the particles rest)
    CHECK(fresh.rebuilds() - builds0 >= 50);
    // both particles are pushed up: the capsule (lying flat) as well as the sphere
    fresh.particles.to_host();
    CHECK(fresh.particles.v[0].z > 0);
    CHECK(fresh.particles.v[1].z > 0);
  }
}

TEST_CASE("geometry candidates (kernels::geometry_candidate): a capsule is listed exactly when its axis segment "
          "comes within r + skin of the roller's axis segment + R, or of the plane (brute-force distance over 2001 "
          "points of its axis)",
          "[neighbors][geometry]") {
  // The build lists a particle's geometries by its axis segment, not its bounding sphere
  // (the bending sample's capsules lie along the rollers' sides). Listed too rarely, a
  // contact is missed; too often, it only costs. Brute force: the distance of 2001 points of
  // the capsule's axis to the roller's axis segment (exact for a point) or to the plane; it
  // overestimates the segment's by at most half a sample spacing, the tolerance.
  const double r = 0.8e-3, hl = 4e-3, skin = 0.16e-3;
  kernels::GeomDesc roller;
  roller.kind = 1;
  roller.point = Vec3{0, 0, 0};
  roller.dir = Vec3{0, 1, 0};
  roller.radius = 5e-3;
  roller.half_length = 20e-3;
  kernels::GeomDesc plane;
  plane.kind = 0;
  plane.point = Vec3{0, 0, -5e-3};
  plane.dir = Vec3{0, 0, 1};
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int listed[2] = {0, 0}, sphere_only = 0, checked = 0;
  for (int trial = 0; trial < 20000; ++trial) {
    const kernels::GeomDesc& G = trial % 2 ? plane : roller;
    // centres up to 16 mm from the roller's axis and along it past its ends
    const Vec3 x{16e-3 * u(rng), 25e-3 * u(rng), 16e-3 * u(rng)};
    const Vec3 a{u(rng), u(rng), u(rng)};
    const Vec3 axis = (1.0 / norm(a)) * a;
    const kernels::Segment s = kernels::capsule_segment(x, axis, hl);
    double dmin = 1e300;
    for (int q = 0; q <= 2000; ++q) {
      const Vec3 P = s.P + (q / 2000.0) * s.d;
      double d;
      if (G.kind == 1) {
        const double along = clamp(dot(P - G.point, G.dir), -G.half_length, G.half_length);
        d = norm(P - (G.point + along * G.dir)) - G.radius;
      } else {
        d = dot(P - G.point, G.dir);
      }
      dmin = std::min(dmin, d);
    }
    const double tol = 0.5 * norm(s.d) / 2000, lim = r + skin;
    const bool cand = kernels::geometry_candidate(G, x, axis, hl, r, skin);
    INFO("trial " << trial << ": axis gap " << dmin << " m, r + skin " << lim << " m");
    if (dmin < lim - tol) CHECK(cand);
    if (dmin > lim + tol) CHECK(!cand);
    // a sphere of radius r (hl = 0) at x: the bounding test, exact for a point
    const double dsphere = G.kind == 1 ? norm(x - (G.point + clamp(dot(x - G.point, G.dir), -G.half_length,
                                                                     G.half_length) * G.dir)) - G.radius
                                       : dot(x - G.point, G.dir);
    if (std::fabs(dsphere - lim) > 1e-12) CHECK(kernels::geometry_candidate(G, x, axis, 0.0, r, skin) == (dsphere < lim));
    listed[G.kind] += cand ? 1 : 0;
    sphere_only += (!cand && kernels::geometry_within(G, x, r + hl + skin)) ? 1 : 0;
    ++checked;
  }
  std::printf("geometry candidates: %d capsules, %d listed by a roller and %d by the plane, %d more by the bounding "
              "sphere alone\n", checked, listed[1], listed[0], sphere_only);
  // the cases occur: both listed and not, and capsules the bounding sphere would have listed
  CHECK(listed[1] > 500);
  CHECK(listed[0] > 500);
  CHECK(sphere_only > 500);
}

// The gather's order (kernels::gather_particles, IncidenceView): each particle sums its
// pairs as first, then as second (both in pair order), then its bonds (in bond order),
// taking F and Ti where it is first, -F and Tj where it is second. build_load_list's
// entries are checked one by one on a small case, and the gather's sums bit for bit
// against those written out in that order.
// kernels::gather_particles for W particles k0.., its sums as vectors
template <int W, bool PairsOnly = false>
static void gather_into(const kernels::ParticleView& p, const kernels::LoadArrays& la, const kernels::IncidenceView& inc,
                        Vec3 g, Index k0, Vec3* F, Vec3* T) {
  kernels::LoadSums<W> S;
  if (la.skip_apart) kernels::gather_particles<W, PairsOnly, true>(p, la, inc, g, k0, S, 0);
  else kernels::gather_particles<W, PairsOnly>(p, la, inc, g, k0, S, 0);
  for (int l = 0; l < W; ++l) {
    F[l] = Vec3{S.fx[l], S.fy[l], S.fz[l]};
    T[l] = Vec3{S.tx[l], S.ty[l], S.tz[l]};
  }
}

TEST_CASE("load list: pairs as first, as second, then bonds, in order, and the gather sums them with their signs",
          "[neighbors]") {
  // 4 particles; pairs (i < j) 0:(0,1) 1:(0,2) 2:(1,3) 3:(2,3); bonds 0:(1,0) 1:(2,3)
  const Index n = 4;
  const std::vector<Index> pair_off{0, 2, 3, 4, 4};
  const std::vector<int> pair_i{0, 0, 1, 2}, pair_j{1, 2, 3, 3};
  const std::vector<int> bond_i{1, 2}, bond_j{0, 3};
  std::vector<Index> off;
  std::vector<kernels::LoadEntry> load;
  build_load_list(n, pair_off, pair_j, 2, bond_i.data(), bond_j.data(), off, load);
  // an entry: its pair's or bond's Vec3's byte offset in the loads
  const Index B = static_cast<Index>(sizeof(Vec3));
  using K = kernels::LoadKind;
  CHECK(off == std::vector<Index>{0, 3, 6, 9, 12});
  // an entry: half the byte offset, the kind in the low two bits
  const auto entry = [](Index bytes, K kind) { return static_cast<kernels::LoadEntry>(bytes / 2 + kind); };
  CHECK(load == std::vector<kernels::LoadEntry>{entry(0 * B, K::kPairFirst), entry(1 * B, K::kPairFirst), entry(0 * B, K::kBondSecond),
                                                entry(2 * B, K::kPairFirst), entry(0 * B, K::kPairSecond), entry(0 * B, K::kBondFirst),
                                                entry(3 * B, K::kPairFirst), entry(1 * B, K::kPairSecond), entry(1 * B, K::kBondFirst),
                                                entry(2 * B, K::kPairSecond), entry(3 * B, K::kPairSecond), entry(1 * B, K::kBondSecond)});

  // loads with distinct values, summed by the gather and in the order written out
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  auto rv = [&]() { return Vec3{u(rng), u(rng), u(rng)}; };
  std::vector<Vec3> pF(4), pTi(4), pTj(4), bF(2), bTi(2), bTj(2);
  for (Index e = 0; e < 4; ++e) { pF[e] = rv(); pTi[e] = rv(); pTj[e] = rv(); }
  for (Index m = 0; m < 2; ++m) { bF[m] = 1e3 * rv(); bTi[m] = 1e3 * rv(); bTj[m] = 1e3 * rv(); }
  ParticleStore P;
  for (Index k = 0; k < n; ++k) {
    ParticleSpec s;
    s.position = Vec3{double(k), 0, 0};
    s.radius = 0.5;
    s.density = 1000.0 * (1 + k);
    s.external_force = rv();
    P.add(s);
  }
  kernels::PairView c;
  c.n = 4;
  c.F = {pF.data(), 4}; c.Ti = {pTi.data(), 4}; c.Tj = {pTj.data(), 4};
  kernels::BondView b;
  b.n = 2;
  b.F = {bF.data(), 2}; b.Ti = {bTi.data(), 2}; b.Tj = {bTj.data(), 2};
  kernels::IncidenceView inc;
  inc.off = {off.data(), n + 1};
  inc.load = {load.data(), static_cast<Index>(load.size())};
  const Vec3 g{0.1, -0.2, -9.81};
  P.to_device();
  const kernels::ParticleView pv = P.view();
  // particle k's sums written out in the gather's order (with its bonds, or without)
  const auto written_out = [&](Index k, bool bonds, Vec3& Fw, Vec3& Tw) {
    Fw = P.mass[k] * g + P.fext[k];
    Tw = Vec3{0, 0, 0};
    for (Index e = 0; e < 4; ++e)
      if (pair_i[e] == k) { Fw += pF[e]; Tw += pTi[e]; }
    for (Index e = 0; e < 4; ++e)
      if (pair_j[e] == k) { Fw -= pF[e]; Tw += pTj[e]; }
    for (Index m = 0; bonds && m < 2; ++m) {
      if (bond_i[m] == k) { Fw += bF[m]; Tw += bTi[m]; }
      if (bond_j[m] == k) { Fw -= bF[m]; Tw += bTj[m]; }
    }
  };
  for (Index k = 0; k < n; ++k) {
    Vec3 Fw, Tw;
    written_out(k, true, Fw, Tw);
    Vec3 Fg, Tg;
    gather_into<1>(pv, kernels::load_arrays(pv, c, b), inc, g, k, &Fg, &Tg);
    INFO("particle " << k);
    CHECK(std::memcmp(&Fg, &Fw, sizeof(Vec3)) == 0);
    CHECK(std::memcmp(&Tg, &Tw, sizeof(Vec3)) == 0);
  }
  // the particles' loops interleaved (4 at once, 2 at once from particle 1), with lists of
  // uneven lengths (1, 3, 0 and 8 of the same entries): each particle's sum is the one it
  // makes alone, bit for bit
  for (const std::vector<Index>& uneven : {off, std::vector<Index>{0, 1, 4, 4, 12}}) {
    kernels::IncidenceView v = inc;
    v.off = {const_cast<Index*>(uneven.data()), n + 1};
    Vec3 F1[4], T1[4], F4[4], T4[4], F2[2], T2[2];
    for (Index k = 0; k < n; ++k) gather_into<1>(pv, kernels::load_arrays(pv, c, b), v, g, k, &F1[k], &T1[k]);
    gather_into<4>(pv, kernels::load_arrays(pv, c, b), v, g, 0, F4, T4);
    gather_into<2>(pv, kernels::load_arrays(pv, c, b), v, g, 1, F2, T2);
    CHECK(std::memcmp(F4, F1, sizeof(F1)) == 0);
    CHECK(std::memcmp(T4, T1, sizeof(T1)) == 0);
    CHECK(std::memcmp(F2, F1 + 1, sizeof(F2)) == 0);
    CHECK(std::memcmp(T2, T1 + 1, sizeof(T2)) == 0);
  }
  // without bonds (LoadArrays::pairs_only): the pairs' loads alone, the same sums by the
  // general loop and by the one that knows every entry is a pair's
  std::vector<Index> offp;
  std::vector<kernels::LoadEntry> loadp;
  build_load_list(n, pair_off, pair_j, 0, nullptr, nullptr, offp, loadp);
  kernels::IncidenceView incp;
  incp.off = {offp.data(), n + 1};
  incp.load = {loadp.data(), static_cast<Index>(loadp.size())};
  kernels::BondView none;
  const kernels::LoadArrays lp = kernels::load_arrays(pv, c, none);
  CHECK(lp.pairs_only);
  CHECK_FALSE(kernels::load_arrays(pv, c, b).pairs_only);
  Vec3 Fp[4], Tp[4], Fq[4], Tq[4];
  gather_into<4, true>(pv, lp, incp, g, 0, Fp, Tp);
  gather_into<4, false>(pv, lp, incp, g, 0, Fq, Tq);
  for (Index k = 0; k < n; ++k) {
    Vec3 Fw, Tw;
    written_out(k, false, Fw, Tw);
    INFO("particle " << k << ", pairs only");
    CHECK(std::memcmp(&Fp[k], &Fw, sizeof(Vec3)) == 0);
    CHECK(std::memcmp(&Tp[k], &Tw, sizeof(Vec3)) == 0);
    CHECK(std::memcmp(&Fq[k], &Fw, sizeof(Vec3)) == 0);
    CHECK(std::memcmp(&Tq[k], &Tw, sizeof(Vec3)) == 0);
  }
  // pairs apart (touching 0 after the pair pass) hold zero loads: the gather that passes
  // over their entries (LoadArrays::skip_apart: where most pairs were apart at the build
  // and the core keeps the particles' displacements, in a large store) gives the sums of
  // the one that reads them, bit for bit, one particle at a time and four at once; with rows
  // that are not zero it leaves exactly those pairs out, so it does pass over them
  std::vector<unsigned char> touching{1, 0, 1, 0};
  c.touching = {touching.data(), 4};
  std::vector<double> moved(4, 0.0);
  kernels::ParticleView large = pv;
  large.moved = {moved.data(), 4};
  CHECK_FALSE(kernels::load_arrays(large, c, b).skip_apart);   // not sparse
  c.sparse = true;
  CHECK_FALSE(kernels::load_arrays(pv, c, b).skip_apart);      // no displacements kept
  CHECK(kernels::load_arrays(large, c, b).skip_apart);
  std::vector<Vec3> zF = pF, zTi = pTi, zTj = pTj;
  for (Index e : {1, 3}) zF[e] = zTi[e] = zTj[e] = Vec3{0, 0, 0};
  kernels::PairView z = c;
  z.F = {zF.data(), 4}; z.Ti = {zTi.data(), 4}; z.Tj = {zTj.data(), 4};
  for (const bool bonds : {true, false}) {
    const kernels::BondView& bv = bonds ? b : none;
    const kernels::IncidenceView& iv = bonds ? inc : incp;
    kernels::LoadArrays read = kernels::load_arrays(pv, z, bv), skip = read, skip_rows = kernels::load_arrays(pv, c, bv);
    skip.skip_apart = skip_rows.skip_apart = true;
    Vec3 Fr[4], Tr[4], Fs[4], Ts[4], Fn[4], Tn[4];
    for (Index k = 0; k < n; ++k) {
      gather_into<1>(pv, read, iv, g, k, &Fr[k], &Tr[k]);
      gather_into<1>(pv, skip_rows, iv, g, k, &Fn[k], &Tn[k]);
    }
    gather_into<4>(pv, skip, iv, g, 0, Fs, Ts);
    CHECK(std::memcmp(Fs, Fr, sizeof(Fr)) == 0);
    CHECK(std::memcmp(Ts, Tr, sizeof(Tr)) == 0);
    for (Index k = 0; k < n; ++k) {
      Vec3 Fw = P.mass[k] * g + P.fext[k], Tw{0, 0, 0};
      for (Index e : {0, 2}) {
        if (pair_i[e] == k) { Fw += pF[e]; Tw += pTi[e]; }
      }
      for (Index e : {0, 2})
        if (pair_j[e] == k) { Fw -= pF[e]; Tw += pTj[e]; }
      for (Index m = 0; bonds && m < 2; ++m) {
        if (bond_i[m] == k) { Fw += bF[m]; Tw += bTi[m]; }
        if (bond_j[m] == k) { Fw -= bF[m]; Tw += bTj[m]; }
      }
      INFO("particle " << k << (bonds ? ", with bonds" : ", pairs only") << ": the rows of the pairs apart not read");
      CHECK(std::memcmp(&Fn[k], &Fw, sizeof(Vec3)) == 0);
      CHECK(std::memcmp(&Tn[k], &Tw, sizeof(Vec3)) == 0);
    }
  }
}

// Simulation::shift_references: where the particles have moved together since the last
// build, the build's reference points move by their common displacement instead of a new
// build (a pair's distance changes only by the difference of its particles'
// displacements). The lists then hold every touching pair, and the state is bitwise that
// of building every time (a zero load adds nothing, and the lists' touching pairs come in
// the same order); a wall ahead of the bed, which only the absolute displacement brings
// nearer, is met on the same step.
TEST_CASE("reference shift: a bed drifting as one onto walls is stepped on fewer builds, every touching pair "
          "listed, the state bitwise that of building every time",
          "[neighbors][geometry]") {
  const Material A = T::internode(), S = T::steel();
  struct Run {
    std::vector<Vec3> x, v, w;
    std::vector<Quat> q;
    std::vector<Vec3> walls;
    Index builds = 0, shifts = 0;
    int missing = 0, touching = 0;
    bool hit[2] = {false, false};   ///< whether the floor, the wall felt a force at some step
  };
  // head_on: two halves of the bed, 1 mm apart, drift towards each other instead: no
  // common shift holds their lists, and a shift that left the lists too little room would
  // miss the pairs across
  const auto run = [&](bool shift, bool head_on) {
    Simulation sim;
    T::setup_tables(sim, {A, S}, T::coefficients(0.5, 0.5, 0.05));
    sim.settings.gravity = Vec3{0, 0, -9.81};
    std::mt19937_64 rng(7);
    auto U = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
    // 6 x 6 x 4 elements (spheres, and capsules along x in every other layer) drifting at
    // (0.8, 0.5, -1.2) m/s with 2 % jitter and spins, a floor and a side wall ahead
    const double r = 0.8e-3, p = 2.0 * r + 0.1e-3;
    const Vec3 drift{0.8, 0.5, -1.2};
    for (int iz = 0; iz < 4; ++iz)
      for (int iy = 0; iy < 6; ++iy)
        for (int ix = 0; ix < 6; ++ix) {
          const bool cap = iz % 2 == 1;
          if (cap && ix % 2 == 1) continue;
          // head on: the halves 1 mm apart (more than the skin: no pair across is listed at first)
          const double gap_x = head_on && ix >= 3 ? 1.0e-3 : 0.0;
          const Vec3 x{(ix + (cap ? 1.0 : 0.5)) * p + gap_x, (iy + 0.5) * p, 2e-3 + (iz + 0.5) * p};
          const Vec3 v = (head_on ? (ix < 3 ? 1.0 : -1.0) * Vec3{drift.x, 0, 0} : drift) +
                         0.02 * Vec3{U(-1, 1), U(-1, 1), U(-1, 1)};
          const Vec3 w{U(-200, 200), U(-200, 200), U(-200, 200)};
          sim.particles.add(cap ? T::capsule(sim, 0, x, Vec3{1, 0, 0}, r, 2 * p - 0.1e-3, v, w)
                                : T::sphere(sim, 0, x, r, v, w));
        }
    sim.geometries.push_back(T::plane(1, Vec3{0, 0, 0}, Vec3{0, 0, 1}));
    sim.geometries.push_back(T::plane(1, Vec3{6 * p + 1.5e-3 + (head_on ? 1.0e-3 : 0.0), 0, 0}, Vec3{-1, 0, 0}));
    sim.shift_lists = shift;
    sim.initialize();
    Run out;
    const Index builds0 = sim.rebuilds();
    // 2 ms: the bed reaches the floor (2 mm below at 1.2 m/s) and the wall (1.5 mm ahead at 0.8 m/s)
    while (sim.time() < 2.5e-3) {
      sim.step();
      for (int g = 0; g < 2; ++g) out.hit[g] = out.hit[g] || norm(sim.geometry_force(g)) > 0;
      if (!shift) continue;
      const PairList touching = brute(sim, 0.0);
      const PairList c = sim.candidate_list();
      for (const auto& pr : touching) out.missing += std::binary_search(c.begin(), c.end(), pr) ? 0 : 1;
      out.touching += static_cast<int>(touching.size());
    }
    sim.particles.to_host();
    const ParticleStore& P = sim.particles;
    for (Index i = 0; i < P.size(); ++i) {
      out.x.push_back(P.x[i]); out.v.push_back(P.v[i]); out.w.push_back(P.w[i]); out.q.push_back(P.q[i]);
    }
    for (std::size_t g = 0; g < sim.geometries.size(); ++g) out.walls.push_back(sim.geometry_force(static_cast<int>(g)));
    out.builds = sim.rebuilds() - builds0;
    out.shifts = sim.reference_shifts();
    return out;
  };
  const auto same = [](const auto& a, const auto& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(a[0])) == 0;
  };
  const auto check_same = [&](const Run& a, const Run& b) {
    CHECK(same(a.x, b.x));
    CHECK(same(a.v, b.v));
    CHECK(same(a.w, b.w));
    CHECK(same(a.q, b.q));
    CHECK(same(a.walls, b.walls));
  };
  {
    const Run shifted = run(true, false), built = run(false, false);
    INFO("drift: builds " << shifted.builds << " with " << shifted.shifts << " shifts, " << built.builds
                          << " without");
    CHECK(built.shifts == 0);
    CHECK(shifted.shifts >= 5);
    CHECK(shifted.builds < built.builds);
    CHECK(shifted.missing == 0);
    CHECK(shifted.touching > 100);   // the bed did reach the floor and the wall
    CHECK(built.hit[0]);
    CHECK(built.hit[1]);
    check_same(shifted, built);
  }
  {
    const Run shifted = run(true, true), built = run(false, true);
    INFO("head on: builds " << shifted.builds << " with " << shifted.shifts << " shifts, " << built.builds
                            << " without");
    CHECK(shifted.missing == 0);
    CHECK(shifted.touching > 100);   // the halves met
    check_same(shifted, built);
  }
}

TEST_CASE("cell grid of particles flung 1e95 m apart: at most 8 n + 64 cells, no overflowing count (UBSan)",
          "[neighbors][robust]") {
  const Material A = T::internode();
  Simulation sim;
  T::setup_tables(sim, {A}, T::coefficients(0.5, 0.5, 0.0));
  sim.particles.add(T::sphere(sim, 0, Vec3{0, 0, 0}, 0.5e-3));
  sim.particles.add(T::sphere(sim, 0, Vec3{0, 0, -4.5e95}, 0.5e-3));
  sim.particles.add(T::sphere(sim, 0, Vec3{1e-3, 0, 0}, 0.5e-3));
  const culm::CellGrid g(sim.particles, 0.1e-3);
  // 8 n + 64 cells at most (the grid coarsens a sparse cloud), at least one
  CHECK(g.cells() >= 1);
  CHECK(g.cells() <= 8 * 3 + 64);
}
