#include "core/scene.hpp"

#include <charconv>
#include <cmath>
#include <random>
#include <set>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>

#include "core/profile.hpp"
#include "core/limits.hpp"

namespace culm {
using namespace math;

std::vector<std::string> type_names(const Simulation& sim) {
  std::vector<std::string> n;
  for (const auto& m : sim.tables.materials) n.push_back(m.name);
  return n;
}

namespace {
/// "a-b" -> material indices, or fail at that key.
std::pair<int, int> pair_of(Section& s, const std::string& key, const Simulation& sim) {
  const auto dash = key.find('-');
  if (dash == std::string::npos || key.find('-', dash + 1) != std::string::npos)
    s.fail(key, "expected a material pair written MATERIAL-MATERIAL");
  const std::string a = key.substr(0, dash), b = key.substr(dash + 1);
  const int ia = sim.tables.find(a), ib = sim.tables.find(b);
  if (ia < 0 || ib < 0)
    s.fail(key, "the type pair '" + key + "' does not exist: no material named '" + (ia < 0 ? a : b) + "'");
  return {ia, ib};
}
}  // namespace

void apply_seed(Deck& deck, long seed) {
  if (seed < 0) return;
  if (deck.find("simulation") && !deck.find("simulation")->is_table()) return;   // read_physics says what is wrong
  deck.set_value("simulation.seed", Toml(static_cast<toml::integer>(seed)));
  deck.overridden["simulation.seed"] = "--seed " + std::to_string(seed);
}

void read_physics(Deck& deck, Simulation& sim, PhysicsSetup& setup, bool scene_keys) {
  Section root(deck, deck.root, "");
  {
    Section s = root.sub("simulation");
    Settings& st = sim.settings;
    if (scene_keys) setup.duration = s.number("duration", Range::positive());
    st.dt = s.number("dt", 0.0, Range::nonnegative());
    st.dt_fraction = s.number("dt_fraction", 0.2, Range::open_closed(0, 1));
    st.gravity = s.vec3("gravity", Vec3{0, 0, -9.81});
    st.skin = s.number("skin", 0.0, Range::nonnegative());
    st.integrator = s.text("integrator", "verlet", {"verlet", "euler"}) == "euler" ? Integrator::Euler : Integrator::Verlet;
    st.max_speed = s.number("max_speed", 500.0, Range::positive());
    st.sphere_orientation = s.flag("sphere_orientation", true);
    setup.seed = static_cast<std::uint64_t>(s.integer("seed", 0, 0, 2147483647L));
    s.done();
  }
  {
    Section s = root.sub("materials");
    for (const auto& name : s.keys()) {
      if (name.find('-') != std::string::npos || name.find('.') != std::string::npos)
        s.fail(name, "a material name may not contain '-' or '.'");
      Section m = s.sub(name);
      Material mat;
      mat.name = name;
      mat.youngs_modulus = m.number("youngs_modulus", Range::positive());
      mat.poisson = m.number("poisson", Range::open(-1.0, 0.5));
      mat.density = m.number("density", Range::positive());
      m.done();
      sim.tables.materials.push_back(mat);
    }
    if (sim.tables.materials.empty()) root.fail("materials", "at least one material is needed ([materials.NAME])");
    s.done();
  }
  sim.tables.resize(1);
  {
    Section s = root.sub("contacts");
    auto read_pair = [&](Section& c) { return read_contact_coefficients(c); };
    PairCoefficients def;
    bool have_def = false;
    for (const auto& key : s.keys()) {
      if (key == "default") { Section c = s.sub(key); def = read_pair(c); have_def = true; continue; }
      const auto p = pair_of(s, key, sim);
      Section c = s.sub(key);
      sim.tables.set_contact(0, p.first, p.second, read_pair(c));
    }
    if (have_def) {
      const int T = sim.tables.ntypes();
      for (int a = 0; a < T; ++a)
        for (int b = 0; b < T; ++b)
          if (!sim.tables.contact[sim.tables.idx(0, a, b)].defined) sim.tables.contact[sim.tables.idx(0, a, b)] = def;
    }
    s.done();
  }
  {
    // the model profile: the defaults of the bond model's alternatives (core/profile.hpp)
    Section s = root.sub("model");
    setup.profile = s.text("profile", kDefaultProfile, profile_names());
    s.done();
  }
  {
    const ModelProfile& prof = model_profile(setup.profile);
    Section s = root.sub("bonds");
    BondModel& bm = sim.settings.bond_model;
    setup.bond_creation = s.text("creation", "contact", {"contact", "none"});
    setup.bond_factor = s.number("contact_radius_factor", prof.contact_radius_factor, Range::closed(1.0, 2.0));
    bm.contact_radius_factor = setup.bond_factor;
    sim.settings.bond_moment_feedback = s.flag("moment_feedback", prof.moment_feedback);
    sim.settings.bond_damping = s.number("damping", prof.damping, Range::closed(0.0, 1.0));
    sim.settings.bonded_contacts = s.flag("bonded_contacts", prof.bonded_contacts);
    bm.contact_rolling = s.flag("bonded_rolling_friction", prof.bonded_rolling_friction);
    const std::string point = s.text("bond_point", prof.bond_point, {"anchors", "centres", "closest"});
    bm.anchors_at_centres = point == "centres";
    bm.closest = point == "closest";
    bm.disk_contact_radius = s.text("disk_radius", prof.disk_radius, {"cap", "contact"}) == "contact";
    bm.reach = s.text("range", prof.range, {"unlimited", "contact-radius"}) == "contact-radius";
    const std::string stress = s.text("stress", prof.stress, {"potyondy-cundall", "printed", "forces"});
    bm.stress = stress == "printed"  ? kernels::BondStress::Printed
                : stress == "forces" ? kernels::BondStress::Forces
                                     : kernels::BondStress::PotyondyCundall;
    const char* options[] = {"creation", "contact_radius_factor", "moment_feedback", "damping", "bonded_contacts",
                             "bonded_rolling_friction", "bond_point", "disk_radius", "range", "stress"};
    for (const auto& key : s.keys()) {
      bool option = false;
      for (const char* o : options) option = option || key == o;
      if (option) continue;
      const auto p = pair_of(s, key, sim);
      Section b = s.sub(key);
      // enabled = false: the pair stays unbonded where bond creation meets it (the
      // parameters may stay, checked, for turning it on again); not written when absent
      const bool enabled = !b.has("enabled") || b.flag("enabled", true);
      b.accept("enabled");
      static const char* const params[] = {"normal_stiffness", "shear_stiffness", "normal_strength", "shear_strength",
                                           "disk_scale"};
      if (!enabled) {
        for (const char* k : params)
          if (b.has(k)) b.number(k, Range::positive());
        b.done();
        setup.unbonded.push_back(std::minmax(p.first, p.second));
        continue;
      }
      BondPairParams bp;
      double* const field[] = {&bp.normal_stiffness, &bp.shear_stiffness, &bp.normal_strength, &bp.shear_strength,
                               &bp.disk_scale};
      for (int k = 0; k < 5; ++k) *field[k] = b.number(params[k], Range::positive());
      bp.defined = true;
      b.done();
      sim.tables.set_bond(0, p.first, p.second, bp);
    }
    s.done();
  }
  if (scene_keys) {
    Section s = root.sub("templates");
    for (const auto& name : s.keys()) {
      Section t = s.sub(name);
      Template tp;
      tp.name = name;
      const std::string mat = t.text("material");
      tp.type = sim.tables.find(mat);
      if (tp.type < 0) t.fail("material", "no material named '" + mat + "'");
      tp.radius = t.number("radius", Range::closed(limits::kMinRadius, 1e308));
      tp.length = t.number("length", 0.0, Range::nonnegative());
      if (tp.length > 0 && tp.length < 2 * tp.radius)
        t.fail("length", "expected 0 (a sphere) or a tip-to-tip length >= 2 radius");
      t.done();
      const std::string key = "templates." + name + (tp.length > 1e3 * tp.radius ? ".length" : ".radius");
      limits::check_element(deck, key, "materials." + mat + ".density", tp.radius, tp.length,
                            sim.tables.materials[tp.type].density);
      setup.templates[name] = tp;
    }
    s.done();
  }
  {
    Section s = root.sub("output");
    setup.output_interval = s.number("interval", 0.0, Range::nonnegative());
    setup.output_enabled = s.flag("enabled", true);
    setup.output_compression = static_cast<int>(s.integer("compression", 0, 0, 9));
    setup.output_frames = s.flag("frames", true);
    s.done();
  }
}

Geometry read_geometry(Section& s, const Simulation& sim, Geometry::Kind kind) {
  Geometry g;
  g.kind = kind;
  g.name = s.text("name");
  // the name makes the result file's series NAME_force_x, ...: an HDF5 name part
  if (g.name.empty() || g.name.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-") !=
                            std::string::npos)
    s.fail("name", "expected a name of letters, digits, '_' and '-', got \"" + g.name + "\"");
  const std::string mat = s.text("material");
  g.type = sim.tables.find(mat);
  if (g.type < 0) s.fail("material", "no material named '" + mat + "'");
  if (kind == Geometry::Plane) {
    g.origin = s.vec3("point");
    g.dir = s.vec3("normal");
  } else {
    g.origin = s.vec3("center");
    g.dir = s.vec3("axis");
    g.radius = s.number("radius", Range::positive());
    g.length = s.number("length", Range::positive());
  }
  if (norm(g.dir) <= 0) s.fail(kind == Geometry::Plane ? "normal" : "axis", "expected a non-zero vector");
  g.dir = unit(g.dir);
  g.velocity = s.vec3("velocity", Vec3{0, 0, 0});
  g.move_start = s.number("move_start", 0.0, Range::nonnegative());
  g.move_end = s.number("move_end", 1e300, Range::nonnegative());
  if (g.move_end < g.move_start) s.fail("move_end", "expected a time >= move_start");
  s.done();
  return g;
}

namespace {
/// A non-zero vector at key, as a unit vector.
Vec3 direction(Section& s, const std::string& key, Vec3 def, bool required) {
  const Vec3 v = required ? s.vec3(key) : s.vec3(key, def);
  if (!(norm(v) > 0)) s.fail(key, "expected a non-zero vector");
  return unit(v);
}

}  // namespace

Geometry read_mesh(Section& s, const Deck& deck, const Simulation& sim) {
  Geometry g;
  g.kind = Geometry::Mesh;
  g.name = s.text("name");
  const std::string mat = s.text("material");
  g.type = sim.tables.find(mat);
  if (g.type < 0) s.fail("material", "no material named '" + mat + "'");
  const double scale = s.number("scale", 1.0, Range::positive());
  const Vec3 translate = s.vec3("translate", Vec3{});
  Quat q;
  if (s.has("rotate")) {
    Section r = s.sub("rotate");
    if (r.has("quaternion") == (r.has("axis") || r.has("degrees")))
      s.fail("rotate", "expected { axis = [x, y, z], degrees = A } or { quaternion = [w, x, y, z] }");
    if (r.has("quaternion")) {
      const auto v = r.numbers("quaternion", 4, 4);
      const Quat qq{v[0], v[1], v[2], v[3]};
      if (!(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3] > 0))
        r.fail("quaternion", "expected a non-zero quaternion [w, x, y, z]");
      q = normalized(qq);
    } else {
      const Vec3 axis = direction(r, "axis", Vec3{}, true);
      q = from_rotation_vector((r.number("degrees", Range::any()) * pi / 180.0) * axis);
    }
    r.done();
  }
  const std::string file = deck_relative(s, deck, "file");
  std::shared_ptr<TriangleMesh> mesh;
  try {
    mesh = std::make_shared<TriangleMesh>(read_stl(file, file, scale, q, translate));
  } catch (const DeckError& e) {
    s.fail("file", e.what());
  }
  g.mesh = mesh;
  g.reference = s.vec3("reference", mesh->centroid);
  MeshMotion& M = g.motion;
  const auto exclusive = [&](const char* a, const char* b) {
    if (s.has(a) && s.has(b)) s.fail(b, std::string("a mesh moves by one of motion (with vibration), table and servo: "
                                                    "give either ") + a + " or " + b);
  };
  exclusive("servo", "motion");
  exclusive("servo", "vibration");
  exclusive("servo", "table");
  exclusive("table", "motion");
  exclusive("table", "vibration");
  double last_end = 0;
  for (Section& m : s.tables("motion")) {
    MotionSegment seg;
    seg.start = m.number("start", 0.0, Range::nonnegative());
    seg.end = m.number("end", 1e300, Range::nonnegative());
    if (!(seg.end > seg.start)) m.fail("end", "expected end > start");
    if (seg.start < last_end)
      m.fail("start", "expected a segment after the one before it (start >= its end): the segments follow one another");
    last_end = seg.end;
    seg.velocity = m.vec3("velocity", Vec3{});
    seg.angular_velocity = m.vec3("angular_velocity", Vec3{});
    seg.origin = m.vec3("origin", g.reference);
    m.done();
    M.segments.push_back(seg);
  }
  M.prepare();
  if (s.has("vibration")) {
    Section v = s.sub("vibration");
    Vibration& V = M.vibration;
    V.amplitude = v.number("amplitude", Range::positive());
    V.frequency = v.number("frequency", Range::positive());
    V.axis = direction(v, "axis", Vec3{}, true);
    V.start = v.number("start", 0.0, Range::nonnegative());
    V.end = v.number("end", 1e300, Range::nonnegative());
    if (!(V.end > V.start)) v.fail("end", "expected end > start");
    if (V.end < 1e299) {
      const double halves = 2.0 * (V.end - V.start) * V.frequency;
      if (std::fabs(halves - std::round(halves)) > 1e-9 * std::max(1.0, halves))
        v.fail("end", "expected end - start to be a whole number of half periods (1 / (2 frequency)), so that the "
                      "vibration ends where it began");
    }
    v.done();
    M.vibrates = true;
  }
  if (s.has("table")) {
    Section t = s.sub("table");
    MotionTable& T = M.table;
    T.file = deck_relative(t, deck, "file");
    T.axis = direction(t, "axis", Vec3{0, 0, 1}, false);
    T.origin = t.vec3("origin", g.reference);
    try {
      read_motion_table(T.file, T.file, T);
    } catch (const DeckError& e) {
      t.fail("file", e.what());
    }
    t.done();
    M.tabled = true;
  }
  if (s.has("servo")) {
    Section v = s.sub("servo");
    ServoSpec& S = M.servo_spec;
    S.axis = direction(v, "axis", Vec3{}, true);
    if (v.has("force") == v.has("pressure"))
      s.fail("servo", "expected the target as force = F (N) or as pressure = p (Pa) with area = A (m2)");
    if (v.has("force")) {
      S.target = v.number("force", Range::positive());
    } else {
      const double p = v.number("pressure", Range::positive());
      S.target = p * v.number("area", Range::positive());
    }
    S.max_speed = v.number("max_speed", Range::positive());
    if (v.has("gains")) {
      Section k = v.sub("gains");
      S.kp = k.number("kp", 1.0, Range::nonnegative());
      S.ki = k.number("ki", 0.0, Range::nonnegative());
      S.kd = k.number("kd", 0.0, Range::nonnegative());
      if (!(S.kp > 0 || S.ki > 0)) k.fail("kp", "expected kp > 0 or ki > 0: the servo must respond to its error");
      k.done();
    }
    v.done();
    M.servo = true;
  }
  s.done();
  return g;
}

void finish_physics(Deck& deck, Simulation& sim, PhysicsSetup& setup) {
  std::set<int> ptypes, used;
  for (Index k = 0; k < sim.particles.size(); ++k) ptypes.insert(sim.particles.type[k]);
  used = ptypes;
  for (const auto& g : sim.geometries) used.insert(g.type);
  // particle-particle and particle-geometry pairs interact; geometry-geometry pairs do not
  for (int a : ptypes)
    for (int b : used) {
      if (ptypes.count(b) && b < a) continue;
      if (!sim.tables.contact[sim.tables.idx(0, a, b)].defined)
        throw DeckError(deck.file + ": contacts: no coefficients for the pair '" + sim.tables.materials[a].name + "-" +
                        sim.tables.materials[b].name + "' in use (add [contacts." + sim.tables.materials[a].name + "-" +
                        sim.tables.materials[b].name + "] or [contacts.default])");
    }
  if (setup.bond_creation != "contact") return;
  std::vector<std::pair<int, int>> untabled;
  sim.create_bonds_by_contact(setup.bond_factor, &untabled);
  limits::check_bonds(deck, sim);
  for (const auto& t : untabled) {
    if (std::find(setup.unbonded.begin(), setup.unbonded.end(), t) != setup.unbonded.end()) continue;
    const std::string pair = sim.tables.materials[t.first].name + "-" + sim.tables.materials[t.second].name;
    deck.fail_at("bonds." + pair, "missing: bond creation (creation = \"contact\") finds " + pair +
                                      " elements within the bonding distance, but the deck gives no bond parameters "
                                      "for the pair: add [bonds." + pair + "], or [bonds." + pair +
                                      "] enabled = false to leave them unbonded");
  }
}

void read_lammps_data(const std::string& path, Simulation& sim, int type) {
  std::ifstream in(path);
  if (!in) throw DeckError(path + ": cannot open the data file");
  std::string line;
  std::string section;
  std::map<long, ParticleIndex> by_id;
  long lineno = 0;
  auto bad = [&](const std::string& what) {
    throw DeckError(path + ":" + std::to_string(lineno) + ": " + what);
  };
  auto atom_id = [&](const std::string& text) {
    long id = 0;
    const auto r = std::from_chars(text.data(), text.data() + text.size(), id);
    if (r.ec != std::errc() || r.ptr != text.data() + text.size() || id < 0)
      bad("expected an atom id (an integer >= 0), got '" + text + "'");
    return id;
  };
  const double budget = limits::element_budget();
  while (std::getline(in, line)) {
    ++lineno;
    const auto hash = line.find('#');
    std::string body = hash == std::string::npos ? line : line.substr(0, hash);
    std::istringstream ls(body);
    std::string first;
    if (!(ls >> first)) continue;
    if (first == "Atoms" || first == "Velocities") { section = first; continue; }
    if (!std::isdigit(static_cast<unsigned char>(first[0])) && first[0] != '-') { section.clear(); continue; }
    if (section == "Atoms") {
      const long id = atom_id(first);
      int t = 0;
      double d = 0, rho = 0;
      Vec3 x;
      if (!(ls >> t >> d >> rho >> x.x >> x.y >> x.z)) bad("expected 'id type diameter density x y z' (atom_style sphere)");
      if (!(0.5 * d >= limits::kMinRadius && rho > 0 && d < 1e308 && rho < 1e308))
        bad("expected a diameter >= 2e-10 m (limits::kMinRadius) and a positive density");
      if (!std::isfinite(norm(x)) || norm(x) > limits::kMaxPositionRadii * 0.5 * d)
        bad("expected a position within 1e9 radii of the origin (limits::kMaxPositionRadii)");
      if (!limits::element_in_range(0.5 * d, 0, rho)) bad("the atom's mass or moment of inertia is out of a double's range");
      if (static_cast<double>(sim.particles.size()) + 1 > budget)
        bad("more atoms than culm can number or this machine can hold (" + std::to_string(static_cast<long>(budget)) + ")");
      ParticleSpec p;
      p.position = x;
      p.radius = 0.5 * d;
      p.density = rho;
      p.type = type;
      p.id = id;
      by_id[id] = sim.particles.add(p);
    } else if (section == "Velocities") {
      const long id = atom_id(first);
      Vec3 v, w;
      if (!(ls >> v.x >> v.y >> v.z >> w.x >> w.y >> w.z)) bad("expected 'id vx vy vz wx wy wz'");
      if (!(norm(v) <= sim.settings.max_speed) || !std::isfinite(norm(w)))
        bad("expected a velocity within simulation.max_speed = " + std::to_string(sim.settings.max_speed) +
            " m/s and a finite angular velocity");
      auto it = by_id.find(id);
      if (it == by_id.end()) bad("velocity of an atom id not in the Atoms section");
      const Index k = it->second;
      sim.particles.v[k] = v;
      sim.particles.w[k] = w;
      sim.particles.L[k] = (1.0 / sim.particles.inv_inertia[k].x) * w;  // spheres
    }
  }
  if (by_id.empty()) throw DeckError(path + ": no Atoms section with particles");
}

void build_scene(Deck& deck, Simulation& sim, PhysicsSetup& setup) {
  read_physics(deck, sim, setup, true);
  Section root(deck, deck.root, "");
  for (const char* k : {"model", "simulation", "materials", "contacts", "bonds", "templates", "output"}) root.accept(k);
  // a compaction's [compaction] is read by core/compact.cpp after the scene
  if (deck.find("compaction")) root.accept("compaction");
  auto get_template = [&](Section& s) -> const Template& {
    const std::string t = s.text("template");
    auto it = setup.templates.find(t);
    if (it == setup.templates.end()) s.fail("template", "no template named '" + t + "' ([templates." + t + "])");
    return it->second;
  };
  auto orientation = [&](Section& s) {
    if (s.has("orientation") && s.has("axis")) s.fail("axis", "give either orientation (a quaternion) or axis, not both");
    if (s.has("orientation")) {
      const auto q = s.numbers("orientation", 4, 4);
      const Quat qq{q[0], q[1], q[2], q[3]};
      if (std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) <= 0)
        s.fail("orientation", "expected a non-zero quaternion [w, x, y, z]");
      return normalized(qq);
    }
    const Vec3 a = s.vec3("axis", Vec3{0, 0, 1});
    if (norm(a) <= 0) s.fail("axis", "expected a non-zero vector");
    return from_two_vectors(Vec3{0, 0, 1}, a);
  };
  const double vmax = sim.settings.max_speed;
  for (Section& s : root.tables("particles")) {
    const Template& t = get_template(s);
    ParticleSpec p;
    p.position = s.vec3("position");
    limits::check_position(deck, s.path() + ".position", p.position, t.radius);
    p.orientation = orientation(s);
    p.velocity = s.vec3("velocity", Vec3{});
    limits::check_speed(deck, s.path() + ".velocity", norm(p.velocity), vmax);
    p.angular_velocity = s.vec3("angular_velocity", Vec3{});
    p.frozen = s.flag("fixed", false);
    p.external_force = s.vec3("external_force", Vec3{});
    p.radius = t.radius; p.length = t.length; p.type = t.type;
    p.density = sim.tables.materials[t.type].density;
    s.done();
    sim.particles.add(p);
  }
  // lattice blocks: nx x ny x nz elements, optional random velocity jitter from the seed
  std::mt19937_64 rng(setup.seed);
  for (Section& s : root.tables("blocks")) {
    const Template& t = get_template(s);
    const auto cnt = s.numbers("count", 3, 3);
    for (double c : cnt)
      if (c < 1 || c != std::floor(c)) s.fail("count", "expected three positive integers");
    // sized before anything is made: the count in a double, which cannot wrap
    limits::check_elements(deck, s.path() + ".count", static_cast<double>(sim.particles.size()) + cnt[0] * cnt[1] * cnt[2]);
    const Vec3 origin = s.vec3("origin");
    const Vec3 spacing = s.vec3("spacing");
    if (spacing.x <= 0 || spacing.y <= 0 || spacing.z <= 0) s.fail("spacing", "expected three positive numbers");
    limits::check_position(deck, s.path() + ".origin", origin, t.radius);
    for (int c = 0; c < 8; ++c) {  // the lattice's corners (a box's largest distance is at one of them)
      const Vec3 far{(c & 1) ? (cnt[0] - 1) * spacing.x : 0, (c & 2) ? (cnt[1] - 1) * spacing.y : 0,
                     (c & 4) ? (cnt[2] - 1) * spacing.z : 0};
      limits::check_position(deck, s.path() + ".spacing", origin + far, t.radius);
    }
    const Quat q = orientation(s);
    const Vec3 vel = s.vec3("velocity", Vec3{});
    const double jitter = s.number("velocity_jitter", 0.0, Range::nonnegative());
    // the fastest element: the velocity plus the jitter in all three components
    limits::check_speed(deck, s.path() + (std::sqrt(3.0) * jitter > norm(vel) ? ".velocity_jitter" : ".velocity"),
                        norm(vel) + std::sqrt(3.0) * jitter, vmax);
    s.done();
    std::uniform_real_distribution<double> U(-jitter, jitter);
    for (int k = 0; k < static_cast<int>(cnt[2]); ++k)
      for (int j = 0; j < static_cast<int>(cnt[1]); ++j)
        for (int i = 0; i < static_cast<int>(cnt[0]); ++i) {
          ParticleSpec p;
          p.position = origin + Vec3{i * spacing.x, j * spacing.y, k * spacing.z};
          p.orientation = q;
          p.velocity = vel;
          if (jitter > 0) p.velocity += Vec3{U(rng), U(rng), U(rng)};
          p.radius = t.radius; p.length = t.length; p.type = t.type;
          p.density = sim.tables.materials[t.type].density;
          sim.particles.add(p);
        }
  }
  // particles from a LAMMPS/LIGGGHTS data file (atom_style sphere): the same initial
  // state as a peer code's run
  for (Section& s : root.tables("data_files")) {
    const std::string rel = s.text("path");
    const std::string mat = s.text("material");
    const int type = sim.tables.find(mat);
    if (type < 0) s.fail("material", "no material named '" + mat + "'");
    s.text("format", "lammps", {"lammps"});
    s.done();
    std::filesystem::path path(rel);
    if (path.is_relative()) path = std::filesystem::path(deck.file).parent_path() / path;
    read_lammps_data(path.string(), sim, type);
  }
  // stalk fills (core/stalk_fill.hpp): each clear of the stalks of the fills before it
  {
    std::vector<FillEnvelope> placed;
    int index = 0;
    for (Section& s : root.tables("stalk_fill")) {
      StalkFillSpec spec = read_stalk_fill(s, sim, setup.seed, index++, setup.bond_factor, deck);
      const FillEstimate est = estimate_fill(spec);
      const bool sample = est.elements > setup.fill_build_limit;
      if (sample) {
        spec.target = StalkFillSpec::Count;
        spec.target_value = std::min(est.stalks, 20.0);
      }
      setup.fill_estimates.push_back(est);
      setup.fill_sampled.push_back(sample);
      setup.fills.push_back(fill_stalks(deck, sim, spec, placed));
    }
    if (!sim.bond_group.empty()) {
      sim.bond_group.resize(static_cast<std::size_t>(sim.particles.size()), 0);
      sim.bond_scale.resize(static_cast<std::size_t>(sim.particles.size()), 1.0);
    }
  }
  // groups: settings for the particles whose ids lie in a range, applied once every
  // particle exists (a data file's lines carry no fixed flag or load; LAMMPS would set them
  // by group too)
  for (Section& s : root.tables("groups")) {
    const std::vector<double> r = s.numbers("ids", 2, 2);
    if (r[0] != std::floor(r[0]) || r[1] != std::floor(r[1]) || r[0] > r[1] || r[0] < 0 || r[1] > 9e15)
      s.fail("ids", "expected [first, last]: two integer particle ids >= 0, first <= last");
    const bool set_fixed = s.has("fixed"), set_force = s.has("external_force");
    const bool fixed = s.flag("fixed", false);
    const Vec3 force = s.vec3("external_force", Vec3{});
    if (!set_fixed && !set_force) s.fail("fixed", "a group sets fixed and/or external_force");
    s.done();
    const long first = static_cast<long>(r[0]), last = static_cast<long>(r[1]);
    Index hits = 0;
    ParticleStore& P = sim.particles;
    for (Index k = 0; k < P.size(); ++k) {
      if (P.id[k] < first || P.id[k] > last) continue;
      if (set_fixed) P.frozen[k] = fixed ? 1 : 0;
      if (set_force) P.fext[k] = force;
      ++hits;
    }
    if (hits == 0)
      s.fail("ids", "no particle has an id in [" + std::to_string(first) + ", " + std::to_string(last) + "]");
  }
  std::vector<std::string> geometry_keys;
  for (const char* kind : {"planes", "rollers"})
    for (Section& s : root.tables(kind)) {
      sim.geometries.push_back(read_geometry(s, sim, kind[0] == 'p' ? Geometry::Plane : Geometry::Roller));
      geometry_keys.push_back(s.path());
      setup.velocity_keys.push_back(s.path() + ".velocity");
    }
  for (Section& s : root.tables("meshes")) {
    Geometry g = read_mesh(s, deck, sim);
    // its series and its output are named by it
    if (g.name.empty() || g.name.find('/') != std::string::npos || g.name.find('.') != std::string::npos)
      s.fail("name", "expected a name without '/' or '.' (it names the mesh's series and output)");
    sim.geometries.push_back(std::move(g));
    geometry_keys.push_back(s.path());
    setup.velocity_keys.push_back("");  // a mesh moves by its motion segments (docs/meshes.md)
  }
  // the result file's series are named by the geometries
  for (std::size_t g = 0; g < sim.geometries.size(); ++g)
    for (std::size_t h = 0; h < g; ++h)
      if (sim.geometries[g].name == sim.geometries[h].name)
        deck.fail_at(geometry_keys[g] + ".name", "\"" + sim.geometries[g].name + "\" is also the name of " +
                                                    geometry_keys[h] + " (" + deck.where(geometry_keys[h] + ".name") +
                                                    "): expected a name of its own");
  root.done();
  if (sim.particles.size() == 0) throw DeckError(deck.file + ": the scene has no particles ([[particles]], [[blocks]] or [[stalk_fill]])");
  finish_physics(deck, sim, setup);
}

}  // namespace culm
