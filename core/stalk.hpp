#pragma once
/// \file stalk.hpp
/// The stalk structure model (docs/model.md 1.2, 6 step 1, A9, A10): rings of 12 sphero-cylinders
/// flush on a circle, hollow (internode, type A) or filled (node ring, type B, plus one
/// centre element, type C), each element 10 mm tip to tip; rings at any position and
/// orientation; the whole-stalk pattern and the paper's 11-ring samples.
#include <vector>

#include "core/simulation.hpp"

namespace culm {

struct StalkGeometry {
  int elements_per_ring = 12;
  double internode_radius = 0.77e-3;   ///< type A
  double node_radius = 0.79e-3;        ///< type B
  double element_length = 10e-3;      ///< tip to tip
  int internode_type = 0, node_type = 1;  ///< material indices
  /// Centre radius of the ring of radius r: exact tangency of neighbours, r / sin(pi/n).
  double ring_radius(double r) const;
  /// Centre element radius: fills the node ring exactly, R_c - r_B.
  double centre_radius() const;
};

struct RingSpec {
  bool filled = false;     ///< node ring (B) with centre element (C)
  Vec3 center;             ///< ring centre
  Vec3 axis{1, 0, 0};      ///< stalk axis (element axes are parallel to it)
  double phi0 = 0;         ///< angle of the first element about the axis (rad), from the reference direction
  double scale = 1;        ///< factor on the element radii (a tapered stalk's ring)
  /// The reference direction the angles start from, projected normal to the axis; zero:
  /// the direction closest to +z (a curved stalk passes its own frame from ring to ring).
  Vec3 ref;
};

/// Adds one ring; returns the indices of its elements (centre element last).
std::vector<int> add_ring(Simulation& sim, const StalkGeometry& g, const RingSpec& ring, int world = 0);

/// Rings of a stalk starting at `origin` along `axis`: ring k at origin + k L axis; ring k is
/// filled when (k - first_node) is a multiple of `period` (the whole stalk: period 16 =
/// 15 hollow rings, then 1 filled ring).
std::vector<RingSpec> stalk_rings(int count, Vec3 origin, Vec3 axis, double element_length, int period,
                                  int first_node, double phi0);

/// The paper's virtual sample: `rings` rings centred on the origin along x, the filled ring
/// at index node_index (-1: none).
std::vector<RingSpec> sample_rings(int rings, int node_index, double element_length, double phi0);

/// A whole stalk or a piece cut from one (docs/bales.md 1): `rings` rings from ring `offset`
/// of a whole stalk of `stalk_rings` rings, whose ring k (counted from the base, 0) is a node
/// ring when (k + 1) is a multiple of node_spacing (16: 15 hollow rings, then 1 filled; 0:
/// no nodes). Diameters and bond stiffnesses fall linearly from the base to the tip of the
/// whole stalk, to (1 - taper) and (1 - stiffness_taper) of the base's at its last ring.
struct StalkPiece {
  int rings = 1, offset = 0, stalk_rings = 1;
  int node_spacing = 16;
  double taper = 0, stiffness_taper = 0;
  double curvature = 0;   ///< of the axis (1/m): an arc in the plane of the pose's tangent and normal
  bool filled(int k) const;             ///< ring k of the piece
  double fraction(int k) const;         ///< ring k's place from base (0) to tip (1) of the whole stalk
  double diameter_scale(int k) const { return 1.0 - taper * fraction(k); }
  double stiffness_scale(int k) const { return 1.0 - stiffness_taper * fraction(k); }
};

/// Where a piece lies: the middle of its axis, the axis direction there (base to tip), the
/// normal towards which it bends (normal to the tangent), and the ring angle phi0.
struct StalkPose {
  Vec3 center, tangent{1, 0, 0}, normal{0, 0, 1};
  double phi0 = 0;
};

/// Ring k of a piece in a pose: its centre, axis and reference direction. The axis is an
/// arc of the piece's curvature through the centre (a straight line at curvature 0), ring
/// k at arc length (k - (rings - 1) / 2) element_length from the middle.
RingSpec piece_ring(const StalkPiece& piece, const StalkPose& pose, double element_length, int k);

/// Adds the piece's rings (element radii scaled by the taper) and sets each new element's
/// sim.bond_group to `group` and sim.bond_scale to its ring's stiffness scale, so that
/// create_bonds_by_contact bonds the piece within itself only. Returns the elements added.
Index add_piece(Simulation& sim, const StalkGeometry& g, const StalkPiece& piece, const StalkPose& pose, int group,
                int world = 0);

/// The piece's elements, mass (kg) and element volume (m3), without building it.
struct PieceSize {
  Index elements = 0;
  double mass = 0, volume = 0;
};
PieceSize piece_size(const StalkGeometry& g, const StalkPiece& piece, double internode_density, double node_density);

}  // namespace culm
