// The virtual four-point bending test (core/bend.hpp, docs/model.md 6) on the example decks, at
// coarse settings (short settling, fast plunger, short stroke) so that the set stays within
// CI time: the elastic slope against beam theory for the section stiffness the bond layout
// gives (docs/model.md 6.1) with the two corrections this model needs (shear of the ring bonds and
// Hertz contact of the touching element tips), quasi-static loading (v against v/2), and
// the failure behaviour (break-through at sigma_max,I-N = 2e7 Pa, no drop without node).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "core/bend.hpp"
#include "core/deck.hpp"
#include "test_helpers.hpp"

namespace {
using culm::BendResult;
using culm::Deck;

constexpr double kPi = 3.14159265358979323846;
const std::string kExamples = std::string(CULM_SOURCE_DIR) + "/examples/";

/// Coarse rig settings: 2 ms settling instead of 20 ms (the sample is bonded stress-free
/// and only sags under its own weight, 0.012 N against a 0.05 N contact threshold).
std::vector<std::string> coarse(double speed, double stroke) {
  return {"bending.settle_time=0.002", "bending.speed=" + std::to_string(speed),
          "bending.stroke=" + std::to_string(stroke)};
}

/// Strengths out of reach (the elastic regime).
std::vector<std::string> unbreakable() {
  std::vector<std::string> s;
  for (const char* p : {"internode-internode", "internode-node", "node-node"})
    for (const char* k : {"normal_strength", "shear_strength"}) s.push_back(std::string("bonds.") + p + "." + k + "=1e12");
  return s;
}

std::vector<std::string> operator+(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

BendResult bend(const std::string& example, const std::vector<std::string>& sets) {
  Deck deck = Deck::load(kExamples + example + ".toml", sets);
  culm::RunOptions opt;
  opt.write_output = false;
  opt.quiet = true;
  return culm::run_bend(deck, opt);
}

double deck_number(const std::string& example, const std::vector<std::string>& sets, const std::string& key) {
  const Deck deck = Deck::load(kExamples + example + ".toml", sets);
  const culm::Toml* v = deck.find(key);
  REQUIRE(v != nullptr);
  return v->is_floating() ? v->as_floating() : static_cast<double>(v->as_integer());
}

/// Least-squares slope dF/dw (N/m) of a curve over a deflection window [a, b] (m).
double slope(const std::vector<double>& w, const std::vector<double>& f, double a, double b) {
  double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (std::size_t k = 0; k < w.size(); ++k) {
    if (w[k] < a || w[k] > b) continue;
    n += 1; sx += w[k]; sy += f[k]; sxx += w[k] * w[k]; sxy += w[k] * f[k];
  }
  REQUIRE(n >= 10);
  return (n * sxy - sx * sy) / (n * sxx - sx * sx);
}

/// Force at deflection w (linear interpolation of the sampled curve).
double force_at(const BendResult& r, double w) {
  for (std::size_t k = 1; k < r.deflection.size(); ++k)
    if (r.deflection[k] >= w) {
      const double t = (w - r.deflection[k - 1]) / (r.deflection[k] - r.deflection[k - 1]);
      return r.force[k - 1] + t * (r.force[k] - r.force[k - 1]);
    }
  return r.force.empty() ? 0.0 : r.force.back();
}

// ------------------------------------------------------------------------------------
// Four-point beam theory for the 11-ring internode sample, from the bond layout.
//
// Loads F/2 at x = +-L_l/2, supports at x = +-L_s/2; moment M(x) = F/2 (L_s/2 - |x|) in the
// outer spans and F a/2 (a = (L_s - L_l)/2) between the loading rollers. The rings are
// rigid bodies; the sample bends only at the 10 ring interfaces (x = +-5, +-15, ... mm),
// each a set of 12 tip-to-tip bonds at heights z_k = R_c cos(phi0 + k 30 deg).
//
//  (1) bond bending: one interface turned by theta stretches the bond k by theta (z_k - e)
//      (force S_n A per m) and bends it by theta (moment S_n I per rad), so
//      k_theta = S_n (A sum z_k^2 + 12 I), EI = k_theta L (docs/model.md 1.2, 0.350 N m^2 here). By the
//      unit-load method the load-point travel is sum_i theta_i M_i / F over the interfaces;
//      with constant k_theta this is delta = (F/2) a^2 (3 L_s - 4 a) / (6 EI) (docs/model.md 6.1) to
//      0.2 %.
//  (2) Hertz contact of the element tips: neighbouring elements touch tip to tip at t = 0,
//      so on the compression side the hemispherical ends overlap by theta (z_k - e) and push
//      back with 4/3 E* sqrt(R*) u^1.5 (R* = r/2, E* = E / (2 (1 - nu^2)); docs/model.md 2, A15) in
//      addition to the bond. The neutral axis e then moves up so that the axial forces
//      balance; M(theta) is solved numerically (stiffening, +5 to +15 % in the window used).
//  (3) shear of the ring bonds: the moment change Delta M across a ring changes the axial
//      force of element k by Delta N_k = f_a Delta M z_k / sum z^2 (f_a = A sum z^2 /
//      (A sum z^2 + 12 I), the part of M carried by the bond forces). The ring bonds between
//      neighbours, one per element pair at mid-length, carry it as axial (tangential) shear
//      q_k, with q_{k-1} - q_k = Delta N_k and, closing the ring, sum q_k = 0 (compatibility
//      of the slips q/(S_t A)). Their complementary energy sum q^2 / (2 S_t A) gives by
//      Castigliano delta_s = F sum_rings (Delta M/F)^2 sum_k (Q_k - mean Q)^2 / (S_t A),
//      Q_k = sum_{j<=k} Delta N_j / Delta M. For the example (S_t = 6e10) this is 4.0e-5 m/N,
//      as large as the bending term (4.4e-5 m/N): the 12-element ring with one shear bond
//      per element pair is a hollow tube with a soft wall in shear.
//  (4) indentation at the rollers: Hertz with R* = r (A17), E* of internode-steel, F/2 on
//      one element at each loading and each support roller (phi0 = 0: one element on top,
//      one at the bottom).
// Not modelled: ovalisation of the rings, twisting of the elements by the shear flow, and
// friction in the (initially zero-overlap) contacts of ring neighbours.
struct BeamModel {
  double r = 0.77e-3, L = 10e-3, Sn = 0, St = 0, bds = 0, E = 0, nu = 0, E_steel = 0, nu_steel = 0;
  double Ls = 0.1, Ll = 0.1 / 3, phi0 = 0;
  int rings = 11;
  bool hertz = true, shear = true, indent = true;

  double Rc() const { return r / std::sin(kPi / 12); }
  double A() const { return kPi * std::pow(bds * r, 2); }
  double I() const { return kPi * std::pow(bds * r, 4) / 4; }
  std::vector<double> heights() const {
    std::vector<double> z;
    for (int k = 0; k < 12; ++k) z.push_back(Rc() * std::cos(phi0 + k * kPi / 6));
    return z;
  }
  double sum_z2() const {
    double s = 0;
    for (double z : heights()) s += z * z;
    return s;
  }
  double k_theta() const { return Sn * (A() * sum_z2() + 12 * I()); }
  double EI() const { return k_theta() * L; }
  /// Moment per unit total load F at x.
  double m_of(double x) const {
    const double ax = std::fabs(x);
    if (ax >= Ls / 2) return 0;
    if (ax >= Ll / 2) return 0.5 * (Ls / 2 - ax);
    return 0.5 * (Ls - Ll) / 2;
  }
  /// Axial (compression > 0) force of a tip pair approached by u.
  double pair_force(double u) const {
    double f = Sn * A() * u;
    if (hertz && u > 0) {
      const double Es = E / (2 * (1 - nu * nu)), Rs = r / 2;
      f += 4.0 / 3.0 * Es * std::sqrt(Rs) * u * std::sqrt(u);
    }
    return f;
  }
  double moment(double theta) const {
    const auto z = heights();
    auto axial = [&](double e) {
      double s = 0;
      for (double zk : z) s += pair_force(theta * (zk - e));
      return s;
    };
    double lo = -2 * Rc(), hi = 2 * Rc();  // axial(e) decreases with e
    for (int it = 0; it < 64; ++it) {
      const double mid = 0.5 * (lo + hi);
      (axial(mid) > 0 ? lo : hi) = mid;
    }
    const double e = 0.5 * (lo + hi);
    double M = 12 * Sn * I() * theta;
    for (double zk : z) M += pair_force(theta * (zk - e)) * (zk - e);
    return M;
  }
  double rotation(double M) const {
    double lo = 0, hi = M / k_theta();  // Hertz only stiffens: theta <= M / k_theta
    for (int it = 0; it < 64; ++it) {
      const double mid = 0.5 * (lo + hi);
      (moment(mid) < M ? lo : hi) = mid;
    }
    return 0.5 * (lo + hi);
  }
  /// Shear compliance of the ring bonds (m/N), term (3).
  double shear_compliance() const {
    const auto z = heights();
    const double A_ = A(), sz2 = sum_z2(), fa = A_ * sz2 / (A_ * sz2 + 12 * I());
    std::vector<double> Q;
    double acc = 0;
    for (double zk : z) { acc += fa * zk / sz2; Q.push_back(acc); }
    double mean = 0;
    for (double q : Q) mean += q / 12;
    double ss = 0;
    for (double q : Q) ss += (q - mean) * (q - mean);
    double sum_dm2 = 0;
    for (int k = 0; k < rings; ++k) {
      const double xk = (k - 0.5 * (rings - 1)) * L;
      const double dm = m_of(xk + L / 2) - m_of(xk - L / 2);
      sum_dm2 += dm * dm;
    }
    return sum_dm2 * ss / (St * A_);
  }
  /// Plunger travel at total load F (m).
  double travel(double F) const {
    double d = 0;
    for (int k = 0; k + 1 < rings; ++k) {
      const double m = m_of((k + 1 - 0.5 * rings) * L);
      d += rotation(F * m) * m;
    }
    if (shear) d += shear_compliance() * F;
    if (indent) {
      const double Ec = 1.0 / ((1 - nu * nu) / E + (1 - nu_steel * nu_steel) / E_steel);
      d += 2 * std::pow(3 * (F / 2) / (4 * Ec * std::sqrt(r)), 2.0 / 3.0);
    }
    return d;
  }
  /// Slope dF/dw of the model curve over the travel window [a, b] (m).
  double slope_in(double a, double b) const {
    std::vector<double> w, f;
    for (double F = 0.02; F < 400; F *= 1.02) {
      const double t = travel(F);
      if (t > b) break;
      w.push_back(t);
      f.push_back(F);
    }
    return slope(w, f, a, b);
  }
};

BeamModel model_of(const std::vector<std::string>& sets) {
  auto num = [&](const std::string& k) { return deck_number("internode", sets, k); };
  BeamModel m;
  m.Sn = num("bonds.internode-internode.normal_stiffness");
  m.St = num("bonds.internode-internode.shear_stiffness");
  m.bds = num("bonds.internode-internode.disk_scale");
  m.E = num("materials.internode.youngs_modulus");
  m.nu = num("materials.internode.poisson");
  m.E_steel = num("materials.steel.youngs_modulus");
  m.nu_steel = num("materials.steel.poisson");
  m.Ls = num("bending.support_span");
  m.Ll = num("bending.loading_span");
  m.phi0 = 0;
  return m;
}

}  // namespace

TEST_CASE("beam model of the test itself: the discrete interface sum equals the four-point formula "
          "delta = (F/2) a^2 (3 L_s - 4 a) / (6 EI) within 0.5 %, EI = 0.350 N m^2 for the example",
          "[bend]") {
  BeamModel m = model_of({});
  m.hertz = m.shear = m.indent = false;
  const double a = (m.Ls - m.Ll) / 2;
  const double formula = 0.5 * a * a * (3 * m.Ls - 4 * a) / (6 * m.EI());
  CHECK(m.EI() == Approx(0.350).epsilon(0.01));  // docs/model.md 1.2
  CHECK(formula == Approx(4.4e-5).epsilon(0.01));  // docs/model.md 6.1: about 4.4e-5 m/N
  CHECK(m.travel(1.0) == Approx(formula).epsilon(0.005));
  // k_theta does not depend on the ring angle (sum cos^2 = 6 for any phi0)
  BeamModel m2 = m;
  m2.phi0 = 0.2;
  CHECK(m2.EI() == Approx(m.EI()).epsilon(1e-12));
}

TEST_CASE("bending rig placement (docs/model.md 6 step 2): supports touch the lowest element at their position "
          "(gap 0 within 1 nm), loading rollers start 0.1 mm above the nearest element, for both examples "
          "(the node sample's larger node ring is not under a roller)",
          "[bend]") {
  for (const std::string ex : {"internode", "node"}) {
    Deck deck = Deck::load(kExamples + ex + ".toml");
    culm::Simulation sim;
    culm::BendSetup setup;
    culm::build_bend(deck, sim, setup);
    REQUIRE(sim.geometries.size() == 4);
    const auto& P = sim.particles;
    for (int g = 0; g < 4; ++g) {
      const culm::Geometry& G = sim.geometries[g];
      INFO(ex << ": " << G.name);
      CHECK(G.kind == culm::Geometry::Roller);
      // roller axis along y through (x_r, z_r): exact segment distance to every element
      // (test helper, independent of the solver's capsule kernel)
      const culm::math::Vec3 R0 = G.origin - 0.5 * G.length * G.dir, Rd = G.length * G.dir;
      double gap = 1e9;
      for (culm::Index k = 0; k < P.size(); ++k) {
        const culm::math::Vec3 ax = culm::math::rotate(P.q[k], culm::math::Vec3{0, 0, 1});
        const double d = culm::test::segment_distance_exact(P.x[k] - P.hl[k] * ax, 2 * P.hl[k] * ax, R0, Rd);
        gap = std::min(gap, d - P.radius[k] - G.radius);
      }
      const bool loading = g >= 2;
      CHECK(gap == Approx(loading ? 1e-4 : 0.0).margin(1e-9));
      CHECK(G.origin.x == Approx((g % 2 ? 0.5 : -0.5) * (loading ? setup.rig.loading_span : setup.rig.support_span)));
      CHECK(G.origin.z * (loading ? 1 : -1) > 0);  // above / below the sample
    }
  }
}

TEST_CASE("elastic regime: initial slope of F(w) of the internode sample against four-point beam theory "
          "for the bond-layout section (bond bending + tip Hertz + ring-bond shear + roller indentation), "
          "within 10 %, at S_t = 6e10 and 5e11 N/m^3 - quasi-static (v/2 within 2 %)",
          "[bend][slow]") {
  // phi0 = 0: one element on top and one at the bottom, strengths out of reach
  const std::vector<std::string> base = unbreakable() + std::vector<std::string>{"sample.rotation=fixed", "sample.phi0_deg=0"};
  const double v = 0.1, a = 0.2e-3, b = 1.0e-3;
  struct Case {
    double St;
    double measured = 0, predicted = 0, eb = 0;
  };
  std::vector<Case> cases = {{6e10}, {5e11}};
  for (Case& c : cases) {
    const auto sets = base + std::vector<std::string>{"bonds.internode-internode.shear_stiffness=" + std::to_string(c.St)};
    const BendResult r = bend("internode", sets + coarse(v, 1.1e-3));
    CHECK(r.broken_tension + r.broken_shear == 0);
    c.measured = slope(r.deflection, r.force, a, b);
    const BeamModel m = model_of(sets);
    c.predicted = m.slope_in(a, b);
    BeamModel eb = m;
    eb.hertz = eb.shear = eb.indent = false;
    c.eb = eb.slope_in(a, b);
    BeamModel noshear = m, nohertz = m;
    noshear.shear = false;
    nohertz.hertz = false;
    std::printf("[bend elastic] S_t = %.3g: slope %.3f N/mm measured (0.2-1.0 mm, %.2f m/s); beam theory %.3f N/mm "
                "(Euler-Bernoulli, EI = %.3f N m^2, alone %.3f; without tip Hertz %.3f; without ring shear %.3f; "
                "shear compliance %.3g m/N); measured / theory %.3f\n",
                c.St, c.measured * 1e-3, v, c.predicted * 1e-3, m.EI(), c.eb * 1e-3, nohertz.slope_in(a, b) * 1e-3,
                noshear.slope_in(a, b) * 1e-3, m.shear_compliance(), c.measured / c.predicted);
    INFO("S_t = " << c.St << ": measured " << c.measured << " N/m, beam theory " << c.predicted << " N/m");
    CHECK(c.measured == Approx(c.predicted).epsilon(0.10));
    if (c.St == 6e10) {
      // quasi-static: half the speed, shorter stroke, the same slope over 0.2-0.5 mm
      const BendResult h = bend("internode", sets + coarse(v / 2, 0.55e-3));
      const double s_full = slope(r.deflection, r.force, a, 0.5e-3), s_half = slope(h.deflection, h.force, a, 0.5e-3);
      std::printf("[bend elastic] quasi-static: slope 0.2-0.5 mm %.3f N/mm at %.3f m/s, %.3f N/mm at %.3f m/s\n",
                  s_full * 1e-3, v, s_half * 1e-3, v / 2);
      CHECK(s_half == Approx(s_full).epsilon(0.02));
    }
  }
  // the shear channel is real: eight times stiffer ring-bond shear raises the slope as the
  // model says (the ratio of the two measured slopes within 10 % of the predicted ratio)
  CHECK(cases[1].measured / cases[0].measured == Approx(cases[1].predicted / cases[0].predicted).epsilon(0.10));
}

TEST_CASE("compliance budget (core/budget.hpp, unit-load method): the parts of the internode sample's elastic members "
          "add up to the measured compliance 1/slope of F(w) within 10 %, the ring bonds' part within 20 % of beam "
          "theory's shear term (3) (which leaves out the elements' twisting by the shear flow), mirror interfaces "
          "carry equal parts (2 %)",
          "[bend][slow][budget]") {
  const std::vector<std::string> sets = unbreakable() + std::vector<std::string>{"sample.rotation=fixed", "sample.phi0_deg=0"};
  const double a = 0.2e-3, b = 1.0e-3;
  // at 0.05 m/s: what the parts leave (inertia, sliding, rolling friction) is 4 % of the travel, 6 % at 0.1 m/s
  const BendResult r = bend("internode", sets + coarse(0.05, 1.1e-3) + std::vector<std::string>{"bending.budget=[2e-4, 1e-3]"});
  const culm::ComplianceBudget& B = r.budget;
  REQUIRE(B.names.size() == 17);   // 10 interfaces, ring shear and other, centre, tips, rings, two roller pairs
  REQUIRE(B.dF > 0);
  const double measured = 1.0 / slope(r.deflection, r.force, a, b), parts = B.accounted() / B.dF;
  const BeamModel m = model_of(sets);
  std::printf("[bend budget] 0.2-1.0 mm: compliance %.4g m/N measured, %.4g m/N the budget's travel, %.4g m/N its "
              "parts (%.1f %%); ring bonds %.4g m/N in shear, %.4g in their other channels (beam theory's shear term %.4g); "
              "tips %.4g, rollers %.4g + %.4g m/N\n",
              measured, B.dw / B.dF, parts, 100 * parts / measured, B.travel[10] / B.dF, B.travel[11] / B.dF,
              m.shear_compliance(),
              B.travel[13] / B.dF, B.travel[15] / B.dF, B.travel[16] / B.dF);
  CHECK(parts == Approx(measured).epsilon(0.10));
  CHECK(B.accounted() == Approx(B.dw).epsilon(0.10));
  CHECK((B.travel[10] + B.travel[11]) / B.dF == Approx(m.shear_compliance()).epsilon(0.20));
  for (int k = 0; k < 5; ++k) CHECK(B.travel[k] == Approx(B.travel[9 - k]).epsilon(0.02));
  for (double t : B.travel) CHECK(t > -1e-3 * B.dw);   // each part a positive work (to round-off)
}

TEST_CASE("quasi-static loading: the force at the end of a 2.5 mm stroke (F_B of the shortened test) "
          "changes by less than 3 % between plunger speeds v and v/2 (internode and node examples)",
          "[bend][slow]") {
  const double v = 0.2, stroke = 2.5e-3;
  for (const std::string ex : {"internode", "node"}) {
    const BendResult fast = bend(ex, coarse(v, stroke));
    const BendResult slow = bend(ex, coarse(v / 2, stroke));
    std::printf("[bend quasi-static] %s: F_B(2.5 mm) = %.2f N at %.2f m/s, %.2f N at %.2f m/s (%+.2f %%); "
                "F(2 mm) %.2f / %.2f N\n",
                ex.c_str(), fast.F_max_N, v, slow.F_max_N, v / 2, 100 * (fast.F_max_N / slow.F_max_N - 1),
                force_at(fast, 2e-3), force_at(slow, 2e-3));
    CHECK(fast.F_max_N == Approx(slow.F_max_N).epsilon(0.03));
    CHECK(fast.deflection_at_max_mm > 2.3);  // still rising at the end of the stroke
    CHECK(slow.deflection_at_max_mm > 2.3);
    CHECK(fast.broken_tension + fast.broken_shear == 0);
    CHECK(slow.broken_tension + slow.broken_shear == 0);
  }
}

TEST_CASE("failure: node sample with sigma_max,I-N at its low level 2e7 Pa breaks through at the "
          "internode-node interface (pieces > 1, only the 12 I-N bonds of one interface, half of them on the tension "
          "side, abrupt drop) - the break force scales with the strength (1e7 Pa: half the force, within 10 %)",
          "[bend][slow]") {
  struct Run {
    double sigma, stroke;
    BendResult r;
  };
  std::vector<Run> runs = {{2e7, 6e-3, {}}, {1e7, 3.5e-3, {}}};
  for (Run& x : runs) {
    x.r = bend("node", coarse(0.2, x.stroke) +
                           std::vector<std::string>{"bonds.internode-node.normal_strength=" + std::to_string(x.sigma)});
    const BendResult& r = x.r;
    const auto it = r.broken_by_pair.find("internode-node");
    const long in = it == r.broken_by_pair.end() ? 0 : static_cast<long>(it->second);
    std::printf("[bend failure] node, sigma_I-N = %.0e Pa: F_B %.1f N at %.2f mm, %lld bonds broken (%ld I-N, %lld "
                "tension side, %lld in tension), %d force drops, %d pieces\n",
                x.sigma, r.F_max_N, r.deflection_at_max_mm, static_cast<long long>(r.broken_tension + r.broken_shear), in,
                static_cast<long long>(r.broken_tension_side), static_cast<long long>(r.broken_tension), r.force_drops,
                r.pieces);
    INFO("sigma_max,I-N = " << x.sigma);
    CHECK(r.pieces > 1);
    // a whole interface: the 12 tip-to-tip I-N bonds of one side of the node, and nothing else
    CHECK(in == 12);
    CHECK(r.broken_tension + r.broken_shear == 12);
    CHECK(r.broken_tension == 12);  // Eq. 8 (sigma), not Eq. 9 (tau): the bending stress breaks them
    // half of a ring of 12 lies below the local axis when it breaks (phi0 = 4 deg for seed 1)
    CHECK(r.broken_tension_side >= 5);
    CHECK(r.broken_tension_side <= 7);
    CHECK(r.force_drops >= 1);
    // F_B is reached before the end of the stroke; the sample then falls through (F -> 0)
    CHECK(r.deflection_at_max_mm < x.stroke * 1e3 - 0.2);
    CHECK(r.force.back() < 0.1 * r.F_max_N);
    CHECK(r.utilisation.at("internode-node").tension == 1.0);  // broken in tension
  }
  // in the elastic range the bond stress (Eq. 8) is proportional to the bending moment, so
  // the force at break is proportional to sigma_max
  CHECK(runs[0].r.F_max_N / runs[1].r.F_max_N == Approx(2.0).epsilon(0.10));
}

TEST_CASE("failure: node sample at sigma_max,I-N = 5e7 Pa (half the example's 1e8): no bond breaks, one piece "
          "over the full 12 mm stroke (the break-through strength lies below: 4.3e7-4.4e7 Pa at 0.2 m/s)",
          "[bend][slow]") {
  const BendResult r = bend("node", coarse(0.2, 12e-3) + std::vector<std::string>{"bonds.internode-node.normal_strength=5e7"});
  std::printf("[bend failure] node, sigma_I-N = 5e7 Pa at 0.2 m/s: F_B %.1f N at %.2f mm, %lld bonds broken, %d force "
              "drops, %d pieces\n",
              r.F_max_N, r.deflection_at_max_mm, static_cast<long long>(r.broken_tension + r.broken_shear), r.force_drops,
              r.pieces);
  CHECK(r.broken_tension + r.broken_shear == 0);
  CHECK(r.pieces == 1);
  CHECK(r.force_drops == 0);
  CHECK(r.deflection.back() == Approx(12e-3).margin(0.02e-3));
  // the most loaded I-N bond came within the ratio of the break-through strength to 5e7 Pa
  const double u = r.utilisation.at("internode-node").tension;
  std::printf("[bend failure] node, sigma_I-N = 5e7 Pa: peak I-N sigma/sigma_max %.3f\n", u);
  CHECK(u < 1.0);
  CHECK(u > 0.8);
}

TEST_CASE("failure: internode sample with the example parameters: no bond breaks, no abrupt force drop, "
          "one piece over the full 12 mm stroke",
          "[bend][slow]") {
  const BendResult r = bend("internode", coarse(0.2, 12e-3));
  std::printf("[bend failure] internode example at 0.2 m/s: F_B %.1f N at %.2f mm, %lld bonds broken, %d force drops, "
              "%d pieces, %lld steps in %.1f s\n",
              r.F_max_N, r.deflection_at_max_mm, static_cast<long long>(r.broken_tension + r.broken_shear), r.force_drops,
              r.pieces, static_cast<long long>(r.steps), r.wall_s);
  CHECK(r.broken_tension + r.broken_shear == 0);
  CHECK(r.force_drops == 0);
  CHECK(r.pieces == 1);
  CHECK(r.deflection.back() == Approx(12e-3).margin(0.02e-3));
  REQUIRE(r.utilisation.size() == 1);  // one bond pair type in the internode sample
  const culm::BondUtilisation u = r.utilisation.at("internode-internode");
  std::printf("[bend failure] internode example: peak I-I sigma/sigma_max %.3f, tau/tau_max %.3f\n", u.tension, u.shear);
  CHECK(u.tension < 1.0);
  CHECK(u.shear < 1.0);
  CHECK(u.tension > 0.05);  // the bonds carry the bending
}

// ------------------------------------------------------------------------------------
// The "edem" profile (docs/fidelity.md): a bond acts only while the contact radii of its
// elements overlap (`range = "contact-radius"`).
namespace {

/// One internode-node interface of the node sample under the moment M = F a / 2 of the
/// constant-moment span (a = (L_s - L_l) / 2): the two rings turn as rigid bodies by theta
/// about a neutral axis at height e; the tip-to-tip bond k at height z_k is compressed by
/// theta (z_k - e) (force S_n A per m, bending moment S_n I theta) and, once its tips'
/// initial gap g0 has closed, the overlaid Hertz contact adds 4/3 E* sqrt(R*) d^1.5 (R* and
/// E* of the two elements, docs/model.md 2); e balances the axial forces. The convex-side
/// bond, lowest at z_min, is lost once it has opened by u_c = f_c (r_i + r_j) - d0 (d0 the
/// anchors' initial distance): the load at which that happens is F = 2 M(theta_c) / a.
struct InterfaceModel {
  std::vector<double> z;   ///< the bonds' heights (m), from the sample's axis
  double Sn = 0, A = 0, I = 0, Es = 0, Rs = 0, g0 = 0, uc = 0, arm = 0;
  bool hertz = true;

  double pair_force(double u) const {
    double f = Sn * A * u;
    if (hertz && u > g0) f += 4.0 / 3.0 * Es * std::sqrt(Rs) * std::pow(u - g0, 1.5);
    return f;
  }
  double axis(double theta) const {
    double lo = -1e-2, hi = 1e-2;  // the axial sum decreases with e
    for (int it = 0; it < 80; ++it) {
      const double e = 0.5 * (lo + hi);
      double s = 0;
      for (double zk : z) s += pair_force(theta * (zk - e));
      (s > 0 ? lo : hi) = e;
    }
    return 0.5 * (lo + hi);
  }
  double moment(double theta) const {
    const double e = axis(theta);
    double M = static_cast<double>(z.size()) * Sn * I * theta;
    for (double zk : z) M += pair_force(theta * (zk - e)) * (zk - e);
    return M;
  }
  /// The load F at which the convex-side bond reaches u_c.
  double load_at_loss() const {
    const double zmin = *std::min_element(z.begin(), z.end());
    double lo = 0, hi = 1.0;
    for (int it = 0; it < 80; ++it) {
      const double th = 0.5 * (lo + hi);
      (th * (axis(th) - zmin) < uc ? lo : hi) = th;
    }
    return 2 * moment(0.5 * (lo + hi)) / arm;
  }
};

InterfaceModel interface_model(const std::vector<std::string>& sets) {
  Deck deck = Deck::load(kExamples + "node.toml", sets);
  culm::Simulation sim;
  culm::BendSetup setup;
  culm::build_bend(deck, sim, setup);
  auto num = [&](const std::string& k) { return deck_number("node", sets, k); };
  const auto& P = sim.particles;
  // the bonds between an internode (r = 0.77 mm) and a node ring element (0.79 mm) at x > 0
  InterfaceModel m;
  double zc = 0, d0 = 0, ri = 0, rj = 0;
  std::vector<double> z;
  for (culm::Index k = 0; k < sim.bonds.size(); ++k) {
    const culm::Index i = sim.bonds.i[k], j = sim.bonds.j[k];
    const double a = std::min(P.radius[i], P.radius[j]), b = std::max(P.radius[i], P.radius[j]);
    if (!(a < 0.78e-3 && b > 0.78e-3 && b < 1e-3)) continue;
    const double xm = 0.5 * (P.x[i].x + P.x[j].x);
    if (xm < 0) continue;
    const culm::math::Vec3 ai = culm::math::rotate(P.q[i], culm::math::Vec3{0, 0, 1}),
                           aj = culm::math::rotate(P.q[j], culm::math::Vec3{0, 0, 1});
    double d = 1e9;
    for (int si : {-1, 1})
      for (int sj : {-1, 1}) d = std::min(d, culm::math::norm((P.x[i] + si * P.hl[i] * ai) - (P.x[j] + sj * P.hl[j] * aj)));
    d0 += d;
    ri = a;
    rj = b;
    z.push_back(0.5 * (P.x[i].z + P.x[j].z));
  }
  REQUIRE(z.size() == 12);
  for (double zk : z) zc += zk / 12;
  for (double zk : z) m.z.push_back(zk - zc);
  d0 /= 12;
  const double fc = num("bonds.contact_radius_factor"), bds = num("bonds.internode-node.disk_scale");
  m.Sn = num("bonds.internode-node.normal_stiffness");
  m.A = kPi * std::pow(bds * ri, 2);
  m.I = kPi * std::pow(bds * ri, 4) / 4;
  const double Ei = num("materials.internode.youngs_modulus"), ni = num("materials.internode.poisson"),
               En = num("materials.node.youngs_modulus"), nn = num("materials.node.poisson");
  m.Es = 1.0 / ((1 - ni * ni) / Ei + (1 - nn * nn) / En);
  m.Rs = ri * rj / (ri + rj);
  m.g0 = d0 - (ri + rj);
  m.uc = fc * (ri + rj) - d0;
  m.arm = 0.5 * (num("bending.support_span") - num("bending.loading_span"));
  return m;
}

}  // namespace

TEST_CASE("edem profile: the node sample's F_B is the load at which the convex-side internode-node bond leaves its "
          "range, from beam theory with the interface's compliance (bonds and tip Hertz), within 10 % at S_N,I-N = "
          "5e10 and 1e11 N/m^3, the ratio of the two within 5 % (culm-1: no bond lost, F_B at the stroke's end), the "
          "bonds going mostly on the convex side, with abrupt drops, in one piece",
          "[bend][slow][fidelity]") {
  // phi0 = 0, the I-N strengths out of reach: the bonds are lost by their range alone
  const std::vector<std::string> base = {"model.profile=edem", "sample.rotation=fixed", "sample.phi0_deg=0",
                                         "bonds.internode-node.normal_strength=1e12",
                                         "bonds.internode-node.shear_strength=1e12"};
  std::vector<double> measured, predicted;
  for (const char* sn : {"5e10", "1e11"}) {
    const auto sets = base + std::vector<std::string>{std::string("bonds.internode-node.normal_stiffness=") + sn};
    const InterfaceModel m = interface_model(sets);
    const BendResult r = bend("node", sets + coarse(0.2, 8e-3));
    const auto it = r.broken_by_pair.find("internode-node");
    const long in = it == r.broken_by_pair.end() ? 0 : static_cast<long>(it->second);
    predicted.push_back(m.load_at_loss());
    measured.push_back(r.F_max_N);
    InterfaceModel bonds_only = m;
    bonds_only.hertz = false;
    std::printf("[bend edem] node, S_N,I-N = %s: F_B %.2f N at %.2f mm, beam theory %.2f N (bonds alone %.2f N; u_c "
                "%.4g mm, tip gap %.3g um), %ld I-N bonds lost (%lld on the tension side), %d drops, %d pieces\n",
                sn, r.F_max_N, r.deflection_at_max_mm, predicted.back(), bonds_only.load_at_loss(), m.uc * 1e3,
                m.g0 * 1e6, in, static_cast<long long>(r.broken_tension_side), r.force_drops, r.pieces);
    INFO("S_N,I-N = " << sn);
    CHECK(in >= 1);   // lost at the interface the model describes
    CHECK(r.deflection_at_max_mm < 8.0 - 0.2);
    // the paper's failure mode at this softer interface: bonds lost mostly on the convex side,
    // abrupt drops, the concave side holds (one piece)
    CHECK(2 * r.broken_tension_side > in);
    CHECK(r.force_drops >= 1);
    CHECK(r.pieces == 1);
    CHECK(measured.back() == Approx(predicted.back()).epsilon(0.10));
  }
  CHECK(measured[1] / measured[0] == Approx(predicted[1] / predicted[0]).epsilon(0.05));
}

TEST_CASE("edem profile: the node sample with sigma_max,I-N at its low level 2e7 Pa breaks through at an "
          "internode-node interface (12 I-N bonds, half on the tension side, abrupt drop, two pieces) before 6 mm, "
          "as every run of the paper's node screening at that level",
          "[bend][slow][fidelity]") {
  const BendResult r =
      bend("node", coarse(0.2, 6e-3) + std::vector<std::string>{"model.profile=edem", "bonds.internode-node.normal_strength=2e7"});
  const auto it = r.broken_by_pair.find("internode-node");
  const long in = it == r.broken_by_pair.end() ? 0 : static_cast<long>(it->second);
  std::printf("[bend edem] node, sigma_I-N = 2e7 Pa: F_B %.2f N at %.2f mm, %ld I-N bonds broken (%lld tension side), "
              "%d drops, %d pieces\n",
              r.F_max_N, r.deflection_at_max_mm, in, static_cast<long long>(r.broken_tension_side), r.force_drops, r.pieces);
  CHECK(r.pieces > 1);
  CHECK(in == 12);
  CHECK(r.broken_tension + r.broken_shear == 12);
  CHECK(r.broken_tension_side >= 5);
  CHECK(r.broken_tension_side <= 7);
  CHECK(r.force_drops >= 1);
  CHECK(r.deflection_at_max_mm < 6.0 - 0.2);
  CHECK(r.force.back() < 0.1 * r.F_max_N);
}
