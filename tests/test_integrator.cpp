// Rigid-body integration (SPEC 5.3, 5.4): a free torque-free capsule tumbling for 1e5
// steps conserves kinetic energy (1e-6 relative) and angular momentum, and follows the
// analytic symmetric-top motion; free flight under gravity is exact for velocity Verlet;
// the capsule inertia matches its closed form.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "kernels/integrator.hpp"
#include "test_helpers.hpp"

using namespace culm;
using namespace culm::math;
namespace T = culm::test;

namespace {
bool verbose() { return std::getenv("CULM_TEST_VERBOSE") != nullptr; }

/// Quaternion of a rotation by angle a about unit axis u.
Quat rotation(Vec3 u, double a) { return from_rotation_vector(a * unit(u)); }
}  // namespace

TEST_CASE("capsule inertia: I_zz = m_c r^2/2 + 4/5 m_h r^2, I_xx by the parallel-axis sum (SPEC 5.3, rel 1e-12)",
          "[integrator]") {
  // Independent route: a capsule is a cylinder plus a sphere split in two; transverse
  // moment of each hemisphere about its own centroid (83/320) m_h r^2, shifted by h/2 + 3r/8.
  const double rho = 527.87, r = 0.79e-3, h = 8.42e-3;
  const auto in = kernels::capsule_inertia(rho, r, h);
  const double mc = rho * T::kPi * r * r * h, ms = rho * 4.0 / 3.0 * T::kPi * r * r * r, mh = 0.5 * ms;
  CHECK(in.mass == Approx(mc + ms).epsilon(1e-12));
  CHECK(in.Ia == Approx(0.5 * mc * r * r + 0.4 * ms * r * r).epsilon(1e-12));
  const double dz = 0.5 * h + 3.0 * r / 8.0;
  const double It = mc * (h * h / 12 + r * r / 4) + 2 * (83.0 / 320.0 * mh * r * r + mh * dz * dz);
  CHECK(in.It == Approx(It).epsilon(1e-12));
  // a sphere: 2/5 m r^2 about every axis
  const auto sp = kernels::capsule_inertia(rho, r, 0.0);
  CHECK(sp.It == Approx(0.4 * sp.mass * r * r).epsilon(1e-12));
  CHECK(sp.Ia == Approx(0.4 * sp.mass * r * r).epsilon(1e-12));
}

TEST_CASE("free tumbling capsule (1e5 Verlet/Richardson steps of 3e-7 s) conserves energy and angular momentum "
          "to 1e-6 and stays on the analytic precession cone (1e-5)",
          "[integrator]") {
  // Torque-free symmetric top (I_1 = I_2 = I_t, I_3 = I_a): L is constant, the axis a
  // precesses about L at Omega = |L| / I_t, the body spins about a at
  // psi' = (L.a)(1/I_a - 1/I_t); R(t) = Rot(L^, Omega t) R0 Rot(z, psi' t).
  const Material A = T::internode();
  const double r = 0.79e-3, L = 10e-3, dt = 3e-7;
  const int steps = 100000;
  Simulation sim;
  T::setup_tables(sim, {A}, T::coefficients(0.5, 0.5, 0.0));
  sim.settings.dt = dt;
  const Vec3 w0{700.0, -350.0, 1200.0};  // rad/s, world frame; asymmetric to the axis
  const Vec3 axis0 = unit(Vec3{0.3, 0.5, 0.8});
  sim.particles.add(T::capsule(sim, 0, Vec3{0, 0, 0}, axis0, r, L, Vec3{0.1, 0, 0}, w0));
  sim.initialize();
  REQUIRE(sim.dt() == dt);
  sim.particles.to_host();
  const Quat q0 = sim.particles.q[0];
  const Vec3 L0 = sim.particles.L[0];
  const double E0 = sim.kinetic_energy();
  const double It = sim.particles.inertia_transverse(0), Ia = sim.particles.inertia_axial(0);
  const double Erot0 = E0 - 0.5 * sim.particles.mass[0] * 0.01;
  double max_dE = 0, max_dL = 0;
  for (int s = 1; s <= steps; ++s) {
    sim.step();
    if (s % 100 == 0) {
      sim.particles.to_host();
      max_dE = std::max(max_dE, std::fabs(sim.kinetic_energy() - E0) / E0);
      max_dL = std::max(max_dL, norm(sim.particles.L[0] - L0) / norm(L0));
    }
  }
  sim.particles.to_host();
  const double t = sim.time();
  const Vec3 a0 = rotate(q0, Vec3{0, 0, 1});
  const double Omega = norm(L0) / It, psi = dot(L0, a0) * (1 / Ia - 1 / It);
  const Quat qa = rotation(L0, Omega * t) * q0 * rotation(Vec3{0, 0, 1}, psi * t);
  const Quat qs = sim.particles.q[0];
  const double axis_err = norm(rotate(qs, Vec3{0, 0, 1}) - rotate(qa, Vec3{0, 0, 1}));
  const double frame_err = norm(rotate(qs, Vec3{1, 0, 0}) - rotate(qa, Vec3{1, 0, 0}));
  if (verbose())
    std::printf("tumbling: %d steps, %.2f precession turns, %.2f spin turns, max |dE|/E = %.3g (rotational part "
                "%.3g), max |dL|/|L| = %.3g, axis error %.3g, body-frame error %.3g\n",
                steps, Omega * t / (2 * T::kPi), psi * t / (2 * T::kPi), max_dE, max_dE * E0 / Erot0, max_dL,
                axis_err, frame_err);
  CHECK(Omega * t > 2 * 2 * T::kPi);  // it precessed at least twice
  CHECK(max_dE * E0 / Erot0 < 1e-6);  // relative to the rotational energy
  CHECK(max_dL < 1e-6);
  CHECK(axis_err < 1e-5);
  CHECK(frame_err < 1e-4);
  // translation is untouched by rotation: x = v t
  CHECK(sim.particles.x[0].x == Approx(0.1 * t).epsilon(1e-10));  // 1e5 additions of v dt
}

TEST_CASE("free flight under gravity: velocity Verlet is exact for a constant force (x = x0 + v0 t + g t^2/2, rel 1e-12)",
          "[integrator]") {
  const Material A = T::internode();
  Simulation sim;
  T::setup_tables(sim, {A}, T::coefficients(0.5, 0.5, 0.0));
  const Vec3 g{0.3, -1.0, -9.81}, v0{0.2, 0.5, 1.0};
  sim.settings.gravity = g;
  sim.particles.add(T::sphere(sim, 0, Vec3{0, 0, 0}, 1e-3, v0));
  sim.initialize();
  for (int s = 0; s < 5000; ++s) sim.step();
  sim.particles.to_host();
  const double t = sim.time();
  const Vec3 xe = v0 * t + 0.5 * t * t * g, ve = v0 + t * g;
  CHECK(norm(sim.particles.x[0] - xe) <= 1e-12 * norm(xe));
  CHECK(norm(sim.particles.v[0] - ve) <= 1e-12 * norm(ve));
}

TEST_CASE("near-unit quaternion normalisation: 1 - e/2 + 3e^2/8 agrees with 1/sqrt(1 + e) to 4e-16 for "
          "|e| < 1e-5, and is exact beyond",
          "[integrator]") {
  // a unit quaternion scaled to |q|^2 = 1 + e for e over the whole range a step can give
  const Quat u = normalized(Quat{0.3, -0.5, 0.7, 0.2});
  for (double e : {0.0, 1e-16, -3e-14, 1e-12, -1e-10, 1e-8, -1e-7, 3e-6, -9.9e-6, 1.1e-5, -1e-3, 0.5, 3.0}) {
    const double s = std::sqrt(1.0 + e);
    const Quat q{u.w * s, u.x * s, u.y * s, u.z * s};
    const Quat a = normalized_near_unit(q), b = normalized(q);
    const double d = std::fabs(a.w - b.w) + std::fabs(a.x - b.x) + std::fabs(a.y - b.y) + std::fabs(a.z - b.z);
    INFO("e = " << e);
    CHECK(d < 4e-16 * 4);
    CHECK(std::fabs(a.w * a.w + a.x * a.x + a.y * a.y + a.z * a.z - 1.0) < 1e-15);
  }
}
