#include "core/mesh.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <unordered_map>

#include "core/deck.hpp"

namespace culm {
using namespace math;

namespace {

std::string show_vec(const double* p) {
  std::ostringstream os;
  os.precision(9);
  os << "(" << p[0] << ", " << p[1] << ", " << p[2] << ")";
  return os.str();
}

/// The triangles of a file as read: 9 coordinates each, and the line each begins on (ASCII).
struct RawMesh {
  std::vector<double> xyz;
  std::vector<long> line;
  std::size_t size() const { return xyz.size() / 9; }
};

void read_binary(std::ifstream& in, std::size_t count, RawMesh& raw) {
  raw.xyz.resize(9 * count);
  std::vector<unsigned char> rec(50);
  for (std::size_t k = 0; k < count; ++k) {
    in.read(reinterpret_cast<char*>(rec.data()), 50);
    for (int c = 0; c < 9; ++c) {
      // little-endian IEEE floats after the normal (which is not used: it follows from the
      // vertices' order)
      std::uint32_t u = static_cast<std::uint32_t>(rec[12 + 4 * c]) | static_cast<std::uint32_t>(rec[13 + 4 * c]) << 8 |
                        static_cast<std::uint32_t>(rec[14 + 4 * c]) << 16 |
                        static_cast<std::uint32_t>(rec[15 + 4 * c]) << 24;
      float f;
      std::memcpy(&f, &u, 4);
      raw.xyz[9 * k + c] = f;
    }
  }
}

/// ASCII STL: solid NAME, then facets (facet normal nx ny nz / outer loop / vertex x y z,
/// three times / endloop / endfacet), endsolid.
void read_ascii(const std::string& text, const std::string& file, RawMesh& raw) {
  std::istringstream in(text);
  std::string line;
  long lineno = 0;
  enum { Solid, Facet, Loop, Vertex, EndLoop, EndFacet, Done } state = Solid;
  int vertices = 0;
  const auto fail = [&](const std::string& what) {
    throw DeckError(file + ":" + std::to_string(lineno) + ": " + what + " (ASCII STL)");
  };
  while (std::getline(in, line)) {
    ++lineno;
    std::istringstream ls(line);
    std::string word;
    if (!(ls >> word)) continue;
    if (state == Done) fail("text after 'endsolid'");
    if (state == Solid) {
      if (word != "solid") fail("expected 'solid NAME', found '" + word + "'");
      state = Facet;
      continue;
    }
    if (state == Facet) {
      if (word == "endsolid") { state = Done; continue; }
      if (word != "facet") fail("expected 'facet normal nx ny nz' or 'endsolid', found '" + word + "'");
      raw.line.push_back(lineno);
      state = Loop;
      continue;
    }
    if (state == Loop) {
      std::string w2;
      if (word != "outer" || !(ls >> w2) || w2 != "loop") fail("expected 'outer loop', found '" + word + "'");
      state = Vertex;
      vertices = 0;
      continue;
    }
    if (state == Vertex) {
      if (word != "vertex") fail("expected 'vertex x y z' (the triangle's vertex " + std::to_string(vertices + 1) +
                                 "), found '" + word + "'");
      for (int c = 0; c < 3; ++c) {
        std::string num;
        if (!(ls >> num)) fail("expected three numbers after 'vertex'");
        char* end = nullptr;
        const double v = std::strtod(num.c_str(), &end);
        if (end == num.c_str() || *end != '\0') fail("expected a number, found '" + num + "'");
        raw.xyz.push_back(v);
      }
      if (++vertices == 3) state = EndLoop;
      continue;
    }
    if (state == EndLoop) {
      if (word != "endloop") fail("expected 'endloop' after three vertices, found '" + word + "'");
      state = EndFacet;
      continue;
    }
    if (state == EndFacet) {
      if (word != "endfacet") fail("expected 'endfacet', found '" + word + "'");
      state = Facet;
      continue;
    }
  }
  if (state != Done && state != Facet) fail("the file ends inside a facet");
}

/// The bits of a coordinate triple, for welding equal vertices.
struct Key {
  double x, y, z;
  bool operator==(const Key& o) const { return x == o.x && y == o.y && z == o.z; }
};
struct KeyHash {
  std::size_t operator()(const Key& k) const {
    std::uint64_t h = 1469598103934665603ull;
    for (double d : {k.x, k.y, k.z}) {
      std::uint64_t b;
      std::memcpy(&b, &d, 8);
      h = (h ^ b) * 1099511628211ull;
      h ^= h >> 29;
    }
    return static_cast<std::size_t>(h);
  }
};

/// n / |n| component by component with a division each (an axis-aligned normal is exact).
Vec3 divided_unit(Vec3 a) {
  const double l = norm(a);
  return Vec3{a.x / l, a.y / l, a.z / l};
}

}  // namespace

TriangleMesh read_stl(const std::string& path, const std::string& shown, double scale, Quat q, Vec3 t) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::exists(path, ec)) throw DeckError(shown + ": the mesh file does not exist");
  if (fs::is_directory(path, ec)) throw DeckError(shown + ": the mesh file is a directory, not an STL file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DeckError(shown + ": cannot open the mesh file");
  const auto size = static_cast<std::uintmax_t>(fs::file_size(path, ec));
  if (ec) throw DeckError(shown + ": cannot read the mesh file's size");
  if (size == 0) throw DeckError(shown + ": the mesh file is empty");
  RawMesh raw;
  bool binary = false;
  if (size >= 84) {
    char head[84];
    in.read(head, 84);
    std::uint32_t n = 0;
    for (int b = 0; b < 4; ++b) n |= static_cast<std::uint32_t>(static_cast<unsigned char>(head[80 + b])) << (8 * b);
    if (84 + 50 * static_cast<std::uintmax_t>(n) == size) {
      binary = true;
      read_binary(in, n, raw);
      if (!in) throw DeckError(shown + ": cannot read the mesh file's triangles");
    }
  }
  if (!binary) {
    in.clear();
    in.seekg(0);
    std::stringstream ss;
    ss << in.rdbuf();
    const std::string text = ss.str();
    std::size_t p = 0;
    while (p < text.size() && std::isspace(static_cast<unsigned char>(text[p]))) ++p;
    if (text.compare(p, 5, "solid") != 0)
      throw DeckError(shown + ": not an STL file: neither binary (84 + 50 n bytes for the n triangles its header "
                              "gives; it has " + std::to_string(size) + " bytes) nor ASCII (beginning 'solid')");
    for (char c : text)
      if (c == '\0') throw DeckError(shown + ": not an STL file: an ASCII STL (it begins 'solid') with a zero byte");
    read_ascii(text, shown, raw);
  }
  const std::size_t nt = raw.size();
  if (nt == 0) throw DeckError(shown + ": the mesh file holds no triangle");
  const auto where = [&](std::size_t k) {
    std::string w = shown + ": triangle " + std::to_string(k + 1);
    if (!raw.line.empty()) w += " (line " + std::to_string(raw.line[k]) + ")";
    return w;
  };
  for (std::size_t k = 0; k < nt; ++k) {
    const double* p = &raw.xyz[9 * k];
    for (int c = 0; c < 9; ++c)
      if (!std::isfinite(p[c]))
        throw DeckError(where(k) + ": vertex " + std::to_string(c / 3 + 1) + " has a coordinate that is not finite");
    const Vec3 a{p[0], p[1], p[2]}, b{p[3], p[4], p[5]}, c{p[6], p[7], p[8]};
    const double l2 = std::max(norm2(b - a), std::max(norm2(c - b), norm2(a - c)));
    if (!(norm(cross(b - a, c - a)) > 1e-12 * l2))
      throw DeckError(where(k) + ": degenerate (no area: its vertices " + show_vec(p) + ", " + show_vec(p + 3) +
                      ", " + show_vec(p + 6) + " are repeated or on one line)");
  }
  std::unordered_map<Key, int, KeyHash> index;
  std::vector<Vec3> vertices;
  std::vector<std::array<int, 3>> triangles(nt);
  for (std::size_t k = 0; k < nt; ++k)
    for (int a = 0; a < 3; ++a) {
      const double* p = &raw.xyz[9 * k + 3 * a];
      const Key key{p[0], p[1], p[2]};
      auto it = index.find(key);
      if (it == index.end()) {
        it = index.emplace(key, static_cast<int>(vertices.size())).first;
        vertices.push_back(rotate(q, scale * Vec3{p[0], p[1], p[2]}) + t);
      }
      triangles[k][a] = it->second;
    }
  TriangleMesh m = make_mesh(std::move(vertices), std::move(triangles), shown);
  // the placement may make a triangle degenerate to round-off (a scale far below 1)
  for (std::size_t k = 0; k < nt; ++k)
    if (!(m.area(k) > 0)) throw DeckError(where(k) + ": degenerate after the deck's scale and rotation");
  return m;
}

TriangleMesh make_mesh(std::vector<Vec3> vertices, std::vector<std::array<int, 3>> triangles, const std::string& file) {
  TriangleMesh m;
  m.file = file;
  m.vertices = std::move(vertices);
  m.triangles = std::move(triangles);
  const std::size_t nt = m.triangles.size();
  Vec3 lo = m.vertices[0], hi = lo;
  for (const Vec3& v : m.vertices)
    for (int a = 0; a < 3; ++a) { lo[a] = std::min(lo[a], v[a]); hi[a] = std::max(hi[a], v[a]); }
  m.centre = 0.5 * (lo + hi);
  for (const Vec3& v : m.vertices) m.radius = std::max(m.radius, norm(v - m.centre));
  double area = 0;
  Vec3 c;
  for (std::size_t k = 0; k < nt; ++k) {
    const auto& tr = m.triangles[k];
    const double ak = m.area(k);
    area += ak;
    c += (ak / 3.0) * (m.vertices[tr[0]] + m.vertices[tr[1]] + m.vertices[tr[2]]);
  }
  m.centroid = (1.0 / area) * c;
  return m;
}

Vec3 TriangleMesh::normal(std::size_t k) const {
  const auto& tr = triangles[k];
  const Vec3 a = vertices[tr[0]], b = vertices[tr[1]], c = vertices[tr[2]];
  return divided_unit(cross(b - a, c - a));
}

double TriangleMesh::area(std::size_t k) const {
  const auto& tr = triangles[k];
  const Vec3 a = vertices[tr[0]], b = vertices[tr[1]], c = vertices[tr[2]];
  return 0.5 * norm(cross(b - a, c - a));
}

kernels::MeshTriangle TriangleMesh::kernel_triangle(std::size_t k) const {
  kernels::MeshTriangle T;
  const auto& tr = triangles[k];
  double longest = 0, coord = 0;
  for (int a = 0; a < 3; ++a) {
    T.v[a] = vertices[tr[a]];
    const Vec3 e = vertices[tr[(a + 1) % 3]] - vertices[tr[a]];
    longest = std::max(longest, norm(e));
    coord = std::max(coord, std::max(std::fabs(T.v[a].x), std::max(std::fabs(T.v[a].y), std::fabs(T.v[a].z))));
  }
  T.n = normal(k);
  for (int a = 0; a < 3; ++a) T.m[a] = divided_unit(cross(T.n, T.v[(a + 1) % 3] - T.v[a]));
  T.tol = 1e-9 * longest + 4e-16 * coord;
  return T;
}

namespace {
/// The pose a segment reaches tau after its start: its start pose turned by tau times its
/// angular velocity about its origin and moved by tau times its velocity.
Pose carried(const MotionSegment& s, double tau) {
  const Quat r = from_rotation_vector(tau * s.angular_velocity);
  return Pose{normalized(r * s.at_start.q), s.origin + tau * s.velocity + rotate(r, s.at_start.s - s.origin)};
}
}  // namespace

void MeshMotion::prepare() {
  Pose p;
  for (MotionSegment& s : segments) {
    s.at_start = p;
    if (s.end < 1e299) p = carried(s, s.end - s.start);
  }
}

void MeshMotion::steer(double t, Vec3 v, bool in_place) {
  MotionSegment& run = segments.back();
  run.end = t;
  MotionSegment s;
  s.start = t;
  s.velocity = v;
  s.origin = run.origin;
  s.at_start = carried(run, run.end - run.start);  // the pose at t, as prepare() carries it
  if (in_place) run = s;
  else segments.push_back(s);
}

Pose MeshMotion::pose(double t, const ServoState& st) const {
  if (servo) return Pose{Quat{}, st.position * servo_spec.axis};
  if (tabled) {
    const MotionTable& T = table;
    const std::size_t n = T.time.size();
    double angle;
    Vec3 d;
    if (t <= T.time[0]) { angle = T.angle[0]; d = T.displacement[0]; }
    else if (t >= T.time[n - 1]) { angle = T.angle[n - 1]; d = T.displacement[n - 1]; }
    else {
      std::size_t j = static_cast<std::size_t>(std::upper_bound(T.time.begin(), T.time.end(), t) - T.time.begin()) - 1;
      const double u = (t - T.time[j]) / (T.time[j + 1] - T.time[j]);
      angle = T.angle[j] + u * (T.angle[j + 1] - T.angle[j]);
      d = T.displacement[j] + u * (T.displacement[j + 1] - T.displacement[j]);
    }
    const Quat r = from_rotation_vector(angle * T.axis);
    return Pose{r, T.origin + d - rotate(r, T.origin)};
  }
  Pose p;
  for (std::size_t k = segments.size(); k-- > 0;) {
    const MotionSegment& s = segments[k];
    if (t < s.start) continue;
    p = carried(s, std::min(t, s.end) - s.start);
    break;
  }
  if (vibrates && t >= vibration.start && t <= vibration.end)
    p.s += vibration.amplitude * std::sin(2.0 * pi * vibration.frequency * (t - vibration.start)) * vibration.axis;
  return p;
}

void MeshMotion::velocity(double t, const ServoState& st, Vec3 at, Vec3& v, Vec3& w) const {
  v = Vec3{};
  w = Vec3{};
  if (servo) {
    v = st.speed * servo_spec.axis;
    return;
  }
  if (tabled) {
    const MotionTable& T = table;
    const std::size_t n = T.time.size();
    if (n < 2 || t < T.time[0] || t >= T.time[n - 1]) return;
    std::size_t j = static_cast<std::size_t>(std::upper_bound(T.time.begin(), T.time.end(), t) - T.time.begin()) - 1;
    const double dt = T.time[j + 1] - T.time[j];
    const Vec3 dd = (1.0 / dt) * (T.displacement[j + 1] - T.displacement[j]);
    w = ((T.angle[j + 1] - T.angle[j]) / dt) * T.axis;
    const Pose p = pose(t, st);
    const Vec3 origin_now = p.apply(T.origin);
    v = dd + cross(w, at - origin_now);
    return;
  }
  for (std::size_t k = segments.size(); k-- > 0;) {
    const MotionSegment& s = segments[k];
    if (t < s.start) continue;
    if (t < s.end) {
      w = s.angular_velocity;
      v = s.velocity + cross(w, at - (s.origin + (t - s.start) * s.velocity));
    }
    break;
  }
  if (vibrates && t >= vibration.start && t < vibration.end)
    v += vibration.amplitude * 2.0 * pi * vibration.frequency *
         std::cos(2.0 * pi * vibration.frequency * (t - vibration.start)) * vibration.axis;
}

void MeshMotion::servo_step(ServoState& s, Vec3 force, double dt) const {
  const ServoSpec& sp = servo_spec;
  s.force = -dot(force, sp.axis);
  const double e = (sp.target - s.force) / sp.target;
  const double de = s.started != 0 ? (e - s.error) / dt : 0.0;
  const double u = sp.kp * e + sp.ki * (s.integral + e * dt) + sp.kd * de;
  if (u > 1.0 || u < -1.0) {
    s.speed = u > 0 ? sp.max_speed : -sp.max_speed;   // saturated: the integral holds (anti-windup)
  } else {
    s.integral += e * dt;
    s.speed = sp.max_speed * u;
  }
  s.position += s.speed * dt;
  s.error = e;
  s.started = 1;
}

void read_motion_table(const std::string& path, const std::string& shown, MotionTable& t) {
  std::ifstream in(path);
  if (!in) throw DeckError(shown + ": cannot open the motion table");
  std::string line;
  long lineno = 0;
  bool header_allowed = true;
  while (std::getline(in, line)) {
    ++lineno;
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    for (char& c : line)
      if (c == ',' || c == ';' || c == '\t') c = ' ';
    std::istringstream ls(line);
    std::vector<std::string> words;
    for (std::string w; ls >> w;) words.push_back(w);
    if (words.empty()) continue;
    std::vector<double> row;
    bool numeric = true;
    for (const auto& w : words) {
      char* end = nullptr;
      const double v = std::strtod(w.c_str(), &end);
      if (end == w.c_str() || *end != '\0') { numeric = false; break; }
      row.push_back(v);
    }
    if (!numeric && header_allowed) { header_allowed = false; continue; }
    const std::string at = shown + ":" + std::to_string(lineno) + ": ";
    if (!numeric || row.size() != 5)
      throw DeckError(at + "expected a row of five numbers: time, dx, dy, dz, angle (s, m, m, m, rad)");
    for (double v : row)
      if (!std::isfinite(v)) throw DeckError(at + "a value that is not finite");
    if (!t.time.empty() && !(row[0] > t.time.back()))
      throw DeckError(at + "the times must increase from row to row");
    header_allowed = false;
    t.time.push_back(row[0]);
    t.displacement.push_back(Vec3{row[1], row[2], row[3]});
    t.angle.push_back(row[4]);
  }
  if (t.time.empty()) throw DeckError(shown + ": the motion table has no rows (time, dx, dy, dz, angle)");
}

}  // namespace culm
