#include "core/stalk.hpp"

#include <cmath>

namespace culm {
using namespace math;

double StalkGeometry::ring_radius(double r) const { return r / std::sin(pi / elements_per_ring); }
double StalkGeometry::centre_radius() const { return ring_radius(node_radius) - node_radius; }

std::vector<int> add_ring(Simulation& sim, const StalkGeometry& g, const RingSpec& ring, int world) {
  std::vector<int> idx;
  const Vec3 ax = unit(ring.axis);
  // reference frame of the ring: e1 = the direction closest to +z perpendicular to the axis
  const Vec3 ref = norm(ring.ref) > 0 ? ring.ref : Vec3{0, 0, 1};
  Vec3 e1 = ref - dot(ref, ax) * ax;
  if (norm(e1) < 1e-9) e1 = any_perpendicular(ax);
  e1 = unit(e1);
  const Vec3 e2 = cross(ax, e1);
  const Quat q = from_two_vectors(Vec3{0, 0, 1}, ax);
  const double r = ring.scale * (ring.filled ? g.node_radius : g.internode_radius);
  const int type = ring.filled ? g.node_type : g.internode_type;
  const double Rc = g.ring_radius(r);
  const double density = sim.tables.materials[type].density;
  for (int m = 0; m < g.elements_per_ring; ++m) {
    const double phi = ring.phi0 + 2.0 * pi * m / g.elements_per_ring;
    ParticleSpec p;
    p.position = ring.center + (Rc * std::cos(phi)) * e1 + (Rc * std::sin(phi)) * e2;
    p.orientation = q;
    p.radius = r;
    p.length = g.element_length;
    p.density = density;
    p.type = type;
    p.world = world;
    idx.push_back(sim.particles.add(p));
  }
  if (ring.filled) {
    ParticleSpec p;
    p.position = ring.center;
    p.orientation = q;
    p.radius = ring.scale * g.centre_radius();
    p.length = g.element_length;
    p.density = density;
    p.type = type;
    p.world = world;
    idx.push_back(sim.particles.add(p));
  }
  return idx;
}

std::vector<RingSpec> stalk_rings(int count, Vec3 origin, Vec3 axis, double element_length, int period,
                                  int first_node, double phi0) {
  std::vector<RingSpec> rings;
  const Vec3 ax = unit(axis);
  for (int k = 0; k < count; ++k) {
    RingSpec r;
    r.center = origin + (k * element_length) * ax;
    r.axis = ax;
    r.phi0 = phi0;
    r.filled = period > 0 && k >= first_node && (k - first_node) % period == 0;
    rings.push_back(r);
  }
  return rings;
}

std::vector<RingSpec> sample_rings(int rings, int node_index, double element_length, double phi0) {
  const double half = 0.5 * (rings - 1) * element_length;
  auto r = stalk_rings(rings, Vec3{-half, 0, 0}, Vec3{1, 0, 0}, element_length, 0, 0, phi0);
  if (node_index >= 0 && node_index < rings) r[node_index].filled = true;
  return r;
}

bool StalkPiece::filled(int k) const {
  return node_spacing > 0 && (offset + k + 1) % node_spacing == 0;
}

double StalkPiece::fraction(int k) const {
  return stalk_rings > 1 ? static_cast<double>(offset + k) / (stalk_rings - 1) : 0.0;
}

RingSpec piece_ring(const StalkPiece& piece, const StalkPose& pose, double element_length, int k) {
  const double s = (k - 0.5 * (piece.rings - 1)) * element_length;
  const double kappa = piece.curvature;
  RingSpec r;
  r.filled = piece.filled(k);
  r.phi0 = pose.phi0;
  r.scale = piece.diameter_scale(k);
  if (kappa > 0) {
    // the arc through the centre, tangent `tangent` there, bending towards `normal`; the
    // reference direction is the arc's normal, which turns with the axis
    const double c = std::cos(kappa * s), sn = std::sin(kappa * s);
    r.center = pose.center + (sn / kappa) * pose.tangent + ((1.0 - c) / kappa) * pose.normal;
    r.axis = c * pose.tangent + sn * pose.normal;
    r.ref = c * pose.normal - sn * pose.tangent;
  } else {
    r.center = pose.center + s * pose.tangent;
    r.axis = pose.tangent;
    r.ref = pose.normal;
  }
  return r;
}

Index add_piece(Simulation& sim, const StalkGeometry& g, const StalkPiece& piece, const StalkPose& pose, int group,
                int world) {
  const Index before = sim.particles.size();
  sim.bond_group.resize(static_cast<std::size_t>(before), 0);
  sim.bond_scale.resize(static_cast<std::size_t>(before), 1.0);
  for (int k = 0; k < piece.rings; ++k) {
    const auto idx = add_ring(sim, g, piece_ring(piece, pose, g.element_length, k), world);
    sim.bond_group.resize(sim.bond_group.size() + idx.size(), group);
    sim.bond_scale.resize(sim.bond_scale.size() + idx.size(), piece.stiffness_scale(k));
  }
  return sim.particles.size() - before;
}

namespace {
/// A capsule's volume, L tip to tip: a cylinder of L - 2r and a sphere.
double capsule_volume(double r, double L) { return pi * r * r * (L - 2.0 * r / 3.0); }
}  // namespace

PieceSize piece_size(const StalkGeometry& g, const StalkPiece& piece, double internode_density, double node_density) {
  PieceSize z;
  const int n = g.elements_per_ring;
  for (int k = 0; k < piece.rings; ++k) {
    const double f = piece.diameter_scale(k);
    if (piece.filled(k)) {
      const double v = n * capsule_volume(f * g.node_radius, g.element_length) +
                       capsule_volume(f * g.centre_radius(), g.element_length);
      z.elements += n + 1;
      z.volume += v;
      z.mass += node_density * v;
    } else {
      const double v = n * capsule_volume(f * g.internode_radius, g.element_length);
      z.elements += n;
      z.volume += v;
      z.mass += internode_density * v;
    }
  }
  return z;
}

}  // namespace culm
