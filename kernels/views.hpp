#pragma once
/// \file views.hpp
/// Trivially copyable views of the solver's arrays: what the kernels capture. The core
/// owns the arrays (backend::Array) and hands these out.
#include "backends/math.hpp"
#include "kernels/laws/bond_v2.hpp"
#include "kernels/laws/law.hpp"

namespace culm::kernels {
using backend::Index;
using backend::Span;
using math::Quat;
using math::Vec3;

/// Structure-of-arrays particle fields. Capsule axis = body z; hl = half straight length.
struct ParticleView {
  Index n = 0;
  Span<Vec3> x, v, L, w, f, t;
  Span<Quat> q;
  Span<double> mass, radius, hl;
  Span<Vec3> inv_inertia;   ///< body principal inverse moments (1/It, 1/It, 1/Ia)
  Span<Vec3> axis;          ///< world axis R(q) e_z, refreshed by integrate_first (not for spheres, hl = 0, where it enters nothing)
  Span<Vec3> fext;          ///< constant external force (N), added in the gather
  Span<int> type, world;
  Span<unsigned char> frozen;  ///< 1: moves with its given v, w; ignores forces
  bool sphere_orientation = true;   ///< false: a sphere's orientation is not integrated (it enters no force)
  /// Per particle: how far its axis end points have moved from their references (the
  /// square root of start_lanes' value), written by every start; empty: not kept. With
  /// PairView::gap it bounds a pair's distance (pair_range).
  Span<double> moved;
};

/// Candidate pairs (half list, i < j) with their history and per-pair load buffers.
struct PairView {
  Index n = 0;
  Span<int> i, j;
  Span<Vec3> shear;       ///< tangential history (docs/model.md 2)
  Span<Vec3> F, Ti, Tj;   ///< force on i, torque on i, torque on j
  Span<unsigned char> touching;   ///< 1: in contact at the last step (all 1 after a build); 0: loads are zero
  bool capsules = true;           ///< false: every particle is a sphere (hl = 0)
  /// Fewer than half the pairs touched at the last build: the gather looks at the flags
  /// before it reads their loads (kernels/finish.hpp, entry_apart).
  bool sparse = false;
  /// Per pair: its surface gap at the build, less a margin and rounded down (capsules;
  /// empty: not known). Its distance now is at least the gap less both particles' `moved`
  /// (ParticleView): each point of an axis moved at most as far as its farther end, and a
  /// common shift of the references moves no pair. pair_range passes over a batch whose
  /// pairs are apart by that bound and were apart at the last step.
  Span<float> gap;
};

/// Whether the steps pass over what the pairs that are apart need not cost in a large sparse
/// packing (Simulation::pair_bound_from): fewer than half the pairs touched at the last build
/// and the core keeps the particles' displacements. The final pass keeps the displacements at
/// its fused starts (and skips those pairs' loads: kernels/finish.hpp, entry_apart) where this
/// holds, and the pair kernel's bound relies on them where it holds (kernels/pairs.hpp,
/// batch_apart): one condition for both.
CULM_INLINE bool skips_apart(const ParticleView& p, const PairView& c) {
  return c.n > 0 && c.sparse && p.n > 0 && p.moved.n == p.n;
}

/// What a particle's load entry is: its pair as first or second, its bond as first or
/// second (odd kinds: the particle is second, it takes -F and Tj).
enum LoadKind : int { kPairFirst = 0, kPairSecond = 1, kBondFirst = 2, kBondSecond = 3 };

/// Each particle's loads in the fixed order it gathers them (CSR): its pairs as first, its
/// pairs as second (both in pair order), then its bonds (in bond order). One list, so that
/// the gather runs one loop per particle instead of one per kind (with a few loads of each
/// kind the loops' exits, mispredicted, were what the gather cost). An entry is half the
/// byte offset of element m's x component (a multiple of 8: 24 m in an array of Vec3 for a
/// pair or a bond) and, in its low two bits,
/// its LoadKind: 32 bits reach 8 GiB of loads (built by culm::build_load_list).
using LoadEntry = std::uint32_t;
constexpr Index kLoadEntryScale = 2;   ///< byte offset = (entry & ~3) * kLoadEntryScale
CULM_INLINE LoadEntry load_entry(Index byte_offset, LoadKind kind) {
  return static_cast<LoadEntry>(byte_offset / kLoadEntryScale) | static_cast<LoadEntry>(kind);
}
struct IncidenceView {
  Span<Index> off;        ///< n+1: particle k's entries are [off[k], off[k+1])
  Span<LoadEntry> load;   ///< the entries
};

/// Bonds keep their state and loads in blocks of kBondBlock (an array of structures of
/// arrays): each field of a block's bonds side by side, so that a batch of lanes loads and
/// stores a field whole instead of lane by lane. Bond k is slot k % kBondBlock of block
/// k / kBondBlock; a batch of W lanes (W divides kBondBlock, the widest pack) lies in one
/// block. The last block's slots past the bonds are padding, never read as a bond.
constexpr Index kBondBlock = 8;
CULM_INLINE Index bond_blocks(Index n) { return (n + kBondBlock - 1) / kBondBlock; }
/// kBondBlock vectors, component by component.
struct Vec3Block {
  double x[kBondBlock], y[kBondBlock], z[kBondBlock];
  CULM_INLINE Vec3 get(Index s) const { return {x[s], y[s], z[s]}; }
  CULM_INLINE void set(Index s, Vec3 v) { x[s] = v.x; y[s] = v.y; z[s] = v.z; }
};
/// kBondBlock bonds' BondState.
struct BondStateBlock {
  double fn[kBondBlock], mn[kBondBlock];
  Vec3Block ft, mt;
  CULM_INLINE BondState get(Index s) const { return {fn[s], mn[s], ft.get(s), mt.get(s)}; }
  CULM_INLINE void set(Index s, const BondState& b) { fn[s] = b.fn; mn[s] = b.mn; ft.set(s, b.ft); mt.set(s, b.mt); }
};

struct BondView {
  Index n = 0;
  Span<int> i, j, type;
  Span<double> anchor_i, anchor_j;   ///< axial offsets of the anchors (m along body z)
  Span<int> param;            ///< index of each bond's parameter set
  Span<BondParams> sets;      ///< the distinct parameter sets
  Span<BondStateBlock> state;   ///< bond_blocks(n) blocks
  Span<unsigned char> status;
  Span<Vec3> F, Ti, Tj;   ///< force on i (j gets -F), torques on i and on j about their centres (whole blocks)
  Span<double> sqrt_mstar, sqrt_istar;   ///< of each bond's pair, for the dashpot (empty without)
  /// The bonded pairs' contacts (BondOptions::contacts; whole blocks): tangential history,
  /// and 1 where the pair touched at the last step.
  Span<Vec3> contact_shear;
  Span<unsigned char> contact_touching;
  /// The contacts' constants, four a bond in blocks of kBondBlock bonds (contact_const_at):
  /// the two half lengths, R* and m* (reduced_radius_mass; the particles' sizes and masses
  /// do not change).
  Span<double> contact_const;
  /// Whether some bond's anchor lies off its element's centre; without, every anchor is 0
  /// and the kernel reads none of them.
  bool anchored = true;
  /// Whether the bonds have more than one parameter set; without, the kernel reads no
  /// bond's set index (each is 0).
  bool several_sets = true;
};

/// Where BondView::contact_const holds field f (0: hl_i, 1: hl_j, 2: R*, 3: m*) of bond k:
/// each field of a block's bonds side by side, as their state.
CULM_INLINE Index contact_const_at(Index k, int f) {
  return (k / kBondBlock) * (4 * kBondBlock) + f * kBondBlock + k % kBondBlock;
}

/// Prescribed-motion geometry as the kernels see it at the current step.
struct GeomDesc {
  int kind = 0;        ///< its index in kernels::WallKinds: 0 plane, 1 roller (finite cylinder), 2 mesh
  int type = 0;        ///< material index
  Vec3 point;          ///< plane point or roller centre (current); a mesh: the translation of its pose
  Vec3 dir;            ///< plane unit normal or roller unit axis
  double radius = 0;   ///< roller radius
  double half_length = 0;  ///< roller half length
  Vec3 velocity;       ///< current velocity; a mesh: that of its point `centre`
  // a mesh (docs/meshes.md): its triangles in its body frame, world = R(q) body + point
  Quat q;              ///< the rotation of its pose
  Vec3 omega;          ///< its angular velocity (world frame): a point X moves at velocity + omega x (X - centre)
  Vec3 centre;         ///< its reference point (world, current): the torque on it is taken about this point
  Index first = 0;     ///< its triangles are GeomView::tri [first, first + count)
  Index count = 0;
  int moving = 0;      ///< 0: its pose is the identity (body frame = world frame), nothing to transform
};

/// One triangle of a mesh in its mesh's body frame (kernels/triangle.hpp): the vertices v,
/// the unit normal n (v0, v1, v2 counter-clockwise about it), the in-plane unit normals m
/// of its edges pointing inwards (edge k from v[k] to v[(k + 1) % 3]), and tol: the
/// distance within which a point counts as on its boundary (1e-9 of its longest edge and
/// the round-off of its coordinates).
struct MeshTriangle {
  Vec3 v[3];
  Vec3 n;
  Vec3 m[3];
  double tol = 0;
};

/// Geometry candidates, CSR by particle: the wall elements each particle may touch until
/// the next neighbour build (axis segment within the skin: geometry_candidate), each row
/// sorted by wall, then element, two history slots each (a plane has two contact points, a
/// roller one, a triangle two). A plane or a roller is one element; a mesh one per triangle.
struct GeomView {
  int n = 0;           ///< geometries
  Span<GeomDesc> g;
  Span<Index> off;     ///< n_particles + 1: candidates of particle i are [off[i], off[i+1])
  Span<int> geom;      ///< geometry of each candidate
  Span<int> elem;      ///< its element: a mesh's triangle (index among its own); 0 for a plane or a roller
  Span<Vec3> shear;    ///< tangential history: [2 * candidate + contact]
  Span<Vec3> force;    ///< force of the particles of block b on geometry g: [b * n + g]
  Span<MeshTriangle> tri;   ///< the meshes' triangles, mesh after mesh (empty without meshes)
  Span<Vec3> torque;   ///< torque of block b's particles on mesh g about its centre: [b * n + g] (empty without meshes)
  Span<Vec3> load;     ///< force on each candidate's triangle in the last step (its contacts' sum; empty without meshes)
};

/// Particles per block of the geometry sensor sums (fixed, so sums do not depend on threads).
/// Small, so that the blocks split over threads where integrate_first's particles do:
/// each core then finishes the particles it drifted and their data stays in its cache.
constexpr Index kSensorBlock = 64;

/// Contact parameters per (world, type_i, type_j), and the mass/inertia of geometry.
struct TableView {
  int ntypes = 0;
  Span<ContactParams> contact;
  /// The set every candidate pair takes where they all take one (all particles of one type
  /// in one world): read without a lookup per pair; null: looked up pair by pair.
  const ContactParams* uniform = nullptr;
  /// Every set takes the first law of the registry: the pair and bond kernels of the sweep
  /// take their copies compiled for that law alone (with_laws_of, kernels/laws/law.hpp).
  bool first_law = false;
  CULM_INLINE const ContactParams& at(int world, int a, int b) const {
    return contact((static_cast<Index>(world) * ntypes + a) * ntypes + b);
  }
};

}  // namespace culm::kernels
