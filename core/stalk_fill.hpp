#pragma once
/// \file stalk_fill.hpp
/// The `[[stalk_fill]]` packing generator of scene decks (docs/bales.md 2): whole or chopped
/// stalks (core/stalk.hpp) placed into a box or a cylinder without overlap, with an
/// orientation distribution, until a count, a mass or a solid fraction is reached. The
/// placement is random sequential insertion of each stalk's envelope (a chain of one
/// capsule per ring, the ring's outer radius), tested against the stalks already placed
/// through a cell grid; planar fills are laid in layers, each filled by insertion until it
/// takes no more. One thread places every stalk from the seed, so that the fill is the same
/// at any thread count and on every backend.
#include <cstdint>
#include <memory>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "core/deck.hpp"
#include "core/simulation.hpp"
#include "core/stalk.hpp"

namespace culm {

/// A length distribution (m): fixed, uniform in [min, max], or a table of lengths with
/// relative weights (a length is drawn with the probability of its weight).
struct LengthDistribution {
  enum Kind { Fixed, Uniform, Table } kind = Fixed;
  double value = 0, min = 0, max = 0;
  std::vector<std::pair<double, double>> table;   ///< (length, weight)
  double draw(std::mt19937_64& rng) const;
  double mean() const;
  double smallest() const;   ///< of the lengths drawn
  double largest() const;
};

/// The inside of a closed triangle mesh (an STL file) as a fill's region: its triangles,
/// the volume they enclose and their bounding box.
struct RegionMesh {
  std::vector<kernels::MeshTriangle> triangles;
  std::vector<Vec3> tri_lo, tri_hi;   ///< each triangle's bounding box
  double volume = 0;
  Vec3 lo, hi;
  /// Whether y lies inside: the winding number of the surface about y (the sum of the
  /// triangles' solid angles over 4 pi) is +-1 inside and 0 outside, for either orientation.
  bool inside(Vec3 y) const;
  /// Whether segment P + s d (s in [0, 1]) keeps at least `margin` from every triangle
  /// (those whose boxes lie farther are not measured).
  bool clear_of(Vec3 P, Vec3 d, double margin) const;
};

/// The region a fill goes into: a box [lo, hi], a cylinder about `axis` through `center`
/// (the middle of its axis) of `radius` and `length`, or the inside of a closed mesh.
struct FillRegion {
  enum Kind { Box, Cylinder, Mesh } kind = Box;
  Vec3 lo, hi;
  Vec3 center, axis{0, 0, 1};
  double radius = 0, length = 0;
  std::shared_ptr<const RegionMesh> mesh;
  double volume() const;
  /// Whether the point lies inside with `margin` to the boundary.
  bool contains(Vec3 p, double margin) const;
  /// Whether the segment from a to b lies inside with `margin` to the boundary: both ends,
  /// for the convex box and cylinder; for a mesh, which need not be convex, one end inside
  /// and the whole segment at least `margin` from the surface.
  bool contains_segment(Vec3 a, Vec3 b, double margin) const;
  void bounds(Vec3& lo, Vec3& hi) const;   ///< bounding box
};

struct StalkFillSpec {
  std::string key;                  ///< "stalk_fill[N]", for messages
  StalkGeometry geometry;
  StalkPiece stalk;                 ///< node_spacing, taper, stiffness_taper, curvature (rings set per stalk)
  LengthDistribution length;        ///< of the whole stalks
  bool chopped = false;
  LengthDistribution pieces;        ///< of the pieces, when chopped
  FillRegion region;
  enum Target { Count, Mass, SolidFraction } target = Count;
  double target_value = 0;
  enum Orientation { Isotropic, Planar, Cone } orientation = Planar;
  Vec3 direction{0, 0, 1};          ///< planar: the layers' normal; cone: the cone's axis
  double cone_angle = 0;            ///< half angle (rad)
  /// Planar fills: the stalks' angles within +-spread of a direction drawn for each layer
  /// (rad; pi: at random in the plane).
  double spread = 0;
  /// Planar fills: the layers' direction in the plane (rad from the plane's first axis),
  /// the same for every layer, where `heading` is given; else drawn for each layer.
  bool fixed_heading = false;
  double heading = 0;
  bool layers = true;               ///< planar fills: in layers (else random insertion)
  double gap = 0;                   ///< least clearance between two stalks (m)
  long attempts = 0;                ///< failed tries in a row after which a layer, or the region, is full
  std::uint64_t seed = 0;
  double internode_density = 0, node_density = 0;
};

/// Reads one [[stalk_fill]] entry; `bond_factor` is [bonds] contact_radius_factor (a curved
/// stalk's rings must stay within it of each other).
/// A mesh region's file is read relative to the deck's folder.
StalkFillSpec read_stalk_fill(Section& s, const Simulation& sim, std::uint64_t seed, int index, double bond_factor,
                              const Deck& deck);

/// What a fill placed.
struct FillResult {
  Index stalks = 0, elements = 0, layers = 0;
  double mass = 0, solid_volume = 0, region_volume = 0;
  double solid_fraction() const { return region_volume > 0 ? solid_volume / region_volume : 0; }
  double bulk_density() const { return region_volume > 0 ? mass / region_volume : 0; }
};

/// The envelopes of the stalks placed by the fills so far (the next fill keeps clear of them).
struct FillEnvelope {
  Vec3 center, axis;
  double half_length = 0, radius = 0;
};

/// Places the fill's stalks and adds them to sim, each a bond group of its own (after the
/// groups already in sim.bond_group). Refuses (a DeckError at the target's key: exit 2)
/// when the region takes no more before the target, saying what it reached.
FillResult fill_stalks(const Deck& deck, Simulation& sim, const StalkFillSpec& spec, std::vector<FillEnvelope>& placed);

/// The size of a fill from its target and the mean stalk of its distributions (2000 drawn
/// from the seed), without placing it.
struct FillEstimate {
  double stalks = 0, elements = 0, mass = 0;
};
FillEstimate estimate_fill(const StalkFillSpec& spec);

}  // namespace culm
