#pragma once
/// \file body.hpp
/// Steps 1 and 7 of a time step over the particles, W at a time in lanes
/// (docs/architecture.md, one time step): the state of W bodies in registers, the first half
/// kick and drift with the rotation (integrate_first), the second half kick and the check
/// of every particle's velocities. The rotation's pieces are in integrator.hpp.
#include <cstdint>
#include <cstring>
#include <type_traits>

#include "backends/backend.hpp"
#include "kernels/capsule.hpp"
#include "kernels/integrator.hpp"
#include "kernels/lanes.hpp"
#include "kernels/views.hpp"

namespace culm::kernels {

enum class Scheme { Verlet, Euler };

/// The state of W consecutive particles k0.. in lanes (W = 1: one particle, R = double):
/// what steps 1 and 7 read and write. Each lane computes what its particle alone would,
/// bit for bit (the branches of the one-particle code are selections here, each side
/// computed only where some lane takes it; tests/test_integrator.cpp compares widths).
template <int W>
struct BodyLanes {
  using R = math::Real<W>;
  using Mask = decltype(R() < R());
  math::Vec3T<R> x, v, L, w, ii, axis;
  math::QuatT<R> q;
  R mass, hl;
  Mask moving;   ///< not frozen
  /// Whether spheres' orientations are integrated (ParticleView::sphere_orientation); turn:
  /// whether any lane's is (else q is not read, advanced or written).
  bool orient_spheres = true, turn = true;
  /// The lanes that hold a sphere: no straight part, one moment of inertia.
  CULM_INLINE Mask spheres() const { return (hl == R(0.0)) & (ii.x == ii.y) & (ii.x == ii.z); }
};

template <int W>
CULM_INLINE BodyLanes<W> load_body(const ParticleView& p, Index k0) {
  using namespace math;
  using R = Real<W>;
  BodyLanes<W> s;
  s.x = load_lanes<W>(p.x, k0);
  s.v = load_lanes<W>(p.v, k0);
  s.L = load_lanes<W>(p.L, k0);
  s.w = load_lanes<W>(p.w, k0);
  s.ii = load_lanes<W>(p.inv_inertia, k0);
  s.mass = load_run<W>(&p.mass(k0));
  s.hl = load_run<W>(&p.hl(k0));
  s.orient_spheres = p.sphere_orientation;
  s.turn = s.orient_spheres || any(!s.spheres());
  if (s.turn) s.q = load_quats<W>(p.q, k0);
  // the W flags read as one word where they fill one: none frozen (the usual case) makes
  // every lane moving without W byte loads and conversions
  const auto by_lane = [&] { return from_lanes<W>([&](int l) { return p.frozen(k0 + l) ? 0.0 : 1.0; }) != R(0.0); };
  if constexpr (W == 4 || W == 8) {
    using Word = std::conditional_t<W == 4, std::uint32_t, std::uint64_t>;
    static_assert(sizeof(Word) == W * sizeof(p.frozen(0)), "one flag a byte");
    Word flags;
    std::memcpy(&flags, &p.frozen(k0), sizeof flags);
    s.moving = flags == 0 ? R(0.0) == R(0.0) : by_lane();
  } else {
    s.moving = by_lane();
  }
  return s;
}

/// Stores the velocities (after a kick) and, with all, the position, orientation and the
/// capsules' axes (after a start).
template <int W>
CULM_INLINE void store_body(const ParticleView& p, Index k0, const BodyLanes<W>& s, bool all) {
  using namespace math;
  store_lanes<W>(p.v, k0, s.v);
  store_lanes<W>(p.L, k0, s.L);
  store_lanes<W>(p.w, k0, s.w);
  if (!all) return;
  store_lanes<W>(p.x, k0, s.x);
  if (s.turn) store_quats<W>(p.q, k0, s.q);
  // a sphere's axis is not kept (start_lanes): stored whole where every lane is a capsule
  const auto caps = s.hl != Real<W>(0.0);
  if (!any(!caps)) store_lanes<W>(p.axis, k0, s.axis);
  else if (any(caps))
    for (int l = 0; l < W; ++l)
      if (lane(s.hl, l) != 0) p.axis(k0 + l) = lane_of<W>(s.axis, l);
}

/// Step 1 for particles s (W lanes): first half kick with their loads F, T and drift
/// (Verlet), or drift (Euler); a frozen particle drifts with its given v, w. Returns the
/// squared displacement of each one's axis end points since tip_ref (at the last neighbour
/// build: the first ends of all n particles, then the second ends, so that a sphere, whose
/// ends coincide, reads only the first half): every point of the axis moved at most that
/// much. Sets s.axis where hl != 0 (a sphere's axis enters no kernel: every use is scaled
/// by hl).
template <int W>
CULM_INLINE math::Real<W> start_lanes(BodyLanes<W>& s, Span<Vec3> tip_ref, Index n, Index k0, double dt,
                                     Scheme scheme, const math::Vec3T<math::Real<W>>& F,
                                     const math::Vec3T<math::Real<W>>& T) {
  using namespace math;
  using R = Real<W>;
  using V = Vec3T<R>;
  const auto none = R(0.0) != R(0.0);
  const auto kick = scheme == Scheme::Verlet ? s.moving : none;
  if (any(kick)) {
    const R h = 0.5 * dt / s.mass;
    s.v = select(kick, s.v + h * F, s.v);
    s.L = select(kick, s.L + (0.5 * dt) * T, s.L);
  }
  s.x += dt * s.v;
  // an isotropic body (a sphere): omega does not depend on the orientation, no Richardson
  const auto iso = s.ii.x == s.ii.z;
  const auto kiso = kick & iso, rich = kick & !iso;
  if (any(kiso)) s.w = select(kiso, omega_from_angmom(s.q, s.L, s.ii), s.w);
  if (s.turn) {
    QuatT<R> q = s.q;
    if (any(!rich)) q = advance_quat(s.q, s.w, 0.5 * dt);
    if (any(rich)) {
      // every lane a capsule (the bending sample's batches): the capsule form of omega alone
      const auto sym = (s.ii.x == s.ii.y) & !(s.ii.x == s.ii.z);
      if (!any(!sym)) {
        const auto omega = [&](QuatT<R> at) { return omega_symmetric(at, s.L, s.ii); };
        const QuatT<R> qr = richardson_with(s.q, dt, omega);
        q = select(rich, qr, q);
        s.w = select(rich, omega(qr), s.w);
      } else {
        const QuatT<R> qr = richardson(s.q, s.L, s.ii, dt);
        q = select(rich, qr, q);
        s.w = select(rich, omega_from_angmom(qr, s.L, s.ii), s.w);
      }
    }
    // spheres whose orientation is not kept keep their q, whatever shares their batch
    s.q = s.orient_spheres ? q : select(s.spheres(), s.q, q);
  }
  const auto sphere = s.hl == R(0.0);
  const V tip0 = load_lanes<W>(tip_ref, k0);
  R d2 = norm2(s.x - tip0);
  if (any(!sphere)) {
    s.axis = particle_axis(s.q);
    const V a = s.hl * s.axis;
    const R d0 = norm2(s.x - a - tip0), d1 = norm2(s.x + a - load_lanes<W>(tip_ref, n + k0));
    d2 = select(sphere, d2, max(d0, d1));
  }
  return d2;
}

/// Step 7 for particles s (W lanes): second half kick (Verlet) or kick (Euler) with their
/// loads F, T, and (with omega) new angular velocities; a frozen particle keeps its given
/// ones. Without omega, the caller's next step start sets them (start_lanes, Verlet: from
/// the momentum after its own half kick), and checks them (check_lanes).
template <int W>
CULM_INLINE void kick_lanes(BodyLanes<W>& s, double dt, Scheme scheme, const math::Vec3T<math::Real<W>>& F,
                            const math::Vec3T<math::Real<W>>& T, bool omega = true) {
  using namespace math;
  if (any(s.moving)) {
    const double h = (scheme == Scheme::Verlet ? 0.5 : 1.0) * dt;
    s.v = select(s.moving, s.v + (h / s.mass) * F, s.v);
    s.L = select(s.moving, s.L + h * T, s.L);
    if (omega) s.w = select(s.moving, omega_from_angmom(s.q, s.L, s.ii), s.w);
  }
}
/// The lanes whose velocities are finite and whose speed is at most sqrt(vmax2), for v2 =
/// |v|^2 after the kick and the angular velocities s.w (after the kick, or after the start
/// that follows it: finite where the kick's are). The position is not read: it can only
/// turn non-finite by a drift with a velocity this check has already stopped or stops now
/// (the deck's positions are checked finite).
template <int W>
CULM_INLINE auto check_lanes(const BodyLanes<W>& s, const math::Real<W>& v2, double vmax2) {
  using namespace math;
  using R = Real<W>;
  const R sum = v2 + norm2(s.w);
  const typename BodyLanes<W>::Mask ok = (v2 <= R(vmax2)) & (sum == sum) & (sum <= R(1e300));
  return ok;
}

/// The particles' displacements from their references (ParticleView::moved, where kept), from
/// start_lanes' squares.
template <int W>
CULM_INLINE void store_moved(const ParticleView& p, Index k0, const math::Real<W>& d2) {
  using namespace math;
  if (p.moved.n == 0) return;
  const Real<W> d = sqrt(d2);
  for (int l = 0; l < W; ++l) p.moved(k0 + l) = math::lane(d, l);
}

/// Step 1 for particles k0..k0 + W - 1 with the loads of the last step (p.f, p.t); m: the
/// largest squared displacement so far.
template <int W>
CULM_INLINE void start_batch(const ParticleView& p, Span<Vec3> tip_ref, double dt, Scheme scheme, Index k0,
                             double& m) {
  BodyLanes<W> s = load_body<W>(p, k0);
  const auto d2 = start_lanes<W>(s, tip_ref, p.n, k0, dt, scheme, load_lanes<W>(p.f, k0), load_lanes<W>(p.t, k0));
  store_body<W>(p, k0, s, true);
  store_moved<W>(p, k0, d2);
  for (int l = 0; l < W; ++l) m = math::lane(d2, l) > m ? math::lane(d2, l) : m;
}
/// Step 1 over all particles with the loads of the last step, W at a time (the last n % W
/// one by one). Returns the largest squared displacement since the last neighbour build
/// (start_lanes).
template <int W = math::kLanes>
inline double integrate_first(const ParticleView& p, Span<Vec3> tip_ref, double dt, Scheme scheme,
                              backend::Balance* bal = nullptr) {
  double maxd2 = 0;
  const Index whole = p.n / W;
  backend::parallel_reduce("culm::integrate_first", whole + p.n % W, CULM_LAMBDA(Index e, double& m) {
    if (e < whole) start_batch<W>(p, tip_ref, dt, scheme, e * W, m);
    else start_batch<1>(p, tip_ref, dt, scheme, whole * W + (e - whole), m);
  }, backend::Max<double>(maxd2), W, bal);
  return maxd2;
}

}  // namespace culm::kernels
