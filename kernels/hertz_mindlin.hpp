#pragma once
/// \file hertz_mindlin.hpp
/// Hertz-Mindlin (no slip) with Tsuji restitution damping, tangential history with the
/// Coulomb limit (LIGGGHTS conventions, SPEC 2), and EDEM's standard rolling friction
/// (SPEC 2.1). Stateless: parameters in, forces out; the history lives with the caller.
#include "backends/math.hpp"

namespace culm::kernels {
using math::Vec3;

/// Per type-pair contact parameters, derived once from the materials.
struct ContactParams {
  double Estar = 0;   ///< 1/E* = (1-nu_i^2)/E_i + (1-nu_j^2)/E_j
  double Gstar = 0;   ///< 1/G* = 2(2-nu_i)(1+nu_i)/E_i + 2(2-nu_j)(1+nu_j)/E_j
  double beta = 0;    ///< ln e / sqrt(ln^2 e + pi^2), <= 0
  double mu_s = 0;    ///< static (Coulomb) friction
  double mu_r = 0;    ///< rolling friction
  double kt_kn = 0;   ///< sqrt(St / Sn) = sqrt(4 G* / E*): the tangential damping from the normal one
};

/// The parameters of a pair from E*, G*, restitution beta and the friction coefficients.
CULM_INLINE ContactParams make_contact_params(double Estar, double Gstar, double beta, double mu_s, double mu_r) {
  ContactParams p;
  p.Estar = Estar; p.Gstar = Gstar; p.beta = beta; p.mu_s = mu_s; p.mu_r = mu_r;
  p.kt_kn = Estar > 0 ? math::sqrt(4.0 * Gstar / Estar) : 0.0;
  return p;
}

/// beta of Tsuji et al. for restitution e in (0, 1].
CULM_INLINE double restitution_beta(double e) {
  using namespace math;
  const double l = log(e);
  return l / sqrt(l * l + pi * pi);
}

/// The parameters the law reads, over a real type R: double, or a pack of several pairs'
/// (pack.hpp).
template <class R>
struct ContactLawParams {
  R Estar = 0, Gstar = 0, beta = 0, mu_s = 0, kt_kn = 0;
};
CULM_INLINE ContactLawParams<double> law_params(const ContactParams& p) {
  return {p.Estar, p.Gstar, p.beta, p.mu_s, p.kt_kn};
}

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

struct HertzMindlinLaw {
  /// Hertz elastic normal force 4/3 E* sqrt(R*) delta^1.5.
  CULM_INLINE static double normal_elastic(double Estar, double Rstar, double delta) {
    using namespace math;
    return (4.0 / 3.0) * Estar * sqrt(Rstar) * delta * sqrt(delta);
  }

  /// Force on body i at a contact with unit normal n (i -> j), overlap delta > 0,
  /// contact-point relative velocity vrel = v_i - v_j, updating the shear history.
  /// Returns the force on i; fn_hertz receives |elastic normal force| (for rolling friction).
  CULM_INLINE static Vec3 force(const ContactParams& p, double Rstar, double mstar, double delta, Vec3 n,
                                Vec3 vrel, double dt, Vec3& shear, double& fn_hertz) {
    return force(law_params(p), Rstar, mstar, delta, n, vrel, dt, shear, fn_hertz);
  }
  /// The same for R = double or for the lanes of a pack (each lane as the scalar law).
  template <class R>
  CULM_INLINE static math::Vec3T<R> force(const ContactLawParams<R>& p, R Rstar, R mstar, R delta,
                                          math::Vec3T<R> n, math::Vec3T<R> vrel, double dt,
                                          math::Vec3T<R>& shear, R& fn_hertz) {
    using namespace math;
    using V = Vec3T<R>;
    const R sqrt_rd = sqrt(Rstar * delta);
    const R Sn = 2.0 * p.Estar * sqrt_rd;
    const R St = 8.0 * p.Gstar * sqrt_rd;
    const R damp = (-2.0 * 0.9128709291752769) * p.beta;  // 2 sqrt(5/6) |beta|
    const R vn = dot(vrel, n);                           // > 0 approaching
    const R fe = (2.0 / 3.0) * Sn * delta;                // = 4/3 E* sqrt(R*) delta^1.5
    const R dn = damp * sqrt(Sn * mstar);                 // normal damping coefficient
    const R fn = fe + dn * vn;                            // repulsive > 0
    fn_hertz = fe;
    const V vt = vrel - vn * n;
    shear += dt * vt;
    shear -= dot(shear, n) * n;
    const V ft_el = -St * shear;
    const R ft2 = norm2(ft_el), lim = p.mu_s * fabs(fn);
    const auto slip = ft2 > lim * lim;
    V ft = ft_el - (dn * p.kt_kn) * vt;                     // damp sqrt(St m*)
    if (any(slip)) {
      // Coulomb limit: the elastic force scaled back to mu_s |fn|, the history with it
      const V ft_slip = (lim / sqrt(ft2)) * ft_el;
      ft = select(slip, ft_slip, ft);
      shear = select(slip, select(St > R(0), (-1.0 / St) * ft_slip, V{}), shear);
    }
    return ft - fn * n;
  }

  /// EDEM standard rolling friction on one body: -mu_r Fn R_i omega_hat_i, with arm2 = R_i^2
  /// (R_i / |omega| as one root of R_i^2 / |omega|^2); zero where omega or mu_r is (for one
  /// body, R = double, or in the lanes of a pack).
  template <class R>
  CULM_INLINE static math::Vec3T<R> rolling_torque(R mu_r, R fn_hertz, R arm2, math::Vec3T<R> omega) {
    using namespace math;
    const R w2 = norm2(omega);
    return select((!(w2 < R(1e-24))) & (!(mu_r <= R(0))), (-mu_r * fn_hertz * sqrt(arm2 / w2)) * omega,
                  Vec3T<R>{});
  }
};

}  // namespace culm::kernels
