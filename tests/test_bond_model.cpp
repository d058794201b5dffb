// The bond model's alternatives (docs/fidelity.md): each [bonds] key that chooses among
// them, read from a deck, and the physics it selects - the disk radius, the moment terms of
// Eqs. 8 and 9, the bond's reach, the bond point (centres, closest axis points of each
// step), rolling friction in the bonded pairs' contacts - and the [model] profile that
// fixes their defaults.
#include <catch2/catch.hpp>

#include <cmath>
#include <string>

#include "bond_helpers.hpp"
#include "core/deck.hpp"
#include "core/scene.hpp"

namespace {
using namespace bondtest;
using culm::Deck;
using culm::Index;
namespace K = culm::kernels;

const double kR = 0.77e-3, kLength = 0.010, kBDS = 1.4175, kSn = 1.65e11, kSt = 6.0e10;

/// One kinematic stalk element along x at (x, y, z), moving at vx along its axis.
std::string element(double x, double y, double z, double vx) {
  return "[[particles]]\ntemplate = \"element\"\nposition = [" + std::to_string(x) + ", " + std::to_string(y) + ", " +
         std::to_string(z) + "]\naxis = [1.0, 0.0, 0.0]\nvelocity = [" + std::to_string(vx) + ", 0.0, 0.0]\nfixed = true\n";
}

/// Two pairs of stalk elements along x, kinematic (fixed, moving at their velocity): pair A
/// (elements 0, 1) tip to tip, 0.05 mm apart, the second pulled away along the axis at
/// `pull` m/s; pair B (elements 2, 3) side by side, 0.06 mm apart, the fourth sliding along
/// its axis at `slide` m/s. `bonds`: lines of the [bonds] section.
std::string deck_text(const std::string& bonds, double pull, double slide, const std::string& head = "") {
  return R"(simulation = { duration = 0.001, gravity = [0.0, 0.0, 0.0] }
materials.internode = { youngs_modulus = 4.0e9, poisson = 0.30, density = 527.87 }
contacts.internode-internode = { restitution = 0.4, static_friction = 0.4, rolling_friction = 0.185 }
templates.element = { material = "internode", radius = 0.00077, length = 0.010 }
)" + head + R"(
[bonds]
)" "internode-internode = { normal_stiffness = 1.65e11, shear_stiffness = 6.0e10, "
             "normal_strength = 1e30, shear_strength = 1e30, disk_scale = 1.4175 }\n" + bonds + element(0, 0, 0, 0) + element(0.01005, 0, 0, pull) + element(0, 0, 0.05, 0) +
         element(0, 0.0016, 0.05, slide);
}

void build(const std::string& text, Simulation& sim) {
  Deck deck = Deck::parse_string(text, "bond_model.toml");
  culm::PhysicsSetup setup;
  culm::build_scene(deck, sim, setup);
  sim.initialize();
}

/// The bond between particles a and b.
Index bond_of(Simulation& sim, int a, int b) {
  sim.bonds.to_host();
  for (Index k = 0; k < sim.bonds.size(); ++k)
    if ((sim.bonds.i[k] == a && sim.bonds.j[k] == b) || (sim.bonds.i[k] == b && sim.bonds.j[k] == a)) return k;
  FAIL("no bond between " << a << " and " << b);
  return -1;
}
}  // namespace

TEST_CASE("bond model keys: a deck's bonds keys and model profile set the model, the profile culm-1 is the "
          "model without them, edem is culm-1 with range = contact-radius, an unknown value or profile is refused "
          "naming the key",
          "[bonds][fidelity]") {
  Simulation plain, named, other;
  build(deck_text("", 0, 0), plain);
  build(deck_text("", 0, 0, "[model]\nprofile = \"culm-1\"\n"), named);
  const culm::BondModel& a = plain.settings.bond_model;
  // the model's alternatives of two scenes agree (the bond's range aside)
  const auto same_model = [](const Simulation& x, const Simulation& y) {
    const culm::BondModel &p = x.settings.bond_model, &q = y.settings.bond_model;
    CHECK(x.settings.bonded_contacts == y.settings.bonded_contacts);
    CHECK(x.settings.bond_moment_feedback == y.settings.bond_moment_feedback);
    CHECK(x.settings.bond_damping == y.settings.bond_damping);
    CHECK(p.contact_rolling == q.contact_rolling);
    CHECK(p.anchors_at_centres == q.anchors_at_centres);
    CHECK(p.closest == q.closest);
    CHECK(p.disk_contact_radius == q.disk_contact_radius);
    CHECK(p.stress == q.stress);
  };
  same_model(plain, named);
  CHECK(a.reach == named.settings.bond_model.reach);
  // culm-1: the overlay, rolling friction in it, body-fixed anchors, R_B from the cap
  // radius, no reach, Potyondy-Cundall's moment terms
  CHECK(plain.settings.bonded_contacts);
  CHECK(a.contact_rolling);
  CHECK_FALSE(a.anchors_at_centres);
  CHECK_FALSE(a.closest);
  CHECK_FALSE(a.disk_contact_radius);
  CHECK_FALSE(a.reach);
  CHECK(a.stress == K::BondStress::PotyondyCundall);
  build(deck_text("bonded_rolling_friction = false\nbond_point = \"closest\"\ndisk_radius = \"contact\"\n"
                  "range = \"contact-radius\"\nstress = \"printed\"\n",
                  0, 0),
        other);
  const culm::BondModel& c = other.settings.bond_model;
  CHECK_FALSE(c.contact_rolling);
  CHECK(c.closest);
  CHECK(c.disk_contact_radius);
  CHECK(c.reach);
  CHECK(c.stress == K::BondStress::Printed);
  // edem: culm-1 with the bond's range, nothing else (docs/fidelity.md 6); a deck's key overrides it
  Simulation edem, edem_unlimited;
  build(deck_text("", 0, 0, "[model]\nprofile = \"edem\"\n"), edem);
  build(deck_text("range = \"unlimited\"\n", 0, 0, "[model]\nprofile = \"edem\"\n"), edem_unlimited);
  CHECK(edem.settings.bond_model.reach);
  CHECK_FALSE(edem_unlimited.settings.bond_model.reach);
  same_model(plain, edem);
  for (const char* bad : {"bond_point = \"middle\"\n", "stress = \"von-mises\"\n", "range = 2.0\n"}) {
    Simulation s;
    INFO(bad);
    CHECK_THROWS_AS(build(deck_text(bad, 0, 0), s), culm::DeckError);
  }
  Simulation s;
  try {
    build(deck_text("", 0, 0, "[model]\nprofile = \"edem-9\"\n"), s);
    FAIL("an unknown profile was accepted");
  } catch (const culm::DeckError& e) {
    CHECK(std::string(e.what()).find("model.profile") != std::string::npos);
  }
}

TEST_CASE("disk_radius: R_B = BDS min(r_i, r_j) (Eq. 7 with the cap radius) by default, BDS f_c min(r_i, r_j) with "
          "contact (the contact radius), k_n = S_n pi R_B^2 either way (to 1e-12)",
          "[bonds][fidelity]") {
  for (const bool contact : {false, true}) {
    Simulation sim;
    build(deck_text(contact ? "disk_radius = \"contact\"\n" : "", 0, 0), sim);
    REQUIRE(sim.bonds.size() == 2);
    const K::BondParams& p = sim.bonds.params_of(bond_of(sim, 0, 1));
    const double RB = kBDS * (contact ? 1.1 : 1.0) * kR;
    CHECK(p.RB == Approx(RB).epsilon(1e-12));
    CHECK(p.kn == Approx(kSn * kPi * RB * RB).epsilon(1e-12));
  }
}

TEST_CASE("stress: the moment terms of Eqs. 8 and 9 - Potyondy-Cundall sigma = |M_t| R_B / I, tau = |M_n| R_B / J, "
          "as printed, twice these, forces: none - and the criteria break where the stresses say (to 1e-12)",
          "[bonds][fidelity]") {
  const double RB = kBDS * kR, m = 0.01, sigma_max = 1e7, tau_max = 1e7;
  struct Case {
    K::BondStress stress;
    double factor;
  };
  for (const Case c : {Case{K::BondStress::PotyondyCundall, 1.0}, Case{K::BondStress::Printed, 2.0},
                       Case{K::BondStress::Forces, 0.0}}) {
    const K::BondParams p = K::make_bond_params(kSn, kSt, sigma_max, tau_max, RB, c.stress);
    K::BondState s;
    s.mt = Vec3{0, m, 0};
    s.mn = m;
    double sigma, tau;
    K::BondV2Law::stresses(p, s, sigma, tau);
    CHECK(sigma == Approx(c.factor * m * RB / p.I()).epsilon(1e-12).margin(1e-300));
    CHECK(tau == Approx(c.factor * m * RB / p.J()).epsilon(1e-12).margin(1e-300));
    // a pure bending moment at 0.75 of the Potyondy-Cundall limit: only the printed form breaks
    K::BondState b;
    b.mt = Vec3{0.75 * sigma_max * p.I() / RB, 0, 0};
    const auto br = K::BondV2Law::breaks(p, b);
    CHECK(br.tension == (c.factor == 2.0));
    CHECK_FALSE(br.shear);
  }
  Simulation sim;
  build(deck_text("stress = \"forces\"\n", 0, 0), sim);
  CHECK(sim.bonds.params_of(0).cs == 0.0);
  CHECK(sim.bonds.params_of(0).ct == 0.0);
}

TEST_CASE("range: with contact-radius a tip-to-tip bond pulled apart at 1 m/s is lost as a tension break once its "
          "anchors are f_c (r_i + r_j) apart (0.104 mm of pull, at t = 104 us, to one step), without it the bond "
          "holds",
          "[bonds][fidelity]") {
  const double d0 = 0.01005 - (kLength - 2 * kR), reach = 1.1 * 2 * kR, t_lost = (reach - d0) / 1.0;
  for (const bool on : {false, true}) {
    Simulation sim;
    build(deck_text(on ? "range = \"contact-radius\"\n" : "", 1.0, 0), sim);
    const Index k = bond_of(sim, 0, 1);
    const culm::BondIndex number = sim.bonds.number(k);
    double t_break = -1;
    while (sim.time() < 2 * t_lost && t_break < 0) {
      sim.step();
      sim.bonds.status.to_host();
      for (Index q = 0; q < sim.bonds.size(); ++q)
        if (sim.bonds.number(q) == number && sim.bonds.status[q] != K::kBondIntact) {
          CHECK(sim.bonds.status[q] == K::kBondBrokenTension);
          t_break = sim.time();
        }
    }
    if (on) {
      INFO("lost at t = " << t_break << " s, expected " << t_lost << " s (dt " << sim.settings.dt << ")");
      CHECK(std::fabs(t_break - t_lost) <= 1.01 * sim.dt());
    } else {
      CHECK(t_break < 0);
    }
  }
}

TEST_CASE("bond_point: centres puts a capsule bond between the centres (anchors 0): a tip-to-tip pair whose "
          "second element turns by theta about its centre is sheared at the arm L/2 (F_t = k_t (L + g)/2 theta, "
          "F_n = 0, to 1e-3), the default anchors are the closest axis points of creation (+-h/2 for tip to tip)",
          "[bonds][fidelity]") {
  const double theta = 1e-5, omega = 1.0;   // rad, rad/s
  for (const bool centres : {false, true}) {
    Simulation sim;
    build(deck_text(centres ? "bond_point = \"centres\"\n" : "", 0, 0), sim);
    const Index k = bond_of(sim, 0, 1);
    const double hl = 0.5 * kLength - kR;
    CHECK(sim.bonds.anchor_i[k] == Approx(centres ? 0.0 : hl).margin(1e-15));
    CHECK(sim.bonds.anchor_j[k] == Approx(centres ? 0.0 : -hl).margin(1e-15));
    if (!centres) continue;
    set_motion(sim, 1, Vec3{}, Vec3{0, 0, omega});
    while (sim.time() < theta / omega - 0.5 * sim.dt()) sim.step();
    const double turned = sim.time() * omega;
    const K::BondState s = sim.bonds.state_of(bond_of(sim, 0, 1));
    const K::BondParams& p = sim.bonds.params_of(k);
    const double arm = 0.5 * 0.01005;
    CHECK(norm(s.ft) == Approx(p.kt * arm * turned).epsilon(1e-3));
    CHECK(std::fabs(s.fn) < 1e-3 * norm(s.ft));
    CHECK(norm(s.mt) == Approx(p.kb * turned).epsilon(1e-3));
  }
}

TEST_CASE("bond_point: closest takes the bond point and normal from the closest axis points of each step: two "
          "parallel elements sliding by s along their axes shear the bond by F_t = k_t s with F_n = 0 (to 1e-6), "
          "body-fixed anchors tilt the normal instead (F_n = k_n s^2 / (2 D) in tension, to 2 %)",
          "[bonds][fidelity]") {
  const double v = 1.0, s_end = 1e-4, D = 0.0016;   // D: the centre (and anchor) distance of pair B
  for (const bool closest : {false, true}) {
    Simulation sim;
    build(deck_text(closest ? "bond_point = \"closest\"\n" : "", 0, v), sim);
    const Index k0 = bond_of(sim, 2, 3);
    const culm::BondIndex number = sim.bonds.number(k0);
    while (sim.time() < s_end / v - 0.5 * sim.dt()) sim.step();
    const double s = sim.time() * v;
    Index k = 0;
    sim.bonds.to_host();
    while (sim.bonds.number(k) != number) ++k;
    const K::BondState st = sim.bonds.state_of(k);
    const K::BondParams& p = sim.bonds.params_of(k);
    INFO("F_n " << st.fn << " N, |F_t| " << norm(st.ft) << " N after a slide of " << s << " m");
    if (closest) {
      CHECK(norm(st.ft) == Approx(p.kt * s).epsilon(1e-6));
      CHECK(std::fabs(st.fn) < 1e-6 * norm(st.ft));
    } else {
      CHECK(st.fn == Approx(p.kn * s * s / (2 * D)).epsilon(0.02));
    }
  }
}

TEST_CASE("bonded_rolling_friction: the overlaid contact of a bonded pair adds EDEM's rolling torque "
          "-mu_r F_n R_i w_i/|w_i| (docs/model.md 2.1) to the spinning element, and does not with false: the "
          "torques differ by exactly that (to 1e-9)",
          "[bonds][fidelity]") {
  const double E = 4e9, nu = 0.3, ri = 1.0e-3, rj = 0.8e-3, delta = 2e-6, mu_r = 0.2;
  const double Estar = E / (2 * (1 - nu * nu)), Rstar = ri * rj / (ri + rj);
  const double Fn = 4.0 / 3.0 * Estar * std::sqrt(Rstar) * std::pow(delta, 1.5);
  const Vec3 w{0, 3.0, 0};   // about y, perpendicular to the line of centres (x)
  Vec3 torque[2];
  for (const bool rolling : {true, false}) {
    Simulation sim;
    setup_tables(sim, bond_params(1e11, 4e10, 1e30, 1e30, 1.0), 1, E, nu);
    culm::PairCoefficients pc = sim.tables.contact[sim.tables.idx(0, 0, 0)];
    pc.rolling_friction = mu_r;
    sim.tables.set_contact(0, 0, 0, pc);
    sim.settings.dt = 1e-9;
    sim.settings.bond_model.contact_rolling = rolling;
    add_element(sim, Vec3{0, 0, 0}, ri, 0, Vec3{0, 0, 1}, true);
    add_element(sim, Vec3{ri + rj - delta, 0, 0}, rj, 0, Vec3{0, 0, 1}, true);
    REQUIRE(sim.create_bonds_by_contact(1.1) == 1);
    sim.initialize();
    set_motion(sim, 0, Vec3{}, w);
    sim.step();
    sim.particles.to_host();
    torque[rolling ? 0 : 1] = sim.particles.t[0];
  }
  // R_i: the contact point (mid-overlap) to the centre of i
  const double Ri = ri - 0.5 * delta;
  const Vec3 expected = (-mu_r * Fn * Ri / norm(w)) * w;
  const Vec3 diff = torque[0] - torque[1];
  INFO("torque difference " << diff.x << " " << diff.y << " " << diff.z << ", expected " << expected.y);
  CHECK(diff.y == Approx(expected.y).epsilon(1e-9));
  CHECK(std::fabs(diff.x) < 1e-9 * std::fabs(expected.y));
  CHECK(std::fabs(diff.z) < 1e-9 * std::fabs(expected.y));
}

TEST_CASE("moment_feedback: with it the bond's moments M = M_n n + M_t act on the elements, without it only the "
          "force's moment (c - x_i) x F does: the torques on a tip-to-tip element whose neighbour turns differ by "
          "exactly the stored M (to 1e-9), the bond's state the same",
          "[bonds][fidelity]") {
  const double omega = 1.0;   // rad/s about z: the second element of pair A turns about its centre
  Vec3 torque[2], normal;
  K::BondState state[2];
  for (const bool feedback : {true, false}) {
    Simulation sim;
    build(deck_text(feedback ? "" : "moment_feedback = false\n", 0, 0), sim);
    set_motion(sim, 1, Vec3{}, Vec3{0, 0, omega});
    for (int s = 0; s < 20; ++s) sim.step();
    sim.particles.to_host();
    const Index k = bond_of(sim, 0, 1);
    torque[feedback ? 0 : 1] = sim.particles.t[0];
    state[feedback ? 0 : 1] = sim.bonds.state_of(k);
    // the bond normal from the anchors (docs/model.md 3.4), i to j
    const culm::ParticleStore& P = sim.particles;
    REQUIRE(sim.bonds.i[k] == 0);   // the loads on i are the bond's (on j their opposites)
    normal = unit(sim.bonds.anchor_point(k, 1, P) - sim.bonds.anchor_point(k, 0, P));
  }
  CHECK(state[0].fn == state[1].fn);
  CHECK(norm(state[0].mt - state[1].mt) == 0.0);
  const Vec3 M = state[0].mn * normal + state[0].mt, diff = torque[0] - torque[1];
  INFO("M = " << M.x << " " << M.y << " " << M.z << ", torque difference " << diff.x << " " << diff.y << " " << diff.z);
  REQUIRE(norm(M) > 0);
  CHECK(norm(diff - M) < 1e-9 * norm(M));
}
