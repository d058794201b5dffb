#pragma once
/// \file pairs.hpp
/// Step 3 of a time step (docs/architecture.md, one time step): the contacts of the
/// candidate pairs of the contact search, W pairs at a time in lanes, their loads and
/// tangential history stored per pair (the gather of finish.hpp sums them). Over all pairs
/// (compute_pair_contacts) or over a range of them in the calling thread (pair_range, for
/// the sweep).
#include "backends/backend.hpp"
#include "kernels/contact.hpp"
#include "kernels/dispatch.hpp"
#include "kernels/lanes.hpp"
#include "kernels/laws/law.hpp"
#include "kernels/views.hpp"

namespace culm::kernels {

/// Pair m found apart after it touched: zero loads and history, not touching (a pair
/// that was apart at the last step already holds them).
CULM_INLINE void clear_pair(const PairView& c, Index m) {
  c.shear(m) = Vec3{0, 0, 0};
  c.touching(m) = 0;
  c.F(m) = Vec3{0, 0, 0}; c.Ti(m) = Vec3{0, 0, 0}; c.Tj(m) = Vec3{0, 0, 0};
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
template <class Laws, int W, bool Capsules>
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
    CULM_INLINE void params(LaneSets<R>& sets) const { contact_sets_of<W>(p, tab, I, J, sets); }
    CULM_INLINE V shear() const { return gather_lanes<W>(c.shear, k); }
  };
  ContactLoadsT<R> o;
  const int touch = contact_lanes<Laws, W, Capsules>(xi, xj, ri, rj, dt, live, Fetch{p, c, tab, I, J, k, ri, rj}, o);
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
template <class Laws, int W, bool Capsules>
CULM_INLINE void pair_batch(const ParticleView& p, const PairView& c, const TableView& tab, double dt, Index batch) {
  Index k[W];
  int live = 0;
  for (int l = 0; l < W; ++l) {
    k[l] = math::min(batch * W + l, c.n - 1);
    if (batch * W + l < c.n) live |= 1 << l;
  }
  pair_lanes<Laws, W, Capsules>(p, c, tab, dt, k, live, live == (1 << W) - 1);
}

/// The candidate pairs' batches of W, in the copy I (dispatch.hpp), over the threads.
template <class Laws, int W, bool Capsules, Isa I = Isa::Own>
void pair_loop(const ParticleView& p, const PairView& c, const TableView& tab, double dt, backend::Balance* bal) {
  backend::parallel_for("culm::pair_contacts", (c.n + W - 1) / W, compiled_for<I, Index>(CULM_LAMBDA(Index batch) CULM_BODY {
    pair_batch<Laws, W, Capsules>(p, c, tab, dt, batch);
  }), W, bal);
}

/// Step 3: contacts over the candidate pairs with their sets' laws, W pairs at a time
/// (pair_batch), in the copy the CPU takes (dispatch.hpp: capsules in the AVX-512 object's
/// 8 lanes, the rest in AVX2's 4). bal: the loop's split among threads (touching pairs cost
/// several times an apart one).
template <class Laws, int W = math::kLanes>
void compute_pair_contacts(const ParticleView& p, const PairView& c, const TableView& tab, double dt,
                           backend::Balance* bal = nullptr) {
  dispatch<W>({false, c.capsules && has_object_copy<Laws>::value}, [&](auto on) {
    using On = decltype(on);
    if constexpr (On::isa == Isa::Avx512) culm_avx512_capsule_pairs(&p, &c, &tab, dt, bal);
    else if (c.capsules) pair_loop<Laws, On::lanes, true, On::isa>(p, c, tab, dt, bal);
    else pair_loop<Laws, On::lanes, false, On::isa>(p, c, tab, dt, bal);
  });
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
/// Whether the W pairs of a whole batch were apart at the last step and are apart now by the
/// bound of PairView::gap: each one's gap at the build exceeds both particles' displacements
/// since (ParticleView::moved). Such a batch's pair_lanes would compute touch = 0 and store
/// nothing (no pair was touching to be cleared), so passing over it changes no value.
template <int W>
CULM_INLINE bool batch_apart(const ParticleView& p, const PairView& c, Index batch) {
  const Index k0 = batch * W;
  if (k0 + W > c.n) return false;
  bool apart = true;
  for (int l = 0; l < W; ++l) {
    const Index m = k0 + l;
    apart &= (c.touching(m) == 0) & (static_cast<double>(c.gap(m)) > p.moved(c.i(m)) + p.moved(c.j(m)));
  }
  return apart;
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
template <class Laws, int W, bool Capsules>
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
    // with the build's gaps and the particles' displacements (PairView::gap): a batch of
    // pairs that were apart at the last step and are apart by the bound now is passed
    // over, as pair_lanes would store nothing for it
    const bool bound = skips_apart(p, c) && c.gap.n == c.n;
    for (Index batch = b0; batch < b1; ++batch) {
      if (bound && batch_apart<W>(p, c, batch)) continue;
      if (prefetch) prefetch_pairs<W>(p, c, batch * W + kPrefetchPairs);
      pair_batch<Laws, W, Capsules>(p, c, tab, dt, batch);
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
      pair_lanes<Laws, W, Capsules>(p, c, tab, dt, k, (1 << n) - 1);
    }
  }
}

}  // namespace culm::kernels
