#pragma once
/// \file step.hpp
/// The iteration patterns of one time step (DESIGN.md, One time step), each written once
/// over a view and parameterised by its law: integration over particles, contacts over
/// candidate pairs, bonds over bonds, the gather that sums every particle's pair and bond
/// loads in a fixed order (no atomics: results do not depend on the thread count), and
/// geometry contacts over particles, which add their loads last.
#include <cstdint>
#include <cstring>
#include <limits>
#if defined(__AVX512F__) && defined(__AVX512VL__)
#include <immintrin.h>
#endif

#include "backends/backend.hpp"
#include "kernels/capsule.hpp"
#include "kernels/integrator.hpp"
#include "kernels/views.hpp"

#if CULM_HAVE_WIDE_DISPATCH && CULM_HAVE_AVX512_OBJECT
// The kernels compiled for AVX-512 in 8 lanes (kernels/avx512.cpp), each on this file's
// views and options (the same types under another namespace name there): compute_bonds
// with BondV2Law, the capsule pair loop with HertzMindlinLaw and the final pass over a
// block of capsules (finish_block with HertzMindlinLaw).
extern "C" int culm_avx512_bonds_v2(const void* p, const void* b, double dt, const void* opt, void* bal);
extern "C" void culm_avx512_capsule_pairs_hm(const void* p, const void* c, const void* tab, double dt, void* bal);
// the same on the pairs or bonds [m0, m1) rounded to whole batches of 8 (sweep_steps), in
// the calling thread
extern "C" int culm_avx512_bond_range_v2(const void* p, const void* b, double dt, const void* opt, long m0, long m1);
extern "C" void culm_avx512_capsule_pair_range_hm(const void* p, const void* c, const void* tab, double dt, long m0,
                                                  long m1);
// finish_block with HertzMindlinLaw on block blk of a FinishArgs, in the calling thread
extern "C" void culm_avx512_finish_block_hm(const void* args, long blk, double* m);
#endif

namespace culm::kernels {

enum class Scheme { Verlet, Euler };

/// A particle's axis: its body z axis in the world frame (one or W particles).
template <class R> CULM_INLINE math::Vec3T<R> particle_axis(math::QuatT<R> q) { return math::axis_z(q); }

/// Bounding-sphere test of a geometry: can a body whose points lie within `reach` of x touch
/// it? The kernel asks it with the body's reach, the candidate build with reach + skin.
CULM_INLINE bool geometry_within(const GeomDesc& G, Vec3 x, double reach) {
  using namespace math;
  if (G.kind == 0) return !(dot(x - G.point, G.dir) > reach);
  const Vec3 d = x - G.point;
  const double along = clamp(dot(d, G.dir), -G.half_length, G.half_length);
  const double lim = reach + G.radius;
  return !(norm2(d - along * G.dir) > lim * lim);
}

/// The candidate build's test: can a body (axis segment x -+ hl axis, radius r) come within
/// `extra` of geometry G? For a capsule its axis segment, not only its bounding sphere: the
/// bending sample's capsules lie along the rollers' sides, and 9 in 10 of the sphere test's
/// candidates did not touch (37.6 a step, 3.8 touching). Every point of an axis moves at
/// most as far as one of its ends (a convex combination of their displacements), so these
/// candidates hold under the rule of the pairs (the ends within a half skin, the geometries
/// too).
CULM_INLINE bool geometry_candidate(const GeomDesc& G, Vec3 x, Vec3 axis, double hl, double r, double extra) {
  using namespace math;
  if (!geometry_within(G, x, r + hl + extra)) return false;
  if (hl == 0) return true;
  const Segment s = capsule_segment(x, axis, hl);
  if (G.kind == 0) return !(min(dot(s.P - G.point, G.dir), dot(s.P + s.d - G.point, G.dir)) > r + extra);
  const Vec3 Q = G.point - G.half_length * G.dir, dq = (2.0 * G.half_length) * G.dir;
  const SegmentParams sp = closest_segment_params(s.P, s.d, Q, dq);
  const double lim = r + G.radius + extra;
  return !(norm2((Q + sp.t * dq) - (s.P + sp.s * s.d)) > lim * lim);
}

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

/// Lane l of a vector of W lanes.
template <int W>
CULM_INLINE Vec3 lane_of(const math::Vec3T<math::Real<W>>& v, int l) {
  return {math::lane(v.x, l), math::lane(v.y, l), math::lane(v.z, l)};
}
/// Vectors k0..k0 + W - 1 of v in lanes, and back. Four consecutive vectors are 12
/// consecutive doubles: three whole loads (stores) and shuffles between lanes instead of one
/// load (store) per component.
template <int W>
CULM_INLINE math::Vec3T<math::Real<W>> load_lanes(Span<Vec3> v, Index k0) {
#if CULM_HAVE_PACK
  if constexpr (W == 4) {
    const double* p = &v(k0).x;
    const math::Real<4> a = math::load_run<4>(p), b = math::load_run<4>(p + 4), c = math::load_run<4>(p + 8);
    // a = x0 y0 z0 x1, b = y1 z1 x2 y2, c = z2 x3 y3 z3
    using P = math::Real<4>;
    const auto ab_x = __builtin_shufflevector(a.v, b.v, 0, 3, 6, 6), ab_y = __builtin_shufflevector(a.v, b.v, 1, 4, 7, 7),
               ab_z = __builtin_shufflevector(a.v, b.v, 2, 5, 5, 5);
    return {P(__builtin_shufflevector(ab_x, c.v, 0, 1, 2, 5)), P(__builtin_shufflevector(ab_y, c.v, 0, 1, 2, 6)),
            P(__builtin_shufflevector(ab_z, c.v, 0, 1, 4, 7))};
  }
  if constexpr (W == 8) {
    const double* p = &v(k0).x;
    const math::Real<8> a = math::load_run<8>(p), b = math::load_run<8>(p + 8), c = math::load_run<8>(p + 16);
    // a = x0 y0 z0 x1 y1 z1 x2 y2 | b = z2 x3 y3 z3 x4 y4 z4 x5 | c = y5 z5 x6 y6 z6 x7 y7 z7
    using P = math::Real<8>;
    const auto ab_x = __builtin_shufflevector(a.v, b.v, 0, 3, 6, 9, 12, 15, 0, 0);
    const auto ab_y = __builtin_shufflevector(a.v, b.v, 1, 4, 7, 10, 13, 0, 0, 0);
    const auto ab_z = __builtin_shufflevector(a.v, b.v, 2, 5, 8, 11, 14, 0, 0, 0);
    return {P(__builtin_shufflevector(ab_x, c.v, 0, 1, 2, 3, 4, 5, 10, 13)),
            P(__builtin_shufflevector(ab_y, c.v, 0, 1, 2, 3, 4, 8, 11, 14)),
            P(__builtin_shufflevector(ab_z, c.v, 0, 1, 2, 3, 4, 9, 12, 15))};
  }
#endif
  return {math::from_lanes<W>([&](int l) { return v(k0 + l).x; }),
          math::from_lanes<W>([&](int l) { return v(k0 + l).y; }),
          math::from_lanes<W>([&](int l) { return v(k0 + l).z; })};
}
template <int W>
CULM_INLINE void store_lanes(Span<Vec3> v, Index k0, const math::Vec3T<math::Real<W>>& a) {
#if CULM_HAVE_PACK
  if constexpr (W == 4) {
    double* p = &v(k0).x;
    // x0 y0 z0 x1 | y1 z1 x2 y2 | z2 x3 y3 z3
    using P = math::Real<4>;
    const auto xy = __builtin_shufflevector(a.x.v, a.y.v, 0, 4, 1, 5);   // x0 y0 x1 y1
    const auto yz = __builtin_shufflevector(a.y.v, a.z.v, 1, 5, 2, 6);   // y1 z1 y2 z2
    const auto xy3 = __builtin_shufflevector(a.x.v, a.y.v, 3, 7, 3, 7);  // x3 y3 x3 y3
    math::store_run<4>(p, P(__builtin_shufflevector(xy, a.z.v, 0, 1, 4, 2)));
    math::store_run<4>(p + 4, P(__builtin_shufflevector(yz, a.x.v, 0, 1, 6, 2)));
    math::store_run<4>(p + 8, P(__builtin_shufflevector(xy3, a.z.v, 6, 0, 1, 7)));
    return;
  }
  if constexpr (W == 8) {
    double* p = &v(k0).x;
    // x0 y0 z0 x1 y1 z1 x2 y2 | z2 x3 y3 z3 x4 y4 z4 x5 | y5 z5 x6 y6 z6 x7 y7 z7: each row
    // the x and y lanes it holds (two-source permutes), then its z lanes
    using P = math::Real<8>;
    const auto r0 = __builtin_shufflevector(a.x.v, a.y.v, 0, 8, 0, 1, 9, 0, 2, 10);
    const auto r1 = __builtin_shufflevector(a.x.v, a.y.v, 0, 3, 11, 0, 4, 12, 0, 5);
    const auto r2 = __builtin_shufflevector(a.x.v, a.y.v, 13, 0, 6, 14, 0, 7, 15, 0);
    math::store_run<8>(p, P(__builtin_shufflevector(r0, a.z.v, 0, 1, 8, 3, 4, 9, 6, 7)));
    math::store_run<8>(p + 8, P(__builtin_shufflevector(r1, a.z.v, 10, 1, 2, 11, 4, 5, 12, 7)));
    math::store_run<8>(p + 16, P(__builtin_shufflevector(r2, a.z.v, 0, 13, 2, 3, 14, 5, 6, 15)));
    return;
  }
#endif
  for (int l = 0; l < W; ++l) {
    Vec3& o = v(k0 + l);
    o.x = math::lane(a.x, l); o.y = math::lane(a.y, l); o.z = math::lane(a.z, l);
  }
}

#if CULM_HAVE_PACK
/// The 4 x 4 block of doubles whose rows are a, b, c, d, transposed in place (four
/// quaternions, one a row, into their w, x, y, z lanes, and back).
CULM_INLINE void transpose4(math::Real<4>& a, math::Real<4>& b, math::Real<4>& c, math::Real<4>& d) {
  const auto t0 = __builtin_shufflevector(a.v, b.v, 0, 4, 2, 6), t1 = __builtin_shufflevector(a.v, b.v, 1, 5, 3, 7);
  const auto t2 = __builtin_shufflevector(c.v, d.v, 0, 4, 2, 6), t3 = __builtin_shufflevector(c.v, d.v, 1, 5, 3, 7);
  using P = math::Real<4>;
  a = P(__builtin_shufflevector(t0, t2, 0, 1, 4, 5));
  b = P(__builtin_shufflevector(t1, t3, 0, 1, 4, 5));
  c = P(__builtin_shufflevector(t0, t2, 2, 3, 6, 7));
  d = P(__builtin_shufflevector(t1, t3, 2, 3, 6, 7));
}
#endif
/// Quaternions k0..k0 + W - 1 of q in lanes, and back: for 4 and 8 lanes whole rows and
/// transposes instead of one load (store) per component.
template <int W>
CULM_INLINE math::QuatT<math::Real<W>> load_quats(Span<Quat> q, Index k0) {
  static_assert(sizeof(Quat) == 4 * sizeof(double), "a Quat is four consecutive doubles");
#if CULM_HAVE_PACK
  if constexpr (W == 4 || W == 8) {
    const double* p = &q(k0).w;
    math::Real<4> h[W / 4][4];
    for (int g = 0; g < W / 4; ++g) {
      for (int r = 0; r < 4; ++r) h[g][r] = math::load_run<4>(p + 16 * g + 4 * r);
      transpose4(h[g][0], h[g][1], h[g][2], h[g][3]);
    }
    if constexpr (W == 4) return {h[0][0], h[0][1], h[0][2], h[0][3]};
    else {
      const auto join = [&](int r) { return math::Real<8>(__builtin_shufflevector(h[0][r].v, h[1][r].v, 0, 1, 2, 3, 4, 5, 6, 7)); };
      return {join(0), join(1), join(2), join(3)};
    }
  }
#endif
  return {math::from_lanes<W>([&](int l) { return q(k0 + l).w; }), math::from_lanes<W>([&](int l) { return q(k0 + l).x; }),
          math::from_lanes<W>([&](int l) { return q(k0 + l).y; }), math::from_lanes<W>([&](int l) { return q(k0 + l).z; })};
}
template <int W>
CULM_INLINE void store_quats(Span<Quat> q, Index k0, const math::QuatT<math::Real<W>>& s) {
#if CULM_HAVE_PACK
  if constexpr (W == 4 || W == 8) {
    double* p = &q(k0).w;
    for (int g = 0; g < W / 4; ++g) {
      math::Real<4> r[4];
      const auto part = [&](const math::Real<W>& a) {
        if constexpr (W == 4) return a;
        else return g == 0 ? math::Real<4>(__builtin_shufflevector(a.v, a.v, 0, 1, 2, 3))
                           : math::Real<4>(__builtin_shufflevector(a.v, a.v, 4, 5, 6, 7));
      };
      r[0] = part(s.w); r[1] = part(s.x); r[2] = part(s.y); r[3] = part(s.z);
      transpose4(r[0], r[1], r[2], r[3]);
      for (int k = 0; k < 4; ++k) math::store_run<4>(p + 16 * g + 4 * k, r[k]);
    }
    return;
  }
#endif
  for (int l = 0; l < W; ++l) {
    Quat& o = q(k0 + l);
    o.w = math::lane(s.w, l); o.x = math::lane(s.x, l); o.y = math::lane(s.y, l); o.z = math::lane(s.z, l);
  }
}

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

/// Step 1 for particles k0..k0 + W - 1 with the loads of the last step (p.f, p.t); m: the
/// largest squared displacement so far.
template <int W>
CULM_INLINE void start_batch(const ParticleView& p, Span<Vec3> tip_ref, double dt, Scheme scheme, Index k0,
                             double& m) {
  BodyLanes<W> s = load_body<W>(p, k0);
  const auto d2 = start_lanes<W>(s, tip_ref, p.n, k0, dt, scheme, load_lanes<W>(p.f, k0), load_lanes<W>(p.t, k0));
  store_body<W>(p, k0, s, true);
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

#if CULM_HAVE_PACK && defined(__AVX512F__) && defined(__AVX512VL__)
// GCC 12 warns, wrongly, of an undefined operand inside its own header's unpack and insert
// intrinsics once they are inlined (GCC bug 105593).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
/// Eight vectors v(idx[l]) in three packs of 8 (the x, y and z of each lane): each one read
/// as 4 doubles with the 4th masked off (a masked load reads nothing past the array), the
/// rows then transposed by shuffles: 8 loads and 11 shuffles instead of 24 loads and 21
/// inserts. The same values as lane by lane, moved differently. The mask is hidden from
/// the compiler, which would otherwise take each load apart into its own lane by lane
/// sequence again. (tube12x100's bonds -11 %, the bending sample's pairs -8 %.)
template <class I>
CULM_INLINE math::Vec3T<math::Pack<8>> gather_8(Span<Vec3> v, const I* idx) {
  static_assert(sizeof(Vec3) == 3 * sizeof(double), "a Vec3 is three consecutive doubles");
  const double* base = &v.ptr[0].x;
  __mmask8 three = 0x7;
  asm("" : "+k"(three));
  const auto row = [&](int l) { return _mm256_maskz_loadu_pd(three, base + 3 * static_cast<Index>(idx[l])); };
  const auto two = [&](int l) { return _mm512_insertf64x4(_mm512_zextpd256_pd512(row(l)), row(l + 4), 1); };
  const __m512d a = two(0), b = two(1), c = two(2), d = two(3);   // rows l and l + 4
  const __m512d t0 = _mm512_unpacklo_pd(a, b);   // x0 x1 z0 z1 x4 x5 z4 z5
  const __m512d t1 = _mm512_unpackhi_pd(a, b);   // y0 y1 -  -  y4 y5 -  -
  const __m512d t2 = _mm512_unpacklo_pd(c, d);   // x2 x3 z2 z3 x6 x7 z6 z7
  const __m512d t3 = _mm512_unpackhi_pd(c, d);   // y2 y3 -  -  y6 y7 -  -
  const __m512i first = _mm512_set_epi64(13, 12, 5, 4, 9, 8, 1, 0), second = _mm512_set_epi64(15, 14, 7, 6, 11, 10, 3, 2);
  using P = math::Pack<8>;
  return {P(_mm512_permutex2var_pd(t0, first, t2)), P(_mm512_permutex2var_pd(t1, first, t3)),
          P(_mm512_permutex2var_pd(t0, second, t2))};
}
#pragma GCC diagnostic pop
#endif

/// Vector of W lanes from v(idx[l]) (a scalar for W = 1).
template <int W, class I>
CULM_INLINE math::Vec3T<math::Real<W>> gather_lanes(Span<Vec3> v, const I* idx) {
#if CULM_HAVE_PACK && defined(__AVX512F__) && defined(__AVX512VL__)
  if constexpr (W == 8) return gather_8(v, idx);
  else
#endif
  return {math::from_lanes<W>([&](int l) { return v(idx[l]).x; }),
          math::from_lanes<W>([&](int l) { return v(idx[l]).y; }),
          math::from_lanes<W>([&](int l) { return v(idx[l]).z; })};
}
template <int W, class I>
CULM_INLINE math::Real<W> gather_lanes(Span<double> v, const I* idx) {
  return math::from_lanes<W>([&](int l) { return v(idx[l]); });
}

/// Pair m found apart after it touched: zero loads and history, not touching (a pair
/// that was apart at the last step already holds them).
CULM_INLINE void clear_pair(const PairView& c, Index m) {
  c.shear(m) = Vec3{0, 0, 0};
  c.touching(m) = 0;
  c.F(m) = Vec3{0, 0, 0}; c.Ti(m) = Vec3{0, 0, 0}; c.Tj(m) = Vec3{0, 0, 0};
}

/// The loads of W contacts at once: the force on i (j gets -F), the torques on i and on j
/// about their centres, and the tangential history after the step.
template <class R>
struct ContactLoadsT {
  math::Vec3T<R> F, Ti, Tj, shear;
};

/// The Hertz-Mindlin contact of W pairs of bodies (i, j) at once, whoever holds the pairs:
/// the candidate pairs (pair_lanes) and the bonded pairs, whose contact the bond kernel
/// computes beside the bond (bond_batch: EDEM's overlay of the contact on the bond). xi, xj,
/// ri, rj: the bodies' centres and radii; the rest is asked of `fetch` only where it enters:
/// fetch.segments(hli, hlj, ai, aj) (Capsules: the half lengths and axes), and where a lane
/// of `live` touches: fetch.motion(vi, wi, vj, wj), fetch.reduced(Rstar, mstar)
/// (reduced_radius_mass), fetch.params(cp, mu_r) (the lanes' contact sets) and
/// fetch.shear() (the history).
/// The closest points of the two axes (the centres of two spheres; of the axis segments
/// where either has a straight part), the law at the contact point. Returns the lanes of
/// live that touch, a bit each (out is set only where some lane does); each lane computes
/// what its pair alone would, bit for bit (the cases of the geometry are selections).
template <class Law, int W, bool Capsules, class Fetch>
CULM_INLINE int contact_lanes(const math::Vec3T<math::Real<W>>& xi, const math::Vec3T<math::Real<W>>& xj,
                              const math::Real<W>& ri, const math::Real<W>& rj, double dt, int live,
                              const Fetch& fetch, ContactLoadsT<math::Real<W>>& out) {
  using R = math::Real<W>;
  using V = math::Vec3T<R>;
  using namespace math;
  const auto lanes = [&](auto f) { return from_lanes<W>(f); };
  // the closest axis points: the centres of two spheres, otherwise of the axis segments
  V C1 = xi, C2 = xj, di, dj;
  if constexpr (Capsules) {
    R hli, hlj;
    V ai, aj;
    fetch.segments(hli, hlj, ai, aj);
    const auto caps = (hli > R(0.0)) | (hlj > R(0.0));
    if (any(caps)) {
      const V Pi = xi - hli * ai, Pj = xj - hlj * aj;   // capsule_segment
      const V si = (2.0 * hli) * ai, sj = (2.0 * hlj) * aj;
      const SegmentParamsT<R> sp = closest_segment_params(Pi, si, Pj, sj);
      C1 = select(caps, Pi + sp.s * si, C1);
      C2 = select(caps, Pj + sp.t * sj, C2);
      di = select(caps, si, di);
      dj = select(caps, sj, dj);
    }
  }
  const V D = C2 - C1;
  const R rs = ri + rj;
  const R d2 = norm2(D);
  // a pair that is apart is decided on the squared distance, without the root
  const auto near = !(d2 >= rs * rs);
  if (!any(near)) return 0;
  const R dist = sqrt(d2);
  const R overlap = rs - dist;
  const auto t = near & (overlap > R(0));
  const int touch = bits(t) & live;
  if (!touch) return 0;
  V nrm = D / dist;
  // axes that meet (or concentric spheres): contact_of_closest's normal, lane by lane
  const auto meet = !(dist > 1e-14 * rs);
  if (any(meet)) {
    Vec3 nl[W];
    for (int l = 0; l < W; ++l)
      nl[l] = lane(meet, l) ? contact_of_closest(lane_of<W>(C1, l), lane_of<W>(C2, l), lane_of<W>(di, l),
                                                 lane(ri, l), lane_of<W>(dj, l), lane(rj, l)).normal
                            : lane_of<W>(nrm, l);
    nrm = {lanes([&](int l) { return nl[l].x; }), lanes([&](int l) { return nl[l].y; }),
           lanes([&](int l) { return nl[l].z; })};
  }
  const V point = C1 + (ri - 0.5 * overlap) * nrm;
  const V ai = point - xi, aj = point - xj;
  V vi, wi, vj, wj;
  fetch.motion(vi, wi, vj, wj);
  const V vrel = (vi + cross(wi, ai)) - (vj + cross(wj, aj));
  R Rstar, mstar;
  fetch.reduced(Rstar, mstar);
  ContactLawParams<R> cp;
  R mu_r;
  fetch.params(cp, mu_r);
  V sh = fetch.shear();
  R fnh = 0.0;
  const V F = Law::force(cp, Rstar, mstar, overlap, nrm, vrel, dt, sh, fnh);
  V Ti = cross(ai, F), Tj = cross(aj, -F);
  const auto roll = mu_r > R(0);
  if (any(roll)) {
    Ti = select(roll, Ti + Law::rolling_torque(mu_r, fnh, norm2(ai), wi), Ti);
    Tj = select(roll, Tj + Law::rolling_torque(mu_r, fnh, norm2(aj), wj), Tj);
  }
  out = {F, Ti, Tj, sh};
  return touch;
}

/// The contact parameters of W pairs of particles I[l], J[l] (contact_lanes' fetch.params):
/// one set for all lanes (one material pair in one world, the usual case) broadcast, and
/// one set for every pair (TableView::uniform, a table of one set included) not looked up.
template <int W>
CULM_INLINE void contact_params_of(const ParticleView& p, const TableView& tab, const int* I, const int* J,
                                   ContactLawParams<math::Real<W>>& cp, math::Real<W>& mu_r) {
  const auto lanes = [&](auto f) { return math::from_lanes<W>(f); };
  const ContactParams* pl[W];
  bool one_set = true;
  if (tab.uniform) pl[0] = tab.uniform;
  else
    for (int l = 0; l < W; ++l) {
      pl[l] = &tab.at(p.world(I[l]), p.type(I[l]), p.type(J[l]));
      one_set = one_set && pl[l] == pl[0];
    }
  if (one_set) {
    const ContactParams& q0 = *pl[0];
    cp = {q0.Estar, q0.Gstar, q0.beta, q0.mu_s, q0.kt_kn};
    mu_r = q0.mu_r;
  } else {
    cp = {lanes([&](int l) { return pl[l]->Estar; }), lanes([&](int l) { return pl[l]->Gstar; }),
          lanes([&](int l) { return pl[l]->beta; }), lanes([&](int l) { return pl[l]->mu_s; }),
          lanes([&](int l) { return pl[l]->kt_kn; })};
    mu_r = lanes([&](int l) { return pl[l]->mu_r; });
  }
}

/// W candidate pairs at once (W = 1: one pair, R = double), the pairs k[0..W) (any
/// pairs; the lanes of live, a bit each, are stored, the others are computed only; run:
/// the W pairs k[0].. are consecutive and all live, and a batch with a touching pair stores
/// every lane's loads and history whole, zero where apart, as a pair found apart is
/// cleared): contact_lanes with the particles' state gathered, the loads and history
/// stored. Each lane computes what its pair alone would, bit for bit, whichever pairs share
/// its batch (tests/test_hertz.cpp compares widths). A batch with no touching pair does not
/// load the velocities. Capsules: c.capsules (a separate copy for beds of spheres, which
/// keep no segment values in registers).
template <class Law, int W, bool Capsules>
CULM_INLINE void pair_lanes(const ParticleView& p, const PairView& c, const TableView& tab, double dt, const Index* k,
                            int live, bool run = false) {
  using R = math::Real<W>;
  using V = math::Vec3T<R>;
  using namespace math;
  int I[W], J[W];
  for (int l = 0; l < W; ++l) {
    I[l] = c.i(k[l]);
    J[l] = c.j(k[l]);
  }
  const V xi = gather_lanes<W>(p.x, I), xj = gather_lanes<W>(p.x, J);
  const R ri = gather_lanes<W>(p.radius, I), rj = gather_lanes<W>(p.radius, J);
  struct Fetch {
    const ParticleView& p;
    const PairView& c;
    const TableView& tab;
    const int *I, *J;
    const Index* k;
    CULM_INLINE void segments(R& hli, R& hlj, V& ai, V& aj) const {
      hli = gather_lanes<W>(p.hl, I);
      hlj = gather_lanes<W>(p.hl, J);
      if (any((hli > R(0.0)) | (hlj > R(0.0)))) {
        ai = gather_lanes<W>(p.axis, I);
        aj = gather_lanes<W>(p.axis, J);
      }
    }
    CULM_INLINE void motion(V& vi, V& wi, V& vj, V& wj) const {
      wi = gather_lanes<W>(p.w, I);
      wj = gather_lanes<W>(p.w, J);
      vi = gather_lanes<W>(p.v, I);
      vj = gather_lanes<W>(p.v, J);
    }
    const R &ri, &rj;
    CULM_INLINE void reduced(R& Rstar, R& mstar) const {
      reduced_radius_mass(ri, rj, gather_lanes<W>(p.mass, I), gather_lanes<W>(p.mass, J), Rstar, mstar);
    }
    CULM_INLINE void params(ContactLawParams<R>& cp, R& mu_r) const { contact_params_of<W>(p, tab, I, J, cp, mu_r); }
    CULM_INLINE V shear() const { return gather_lanes<W>(c.shear, k); }
  };
  ContactLoadsT<R> o;
  const int touch = contact_lanes<Law, W, Capsules>(xi, xj, ri, rj, dt, live, Fetch{p, c, tab, I, J, k, ri, rj}, o);
  if (touch) {
    if (run) {
      // whole vectors: the lanes apart get zero loads and history (clear_pair's values)
      const auto on = from_lanes<W>([&](int l) { return (touch >> l & 1) ? 1.0 : 0.0; }) != R(0.0);
      const V zero{};
      store_lanes<W>(c.shear, k[0], select(on, o.shear, zero));
      store_lanes<W>(c.F, k[0], select(on, o.F, zero));
      store_lanes<W>(c.Ti, k[0], select(on, o.Ti, zero));
      store_lanes<W>(c.Tj, k[0], select(on, o.Tj, zero));
      for (int l = 0; l < W; ++l) c.touching(k[0] + l) = static_cast<unsigned char>(touch >> l & 1);
      return;
    }
    for (int l = 0; l < W; ++l) {
      if (!(touch >> l & 1)) continue;
      const Index m = k[l];
      c.touching(m) = 1;
      c.shear(m) = lane_of<W>(o.shear, l);
      Vec3& Fm = c.F(m);   // component by component (see compute_pair_contacts)
      Fm.x = lane(o.F.x, l); Fm.y = lane(o.F.y, l); Fm.z = lane(o.F.z, l);
      c.Ti(m) = lane_of<W>(o.Ti, l);
      c.Tj(m) = lane_of<W>(o.Tj, l);
    }
  }
  for (int l = 0; l < W; ++l) {
    const Index m = k[l];
    // a pair that was apart at the last step already holds zero loads and history
    if ((touch >> l & 1) || !(live >> l & 1) || !c.touching(m)) continue;
    clear_pair(c, m);
  }
}

/// The W candidate pairs batch * W.. (pair_lanes); past the end, the last pair again
/// (computed, not stored).
template <class Law, int W, bool Capsules>
CULM_INLINE void pair_batch(const ParticleView& p, const PairView& c, const TableView& tab, double dt, Index batch) {
  Index k[W];
  int live = 0;
  for (int l = 0; l < W; ++l) {
    k[l] = math::min(batch * W + l, c.n - 1);
    if (batch * W + l < c.n) live |= 1 << l;
  }
  pair_lanes<Law, W, Capsules>(p, c, tab, dt, k, live, live == (1 << W) - 1);
}

template <class Law, int W, bool Capsules>
void pair_loop(const ParticleView& p, const PairView& c, const TableView& tab, double dt, backend::Balance* bal) {
#if CULM_HAVE_WIDE_DISPATCH
  // the build's width taken in AVX2's registers where the CPU has them (pack.hpp)
  if (math::takes_dispatched_copy<W>()) {
#if CULM_HAVE_AVX512_OBJECT
    if constexpr (Capsules && std::is_same_v<Law, HertzMindlinLaw>)
      if (math::takes_avx512()) {
        culm_avx512_capsule_pairs_hm(&p, &c, &tab, dt, bal);
        return;
      }
#endif
    backend::parallel_for("culm::pair_contacts", (c.n + 3) / 4, [=](Index batch) CULM_TARGET_AVX2 {
      pair_batch<Law, 4, Capsules>(p, c, tab, dt, batch);
    }, 4, bal);
    return;
  }
#endif
  backend::parallel_for("culm::pair_contacts", (c.n + W - 1) / W, CULM_LAMBDA(Index batch) {
    pair_batch<Law, W, Capsules>(p, c, tab, dt, batch);
  }, W, bal);
}

/// Step 3: contacts over the candidate pairs with the law's force, W pairs at a time
/// (pair_batch). bal: the loop's split among threads (touching pairs cost several times an
/// apart one).
template <class Law, int W = math::kLanes>
void compute_pair_contacts(const ParticleView& p, const PairView& c, const TableView& tab, double dt,
                           backend::Balance* bal = nullptr) {
  if (c.capsules) pair_loop<Law, W, true>(p, c, tab, dt, bal);
  else pair_loop<Law, W, false>(p, c, tab, dt, bal);
}

struct BondOptions {
  bool moment_feedback = true;
  double damping = 0;
  /// The bonded pairs' Hertz-Mindlin contacts (EDEM's overlay, `bonded_contacts`), computed
  /// with the bonds: an intact bond's pair is kept out of the contact search, its contact's
  /// loads are added to the bond's and its history lives with the bond (BondView).
  bool contacts = false;
  bool capsules = true;     ///< some particle has a straight part (PairView::capsules)
  bool contacts_only = false;   ///< the contacts alone, the bonds' state untouched and their loads left out (t = 0)
  TableView tab;            ///< the contacts' parameters
};

/// One batch of W bonds of compute_bonds (below).
template <class Law, int W, class ContactLaw = HertzMindlinLaw>
CULM_INLINE void bond_batch(const ParticleView& p, const BondView& b, double dt, BondOptions opt, Index batch,
                            int& broke) {
  using R = math::Real<W>;
  using V = math::Vec3T<R>;
  using namespace math;
  // the batch's bonds; past the end, its last bond again (computed, not stored)
  Index k[W];
  int I[W], J[W], live = 0;
  for (int l = 0; l < W; ++l) {
    k[l] = min(batch * W + l, b.n - 1);
    I[l] = b.i(k[l]);
    J[l] = b.j(k[l]);
    if (batch * W + l < b.n && b.status(k[l]) == kBondIntact) live |= 1 << l;
  }
  if (live == 0) {
    // a broken bond's contact history went to its pair at the build after the break
    if (opt.contacts) {
      const Index k0 = batch * W;
      store_lanes<W>(b.contact_shear, k0, math::Vec3T<R>{});
      for (int l = 0; l < W; ++l) b.contact_touching(k0 + l) = 0;
    }
    return;
  }
  // each field's lanes in registers (from_lanes); one set for all lanes (the usual case:
  // a bond's set comes from its type pair) is broadcast
  const auto lanes = [&](auto f) { return from_lanes<W>(f); };
  int P[W] = {};
  bool one_set = true;
  if (b.several_sets)
    for (int l = 0; l < W; ++l) {
      P[l] = b.param(k[l]);
      one_set = one_set && P[l] == P[0];
    }
  const auto set = [&](int l) -> const BondParams& { return b.sets(P[l]); };
  const BondParams& s0 = set(0);
  BondParamsT<R> bp;
  if (one_set) {
    bp.kn = s0.kn; bp.kt = s0.kt; bp.kb = s0.kb; bp.ktw = s0.ktw; bp.RB = s0.RB;
    bp.sigma_lim = s0.sigma_lim; bp.tau_lim = s0.tau_lim;
    bp.sqrt_kn = s0.sqrt_kn; bp.sqrt_kt = s0.sqrt_kt; bp.sqrt_kb = s0.sqrt_kb; bp.sqrt_ktw = s0.sqrt_ktw;
  } else {
    bp.kn = lanes([&](int l) { return set(l).kn; });
    bp.kt = lanes([&](int l) { return set(l).kt; });
    bp.kb = lanes([&](int l) { return set(l).kb; });
    bp.ktw = lanes([&](int l) { return set(l).ktw; });
    bp.RB = lanes([&](int l) { return set(l).RB; });
    bp.sigma_lim = lanes([&](int l) { return set(l).sigma_lim; });
    bp.tau_lim = lanes([&](int l) { return set(l).tau_lim; });
    if (opt.damping > 0) {
      bp.sqrt_kn = lanes([&](int l) { return set(l).sqrt_kn; });
      bp.sqrt_kt = lanes([&](int l) { return set(l).sqrt_kt; });
      bp.sqrt_kb = lanes([&](int l) { return set(l).sqrt_kb; });
      bp.sqrt_ktw = lanes([&](int l) { return set(l).sqrt_ktw; });
    }
  }
  // the batch's state and loads: W consecutive slots of one block (BondView), read and
  // written whole
  const Index k0 = batch * W, blk = k0 / kBondBlock, slot = k0 % kBondBlock;
  BondStateBlock& sb = b.state(blk);
  const auto run3 = [&](const Vec3Block& a) {
    return V{load_run<W>(a.x + slot), load_run<W>(a.y + slot), load_run<W>(a.z + slot)};
  };
  const auto put3 = [&](Vec3Block& a, const V& v) {
    store_run<W>(a.x + slot, v.x); store_run<W>(a.y + slot, v.y); store_run<W>(a.z + slot, v.z);
  };
  const BondStateT<R> before{load_run<W>(sb.fn + slot), load_run<W>(sb.mn + slot), run3(sb.ft), run3(sb.mt)};
  BondStateT<R> s = before;
  // a per-bond array's lanes: one vector load where the batch is whole (its bonds are
  // consecutive), else lane by lane (the last batch repeats its last bond)
  const bool whole = k0 + W <= b.n;
  const auto per_bond = [&](Span<double> a) { return whole ? load_run<W>(&a(k0)) : lanes([&](int l) { return a(k[l]); }); };
  const R si_anchor = b.anchored ? per_bond(b.anchor_i) : R(0.0);
  const R sj_anchor = b.anchored ? per_bond(b.anchor_j) : R(0.0);
  R sm = 0.0, sI = 0.0;
  if (opt.damping > 0) {
    sm = per_bond(b.sqrt_mstar);
    sI = per_bond(b.sqrt_istar);
  }
  const V xi = gather_lanes<W>(p.x, I), xj = gather_lanes<W>(p.x, J);
  // anchors at the centres (spheres; bond_geometry's x + 0 axis is x): no axis to read
  const bool centred = !any((si_anchor != R(0)) | (sj_anchor != R(0)));
  if (!opt.contacts) {
    // bonds alone, as before the contacts joined the kernel: the update below written
    // again rather than shared with the contact path, whose one form for both slowed the
    // tubes (no contacts) to 1.07 of their time (docs/performance.md, run 50's round)
    const BondGeomT<R> g =
        centred ? bond_geometry(xi, V{}, R(0), gather_lanes<W>(p.radius, I), xj, V{}, R(0), gather_lanes<W>(p.radius, J))
                : bond_geometry(xi, gather_lanes<W>(p.axis, I), si_anchor, gather_lanes<W>(p.radius, I), xj,
                                gather_lanes<W>(p.axis, J), sj_anchor, gather_lanes<W>(p.radius, J));
    BondLoadsT<R> out;
    const auto st = Law::update(bp, s, g, xi, gather_lanes<W>(p.v, I), gather_lanes<W>(p.w, I), xj,
                                gather_lanes<W>(p.v, J), gather_lanes<W>(p.w, J), dt, opt.moment_feedback,
                                opt.damping, sm, sI, out);
    // lanes that update: intact before and after this step; the others keep their state,
    // and their loads are zero (a bond broken now, or before)
    const auto failed = st.tension | st.shear;
    const auto ok = (lanes([&](int l) { return (live >> l & 1) ? 1.0 : 0.0; }) != R(0.0)) & !failed;
    store_run<W>(sb.fn + slot, select(ok, s.fn, before.fn));
    store_run<W>(sb.mn + slot, select(ok, s.mn, before.mn));
    put3(sb.ft, select(ok, s.ft, before.ft));
    put3(sb.mt, select(ok, s.mt, before.mt));
    store_lanes<W>(b.F, k0, select(ok, out.force_i, V{}));
    store_lanes<W>(b.Ti, k0, select(ok, out.torque_i, V{}));
    store_lanes<W>(b.Tj, k0, select(ok, out.torque_j, V{}));
    if (any(failed)) {
      for (int l = 0; l < W; ++l) {
        if (!(live >> l & 1) || !lane(failed, l)) continue;
        b.status(k[l]) = lane(st.tension, l) ? kBondBrokenTension : kBondBrokenShear;
        broke = 1;
      }
    }
    return;
  }
  // with the contacts: the radii, velocities and axes read once for the bond and its contact
  const R ri = gather_lanes<W>(p.radius, I), rj = gather_lanes<W>(p.radius, J);
  const V vi = gather_lanes<W>(p.v, I), wi = gather_lanes<W>(p.w, I);
  const V vj = gather_lanes<W>(p.v, J), wj = gather_lanes<W>(p.w, J);
  const bool axes = !centred || opt.capsules;
  V axi, axj;
  if (axes) {
    axi = gather_lanes<W>(p.axis, I);
    axj = gather_lanes<W>(p.axis, J);
  }
  const auto live_lanes = lanes([&](int l) { return (live >> l & 1) ? 1.0 : 0.0; }) != R(0.0);
  V Fb{}, Tbi{}, Tbj{};
  using Mask = std::remove_cv_t<decltype(live_lanes)>;
  Mask failed = live_lanes & !live_lanes, tension = failed;
  if (!opt.contacts_only) {
    const BondGeomT<R> g = centred ? bond_geometry(xi, V{}, R(0), ri, xj, V{}, R(0), rj)
                                   : bond_geometry(xi, axi, si_anchor, ri, xj, axj, sj_anchor, rj);
    BondLoadsT<R> out;
    const auto st =
        Law::update(bp, s, g, xi, vi, wi, xj, vj, wj, dt, opt.moment_feedback, opt.damping, sm, sI, out);
    // lanes that update: intact before and after this step; the others keep their state,
    // and their loads are zero (a bond broken now, or before)
    failed = st.tension | st.shear;
    tension = st.tension;
    const auto ok = live_lanes & !failed;
    store_run<W>(sb.fn + slot, select(ok, s.fn, before.fn));
    store_run<W>(sb.mn + slot, select(ok, s.mn, before.mn));
    put3(sb.ft, select(ok, s.ft, before.ft));
    put3(sb.mt, select(ok, s.mt, before.mt));
    Fb = select(ok, out.force_i, V{});
    Tbi = select(ok, out.torque_i, V{});
    Tbj = select(ok, out.torque_j, V{});
  }
  {
    // the bonded pair's contact, on the state read for the bond (a bond that breaks now
    // included: its pair joins the contact search at the next step, with this history);
    // the contact's constants per bond (BondView::contact_const), a whole batch at a time
    struct Fetch {
      const ParticleView& p;
      const BondView& b;
      const TableView& tab;
      const int *I, *J;
      const Index* k;
      const V &axi, &axj, &vi, &wi, &vj, &wj;
      Index k0;
      bool whole;
      CULM_INLINE R per_bond(int f) const {
        return whole ? load_run<W>(&b.contact_const(contact_const_at(k0, f)))
                     : from_lanes<W>([&](int l) { return b.contact_const(contact_const_at(k[l], f)); });
      }
      CULM_INLINE void segments(R& hli, R& hlj, V& ai, V& aj) const {
        hli = per_bond(0); hlj = per_bond(1); ai = axi; aj = axj;
      }
      CULM_INLINE void motion(V& vi_, V& wi_, V& vj_, V& wj_) const { vi_ = vi; wi_ = wi; vj_ = vj; wj_ = wj; }
      CULM_INLINE void reduced(R& Rstar, R& mstar) const { Rstar = per_bond(2); mstar = per_bond(3); }
      CULM_INLINE void params(ContactLawParams<R>& cp, R& mu_r) const { contact_params_of<W>(p, tab, I, J, cp, mu_r); }
      CULM_INLINE V shear() const { return load_lanes<W>(b.contact_shear, k0); }
    };
    const Fetch fetch{p, b, opt.tab, I, J, k, axi, axj, vi, wi, vj, wj, k0, whole};
    ContactLoadsT<R> c;
    const int touch = opt.capsules ? contact_lanes<ContactLaw, W, true>(xi, xj, ri, rj, dt, live, fetch, c)
                                   : contact_lanes<ContactLaw, W, false>(xi, xj, ri, rj, dt, live, fetch, c);
    if (touch) {
      const auto on = lanes([&](int l) { return (touch >> l & 1) ? 1.0 : 0.0; }) != R(0.0);
      Fb += select(on, c.F, V{});
      Tbi += select(on, c.Ti, V{});
      Tbj += select(on, c.Tj, V{});
      store_lanes<W>(b.contact_shear, k0, select(on, c.shear, V{}));
    } else {
      store_lanes<W>(b.contact_shear, k0, V{});
    }
    for (int l = 0; l < W; ++l) b.contact_touching(k0 + l) = static_cast<unsigned char>(touch >> l & 1);
  }
  store_lanes<W>(b.F, k0, Fb);
  store_lanes<W>(b.Ti, k0, Tbi);
  store_lanes<W>(b.Tj, k0, Tbj);
  if (any(failed)) {
    for (int l = 0; l < W; ++l) {
      if (!(live >> l & 1) || !lane(failed, l)) continue;
      b.status(k[l]) = lane(tension, l) ? kBondBrokenTension : kBondBrokenShear;
      broke = 1;
    }
  }
}

/// Step 5: the incremental bond update and failure check over intact bonds, W bonds at a
/// time (math::kLanes: in the lanes of a pack on a CPU, one per thread on a GPU), and with
/// opt.contacts the bonded pairs' Hertz-Mindlin contacts (contact_lanes), whose loads join
/// the bonds': each lane computes what one bond alone would, bit for bit
/// (tests/test_bonds.cpp compares widths).
/// Returns whether a bond broke in this step.
template <class Law, int W = math::kLanes>
bool compute_bonds(const ParticleView& p, const BondView& b, double dt, BondOptions opt,
                   backend::Balance* bal = nullptr) {
  int broke = 0;
#if CULM_HAVE_WIDE_DISPATCH
  if (math::takes_dispatched_copy<W>()) {
#if CULM_HAVE_AVX512_OBJECT
    if constexpr (std::is_same_v<Law, BondV2Law>)
      if (math::takes_avx512()) return culm_avx512_bonds_v2(&p, &b, dt, &opt, bal) != 0;
#endif
    if (math::takes_wide_registers())
      backend::parallel_reduce("culm::bonds", (b.n + 3) / 4, [=](Index batch, int& any) CULM_TARGET_AVX2_WIDE {
        bond_batch<Law, 4>(p, b, dt, opt, batch, any);
      }, backend::Max<int>(broke), 4, bal);
    else
      backend::parallel_reduce("culm::bonds", (b.n + 3) / 4, [=](Index batch, int& any) CULM_TARGET_AVX2 {
        bond_batch<Law, 4>(p, b, dt, opt, batch, any);
      }, backend::Max<int>(broke), 4, bal);
    return broke > 0;
  }
#endif
  const Index nbatch = (b.n + W - 1) / W;
  backend::parallel_reduce("culm::bonds", nbatch, CULM_LAMBDA(Index batch, int& any) {
    bond_batch<Law, W>(p, b, dt, opt, batch, any);
  }, backend::Max<int>(broke), W, bal);
  return broke > 0;
}

/// The arrays a load entry of each kind reads (LoadKind: force and torque, a Vec3 an element
/// for pairs and bonds alike) and the sign of its force, by kind. Each kind's addresses are
/// moved back by its bits' value (kind * kLoadEntryScale), so that the entry scaled whole,
/// its kind bits included, is the offset from them: no mask per entry.
struct LoadArrays {
  std::uintptr_t F[4];
  std::uintptr_t T[4];
  double sign[4];
  bool pairs_only;   ///< no bonds: every entry a pair's, one force array (F[0], not moved back)
};
CULM_INLINE LoadArrays load_arrays(const PairView& c, const BondView& b) {
  const auto at = [](const auto* p, int kind) {
    return reinterpret_cast<std::uintptr_t>(p) - static_cast<std::uintptr_t>(kind * kLoadEntryScale);
  };
  return {{at(c.F.ptr, 0), at(c.F.ptr, 1), at(b.F.ptr, 2), at(b.F.ptr, 3)},
          {at(c.Ti.ptr, 0), at(c.Tj.ptr, 1), at(b.Ti.ptr, 2), at(b.Tj.ptr, 3)},
          {1.0, -1.0, 1.0, -1.0},
          b.n == 0};
}
/// A load entry's force and torque (their x, y and z) and the force's sign.
template <bool PairsOnly>
CULM_INLINE void entry_rows(const LoadArrays& la, LoadEntry entry, const double*& f, const double*& t, double& sg) {
  const int kind = static_cast<int>(entry & 3u);
  const std::uintptr_t off = static_cast<std::uintptr_t>(entry) * kLoadEntryScale;
  f = reinterpret_cast<const double*>(PairsOnly ? la.F[0] + static_cast<std::uintptr_t>(entry & ~3u) * kLoadEntryScale
                                                : la.F[kind] + off);
  t = reinterpret_cast<const double*>(la.T[kind] + off);
  sg = la.sign[kind];
}
/// The gathered loads of WS particles, component by component (what finish_batch puts in
/// lanes).
template <int WS>
struct LoadSums {
  double fx[WS], fy[WS], fz[WS], tx[WS], ty[WS], tz[WS];
};
/// Step 5b: the gathered loads of the W particles k0..: each one's gravity and external
/// force, then its pairs (as first, then as second) and its bonds, always in the same order
/// (IncidenceView). One loop over one list: each entry's kind picks its arrays and sign by
/// index, without a branch (a multiplication by -1 is exact: F + (-1) f is F - f bit for
/// bit). Only the particles' own loads are read, no other particle's state: the pass that
/// gathers can also begin the next step (finish_step with a fused start). The W particles'
/// loops are interleaved: each sum is a chain of dependent additions, and W chains side by
/// side do not wait on one another as one particle after another would; each particle's
/// own order is kept, so the sums are bitwise those of one particle at a time (W = 1). The
/// sums are locals, in registers: kept in the output arrays, each entry's addition waited on the
/// store of the one before (the bending sample 0.96 of the time with the 8-lane final pass;
/// at 4 lanes no change beyond the noise). The sums go to lanes h..h + W - 1 of S.
/// PairsOnly (LoadArrays::pairs_only): every entry a pair's, so its force array is known.
template <int W, bool PairsOnly = false, int WS>
CULM_INLINE void gather_particles(const ParticleView& p, const LoadArrays& la, const IncidenceView& inc, Vec3 gravity,
                                  Index k0, LoadSums<WS>& S, int h) {
  // the sums in locals (registers once the lane loops are unrolled), not in S: a sum
  // kept in memory waits on its own store at every entry
  double fx[W], fy[W], fz[W], tx[W], ty[W], tz[W];
  const LoadEntry* e0[W];
  Index n[W], most = 0;
CULM_UNROLL_LANES
  for (int l = 0; l < W; ++l) {
    const Index k = k0 + l;
    const Vec3 f0 = p.mass(k) * gravity + p.fext(k);
    fx[l] = f0.x; fy[l] = f0.y; fz[l] = f0.z;
    tx[l] = 0; ty[l] = 0; tz[l] = 0;
    e0[l] = inc.load.ptr + inc.off(k);
    n[l] = inc.off(k + 1) - inc.off(k);
    most = n[l] > most ? n[l] : most;
  }
  // Compiled for AVX-512: each sum a vector (x, y, z, 0) and each entry's force and torque
  // one masked load of 3 doubles (the fourth not read), one product and two additions
  // instead of six loads, three products and six additions; each component's additions the
  // same, in the same order (bitwise).
#if CULM_HAVE_PACK && defined(__AVX512F__) && defined(__AVX512VL__)
#define CULM_GATHER_VECTORS 1
  __mmask8 three = 0x7;
  asm("" : "+k"(three));   // a mask the compiler does not take apart into lanes (gather_8)
  __m256d Fv[W], Tv[W];
CULM_UNROLL_LANES
  for (int l = 0; l < W; ++l) {
    Fv[l] = _mm256_set_pd(0.0, fz[l], fy[l], fx[l]);
    Tv[l] = _mm256_setzero_pd();
  }
#else
#define CULM_GATHER_VECTORS 0
#endif
  for (Index q = 0; q < most; ++q)
CULM_UNROLL_LANES
    for (int l = 0; l < W; ++l) {
      if (q >= n[l]) continue;
      const double *f, *t;
      double sg;
      entry_rows<PairsOnly>(la, e0[l][q], f, t, sg);
#if CULM_GATHER_VECTORS
      Fv[l] = _mm256_add_pd(Fv[l], _mm256_mul_pd(_mm256_set1_pd(sg), _mm256_maskz_loadu_pd(three, f)));
      Tv[l] = _mm256_add_pd(Tv[l], _mm256_maskz_loadu_pd(three, t));
#else
      fx[l] += sg * f[0]; fy[l] += sg * f[1]; fz[l] += sg * f[2];
      tx[l] += t[0]; ty[l] += t[1]; tz[l] += t[2];
#endif
    }
CULM_UNROLL_LANES
  for (int l = 0; l < W; ++l) {
#if CULM_GATHER_VECTORS
    alignas(32) double a[4], b[4];
    _mm256_store_pd(a, Fv[l]);
    _mm256_store_pd(b, Tv[l]);
    fx[l] = a[0]; fy[l] = a[1]; fz[l] = a[2];
    tx[l] = b[0]; ty[l] = b[1]; tz[l] = b[2];
#endif
    S.fx[h + l] = fx[l]; S.fy[h + l] = fy[l]; S.fz[h + l] = fz[l];
    S.tx[h + l] = tx[l]; S.ty[h + l] = ty[l]; S.tz[h + l] = tz[l];
  }
#undef CULM_GATHER_VECTORS
}

/// Step 6: particle i against its candidate geometries (planes and rollers): the load on
/// i in F, T, the load on each geometry subtracted from the block's sensor row.
template <class Law>
CULM_INLINE void geometry_particle(const ParticleView& p, const GeomView& gv, const TableView& tab, double dt,
                                   Index i, Index blk, Vec3& F, Vec3& T) {
  using namespace math;
  F = Vec3{0, 0, 0};
  T = Vec3{0, 0, 0};
  const double r = p.radius(i);
  const double reach = r + p.hl(i);
  // a sphere's axis enters only scaled by hl = 0 (start_lanes does not keep it up to
  // date): not read, its cache line is not loaded for nothing
  const Vec3 axis = p.hl(i) != 0 ? p.axis(i) : Vec3{0, 0, 0};
  for (Index e = gv.off(i); e < gv.off(i + 1); ++e) {
    const int g = gv.geom(e);
    const GeomDesc& G = gv.g(g);
    // a candidate is within the skin, not necessarily touching
    if (!geometry_within(G, p.x(i), reach)) {
      gv.shear(2 * e) = Vec3{0, 0, 0};
      if (G.kind == 0) gv.shear(2 * e + 1) = Vec3{0, 0, 0};
      continue;
    }
    const ContactParams& cp = tab.at(p.world(i), p.type(i), G.type);
    Vec3 Fg{0, 0, 0};
    Vec3 pts[2];
    double ov[2] = {0, 0};
    Vec3 nrm[2];
    int count = 0;
    if (G.kind == 0) {
      const PlaneContacts pc = plane_contacts(p.x(i), axis, p.hl(i), r, G.point, G.dir);
      count = pc.count;
      for (int m = 0; m < count; ++m) { pts[m] = pc.point[m]; ov[m] = pc.overlap[m]; nrm[m] = -G.dir; }
    } else {
      const Segment s = capsule_segment(p.x(i), axis, p.hl(i));
      const Vec3 Q = G.point - G.half_length * G.dir, dq = (2.0 * G.half_length) * G.dir;
      // segment_contact, with a pair that is apart decided on the squared distance
      const SegmentParams sp = closest_segment_params(s.P, s.d, Q, dq);
      const Vec3 C1 = s.P + sp.s * s.d, C2 = Q + sp.t * dq;
      const double rs = r + G.radius;
      if (norm2(C2 - C1) < rs * rs) {
        const ContactGeom cg = contact_of_closest(C1, C2, s.d, r, dq, G.radius);
        if (cg.touching) { count = 1; pts[0] = cg.point; ov[0] = cg.overlap; nrm[0] = cg.normal; }
      }
    }
    const int nslots = G.kind == 0 ? 2 : 1;
    for (int m = 0; m < nslots; ++m) {
      const Index slot = 2 * e + m;
      if (m >= count) { gv.shear(slot) = Vec3{0, 0, 0}; continue; }
      const Vec3 arm = pts[m] - p.x(i);
      const Vec3 vrel = (p.v(i) + cross(p.w(i), arm)) - G.velocity;
      double fnh = 0;
      Vec3 sh = gv.shear(slot);
      // Geometry is flat and immovable for the contact law: R* = r, m* = m (SPEC 5.2).
      const Vec3 f = Law::force(cp, r, p.mass(i), ov[m], nrm[m], vrel, dt, sh, fnh);
      gv.shear(slot) = sh;
      Fg += f;
      // rolling friction only where there is any (its norm and division are not free)
      T += cp.mu_r > 0 ? cross(arm, f) + Law::rolling_torque(cp.mu_r, fnh, norm2(arm), p.w(i)) : cross(arm, f);
    }
    gv.force(blk * gv.n + g) -= Fg;
    F += Fg;
  }
}

/// What finish_step does after the gather.
enum class Finish {
  Store,      ///< store the loads (p.f, p.t) only: the loads at t = 0
  Kick,       ///< store the loads, second half kick
  KickStart,  ///< second half kick, then the next step's first half kick and drift
              ///< (start_lanes) with the same loads in registers: one pass over the
              ///< particles instead of two; p.f, p.t are not written
};

/// finish_step's work for W consecutive particles k0.. of block blk: each one's gather
/// (pairs, bonds) and geometry contacts, in its own order, then the kicks and starts in
/// lanes. worst: 1 + the largest index whose state is not finite or too fast; m: the
/// largest squared displacement of the fused start.
template <class Law, int W>
CULM_INLINE void finish_batch(const ParticleView& p, const LoadArrays& la, const IncidenceView& inc,
                              const GeomView& gv, const TableView& tab, Vec3 gravity,
                              double dt, Scheme scheme, double vmax2, Finish mode, Span<Vec3> tip_ref, Index k0,
                              Index blk, Index& worst, math::Real<W>& m) {
  using namespace math;
  // the sums component by component (registers once the lane loops are unrolled), put in
  // lanes without a pass through vectors in memory
  // (more than 4 lanes gather as groups of 4; compiled for AVX-512, whose gather keeps a
  // particle's two sums in two vectors, all 8 at once: the bending sample 0.99 of the time)
  LoadSums<W> S;
#if CULM_HAVE_PACK && defined(__AVX512F__) && defined(__AVX512VL__)
  constexpr int G = W;
#else
  constexpr int G = W > 4 ? 4 : W;
#endif
  static_assert(W % G == 0, "whole groups");
  for (int h = 0; h < W; h += G)
    if (la.pairs_only) gather_particles<G, true>(p, la, inc, gravity, k0 + h, S, h);
    else gather_particles<G>(p, la, inc, gravity, k0 + h, S, h);
  for (int l = 0; l < W; ++l) {
    const Index k = k0 + l;
    if (gv.off(k + 1) > gv.off(k)) {
      Vec3 Fg, Tg;
      geometry_particle<Law>(p, gv, tab, dt, k, blk, Fg, Tg);
      S.fx[l] += Fg.x; S.fy[l] += Fg.y; S.fz[l] += Fg.z;
      S.tx[l] += Tg.x; S.ty[l] += Tg.y; S.tz[l] += Tg.z;
    }
    if (mode != Finish::KickStart) {
      p.f(k) = Vec3{S.fx[l], S.fy[l], S.fz[l]};
      p.t(k) = Vec3{S.tx[l], S.ty[l], S.tz[l]};
    }
  }
  if (mode == Finish::Store) return;
  const auto in_lanes = [](const double* x, const double* y, const double* z) {
    return Vec3T<Real<W>>{from_lanes<W>([&](int l) { return x[l]; }), from_lanes<W>([&](int l) { return y[l]; }),
                          from_lanes<W>([&](int l) { return z[l]; })};
  };
  const Vec3T<Real<W>> F = in_lanes(S.fx, S.fy, S.fz), T = in_lanes(S.tx, S.ty, S.tz);
  BodyLanes<W> s = load_body<W>(p, k0);
  // with a Verlet start to follow, the kick's angular velocities would be overwritten
  // there (start_lanes sets every moving lane's): not computed. The check follows the
  // start, which changes no velocity otherwise (an Euler start only drifts), with the
  // speed after the kick.
  kick_lanes<W>(s, dt, scheme, F, T, !(mode == Finish::KickStart && scheme == Scheme::Verlet));
  const Real<W> v2 = norm2(s.v);
  if (mode == Finish::KickStart) {
    const auto d2 = start_lanes<W>(s, tip_ref, p.n, k0, dt, scheme, F, T);
    m = select(d2 > m, d2, m);   // each lane's largest so far (a NaN is passed over, as by the block's)
  }
  const auto ok = check_lanes<W>(s, v2, vmax2);
  if (const int bad = bits(!ok))
    for (int l = 0; l < W; ++l)
      if (bad >> l & 1) worst = k0 + l + 1;
  store_body<W>(p, k0, s, mode == Finish::KickStart);
}

/// What finish_block works with besides its block: one struct, built once per step and
/// handed to every block (the AVX-512 entry takes it by address).
struct FinishArgs {
  ParticleView p;
  PairView c;
  BondView b;
  IncidenceView inc;
  GeomView gv;
  TableView tab;
  Vec3 gravity;
  double dt;
  Scheme scheme;
  double vmax2;
  Finish mode;
  Span<Vec3> tip_ref;
  Span<Index> bad;
};

/// finish_block's batches of W particles from k on while they fit before iend, then the rest
/// in batches of W / 2, W / 4, .., 1 (each lane computes what its particle alone would, in
/// any width): a short last block's remainder in one batch of 4 instead of 4 one by one,
/// whose rotations are chains as long as a batch's (the bending sample's 132 capsules end
/// with 4).
template <class Law, int W>
CULM_INLINE void finish_batches(const ParticleView& p, const LoadArrays& la, const IncidenceView& inc,
                                const GeomView& gv, const TableView& tab, Vec3 gravity, double dt, Scheme scheme,
                                double vmax2, Finish mode, Span<Vec3> tip_ref, Index& k, Index iend, Index blk,
                                Index& worst, double& m) {
  // the largest displacement lane by lane, taken across the lanes once
  math::Real<W> mw(0.0);
  for (; k + W <= iend; k += W)
    finish_batch<Law, W>(p, la, inc, gv, tab, gravity, dt, scheme, vmax2, mode, tip_ref, k, blk, worst, mw);
  for (int l = 0; l < W; ++l) m = math::lane(mw, l) > m ? math::lane(mw, l) : m;
  if constexpr (W > 1)
    if (k < iend) finish_batches<Law, W / 2>(p, la, inc, gv, tab, gravity, dt, scheme, vmax2, mode, tip_ref, k, iend, blk,
                                             worst, m);
}

/// One block of kSensorBlock particles of finish_step, W at a time (a short last block's
/// remainder in narrower batches: finish_batches).
template <class Law, int W>
CULM_INLINE void finish_block(const FinishArgs& a, Index blk, double& m) {
  const ParticleView& p = a.p;
  const IncidenceView& inc = a.inc;
  const GeomView& gv = a.gv;
  const TableView& tab = a.tab;
  const Vec3 gravity = a.gravity;
  const double dt = a.dt, vmax2 = a.vmax2;
  const Scheme scheme = a.scheme;
  const Finish mode = a.mode;
  const Span<Vec3> tip_ref = a.tip_ref;
  for (int g = 0; g < gv.n; ++g) gv.force(blk * gv.n + g) = Vec3{0, 0, 0};
  const Index iend = math::min((blk + 1) * kSensorBlock, p.n);
  Index worst = 0;
  Index k = blk * kSensorBlock;
  const LoadArrays la = load_arrays(a.c, a.b);
  finish_batches<Law, W>(p, la, inc, gv, tab, gravity, dt, scheme, vmax2, mode, tip_ref, k, iend, blk, worst, m);
  if (worst > 0) {
    a.bad(blk) = worst;
    m = std::numeric_limits<double>::infinity();
  }
}

/// Steps 5b to 7 in one pass over the particles, a block of kSensorBlock at a time: the
/// gather (pairs, bonds), then the geometry contacts added last (the gather's fixed order,
/// so results do not depend on the thread count), then the second half kick and, with
/// KickStart, the next step's start, W particles at a time in lanes. The gather reads no
/// other particle's state, so a particle can move on while others are still gathered. The
/// geometry sensor rows are per block, summed in order by the caller. Returns the largest
/// squared displacement of the fused start (0 without), or infinity when a particle's
/// state is not finite or its speed exceeds vmax: then bad(blk) holds 1 + the largest such
/// index of each block that had one.
template <class Law, int W = math::kLanes>
double finish_step(const ParticleView& p, const PairView& c, const BondView& b, const IncidenceView& inc,
                   const GeomView& gv, const TableView& tab, Vec3 gravity, double dt, Scheme scheme, double vmax,
                   Finish mode, Span<Vec3> tip_ref, Span<Index> bad, backend::Balance* bal = nullptr) {
  const Index nb = (p.n + kSensorBlock - 1) / kSensorBlock;
  const FinishArgs fa{p, c, b, inc, gv, tab, gravity, dt, scheme, vmax * vmax, mode, tip_ref, bad};
  double maxd2 = 0;
#if CULM_HAVE_WIDE_DISPATCH
  if (math::takes_dispatched_copy<W>()) {
#if CULM_HAVE_AVX512_OBJECT
    // capsules in 8 lanes (their rotation is most of the pass); a bed of spheres, whose pass
    // is the gather, ran 3 % slower so (settle-fall)
    if constexpr (std::is_same_v<Law, HertzMindlinLaw>)
      if (c.capsules && math::takes_avx512()) {
        backend::parallel_reduce("culm::finish_step", nb, [&fa](Index blk, double& m) {
          culm_avx512_finish_block_hm(&fa, blk, &m);
        }, backend::Max<double>(maxd2), kSensorBlock, bal);
        return maxd2;
      }
#endif
    if (math::takes_wide_registers())
      backend::parallel_reduce("culm::finish_step", nb, [=](Index blk, double& m) CULM_TARGET_AVX2_WIDE {
        finish_block<Law, 4>(fa, blk, m);
      }, backend::Max<double>(maxd2), kSensorBlock, bal);
    else
      backend::parallel_reduce("culm::finish_step", nb, [=](Index blk, double& m) CULM_TARGET_AVX2 {
        finish_block<Law, 4>(fa, blk, m);
      }, backend::Max<double>(maxd2), kSensorBlock, bal);
    return maxd2;
  }
#endif
  backend::parallel_reduce("culm::finish_step", nb, CULM_LAMBDA(Index blk, double& m) {
    finish_block<Law, W>(fa, blk, m);
  }, backend::Max<double>(maxd2), kSensorBlock, bal);
  return maxd2;
}

/// The batches of W elements that cover [m0, m1) after those that covered [.., m0): a
/// range's first batch is the one after the batch holding element m0 - 1, so consecutive
/// ranges tile the batches, whatever W.
CULM_INLINE void batch_range(Index m0, Index m1, int W, Index& b0, Index& b1) {
  b0 = (m0 + W - 1) / W;
  b1 = (m1 + W - 1) / W;
}
/// How many candidate pairs pair_range's touching pre-pass looks at before it computes
/// the ones it kept.
constexpr Index kPairScan = 256;
/// How many candidate pairs ahead pair_range prefetches a capsule pair's second particle
/// and the pair's history and loads, and from how many particles on (about 35 MB of state,
/// lists and history at 700 bytes an element: beyond the caches of the machines culm is
/// measured on).
constexpr Index kPrefetchPairs = 64;
constexpr Index kPrefetchFrom = 50000;
/// Prefetches the W candidate pairs m.. (where they exist): their second particles'
/// position, axis and velocities, and their own history and loads (every 64-byte line of
/// W Vec3s). Host code only; a hint, no change to any value.
template <int W>
CULM_INLINE void prefetch_pairs(const ParticleView& p, const PairView& c, Index m) {
#if defined(__GNUC__) && !defined(__CUDA_ARCH__) && !defined(__HIP_DEVICE_COMPILE__)
  if (m + W > c.n) return;
  for (int l = 0; l < W; ++l) {
    const Index j = c.j(m + l);
    __builtin_prefetch(&p.x(j));
    __builtin_prefetch(&p.axis(j));
    __builtin_prefetch(&p.v(j));
    __builtin_prefetch(&p.w(j));
  }
  for (Index bytes = 0; bytes < W * Index(sizeof(Vec3)); bytes += 64) {
    const Index o = bytes / Index(sizeof(Vec3));
    __builtin_prefetch(&c.shear(m + o), 1);
    __builtin_prefetch(&c.F(m + o), 1);
    __builtin_prefetch(&c.Ti(m + o), 1);
    __builtin_prefetch(&c.Tj(m + o), 1);
  }
#else
  (void)p; (void)c; (void)m;
#endif
}
/// The candidate pairs [m0, m1) (batch_range's batches), in the calling thread. Beds of
/// spheres, kPairScan at a time: a touching pre-pass, a pair at a time, keeps the pairs
/// whose spheres overlap and clears the others (as pair_lanes does a pair that is apart:
/// zero loads and history), then pair_lanes computes the kept ones W at a time. In a loose
/// bed most candidates are apart (settle-fall: 3 in 4 at the end), and a batch of the law
/// then holds touching pairs only instead of one in four; each pair's arithmetic is the
/// same in any batch, so the results are bitwise those of pair_batch over every batch
/// (the passes' pair loop; tests/test_determinism.cpp compares them). Capsules: every
/// batch as it comes (a bounding-sphere pre-pass kept nearly all of a packing's
/// candidates and cost 1.5-3 %).
template <class Law, int W, bool Capsules>
CULM_INLINE void pair_range(const ParticleView& p, const PairView& c, const TableView& tab, double dt, Index m0,
                            Index m1) {
  using namespace math;
  Index b0, b1;
  batch_range(m0, m1, W, b0, b1);
  if constexpr (Capsules) {
    // in a world too large for the caches, the second particles' rows and the pairs' own
    // history and loads kPrefetchPairs ahead: a packing's partners at several strides and
    // the pair arrays are more streams than the hardware follows (capsules-2e5 0.93 of the
    // time with the rows, 0.94 of that again with the pair arrays; in capsules-2e4 and the
    // bending sample, whose data the caches hold, the prefetches cost 1-2 %)
    const bool prefetch = p.n >= kPrefetchFrom;
    for (Index batch = b0; batch < b1; ++batch) {
      if (prefetch) prefetch_pairs<W>(p, c, batch * W + kPrefetchPairs);
      pair_batch<Law, W, Capsules>(p, c, tab, dt, batch);
    }
    return;
  }
  const Index e1 = math::min(b1 * W, c.n);
  Index kept[kPairScan];
  // the arrays in locals: the stores of kept and of a cleared pair could otherwise alias the
  // views, whose pointers would be read again at every pair
  const int* const ci = c.i.ptr;
  const int* const cj = c.j.ptr;
  const double* const radius = p.radius.ptr;
  const Vec3* const x = p.x.ptr;
  const unsigned char* const touching = c.touching.ptr;
  for (Index s = b0 * W; s < e1; s += kPairScan) {
    const Index se = math::min(s + kPairScan, e1);
    int nk = 0;
    // one pair at a time, without a branch on the test (3 in 4 apart at random: a
    // branch mispredicts); the rare pair that touched and is apart now is cleared
    for (Index m = s; m < se; ++m) {
      const int i = ci[m], j = cj[m];
      const double rs = radius[i] + radius[j];
      const bool near = !(norm2(x[j] - x[i]) >= rs * rs);
      kept[nk] = m;
      nk += near ? 1 : 0;
      if (!near & (touching[m] != 0)) clear_pair(c, m);
    }
    for (int q = 0; q < nk; q += W) {
      Index k[W];
      const int n = math::min(W, nk - q);
      for (int l = 0; l < W; ++l) k[l] = kept[q + math::min(l, n - 1)];
      pair_lanes<Law, W, Capsules>(p, c, tab, dt, k, (1 << n) - 1);
    }
  }
}
/// Bond batches over [m0, m1) (batch_range), in the calling thread; whether a bond broke.
template <class Law, int W>
CULM_INLINE int bond_range(const ParticleView& p, const BondView& b, double dt, BondOptions opt, Index m0, Index m1) {
  Index b0, b1;
  batch_range(m0, m1, W, b0, b1);
  int broke = 0;
  for (Index batch = b0; batch < b1; ++batch) bond_batch<Law, W>(p, b, dt, opt, batch, broke);
  return broke;
}

/// Where a sweep stretch's ranges of pairs and bonds begin and end: at multiples of 8, so
/// that the batches of every width (1, 2, 4, 8 lanes) tile them and none straddles two
/// stretches.
constexpr Index kStretchAlign = 8;
/// The least pairs and bonds the sweep computes before it finishes the blocks they complete
/// (whole blocks: a chunk ends at the first block that reaches it).
constexpr Index kSweepChunk = 1024;
static_assert(kStretchAlign % math::kLanes == 0, "a stretch's ranges hold whole batches of the build's width");

/// sweep_steps' plan (culm::build_sweep_plan). Per sensor block: the pairs [0,
/// pair_end(blk)) and bonds [0, bond_end(blk)) cover every pair and bond that involves a
/// particle of blocks 0..blk, and no pair or bond after them involves a particle before the
/// block's end. The particles are cut into stretches, one a thread: stretch s sweeps the
/// blocks of its particles [stretch_at(s), stretch_at(s + 1)) and computes the pairs
/// [stretch_pair(s), stretch_pair(s + 1)) and bonds [stretch_bond(s), stretch_bond(s + 1))
/// (multiples of kStretchAlign). A block that a cut passes through, or that a pair or bond
/// of another stretch involves, is deferred: it is finished after every stretch is done
/// (deferred_blocks).
struct SweepPlan {
  Span<Index> pair_end;   ///< per sensor block: pair_off at the block's end (rows of first particles before it)
  Span<Index> bond_end;   ///< per sensor block: 1 + the last bond whose lower-numbered particle lies before its end
  Span<Index> stretch_at, stretch_pair, stretch_bond;   ///< stretches + 1 boundaries each (particles, pairs, bonds)
  /// per stretch: its inner pairs [inner_pair(2s), inner_pair(2s + 1)) and bonds likewise
  /// (multiples of kStretchAlign within its ranges), which involve no deferred particle;
  /// the rest of its ranges, before and after them, holds every one that does
  Span<Index> inner_pair, inner_bond;
  Span<unsigned char> deferred;   ///< per sensor block: 1 = finished after the stretches
  Span<Index> deferred_blocks;    ///< the deferred blocks, in order
  Span<int> broke;                ///< per stretch: whether a bond broke in the step (scratch)
  Span<double> value;             ///< per stretch: finish_step's value for its blocks in the step (scratch)
  Span<double> seconds;           ///< per stretch: its thread's time in the last call, waits left out (with 2 or more)
  Index stretches() const { return stretch_at.n - 1; }
};

/// Steps 3 to 7 of up to `steps` steps in one pass over the sensor blocks each, a stretch
/// of them a thread (backend::team_steps: one parallel region for all the steps, one
/// synchronisation a step). In a step each stretch first computes its outer pairs and bonds
/// (those outside its inner ranges, among them all that involve a deferred particle), then
/// its inner pairs and bonds, a chunk of blocks at a time (the pairs and bonds the chunk's
/// particles still wait for, then finish_step's work on each of its blocks that is not
/// deferred); then the deferred blocks are dealt to the threads as they come (all the outer
/// work is done by then, bar a late thread's). Each pair, bond and particle gets exactly the
/// arithmetic of compute_pair_contacts, compute_bonds and finish_step one after another, so
/// the results are bitwise theirs whatever the stretches (tests/test_determinism.cpp): a
/// pair or bond reads its particles before they move on (a stretch's inner ones before its
/// own blocks, the deferred ones before the deferred blocks), and a particle is finished
/// after every pair and bond that loads it. What the three passes read and write twice from
/// memory (the particles' state and the loads, 1 MB for tube12x100, about the L2) is read
/// once, a pair's or bond's loads are summed while still in the cache, and the threads wait
/// for each other once a step, at its end. Every step but the last takes
/// Finish::KickStart, the last `last`. After each step, one thread calls after(m, broke)
/// alone (m: finish_step's value for the step, broke: whether a bond broke in it); the steps
/// go on while it returns true. Returns the steps taken. Host execution spaces only (the
/// kernels are called on the arrays directly).
template <class Law, class BondLaw, int W = math::kLanes, class After>
Index sweep_steps(const ParticleView& p, const PairView& c, const TableView& tab, const BondView& b, BondOptions opt,
                  const IncidenceView& inc, const GeomView& gv, Vec3 gravity, double dt, Scheme scheme, double vmax,
                  Span<Vec3> tip_ref, Span<Index> bad, const SweepPlan& plan, Index steps, Finish last,
                  const After& after) {
  const double vmax2 = vmax * vmax;
  // The three kernels' closures hold copies of the views (by value), which nothing writes
  // while the stretches run. Captured by reference, every thread read them through
  // pointers to the caller's locals (Simulation::step's, on the master thread's stack) and
  // reloaded them after each store the compiler could not tell apart from them; the other
  // thread then missed on those lines (perf, settle-dense at 2 threads in a build with a
  // thread team of culm's own: the hottest instruction, 7 % of the samples, was the load of
  // the table view's size). Copies: settle-fall at 2 threads 0.955 of the time, tube12x100
  // 0.983 (alternating).
  const auto pairs = [=](Index m0, Index m1) {
    if (m1 <= m0) return;
#if CULM_HAVE_WIDE_DISPATCH
    if (math::takes_dispatched_copy<W>()) {
#if CULM_HAVE_AVX512_OBJECT
      if constexpr (std::is_same_v<Law, HertzMindlinLaw>)
        if (c.capsules && math::takes_avx512()) {
          culm_avx512_capsule_pair_range_hm(&p, &c, &tab, dt, m0, m1);
          return;
        }
#endif
      if (c.capsules) [&]() CULM_TARGET_AVX2 { pair_range<Law, 4, true>(p, c, tab, dt, m0, m1); }();
      else [&]() CULM_TARGET_AVX2 { pair_range<Law, 4, false>(p, c, tab, dt, m0, m1); }();
      return;
    }
#endif
    if (c.capsules) pair_range<Law, W, true>(p, c, tab, dt, m0, m1);
    else pair_range<Law, W, false>(p, c, tab, dt, m0, m1);
  };
  const auto bonds = [=](Index m0, Index m1) -> int {
    if (m1 <= m0) return 0;
#if CULM_HAVE_WIDE_DISPATCH
    if (math::takes_dispatched_copy<W>()) {
#if CULM_HAVE_AVX512_OBJECT
      if constexpr (std::is_same_v<BondLaw, BondV2Law>)
        if (math::takes_avx512()) return culm_avx512_bond_range_v2(&p, &b, dt, &opt, m0, m1);
#endif
      if (math::takes_wide_registers())
        return [&]() CULM_TARGET_AVX2_WIDE { return bond_range<BondLaw, 4>(p, b, dt, opt, m0, m1); }();
      return [&]() CULM_TARGET_AVX2 { return bond_range<BondLaw, 4>(p, b, dt, opt, m0, m1); }();
    }
#endif
    return bond_range<BondLaw, W>(p, b, dt, opt, m0, m1);
  };
  // the final pass's arguments for the steps before the last and for the last
  const FinishArgs fa_on{p, c, b, inc, gv, tab, gravity, dt, scheme, vmax2, Finish::KickStart, tip_ref, bad};
  const FinishArgs fa_last{p, c, b, inc, gv, tab, gravity, dt, scheme, vmax2, last, tip_ref, bad};
  const auto args_of = [&](Index n) -> const FinishArgs& { return n + 1 == steps ? fa_last : fa_on; };
  const auto finish = [](const FinishArgs& fa, Index blk, double& m) {
#if CULM_HAVE_WIDE_DISPATCH
    if (math::takes_dispatched_copy<W>()) {
#if CULM_HAVE_AVX512_OBJECT
      if constexpr (std::is_same_v<Law, HertzMindlinLaw>)
        if (fa.c.capsules && math::takes_avx512()) {   // as finish_step
          culm_avx512_finish_block_hm(&fa, blk, &m);
          return;
        }
#endif
      if (math::takes_wide_registers())
        [&]() CULM_TARGET_AVX2_WIDE {
          finish_block<Law, 4>(fa, blk, m);
        }();
      else
        [&]() CULM_TARGET_AVX2 {
          finish_block<Law, 4>(fa, blk, m);
        }();
      return;
    }
#endif
    finish_block<Law, W>(fa, blk, m);
  };
  const Index ns = plan.stretches();
  const bool timed = ns > 1;
  if (timed)
    for (Index s = 0; s < ns; ++s) plan.seconds(s) = 0;
  const auto outer = [&](int s, Index /*n*/) {
    const double t0 = timed ? backend::wall_seconds() : 0.0;
    int brk = bonds(plan.stretch_bond(s), plan.inner_bond(2 * s));
    brk |= bonds(plan.inner_bond(2 * s + 1), plan.stretch_bond(s + 1));
    pairs(plan.stretch_pair(s), plan.inner_pair(2 * s));
    pairs(plan.inner_pair(2 * s + 1), plan.stretch_pair(s + 1));
    plan.broke(s) = brk;
    if (timed) plan.seconds(s) += backend::wall_seconds() - t0;
  };
  // a deferred block: its value joins the step's (a max: exact in any order)
  std::atomic<double> m_deferred_at{0.0};
  const auto deferred = [&](Index e, Index n) {
    const FinishArgs& fa = args_of(n);
    double m = 0;
    finish(fa, plan.deferred_blocks(e), m);
    for (double seen = m_deferred_at.load(std::memory_order_relaxed);
         m > seen && !m_deferred_at.compare_exchange_weak(seen, m, std::memory_order_relaxed);)
      ;
  };
  // stretch s's inner ranges and blocks, in order: each chunk of blocks after the inner
  // pairs and bonds it waits for
  const auto inner = [&](int s, Index n) {
    const double t0 = timed ? backend::wall_seconds() : 0.0;
    const FinishArgs& fa = args_of(n);
    const Index p0 = plan.inner_pair(2 * s), p1 = plan.inner_pair(2 * s + 1);
    const Index b0 = plan.inner_bond(2 * s), b1 = plan.inner_bond(2 * s + 1);
    Index pdone = p0, bdone = b0;
    int brk = 0;
    double m = 0;
    const Index blk_end = (plan.stretch_at(s + 1) + kSensorBlock - 1) / kSensorBlock;
    // a chunk of blocks at a time: its pairs and bonds, then its blocks' final passes (each
    // kernel's code stays in the instruction cache for kSweepChunk elements or more)
    for (Index blk = plan.stretch_at(s) / kSensorBlock; blk < blk_end;) {
      Index last_blk = blk;
      while (last_blk + 1 < blk_end &&
             plan.pair_end(last_blk) + plan.bond_end(last_blk) - pdone - bdone < kSweepChunk)
        ++last_blk;
      const Index pe = std::min(std::max(plan.pair_end(last_blk), p0), p1);
      const Index be = std::min(std::max(plan.bond_end(last_blk), b0), b1);
      if (pe > pdone) { pairs(pdone, pe); pdone = pe; }
      if (be > bdone) { brk |= bonds(bdone, be); bdone = be; }
      for (; blk <= last_blk; ++blk)
        if (!plan.deferred(blk)) finish(fa, blk, m);
    }
    pairs(pdone, p1);
    brk |= bonds(bdone, b1);
    plan.broke(s) |= brk;
    plan.value(s) = m;
    if (timed) plan.seconds(s) += backend::wall_seconds() - t0;
  };
  const auto go = [&](Index /*n*/) {
    double m = m_deferred_at.exchange(0.0, std::memory_order_relaxed);
    int brk = 0;
    for (Index s = 0; s < ns; ++s) {
      m = std::max(m, plan.value(s));
      brk |= plan.broke(s);
    }
    return after(m, brk != 0);
  };
  return backend::team_steps(static_cast<int>(ns), steps, outer, inner, plan.deferred_blocks.n, deferred, go);
}

}  // namespace culm::kernels
