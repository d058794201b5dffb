#include "core/stalk_fill.hpp"

#include <algorithm>
#include <cmath>
#include <deque>
#include <map>
#include <sstream>

#include "core/limits.hpp"
#include "core/mesh.hpp"
#include "kernels/capsule.hpp"
#include "kernels/triangle.hpp"

namespace culm {
using namespace math;

double LengthDistribution::draw(std::mt19937_64& rng) const {
  if (kind == Fixed) return value;
  std::uniform_real_distribution<double> U(0.0, 1.0);
  if (kind == Uniform) return min + (max - min) * U(rng);
  double total = 0;
  for (const auto& t : table) total += t.second;
  double u = U(rng) * total;
  for (const auto& t : table) {
    if (u < t.second) return t.first;
    u -= t.second;
  }
  return table.back().first;
}

double LengthDistribution::mean() const {
  if (kind == Fixed) return value;
  if (kind == Uniform) return 0.5 * (min + max);
  double total = 0, sum = 0;
  for (const auto& t : table) { total += t.second; sum += t.first * t.second; }
  return sum / total;
}

double LengthDistribution::smallest() const {
  if (kind == Fixed) return value;
  if (kind == Uniform) return min;
  double m = 1e300;
  for (const auto& t : table)
    if (t.second > 0) m = std::min(m, t.first);
  return m;
}

double LengthDistribution::largest() const {
  if (kind == Fixed) return value;
  if (kind == Uniform) return max;
  double m = 0;
  for (const auto& t : table)
    if (t.second > 0) m = std::max(m, t.first);
  return m;
}

bool RegionMesh::inside(Vec3 y) const {
  // the solid angle of each triangle seen from y (Van Oosterom and Strackee, 1983)
  double w = 0;
  for (const kernels::MeshTriangle& T : triangles) {
    const Vec3 a = T.v[0] - y, b = T.v[1] - y, c = T.v[2] - y;
    const double la = norm(a), lb = norm(b), lc = norm(c);
    const double num = dot(a, cross(b, c));
    const double den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la;
    w += 2.0 * std::atan2(num, den);
  }
  return std::fabs(w) > 2.0 * pi;   // |winding number| > 1/2
}

bool RegionMesh::clear_of(Vec3 P, Vec3 d, double m) const {
  const Vec3 Q = P + d;
  const Vec3 slo{std::min(P.x, Q.x) - m, std::min(P.y, Q.y) - m, std::min(P.z, Q.z) - m};
  const Vec3 shi{std::max(P.x, Q.x) + m, std::max(P.y, Q.y) + m, std::max(P.z, Q.z) + m};
  for (std::size_t k = 0; k < triangles.size(); ++k) {
    const Vec3 &tl = tri_lo[k], &th = tri_hi[k];
    if (th.x < slo.x || tl.x > shi.x || th.y < slo.y || tl.y > shi.y || th.z < slo.z || tl.z > shi.z) continue;
    if (kernels::segment_triangle_distance(triangles[k], P, d) < m) return false;
  }
  return true;
}

double FillRegion::volume() const {
  if (kind == Box) return (hi.x - lo.x) * (hi.y - lo.y) * (hi.z - lo.z);
  if (kind == Mesh) return mesh->volume;
  return pi * radius * radius * length;
}

bool FillRegion::contains_segment(Vec3 a, Vec3 b, double m) const {
  if (kind != Mesh) return contains(a, m) && contains(b, m);
  for (int i = 0; i < 3; ++i)
    if (a[i] < mesh->lo[i] + m || a[i] > mesh->hi[i] - m || b[i] < mesh->lo[i] + m || b[i] > mesh->hi[i] - m)
      return false;
  return mesh->clear_of(a, b - a, m) && mesh->inside(a);
}

bool FillRegion::contains(Vec3 p, double m) const {
  if (kind == Mesh) return contains_segment(p, p, m);
  if (kind == Box)
    return p.x >= lo.x + m && p.x <= hi.x - m && p.y >= lo.y + m && p.y <= hi.y - m && p.z >= lo.z + m &&
           p.z <= hi.z - m;
  const Vec3 d = p - center;
  const double a = dot(d, axis);
  return std::fabs(a) <= 0.5 * length - m && norm(d - a * axis) <= radius - m;
}

void FillRegion::bounds(Vec3& l, Vec3& h) const {
  if (kind == Box) { l = lo; h = hi; return; }
  if (kind == Mesh) { l = mesh->lo; h = mesh->hi; return; }
  const double ax[3] = {axis.x, axis.y, axis.z};
  double e[3];
  for (int i = 0; i < 3; ++i)
    e[i] = 0.5 * length * std::fabs(ax[i]) + radius * std::sqrt(std::max(0.0, 1.0 - ax[i] * ax[i]));
  l = center - Vec3{e[0], e[1], e[2]};
  h = center + Vec3{e[0], e[1], e[2]};
}

namespace {

/// The region of shape = "mesh": an STL file (relative to the deck's folder), scaled by
/// `scale` and shifted by `translate`, that must be closed: every edge shared by exactly two
/// triangles (read_stl welds equal vertices), else the winding number has no inside.
RegionMesh read_region_mesh(Section& r, const Deck& deck) {
  const std::string path = deck_relative(r, deck, "file");
  const double scale = r.number("scale", 1.0, Range::positive());
  const Vec3 translate = r.vec3("translate", Vec3{});
  TriangleMesh tm;
  try {
    tm = read_stl(path, r.text("file"), scale, Quat{}, translate);
  } catch (const DeckError& e) {
    r.fail("file", e.what());
  }
  std::map<std::pair<int, int>, int> edges;
  for (const auto& t : tm.triangles)
    for (int a = 0; a < 3; ++a) ++edges[std::minmax(t[a], t[(a + 1) % 3])];
  for (const auto& [e, n] : edges)
    if (n != 2) {
      std::ostringstream os;
      const auto at = [&](int v) {
        const Vec3 p = tm.vertices[static_cast<std::size_t>(v)];
        std::ostringstream o;
        o << "(" << p.x << ", " << p.y << ", " << p.z << ")";
        return o.str();
      };
      os << "expected a closed mesh (every edge shared by two triangles): the edge from " << at(e.first) << " to "
         << at(e.second) << " has " << n;
      r.fail("file", os.str());
    }
  RegionMesh M;
  M.lo = M.hi = tm.vertices[0];
  for (const Vec3& v : tm.vertices)
    for (int a = 0; a < 3; ++a) {
      M.lo[a] = std::min(M.lo[a], v[a]);
      M.hi[a] = std::max(M.hi[a], v[a]);
    }
  for (std::size_t k = 0; k < tm.size(); ++k) {
    const kernels::MeshTriangle T = tm.kernel_triangle(k);
    M.triangles.push_back(T);
    Vec3 lo = T.v[0], hi = T.v[0];
    for (int v = 1; v < 3; ++v)
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], T.v[v][a]);
        hi[a] = std::max(hi[a], T.v[v][a]);
      }
    M.tri_lo.push_back(lo);
    M.tri_hi.push_back(hi);
    M.volume += dot(T.v[0], cross(T.v[1], T.v[2])) / 6.0;   // the divergence theorem
  }
  M.volume = std::fabs(M.volume);
  return M;
}

LengthDistribution read_distribution(Section& d, double element_length) {
  LengthDistribution L;
  const std::string kind = d.text("distribution", "fixed", {"fixed", "uniform", "table"});
  const Range length = Range::closed(element_length, 1e3);
  if (kind == "fixed") {
    L.kind = LengthDistribution::Fixed;
    L.value = d.number("value", length);
  } else if (kind == "uniform") {
    L.kind = LengthDistribution::Uniform;
    L.min = d.number("min", length);
    L.max = d.number("max", length);
    if (L.max < L.min) d.fail("max", "expected max >= min");
  } else {
    L.kind = LengthDistribution::Table;
    const std::vector<double> lengths = d.numbers("lengths", 1, 100000);
    const std::vector<double> weights = d.numbers("weights", lengths.size(), lengths.size());
    if (weights.size() != lengths.size()) d.fail("weights", "expected one weight for each of the lengths");
    double total = 0;
    for (std::size_t k = 0; k < lengths.size(); ++k) {
      if (!length.contains(lengths[k]))
        d.fail("lengths", "expected lengths in " + length.describe() + " m (an element length at least)");
      if (!(weights[k] >= 0 && weights[k] < 1e300)) d.fail("weights", "expected weights >= 0");
      total += weights[k];
      L.table.emplace_back(lengths[k], weights[k]);
    }
    if (!(total > 0)) d.fail("weights", "expected some weight > 0");
  }
  d.done();
  return L;
}

int rings_of(double length, double element_length) {
  return std::max(1, static_cast<int>(std::lround(length / element_length)));
}

/// The bodies of a fill, in order: whole stalks drawn from the length distribution, or the
/// pieces each one is cut into at ring boundaries (the remainder shorter than the next
/// piece drawn falls off).
class BodyStream {
 public:
  BodyStream(const StalkFillSpec& spec, std::mt19937_64& rng) : spec_(spec), rng_(rng) {}
  StalkPiece next() {
    const double L = spec_.geometry.element_length;
    if (!spec_.chopped) {
      StalkPiece p = spec_.stalk;
      p.rings = p.stalk_rings = rings_of(spec_.length.draw(rng_), L);
      p.offset = 0;
      return p;
    }
    for (;;) {
      if (left_ <= 0) {
        stalk_rings_ = left_ = rings_of(spec_.length.draw(rng_), L);
        at_ = 0;
      }
      const int n = rings_of(spec_.pieces.draw(rng_), L);
      if (n > left_) { left_ = 0; continue; }
      StalkPiece p = spec_.stalk;
      p.rings = n;
      p.offset = at_;
      p.stalk_rings = stalk_rings_;
      at_ += n;
      left_ -= n;
      return p;
    }
  }

 private:
  const StalkFillSpec& spec_;
  std::mt19937_64& rng_;
  int left_ = 0, at_ = 0, stalk_rings_ = 0;
};

/// One ring's envelope: its axis segment centre, axis, half straight length and outer radius.
using Chunk = FillEnvelope;

/// A uniform cell grid over a box of chunk envelopes, cells at least the largest
/// interaction distance of two chunks wide, so that a chunk's neighbours lie in the 27 cells
/// around its own.
class ChunkGrid {
 public:
  ChunkGrid(Vec3 lo, Vec3 hi, double cell) {
    // at most 8e6 cells: a region much larger than its stalks takes wider cells (doubled
    // until they fit, so that a region long in one direction only is capped too)
    const auto cells = [&](double c) {
      double count = 1;
      for (int i = 0; i < 3; ++i) count *= std::max(1.0, std::ceil((comp(hi, i) - comp(lo, i)) / c));
      return count;
    };
    while (cells(cell) > 8e6 && std::isfinite(cell)) cell *= 2;
    cell_ = cell;
    lo_ = lo;
    for (int i = 0; i < 3; ++i) n_[i] = std::max<long>(1, static_cast<long>(std::ceil((comp(hi, i) - comp(lo, i)) / cell)));
    head_.assign(static_cast<std::size_t>(n_[0] * n_[1] * n_[2]), -1);
  }
  void insert(const Chunk& c) {
    const long k = cell_of(c.center);
    chunks_.push_back(c);
    next_.push_back(head_[static_cast<std::size_t>(k)]);
    head_[static_cast<std::size_t>(k)] = static_cast<int>(chunks_.size() - 1);
  }
  /// Whether chunk c comes closer than gap to any chunk in the grid.
  bool overlaps(const Chunk& c, double gap) const {
    long idx[3];
    for (int i = 0; i < 3; ++i) idx[i] = index(comp(c.center, i), i);
    const kernels::Segment sc = kernels::capsule_segment(c.center, c.axis, c.half_length);
    for (long a = std::max(0L, idx[0] - 1); a <= std::min(n_[0] - 1, idx[0] + 1); ++a)
      for (long b = std::max(0L, idx[1] - 1); b <= std::min(n_[1] - 1, idx[1] + 1); ++b)
        for (long d = std::max(0L, idx[2] - 1); d <= std::min(n_[2] - 1, idx[2] + 1); ++d)
          for (int e = head_[static_cast<std::size_t>((d * n_[1] + b) * n_[0] + a)]; e >= 0;
               e = next_[static_cast<std::size_t>(e)]) {
            const Chunk& o = chunks_[static_cast<std::size_t>(e)];
            const double reach = c.radius + o.radius + gap;
            const double bound = reach + c.half_length + o.half_length;
            if (norm2(o.center - c.center) >= bound * bound) continue;
            const kernels::Segment so = kernels::capsule_segment(o.center, o.axis, o.half_length);
            const kernels::SegmentParams sp = kernels::closest_segment_params(sc.P, sc.d, so.P, so.d);
            const Vec3 dv = (sc.P + sp.s * sc.d) - (so.P + sp.t * so.d);
            if (norm2(dv) < reach * reach) return true;
          }
    return false;
  }
  /// Whether the point lies within the grid's box.
  bool inside(Vec3 p) const {
    for (int i = 0; i < 3; ++i)
      if (comp(p, i) < comp(lo_, i) || comp(p, i) > comp(lo_, i) + n_[i] * cell_) return false;
    return true;
  }

 private:
  static double comp(Vec3 v, int i) { return i == 0 ? v.x : i == 1 ? v.y : v.z; }
  long index(double x, int i) const {
    return std::clamp(static_cast<long>(std::floor((x - comp(lo_, i)) / cell_)), 0L, n_[i] - 1);
  }
  long cell_of(Vec3 p) const { return (index(p.z, 2) * n_[1] + index(p.y, 1)) * n_[0] + index(p.x, 0); }
  double cell_ = 1;
  Vec3 lo_;
  long n_[3] = {1, 1, 1};
  std::vector<int> head_, next_;
  std::vector<Chunk> chunks_;
};

/// A unit vector normal to a, and a third completing the frame.
void frame(Vec3 a, Vec3& u, Vec3& v) {
  u = unit(any_perpendicular(a));
  v = cross(a, u);
}

std::string fixed3(double x) {
  std::ostringstream os;
  os.precision(4);
  os << x;
  return os.str();
}

}  // namespace

StalkFillSpec read_stalk_fill(Section& s, const Simulation& sim, std::uint64_t seed, int index, double bond_factor,
                              const Deck& deck) {
  StalkFillSpec f;
  f.key = s.path();
  // a fill of its own seed, from the deck's: fills of one deck differ
  f.seed = seed * 1000003ULL + static_cast<std::uint64_t>(index) + 1;
  {
    Section t = s.sub("stalk");
    StalkGeometry& g = f.geometry;
    const auto material = [&](const char* key, const char* def) {
      const std::string m = t.text(key, def);
      const int type = sim.tables.find(m);
      if (type < 0) t.fail(key, "no material named '" + m + "'");
      return type;
    };
    g.internode_type = material("internode_material", "internode");
    g.node_type = material("node_material", "node");
    const Range size = Range::closed(2 * limits::kMinRadius, 1e3);
    g.internode_radius = 0.5 * t.number("internode_diameter", 1.54e-3, size);
    g.node_radius = 0.5 * t.number("node_diameter", 1.58e-3, size);
    g.element_length = t.number("element_length", 10e-3, Range::closed(2 * limits::kMinRadius, 1e3));
    if (g.element_length < 2 * std::max(g.internode_radius, g.node_radius))
      t.fail("element_length", "expected a tip-to-tip length >= the element diameter");
    f.stalk.node_spacing = static_cast<int>(t.integer("node_spacing", 16, 0, 1000000));
    f.stalk.taper = t.number("taper", 0.0, Range{0.0, 0.9, false, false});
    f.stalk.stiffness_taper = t.number("stiffness_taper", 0.0, Range{0.0, 0.9, false, false});
    f.stalk.curvature = t.number("curvature", 0.0, Range::nonnegative());
    // a curved stalk's neighbouring rings open by (outer radius) x curvature x length on the
    // outside of the bend: they must stay within the bonding distance of each other
    const double r_out = g.ring_radius(g.node_radius) + g.node_radius;
    const double open = r_out * f.stalk.curvature * g.element_length;
    const double reach = (bond_factor - 1.0) * 2.0 * std::min(g.internode_radius, g.node_radius);
    if (open > 0.5 * reach)
      t.fail("curvature", "expected a gentle bend, at most " + fixed3(0.5 * reach / (r_out * g.element_length)) +
                              " 1/m: its rings open by " + fixed3(open * 1e3) +
                              " mm on the outside, more than half the bonding distance " + fixed3(reach * 1e3) +
                              " mm of [bonds] contact_radius_factor");
    t.done();
    f.internode_density = sim.tables.materials[static_cast<std::size_t>(g.internode_type)].density;
    f.node_density = sim.tables.materials[static_cast<std::size_t>(g.node_type)].density;
  }
  {
    Section d = s.sub("length");
    f.length = read_distribution(d, f.geometry.element_length);
  }
  f.chopped = s.has("pieces");
  if (f.chopped) {
    Section d = s.sub("pieces");
    f.pieces = read_distribution(d, f.geometry.element_length);
    const double L = f.geometry.element_length;
    if (rings_of(f.pieces.smallest(), L) > rings_of(f.length.largest(), L))
      d.fail(f.pieces.kind == LengthDistribution::Fixed ? "value" : f.pieces.kind == LengthDistribution::Uniform ? "min" : "lengths",
             "expected pieces no longer than the longest stalk they are cut from ([" + f.key + ".length])");
  } else {
    s.accept("pieces");
  }
  {
    Section r = s.sub("region");
    FillRegion& R = f.region;
    const std::string shape = r.text("shape", "box", {"box", "cylinder", "mesh"});
    if (shape == "mesh") {
      R.kind = FillRegion::Mesh;
      R.mesh = std::make_shared<const RegionMesh>(read_region_mesh(r, deck));
    } else if (shape == "box") {
      R.kind = FillRegion::Box;
      R.lo = r.vec3("min");
      R.hi = r.vec3("max");
      if (!(R.hi.x > R.lo.x && R.hi.y > R.lo.y && R.hi.z > R.lo.z)) r.fail("max", "expected max > min in x, y and z");
    } else {
      R.kind = FillRegion::Cylinder;
      R.center = r.vec3("center");
      const Vec3 a = r.vec3("axis", Vec3{0, 0, 1});
      if (!(norm(a) > 0)) r.fail("axis", "expected a non-zero vector");
      R.axis = unit(a);
      R.radius = r.number("radius", Range::positive());
      R.length = r.number("length", Range::positive());
    }
    r.done();
  }
  {
    const int given = static_cast<int>(s.has("count")) + s.has("mass") + s.has("solid_fraction");
    if (given != 1)
      s.fail(given == 0 ? "count" : "solid_fraction",
             "expected exactly one target: count (stalks or pieces), mass (kg) or solid_fraction (of the region)");
    if (s.has("count")) {
      f.target = StalkFillSpec::Count;
      f.target_value = static_cast<double>(s.integer("count", 1, 1, 2000000000L));
    } else if (s.has("mass")) {
      f.target = StalkFillSpec::Mass;
      f.target_value = s.number("mass", Range::positive());
    } else {
      f.target = StalkFillSpec::SolidFraction;
      f.target_value = s.number("solid_fraction", Range::open(0.0, 1.0));
    }
  }
  const std::string o = s.text("orientation", "planar", {"planar", "isotropic", "cone"});
  f.orientation = o == "planar" ? StalkFillSpec::Planar : o == "cone" ? StalkFillSpec::Cone : StalkFillSpec::Isotropic;
  const Vec3 dir = s.vec3("direction", Vec3{0, 0, 1});
  if (!(norm(dir) > 0)) s.fail("direction", "expected a non-zero vector");
  f.direction = unit(dir);
  f.cone_angle = s.number("cone_degrees", 10.0, Range::closed(0.0, 90.0)) * pi / 180.0;
  f.spread = s.number("spread_degrees", 180.0, Range::closed(0.0, 180.0)) * pi / 180.0;
  if (s.has("heading")) {
    // the layers' direction: the heading's projection onto the plane of the layers
    if (f.orientation != StalkFillSpec::Planar) s.fail("heading", "a heading for planar fills only (orientation = \"planar\")");
    const Vec3 h = s.vec3("heading");
    const Vec3 in_plane = h - dot(h, f.direction) * f.direction;
    if (!(norm(in_plane) > 1e-9 * norm(h)))
      s.fail("heading", "expected a direction in the plane of the layers, not along `direction`");
    Vec3 pu, pv;
    frame(f.direction, pu, pv);
    f.fixed_heading = true;
    f.heading = std::atan2(dot(in_plane, pv), dot(in_plane, pu));
  }
  const std::string placement = s.text("placement", f.orientation == StalkFillSpec::Planar ? "layers" : "random",
                                       {"layers", "random"});
  f.layers = placement == "layers";
  if (f.layers && f.orientation != StalkFillSpec::Planar)
    s.fail("placement", "layers hold planar fills only: expected placement = \"random\" or orientation = \"planar\"");
  f.gap = s.number("gap", 0.1e-3, Range::nonnegative());
  f.attempts = s.integer("attempts", 2000, 1, 100000000L);
  s.done();
  return f;
}

namespace {

/// The envelopes of a piece in a pose, one a ring.
void envelopes(const StalkFillSpec& f, const StalkPiece& p, const StalkPose& pose, std::vector<Chunk>& out) {
  out.clear();
  const StalkGeometry& g = f.geometry;
  for (int k = 0; k < p.rings; ++k) {
    const RingSpec r = piece_ring(p, pose, g.element_length, k);
    const double rad = r.scale * (r.filled ? g.node_radius : g.internode_radius);
    Chunk c;
    c.center = r.center;
    c.axis = unit(r.axis);
    c.half_length = 0.5 * g.element_length - rad;
    c.radius = g.ring_radius(rad) + rad;
    out.push_back(c);
  }
}

}  // namespace

FillResult fill_stalks(const Deck& deck, Simulation& sim, const StalkFillSpec& f, std::vector<FillEnvelope>& placed) {
  const StalkGeometry& g = f.geometry;
  const double r_max = std::max(g.internode_radius, g.node_radius);
  const double env_max = g.ring_radius(r_max) + r_max;       // the widest ring's outer radius
  const double hl_max = 0.5 * g.element_length - std::min(g.internode_radius, g.node_radius) * (1.0 - f.stalk.taper);
  Vec3 lo, hi;
  f.region.bounds(lo, hi);
  const double cell = 2.0 * (hl_max + env_max) + f.gap;
  ChunkGrid grid(lo - Vec3{cell, cell, cell}, hi + Vec3{cell, cell, cell}, cell);
  for (const auto& c : placed)
    if (grid.inside(c.center)) grid.insert(c);

  std::mt19937_64 rng(f.seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  BodyStream bodies(f, rng);
  FillResult res;
  res.region_volume = f.region.volume();
  const auto reached = [&] {
    switch (f.target) {
      case StalkFillSpec::Count: return static_cast<double>(res.stalks) >= f.target_value;
      case StalkFillSpec::Mass: return res.mass >= f.target_value;
      default: return res.solid_volume >= f.target_value * res.region_volume;
    }
  };
  Vec3 pu, pv;   // the plane of planar fills
  frame(f.direction, pu, pv);
  // layers: slabs normal to `direction`, each as thick as the widest ring plus the gap
  double s_lo = 0, s_hi = 0;
  for (int c = 0; c < 8; ++c) {
    const Vec3 corner{(c & 1) ? hi.x : lo.x, (c & 2) ? hi.y : lo.y, (c & 4) ? hi.z : lo.z};
    const double s = dot(corner, f.direction);
    if (c == 0 || s < s_lo) s_lo = s;
    if (c == 0 || s > s_hi) s_hi = s;
  }
  const double layer = 2.0 * env_max + f.gap;
  int layer_index = 0;
  const auto layer_level = [&](int k) { return s_lo + 0.5 * f.gap + env_max + k * layer; };
  // each layer's (or, at random, the fill's) mean direction in the plane: the heading, or
  // drawn
  const auto draw_heading = [&] { return f.fixed_heading ? f.heading : 2.0 * pi * U(rng); };
  double theta0 = draw_heading();

  struct Placed { StalkPiece piece; StalkPose pose; };
  std::vector<Placed> made;
  std::vector<Chunk> env;
  const double budget = limits::element_budget() - static_cast<double>(sim.particles.size());
  bool full = false;
  while (!reached()) {
    const StalkPiece piece = bodies.next();
    const PieceSize size = piece_size(g, piece, f.internode_density, f.node_density);
    if (static_cast<double>(res.elements + size.elements) > budget)
      limits::check_elements(deck, f.key, static_cast<double>(sim.particles.size() + res.elements + size.elements));
    bool done = false;
    while (!done && !full) {
      long fails = 0;
      while (fails < f.attempts) {
        StalkPose pose;
        Vec3 c{lo.x + (hi.x - lo.x) * U(rng), lo.y + (hi.y - lo.y) * U(rng), lo.z + (hi.z - lo.z) * U(rng)};
        if (f.layers) c += (layer_level(layer_index) - dot(c, f.direction)) * f.direction;
        pose.center = c;
        Vec3 bu, bv;
        if (f.orientation == StalkFillSpec::Planar) {
          const double th = f.spread >= pi ? 2.0 * pi * U(rng) : theta0 + f.spread * (2.0 * U(rng) - 1.0);
          pose.tangent = std::cos(th) * pu + std::sin(th) * pv;
          pose.normal = (U(rng) < 0.5 ? 1.0 : -1.0) * cross(f.direction, pose.tangent);
        } else {
          if (f.orientation == StalkFillSpec::Isotropic) {
            const double z = 2.0 * U(rng) - 1.0, ph = 2.0 * pi * U(rng);
            const double rr = std::sqrt(std::max(0.0, 1.0 - z * z));
            pose.tangent = Vec3{rr * std::cos(ph), rr * std::sin(ph), z};
          } else {
            const double ct = 1.0 - (1.0 - std::cos(f.cone_angle)) * U(rng), ph = 2.0 * pi * U(rng);
            const double st = std::sqrt(std::max(0.0, 1.0 - ct * ct));
            pose.tangent = ct * f.direction + st * (std::cos(ph) * pu + std::sin(ph) * pv);
          }
          frame(pose.tangent, bu, bv);
          const double be = 2.0 * pi * U(rng);
          pose.normal = std::cos(be) * bu + std::sin(be) * bv;
        }
        pose.phi0 = 2.0 * pi / g.elements_per_ring * U(rng);
        envelopes(f, piece, pose, env);
        bool ok = true;
        // inside the region with half the gap to its boundary: the ends of each ring's axis
        for (const Chunk& e : env) {
          const double m = e.radius + 0.5 * f.gap;
          if (!f.region.contains_segment(e.center - e.half_length * e.axis, e.center + e.half_length * e.axis, m)) {
            ok = false;
            break;
          }
        }
        if (ok)
          for (const Chunk& e : env)
            if (grid.overlaps(e, f.gap)) { ok = false; break; }
        if (!ok) { ++fails; continue; }
        for (const Chunk& e : env) {
          grid.insert(e);
          placed.push_back(e);
        }
        made.push_back({piece, pose});
        res.stalks += 1;
        res.elements += size.elements;
        res.mass += size.mass;
        res.solid_volume += size.volume;
        done = true;
        break;
      }
      if (done) break;
      // this layer (or the region) takes no more
      if (f.layers && layer_level(layer_index + 1) + env_max + 0.5 * f.gap <= s_hi) {
        ++layer_index;
        theta0 = draw_heading();
      } else {
        full = true;
      }
    }
    if (full) break;
  }
  res.layers = f.layers ? layer_index + 1 : 0;
  if (!reached()) {
    std::ostringstream os;
    os.precision(4);
    const char* key = f.target == StalkFillSpec::Count ? "count" : f.target == StalkFillSpec::Mass ? "mass" : "solid_fraction";
    os << "the region takes no more: " << (f.layers ? "every layer" : "random insertion") << " failed "
       << f.attempts << " times in a row after " << res.stalks << " stalks (" << res.elements << " elements, "
       << res.mass << " kg, solid fraction " << res.solid_fraction() << ", bulk density " << res.bulk_density()
       << " kg/m3) of the requested " << key << " = " << f.target_value
       << "; expected a target within reach (a larger region, orientation = \"planar\" in layers, shorter pieces, "
          "or more attempts)";
    deck.fail_at(f.key + "." + key, os.str());
  }
  limits::check_elements(deck, f.key, static_cast<double>(sim.particles.size() + res.elements));
  sim.particles.reserve(sim.particles.size() + res.elements);
  int group = 0;
  for (int gk : sim.bond_group) group = std::max(group, gk);
  for (const auto& m : made) add_piece(sim, g, m.piece, m.pose, ++group);
  return res;
}

FillEstimate estimate_fill(const StalkFillSpec& f) {
  std::mt19937_64 rng(f.seed);
  BodyStream bodies(f, rng);
  const int n = 2000;
  double el = 0, mass = 0, vol = 0;
  for (int k = 0; k < n; ++k) {
    const PieceSize z = piece_size(f.geometry, bodies.next(), f.internode_density, f.node_density);
    el += static_cast<double>(z.elements);
    mass += z.mass;
    vol += z.volume;
  }
  el /= n; mass /= n; vol /= n;
  FillEstimate e;
  e.stalks = f.target == StalkFillSpec::Count  ? f.target_value
             : f.target == StalkFillSpec::Mass ? std::ceil(f.target_value / mass)
                                               : std::ceil(f.target_value * f.region.volume() / vol);
  e.elements = e.stalks * el;
  e.mass = e.stalks * mass;
  return e;
}

}  // namespace culm
