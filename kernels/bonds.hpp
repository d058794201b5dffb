#pragma once
/// \file bonds.hpp
/// Step 5 of a time step (docs/architecture.md, one time step): the bonds, W at a time in
/// lanes: the incremental update of the bond law (kernels/laws/bond_v2.hpp), its failure
/// check and, where the deck overlays them (`bonded_contacts`), the bonded pairs' contacts
/// (contact.hpp) on the same state. Over all bonds (compute_bonds) or over a range of them
/// in the calling thread (bond_range, for the sweep).
#include "backends/backend.hpp"
#include "kernels/contact.hpp"
#include "kernels/dispatch.hpp"
#include "kernels/lanes.hpp"
#include "kernels/laws/registry.hpp"
#include "kernels/views.hpp"

namespace culm::kernels {

struct BondOptions {
  bool moment_feedback = true;
  double damping = 0;
  /// The bonded pairs' contacts (EDEM's overlay, `bonded_contacts`), computed
  /// with the bonds: an intact bond's pair is kept out of the contact search, its contact's
  /// loads are added to the bond's and its history lives with the bond (BondView).
  bool contacts = false;
  /// Rolling friction in the bonded pairs' contacts (`bonded_rolling_friction`; EDEM's
  /// standard rolling torque of their sets, docs/model.md 2.1); false: without it.
  bool contact_rolling = true;
  /// The bond point and normal from the closest points of the two axes at each step, as a
  /// contact finds them (`bonds.bond_point = "closest"`), instead of the anchors of creation.
  bool closest = false;
  /// A bond whose anchors move farther apart than its set's reach is lost, counted with the
  /// tension breaks (`bonds.range = "contact-radius"`: EDEM's bond acts while the contact
  /// radii overlap).
  bool reach = false;
  bool capsules = true;     ///< some particle has a straight part (PairView::capsules)
  bool contacts_only = false;   ///< the contacts alone, the bonds' state untouched and their loads left out (t = 0)
  TableView tab;            ///< the contacts' parameters
};

/// One batch of W bonds of compute_bonds (below).
template <class Law, int W, class Laws = ContactLaws, bool Alternatives = true>
CULM_INLINE void bond_batch(const ParticleView& p, const BondView& b, double dt, BondOptions opt, Index batch,
                            int& broke) {
  // the bond model's alternatives of the deck (BondOptions), none in the copy without them
  const bool closest = Alternatives && opt.closest, reach = Alternatives && opt.reach;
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
    bp.sigma_lim = s0.sigma_lim; bp.tau_lim = s0.tau_lim; bp.cs = s0.cs; bp.ct = s0.ct; bp.reach = s0.reach;
    bp.sqrt_kn = s0.sqrt_kn; bp.sqrt_kt = s0.sqrt_kt; bp.sqrt_kb = s0.sqrt_kb; bp.sqrt_ktw = s0.sqrt_ktw;
  } else {
    bp.kn = lanes([&](int l) { return set(l).kn; });
    bp.kt = lanes([&](int l) { return set(l).kt; });
    bp.kb = lanes([&](int l) { return set(l).kb; });
    bp.ktw = lanes([&](int l) { return set(l).ktw; });
    bp.RB = lanes([&](int l) { return set(l).RB; });
    bp.sigma_lim = lanes([&](int l) { return set(l).sigma_lim; });
    bp.tau_lim = lanes([&](int l) { return set(l).tau_lim; });
    bp.cs = lanes([&](int l) { return set(l).cs; });
    bp.ct = lanes([&](int l) { return set(l).ct; });
    if (reach) bp.reach = lanes([&](int l) { return set(l).reach; });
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
  // the bond point and normal from the closest axis points of this step (`bond_point =
  // "closest"`), as a contact takes them
  const auto closest_geometry = [&](const V& axi, const V& axj, const R& ri, const R& rj) {
    const R hli = gather_lanes<W>(p.hl, I), hlj = gather_lanes<W>(p.hl, J);
    const SegmentParamsT<R> sp =
        closest_segment_params(xi - hli * axi, (2.0 * hli) * axi, xj - hlj * axj, (2.0 * hlj) * axj);
    return bond_geometry(xi, axi, (2.0 * sp.s - 1.0) * hli, ri, xj, axj, (2.0 * sp.t - 1.0) * hlj, rj);
  };
  // a bond whose anchors are farther apart than its reach is lost (`range`), as a tension break
  const auto out_of_reach = [&](auto st, const BondGeomT<R>& g) {
    if (!reach) return st;
    const auto tension = st.tension | ((bp.reach > R(0.0)) & (g.length > bp.reach));
    return decltype(st){tension, st.shear & !tension};
  };
  if (!opt.contacts) {
    // bonds alone, as before the contacts joined the kernel: the update below written
    // again rather than shared with the contact path, whose one form for both slowed the
    // tubes (no contacts) to 1.07 of their time (docs/journal/2026-12-23-runs-47-to-51.md, run 50's round)
    const BondGeomT<R> g =
        closest   ? closest_geometry(gather_lanes<W>(p.axis, I), gather_lanes<W>(p.axis, J),
                                     gather_lanes<W>(p.radius, I), gather_lanes<W>(p.radius, J))
        : centred ? bond_geometry(xi, V{}, R(0), gather_lanes<W>(p.radius, I), xj, V{}, R(0), gather_lanes<W>(p.radius, J))
                  : bond_geometry(xi, gather_lanes<W>(p.axis, I), si_anchor, gather_lanes<W>(p.radius, I), xj,
                                  gather_lanes<W>(p.axis, J), sj_anchor, gather_lanes<W>(p.radius, J));
    BondLoadsT<R> out;
    const auto st = out_of_reach(Law::update(bp, s, g, xi, gather_lanes<W>(p.v, I), gather_lanes<W>(p.w, I), xj,
                                             gather_lanes<W>(p.v, J), gather_lanes<W>(p.w, J), dt,
                                             opt.moment_feedback, opt.damping, sm, sI, out),
                                 g);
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
  const bool axes = !centred || opt.capsules || closest;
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
    const BondGeomT<R> g = closest     ? closest_geometry(axi, axj, ri, rj)
                           : centred   ? bond_geometry(xi, V{}, R(0), ri, xj, V{}, R(0), rj)
                                       : bond_geometry(xi, axi, si_anchor, ri, xj, axj, sj_anchor, rj);
    BondLoadsT<R> out;
    const auto st =
        out_of_reach(Law::update(bp, s, g, xi, vi, wi, xj, vj, wj, dt, opt.moment_feedback, opt.damping, sm, sI, out), g);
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
      bool rolling;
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
      CULM_INLINE void params(LaneSets<R>& sets) const {
        contact_sets_of<W>(p, tab, I, J, sets);
        if (!rolling) sets.mu_r = R(0.0);
      }
      CULM_INLINE V shear() const { return load_lanes<W>(b.contact_shear, k0); }
    };
    const Fetch fetch{p, b, opt.tab, opt.contact_rolling, I, J, k, axi, axj, vi, wi, vj, wj, k0, whole};
    ContactLoadsT<R> c;
    const int touch = opt.capsules ? contact_lanes<Laws, W, true>(xi, xj, ri, rj, dt, live, fetch, c)
                                   : contact_lanes<Laws, W, false>(xi, xj, ri, rj, dt, live, fetch, c);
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

/// The bonds' batches of W, in the copy I (dispatch.hpp), over the threads; whether a bond
/// broke.
template <class Law, class Laws, int W, Isa I = Isa::Own>
bool bond_loop(const ParticleView& p, const BondView& b, double dt, BondOptions opt, backend::Balance* bal) {
  int broke = 0;
  backend::parallel_reduce("culm::bonds", (b.n + W - 1) / W, compiled_for<I, Index, int&>(CULM_LAMBDA(Index batch, int& any) CULM_BODY {
    bond_batch<Law, W, Laws>(p, b, dt, opt, batch, any);
  }), backend::Max<int>(broke), W, bal);
  return broke > 0;
}

/// Step 5: the incremental bond update and failure check over intact bonds, W bonds at a
/// time (math::kLanes: in the lanes of a pack on a CPU, one per thread on a GPU), and with
/// opt.contacts the bonded pairs' contacts under their sets' laws (contact_lanes), whose
/// loads join the bonds': each lane computes what one bond alone would, bit for bit
/// (tests/test_bonds.cpp compares widths), in the copy the CPU takes (dispatch.hpp: the
/// AVX-512 object's 8 lanes, or AVX2's 4 in AVX-512's 32 registers or in AVX2's 16).
/// Returns whether a bond broke in this step.
template <class Law, int W = math::kLanes, class Laws = ContactLaws>
bool compute_bonds(const ParticleView& p, const BondView& b, double dt, BondOptions opt,
                   backend::Balance* bal = nullptr) {
  return dispatch<W>({true, has_object_copy<Law>::value && has_object_copy<Laws>::value}, [&](auto on) -> bool {
    using On = decltype(on);
    if constexpr (On::isa == Isa::Avx512) return culm_avx512_bonds(&p, &b, dt, &opt, bal) != 0;
    else return bond_loop<Law, Laws, On::lanes, On::isa>(p, b, dt, opt, bal);
  });
}

/// Bond batches over [m0, m1) (batch_range), in the calling thread; whether a bond broke.
template <class Law, int W, class Laws = ContactLaws, bool Alternatives = true>
CULM_INLINE int bond_range(const ParticleView& p, const BondView& b, double dt, BondOptions opt, Index m0, Index m1) {
  Index b0, b1;
  batch_range(m0, m1, W, b0, b1);
  int broke = 0;
  for (Index batch = b0; batch < b1; ++batch) bond_batch<Law, W, Laws, Alternatives>(p, b, dt, opt, batch, broke);
  return broke;
}

/// Calls f(laws, alternatives) for the copy of the sweep's bond kernel that opt takes: the
/// registry's first law without the bond model's alternatives (`bond_point = "closest"`,
/// `range`) where the deck takes neither and every contact set the first law (the usual
/// case), else every law and alternative (with_laws_of's reasons; the alternatives' code,
/// inlined, took the usual case's registers).
template <class Laws, class F>
CULM_INLINE decltype(auto) with_bond_copy(const BondOptions& opt, const F& f) {
  if (opt.tab.first_law && !opt.closest && !opt.reach) return f(FirstLaw<Laws>{}, std::false_type{});
  return f(Laws{}, std::true_type{});
}

}  // namespace culm::kernels
