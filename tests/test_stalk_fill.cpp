// The stalk packing generator, [[stalk_fill]] (core/stalk_fill.hpp, docs/bales.md): the
// requested count, mass and solid fraction; no element of one stalk within the gap of an
// element of another (brute force over all pairs, segment distances by 1-D minimisation
// independent of the generator's); bonds only within a stalk, also where stalks touch; the
// node pattern (15 hollow rings, then 1 filled) and the linear taper of diameter and bond
// stiffness along a long stalk; chopped pieces cut at ring boundaries within their length
// distribution; mass and bulk density summed in the test from each element's radius and
// length (capsule volume pi r^2 (L - 2 r / 3)); the same fill bit for bit at 1 and 2
// threads; bad keys and unreachable targets refused (DeckError: exit 2).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "backends/backend.hpp"
#include "core/deck.hpp"
#include "core/scene.hpp"
#include "core/simulation.hpp"
#include "mesh_helpers.hpp"
#include "test_helpers.hpp"

namespace {
using culm::Index;
using culm::Simulation;
using culm::math::Vec3;
using culm::test::kPi;

const char* kPhysics = R"(
[simulation]
duration = 1.0e-5
seed = 7
[materials.internode]
youngs_modulus = 4.0e9
poisson = 0.30
density = 527.87
[materials.node]
youngs_modulus = 6.0e9
poisson = 0.30
density = 785.51
[contacts.default]
restitution = 0.40
static_friction = 0.40
rolling_friction = 0.185
[bonds.internode-internode]
normal_stiffness = 1.65e11
shear_stiffness = 6.0e10
normal_strength = 1.5e8
shear_strength = 6.0e7
disk_scale = 1.4175
[bonds.internode-node]
normal_stiffness = 1.4375e11
shear_stiffness = 6.0e10
normal_strength = 1.0e8
shear_strength = 3.0e7
disk_scale = 1.4625
[bonds.node-node]
normal_stiffness = 3.0e11
shear_stiffness = 1.2e11
normal_strength = 3.0e8
shear_strength = 1.2e8
disk_scale = 1.35
)";

struct Built {
  Simulation sim;
  culm::PhysicsSetup setup;
};

void build(Built& b, const std::string& fill, const std::vector<std::string>& sets = {}) {
  culm::Deck deck = culm::Deck::parse_string(std::string(kPhysics) + fill, "fill.toml", sets);
  culm::build_scene(deck, b.sim, b.setup);
}

/// Distance of two segments P + s d, Q + t e (s, t in [0, 1]) by golden-section search over
/// s of the exact minimum over t (a convex function of s): independent of kernels/capsule.hpp.
double segment_distance(Vec3 P, Vec3 d, Vec3 Q, Vec3 e) {
  using culm::math::dot;
  using culm::math::norm;
  const auto at = [&](double s) {
    const Vec3 p = P + s * d;
    const double ee = dot(e, e);
    const double t = ee > 0 ? std::clamp(dot(p - Q, e) / ee, 0.0, 1.0) : 0.0;
    return norm(p - (Q + t * e));
  };
  double a = 0, b = 1;
  const double g = (std::sqrt(5.0) - 1) / 2;
  for (int k = 0; k < 80; ++k) {
    const double c = b - g * (b - a), dd = a + g * (b - a);
    if (at(c) < at(dd)) b = dd; else a = c;
  }
  return std::min({at(0.5 * (a + b)), at(0.0), at(1.0)});
}

/// Surface gap of elements i and j (negative: overlap); 1 m where their bounding spheres
/// keep them 1 mm apart or more.
double gap_of(const culm::ParticleStore& P, Index i, Index j) {
  const double bound = P.hl[i] + P.hl[j] + P.radius[i] + P.radius[j] + 1e-3;
  if (culm::math::norm(P.x[i] - P.x[j]) > bound) return 1.0;
  const Vec3 ai = culm::math::axis_z(P.q[i]), aj = culm::math::axis_z(P.q[j]);
  return segment_distance(P.x[i] - P.hl[i] * ai, (2 * P.hl[i]) * ai, P.x[j] - P.hl[j] * aj, (2 * P.hl[j]) * aj) -
         P.radius[i] - P.radius[j];
}

/// Mass and element volume summed from each element's radius and tip-to-tip length.
void sum_elements(const Simulation& sim, double& mass, double& volume) {
  mass = volume = 0;
  const culm::ParticleStore& P = sim.particles;
  for (Index k = 0; k < P.size(); ++k) {
    const double r = P.radius[k], L = P.length(k);
    const double v = kPi * r * r * (L - 2.0 * r / 3.0);
    volume += v;
    mass += v * sim.tables.materials[static_cast<std::size_t>(P.type[k])].density;
  }
}

/// A fill of the box [0, max]: its keys `head`, then the region, then `tail`.
std::string box_fill(const std::string& head, const std::string& max, const std::string& tail) {
  return "[[stalk_fill]]\n" + head + "[stalk_fill.region]\nmin = [0.0, 0.0, 0.0]\nmax = " + max + "\n" + tail;
}

const char* kSmallChopped = R"(
[[stalk_fill]]
count = 60
orientation = "isotropic"
gap = 2.0e-4
[stalk_fill.region]
min = [0.0, 0.0, 0.0]
max = [0.15, 0.15, 0.15]
[stalk_fill.length]
value = 1.0
[stalk_fill.pieces]
distribution = "uniform"
min = 0.05
max = 0.1
)";

}  // namespace

TEST_CASE("stalk fill: the requested count, no two stalks within the gap, bonds only within a stalk",
          "[stalk_fill]") {
  Built b;
  build(b, kSmallChopped);
  const culm::ParticleStore& P = b.sim.particles;
  REQUIRE(b.setup.fills.size() == 1);
  CHECK(b.setup.fills[0].stalks == 60);
  std::set<int> groups(b.sim.bond_group.begin(), b.sim.bond_group.end());
  CHECK(groups.size() == 60);
  CHECK(static_cast<Index>(b.sim.bond_group.size()) == P.size());
  // brute force over every pair of elements of different stalks: the gap is 0.2 mm
  double closest = 1e300;
  for (Index i = 0; i < P.size(); ++i)
    for (Index j = i + 1; j < P.size(); ++j)
      if (b.sim.bond_group[i] != b.sim.bond_group[j]) closest = std::min(closest, gap_of(P, i, j));
  CHECK(closest >= 2.0e-4 * (1 - 1e-9));
  // every element inside the region
  for (Index k = 0; k < P.size(); ++k) {
    const Vec3 a = culm::math::axis_z(P.q[k]);
    for (const double s : {-1.0, 1.0}) {
      const Vec3 tip = P.x[k] + s * P.hl[k] * a;
      for (const double c : {tip.x, tip.y, tip.z}) {
        CHECK(c - P.radius[k] >= -1e-12);
        CHECK(c + P.radius[k] <= 0.15 + 1e-12);
      }
    }
  }
  // pieces of 50-100 mm cut at ring boundaries: 5 to 10 rings of 12 or 13 elements, bonded
  std::map<int, Index> per_stalk;
  for (int g : b.sim.bond_group) per_stalk[g]++;
  for (const auto& kv : per_stalk) {
    CHECK(kv.second >= 5 * 12);
    CHECK(kv.second <= 10 * 12 + 1);
  }
  REQUIRE(b.sim.bonds.size() > 0);
  for (Index k = 0; k < b.sim.bonds.size(); ++k)
    CHECK(b.sim.bond_group[b.sim.bonds.i[k]] == b.sim.bond_group[b.sim.bonds.j[k]]);
}

TEST_CASE("stalk fill: stalks that touch at creation stay unbonded to one another", "[stalk_fill]") {
  // two pieces of 6 rings side by side, their outer surfaces touching (centre distance twice
  // the node ring's outer radius: the facing elements of the node rings touch, those of the
  // internode rings lie 0.19 mm apart, beyond the bonding distance of 0.154 mm); bond
  // creation by contact bonds each piece within itself only
  culm::Simulation grouped, free;
  const auto make = [](culm::Simulation& sim) {
  sim.tables.materials = {{"internode", 4e9, 0.30, 527.87}, {"node", 6e9, 0.30, 785.51}};
  sim.tables.resize(1);
  const culm::PairCoefficients pc{0.4, 0.4, 0.185, true};
  for (int a = 0; a < 2; ++a)
    for (int c = a; c < 2; ++c) sim.tables.set_contact(0, a, c, pc);
  sim.tables.set_bond(0, 0, 0, culm::BondPairParams{1.65e11, 6e10, 1.5e8, 6e7, 1.4175, true});
  sim.tables.set_bond(0, 0, 1, culm::BondPairParams{1.4375e11, 6e10, 1e8, 3e7, 1.4625, true});
  sim.tables.set_bond(0, 1, 1, culm::BondPairParams{3e11, 1.2e11, 3e8, 1.2e8, 1.35, true});
  sim.settings.bond_model.contact_radius_factor = 1.1;
  const culm::StalkGeometry g;
  culm::StalkPiece piece;
  piece.rings = 6;
  piece.stalk_rings = 16;
  piece.offset = 10;   // ring 5 of the piece is ring 15 of the stalk: a node
  const double R_out = g.ring_radius(g.node_radius) + g.node_radius;
  culm::StalkPose a, c;
  a.center = Vec3{0, 0, 0};
  c.center = Vec3{0, 2 * R_out, 0};
  a.normal = c.normal = Vec3{0, 1, 0};   // an element of each ring at phi = 0 faces the other piece
  culm::add_piece(sim, g, piece, a, 1);
  culm::add_piece(sim, g, piece, c, 2);
  };
  make(grouped);
  make(free);
  culm::Simulation& sim = grouped;
  const culm::ParticleStore& P = sim.particles;
  REQUIRE(P.size() == 2 * (6 * 12 + 1));
  double closest = 1e300;
  for (Index i = 0; i < P.size(); ++i)
    for (Index j = i + 1; j < P.size(); ++j)
      if (sim.bond_group[i] != sim.bond_group[j]) closest = std::min(closest, gap_of(P, i, j));
  CHECK(std::fabs(closest) < 1e-12);   // touching
  sim.create_bonds_by_contact(1.1);
  // each piece as the paper's sample (docs/model.md 1.2): 12 bonds in each ring, 12 tip to
  // tip between neighbouring rings, 12 from the node's centre element to its ring
  CHECK(sim.bonds.size() == 2 * (6 * 12 + 5 * 12 + 12));
  for (Index k = 0; k < sim.bonds.size(); ++k)
    CHECK(sim.bond_group[sim.bonds.i[k]] == sim.bond_group[sim.bonds.j[k]]);
  // without the groups, the touching node rings bond to one another
  free.bond_group.clear();
  free.create_bonds_by_contact(1.1);
  CHECK(free.bonds.size() > sim.bonds.size());
}

TEST_CASE("stalk fill: a long stalk's node pattern and its taper of diameter and bond stiffness", "[stalk_fill]") {
  Built b;
  build(b, R"(
[[stalk_fill]]
count = 1
[stalk_fill.region]
min = [-1.5, -1.5, 0.0]
max = [1.5, 1.5, 0.01]
[stalk_fill.stalk]
taper = 0.3
stiffness_taper = 0.4
curvature = 0.5
[stalk_fill.length]
value = 2.0
)");
  const culm::ParticleStore& P = b.sim.particles;
  // 200 rings: ring k (from the base) filled when (k + 1) % 16 == 0, 12 nodes in all
  const int rings = 200;
  Index at = 0;
  int nodes = 0;
  std::vector<Index> first(rings);
  for (int k = 0; k < rings; ++k) {
    first[k] = at;
    const bool filled = (k + 1) % 16 == 0;
    const double f = 1.0 - 0.3 * k / (rings - 1.0);
    const double r = f * (filled ? 1.58e-3 : 1.54e-3) / 2;
    for (int m = 0; m < 12; ++m) {
      REQUIRE(at + m < P.size());
      CHECK(P.radius[at + m] == Approx(r).epsilon(1e-12));
      CHECK(P.type[at + m] == (filled ? 1 : 0));
    }
    at += 12;
    if (filled) {
      ++nodes;
      // the centre element fills the node ring: R_c - r_B = r_B / sin(15 deg) - r_B
      CHECK(P.radius[at] == Approx(r / std::sin(kPi / 12) - r).epsilon(1e-12));
      ++at;
    }
  }
  CHECK(at == P.size());
  CHECK(nodes == 12);
  // the bond stiffness: the mean of the two rings' factors, 1 - 0.4 k / 199; ring bonds of
  // ring k (both elements in ring k, internode) against the untapered 1.65e11 N/m3
  std::vector<int> ring_of(static_cast<std::size_t>(P.size()));
  for (int k = 0; k < rings; ++k)
    for (Index e = first[k]; e < (k + 1 < rings ? first[k + 1] : P.size()); ++e) ring_of[e] = k;
  int checked = 0;
  for (Index k = 0; k < b.sim.bonds.size(); ++k) {
    const int i = b.sim.bonds.i[k], j = b.sim.bonds.j[k];
    const int ri = ring_of[i], rj = ring_of[j];
    if (P.type[i] != 0 || P.type[j] != 0) continue;
    const double f = 1.0 - 0.4 * 0.5 * (ri + rj) / (rings - 1.0);
    const culm::kernels::BondParams& bp = b.sim.bonds.params_of(k);
    CHECK(bp.Sn == Approx(1.65e11 * f).epsilon(1e-12));
    CHECK(bp.St == Approx(6.0e10 * f).epsilon(1e-12));
    ++checked;
  }
  CHECK(checked > 2000);
  // the curved axis: the chord of 1.99 m between the end rings' centres on an arc of
  // curvature 0.5/m is 2 sin(0.5 x 1.99 / 2) / 0.5
  Vec3 m0{}, m1{};
  for (int m = 0; m < 12; ++m) { m0 += P.x[first[0] + m]; m1 += P.x[first[rings - 1] + m]; }
  CHECK(culm::math::norm((1.0 / 12) * (m1 - m0)) == Approx(2 * std::sin(0.5 * 1.99 / 2) / 0.5).epsilon(1e-9));
}

TEST_CASE("stalk fill: mass and solid-fraction targets, bulk density from the elements", "[stalk_fill]") {
  Built b;
  build(b, box_fill("mass = 0.02\n", "[0.1, 0.1, 0.1]", R"(
[stalk_fill.length]
value = 0.6
[stalk_fill.pieces]
distribution = "table"
lengths = [0.05, 0.07, 0.1]
weights = [1.0, 1.0, 2.0]
)"));
  double mass = 0, volume = 0;
  sum_elements(b.sim, mass, volume);
  const culm::FillResult& r = b.setup.fills[0];
  CHECK(r.mass == Approx(mass).epsilon(1e-12));
  // the last piece took the mass over 20 g: at most one piece of 10 rings more
  CHECK(mass >= 0.02);
  CHECK(mass < 0.02 + 10 * 12 * 1.1e-5);
  CHECK(r.bulk_density() == Approx(mass / 1e-3).epsilon(1e-12));
  CHECK(r.solid_fraction() == Approx(volume / 1e-3).epsilon(1e-12));

  Built c;
  build(c, R"(
[[stalk_fill]]
solid_fraction = 0.05
orientation = "cone"
cone_degrees = 5
[stalk_fill.region]
shape = "cylinder"
center = [0.0, 0.0, 0.0]
axis = [0.0, 0.0, 1.0]
radius = 0.05
length = 0.1
[stalk_fill.length]
value = 0.08
)");
  sum_elements(c.sim, mass, volume);
  const double V = kPi * 0.05 * 0.05 * 0.1;
  CHECK(volume / V >= 0.05);
  CHECK(c.setup.fills[0].solid_fraction() == Approx(volume / V).epsilon(1e-12));
  // every element inside the cylinder, its axis within 5 degrees of the cone's
  const culm::ParticleStore& P = c.sim.particles;
  for (Index k = 0; k < P.size(); ++k) {
    const Vec3 a = culm::math::axis_z(P.q[k]);
    CHECK(a.z >= std::cos(5.0 * kPi / 180) - 1e-12);
    for (const double s : {-1.0, 1.0}) {
      const Vec3 tip = P.x[k] + s * P.hl[k] * a;
      CHECK(std::hypot(tip.x, tip.y) + P.radius[k] <= 0.05 + 1e-12);
      CHECK(std::fabs(tip.z) + P.radius[k] <= 0.05 + 1e-12);
    }
  }
}

TEST_CASE("stalk fill: planar layers, their stalks within the spread of the layer's direction", "[stalk_fill]") {
  Built b;
  build(b, box_fill("count = 80\nspread_degrees = 5\n", "[0.3, 0.3, 0.0235]", "[stalk_fill.length]\nvalue = 0.1\n"));
  const culm::ParticleStore& P = b.sim.particles;
  // layers 7.785 mm thick (outer diameter 7.685 mm and the gap) from z = 0: the element
  // axes lie in the plane z = const of their layer, within 2 x 5 degrees of one another
  REQUIRE(b.setup.fills[0].stalks == 80);
  CHECK(b.setup.fills[0].layers >= 2);
  std::map<int, std::vector<Vec3>> by_layer;
  for (Index k = 0; k < P.size(); ++k) {
    const Vec3 a = culm::math::axis_z(P.q[k]);
    CHECK(std::fabs(a.z) < 1e-12);
    // the layer of the element's ring centre: its stalk's axis height
    by_layer[static_cast<int>(std::floor(P.x[k].z / 7.785e-3))].push_back(a);
  }
  for (const auto& kv : by_layer)
    for (const Vec3& a : kv.second) {
      const double c = std::fabs(culm::math::dot(a, kv.second.front()));
      CHECK(c >= std::cos(10.0 * kPi / 180) - 1e-12);
    }
}

TEST_CASE("stalk fill: a heading gives every layer its direction: a long narrow chamber of whole stalks along it, "
          "within the spread", "[stalk_fill]") {
  // 10 stalks of 0.5 m in a 0.6 x 0.06 m box of 3 layers (it takes 11): they fit only along
  // x, so a layer whose direction were drawn across the box would take none; the heading's
  // component along `direction` (z) is dropped
  Built b;
  build(b, box_fill("count = 10\nspread_degrees = 3\nheading = [1.0, 0.0, 0.5]\n", "[0.6, 0.06, 0.0235]",
                    "[stalk_fill.length]\nvalue = 0.5\n"));
  const culm::ParticleStore& P = b.sim.particles;
  REQUIRE(b.setup.fills[0].stalks == 10);
  for (Index k = 0; k < P.size(); ++k) {
    const Vec3 a = culm::math::axis_z(P.q[k]);
    CHECK(std::fabs(a.z) < 1e-12);
    CHECK(std::fabs(a.x) >= std::cos(3.0 * kPi / 180) - 1e-12);
  }
  // a heading along the layers' normal, or with an isotropic fill, is refused
  Built c, d;
  CHECK_THROWS_AS(build(c, box_fill("count = 1\nheading = [0.0, 0.0, 2.0]\n", "[0.6, 0.06, 0.0235]",
                                    "[stalk_fill.length]\nvalue = 0.5\n")),
                  culm::DeckError);
  CHECK_THROWS_AS(build(d, box_fill("count = 1\norientation = \"isotropic\"\nheading = [1.0, 0.0, 0.0]\n",
                                    "[0.6, 0.6, 0.6]", "[stalk_fill.length]\nvalue = 0.5\n")),
                  culm::DeckError);
}

TEST_CASE("stalk fill: the same fill bit for bit at 1 and 2 threads", "[stalk_fill]") {
  Built a, b;
  culm::backend::set_threads(1);
  build(a, kSmallChopped);
  culm::backend::set_threads(2);
  build(b, kSmallChopped);
  const culm::ParticleStore &P = a.sim.particles, &Q = b.sim.particles;
  REQUIRE(P.size() == Q.size());
  REQUIRE(a.sim.bonds.size() == b.sim.bonds.size());
  bool same = true;
  for (Index k = 0; k < P.size(); ++k)
    same = same && culm::test::same_bits(std::vector<Vec3>{P.x[k]}, std::vector<Vec3>{Q.x[k]}) &&
           P.q[k].w == Q.q[k].w && P.q[k].x == Q.q[k].x && P.q[k].y == Q.q[k].y && P.q[k].z == Q.q[k].z &&
           P.radius[k] == Q.radius[k];
  CHECK(same);
  bool bonds = true;
  for (Index k = 0; k < a.sim.bonds.size(); ++k)
    bonds = bonds && a.sim.bonds.i[k] == b.sim.bonds.i[k] && a.sim.bonds.j[k] == b.sim.bonds.j[k];
  CHECK(bonds);
}

namespace {

/// A chopped fill of 30 pieces of 50-100 mm into `region` (its [stalk_fill.region] lines).
std::string chopped_into(const std::string& region) {
  return "[[stalk_fill]]\ncount = 30\norientation = \"isotropic\"\ngap = 2.0e-4\n[stalk_fill.region]\n" + region +
         "[stalk_fill.length]\nvalue = 1.0\n[stalk_fill.pieces]\ndistribution = \"uniform\"\nmin = 0.05\nmax = 0.1\n";
}

/// The mesh's triangles written as a binary STL file (its coordinates exact in float).
std::string stl_of(const culm::test::ScratchDir& dir, const culm::TriangleMesh& m, const std::string& name) {
  const culm::test::fs::path path = dir.path / name;
  culm::test::write_binary_stl(path, culm::test::float_triangles(m));
  return path.string();
}

}  // namespace

TEST_CASE("stalk fill: a closed mesh of a box's faces as the region (shape = \"mesh\") gives the box's fill bit for "
          "bit: the winding number's inside and the distance to the faces are the box's",
          "[stalk_fill]") {
  culm::test::ScratchDir dir("fill_mesh_box");
  // 0.125 m and 0.5 x 0.125 m: exact in the STL's floats
  const std::string stl = stl_of(dir, culm::test::box_mesh(Vec3{0, 0, 0}, Vec3{0.125, 0.125, 0.125}, 2), "box.stl");
  Built a, b;
  build(a, chopped_into("min = [0.0, 0.0, 0.0]\nmax = [0.125, 0.125, 0.125]\n"));
  build(b, chopped_into("shape = \"mesh\"\nfile = \"" + stl + "\"\n"));
  REQUIRE(a.setup.fills[0].stalks == 30);
  CHECK(b.setup.fills[0].stalks == 30);
  CHECK(b.setup.fills[0].region_volume == Approx(std::pow(0.125, 3)).epsilon(1e-12));
  const culm::ParticleStore &P = a.sim.particles, &Q = b.sim.particles;
  REQUIRE(Q.size() == P.size());
  Index same = 0;
  for (Index k = 0; k < P.size(); ++k) same += P.x[k].x == Q.x[k].x && P.x[k].y == Q.x[k].y && P.x[k].z == Q.x[k].z;
  CHECK(same == P.size());
}

TEST_CASE("stalk fill: a region that is not convex (a closed mesh of two boxes 10 mm apart): every element inside "
          "one box with the gap's half to its faces, none across the space between, both boxes filled, "
          "and an open mesh is refused",
          "[stalk_fill]") {
  culm::test::ScratchDir dir("fill_mesh_two");
  const Vec3 lo1{0, 0, 0}, hi1{0.0625, 0.125, 0.125}, lo2{0.0725, 0, 0}, hi2{0.135, 0.125, 0.125};
  culm::TriangleMesh m1 = culm::test::box_mesh(lo1, hi1, 1), m2 = culm::test::box_mesh(lo2, hi2, 1);
  std::vector<Vec3> v = m1.vertices;
  std::vector<std::array<int, 3>> t = m1.triangles;
  const int shift = static_cast<int>(v.size());
  v.insert(v.end(), m2.vertices.begin(), m2.vertices.end());
  for (auto tr : m2.triangles) t.push_back({tr[0] + shift, tr[1] + shift, tr[2] + shift});
  const std::string stl = stl_of(dir, culm::make_mesh(v, t, "two"), "two.stl");
  Built b;
  build(b, chopped_into("shape = \"mesh\"\nfile = \"" + stl + "\"\n"));
  REQUIRE(b.setup.fills[0].stalks == 30);
  const double box_volume = 0.0625 * 0.125 * 0.125;
  // the boxes' corners in float, as the STL holds them
  CHECK(b.setup.fills[0].region_volume == Approx(box_volume + double(float(0.135) - float(0.0725)) * 0.125 * 0.125));
  const culm::ParticleStore& P = b.sim.particles;
  const auto within = [&](Vec3 y, double m, Vec3 lo, Vec3 hi) {
    return y.x >= lo.x + m && y.x <= hi.x - m && y.y >= lo.y + m && y.y <= hi.y - m && y.z >= lo.z + m &&
           y.z <= hi.z - m;
  };
  const Vec3 lo2f{double(float(0.0725)), 0, 0}, hi2f{double(float(0.135)), 0.125, 0.125};
  std::set<int> in1, in2;
  Index outside = 0;
  for (Index k = 0; k < P.size(); ++k) {
    const Vec3 a = culm::math::axis_z(P.q[k]);
    const Vec3 e0 = P.x[k] - P.hl[k] * a, e1 = P.x[k] + P.hl[k] * a;
    // the element's capsule: its axis's ends with its radius (the ring's envelope holds it)
    const double m = P.radius[k] - 1e-12;
    if (within(e0, m, lo1, hi1) && within(e1, m, lo1, hi1)) in1.insert(b.sim.bond_group[k]);
    else if (within(e0, m, lo2f, hi2f) && within(e1, m, lo2f, hi2f)) in2.insert(b.sim.bond_group[k]);
    else ++outside;
  }
  CHECK(outside == 0);
  CHECK(!in1.empty());
  CHECK(!in2.empty());
  // a stalk lies in one box only
  for (int g : in1) CHECK(in2.count(g) == 0);
  // the box without its top: not closed
  const std::string open = stl_of(dir, culm::test::box_mesh(lo1, hi1, 1, true), "open.stl");
  Built c;
  try {
    build(c, chopped_into("shape = \"mesh\"\nfile = \"" + open + "\"\n"));
    FAIL("an open mesh was taken as a region");
  } catch (const culm::DeckError& e) {
    CHECK(std::string(e.what()).find("expected a closed mesh") != std::string::npos);
    CHECK(std::string(e.what()).find("region") != std::string::npos);
  }
}

TEST_CASE("stalk fill: a region far longer in one direction than in the others places its stalks (the placement "
          "grid's cells are capped by their count, not by the region's volume alone)",
          "[stalk_fill]") {
  // 1e19 x 0.15 x 0.15 m: a cube root of the volume over 8e6 gave cells of 3.6 km, and
  // 2.8e15 of them along x (a bad_alloc the deck fuzzer found)
  Built b;
  build(b, chopped_into("min = [0.0, 0.0, 0.0]\nmax = [1.0e19, 0.15, 0.15]\n"));
  REQUIRE(b.setup.fills.size() == 1);
  CHECK(b.setup.fills[0].stalks == 30);
}

TEST_CASE("stalk fill: bad keys and targets out of reach are refused", "[stalk_fill]") {
  const auto refused = [](const std::string& fill, const std::string& words) {
    Built b;
    try {
      build(b, fill);
    } catch (const culm::DeckError& e) {
      INFO(e.what());
      CHECK(std::string(e.what()).find(words) != std::string::npos);
      return;
    }
    FAIL("accepted: " << fill);
  };
  const std::string region = "[stalk_fill.region]\nmin = [0.0, 0.0, 0.0]\nmax = [0.1, 0.1, 0.1]\n"
                             "[stalk_fill.length]\nvalue = 0.08\n";
  refused("[[stalk_fill]]\ncount = 2\nmass = 0.1\n" + region, "exactly one target");
  refused("[[stalk_fill]]\n" + region, "exactly one target");
  refused("[[stalk_fill]]\ncount = 2\norientation = \"isotropic\"\nplacement = \"layers\"\n" + region, "planar");
  refused("[[stalk_fill]]\ncount = 2\ncolour = 1\n" + region, "colour");
  refused("[[stalk_fill]]\ncount = 2\n" + region + "[stalk_fill.stalk]\ncurvature = 5.0\n", "gentle");
  refused("[[stalk_fill]]\ncount = 2\n" + region + "[stalk_fill.pieces]\nvalue = 0.5\n", "no longer than");
  refused("[[stalk_fill]]\ncount = 2\n[stalk_fill.region]\nmin = [0.0, 0.0, 0.0]\nmax = [0.1, 0.1, 0.1]\n"
          "[stalk_fill.length]\ndistribution = \"table\"\nlengths = [0.05, 0.1]\nweights = [1.0]\n",
          "weights");
  // a solid fraction isotropic rods cannot reach: refused with what it reached
  refused("[[stalk_fill]]\nsolid_fraction = 0.5\norientation = \"isotropic\"\nattempts = 200\n" + region,
          "takes no more");
  // a stalk longer than the region
  refused("[[stalk_fill]]\ncount = 1\n[stalk_fill.region]\nmin = [0.0, 0.0, 0.0]\nmax = [0.1, 0.1, 0.1]\n"
          "[stalk_fill.length]\nvalue = 0.5\n",
          "takes no more");
}
