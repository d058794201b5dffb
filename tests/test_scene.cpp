// Scene decks: particles from a LAMMPS data file, and [[groups]] setting fixed and
// external_force on the particles of an id range (the bench tubes are built this way).
#include <catch2/catch.hpp>

#include <string>

#include "core/deck.hpp"
#include "core/scene.hpp"
#include "core/simulation.hpp"
#include "test_helpers.hpp"

namespace T = culm::test;
namespace fs = std::filesystem;
using culm::Index;
using culm::Vec3;

namespace {

// three spheres 10 diameters apart (no contact, no bond), ids 5, 6, 7
const char* kData =
    "# three spheres\n\n3 atoms\n1 atom types\n\n-1 1 xlo xhi\n-1 1 ylo yhi\n-1 1 zlo zhi\n\n"
    "Atoms # sphere\n\n"
    "5 1 0.002 1000.0 0.00 0 0\n"
    "6 1 0.002 1000.0 0.02 0 0\n"
    "7 1 0.002 1000.0 0.04 0 0\n";

std::string deck_text(const std::string& groups) {
  return "[simulation]\nduration = 0.01\ndt = 1.0e-5\ngravity = [0.0, 0.0, -9.81]\n\n"
         "[materials.grain]\nyoungs_modulus = 1.0e7\npoisson = 0.3\ndensity = 1000.0\n\n"
         "[contacts.grain-grain]\nrestitution = 0.5\nstatic_friction = 0.5\n\n"
         "[bonds]\ncreation = \"none\"\n\n[output]\nenabled = false\n\n"
         "[[data_files]]\npath = \"three.data\"\nmaterial = \"grain\"\nformat = \"lammps\"\n\n" +
         groups;
}

}  // namespace

TEST_CASE("groups: a fixed group stays put, a loaded one follows x = x0 + (F/m + g) t^2 / 2 "
          "(velocity Verlet, exact for a constant force, rel 1e-12)",
          "[scene]") {
  T::ScratchDir dir("scene_groups");
  T::write_file(dir.path / "three.data", kData);
  const Vec3 F{3.0e-5, 0.0, 2.0e-5};
  T::write_file(dir.path / "groups.toml",
                deck_text("[[groups]]\nids = [5, 5]\nfixed = true\n\n"
                          "[[groups]]\nids = [7, 7]\nexternal_force = [3.0e-5, 0.0, 2.0e-5]\n"));
  culm::Deck deck = culm::Deck::load((dir.path / "groups.toml").string());
  culm::Simulation sim;
  culm::PhysicsSetup setup;
  culm::build_scene(deck, sim, setup);
  culm::ParticleStore& P = sim.particles;
  REQUIRE(P.size() == 3);
  CHECK(P.id[0] == 5);
  CHECK(P.id[2] == 7);
  CHECK(P.frozen[0] == 1);
  CHECK(P.frozen[1] == 0);
  CHECK(P.frozen[2] == 0);
  CHECK(P.fext[1].z == 0.0);
  CHECK(P.fext[2].x == F.x);
  const Vec3 x0[3] = {P.x[0], P.x[1], P.x[2]};
  const int steps = 400;
  for (int s = 0; s < steps; ++s) sim.step(s + 1 == steps);
  P.to_host();
  const double t = sim.time();
  const Vec3 g{0.0, 0.0, -9.81};
  // the fixed sphere keeps its (zero) velocity: it does not fall
  CHECK(P.x[0].x == x0[0].x);
  CHECK(P.x[0].z == x0[0].z);
  // a free one falls, the loaded one also moves along F / m
  CHECK(P.x[1].z - x0[1].z == Approx(0.5 * g.z * t * t).epsilon(1e-12));
  const double m = P.mass[2];
  CHECK(P.x[2].x - x0[2].x == Approx(0.5 * (F.x / m) * t * t).epsilon(1e-12));
  CHECK(P.x[2].z - x0[2].z == Approx(0.5 * (F.z / m + g.z) * t * t).epsilon(1e-12));
  CHECK(P.x[1].x == x0[1].x);
}

TEST_CASE("groups: bad ids or an empty group exit 2 naming the file, the line and the key", "[scene][bad_input][cli]") {
  T::ScratchDir dir("scene_groups_bad");
  T::write_file(dir.path / "three.data", kData);
  struct Case {
    const char* what;
    const char* groups;
    const char* key;
    const char* expected;
  };
  const Case cases[] = {
      {"first above last", "[[groups]]\nids = [7, 5]\nfixed = true\n", "groups[0].ids", "first <= last"},
      {"not integers", "[[groups]]\nids = [5.5, 6]\nfixed = true\n", "groups[0].ids", "integer"},
      {"one id", "[[groups]]\nids = [5]\nfixed = true\n", "groups[0].ids", "2 numbers"},
      {"no particle in range", "[[groups]]\nids = [8, 9]\nfixed = true\n", "groups[0].ids", "no particle has an id"},
      {"sets nothing", "[[groups]]\nids = [5, 6]\n", "groups[0].fixed", "fixed and/or external_force"},
      {"unknown key", "[[groups]]\nids = [5, 6]\nfixed = true\nvelocity = [1, 0, 0]\n", "groups[0].velocity",
       "unknown key"},
  };
  for (const Case& c : cases) {
    const fs::path deck = dir.path / "bad.toml", out = dir.path / "bad_out";
    T::write_file(deck, deck_text(c.groups));
    const T::CommandResult r = T::run_culm("run " + T::quote(deck.string()) + " --quiet --out " + T::quote(out.string()));
    INFO(c.what << ": " << r.output);
    CHECK(r.exit_code == 2);
    CHECK(r.output.find(deck.string() + ":") != std::string::npos);
    CHECK(r.output.find(std::string("'") + c.key + "'") != std::string::npos);
    CHECK(r.output.find(c.expected) != std::string::npos);
    CHECK(T::files_under(out).empty());
  }
}

// [simulation] sphere_orientation: true (the default) turns a spinning sphere's quaternion
// about w by the integrator's angle (a free sphere's w is constant); false leaves it as
// given, bit for bit, and changes nothing else (positions, velocities).
TEST_CASE("sphere_orientation: a spinning sphere turns about w by n 2 atan(|w| dt / 2) (rel 1e-10), or keeps its quaternion "
          "with sphere_orientation = false, the rest bitwise alike",
          "[scene][integrator]") {
  T::ScratchDir dir("scene_sphere_orientation");
  T::write_file(dir.path / "three.data", kData);
  struct Run {
    std::vector<culm::math::Quat> q;
    std::vector<Vec3> x, v, w;
    double t = 0, dt = 0;
  };
  const Vec3 w0{30.0, -20.0, 60.0};   // rad/s
  const int steps = 300;
  const auto run = [&](bool orient) {
    std::string text = deck_text("");
    const std::string key = "gravity = [0.0, 0.0, -9.81]\n";
    text.replace(text.find(key), key.size(), key + "sphere_orientation = " + (orient ? "true" : "false") + "\n");
    T::write_file(dir.path / "orient.toml", text);
    culm::Deck deck = culm::Deck::load((dir.path / "orient.toml").string());
    culm::Simulation sim;
    culm::PhysicsSetup setup;
    culm::build_scene(deck, sim, setup);
    CHECK(sim.settings.sphere_orientation == orient);
    culm::ParticleStore& P = sim.particles;
    P.w[1] = w0;
    P.L[1] = w0 * (1.0 / P.inv_inertia[1].x);
    P.to_device();
    for (int s = 0; s < steps; ++s) sim.step(s + 1 == steps);
    P.to_host();
    Run r;
    for (Index k = 0; k < P.size(); ++k) {
      r.q.push_back(P.q[k]); r.x.push_back(P.x[k]); r.v.push_back(P.v[k]); r.w.push_back(P.w[k]);
    }
    r.t = sim.time();
    r.dt = sim.dt();
    return r;
  };
  const Run on = run(true), off = run(false);
  CHECK(T::same_bits(on.x, off.x));
  CHECK(T::same_bits(on.v, off.v));
  CHECK(T::same_bits(on.w, off.w));
  const culm::math::Quat id{1, 0, 0, 0};
  for (Index k = 0; k < 3; ++k) CHECK(T::same_bits(std::vector<culm::math::Quat>{off.q[k]}, std::vector<culm::math::Quat>{id}));
  // each step turns q by 2 atan(|w| dt / 2) about w (normalize(q + dt/2 w (x) q)), the
  // exact rotation's |w| dt less (|w| dt)^3 / 12: the angle after n steps is n times that
  // (one axis throughout), rel 1e-10, and within the scheme's bound of |w| t
  const double wn = culm::math::norm(w0), theta = wn * on.dt;
  const double a = static_cast<double>(steps) * 2.0 * std::atan(0.5 * theta);
  const culm::math::Quat& q = on.q[1];
  const double s2 = std::sqrt(q.x * q.x + q.y * q.y + q.z * q.z);
  CHECK(a > 0.1);   // turned far enough for the check to mean something
  CHECK(2.0 * std::atan2(s2, q.w) == Approx(a).epsilon(1e-10));
  CHECK(std::fabs(a - wn * on.t) < 1.01 * wn * on.t * theta * theta / 12.0);
  CHECK(q.x / s2 == Approx(w0.x / wn).epsilon(1e-10));
  CHECK(q.y / s2 == Approx(w0.y / wn).epsilon(1e-10));
  CHECK(q.z / s2 == Approx(w0.z / wn).epsilon(1e-10));
}
