#pragma once
/// \file law.hpp
/// The contact-law interface (docs/architecture.md, adding a contact law): what a normal
/// and tangential contact law provides, checked at compile time (check_contact_law), and
/// the machinery that lets the deck pick a law per contact pair: each contact set (a
/// material pair in a world) names its law and holds that law's coefficients; a kernel
/// computes the law its lanes take (one law for all lanes, the usual case, or each law
/// that some lane takes, selected lane by lane: each lane bitwise as its pair alone).
///
/// A contact law L is a struct with
///   - `static constexpr const char* kName`: the name a deck gives (`law = "..."`);
///   - `static constexpr int kCoefs` (at most kLawCoefs): the size of its parameter block;
///   - `static constexpr LawKey kKeys[]`, `kKeyCount`: the keys of [contacts.A-B] it reads
///     besides those every law shares (restitution, static_friction, rolling_friction),
///     with unit, default and range: core reads them and documents them from this list;
///   - `static void make(const LawInput&, double* coef)`: the block from the materials and
///     the deck's values (how a deck fills it);
///   - `template <class R> static Params<R> params(const R* c)`: the block in lanes (how
///     lanes load it);
///   - `template <class R> static Vec3T<R> force(const Params<R>&, R Rstar, R mstar, R
///     delta, Vec3T<R> n, Vec3T<R> vrel, double dt, Vec3T<R>& shear, R& fn_elastic)`: the
///     force on body i of a contact with overlap delta, unit normal n (i to j) and relative
///     velocity vrel = v_i - v_j at the contact point, updating the tangential history;
///     fn_elastic receives the elastic normal force (for rolling friction);
///   - `static double stable_period(const double* coef, double mstar)`: the period of the
///     contact's oscillation that bounds the time step (docs/model.md 4), or infinity
///     where the materials' Rayleigh time bounds it.
/// Registering it: one line in kernels/laws/registry.hpp.
#include <cmath>
#include <limits>
#include <tuple>
#include <type_traits>
#include <utility>

#include "backends/math.hpp"

namespace culm::kernels {
using math::Vec3;
using math::Vec3T;

/// The most coefficients a contact law keeps per contact set.
constexpr int kLawCoefs = 5;
/// The most keys of its own a law reads from a [contacts.A-B] table.
constexpr int kLawKeys = 4;

/// One contact set as the kernels read it: its law's block, the rolling friction (EDEM's
/// standard rolling torque, docs/model.md 2.1, under every law) and which law.
struct ContactParams {
  double coef[kLawCoefs] = {};
  double mu_r = 0;
  int law = 0;   ///< the law's index in the registry (ContactLaws)
};

/// A deck key of a law: name, SI unit, what it is, default (NaN: required) and range.
struct LawKey {
  const char* name;
  const char* unit;
  const char* doc;
  double def;
  double lo, hi;
  bool lo_open, hi_open;
};

/// What a law builds a contact set from: the two materials, the coefficients every law
/// shares, and the values of its own keys (in the order of its kKeys).
struct LawInput {
  double E1 = 0, nu1 = 0, E2 = 0, nu2 = 0;   ///< Young's moduli (Pa) and Poisson's ratios
  double restitution = 0.5, static_friction = 0.5;
  double keys[kLawKeys] = {};
};

/// beta of Tsuji et al. for restitution e in (0, 1]: ln e / sqrt(ln^2 e + pi^2), <= 0
/// (minus the damping ratio of a linear oscillator whose restitution is e).
CULM_INLINE double restitution_beta(double e) {
  using namespace math;
  const double l = log(e);
  return l / sqrt(l * l + pi * pi);
}

/// EDEM's standard rolling friction on one body (docs/model.md 2.1): -mu_r Fn R_i
/// omega_hat_i, with arm2 = R_i^2 (R_i / |omega| as one root of R_i^2 / |omega|^2); zero
/// where omega or mu_r is (for one body, R = double, or in the lanes of a pack).
template <class R>
CULM_INLINE Vec3T<R> rolling_torque(R mu_r, R fn_elastic, R arm2, Vec3T<R> omega) {
  using namespace math;
  const R w2 = norm2(omega);
  return select((!(w2 < R(1e-24))) & (!(mu_r <= R(0))), (-mu_r * fn_elastic * sqrt(arm2 / w2)) * omega, Vec3T<R>{});
}

/// The tangential force of a contact (LIGGGHTS' convention, docs/model.md 2 items 2 and 3),
/// for every law whose tangential part is a spring St on the history with a dashpot
/// damp_t: the history advanced by dt vt and projected onto the tangent plane of n, the
/// force -St shear - damp_t vt, and past the Coulomb limit mu_s |fn| the elastic force
/// scaled back to it, the history with it (for R = double or the lanes of a pack).
template <class R>
CULM_INLINE Vec3T<R> tangential_force(R St, R damp_t, R mu_s, R fn, Vec3T<R> n, Vec3T<R> vt, double dt,
                                      Vec3T<R>& shear) {
  using namespace math;
  using V = Vec3T<R>;
  shear += dt * vt;
  shear -= dot(shear, n) * n;
  const V ft_el = -St * shear;
  const R ft2 = norm2(ft_el), lim = mu_s * fabs(fn);
  const auto slip = ft2 > lim * lim;
  V ft = ft_el - damp_t * vt;
  if (any(slip)) {
    const V ft_slip = (lim / sqrt(ft2)) * ft_el;
    ft = select(slip, ft_slip, ft);
    shear = select(slip, select(St > R(0), (-1.0 / St) * ft_slip, V{}), shear);
  }
  return ft;
}

/// The contact sets of a batch of pairs in lanes: the coefficients, the rolling friction,
/// each lane's law and, where every lane takes one law, that law (else -1).
template <class R>
struct LaneSets {
  R coef[kLawCoefs];
  R mu_r;
  R law = 0.0;      ///< each lane's law (read only where one_law is -1)
  int one_law = 0;
};

/// A contact's reduced radius R* = ri rj / (ri + rj) and mass m* = mi mj / (mi + mj), with
/// one division (for one pair, R = double, or for the lanes of a pack, each lane bitwise as
/// one pair alone).
template <class R>
CULM_INLINE void reduced_radius_mass(R ri, R rj, R mi, R mj, R& Rstar, R& mstar) {
  const R rs = ri + rj, msum = mi + mj;
  const R inv = 1.0 / (rs * msum);
  Rstar = ri * rj * msum * inv;
  mstar = mi * mj * rs * inv;
}

/// A list of contact laws; index k of the list is the law a contact set names by k.
template <class... L>
struct LawList {
  static constexpr int size = sizeof...(L);
  template <int K>
  using at = std::tuple_element_t<K, std::tuple<L...>>;
};

namespace detail {
template <class L, class = void>
struct has_law_members : std::false_type {};
template <class L>
struct has_law_members<L, std::void_t<decltype(L::kName), decltype(L::kCoefs), decltype(L::kKeys),
                                      decltype(L::kKeyCount),
                                      decltype(L::make(std::declval<const LawInput&>(), std::declval<double*>())),
                                      decltype(L::stable_period(std::declval<const double*>(), 1.0))>>
    : std::true_type {};
template <class L, class = void>
struct has_law_force : std::false_type {};
template <class L>
struct has_law_force<
    L, std::enable_if_t<std::is_same_v<
           decltype(L::force(L::template params<double>(std::declval<const double*>()), 1.0, 1.0, 1.0, Vec3{}, Vec3{},
                             1.0, std::declval<Vec3&>(), std::declval<double&>())),
           Vec3>>> : std::true_type {};
}  // namespace detail

/// The compile-time check of the interface above: a law that misses a member, or whose
/// block or keys do not fit a contact set, does not compile.
template <class L>
constexpr bool check_contact_law() {
  static_assert(detail::has_law_members<L>::value,
                "a contact law has kName, kCoefs, kKeys, kKeyCount, make(LawInput, coef) and stable_period(coef, m*)");
  static_assert(detail::has_law_force<L>::value,
                "a contact law has params<R>(coef) and force(params, R*, m*, delta, n, vrel, dt, shear, fn_elastic)");
  static_assert(L::kCoefs > 0 && L::kCoefs <= kLawCoefs, "a law's block fits ContactParams::coef");
  static_assert(L::kKeyCount >= 0 && L::kKeyCount <= kLawKeys, "a law reads at most kLawKeys keys of its own");
  return true;
}

/// The list of the first law of a list alone.
template <class Laws>
struct FirstLawOf;
template <class L0, class... L>
struct FirstLawOf<LawList<L0, L...>> {
  using type = LawList<L0>;
};
template <class Laws>
using FirstLaw = typename FirstLawOf<Laws>::type;

/// Calls f(list) with the list of laws a kernel is compiled for: the first law of Laws alone
/// where every contact set takes it (TableView::first_law: the usual case), else the whole
/// list. Compiled for the whole list, a kernel carries the other laws' code and its choice
/// of law per batch, which cost the first law's contacts registers and instructions
/// (docs/architecture.md, the contact-law interface).
template <class Laws, class F>
CULM_INLINE decltype(auto) with_laws_of(bool first_law, const F& f) {
  if constexpr (Laws::size > 1)
    if (first_law) return f(FirstLaw<Laws>{});
  return f(Laws{});
}

/// Calls f(L{}) for the law L at index `law` of the list (nothing for an index outside);
/// host code (deck reading, tables). The kernels' per-contact choice is force_of_law.
template <class... L, class F>
void visit_law(LawList<L...>, int law, F&& f) {
  int k = 0;
  ((law == k++ ? (f(L{}), 0) : 0), ...);
}
/// Calls f(L{}, K) for every law L of the list, K its index (host code).
template <class... L, class F>
void for_each_law(LawList<L...>, F&& f) {
  int k = 0;
  ((f(L{}, k++)), ...);
}

/// The force of law number `law` (from K on) of the list, with the block sets.coef (a
/// contact set, or a batch's in lanes): the kernels' choice of law, a chain of tests inlined
/// whole (no call per contact).
template <class Laws, int K = 0, class S, class R>
CULM_INLINE Vec3T<R> force_of_law(int law, const S& sets, R Rstar, R mstar, R delta, Vec3T<R> n, Vec3T<R> vrel,
                                  double dt, Vec3T<R>& shear, R& fn_elastic) {
  if constexpr (K + 1 < Laws::size)
    if (law != K) return force_of_law<Laws, K + 1>(law, sets, Rstar, mstar, delta, n, vrel, dt, shear, fn_elastic);
  using L = typename Laws::template at<K>;
  return L::force(L::template params<R>(sets.coef), Rstar, mstar, delta, n, vrel, dt, shear, fn_elastic);
}

/// Each law from K on that some lane of s takes, kept lane by lane in F, the history and the
/// elastic normal force (contact_force's batches of several laws).
template <class Laws, int K = 0, class R>
inline void forces_by_lane(const LaneSets<R>& s, R Rstar, R mstar, R delta, Vec3T<R> n, Vec3T<R> vrel,
                                double dt, const Vec3T<R>& shear_in, Vec3T<R>& F, Vec3T<R>& shear, R& fn_elastic) {
  if constexpr (K < Laws::size) {
    using namespace math;
    using L = typename Laws::template at<K>;
    const auto mine = s.law == R(static_cast<double>(K));
    if (any(mine)) {
      Vec3T<R> sh = shear_in;
      R fe = 0.0;
      const Vec3T<R> Fk = L::force(L::template params<R>(s.coef), Rstar, mstar, delta, n, vrel, dt, sh, fe);
      F = select(mine, Fk, F);
      shear = select(mine, sh, shear);
      fn_elastic = select(mine, fe, fn_elastic);
    }
    forces_by_lane<Laws, K + 1>(s, Rstar, mstar, delta, n, vrel, dt, shear_in, F, shear, fn_elastic);
  }
}

/// The force of W contacts whose sets are s (contact_lanes): the law of their lanes where
/// they share one, else each law some lane takes, kept lane by lane (the history and the
/// elastic normal force likewise), so that each lane computes what its pair alone would.
template <class Laws, class R>
CULM_INLINE Vec3T<R> contact_force(const LaneSets<R>& s, R Rstar, R mstar, R delta, Vec3T<R> n, Vec3T<R> vrel,
                                   double dt, Vec3T<R>& shear, R& fn_elastic) {
  if (s.one_law >= 0)
    return force_of_law<Laws>(s.one_law, s, Rstar, mstar, delta, n, vrel, dt, shear, fn_elastic);
  Vec3T<R> F{};
  const Vec3T<R> shear_in = shear;
  fn_elastic = 0.0;
  forces_by_lane<Laws>(s, Rstar, mstar, delta, n, vrel, dt, shear_in, F, shear, fn_elastic);
  return F;
}

/// The force of one contact with set cp (the walls' contacts, which run one particle at a
/// time).
template <class Laws>
CULM_INLINE Vec3 contact_force(const ContactParams& cp, double Rstar, double mstar, double delta, Vec3 n, Vec3 vrel,
                               double dt, Vec3& shear, double& fn_elastic) {
  return force_of_law<Laws>(cp.law, cp, Rstar, mstar, delta, n, vrel, dt, shear, fn_elastic);
}

}  // namespace culm::kernels
