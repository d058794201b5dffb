#pragma once
/// \file finish.hpp
/// Steps 5b to 7 of a time step in one pass over the particles (docs/architecture.md, one
/// time step): each particle gathers its pairs' and bonds' loads in a fixed order (no
/// atomics: results do not depend on the thread count), adds its wall contacts (walls.hpp),
/// then takes its second half kick and, fused, the next step's start (body.hpp), W
/// particles at a time in lanes, a sensor block at a time.
#include <cstdint>
#include <limits>
#if defined(__AVX512F__) && defined(__AVX512VL__)
#include <immintrin.h>
#endif

#include "backends/backend.hpp"
#include "kernels/body.hpp"
#include "kernels/dispatch.hpp"
#include "kernels/lanes.hpp"
#include "kernels/views.hpp"
#include "kernels/walls.hpp"

namespace culm::kernels {

/// The arrays a load entry of each kind reads (LoadKind: force and torque, a Vec3 an element
/// for pairs and bonds alike) and the sign of its force, by kind. Each kind's addresses are
/// moved back by its bits' value (kind * kLoadEntryScale), so that the entry scaled whole,
/// its kind bits included, is the offset from them: no mask per entry.
struct LoadArrays {
  std::uintptr_t F[4];
  std::uintptr_t T[4];
  double sign[4];
  bool pairs_only;   ///< no bonds: every entry a pair's, one force array (F[0], not moved back)
  /// Whether the gather passes over the entries of pairs that are apart (entry_apart), and
  /// the pairs' touching flags (PairView::touching).
  bool skip_apart;
  const unsigned char* touching;
};
/// The gather passes over the pairs that are apart where most were at the last build
/// (PairView::sparse) and the store is large, which the core says by keeping the particles'
/// displacements (ParticleView::moved, from Simulation::pair_bound_from particles on): where
/// the caches hold the pairs' rows, reading them costs less than the look at the flags
/// (capsules-2e4: 0.8 of the speed); where most pairs touch, the branch on the flag is
/// mispredicted more often than the rows are missed (capsules-2e5, 3 in 4 touching: 0.91).
/// The same blocks keep the displacements at their fused starts, for the pair kernel's bound.
CULM_INLINE LoadArrays load_arrays(const ParticleView& p, const PairView& c, const BondView& b) {
  const auto at = [](const auto* q, int kind) {
    return reinterpret_cast<std::uintptr_t>(q) - static_cast<std::uintptr_t>(kind * kLoadEntryScale);
  };
  return {{at(c.F.ptr, 0), at(c.F.ptr, 1), at(b.F.ptr, 2), at(b.F.ptr, 3)},
          {at(c.Ti.ptr, 0), at(c.Tj.ptr, 1), at(b.Ti.ptr, 2), at(b.Tj.ptr, 3)},
          {1.0, -1.0, 1.0, -1.0},
          b.n == 0,
          skips_apart(p, c),
          c.touching.ptr};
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
/// Whether a load entry is a pair's whose pair is apart (touching 0 after this step's pair
/// pass: its rows hold zero loads, pair_lanes). Most candidates of a packing too large for
/// the caches are apart (the bale workloads: 3.6 candidates an element, few touching), and
/// their rows, never written while apart, would be fetched from memory for zeros: 48 bytes in
/// two arrays an entry where the flag is one byte in an array a twelfth their size, and a
/// second particle's rows are scattered over the pair arrays (the pairs lie in the order of
/// their first particles). A pair's entry is 12 m | kind (load_entry: a Vec3's 24 bytes,
/// halved).
CULM_INLINE bool entry_apart(const LoadArrays& la, LoadEntry entry) {
  return (entry & 3u) < kBondFirst && la.touching[(entry >> 2) / 3u] == 0;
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
template <int W, bool PairsOnly = false, bool SkipApart = false, int WS>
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
      // a pair that is apart adds +0.0 or -0.0 to the force and +0.0 to the torque: no bit
      // changes but a sum of -0.0 to +0.0, and the torque's starts from +0.0, the force's
      // from m g + f_ext, -0.0 only where a component of both is -0.0
      if (SkipApart && entry_apart(la, e0[l][q])) continue;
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
template <class Laws, int W, bool SkipApart = false>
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
    if (la.pairs_only) gather_particles<G, true, SkipApart>(p, la, inc, gravity, k0 + h, S, h);
    else gather_particles<G, false, SkipApart>(p, la, inc, gravity, k0 + h, S, h);
  for (int l = 0; l < W; ++l) {
    const Index k = k0 + l;
    if (gv.off(k + 1) > gv.off(k)) {
      Vec3 Fg, Tg;
      wall_contacts_outline<Laws>(p, gv, tab, dt, k, blk, Fg, Tg);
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
    if constexpr (SkipApart) store_moved<W>(p, k0, d2);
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
template <class Laws, int W, bool SkipApart>
CULM_INLINE void finish_batches(const ParticleView& p, const LoadArrays& la, const IncidenceView& inc,
                                const GeomView& gv, const TableView& tab, Vec3 gravity, double dt, Scheme scheme,
                                double vmax2, Finish mode, Span<Vec3> tip_ref, Index& k, Index iend, Index blk,
                                Index& worst, double& m) {
  // the largest displacement lane by lane, taken across the lanes once
  math::Real<W> mw(0.0);
  for (; k + W <= iend; k += W)
    finish_batch<Laws, W, SkipApart>(p, la, inc, gv, tab, gravity, dt, scheme, vmax2, mode, tip_ref, k, blk, worst, mw);
  for (int l = 0; l < W; ++l) m = math::lane(mw, l) > m ? math::lane(mw, l) : m;
  if constexpr (W > 1)
    if (k < iend) finish_batches<Laws, W / 2, SkipApart>(p, la, inc, gv, tab, gravity, dt, scheme, vmax2, mode, tip_ref, k, iend, blk,
                                             worst, m);
}

/// One block of kSensorBlock particles of finish_step, W at a time (a short last block's
/// remainder in narrower batches: finish_batches).
template <class Laws, int W>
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
  if (gv.torque.n > 0)
    for (int g = 0; g < gv.n; ++g) gv.torque(blk * gv.n + g) = Vec3{0, 0, 0};
  const Index iend = math::min((blk + 1) * kSensorBlock, p.n);
  Index worst = 0;
  Index k = blk * kSensorBlock;
  const LoadArrays la = load_arrays(p, a.c, a.b);
  // a copy of the pass for each: the look at the flags is decided once a block, not a batch
  if (la.skip_apart) finish_batches<Laws, W, true>(p, la, inc, gv, tab, gravity, dt, scheme, vmax2, mode, tip_ref, k, iend, blk, worst, m);
  else finish_batches<Laws, W, false>(p, la, inc, gv, tab, gravity, dt, scheme, vmax2, mode, tip_ref, k, iend, blk, worst, m);
  if (worst > 0) {
    a.bad(blk) = worst;
    m = std::numeric_limits<double>::infinity();
  }
}

/// The final pass's copies (dispatch.hpp): AVX2 in AVX-512's registers, and capsules in the
/// AVX-512 object's 8 lanes (their rotation is most of the pass; a bed of spheres, whose
/// pass is the gather, ran 3 % slower so).
template <class Laws>
CULM_INLINE Copies finish_copies(const PairView& c) {
  return {true, c.capsules && has_object_copy<Laws>::value};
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
template <class Laws, int W = math::kLanes>
double finish_step(const ParticleView& p, const PairView& c, const BondView& b, const IncidenceView& inc,
                   const GeomView& gv, const TableView& tab, Vec3 gravity, double dt, Scheme scheme, double vmax,
                   Finish mode, Span<Vec3> tip_ref, Span<Index> bad, backend::Balance* bal = nullptr) {
  const Index nb = (p.n + kSensorBlock - 1) / kSensorBlock;
  const FinishArgs fa{p, c, b, inc, gv, tab, gravity, dt, scheme, vmax * vmax, mode, tip_ref, bad};
  double maxd2 = 0;
  dispatch<W>(finish_copies<Laws>(c), [&](auto on) {
    using On = decltype(on);
    if constexpr (On::isa == Isa::Avx512)
      backend::parallel_reduce("culm::finish_step", nb, [&fa](Index blk, double& m) {
        culm_avx512_finish_block(&fa, blk, &m);
      }, backend::Max<double>(maxd2), kSensorBlock, bal);
    else
      backend::parallel_reduce("culm::finish_step", nb, compiled_for<On::isa, Index, double&>(CULM_LAMBDA(Index blk, double& m) CULM_BODY {
        finish_block<Laws, On::lanes>(fa, blk, m);
      }), backend::Max<double>(maxd2), kSensorBlock, bal);
  });
  return maxd2;
}

}  // namespace culm::kernels
