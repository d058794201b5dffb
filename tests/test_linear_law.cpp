// The linear spring-dashpot contact law (kernels/laws/linear_spring.hpp, docs/model.md 2.2)
// through the full Simulation contact path, against its closed forms: the normal force
// k_n delta; a head-on impact rebounds with the restitution e the deck gives and lasts
// t_c = pi / (omega_0 sqrt(1 - zeta^2)), omega_0 = sqrt(k_n / m*), zeta = -ln e / sqrt(ln^2 e
// + pi^2), both independent of the impact speed (unlike Hertz-Mindlin's duration); the time
// step follows its stable period 2 sqrt(m*/k_n); a sliding sphere ends rolling at 5/7 of
// its speed (the tangential spring and the Coulomb limit). And the deck's choice of law per
// contact pair: a batch of lanes whose pairs take different laws gives each pair's loads
// bit for bit on every dispatch path, and bad law keys are refused.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "core/deck.hpp"
#include "core/scene.hpp"
#include "kernels/laws/registry.hpp"
#include "test_helpers.hpp"

using namespace culm;
using namespace culm::math;
namespace T = culm::test;

namespace {

/// The contact coefficients of the linear law: restitution e, friction mu_s, k_n.
PairCoefficients linear(double e, double mu_s, double kn, double ratio = 2.0 / 7.0) {
  PairCoefficients c = T::coefficients(e, mu_s, 0.0);
  c.law = kernels::contact_law_index("linear");
  c.law_keys[0] = kn;
  c.law_keys[1] = ratio;
  return c;
}

double zeta_of(double e) {
  const double l = std::log(e);
  return -l / std::sqrt(l * l + T::kPi * T::kPi);
}

struct Impact {
  double e = 0;          ///< realised restitution
  double duration = 0;   ///< time in contact (s), from the steps with overlap
  double dt = 0;
  double ms = 0;         ///< reduced mass
};

/// A head-on impact at approach speed v0 without gravity, sphere on sphere or sphere on
/// plane, run until the bodies part.
Impact impact(bool on_plane, double e, double kn, double v0, double dt = 0) {
  Simulation sim;
  T::setup_tables(sim, {T::internode(), T::steel()}, linear(e, 0.4, kn));
  sim.settings.dt = dt;
  const double r = 1.0e-3, gap = 2e-6;
  if (on_plane) {
    sim.geometries.push_back(T::plane(1, Vec3{0, 0, 0}, Vec3{0, 0, 1}));
    sim.particles.add(T::sphere(sim, 0, Vec3{0, 0, r + gap}, r, Vec3{0, 0, -v0}));
  } else {
    sim.particles.add(T::sphere(sim, 0, Vec3{-(r + gap), 0, 0}, r, Vec3{0.5 * v0, 0, 0}));
    sim.particles.add(T::sphere(sim, 0, Vec3{r + gap, 0, 0}, r, Vec3{-0.5 * v0, 0, 0}));
  }
  sim.particles.to_host();
  Impact res;
  res.ms = on_plane ? sim.particles.mass[0] : 0.5 * sim.particles.mass[0];
  sim.initialize();
  res.dt = sim.dt();
  int steps = 0;
  bool was = false;
  for (int s = 0; s < 1000000; ++s) {
    sim.step();
    sim.particles.to_host();
    const auto& P = sim.particles;
    const double overlap = on_plane ? r - P.x[0].z : 2 * r - (P.x[1].x - P.x[0].x);
    if (overlap > 0) { was = true; ++steps; }
    else if (was) break;
  }
  const auto& P = sim.particles;
  res.e = on_plane ? P.v[0].z / v0 : (P.v[1].x - P.v[0].x) / v0;
  res.duration = steps * res.dt;
  return res;
}

/// Every particle's position, velocity and angular velocity, for bitwise comparisons.
std::vector<Vec3> motion_state(Simulation& sim) {
  sim.particles.to_host();
  std::vector<Vec3> s;
  for (Index k = 0; k < sim.particles.size(); ++k) {
    s.push_back(sim.particles.x[k]);
    s.push_back(sim.particles.v[k]);
    s.push_back(sim.particles.w[k]);
  }
  return s;
}

/// Three materials of the internode's properties (the second and third named b and c), every
/// pair Hertz-Mindlin.
void three_materials(Simulation& sim) {
  T::setup_tables(sim, {T::internode(), T::internode(), T::internode()}, T::coefficients(0.5, 0.3, 0.02));
  sim.tables.materials[1].name = "b";
  sim.tables.materials[2].name = "c";
}

}  // namespace

TEST_CASE("linear law: normal force k_n delta through the contact path, sphere-sphere and sphere-plane (rel 1e-12)",
          "[linear]") {
  const double kn = 2.5e4, r = 1e-3;
  for (double delta : {1e-7, 1e-6, 1e-5}) {
    Simulation sim;
    T::setup_tables(sim, {T::internode(), T::steel()}, linear(0.5, 0.4, kn));
    sim.geometries.push_back(T::plane(1, Vec3{0, 0, 0}, Vec3{0, 0, 1}));
    sim.particles.add(T::sphere(sim, 0, Vec3{0, 0, r - delta}, r));                 // on the plane
    sim.particles.add(T::sphere(sim, 0, Vec3{0.1, 0, 0.5}, r));                     // a pair in the air
    sim.particles.add(T::sphere(sim, 0, Vec3{0.1 + 2 * r - delta, 0, 0.5}, r));
    for (Index k = 0; k < sim.particles.size(); ++k) sim.particles.frozen[k] = 1;
    sim.initialize();
    sim.step();
    sim.particles.to_host();
    const double d_pair = 2 * r - (sim.particles.x[2].x - sim.particles.x[1].x);
    const double d_plane = r - sim.particles.x[0].z;   // the overlaps the positions realise
    INFO("delta = " << delta);
    CHECK(sim.particles.f[0].z == Approx(kn * d_plane).epsilon(1e-12));
    CHECK(sim.particles.f[1].x == Approx(-kn * d_pair).epsilon(1e-12));
    CHECK(sim.particles.f[2].x == Approx(kn * d_pair).epsilon(1e-12));
    CHECK(sim.geometry_force(0).z == Approx(-kn * d_plane).epsilon(1e-12));
  }
}

TEST_CASE("linear law: head-on impacts rebound with the deck's e (1 %) after t_c = pi / (omega_0 sqrt(1 - zeta^2)) "
          "(2 steps + 1 %), independent of the impact speed, sphere-sphere and sphere-plane",
          "[linear][restitution]") {
  const double kn = 1e4;
  for (bool on_plane : {false, true})
    for (double e : {0.3, 0.6, 0.9})
      for (double v0 : {0.05, 0.5}) {
        const Impact im = impact(on_plane, e, kn, v0);
        const double z = zeta_of(e);
        const double tc = T::kPi / (std::sqrt(kn / im.ms) * std::sqrt(1 - z * z));
        INFO((on_plane ? "sphere-plane" : "sphere-sphere") << ", e = " << e << ", v0 = " << v0 << " m/s: e_sim = "
                                                           << im.e << ", t = " << im.duration << " s against " << tc
                                                           << " s (dt " << im.dt << " s)");
        CHECK(im.e == Approx(e).epsilon(0.01));
        CHECK(std::fabs(im.duration - tc) <= 2 * im.dt + 0.01 * tc);
        CHECK(tc / im.dt > 40);   // the Rayleigh time bounds the step here, not the contact
      }
}

TEST_CASE("linear law: the time step is 0.1 of its stable period 2 sqrt(m*/k_n) where that is below the Rayleigh "
          "bound, and a stiff impact at that step (16 steps in contact) still rebounds with e (8 %: first order in dt, as "
          "Hertz-Mindlin's 6 % at 30 steps)",
          "[linear][timestep]") {
  const double kn = 2e6, e = 0.5;
  Simulation sim;
  T::setup_tables(sim, {T::internode(), T::steel()}, linear(e, 0.4, kn));
  sim.particles.add(T::sphere(sim, 0, Vec3{0, 0, 0}, 1e-3));
  sim.particles.add(T::sphere(sim, 0, Vec3{0.01, 0, 0}, 1e-3));
  sim.particles.to_host();
  const double m = sim.particles.mass[0];
  const TimeStepInfo ti = sim.time_step_info();
  CHECK(ti.contact_min == Approx(2 * std::sqrt(0.5 * m / kn)).epsilon(1e-12));
  CHECK(ti.contact_min < ti.rayleigh_min);
  CHECK(ti.recommended(0.2) == Approx(0.1 * ti.contact_min).epsilon(1e-14));
  CHECK(ti.stable_bound() == Approx(ti.contact_min).epsilon(1e-14));
  const Impact im = impact(false, e, kn, 0.2);
  CHECK(im.dt == Approx(0.1 * 2 * std::sqrt(0.5 * m / kn)).epsilon(1e-12));
  CHECK(im.e == Approx(e).epsilon(0.08));
}

TEST_CASE("linear law: a sphere sliding on a plane ends rolling at 5/7 of its speed (tangential spring, Coulomb "
          "limit, 1 %)",
          "[linear][friction]") {
  Simulation sim;
  T::setup_tables(sim, {T::internode(), T::steel()}, linear(0.3, 0.3, 1e4));
  sim.settings.gravity = Vec3{0, 0, -9.81};
  const double r = 1e-3;
  sim.geometries.push_back(T::plane(1, Vec3{0, 0, 0}, Vec3{0, 0, 1}));
  sim.particles.add(T::sphere(sim, 0, Vec3{0, 0, r}, r));
  sim.particles.to_host();
  sim.particles.x[0].z = r - sim.particles.mass[0] * 9.81 / 1e4;   // at rest on the plane
  sim.initialize();
  // settle on the plane, then slide at v0
  for (int s = 0; s < 2000; ++s) sim.step();
  sim.particles.to_host();
  const double v0 = 0.05;
  sim.particles.v[0] = Vec3{v0, 0, sim.particles.v[0].z};
  sim.particles.to_device();
  // mu g decelerates it while the friction spins it up: rolling after 2 v0 / (7 mu g)
  const double t_roll = 2 * v0 / (7 * 0.3 * 9.81);
  const auto steps = static_cast<std::int64_t>(3 * t_roll / sim.dt());
  sim.advance(steps);
  sim.particles.to_host();
  INFO("v = " << sim.particles.v[0].x << " m/s, omega r = " << sim.particles.w[0].y * r << " m/s");
  CHECK(sim.particles.v[0].x == Approx(5.0 / 7.0 * v0).epsilon(0.01));
  CHECK(sim.particles.w[0].y * r == Approx(sim.particles.v[0].x).epsilon(0.01));
}

TEST_CASE("contact laws per pair: a heap whose pairs take Hertz-Mindlin and the linear law side by side (one batch "
          "holds both) steps bit for bit on every dispatch path, and each law's pairs as in a heap of that law alone",
          "[linear][lanes]") {
  // three materials: 0-0 and 1-1 Hertz-Mindlin, 0-1 and every pair with 2 linear
  const auto build = [](Simulation& sim, bool mixed) {
    three_materials(sim);
    if (mixed) {
      PairCoefficients lin = linear(0.6, 0.3, 3e3);
      lin.rolling_friction = 0.02;
      sim.tables.set_contact(0, 0, 1, lin);
      for (int a = 0; a < 3; ++a) sim.tables.set_contact(0, a, 2, lin);
    }
    // a lattice just apart (gap 40 um), every other site a capsule inside its sphere's
    // envelope, moving at up to 0.5 m/s: contacts of every kind form within the run
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> u(-1, 1);
    const double r = 1e-3, pitch = 2 * r + 4e-5, jitter = 4e-6;
    for (int a = 0; a < 6; ++a)
      for (int b = 0; b < 6; ++b)
        for (int c = 0; c < 4; ++c) {
          const Vec3 x{a * pitch + jitter * u(rng), b * pitch + jitter * u(rng), c * pitch + jitter * u(rng)};
          const int type = (a + 2 * b + c) % 3;
          const Vec3 v{0.5 * u(rng), 0.5 * u(rng), 0.5 * u(rng)};
          if ((a + b) % 2) sim.particles.add(T::sphere(sim, type, x, r, v));
          else sim.particles.add(T::capsule(sim, type, x, unit(Vec3{0.05 * u(rng), 0.05 * u(rng), 1}), 0.5 * r, 2 * r, v));
        }
    sim.geometries.push_back(T::plane(2, Vec3{0, 0, -(r + 2e-5)}, Vec3{0, 0, 1}));
    sim.settings.dt = 2e-7;
  };
  std::vector<std::vector<Vec3>> runs;
  const std::string paths = T::on_each_dispatch([&] {
    Simulation sim;
    build(sim, true);
    sim.initialize();
    sim.advance(400);
    runs.push_back(motion_state(sim));
  });
  INFO("dispatch paths: " << paths);
  for (std::size_t k = 1; k < runs.size(); ++k) CHECK(T::same_bits(runs[k], runs[0]));
  // and the mixture changes the motion (the linear pairs are much softer): not all Hertz-Mindlin
  Simulation hm;
  build(hm, false);
  hm.initialize();
  hm.advance(400);
  CHECK_FALSE(T::same_bits(motion_state(hm), runs[0]));
}

TEST_CASE("contact law keys in decks: law names, required and foreign keys, ranges (exit-2 errors naming the key)",
          "[linear][deck]") {
  const std::string head =
      "[simulation]\nduration = 1e-5\n[materials.a]\nyoungs_modulus = 1e9\npoisson = 0.3\ndensity = 1000.0\n"
      "[output]\nenabled = false\n";
  const auto load = [&](const std::string& contacts) {
    Deck d = Deck::parse_string(head + contacts, "deck.toml");
    Simulation sim;
    PhysicsSetup setup;
    read_physics(d, sim, setup);
    return std::make_pair(sim.tables.contact[0], d.text());
  };
  // Hertz-Mindlin is the default law, and the resolved deck says so
  const auto hm = load("[contacts.a-a]\nrestitution = 0.5\nstatic_friction = 0.5\n");
  CHECK(hm.first.law == 0);
  CHECK(hm.second.find("law = \"hertz-mindlin\"") != std::string::npos);
  const auto lin = load("[contacts.a-a]\nlaw = \"linear\"\nrestitution = 0.5\nstatic_friction = 0.5\n"
                        "normal_stiffness = 2e4\n");
  CHECK(lin.first.law == kernels::contact_law_index("linear"));
  CHECK(lin.first.law_keys[0] == 2e4);
  CHECK(lin.first.law_keys[1] == Approx(2.0 / 7.0));
  const auto fails = [&](const std::string& contacts, const std::string& what) {
    try {
      load(contacts);
      FAIL("accepted: " << contacts);
    } catch (const DeckError& e) {
      INFO(e.what());
      CHECK(std::string(e.what()).find(what) != std::string::npos);
    }
  };
  fails("[contacts.a-a]\nlaw = \"linear\"\nrestitution = 0.5\nstatic_friction = 0.5\n", "normal_stiffness");
  fails("[contacts.a-a]\nrestitution = 0.5\nstatic_friction = 0.5\nnormal_stiffness = 2e4\n", "law = \"linear\"");
  fails("[contacts.a-a]\nlaw = \"hooke\"\nrestitution = 0.5\nstatic_friction = 0.5\n", "hertz-mindlin");
  fails("[contacts.a-a]\nlaw = \"linear\"\nrestitution = 0.5\nstatic_friction = 0.5\nnormal_stiffness = -1.0\n",
        "normal_stiffness");
  fails("[contacts.a-a]\nlaw = \"linear\"\nrestitution = 0.5\nstatic_friction = 0.5\nnormal_stiffness = 1e4\n"
        "tangential_stiffness_ratio = 0.0\n",
        "tangential_stiffness_ratio");
}

TEST_CASE("the sweep copies of the pair and bond kernels, for the first law alone and for every law, give the "
          "same bits: a Hertz-Mindlin scene of bonded chains, free elements and a wall, with and without a linear "
          "set for a material it does not use, on every dispatch path",
          "[linear][lanes][bonds]") {
  // materials 0 and 1 in the scene, 2 unused; with `linear_unused` the sets of 2 take the
  // linear law, so the table no longer takes the first law alone (TableView::first_law)
  const auto build = [](Simulation& sim, bool linear_unused) {
    three_materials(sim);
    if (linear_unused)
      for (int a = 0; a < 3; ++a) sim.tables.set_contact(0, a, 2, linear(0.6, 0.3, 3e3));
    BondPairParams bp{1e11, 4e10, 2e6, 2e6, 0.9, true};
    for (int a = 0; a < 2; ++a)
      for (int b = a; b < 2; ++b) sim.tables.set_bond(0, a, b, bp);
    // chains of 3 capsules along x (bonded tip to tip), crossed by free spheres moving at
    // up to 0.5 m/s, above a floor: pairs, bonds with their overlaid contacts and walls
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> u(-1, 1);
    const double r = 1e-3, len = 6e-3, gap = 1e-4;
    for (int b = 0; b < 5; ++b)
      for (int c = 0; c < 3; ++c)
        for (int a = 0; a < 3; ++a) {
          const Vec3 x{a * (len + gap), b * 2.5 * r, c * 2.5 * r};
          sim.particles.add(T::capsule(sim, (a + b) % 2, x, Vec3{1, 0, 0}, r, len, Vec3{0.05 * u(rng), 0, 0}));
        }
    REQUIRE(sim.create_bonds_by_contact(1.1) == 30);
    // each chain's far tip met by a free sphere 5 um away, approaching at about 0.5 m/s
    const double tip = 2 * (len + gap) + 0.5 * len;
    for (int b = 0; b < 5; ++b)
      for (int c = 0; c < 3; ++c) {
        const Vec3 xs{tip + r + 5e-6, b * 2.5 * r + 0.2 * r * u(rng), c * 2.5 * r + 0.2 * r * u(rng)};
        sim.particles.add(T::sphere(sim, c % 2, xs, r, Vec3{-0.5 + 0.1 * u(rng), 0.1 * u(rng), 0.1 * u(rng)}));
      }
    // the floor 2 um into the lowest chains
    sim.geometries.push_back(T::plane(1, Vec3{0, 0, -(r - 2e-6)}, Vec3{0, 0, 1}));
    sim.settings.gravity = Vec3{0, 0, -9.81};
    sim.settings.dt = 2e-7;
  };
  std::vector<std::vector<Vec3>> runs;
  int contacts = 0;
  const std::string paths = T::on_each_dispatch([&] {
    for (const bool linear_unused : {false, true}) {
      Simulation sim;
      build(sim, linear_unused);
      sim.initialize();
      CHECK(sim.table_view().first_law == !linear_unused);
      for (int s = 0; s < 60; ++s) {
        sim.advance(10);
        contacts = std::max(contacts, static_cast<int>(sim.touching_pairs()));
      }
      runs.push_back(motion_state(sim));
    }
  });
  INFO("dispatch paths: " << paths << "; most touching pairs " << contacts);
  CHECK(contacts > 0);
  for (std::size_t k = 1; k < runs.size(); ++k) CHECK(T::same_bits(runs[k], runs[0]));
}
