// Triangle-mesh walls (docs/meshes.md), part 2: a sphere against a mesh's edges and
// vertices (Hertz), a rotating drum, the servo, the candidate search, the meshes' motion
// and torque.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <random>

#include "kernels/walls.hpp"
#include "mesh_helpers.hpp"
#include "test_helpers.hpp"

using namespace culm;
using namespace culm::test;
namespace T = culm::test;
using culm::math::Vec3;

TEST_CASE("a sphere against a mesh's convex edge and vertex: the Hertz force of its distance from the edge or "
          "vertex, along the line to it (static, rel 1e-10), and an elastic impact's largest overlap and force, "
          "contact time and rebound (Hertz's impact: 1 %)",
          "[meshes][hertz]") {
  const Material A = T::internode(), S = T::steel();
  const double r = 1e-3, L = 10e-3;
  const Geometry cube = mesh_wall(1, box_mesh(Vec3{0, 0, 0}, Vec3{L, L, L}, 2));
  const double Es = T::estar(A, S);
  // the closest points: on the edge x = z = L (at y = 0.3 L, within one of its two
  // triangles' edges), and the vertex (L, L, L); the directions out of them
  struct Target { const char* what; Vec3 q, u; };
  const Target targets[] = {{"edge", Vec3{L, 0.3 * L, L}, math::unit(Vec3{std::cos(0.5), 0, std::sin(0.5)})},
                            {"vertex", Vec3{L, L, L}, math::unit(Vec3{1, 1.3, 0.8})}};
  for (const Target& tg : targets) {
    SECTION(std::string("static: ") + tg.what) {
      for (const double delta : {1e-7, 1e-6, 1e-5}) {
        Simulation sim;
        T::setup_tables(sim, {A, S}, T::coefficients(0.5, 0.5, 0.0));
        ParticleSpec p = T::sphere(sim, 0, tg.q + (r - delta) * tg.u, r);
        p.frozen = true;
        sim.particles.add(p);
        sim.geometries.push_back(cube);
        sim.initialize();
        sim.step();
        const Vec3 f = -1.0 * sim.geometry_force(0);   // on the sphere
        const double want = T::hertz_force(Es, r, delta);
        INFO(tg.what << " delta " << delta << ": force " << f.x << " " << f.y << " " << f.z << ", Hertz " << want);
        CHECK(math::norm(f - want * tg.u) <= 1e-10 * want);
      }
    }
    SECTION(std::string("impact: ") + tg.what) {
      Simulation sim;
      T::setup_tables(sim, {A, S}, T::coefficients(1.0, 0.5, 0.0));
      const double v0 = 0.5, gap = 2e-5;
      sim.particles.add(T::sphere(sim, 0, tg.q + (r + gap) * tg.u, r, -v0 * tg.u));
      sim.geometries.push_back(cube);
      sim.initialize();
      const double m = sim.particles.mass[0];
      double dmax = 0, fmax = 0, t_in = -1, t_out = -1;
      while (sim.time() < 2e-4) {
        sim.step();
        const double d = r - math::norm(sim.particles.x[0] - tg.q);
        const double f = math::norm(sim.geometry_force(0));
        dmax = std::max(dmax, d);
        fmax = std::max(fmax, f);
        if (f > 0 && t_in < 0) t_in = sim.time();
        if (f == 0 && t_in > 0 && t_out < 0) t_out = sim.time();
      }
      // Hertz's impact of a sphere on a rigid body (R* = r, m* = m; docs/model.md 2)
      const double d_h = std::pow(15.0 * m * v0 * v0 / (16.0 * Es * std::sqrt(r)), 0.4);
      const double f_h = T::hertz_force(Es, r, d_h);
      const double t_h = 2.9432 * d_h / v0;
      const Vec3 v = sim.particles.v[0];
      INFO(tg.what << ": largest overlap " << dmax << " (Hertz " << d_h << "), force " << fmax << " (" << f_h
                   << "), contact time " << t_out - t_in << " (" << t_h << "), rebound " << v.x << " " << v.y << " "
                   << v.z << ", dt " << sim.dt());
      CHECK(std::fabs(dmax / d_h - 1) < 0.01);
      CHECK(std::fabs(fmax / f_h - 1) < 0.01);
      CHECK(std::fabs((t_out - t_in) / t_h - 1) < 0.01 + sim.dt() / t_h);
      CHECK(math::norm(v - v0 * tg.u) < 0.01 * v0);
    }
  }
}

TEST_CASE("a rotating drum: a sphere at rest in the drum's frame (on a circle with the drum, spinning with it) feels "
          "no tangential force (below 1e-5 of the normal force: round-off) and stays at rest there, and against the same drum at "
          "rest it slides (friction mu F_n)",
          "[meshes][motion]") {
  const Material A = T::internode(), S = T::steel();
  const double R = 20e-3, Ld = 10e-3, r = 1e-3, omega = 10.0;
  const int segments = 48;
  const TriangleMesh drum_mesh = T::drum(R, Ld, segments);
  // a facet's middle: the apothem R cos(pi / segments) from the axis, at angle phi
  const double phi = 2 * kPi * 5.5 / segments, apothem = R * std::cos(kPi / segments);
  const Vec3 radial{std::cos(phi), 0, std::sin(phi)};
  for (const bool rotating : {true, false}) {
    Simulation sim;
    T::setup_tables(sim, {A, S}, T::coefficients(0.5, 0.5, 0.0));
    Geometry drum = mesh_wall(1, drum_mesh, "drum");
    if (rotating) {
      MotionSegment seg;
      seg.angular_velocity = Vec3{0, omega, 0};
      seg.origin = Vec3{0, 0, 0};
      drum.motion.segments.push_back(seg);
      drum.motion.prepare();
    }
    const Vec3 w{0, omega, 0};
    // the overlap that carries the centripetal force m omega^2 rho (fixed point)
    const double m = T::capsule_mass(A.density, r, 0);
    double delta = 0;
    for (int it = 0; it < 50; ++it) delta = T::hertz_overlap(T::estar(A, S), r, m * omega * omega * (apothem - r + delta));
    const Vec3 x0 = (apothem - r + delta) * radial;
    sim.particles.add(T::sphere(sim, 0, x0, r, math::cross(w, x0), w));
    sim.geometries.push_back(drum);
    sim.initialize();
    double worst = 0, drift = 0, fn_min = 1e300;
    // at rest it slides along its first facet (no longer pressed on it by the rotation, it
    // lifts off it in the end): its friction there
    const int steps = rotating ? 20000 : 1000;
    for (int k = 0; k < steps; ++k) {
      sim.step();
      const Vec3 x = sim.particles.x[0];
      const Vec3 n = math::unit(Vec3{x.x, 0, x.z});
      const Vec3 f = sim.geometry_force(0);
      const double fn = math::dot(f, n);
      fn_min = std::min(fn_min, fn);
      if (fn > 0) worst = std::max(worst, math::norm(f - fn * n) / fn);
      // where it is in the drum's frame: turned back by the drum's angle
      const double a = omega * sim.time();
      const Vec3 back{std::cos(a) * x.x - std::sin(a) * x.z, x.y, std::sin(a) * x.x + std::cos(a) * x.z};
      drift = std::max(drift, math::norm(back - x0));
    }
    INFO((rotating ? "rotating" : "at rest") << ": tangential / normal force up to " << worst << ", drift in the drum's "
                                             << "frame " << drift << " m, normal force at least " << fn_min
                                             << " N, rebuilds " << sim.rebuilds());
    if (rotating) {
      REQUIRE(fn_min > 0);
      // what is left is round-off: the positions' last bits (1e-16 of 0.02 m) through the
      // tangential stiffness; a wall velocity without the rotation gives mu = 0.5
      CHECK(worst < 1e-5);
      CHECK(drift < 1e-3 * r);
      CHECK(sim.rebuilds() > 2);   // the drum's rotation moves it a half skin
    } else {
      CHECK(worst > 0.49);   // sliding: mu_s = 0.5
      CHECK(worst < 0.5 + 1e-9);
    }
  }
}

TEST_CASE("the servo: a plate pressed onto a bed of spheres reaches its target force and holds it within 2 % "
          "once settled",
          "[meshes][servo]") {
  // 100 soft spheres in a box of planes, settled under gravity; a square plate above moves
  // down at max_speed until it meets them, then holds 0.2 N (30 times their weight)
  const Material grain{"grain", 5e8, 0.3, 528.0};
  Simulation sim;
  T::setup_tables(sim, {grain}, T::coefficients(0.3, 0.3, 0.0));
  sim.settings.gravity = Vec3{0, 0, -9.81};
  const double r = 2e-3, box = 20.4e-3;
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 5; ++j)
      for (int i = 0; i < 5; ++i)
        sim.particles.add(T::sphere(sim, 0, Vec3{(i + 0.5) * 4.08e-3 + (k % 2) * 1e-4, (j + 0.5) * 4.08e-3, r + k * 4.0e-3}, r));
  sim.geometries.push_back(T::plane(0, Vec3{0, 0, 0}, Vec3{0, 0, 1}));
  sim.geometries.push_back(T::plane(0, Vec3{0, 0, 0}, Vec3{1, 0, 0}));
  sim.geometries.push_back(T::plane(0, Vec3{box, 0, 0}, Vec3{-1, 0, 0}));
  sim.geometries.push_back(T::plane(0, Vec3{0, 0, 0}, Vec3{0, 1, 0}));
  sim.geometries.push_back(T::plane(0, Vec3{0, box, 0}, Vec3{0, -1, 0}));
  TriangleMesh plate = flat_grid(4, 4, 0.25 * (box - 0.4e-3), 0.2e-3, 0.2e-3);
  for (Vec3& v : plate.vertices) v.z = 18e-3;
  plate = make_mesh(plate.vertices, plate.triangles, "plate");
  Geometry g = mesh_wall(0, plate, "plate");
  g.motion.servo = true;
  g.motion.servo_spec.axis = Vec3{0, 0, -1};
  g.motion.servo_spec.target = 0.2;
  g.motion.servo_spec.max_speed = 0.05;
  g.motion.servo_spec.kp = 0.5;
  sim.geometries.push_back(g);
  sim.initialize();
  const int P = static_cast<int>(sim.geometries.size()) - 1;
  std::vector<double> t, f;
  while (sim.time() < 0.25) {
    sim.advance(100);
    t.push_back(sim.time());
    f.push_back(sim.servo(P).force);
  }
  // settled: the last 40 % of the run
  double lo = 1e300, hi = -1e300;
  for (std::size_t k = 0; k < t.size(); ++k)
    if (t[k] > 0.15) { lo = std::min(lo, f[k]); hi = std::max(hi, f[k]); }
  INFO("the force the bed pushes back with, after 0.15 s: " << lo << " to " << hi << " N (target 0.2 N); plate "
       "moved " << sim.servo(P).position << " m, dt " << sim.dt());
  CHECK(std::fabs(lo / 0.2 - 1) < 0.02);
  CHECK(std::fabs(hi / 0.2 - 1) < 0.02);
  // the plate's force as the sensor sums it is the servo's
  // (the force on the plate, up: along -axis)
  CHECK(sim.geometry_force(P).z == Approx(sim.servo(P).force).epsilon(1e-12));
}

TEST_CASE("mesh candidates: a particle is listed for exactly the triangles its axis segment comes within r + skin "
          "of (brute force over every triangle), for a fine mesh turned and moved away from its frame",
          "[meshes][neighbors]") {
  // a bumpy sheet of 2 x 40 x 40 triangles, turned by 30 deg about (1, 1, 0) and moved:
  // the build works in the world, the test in the sheet's frame
  const double c = 0.5e-3;
  TriangleMesh sheet = flat_grid(40, 40, c, -10e-3, -10e-3);
  for (Vec3& v : sheet.vertices) v.z = 0.4e-3 * std::sin(400 * v.x) * std::cos(300 * v.y);
  sheet = make_mesh(sheet.vertices, sheet.triangles, "sheet");
  Simulation sim;
  T::setup_tables(sim, {T::internode(), T::steel()}, T::coefficients(0.5, 0.5, 0.0));
  Geometry g = mesh_wall(1, sheet, "sheet");
  // turned and moved in 1e-5 s, then at rest
  MotionSegment seg;
  seg.start = 0;
  seg.end = 1e-5;
  seg.velocity = 1e5 * Vec3{1e-3, -2e-3, 0.5e-3};
  seg.angular_velocity = (1e5 * kPi / 6) * math::unit(Vec3{1, 1, 0});
  seg.origin = Vec3{1e-3, 0, 0};
  g.motion.segments.push_back(seg);
  g.motion.prepare();
  const Pose pose = g.motion.pose(1.0, ServoState{});
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  const double r = 0.3e-3;
  for (int k = 0; k < 400; ++k) {
    const Vec3 xb{9e-3 * u(rng), 9e-3 * u(rng), 1.5e-3 * u(rng)};
    const Vec3 axis_world = math::unit(Vec3{u(rng), u(rng), u(rng)});
    ParticleSpec p = k % 2 == 0 ? T::capsule(sim, 0, pose.apply(xb), axis_world, r, 1.6e-3) : T::sphere(sim, 0, pose.apply(xb), r);
    p.frozen = true;
    sim.particles.add(p);
  }
  sim.geometries.push_back(g);
  sim.settings.skin = 0.1e-3;
  sim.initialize();
  while (sim.time() < 1.2e-5) sim.advance(10);
  sim.rebuild_neighbours();
  const std::vector<std::vector<std::pair<int, int>>> cand = sim.wall_candidates();
  int listed = 0, missed = 0, extra = 0, checked = 0;
  for (Index i = 0; i < sim.particles.size(); ++i) {
    const double hl = sim.particles.hl[i];
    const Vec3 axw = kernels::particle_axis(sim.particles.q[i]);
    const Vec3 xb = math::rotate_inv(pose.q, sim.particles.x[i] - pose.s), ab = math::rotate_inv(pose.q, axw);
    const kernels::Segment sgm = kernels::capsule_segment(xb, ab, hl);
    for (std::size_t k = 0; k < sheet.size(); ++k) {
      const kernels::MeshTriangle Tk = sheet.kernel_triangle(k);
      // brute force over the triangles near enough to matter: 101 points of the axis, each's
      // distance from the triangle
      if (std::sqrt(kernels::point_triangle_distance2(Tk, xb)) > hl + r + sim.skin() + 1e-6) {
        ++checked;
        extra += std::binary_search(cand[i].begin(), cand[i].end(), std::make_pair(0, static_cast<int>(k)));
        continue;
      }
      double d = 1e300;
      for (int s = 0; s <= 100; ++s)
        d = std::min(d, std::sqrt(kernels::point_triangle_distance2(Tk, sgm.P + (s / 100.0) * sgm.d)));
      const double slack = 2.0 * hl / 100;   // the samples' spacing bounds their error
      if (std::fabs(d - (r + sim.skin())) <= slack + 1e-12) continue;
      const bool want = d < r + sim.skin();
      const bool is = std::binary_search(cand[i].begin(), cand[i].end(), std::make_pair(0, static_cast<int>(k)));
      ++checked;
      listed += is;
      missed += want && !is;
      extra += is && !want;
    }
  }
  INFO(checked << " (particle, triangle) pairs checked, " << listed << " listed, " << missed << " missed, " << extra
               << " listed beyond r + skin");
  CHECK(listed > 200);
  CHECK(missed == 0);
  CHECK(extra == 0);
}

TEST_CASE("a mesh moving onto resting particles from 30 skins away touches them at the analytic time gap / speed, "
          "to one step, and pushes them (no contact found late), turning or not",
          "[meshes][neighbors][motion]") {
  const Material A = T::internode(), S = T::steel();
  const double r = 0.8e-3, speed = 0.5;
  const double skin = 0.1 * 2 * r;
  const double start = 30 * skin;
  for (const bool turning : {false, true}) {
    Simulation sim;
    T::setup_tables(sim, {A, S}, T::coefficients(0.5, 0.5, 0.0));
    sim.particles.add(T::sphere(sim, 0, Vec3{0.3e-3, 0.2e-3, 0}, r));
    sim.particles.add(T::capsule(sim, 0, Vec3{0.1e-3, 10 * r, 0}, Vec3{1, 0, 0}, r, 8 * r));
    // a floor of 2 mm squares under both, rising; turning: about the vertical axis through
    // the sphere's centre as well (its gap does not change with the turn)
    TriangleMesh floor = flat_grid(10, 12, 2e-3, -10e-3, -6e-3);
    for (Vec3& v : floor.vertices) v.z = -r - start;
    Geometry g = mesh_wall(1, make_mesh(floor.vertices, floor.triangles, "floor"), "floor");
    MotionSegment seg;
    seg.velocity = Vec3{0, 0, speed};
    seg.origin = Vec3{0.3e-3, 0.2e-3, -r - start};
    if (turning) seg.angular_velocity = Vec3{0, 0, 40.0};
    g.motion.segments.push_back(seg);
    g.motion.prepare();
    sim.geometries.push_back(g);
    sim.initialize();
    const double t_contact = start / speed;
    double t_first = -1;
    while (sim.time() < 1.5 * t_contact) {
      sim.step();
      if (t_first < 0 && math::norm(sim.geometry_force(0)) > 0) t_first = sim.time();
    }
    INFO((turning ? "turning" : "rising") << ": first force at " << t_first << " s, analytic " << t_contact
                                          << " s, dt " << sim.dt() << ", " << sim.rebuilds() << " builds");
    REQUIRE(t_first > 0);
    CHECK(std::fabs(t_first - t_contact) <= 1.01 * sim.dt());
    CHECK(sim.rebuilds() >= 50);
    CHECK(sim.particles.v[0].z > 0);
    CHECK(sim.particles.v[1].z > 0);
  }
}

TEST_CASE("a sphere resting on a mesh: the triangle under it carries its weight (normal load m g, no shear), the "
          "others nothing, and the mesh's torque about its reference point is (contact point - reference) x force "
          "(rel 1e-9)",
          "[meshes][output]") {
  Simulation sim;
  T::setup_tables(sim, {T::internode(), T::steel()}, T::coefficients(0.5, 0.5, 0.0));
  sim.settings.gravity = Vec3{0, 0, -9.81};
  const double r = 1e-3;
  const Vec3 x0{2.3e-3, 1.1e-3, r};
  sim.particles.add(T::sphere(sim, 0, x0, r));
  Geometry g = mesh_wall(1, flat_grid(4, 4, 2e-3, -4e-3, -4e-3), "floor");
  g.reference = Vec3{-1e-3, 2e-3, 0.5e-3};
  sim.geometries.push_back(g);
  sim.initialize();
  sim.advance(20000);
  const double mg = sim.particles.mass[0] * 9.81;
  std::vector<double> normal, shear;
  sim.triangle_loads(0, normal, shear);
  int loaded = 0;
  double total = 0;
  for (std::size_t k = 0; k < normal.size(); ++k) {
    total += normal[k];
    loaded += normal[k] > 0;
    CHECK(shear[k] <= 1e-9 * mg);
  }
  const Vec3 f = sim.geometry_force(0), t = sim.geometry_torque(0);
  // the contact point: in the middle of the overlap
  const Vec3 x = sim.particles.x[0];
  const Vec3 p{x.x, x.y, 0.5 * (x.z - r)};
  const Vec3 want = math::cross(p - g.reference, f);
  INFO("force " << f.z << " N (m g " << mg << "), loaded triangles " << loaded << ", torque " << t.x << " " << t.y
                << " " << t.z << " (" << want.x << " " << want.y << " " << want.z << ")");
  CHECK(loaded == 1);
  CHECK(total == Approx(mg).epsilon(1e-6));
  CHECK(-f.z == Approx(mg).epsilon(1e-6));
  CHECK(math::norm(t - want) <= 1e-9 * math::norm(want));
}

TEST_CASE("MeshMotion::steer: appended segments give the poses prepare() gives (bitwise), and a servo's in-place "
          "steering keeps two segments while the pose follows the sum of v dt (1e-12 of the travel)",
          "[meshes][motion]") {
  const Vec3 a = math::unit(Vec3{0.2, -0.1, -1.0});
  MeshMotion m;
  MotionSegment first;
  first.start = 0.01;
  first.velocity = 0.5 * a;
  first.origin = Vec3{0.01, 0.02, 0.03};
  m.segments.push_back(first);
  m.prepare();
  // appended: the same segments built by hand and prepared
  MeshMotion ref = m;
  const double ts[] = {0.02, 0.035, 0.05};
  const double vs[] = {0.0, -0.25, 0.1};
  for (int k = 0; k < 3; ++k) {
    m.steer(ts[k], vs[k] * a, false);
    ref.segments.back().end = ts[k];
    MotionSegment s;
    s.start = ts[k];
    s.velocity = vs[k] * a;
    s.origin = ref.segments.back().origin;
    ref.segments.push_back(s);
    ref.prepare();
  }
  REQUIRE(m.segments.size() == 4);
  for (const double t : {0.0, 0.015, 0.02, 0.03, 0.049, 0.06}) {
    const Pose p = m.pose(t, ServoState{}), q = ref.pose(t, ServoState{});
    CHECK(std::memcmp(&p.s, &q.s, sizeof p.s) == 0);
    CHECK(std::memcmp(&p.q, &q.q, sizeof p.q) == 0);
  }
  // in place, a new speed every step for 10000 steps
  MeshMotion s = MeshMotion{};
  s.segments.push_back(first);
  s.prepare();
  const double dt = 1e-6;
  double t = first.start, travel = 0;
  s.steer(t, 0.5 * a, false);   // the servo's own segment, then replaced step by step
  for (int k = 0; k < 10000; ++k) {
    const double v = 0.3 + 0.2 * std::sin(0.001 * k);
    s.steer(t, v * a, true);
    t += dt;
    travel += v * dt;
    CHECK(s.segments.size() == 2);
  }
  const Pose end = s.pose(t, ServoState{});
  CHECK(math::norm(end.s - travel * a) <= 1e-12 * travel);
}
