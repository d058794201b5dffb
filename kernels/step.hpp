#pragma once
/// \file step.hpp
/// The iteration patterns of one time step (DESIGN.md, One time step), each written once
/// over a view and parameterised by its law: integration over particles, contacts over
/// candidate pairs, bonds over bonds, the gather that sums every particle's pair and bond
/// loads in a fixed order (no atomics: results do not depend on the thread count), and
/// geometry contacts over particles, which add their loads last.
#include "backends/backend.hpp"
#include "kernels/capsule.hpp"
#include "kernels/integrator.hpp"
#include "kernels/views.hpp"

namespace culm::kernels {

enum class Scheme { Verlet, Euler };

CULM_INLINE Vec3 particle_axis(Quat q) { return math::rotate(q, Vec3{0, 0, 1}); }

/// Step 1: first half kick and drift (Verlet) or drift (Euler). Returns the largest
/// squared displacement of a capsule's axis end points since tip_ref (2 per particle, at
/// the last neighbour build): every point of the axis moved at most that much.
inline double integrate_first(const ParticleView& p, Span<Vec3> tip_ref, double dt, Scheme scheme) {
  double maxd2 = 0;
  backend::parallel_reduce("culm::integrate_first", p.n, CULM_LAMBDA(Index k, double& m) {
    using namespace math;
    if (p.frozen(k)) {
      p.x(k) += dt * p.v(k);
      p.q(k) = advance_quat(p.q(k), p.w(k), 0.5 * dt);
    } else if (scheme == Scheme::Verlet) {
      const double h = 0.5 * dt / p.mass(k);
      p.v(k) += h * p.f(k);
      p.L(k) += (0.5 * dt) * p.t(k);
      p.x(k) += dt * p.v(k);
      const Vec3 ii = p.inv_inertia(k);
      if (ii.x == ii.z) {
        // isotropic body (a sphere): omega = L / I does not depend on the orientation
        p.w(k) = ii.x * p.L(k);
        p.q(k) = advance_quat(p.q(k), p.w(k), 0.5 * dt);
      } else {
        p.q(k) = richardson(p.q(k), p.L(k), ii, dt);
        p.w(k) = omega_from_angmom(p.q(k), p.L(k), ii);
      }
    } else {
      p.x(k) += dt * p.v(k);
      p.q(k) = advance_quat(p.q(k), p.w(k), 0.5 * dt);
    }
    const Vec3 ax = particle_axis(p.q(k));
    p.axis(k) = ax;
    const Vec3 a = p.hl(k) * ax;
    const double d2 = max(norm2(p.x(k) - a - tip_ref(2 * k)), norm2(p.x(k) + a - tip_ref(2 * k + 1)));
    if (d2 > m) m = d2;
  }, backend::Max<double>(maxd2));
  return maxd2;
}

/// Step 7: second half kick (Verlet) or kick (Euler), new angular velocity. Returns
/// 1 + the largest index of a particle whose state is not finite or whose speed exceeds
/// vmax (0 when all are fine).
inline Index integrate_second(const ParticleView& p, double dt, Scheme scheme, double vmax) {
  Index bad = 0;
  const double vmax2 = vmax * vmax;
  backend::parallel_reduce("culm::integrate_second", p.n, CULM_LAMBDA(Index k, Index& b) {
    using namespace math;
    if (!p.frozen(k)) {
      const double h = (scheme == Scheme::Verlet ? 0.5 : 1.0) * dt;
      p.v(k) += (h / p.mass(k)) * p.f(k);
      p.L(k) += h * p.t(k);
      p.w(k) = omega_from_angmom(p.q(k), p.L(k), p.inv_inertia(k));
    }
    const double v2 = norm2(p.v(k));
    const double s = v2 + norm2(p.x(k)) + norm2(p.w(k));
    if (!(v2 <= vmax2) || !(s == s) || s > 1e300) { if (k + 1 > b) b = k + 1; }
  }, backend::Max<Index>(bad));
  return bad;
}

/// Step 3: capsule-capsule contacts over candidate pairs with the law's force.
template <class Law>
void compute_pair_contacts(const ParticleView& p, const PairView& c, const TableView& tab, double dt) {
  backend::parallel_for("culm::pair_contacts", c.n, CULM_LAMBDA(Index k) {
    using namespace math;
    const int i = c.i(k), j = c.j(k);
    const double ri = p.radius(i), rj = p.radius(j);
    ContactGeom g;
    if (p.hl(i) == 0 && p.hl(j) == 0) {
      // sphere-sphere: the axis points are the centres
      const Vec3 D = p.x(j) - p.x(i);
      const double d2 = norm2(D), rs = ri + rj;
      if (d2 >= rs * rs) g.touching = false;
      else {
        const double dist = sqrt(d2);
        g.distance = dist;
        g.overlap = rs - dist;
        g.normal = dist > 0 ? D / dist : Vec3{0, 0, 1};
        g.point = p.x(i) + (ri - 0.5 * g.overlap) * g.normal;
        g.touching = true;
      }
    } else {
      const Segment si = capsule_segment(p.x(i), p.axis(i), p.hl(i));
      const Segment sj = capsule_segment(p.x(j), p.axis(j), p.hl(j));
      g = segment_contact(si.P, si.d, ri, sj.P, sj.d, rj);
    }
    if (!g.touching) {
      c.shear(k) = Vec3{0, 0, 0};
      c.touching(k) = 0;
      c.F(k) = Vec3{0, 0, 0}; c.Ti(k) = Vec3{0, 0, 0}; c.Tj(k) = Vec3{0, 0, 0};
      return;
    }
    c.touching(k) = 1;
    const ContactParams& cp = tab.at(p.world(i), p.type(i), p.type(j));
    const Vec3 ri_arm = g.point - p.x(i), rj_arm = g.point - p.x(j);
    const Vec3 vrel = (p.v(i) + cross(p.w(i), ri_arm)) - (p.v(j) + cross(p.w(j), rj_arm));
    const double Rstar = ri * rj / (ri + rj);
    const double mstar = p.mass(i) * p.mass(j) / (p.mass(i) + p.mass(j));
    double fnh = 0;
    Vec3 sh = c.shear(k);
    const Vec3 F = Law::force(cp, Rstar, mstar, g.overlap, g.normal, vrel, dt, sh, fnh);
    c.shear(k) = sh;
    c.F(k) = F;
    c.Ti(k) = cross(ri_arm, F) + Law::rolling_torque(cp.mu_r, fnh, norm(ri_arm), p.w(i));
    c.Tj(k) = cross(rj_arm, -F) + Law::rolling_torque(cp.mu_r, fnh, norm(rj_arm), p.w(j));
  });
}

/// Step 6 (after the gather): each particle against every geometry (planes and rollers),
/// loads added to the particle's gathered force and torque, and the per-geometry sensor
/// buffer. Adding last is the gather's own order (pairs, bonds, then geometry), with no
/// per-particle geometry buffer and no second pass.
template <class Law>
void compute_geometry_contacts(const ParticleView& p, const GeomView& gv, const TableView& tab,
                               double dt) {
  // One work item per block of particles: each block sums its particles' forces on each
  // geometry in a fixed order (the sensor), with no per-particle x geometry buffer.
  const Index nb = (p.n + kSensorBlock - 1) / kSensorBlock;
  backend::parallel_for("culm::geometry_contacts", nb, CULM_LAMBDA(Index blk) {
    using namespace math;
    for (int g = 0; g < gv.n; ++g) gv.force(blk * gv.n + g) = Vec3{0, 0, 0};
    const Index iend = min((blk + 1) * kSensorBlock, p.n);
    for (Index i = blk * kSensorBlock; i < iend; ++i) {
    Vec3 F{0, 0, 0}, T{0, 0, 0};
    const Vec3 axis = p.axis(i);
    const double r = p.radius(i);
    for (int g = 0; g < gv.n; ++g) {
      const GeomDesc& G = gv.g(g);
      // bounding-sphere test first: most particles are far from most geometries
      const double reach = r + p.hl(i);
      if (G.kind == 0) {
        if (dot(p.x(i) - G.point, G.dir) > reach) {
          gv.shear(i * gv.slots + G.slot) = Vec3{0, 0, 0};
          gv.shear(i * gv.slots + G.slot + 1) = Vec3{0, 0, 0};
          continue;
        }
      } else {
        const Vec3 d = p.x(i) - G.point;
        const double along = clamp(dot(d, G.dir), -G.half_length, G.half_length);
        const double lim = reach + G.radius;
        if (norm2(d - along * G.dir) > lim * lim) {
          gv.shear(i * gv.slots + G.slot) = Vec3{0, 0, 0};
          continue;
        }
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
        const Vec3 Q = G.point - G.half_length * G.dir;
        const ContactGeom cg = segment_contact(s.P, s.d, r, Q, (2.0 * G.half_length) * G.dir, G.radius);
        if (cg.touching) { count = 1; pts[0] = cg.point; ov[0] = cg.overlap; nrm[0] = cg.normal; }
      }
      const int nslots = G.kind == 0 ? 2 : 1;
      for (int m = 0; m < nslots; ++m) {
        const Index slot = i * gv.slots + G.slot + m;
        if (m >= count) { gv.shear(slot) = Vec3{0, 0, 0}; continue; }
        const Vec3 arm = pts[m] - p.x(i);
        const Vec3 vrel = (p.v(i) + cross(p.w(i), arm)) - G.velocity;
        double fnh = 0;
        Vec3 sh = gv.shear(slot);
        // Geometry is flat and immovable for the contact law: R* = r, m* = m (SPEC 5.2).
        const Vec3 f = Law::force(cp, r, p.mass(i), ov[m], nrm[m], vrel, dt, sh, fnh);
        gv.shear(slot) = sh;
        Fg += f;
        T += cross(arm, f) + Law::rolling_torque(cp.mu_r, fnh, norm(arm), p.w(i));
      }
      gv.force(blk * gv.n + g) -= Fg;
      F += Fg;
    }
    p.f(i) += F;
    p.t(i) += T;
    }
  });
}

struct BondOptions {
  bool moment_feedback = true;
  double damping = 0;
};

/// Step 5: the incremental bond update and failure check over intact bonds.
template <class Law>
void compute_bonds(const ParticleView& p, const BondView& b, double dt, BondOptions opt) {
  backend::parallel_for("culm::bonds", b.n, CULM_LAMBDA(Index k) {
    if (b.status(k) != kBondIntact) return;
    const int i = b.i(k), j = b.j(k);
    const BondGeom g = bond_geometry(p.x(i), p.axis(i), b.anchor_i(k), p.radius(i),
                                     p.x(j), p.axis(j), b.anchor_j(k), p.radius(j));
    const double mstar = p.mass(i) * p.mass(j) / (p.mass(i) + p.mass(j));
    const double Ii = 1.0 / p.inv_inertia(i).x, Ij = 1.0 / p.inv_inertia(j).x;
    const double istar = Ii * Ij / (Ii + Ij);
    BondLoads out;
    double sigma = 0, tau = 0;
    BondState s = b.state(k);
    const unsigned char st = Law::update(b.sets(b.param(k)), s, g, p.x(i), p.v(i), p.w(i), p.x(j), p.v(j),
                                         p.w(j), dt, opt.moment_feedback, opt.damping, mstar, istar,
                                         out, sigma, tau);
    if (st != kBondIntact) {
      b.status(k) = st;
      b.F(k) = Vec3{0, 0, 0}; b.Ti(k) = Vec3{0, 0, 0};
      return;
    }
    b.state(k) = s;
    b.F(k) = out.force_i; b.Ti(k) = out.torque_i;
  });
}

/// Step 5b: each particle sums gravity and its external force, its pairs (as first, then as
/// second) and its bonds, always in the same order; the geometry loads follow (step 6).
inline void gather(const ParticleView& p, const PairView& c, const BondView& b, const IncidenceView& inc,
                   Vec3 gravity) {
  backend::parallel_for("culm::gather", p.n, CULM_LAMBDA(Index k) {
    Vec3 F = p.mass(k) * gravity + p.fext(k);
    Vec3 T{0, 0, 0};
    for (Index e = inc.pair_off(k); e < inc.pair_off(k + 1); ++e) { F += c.F(e); T += c.Ti(e); }
    for (Index e = inc.rev_off(k); e < inc.rev_off(k + 1); ++e) {
      const Index m = inc.rev_pair(e);
      F -= c.F(m); T += c.Tj(m);
    }
    for (Index e = inc.bond_off(k); e < inc.bond_off(k + 1); ++e) {
      const Index m = inc.bond_idx(e);
      // j's torque from i's: T_i + T_j = (c - x_i) x F + (c - x_j) x (-F) = (x_j - x_i) x F,
      // the moments cancelling, so the bond stores one torque
      if (b.i(m) == k) { F += b.F(m); T += b.Ti(m); }
      else { F -= b.F(m); T += math::cross(p.x(k) - p.x(b.i(m)), b.F(m)) - b.Ti(m); }
    }
    p.f(k) = F;
    p.t(k) = T;
  });
}

}  // namespace culm::kernels
