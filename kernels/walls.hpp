#pragma once
/// \file walls.hpp
/// The geometry interface (docs/architecture.md, adding a wall kind): each kind of wall
/// (a geometry with prescribed motion that particles touch: planes, rollers, triangle
/// meshes) provides
///   - kContacts: the most contact points a body has with one of its elements (its history
///     slots);
///   - for the candidate build (on the host), element by element (a plane or a roller is
///     one element, a mesh one per triangle): elements(G), element_candidate(G, tri, k, x,
///     axis, hl, r, extra): whether a body (axis segment x -+ hl axis, radius r) can come
///     within `extra` of element k; element_box_within(G, tri, k, lo, hi, reach): whether
///     some point of the box [lo, hi] may lie within `reach` of it (conservative: true where
///     in doubt), and element_bounds(G, tri, k, reach, lo, hi): whether it is bounded, and
///     then a box that holds every point within `reach` of it (the candidate search visits
///     only the cells of the grid those allow);
///   - touch(gv, G, g, e, end, body, load): the contacts of a body with its candidates from
///     e on (those of wall g that follow e in the body's row, up to end), each contact's
///     load through `load` (WallLoad: the law of the pair of materials, the history slot,
///     the torques); returns the candidate after them.
/// A plane and a roller are one element each (OneElement: within, candidate, bounds,
/// box_within and contacts of the wall itself); a mesh's contacts are those of its
/// triangles (kernels/triangle.hpp) that one smooth surface gives once (MeshWall).
/// A kind is registered in WallKinds; GeomDesc::kind is its index there. The contacts of a
/// particle with its candidate walls (wall_contacts) take the law of the pair of the
/// particle's and the wall's materials, like any contact.
#include <limits>
#include <tuple>
#include <type_traits>

#include "backends/backend.hpp"
#include "kernels/capsule.hpp"
#include "kernels/laws/law.hpp"
#include "kernels/triangle.hpp"
#include "kernels/views.hpp"

namespace culm::kernels {

/// History slots a wall candidate keeps: the most contacts of any kind with one element
/// (WallKinds::most_contacts).
constexpr int kWallSlots = 2;

/// The body a wall touches: a particle's centre, axis (zero for a sphere), half straight
/// length, radius, and reach r + hl (every point of it lies within reach of the centre).
struct WallBody {
  Vec3 x, axis;
  double hl, r, reach;
};

/// One contact's load on particle i under the law of its contact set (wall_contacts' part
/// of every kind): the history of the slot updated, the torque on i added to T; returns
/// the force on i. add(g, Fg): wall g's force from i, to the block's sensor row and to F.
template <class Laws>
struct WallLoad {
  const ParticleView& p;
  const GeomView& gv;
  const TableView& tab;
  double dt;
  Index i, blk;
  Vec3& F;
  Vec3& T;
  CULM_INLINE const ContactParams& params(int type) const { return tab.at(p.world(i), p.type(i), type); }
  CULM_INLINE Vec3 operator()(const ContactParams& cp, Index slot, Vec3 point, double overlap, Vec3 normal,
                              Vec3 wall_velocity) const {
    using namespace math;
    const Vec3 arm = point - p.x(i);
    const Vec3 vrel = (p.v(i) + cross(p.w(i), arm)) - wall_velocity;
    double fnh = 0;
    Vec3 sh = gv.shear(slot);
    const Vec3 f = contact_force<Laws>(cp, p.radius(i), p.mass(i), overlap, normal, vrel, dt, sh, fnh);
    gv.shear(slot) = sh;
    // rolling friction only where there is any (its norm and division are not free)
    T += cp.mu_r > 0 ? cross(arm, f) + rolling_torque(cp.mu_r, fnh, norm2(arm), p.w(i)) : cross(arm, f);
    return f;
  }
  CULM_INLINE void add(int g, Vec3 Fg) const {
    gv.force(blk * gv.n + g) -= Fg;
    F += Fg;
  }
};

/// The element interface and touch of a kind K that is one element: a plane or a roller
/// (K::within, K::candidate, K::bounds, K::box_within and K::contacts of its wall).
template <class K>
struct OneElement {
  static Index elements(const GeomDesc&) { return 1; }
  static bool element_candidate(const GeomDesc& G, const MeshTriangle*, Index, Vec3 x, Vec3 axis, double hl, double r,
                                double extra) {
    return K::candidate(G, x, axis, hl, r, extra);
  }
  static bool element_bounds(const GeomDesc& G, const MeshTriangle*, Index, double reach, Vec3& lo, Vec3& hi) {
    return K::bounds(G, reach, lo, hi);
  }
  static bool element_box_within(const GeomDesc& G, const MeshTriangle*, Index, Vec3 lo, Vec3 hi, double reach) {
    return K::box_within(G, lo, hi, reach);
  }
  template <class Load>
  CULM_INLINE static Index touch(const GeomView& gv, const GeomDesc& G, int g, Index e, Index, const WallBody& b,
                                 const Load& load) {
    // a candidate is within the skin, not necessarily touching
    if (!K::within(G, b.x, b.reach)) {
      for (int m = 0; m < K::kContacts; ++m) gv.shear(kWallSlots * e + m) = Vec3{0, 0, 0};
      return e + 1;
    }
    const ContactParams& cp = load.params(G.type);
    Vec3 Fg{0, 0, 0};
    Vec3 pts[K::kContacts];
    double ov[K::kContacts] = {};
    Vec3 nrm[K::kContacts];
    const int count = K::contacts(G, b.x, b.axis, b.hl, b.r, pts, ov, nrm);
    for (int m = 0; m < K::kContacts; ++m) {
      const Index slot = kWallSlots * e + m;
      if (m >= count) { gv.shear(slot) = Vec3{0, 0, 0}; continue; }
      Fg += load(cp, slot, pts[m], ov[m], nrm[m], G.velocity);
    }
    load.add(g, Fg);
    return e + 1;
  }
};

/// A plane through G.point with unit normal G.dir pointing to the particles' side. A body
/// behind it (on the other side) counts as near: it is pushed out.
struct PlaneWall : OneElement<PlaneWall> {
  static constexpr int kContacts = 2;   ///< a capsule lying flat touches with both ends
  CULM_INLINE static bool within(const GeomDesc& G, Vec3 x, double reach) {
    using namespace math;
    return !(dot(x - G.point, G.dir) > reach);
  }
  CULM_INLINE static bool candidate(const GeomDesc& G, Vec3 x, Vec3 axis, double hl, double r, double extra) {
    using namespace math;
    if (!within(G, x, r + hl + extra)) return false;
    if (hl == 0) return true;
    const Segment s = capsule_segment(x, axis, hl);
    return !(min(dot(s.P - G.point, G.dir), dot(s.P + s.d - G.point, G.dir)) > r + extra);
  }
  static bool box_within(const GeomDesc& G, Vec3 lo, Vec3 hi, double reach) {
    // the box's lowest point along the normal
    const Vec3 c{G.dir.x > 0 ? lo.x : hi.x, G.dir.y > 0 ? lo.y : hi.y, G.dir.z > 0 ? lo.z : hi.z};
    return !(math::dot(c - G.point, G.dir) > reach);
  }
  static bool bounds(const GeomDesc&, double, Vec3&, Vec3&) { return false; }
  CULM_INLINE static int contacts(const GeomDesc& G, Vec3 x, Vec3 axis, double hl, double r, Vec3* pts, double* ov,
                                  Vec3* nrm) {
    const PlaneContacts pc = plane_contacts(x, axis, hl, r, G.point, G.dir);
    for (int m = 0; m < pc.count; ++m) {
      pts[m] = pc.point[m];
      ov[m] = pc.overlap[m];
      nrm[m] = -G.dir;
    }
    return pc.count;
  }
};

/// A finite cylinder with round ends (a roller): its axis segment G.point -+ G.half_length
/// G.dir, radius G.radius.
struct RollerWall : OneElement<RollerWall> {
  static constexpr int kContacts = 1;
  CULM_INLINE static bool within(const GeomDesc& G, Vec3 x, double reach) {
    using namespace math;
    const Vec3 d = x - G.point;
    const double along = clamp(dot(d, G.dir), -G.half_length, G.half_length);
    const double lim = reach + G.radius;
    return !(norm2(d - along * G.dir) > lim * lim);
  }
  /// For a capsule its axis segment, not only its bounding sphere: the bending sample's
  /// capsules lie along the rollers' sides, and 9 in 10 of the sphere test's candidates did
  /// not touch. Every point of an axis moves at most as far as one of its ends (a convex
  /// combination of their displacements), so these candidates hold under the rule of the
  /// pairs (the ends within a half skin, the geometries too).
  CULM_INLINE static bool candidate(const GeomDesc& G, Vec3 x, Vec3 axis, double hl, double r, double extra) {
    using namespace math;
    if (!within(G, x, r + hl + extra)) return false;
    if (hl == 0) return true;
    const Segment s = capsule_segment(x, axis, hl);
    const Vec3 Q = G.point - G.half_length * G.dir, dq = (2.0 * G.half_length) * G.dir;
    const SegmentParams sp = closest_segment_params(s.P, s.d, Q, dq);
    const double lim = r + G.radius + extra;
    return !(norm2((Q + sp.t * dq) - (s.P + sp.s * s.d)) > lim * lim);
  }
  static bool bounds(const GeomDesc& G, double reach, Vec3& lo, Vec3& hi) {
    const double grow = G.radius + reach;
    for (int a = 0; a < 3; ++a) {
      const double e = G.half_length * (G.dir[a] < 0 ? -G.dir[a] : G.dir[a]);
      lo[a] = G.point[a] - e - grow;
      hi[a] = G.point[a] + e + grow;
    }
    return true;
  }
  static bool box_within(const GeomDesc& G, Vec3 lo, Vec3 hi, double reach) {
    Vec3 blo, bhi;
    bounds(G, reach, blo, bhi);
    for (int a = 0; a < 3; ++a)
      if (hi[a] < blo[a] || lo[a] > bhi[a]) return false;
    return true;
  }
  CULM_INLINE static int contacts(const GeomDesc& G, Vec3 x, Vec3 axis, double hl, double r, Vec3* pts, double* ov,
                                  Vec3* nrm) {
    using namespace math;
    const Segment s = capsule_segment(x, axis, hl);
    const Vec3 Q = G.point - G.half_length * G.dir, dq = (2.0 * G.half_length) * G.dir;
    // segment_contact, with a pair that is apart decided on the squared distance
    const SegmentParams sp = closest_segment_params(s.P, s.d, Q, dq);
    const Vec3 C1 = s.P + sp.s * s.d, C2 = Q + sp.t * dq;
    const double rs = r + G.radius;
    if (!(norm2(C2 - C1) < rs * rs)) return 0;
    const ContactGeom cg = contact_of_closest(C1, C2, s.d, r, dq, G.radius);
    if (!cg.touching) return 0;
    pts[0] = cg.point;
    ov[0] = cg.overlap;
    nrm[0] = cg.normal;
    return 1;
  }
};

/// A triangle mesh (docs/meshes.md): each triangle an element, in the mesh's body frame
/// (world = R(G.q) body + G.point). A body's candidates of one mesh follow one another in
/// its row (sorted by wall, then triangle): touch takes them together, the body moved into
/// the mesh's frame once. Each triangle claims its contacts (triangle_contacts); one on
/// the triangle's boundary is left to another candidate triangle that holds its point too
/// (within tolerance) and comes closer to the body (ties: the lower triangle), so that a
/// face, an edge and a vertex of one smooth surface give one contact. A contact that
/// starts in a step takes the history of one of the same slot that ended in it on a
/// triangle within the body's reach of it: sliding across a seam, the contact and its
/// tangential history go on from triangle to triangle.
struct MeshWall {
  static constexpr int kContacts = 2;
  /// The most contacts of one body with one mesh that start or end in one step with their
  /// history handed over (the others start afresh).
  static constexpr int kHandover = 4;

  static Index elements(const GeomDesc& G) { return G.count; }
  /// Triangle k's vertices in the world frame.
  static void world_vertices(const GeomDesc& G, const MeshTriangle& T, Vec3 w[3]) {
    for (int a = 0; a < 3; ++a) w[a] = G.moving ? math::rotate(G.q, T.v[a]) + G.point : T.v[a];
  }
  static bool element_bounds(const GeomDesc& G, const MeshTriangle* tri, Index k, double reach, Vec3& lo, Vec3& hi) {
    Vec3 w[3];
    world_vertices(G, tri[G.first + k], w);
    for (int a = 0; a < 3; ++a) {
      lo[a] = math::min(w[0][a], math::min(w[1][a], w[2][a])) - reach;
      hi[a] = math::max(w[0][a], math::max(w[1][a], w[2][a])) + reach;
    }
    return true;
  }
  /// The box against the slab of the triangle's plane (its box is the bound).
  static bool element_box_within(const GeomDesc& G, const MeshTriangle* tri, Index k, Vec3 lo, Vec3 hi, double reach) {
    const MeshTriangle& T = tri[G.first + k];
    const Vec3 n = G.moving ? math::rotate(G.q, T.n) : T.n;
    const Vec3 p0 = G.moving ? math::rotate(G.q, T.v[0]) + G.point : T.v[0];
    const Vec3 c0{n.x > 0 ? lo.x : hi.x, n.y > 0 ? lo.y : hi.y, n.z > 0 ? lo.z : hi.z};
    const Vec3 c1{n.x > 0 ? hi.x : lo.x, n.y > 0 ? hi.y : lo.y, n.z > 0 ? hi.z : lo.z};
    return !(math::dot(c0 - p0, n) > reach) && !(math::dot(c1 - p0, n) < -reach);
  }
  static bool element_candidate(const GeomDesc& G, const MeshTriangle* tri, Index k, Vec3 x, Vec3 axis, double hl,
                                double r, double extra) {
    using namespace math;
    const Vec3 xb = G.moving ? rotate_inv(G.q, x - G.point) : x;
    const Vec3 ab = G.moving ? rotate_inv(G.q, axis) : axis;
    const Segment s = capsule_segment(xb, ab, hl);
    return !(segment_triangle_distance(tri[G.first + k], s.P, s.d) > r + extra);
  }

  /// Whether neighbours take over contact m of triangle k (contacts tc) that is not a face
  /// contact: a candidate U of the mesh (e0..e1, not k) that holds its point q (within the
  /// boundary tolerance) and is coplanar with k, where U claims a face or a crossing
  /// contact itself, or an edge contact elsewhere (the plane rule on their plane carries it
  /// on; a coplanar U that claims only the same edge contact, as at a corner of a flat
  /// part, does not), or is nearer than
  /// k to the contact's point of the body's axis (k's point is then not the surface's
  /// nearest to it; ties within 1e-14 r are no nearer).
  CULM_INLINE static bool continued(const GeomView& gv, const MeshTriangle* tri, Index e0, Index e1, int k,
                                    const TriangleContacts& tc, int m, Vec3 xb, Vec3 ab, const WallBody& b) {
    using namespace math;
    if (tc.kind[m] == kFaceContact) return false;
    const MeshTriangle& T = tri[k];
    const double gap = b.r - tc.overlap[m] - 1e-14 * b.r;
    for (Index u = e0; u < e1; ++u) {
      const int ku = gv.elem(u);
      if (ku == k) continue;
      const MeshTriangle& U = tri[ku];
      const double tol = max(near_boundary(U, b.r), near_boundary(T, b.r));
      if (!holds(U, tc.q[m], tol)) continue;
      if (point_triangle_distance2(U, tc.axis[m]) < (gap > 0 ? gap * gap : 0.0)) return true;
      if (dot(U.n, T.n) * dot(U.n, T.n) >= 1.0 - 1e-12) {
        const TriangleContacts tu = triangle_contacts(U, xb, ab, b.hl, b.r);
        for (int j = 0; j < kContacts; ++j)
          if (tu.on[j] && (tu.kind[j] != kEdgeContact || norm2(tu.q[j] - tc.q[m]) > tol * tol)) return true;
      }
    }
    return false;
  }

  /// Whether contact m of triangle k (contacts tc) on k's boundary is left to another
  /// triangle: neighbours carry it on (continued), or another candidate that holds its point
  /// claims a contact at the same point (within the boundary tolerance) that they do not,
  /// with a smaller gap (ties: the lower triangle).
  CULM_INLINE static bool covered(const GeomView& gv, const MeshTriangle* tri, Index e0, Index e1, int k,
                                  const TriangleContacts& tc, int m, Vec3 xb, Vec3 ab, const WallBody& b) {
    using namespace math;
    if (continued(gv, tri, e0, e1, k, tc, m, xb, ab, b)) return true;
    const MeshTriangle& T = tri[k];
    const double gap = b.r - tc.overlap[m];
    for (Index u = e0; u < e1; ++u) {
      const int ku = gv.elem(u);
      if (ku == k) continue;
      const MeshTriangle& U = tri[ku];
      const double tol = max(near_boundary(U, b.r), near_boundary(T, b.r));
      if (!holds(U, tc.q[m], tol)) continue;
      const TriangleContacts tu = triangle_contacts(U, xb, ab, b.hl, b.r);
      for (int j = 0; j < kContacts; ++j) {
        if (!tu.on[j] || norm2(tu.q[j] - tc.q[m]) > tol * tol) continue;
        const double gu = b.r - tu.overlap[j];
        if ((gu < gap || (gu == gap && ku < k)) && !continued(gv, tri, e0, e1, ku, tu, j, xb, ab, b)) return true;
      }
    }
    return false;
  }

  template <class Load>
  CULM_INLINE static Index touch(const GeomView& gv, const GeomDesc& G, int g, Index e0, Index end, const WallBody& b,
                                 const Load& load) {
    using namespace math;
    Index e1 = e0 + 1;
    while (e1 < end && gv.geom(e1) == g) ++e1;
    const MeshTriangle* tri = gv.tri.ptr + G.first;
    // the body in the mesh's frame
    const Vec3 xb = G.moving ? rotate_inv(G.q, b.x - G.point) : b.x;
    const Vec3 ab = G.moving && b.hl != 0 ? rotate_inv(G.q, b.axis) : b.axis;
    const ContactParams& cp = load.params(G.type);
    Vec3 Fg{0, 0, 0}, Tw{0, 0, 0};
    bool touched = false;
    // one contact's load, in the world frame; the force on the particle
    const auto apply = [&](Index slot, Vec3 pb, double ov, Vec3 nb) {
      const Vec3 pt = G.moving ? rotate(G.q, pb) + G.point : pb;
      const Vec3 nrm = G.moving ? rotate(G.q, nb) : nb;
      const Vec3 vw = G.moving ? G.velocity + cross(G.omega, pt - G.centre) : G.velocity;
      const Vec3 f = load(cp, slot, pt, ov, nrm, vw);
      Fg += f;
      Tw -= cross(pt - G.centre, f);
      touched = true;
      return f;
    };
    // the contacts that start in this step (their history zero) and those that end
    struct Start { Index e, slot; int m; Vec3 q, point, normal; double overlap; };
    struct End { Index e; int m; Vec3 h; bool taken; };
    Start starts[kHandover];
    End ends[kHandover];
    int ns = 0, ne = 0;
    for (Index e = e0; e < e1; ++e) {
      const int k = gv.elem(e);
      const MeshTriangle& T = tri[k];
      TriangleContacts tc;
      // a candidate is within the skin, not necessarily touching: its plane first
      if (!(fabs(dot(xb - T.v[0], T.n)) > b.reach)) tc = triangle_contacts(T, xb, ab, b.hl, b.r);
      Vec3 on_e{0, 0, 0};
      for (int m = 0; m < kContacts; ++m) {
        const Index slot = kWallSlots * e + m;
        const Vec3 h = gv.shear(slot);
        const bool is_new = h.x == 0 && h.y == 0 && h.z == 0;
        if (!tc.on[m] || (tc.boundary[m] && covered(gv, tri, e0, e1, k, tc, m, xb, ab, b))) {
          if (!is_new && ne < kHandover) ends[ne++] = End{e, m, h, false};
          gv.shear(slot) = Vec3{0, 0, 0};
          continue;
        }
        if (is_new && ns < kHandover) {
          starts[ns++] = Start{e, slot, m, tc.q[m], tc.point[m], tc.normal[m], tc.overlap[m]};
          continue;
        }
        on_e -= apply(slot, tc.point[m], tc.overlap[m], tc.normal[m]);
      }
      gv.load(e) = on_e;
    }
    // the new contacts, each with the history of one that ended near it in the same slot
    const double near = 2.0 * b.hl + b.r;
    for (int a = 0; a < ns; ++a) {
      const Start& st = starts[a];
      for (int c = 0; c < ne; ++c) {
        End& en = ends[c];
        if (en.taken || en.m != st.m || point_triangle_distance2(tri[gv.elem(en.e)], st.q) > near * near) continue;
        gv.shear(st.slot) = en.h;
        en.taken = true;
        break;
      }
      gv.load(st.e) -= apply(st.slot, st.point, st.overlap, st.normal);
    }
    if (touched) {
      load.add(g, Fg);
      gv.torque(load.blk * gv.n + g) += Tw;
    }
    return e1;
  }
};

/// The wall kinds, GeomDesc::kind their index.
template <class... K>
struct WallKindList {
  static constexpr int size = sizeof...(K);
  template <int I>
  using at = std::tuple_element_t<I, std::tuple<K...>>;
  static constexpr int most_contacts = [] {
    int m = 0;
    ((m = K::kContacts > m ? K::kContacts : m), ...);
    return m;
  }();
};
using WallKinds = WallKindList<PlaneWall, RollerWall, MeshWall>;
static_assert(kWallSlots == WallKinds::most_contacts, "a candidate's history slots: the most contacts of any kind");

/// Calls f(K{}) for the kind K of G (host code: the candidate search).
template <class... K, class F>
void visit_wall(WallKindList<K...>, int kind, F&& f) {
  int k = 0;
  ((kind == k++ ? (f(K{}), 0) : 0), ...);
}
template <class F>
void visit_wall(const GeomDesc& G, F&& f) {
  visit_wall(WallKinds{}, G.kind, f);
}

/// Whether a body whose points lie within `reach` of x can touch G, a plane or a roller
/// (its kind's within, from kind I on; false for a mesh, whose triangles touch: MeshWall).
template <int I = 0>
CULM_INLINE bool geometry_within(const GeomDesc& G, Vec3 x, double reach) {
  using K = WallKinds::at<I>;
  if constexpr (I + 1 < WallKinds::size)
    if (G.kind != I) return geometry_within<I + 1>(G, x, reach);
  if constexpr (std::is_base_of_v<OneElement<K>, K>) return K::within(G, x, reach);
  else return false;
}
/// The candidate build's test of a plane or a roller (its kind's candidate, from kind I on;
/// false for a mesh, whose triangles are tested one by one: MeshWall::element_candidate).
template <int I = 0>
CULM_INLINE bool geometry_candidate(const GeomDesc& G, Vec3 x, Vec3 axis, double hl, double r, double extra) {
  using K = WallKinds::at<I>;
  if constexpr (I + 1 < WallKinds::size)
    if (G.kind != I) return geometry_candidate<I + 1>(G, x, axis, hl, r, extra);
  if constexpr (std::is_base_of_v<OneElement<K>, K>) return K::candidate(G, x, axis, hl, r, extra);
  else return false;
}

/// The contacts of a body with its candidates of wall g from e on (G's kind's touch, from
/// kind I on); returns the candidate after them.
template <int I = 0, class Load>
CULM_INLINE Index wall_touch(const GeomView& gv, const GeomDesc& G, int g, Index e, Index end, const WallBody& b,
                             const Load& load) {
  if constexpr (I + 1 < WallKinds::size)
    if (G.kind != I) return wall_touch<I + 1>(gv, G, g, e, end, b, load);
  return WallKinds::at<I>::touch(gv, G, g, e, end, b, load);
}

/// Step 6: particle i against its candidate walls, each contact under the law of the pair
/// of i's and the wall's materials (Laws: the registered list): the load on i in F, T, the
/// load on each wall subtracted from the block's sensor row. A wall is flat and immovable
/// for the law: R* = r, m* = m (docs/model.md 5.2).
template <class Laws>
CULM_INLINE void wall_contacts(const ParticleView& p, const GeomView& gv, const TableView& tab, double dt, Index i,
                               Index blk, Vec3& F, Vec3& T) {
  F = Vec3{0, 0, 0};
  T = Vec3{0, 0, 0};
  // a sphere's axis enters only scaled by hl = 0 (start_lanes does not keep it up to
  // date): not read, its cache line is not loaded for nothing
  const WallBody b{p.x(i), p.hl(i) != 0 ? p.axis(i) : Vec3{0, 0, 0}, p.hl(i), p.radius(i), p.radius(i) + p.hl(i)};
  const WallLoad<Laws> load{p, gv, tab, dt, i, blk, F, T};
  const Index end = gv.off(i + 1);
  for (Index e = gv.off(i); e < end;) {
    const int g = gv.geom(e);
    const GeomDesc& G = gv.g(g);
    e = wall_touch(gv, G, g, e, end, b, load);
  }
}

/// wall_contacts as a call of its own: the walls' code, of every kind and law, kept out of
/// the final pass that calls it for the few particles with wall candidates.
template <class Laws>
CULM_OUTLINE void wall_contacts_outline(const ParticleView& p, const GeomView& gv, const TableView& tab, double dt,
                                        Index i, Index blk, Vec3& F, Vec3& T) {
  wall_contacts<Laws>(p, gv, tab, dt, i, blk, F, T);
}

}  // namespace culm::kernels
