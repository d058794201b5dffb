#pragma once
/// \file integrator.hpp
/// Rigid-body integration pieces (SPEC 5.4): angular velocity from the world-frame
/// angular momentum for the capsule's principal inertia, and the Richardson quaternion
/// update of LAMMPS' fix nve/asphere (second order, branch-free).
#include "backends/math.hpp"

namespace culm::kernels {
using math::Vec3;
using math::Quat;

/// omega = R I_body^-1 R^T L, with inv_inertia the body principal inverse moments. For an
/// isotropic body (a sphere) this is L / I; for one symmetric about its z axis a (a capsule:
/// inv_inertia.x == .y) L / I_t + (1/I_a - 1/I_t) (a . L) a, without the two rotations.
CULM_INLINE Vec3 omega_from_angmom(Quat q, Vec3 L, Vec3 inv_inertia) {
  using namespace math;
  if (inv_inertia.x == inv_inertia.z && inv_inertia.x == inv_inertia.y) return inv_inertia.x * L;
  if (inv_inertia.x == inv_inertia.y) {
    const Vec3 a = axis_z(q);
    return inv_inertia.x * L + ((inv_inertia.z - inv_inertia.x) * dot(a, L)) * a;
  }
  const Vec3 b = rotate_inv(q, L);
  return rotate(q, Vec3{b.x * inv_inertia.x, b.y * inv_inertia.y, b.z * inv_inertia.z});
}

/// q + h * (0, w) (x) q, normalised (q unit: the step moves it off the sphere by
/// O(h^2 |w|^2), which normalized_near_unit corrects without a root).
CULM_INLINE Quat advance_quat(Quat q, Vec3 w, double h) {
  const Quat wq = Quat{0, w.x, w.y, w.z} * q;
  return math::normalized_near_unit(Quat{q.w + h * wq.w, q.x + h * wq.x, q.y + h * wq.y, q.z + h * wq.z});
}

/// One Richardson step of dq/dt = 1/2 w (x) q over dt with w recomputed from L at the half step.
CULM_INLINE Quat richardson(Quat q, Vec3 L, Vec3 inv_inertia, double dt) {
  const double dtq = 0.5 * dt;
  const Vec3 w0 = omega_from_angmom(q, L, inv_inertia);
  const Quat qfull = advance_quat(q, w0, dtq);
  Quat qh = advance_quat(q, w0, 0.5 * dtq);
  const Vec3 wh = omega_from_angmom(qh, L, inv_inertia);
  qh = advance_quat(qh, wh, 0.5 * dtq);
  return math::normalized_near_unit(
      Quat{2 * qh.w - qfull.w, 2 * qh.x - qfull.x, 2 * qh.y - qfull.y, 2 * qh.z - qfull.z});
}

/// Solid capsule mass and principal inertia (body z = axis), SPEC 5.3.
/// r: radius, h: straight length. Returns {m, I_transverse, I_axial}.
struct CapsuleInertia { double mass, It, Ia; };
CULM_INLINE CapsuleInertia capsule_inertia(double rho, double r, double h) {
  using math::pi;
  const double mc = rho * pi * r * r * h;
  const double mh = rho * (2.0 / 3.0) * pi * r * r * r;
  const double Ia = 0.5 * mc * r * r + 0.8 * mh * r * r;
  const double It = mc * (h * h / 12.0 + r * r / 4.0) +
                    2.0 * mh * (0.4 * r * r + h * h / 4.0 + 3.0 * h * r / 8.0);
  return {mc + 2.0 * mh, It, Ia};
}

}  // namespace culm::kernels
