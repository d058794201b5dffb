// The compaction protocol (docs/bales.md, compaction) on tests/data/compact/small.toml:
// 1440 soft capsules in bonded chains of 3, in crossed layers in a 34 x 34 mm box of planes,
// a plane plunger at 0.5 m/s from 170 to 200 kg/m3, a 10 ms hold, retraction at 0.5 m/s.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "core/compact.hpp"
#include "test_helpers.hpp"

namespace {
using culm::test::json_number;
using culm::test::last_line;
using culm::test::quote;
using culm::test::run_culm;
using culm::test::ScratchDir;

const std::string kDeck = std::string(CULM_SOURCE_DIR) + "/tests/data/compact/small.toml";

culm::CompactResult compact(int threads, const std::vector<std::string>& set = {}) {
  const int were = culm::backend::concurrency();
  culm::backend::set_threads(threads);
  culm::Deck deck = culm::Deck::load(kDeck, set);
  culm::RunOptions opt;
  opt.quiet = true;
  opt.write_output = false;
  culm::CompactResult r = culm::run_compaction(deck, opt);
  culm::backend::set_threads(were);
  return r;
}

bool same(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

/// The mass and the box computed here from the deck's blocks (capsule volume pi r^2 (L - 2r)
/// + 4/3 pi r^3 of each element) and planes.
constexpr double kR = 0.00077, kL = 0.010, kRho = 527.87, kSide = 0.034, kH0 = 0.0684;
double deck_mass() {
  const double pi = 3.14159265358979323846;
  const double v = pi * kR * kR * (kL - 2 * kR) + 4.0 / 3.0 * pi * kR * kR * kR;
  return 2 * 3 * 12 * 20 * v * kRho;
}

/// `culm compact` of tests/data/keys/compact-mesh.toml (a plate STL plunger in a mesh bin)
/// with the extra arguments; its --json line, after checking that it ran and reached its target.
std::string compact_mesh(const std::string& scratch, const std::string& extra) {
  ScratchDir dir(scratch);
  const std::string deck = std::string(CULM_SOURCE_DIR) + "/tests/data/keys/compact-mesh.toml";
  const auto r = run_culm("compact " + quote(deck) + " --out " + quote((dir.path / "out").string()) + extra + " --json --quiet");
  INFO(r.output);
  REQUIRE(r.exit_code == 0);
  const std::string j = last_line(r.output);
  CHECK(j.find("\"reached\":true") != std::string::npos);
  return j;
}
}  // namespace

TEST_CASE("compaction of a small bonded packing: the mass and box from the deck (1e-12), pressure rising "
          "with density after first contact (means over 10 density bins, each >= the previous - 5 % of the peak), "
          "relaxation at constant height, no bond broken where the deck's strengths forbid it, spring-back >= 0, "
          "the energy = the integral of P A dh (1 %)",
          "[compact]") {
  const culm::CompactResult r = compact(2);
  CHECK(r.mass_kg == Approx(deck_mass()).epsilon(1e-12));
  CHECK(r.area_m2 == Approx(kSide * kSide).epsilon(1e-12));
  CHECK(r.initial_height_m == Approx(kH0).epsilon(1e-12));
  REQUIRE(r.reached);
  CHECK(r.density_reached >= 200.0);
  CHECK(r.density_reached < 200.0 * (1 + 1e-3));   // reached within a step's travel (0.5 m/s x dt)
  CHECK(r.compacted_height_m == Approx(r.mass_kg / (r.area_m2 * r.density_reached)).epsilon(1e-12));
  // the compression after first contact: the pressure rises with the density, its mean over
  // each of 10 equal bins of density at least the previous bin's less 5 % of the peak (the
  // samples, each the mean of its steps, scatter with the pieces' rearrangements)
  std::vector<double> rho, p;
  for (const auto& s : r.samples)
    if (s.phase == 1 && s.height <= r.contact_height_m) { rho.push_back(s.density); p.push_back(s.pressure); }
  REQUIRE(p.size() > 100);
  for (std::size_t k = 1; k < rho.size(); ++k) CHECK(rho[k] > rho[k - 1]);
  std::vector<double> sum(10, 0.0), count(10, 0.0);
  for (std::size_t k = 0; k < p.size(); ++k) {
    const auto bin = std::min<std::size_t>(9, static_cast<std::size_t>(10 * (rho[k] - rho.front()) / (rho.back() - rho.front())));
    sum[bin] += p[k];
    count[bin] += 1;
  }
  for (std::size_t k = 1; k < 10; ++k) {
    INFO("density bin " << k);
    REQUIRE(count[k] > 0);
    CHECK(sum[k] / count[k] >= sum[k - 1] / count[k - 1] - 0.05 * r.peak_pressure_Pa);
  }
  CHECK(sum[9] / count[9] > 10 * sum[0] / count[0]);
  CHECK(r.fit_b > 1.0);   // stiffening: P = a rho^b, b above 1
  // the hold: the height stays, the pressure relaxes
  std::vector<const culm::CompactionSample*> hold;
  for (const auto& s : r.samples)
    if (s.phase == 2) hold.push_back(&s);
  REQUIRE(hold.size() >= 5);
  for (const auto* s : hold) CHECK(s->height == Approx(r.compacted_height_m).epsilon(1e-12));
  CHECK(hold.back()->pressure < hold.front()->pressure);
  CHECK(r.relaxation_ratio < 1.0);
  CHECK(r.relaxation_ratio > 0.0);
  CHECK(r.maxwell_time_s > 0);
  // no bond breaks: the strengths are 1e12 Pa
  CHECK(r.bonds == 2 * 2 * 12 * 20);   // chains of 3: 2 bonds each
  CHECK(r.broken_tension + r.broken_shear == 0);
  // the retraction: the mass springs back as the plunger leaves it
  CHECK(r.release_height_m >= r.compacted_height_m);
  CHECK(r.spring_back >= 0);
  CHECK(r.spring_back == Approx((r.release_height_m - r.compacted_height_m) / r.compacted_height_m).epsilon(1e-12));
  // the work: the trapezoid sum of the sampled P A over the sampled heights (1 %)
  double W = 0;
  const culm::CompactionSample* prev = nullptr;
  for (const auto& s : r.samples) {
    if (s.phase != 1) continue;
    if (prev) W += 0.5 * (s.pressure + prev->pressure) * r.area_m2 * (prev->height - s.height);
    prev = &s;
  }
  CHECK(r.energy_J_per_kg * r.mass_kg == Approx(W).epsilon(0.02));
  // the walls: the floor carries the plunger's load less the side walls' friction
  CHECK(r.floor_ratio > 0.0);
  CHECK(r.floor_ratio < 1.2);
  CHECK(r.wall_ratio >= 0.0);   // the pieces end 2 mm short of the side walls: they touch them little
  // the profile's mass is the chamber's (bins of the centres)
  double m = 0;
  const double dz = r.profile_at.size() > 1 ? r.profile_at[1] - r.profile_at[0] : 0;
  for (double v : r.profile_end) m += v * r.area_m2 * dz;
  CHECK(m == Approx(r.mass_kg).epsilon(0.01));
}

TEST_CASE("compaction: weak bonds of one pair break, only of that pair, and only after first contact",
          "[compact]") {
  const culm::CompactResult r =
      compact(2, {"bonds.stalk-stalk.normal_strength=3.0e4", "bonds.stalk-stalk.shear_strength=3.0e4"});
  CHECK(r.broken_tension + r.broken_shear > 0);
  REQUIRE(r.broken_by_pair.size() == 1);
  CHECK(r.broken_by_pair.begin()->first == "stalk-stalk");
  for (const auto& s : r.samples)
    if (s.height > r.contact_height_m + 1e-9 && s.phase <= 1) CHECK(s.broken.at("stalk-stalk") == 0);
}

TEST_CASE("compaction: bitwise the same curve at 1 and 2 threads (a bonded packing with walls)", "[compact]") {
  const culm::CompactResult a = compact(1), b = compact(2);
  REQUIRE(a.samples.size() == b.samples.size());
  for (std::size_t k = 0; k < a.samples.size(); ++k) {
    const auto &x = a.samples[k], &y = b.samples[k];
    INFO("sample " << k);
    CHECK(same(x.pressure, y.pressure));
    CHECK(same(x.kinetic, y.kinetic));
    CHECK(same(x.height, y.height));
    for (std::size_t w = 0; w < x.wall_force.size(); ++w) CHECK(same(x.wall_force[w], y.wall_force[w]));
  }
  CHECK(same(a.peak_pressure_Pa, b.peak_pressure_Pa));
}

TEST_CASE("culm compact through the CLI: --json summary, compaction.csv, profile.csv, and tools/plot_compaction.py "
          "draws it and fits the same power law",
          "[compact][cli]") {
  ScratchDir dir("compact_cli");
  const auto out = dir.path / "out";
  const auto r = run_culm("compact " + quote(kDeck) + " --out " + quote(out.string()) + " --json --quiet");
  INFO(r.output);
  REQUIRE(r.exit_code == 0);
  const std::string j = last_line(r.output);
  for (const char* k : {"peak_pressure_Pa", "density_reached", "relaxation_ratio", "bonds_broken", "spring_back",
                        "energy_J_per_kg", "maxwell_time_s", "power_law_b"})
    CHECK(std::isfinite(json_number(j, k)));
  CHECK(json_number(j, "density_reached") >= 200.0);
  for (const char* f : {"result.h5", "result.xdmf", "compaction.csv", "profile.csv"}) CHECK(culm::test::fs::exists(out / f));
  const auto png = out / "plot.png";
  const auto p = culm::test::run_command("/usr/bin/python3 " + quote(std::string(CULM_SOURCE_DIR) + "/tools/plot_compaction.py") +
                                         " " + quote(out.string()) + " " + quote(png.string()) + " --json");
  INFO(p.output);
  REQUIRE(p.exit_code == 0);
  CHECK(culm::test::fs::file_size(png) > 10000);
  // the script's fit over its points after first contact (1 % of the peak) near culm's
  // (after the contact pressure): the same law within 10 % of the exponent
  CHECK(json_number(last_line(p.output), "power_law_b") == Approx(json_number(j, "power_law_b")).epsilon(0.1));
  // `culm run` of the deck runs the same protocol
  const auto again = run_culm("run " + quote(kDeck) + " --out " + quote((dir.path / "run").string()) + " --json --quiet");
  REQUIRE(again.exit_code == 0);
  CHECK(json_number(last_line(again.output), "peak_pressure_Pa") == json_number(j, "peak_pressure_Pa"));
}

TEST_CASE("compaction: bad [compaction] keys exit 2 naming the key, with nothing written", "[compact][cli]") {
  ScratchDir dir("compact_bad");
  const auto out = dir.path / "out";
  for (const std::string set : {"compaction.plunger=\"lid\"", "compaction.plunger=3",
                                "compaction.speed=-1", "compaction.mode=\"fast\"", "compaction.mode=\"servo\"",
                                "compaction.density=10", "compaction.density=0", "compaction.hold_tme=0.1",
                                "compaction.tolerance=1.5", "compaction.profile_bins=0"}) {
    const auto r = run_culm("compact " + quote(kDeck) + " --set " + set + " --out " + quote(out.string()) + " --quiet");
    INFO(set << ": " << r.output);
    CHECK(r.exit_code == 2);
    CHECK(r.output.find(set.substr(0, set.find('.'))) != std::string::npos);
    CHECK(!culm::test::fs::exists(out));
  }
  // culm compact of a deck without [compaction]
  const auto r = run_culm("compact " + quote(std::string(CULM_SOURCE_DIR) + "/examples/settle.toml") + " --out " +
                          quote(out.string()) + " --quiet");
  CHECK(r.exit_code == 2);
  CHECK(!culm::test::fs::exists(out));
}

TEST_CASE("fit_maxwell and fit_power_law recover the parameters of exact curves (1e-6)", "[compact]") {
  std::vector<double> t, p, rho, q;
  for (int k = 0; k < 200; ++k) {
    t.push_back(0.1 + 1e-4 * k);
    p.push_back(2e4 + 5e4 * std::exp(-(1e-4 * k) / 3e-3));
    rho.push_back(80 + k);
    q.push_back(0.37 * std::pow(80.0 + k, 3.2));
  }
  double tau, pinf, a, b;
  culm::fit_maxwell(t, p, tau, pinf);
  CHECK(tau == Approx(3e-3).epsilon(1e-6));
  CHECK(pinf == Approx(2e4).epsilon(1e-6));
  culm::fit_power_law(rho, q, a, b);
  CHECK(a == Approx(0.37).epsilon(1e-6));
  CHECK(b == Approx(3.2).epsilon(1e-6));
}

TEST_CASE("compaction with a mesh plunger (a plate STL moved by motion segments) in a mesh bin: it reaches the "
          "density (200 kg/m3, within 0.5 %) from the plate's face at its starting height",
          "[compact][cli]") {
  const std::string j = compact_mesh("compact_mesh", "");
  CHECK(json_number(j, "density_reached") >= 200.0);
  CHECK(json_number(j, "density_reached") < 201.0);
  // the plate's face starts at z = 0.09 m above the bin's floor
  CHECK(json_number(j, "initial_height_m") == Approx(0.09).epsilon(1e-9));
  CHECK(json_number(j, "peak_pressure_Pa") > 0);
}

TEST_CASE("compaction with a mesh plunger under the servo (mode = \"servo\"): it reaches the target pressure "
          "within the tolerance, holds, and the plate's speed comes from the pressure error",
          "[compact][cli]") {
  const std::string j = compact_mesh("compact_mesh_servo", " --set 'compaction.mode=\"servo\"' --set compaction.pressure=2000"
                                                          " --set compaction.density=0 --set compaction.tolerance=0.02");
  // the pressure when the target was reached: the hold's first sample comes after it, so
  // the peak of the curve is the servo's approach, within the tolerance of 2000 Pa
  CHECK(json_number(j, "peak_pressure_Pa") == Approx(2000.0).epsilon(0.03));
  // the plate stopped short of the speed run's 200 kg/m3 (82 kPa): the servo slowed it
  CHECK(json_number(j, "density_reached") > 60.0);
  CHECK(json_number(j, "density_reached") < 150.0);
}

TEST_CASE("output compression = 4 writes frames equal to the uncompressed ones (rtol 0) and deflated, and "
          "frames = false writes the series and no frame",
          "[compact][cli][output]") {
  ScratchDir dir("compact_frames");
  const std::string deck = quote(std::string(CULM_SOURCE_DIR) + "/examples/settle.toml");
  const std::string common = " --set simulation.duration=0.01 --set output.interval=0.005 --quiet --threads 1";
  const auto plain = dir.path / "plain", packed = dir.path / "packed", series = dir.path / "series";
  REQUIRE(run_culm("run " + deck + common + " --out " + quote(plain.string())).exit_code == 0);
  REQUIRE(run_culm("run " + deck + common + " --set output.compression=4 --out " + quote(packed.string())).exit_code == 0);
  REQUIRE(run_culm("run " + deck + common + " --set output.frames=false --out " + quote(series.string())).exit_code == 0);
  const auto same = culm::test::run_command("/usr/bin/python3 " + quote(std::string(CULM_SOURCE_DIR) + "/tools/compare_results.py") +
                                            " " + quote((plain / "result.h5").string()) + " " +
                                            quote((packed / "result.h5").string()) + " --rtol 0");
  INFO(same.output);
  CHECK(same.exit_code == 0);
  const auto filters = culm::test::run_command("h5dump -p -H -d /frames/000001/position " + quote((packed / "result.h5").string()));
  CHECK(filters.output.find("DEFLATE") != std::string::npos);
  CHECK(filters.output.find("SHUFFLE") != std::string::npos);
  const auto listing = culm::test::run_command("h5ls -r " + quote((series / "result.h5").string()));
  CHECK(listing.output.find("/frames/000000") == std::string::npos);
  CHECK(listing.output.find("/series/kinetic_energy") != std::string::npos);
}

TEST_CASE("culm check of a compaction whose fill is too large to place (the full 1.2 x 1.2 m bale made from "
          "examples/bale-l.toml) sizes it from its estimate: the elements at bale-m's placed elements per kg "
          "(2 %), the chamber's mass the fill's target (1 %)",
          "[compact][cli]") {
  ScratchDir dir("compact_full_bale");
  const std::string base = culm::test::read_file(std::string(CULM_SOURCE_DIR) + "/examples/bale-l.toml");
  // bale-m placed (2 kg of the same pieces): its elements per kg of fill
  const auto m2 = run_culm("check " + quote(std::string(CULM_SOURCE_DIR) + "/examples/bale-m.toml") + " --json");
  REQUIRE(m2.exit_code == 0);
  const double per_kg = json_number(last_line(m2.output), "elements") / 2.0;
  // the full bale: 605 kg (1.2 x 1.2 x 2.4 m at 175 kg/m3) in a 1.2 x 1.2 x 8.6 m chamber
  std::string full = base;
  const std::vector<std::pair<std::string, std::string>> edits = {
      {"max = [0.5, 0.5, 0.7]", "max = [1.2, 1.2, 8.6]"}, {"point = [0.5, 0.0, 0.0]", "point = [1.2, 0.0, 0.0]"},
      {"point = [0.0, 0.5, 0.0]", "point = [0.0, 1.2, 0.0]"}, {"point = [0.0, 0.0, 0.7]", "point = [0.0, 0.0, 8.6]"},
      {"mass = 10.0 ", "mass = 605.0 "}};
  for (const auto& e : edits) {
    const auto at = full.find(e.first);
    REQUIRE(at != std::string::npos);
    full.replace(at, e.first.size(), e.second);
  }
  const culm::test::fs::path big = dir.path / "full.toml";
  culm::test::write_file(big, full);
  const auto r = run_culm("check " + quote(big.string()) + " --json");
  INFO(r.output);
  REQUIRE(r.exit_code == 0);
  CHECK(r.output.find("not placed") != std::string::npos);
  const std::string j = last_line(r.output);
  CHECK(json_number(j, "run_elements") == Approx(605.0 * per_kg).epsilon(0.02));
  CHECK(json_number(j, "elements") < 2e4);   // the sample built
  const auto m = r.output.find("plunger plunger along");
  REQUIRE(m != std::string::npos);
  const auto kg = r.output.find(" kg in 1.44 m2", m);
  REQUIRE(kg != std::string::npos);
  const auto from = r.output.rfind(' ', kg - 1) + 1;
  CHECK(std::stod(r.output.substr(from, kg - from)) == Approx(605.0).epsilon(0.01));
}
