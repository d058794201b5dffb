#include "core/walls.hpp"

#include <algorithm>
#include <tuple>

#include "kernels/capsule.hpp"
#include "kernels/walls.hpp"

namespace culm {
using namespace math;

static_assert(kernels::WallKinds::size == 3, "Geometry::Kind names every wall kind");

Vec3 Geometry::displacement(double t) const {
  const double tm = std::clamp(t, move_start, std::max(move_start, move_end)) - move_start;
  // a wall never retargeted adds no shift: its displacement is bitwise tm v
  if (shift.x == 0 && shift.y == 0 && shift.z == 0) return tm * velocity;
  return shift + tm * velocity;
}

void Geometry::retarget(double T, Vec3 v) {
  shift = displacement(T);
  velocity = v;
  move_start = T;
}

Vec3 Geometry::velocity_at(double t) const {
  return (t >= move_start && t < move_end) ? velocity : Vec3{0, 0, 0};
}

kernels::GeomDesc Geometry::desc(double t, const ServoState& s) const {
  kernels::GeomDesc d;
  d.kind = kind;
  d.type = type;
  if (kind == Mesh) {
    const Pose p = motion.pose(t, s);
    d.point = p.s;
    d.q = p.q;
    d.centre = p.apply(reference);
    motion.velocity(t, s, d.centre, d.velocity, d.omega);
    d.count = static_cast<Index>(mesh->size());
    d.moving = motion.moves() ? 1 : 0;
    return d;
  }
  d.point = origin + displacement(t);
  d.dir = unit(dir);
  d.radius = radius;
  d.half_length = 0.5 * length;
  d.velocity = velocity_at(t);
  return d;
}

void Walls::reset(const std::vector<Geometry>& geometries, Index n) {
  const int G = static_cast<int>(geometries.size());
  count_ = G;
  desc_.resize(G);
  off_.resize(0);
  const Index nblk = (n + kernels::kSensorBlock - 1) / kernels::kSensorBlock;
  block_force_.assign(std::vector<Vec3>(static_cast<std::size_t>(nblk * G)));
  force_.assign(static_cast<std::size_t>(G), Vec3{});
  servo_.assign(static_cast<std::size_t>(G), ServoState{});
  load_meshes(geometries);
  // the torques and the triangles' loads only where there are meshes
  block_torque_.assign(std::vector<Vec3>(meshes_ ? static_cast<std::size_t>(nblk * G) : 0));
  torque_.assign(meshes_ ? static_cast<std::size_t>(G) : 0, Vec3{});
}

void Walls::load_meshes(const std::vector<Geometry>& geometries) {
  const int G = static_cast<int>(geometries.size());
  first_.assign(static_cast<std::size_t>(G), 0);
  std::vector<kernels::MeshTriangle> tri;
  meshes_ = false;
  for (int g = 0; g < G; ++g) {
    const Geometry& geo = geometries[static_cast<std::size_t>(g)];
    first_[g] = static_cast<Index>(tri.size());
    if (geo.kind != Geometry::Mesh) continue;
    meshes_ = true;
    for (std::size_t k = 0; k < geo.mesh->size(); ++k) tri.push_back(geo.mesh->kernel_triangle(k));
  }
  tri_.assign(tri);
}

void Walls::upload(const std::vector<Geometry>& geometries, double t) {
  desc_.resize(count_);   // sized by reset, or for a checkpoint's walls
  for (int g = 0; g < count_; ++g) {
    desc_[g] = geometries[static_cast<std::size_t>(g)].desc(t, servo_[g]);
    desc_[g].first = first_[g];
  }
  desc_.to_device();
}

void Walls::build_candidates(const std::vector<Geometry>& geometries, double t, const ParticleStore& P,
                             const CellGrid& grid, double skin) {
  const Index n = P.size();
  const int G = count_;
  ref_.resize(static_cast<std::size_t>(G));
  ref_pose_.resize(static_cast<std::size_t>(G));
  std::vector<kernels::GeomDesc> gd(static_cast<std::size_t>(G));
  for (int g = 0; g < G; ++g) {
    const Geometry& geo = geometries[g];
    ref_[g] = geo.kind == Geometry::Mesh ? Vec3{} : geo.displacement(t);
    if (geo.kind == Geometry::Mesh) ref_pose_[g] = geo.motion.pose(t, servo_[g]);
    gd[g] = geo.desc(t, servo_[g]);
    gd[g].first = first_[g];
  }
  tri_.to_host();
  const kernels::MeshTriangle* tri = tri_.host();
  // the (particle, wall, element) candidates, wall by wall and element by element: each
  // element bounds the cells whose members can come within the skin of it (all cells for
  // an unbounded one, each then tested as a box), and each member of those is tested
  // exactly
  struct Hit { int i, g, k; };
  std::vector<Hit> hits;
  const double reach = grid.largest_reach() + skin;
  const CellGrid::Member* members = grid.members();
  // the members' box: a bounded element whose box misses it has no candidate
  Vec3 mlo{1e300, 1e300, 1e300}, mhi{-1e300, -1e300, -1e300};
  for (Index m = 0; m < n; ++m) {
    const Vec3 c{members[m].x, members[m].y, members[m].z};
    for (int a = 0; a < 3; ++a) { mlo[a] = std::min(mlo[a], c[a]); mhi[a] = std::max(mhi[a], c[a]); }
  }
  for (int g = 0; g < G && n > 0; ++g) {
    const kernels::GeomDesc& W = gd[g];
    kernels::visit_wall(W, [&](auto kind) {
      using K = decltype(kind);
      const Index ne = K::elements(W);
      for (Index k = 0; k < ne; ++k) {
        long c0[3] = {0, 0, 0}, c1[3] = {grid.dim(0) - 1, grid.dim(1) - 1, grid.dim(2) - 1};
        Vec3 lo, hi;
        const bool bounded = K::element_bounds(W, tri, k, reach, lo, hi);
        if (bounded) {
          bool misses = false;
          for (int a = 0; a < 3; ++a) misses = misses || hi[a] < mlo[a] || lo[a] > mhi[a];
          if (misses) continue;
          for (int a = 0; a < 3; ++a) {
            c0[a] = grid.coordinate(a, lo[a]);
            c1[a] = grid.coordinate(a, hi[a]);
          }
        }
        for (long cz = c0[2]; cz <= c1[2]; ++cz)
          for (long cy = c0[1]; cy <= c1[1]; ++cy)
            for (long cx = c0[0]; cx <= c1[0]; ++cx) {
              const long c = grid.cell_at(cx, cy, cz);
              const Index m0 = grid.start(c), m1 = grid.start(c + 1);
              if (m0 == m1) continue;
              Vec3 blo, bhi;
              grid.cell_box(cx, cy, cz, blo, bhi);
              if (!K::element_box_within(W, tri, k, blo, bhi, reach)) continue;
              for (Index m = m0; m < m1; ++m) {
                const int i = members[m].j;
                const double hl = P.hl[i];
                const Vec3 axis = hl > 0 ? kernels::particle_axis(P.q[i]) : Vec3{0, 0, 1};
                if (K::element_candidate(W, tri, k, P.x[i], axis, hl, P.radius[i], skin))
                  hits.push_back(Hit{i, g, static_cast<int>(k)});
              }
            }
      }
    });
  }
  // rows by particle, each sorted by wall and element (the hits come in that order), with
  // the history carried over by (particle, wall, element) from the old rows, sorted
  // likewise
  std::vector<Index> off(static_cast<std::size_t>(n + 1), 0);
  for (const auto& h : hits) off[h.i + 1]++;
  for (Index i = 0; i < n; ++i) off[i + 1] += off[i];
  std::vector<int> idx(hits.size()), elem(hits.size());
  {
    std::vector<Index> fill(off.begin(), off.end() - 1);
    for (const auto& h : hits) {
      const Index e = fill[h.i]++;
      idx[e] = h.g;
      elem[e] = h.k;
    }
  }
  const bool have_old = off_.size() == n + 1;
  if (have_old) { off_.to_host(); idx_.to_host(); elem_.to_host(); shear_.to_host(); }
  constexpr int S = kernels::kWallSlots;
  std::vector<Vec3> shear(S * idx.size(), Vec3{});
  const auto key = [](int g, int k) { return std::make_tuple(g, k); };
  if (have_old)
    for (Index i = 0; i < n; ++i) {
      Index a = off_[i];
      const Index ae = off_[i + 1];
      for (Index e = off[i]; e < off[i + 1]; ++e) {
        while (a < ae && key(idx_[a], elem_[a]) < key(idx[e], elem[e])) ++a;
        if (a < ae && idx_[a] == idx[e] && elem_[a] == elem[e])
          for (int s = 0; s < S; ++s) shear[S * e + s] = shear_[S * a + s];
      }
    }
  off_.assign(off);
  idx_.assign(idx);
  elem_.assign(elem);
  shear_.assign(shear);
  load_.assign(std::vector<Vec3>(meshes_ ? idx.size() : 0));
}

double Walls::moved(const std::vector<Geometry>& geometries, double t) const {
  double m = 0;
  for (std::size_t g = 0; g < geometries.size(); ++g) {
    const Geometry& geo = geometries[g];
    if (geo.kind != Geometry::Mesh) {
      m = std::max(m, norm(geo.displacement(t) - ref_[g]));
      continue;
    }
    if (!geo.motion.moves()) continue;
    const Pose now = geo.motion.pose(t, servo_[g]), then = ref_pose_[g];
    // every vertex b: |now(b) - then(b)| <= |now(c) - then(c)| + |R_now - R_then| |b - c|, and
    // |R_now - R_then| = 2 sin(angle / 2) = 2 |vector part of q_now q_then*|
    const Quat rel = now.q * Quat{then.q.w, -then.q.x, -then.q.y, -then.q.z};
    const double chord = 2.0 * std::sqrt(rel.x * rel.x + rel.y * rel.y + rel.z * rel.z);
    const Vec3 c = geo.mesh->centre;
    m = std::max(m, norm(now.apply(c) - then.apply(c)) + chord * geo.mesh->radius);
  }
  return m;
}

void Walls::sum_forces(Index n) {
  // the block partials summed in order: the sensor does not depend on the thread count
  const int G = count_;
  const Index nb = (n + kernels::kSensorBlock - 1) / kernels::kSensorBlock;
  block_force_.to_host();
  const Vec3* pp = block_force_.host();
  for (int g = 0; g < G; ++g) {
    Vec3 s{0, 0, 0};
    for (Index b = 0; b < nb; ++b) s += pp[b * G + g];
    force_[g] = s;
  }
  if (!meshes_) return;
  block_torque_.to_host();
  const Vec3* pt = block_torque_.host();
  for (int g = 0; g < G; ++g) {
    Vec3 s{0, 0, 0};
    for (Index b = 0; b < nb; ++b) s += pt[b * G + g];
    torque_[g] = s;
  }
}

void Walls::servo_step(const std::vector<Geometry>& geometries, double dt) {
  for (std::size_t g = 0; g < geometries.size(); ++g)
    if (geometries[g].kind == Geometry::Mesh && geometries[g].motion.servo)
      geometries[g].motion.servo_step(servo_[g], force_[g], dt);
}

void Walls::triangle_loads(const std::vector<Geometry>& geometries, int g, double t, std::vector<double>& normal,
                           std::vector<double>& shear) {
  const Geometry& geo = geometries[static_cast<std::size_t>(g)];
  const std::size_t nt = geo.mesh->size();
  std::vector<Vec3> f(nt);
  load_.to_host();
  idx_.to_host();
  elem_.to_host();
  // in candidate order: the sums do not depend on the threads
  for (Index e = 0; e < idx_.size(); ++e)
    if (idx_[e] == g) f[static_cast<std::size_t>(elem_[e])] += load_[e];
  const Quat q = geo.motion.pose(t, servo_[g]).q;
  normal.assign(nt, 0.0);
  shear.assign(nt, 0.0);
  for (std::size_t k = 0; k < nt; ++k) {
    const Vec3 nw = rotate(q, geo.mesh->normal(k));
    const double fn = dot(f[k], nw);
    normal[k] = std::fabs(fn);
    shear[k] = norm(f[k] - fn * nw);
  }
}

std::vector<std::vector<std::pair<int, int>>> Walls::candidates() {
  off_.to_host();
  idx_.to_host();
  elem_.to_host();
  const Index n = off_.size() > 0 ? off_.size() - 1 : 0;
  std::vector<std::vector<std::pair<int, int>>> out(static_cast<std::size_t>(n));
  for (Index i = 0; i < n; ++i)
    for (Index e = off_[i]; e < off_[i + 1]; ++e) out[i].emplace_back(idx_[e], elem_[e]);
  return out;
}

kernels::GeomView Walls::view() {
  kernels::GeomView gv;
  gv.n = count_;
  gv.g = desc_.span();
  gv.off = off_.span();
  gv.geom = idx_.span();
  gv.elem = elem_.span();
  gv.shear = shear_.span();
  gv.force = block_force_.span();
  gv.tri = tri_.span();
  gv.torque = block_torque_.span();
  gv.load = load_.span();
  return gv;
}

void Walls::history(std::vector<Index>& off, std::vector<int>& wall, std::vector<Vec3>& shear) {
  off_.to_host(); idx_.to_host(); shear_.to_host();
  off = off_.to_vector();
  wall = idx_.to_vector();
  shear = shear_.to_vector();
}

std::size_t Walls::bytes() const {
  return off_.bytes() + idx_.bytes() + elem_.bytes() + shear_.bytes() + block_force_.bytes() + block_torque_.bytes() +
         load_.bytes() + tri_.bytes();
}

}  // namespace culm
