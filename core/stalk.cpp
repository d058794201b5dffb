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
  Vec3 e1 = Vec3{0, 0, 1} - dot(Vec3{0, 0, 1}, ax) * ax;
  if (norm(e1) < 1e-9) e1 = any_perpendicular(ax);
  e1 = unit(e1);
  const Vec3 e2 = cross(ax, e1);
  const Quat q = from_two_vectors(Vec3{0, 0, 1}, ax);
  const double r = ring.filled ? g.node_radius : g.internode_radius;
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
    p.radius = g.centre_radius();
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

}  // namespace culm
