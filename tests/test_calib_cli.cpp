// `culm doe` and `culm calibrate` end to end through the CLI, on the real solver with very
// coarse bending settings: a small calibration that writes every output, a two-stage
// calibration, a doe with failing runs that is killed (SIGKILL) and resumed, bad decks.
#include <catch2/catch.hpp>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "calib/measured.hpp"
#include "calib/runner.hpp"
#include "core/curve.hpp"
#include "test_helpers.hpp"

namespace fs = std::filesystem;

namespace {

const std::string kCulm = CULM_BINARY;
const fs::path kSource = CULM_SOURCE_DIR;

// Bending settings that make a run take well under a second; output of the first and last
// frame only.
const char* kCoarse =
    "[set]\n"
    "bending.speed = 0.5\n"
    "bending.settle_time = 0.0003\n"
    "bending.stroke = 0.0008\n"
    "simulation.dt_fraction = 0.4\n"
    "output.interval = 1.0\n";

fs::path fresh_dir(const std::string& tag) {
  const fs::path d = fs::temp_directory_path() / ("culm_test_calib_cli_" + std::to_string(::getpid()) + "_" + tag);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

using culm::test::cells;
using culm::test::lines;
using culm::test::slurp;

void write(const fs::path& p, const std::string& text) {
  std::ofstream out(p, std::ios::binary);
  out << text;
}

std::string quote(const std::string& s) {
  std::string o = "'";
  for (char c : s) o += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return o + "'";
}

struct Result {
  int rc = -1;
  std::string out, err;
  std::string json() const {  // the last line of stdout
    std::string s = out;
    while (!s.empty() && s.back() == '\n') s.pop_back();
    const auto nl = s.rfind('\n');
    return nl == std::string::npos ? s : s.substr(nl + 1);
  }
};

Result run_culm(const std::string& args, const fs::path& dir) {
  const fs::path o = dir / "stdout.txt", e = dir / "stderr.txt";
  const std::string cmd = quote(kCulm) + " " + args + " > " + quote(o.string()) + " 2> " + quote(e.string());
  const int st = std::system(cmd.c_str());
  Result r;
  r.rc = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  r.out = slurp(o);
  r.err = slurp(e);
  return r;
}

// The number after "key": (first occurrence), NaN when absent or null.
double json_number(const std::string& j, const std::string& key) {
  const auto p = j.find("\"" + key + "\":");
  if (p == std::string::npos) return NAN;
  const char* s = j.c_str() + p + key.size() + 3;
  char* end = nullptr;
  const double v = std::strtod(s, &end);
  return end == s ? NAN : v;
}

// The text of the value after "key": up to its closing bracket (objects and arrays).
std::string json_value(const std::string& j, const std::string& key) {
  const auto p = j.find("\"" + key + "\":");
  if (p == std::string::npos) return "";
  std::size_t i = p + key.size() + 3;
  int depth = 0;
  bool in_str = false;
  const std::size_t start = i;
  for (; i < j.size(); ++i) {
    const char c = j[i];
    if (in_str) {
      if (c == '\\') ++i;
      else if (c == '"') in_str = false;
      continue;
    }
    if (c == '"') in_str = true;
    else if (c == '{' || c == '[') ++depth;
    else if (c == '}' || c == ']') {
      if (depth == 0) break;
      if (--depth == 0) {
        ++i;
        break;
      }
    } else if (c == ',' && depth == 0) break;
  }
  return j.substr(start, i - start);
}

int column(const std::vector<std::string>& header, const std::string& name) {
  const auto it = std::find(header.begin(), header.end(), name);
  REQUIRE(it != header.end());
  return static_cast<int>(it - header.begin());
}

std::string base_line(const char* deck) { return "base = " + quote((kSource / "examples" / deck).string()) + "\n"; }

const char* kInternodeFactors =
    "[[factors]]\nsymbol = \"BDS_I-I\"\npath = \"bonds.internode-internode.disk_scale\"\nlow = 0.9\nhigh = 1.8\n"
    "[[factors]]\nsymbol = \"S_N,I-I\"\npath = \"bonds.internode-internode.normal_stiffness\"\nlow = 5e10\nhigh = 25e10\n"
    "[[factors]]\nsymbol = \"nu_I\"\npath = \"materials.internode.poisson\"\nlow = 0.15\nhigh = 0.45\n";

// Four more factors: with kInternodeFactors they fill all 7 columns of a PB-8 design.
const char* kMoreFactors =
    "[[factors]]\npath = \"materials.internode.youngs_modulus\"\nlow = 2e9\nhigh = 6e9\n"
    "[[factors]]\npath = \"contacts.internode-steel.restitution\"\nlow = 0.2\nhigh = 0.6\n"
    "[[factors]]\npath = \"contacts.internode-steel.static_friction\"\nlow = 0.2\nhigh = 0.6\n"
    "[[factors]]\npath = \"contacts.internode-internode.restitution\"\nlow = 0.2\nhigh = 0.6\n";

}  // namespace

TEST_CASE("culm calibrate: a small calibration runs end to end and writes every output", "[calib_cli]") {
  const fs::path dir = fresh_dir("small");
  const fs::path out = dir / "out";
  write(dir / "cal.toml", base_line("internode.toml") +
                              "name = \"small\"\n"
                              "target = 10.0\n"
                              "seeds = [1, 2, 3]\n"
                              "[design]\nkind = \"plackett-burman\"\nruns = 8\n"
                              "[ascent]\nfine_cap = 4\n" +
                              std::string(kCoarse) + kInternodeFactors);
  const Result r = run_culm("calibrate " + quote((dir / "cal.toml").string()) + " --out " + quote(out.string()) +
                            " --workers 2 --quiet --json",
                        dir);
  INFO(r.err);
  REQUIRE(r.rc == 0);
  const std::string j = r.json();
  INFO(j);
  CHECK(json_value(j, "command") == "\"calibrate\"");
  CHECK(json_value(j, "significant").find("\"BDS_I-I\"") != std::string::npos);
  const std::string outcome = json_value(j, "outcome");
  CHECK((outcome == "\"converged\"" || outcome == "\"capped\""));
  const std::string chosen = json_value(j, "chosen");
  CHECK(chosen.find("\"bonds.internode-internode.disk_scale\":") != std::string::npos);
  const double mean = json_number(j, "mean_F_B_N");
  CHECK(std::isfinite(mean));
  const double dev = json_number(j, "deviation");
  CHECK(std::abs(dev - std::abs(mean - 10.0) / 10.0) < 1e-9);
  CHECK(dev < 0.5);
  const double runs = json_number(j, "runs");
  CHECK(runs >= 8 + 5 + 2 + 1);
  CHECK(json_number(j, "failed_runs") == 0);
  CHECK(json_number(j, "executed") == runs);
  CHECK(json_number(j, "reused") == 0);
  CHECK(json_number(j, "wall_s") > 0);
  CHECK(json_value(j, "plots") == "true");

  // every file
  for (const char* f : {"report.md", "results.csv", "effects.csv", "ascent.csv", "final.toml", "final-small.toml",
                        "design-small.csv", "journal.jsonl", "pareto-small.png", "ascent-small.png"}) {
    INFO(f);
    CHECK(fs::is_regular_file(out / f));
    CHECK(fs::file_size(out / f) > 0);
  }
  const auto res = lines(slurp(out / "results.csv"));
  REQUIRE(static_cast<double>(res.size()) == runs + 1);
  const auto header = cells(res[0]);
  const int c_key = column(header, "key"), c_phase = column(header, "phase"), c_fb = column(header, "F_B_N");
  column(header, "S_N,I-I");
  column(header, "pieces");
  column(header, "bonds_broken");
  int screening = 0;
  std::map<std::string, double> fb_of;
  for (std::size_t k = 1; k < res.size(); ++k) {
    const auto c = cells(res[k]);
    REQUIRE(c.size() == header.size());
    screening += c[c_phase] == "screening";
    fb_of[c[c_key]] = std::strtod(c[c_fb].c_str(), nullptr);
    CHECK(fs::is_regular_file(out / "runs" / c[c_key] / "result.h5"));
    CHECK(fs::is_regular_file(out / "runs" / c[c_key] / "deck.toml"));
  }
  CHECK(screening == 8);
  CHECK(lines(slurp(out / "effects.csv")).size() == 1 + 3 + 4);  // 3 factors, 4 dummies
  const std::string report = slurp(out / "report.md");
  for (const char* s : {"mean at -1 (N)", "mean at +1 (N)", "partial variance", "| no. |", "mean (N)", "BDS_I-I",
                        "final-small.toml", "pareto-small.png"}) {
    INFO(s);
    CHECK(report.find(s) != std::string::npos);
  }

  // final.toml runs as it is and repeats the chosen point's run with the deck's seed (1)
  const Result b = run_culm("bend " + quote((out / "final.toml").string()) + " --out " + quote((dir / "bend").string()) +
                            " --threads 1 --quiet --json",
                        dir);
  INFO(b.err);
  REQUIRE(b.rc == 0);
  const double fb = json_number(b.json(), "F_max_N");
  const int row = static_cast<int>(json_number(json_value(j, "stages"), "chosen_row"));
  REQUIRE(row > 0);
  std::string key = "small-fine" + std::string(row < 10 ? "0" : "") + std::to_string(row) + "-s1";
  if (!fb_of.count(key)) key = "small-coarse" + std::string(row < 10 ? "0" : "") + std::to_string(row) + "-s1";
  REQUIRE(fb_of.count(key));
  CHECK(fb == Approx(fb_of[key]).epsilon(1e-9));

  // run again: everything comes from the journal
  const Result again = run_culm("calibrate " + quote((dir / "cal.toml").string()) + " --out " + quote(out.string()) +
                                " --workers 2 --quiet --json",
                            dir);
  REQUIRE(again.rc == 0);
  CHECK(json_number(again.json(), "executed") == 0);
  CHECK(json_number(again.json(), "reused") == runs);
  fs::remove_all(dir);
}

TEST_CASE("culm calibrate: two stages, the second starts from the first's result", "[calib_cli]") {
  const fs::path dir = fresh_dir("two");
  const fs::path out = dir / "out";
  const std::string deck =
      base_line("internode.toml") + "seeds = [1, 2, 3]\n" + kCoarse +
      "[[stages]]\nname = \"inter\"\ntarget = 8.0\n"
      "[stages.design]\nkind = \"plackett-burman\"\nruns = 8\n"
      "[stages.ascent]\nfine_cap = 2\n"
      "[[stages.factors]]\nsymbol = \"BDS_I-I\"\npath = \"bonds.internode-internode.disk_scale\"\nlow = 0.9\nhigh = 1.8\n"
      "[[stages.factors]]\nsymbol = \"E_I\"\npath = \"materials.internode.youngs_modulus\"\nlow = 2e9\nhigh = 6e9\n"
      "[[stages]]\nname = \"node\"\ntarget = 8.0\n"
      "[stages.set]\n\"sample.kind\" = \"node\"\n"
      "[stages.design]\nkind = \"plackett-burman\"\nruns = 8\n"
      "[stages.ascent]\nfine_cap = 2\n"
      "[stages.overrides]\n\"bonds.internode-node.normal_strength\" = 1.0e8\n"
      "[[stages.equalities]]\nfrom = \"contacts.internode-steel\"\nto = \"contacts.node-steel\"\n"
      "keys = [\"restitution\", \"static_friction\", \"rolling_friction\"]\n"
      "[[stages.factors]]\nsymbol = \"BDS_I-N\"\npath = \"bonds.internode-node.disk_scale\"\nlow = 0.9\nhigh = 1.8\n"
      "[[stages.factors]]\nsymbol = \"E_N\"\npath = \"materials.node.youngs_modulus\"\nlow = 3e9\nhigh = 9e9\n"
      "[[stages.factors]]\nsymbol = \"e_I-St\"\npath = \"contacts.internode-steel.restitution\"\nlow = 0.2\nhigh = 0.6\n";
  write(dir / "cal.toml", deck);
  const Result r = run_culm("calibrate " + quote((dir / "cal.toml").string()) + " --out " + quote(out.string()) +
                            " --workers 2 --quiet --json",
                        dir);
  INFO(r.err);
  REQUIRE(r.rc == 0);
  const std::string j = r.json();
  INFO(j);
  CHECK(json_value(j, "stage") == "\"node\"");
  const std::string stages = json_value(j, "stages");
  const std::string s1 = json_value(stages, "inter"), s2 = json_value(stages, "node");
  REQUIRE(!s1.empty());
  REQUIRE(!s2.empty());
  for (const char* f : {"final-inter.toml", "final-node.toml", "final.toml", "pareto-inter.png", "pareto-node.png",
                        "ascent-inter.png", "ascent-node.png", "report.md"}) {
    INFO(f);
    CHECK(fs::is_regular_file(out / f));
  }
  CHECK(lines(slurp(out / "final.toml")).size() == lines(slurp(out / "final-node.toml")).size());
  // stage 2's deck carries stage 1's chosen disk scale and the equality
  const double bds1 = json_number(json_value(s1, "final"), "bonds.internode-internode.disk_scale");
  REQUIRE(std::isfinite(bds1));
  const std::string node_deck = slurp(out / "runs" / "node-screen01-s1" / "deck.toml");
  const std::string final_node = slurp(out / "final.toml");
  CHECK(final_node.find("kind = \"node\"") != std::string::npos);
  const Result chk = run_culm("bend " + quote((out / "final.toml").string()) + " --out " + quote((dir / "bend").string()) +
                              " --threads 1 --quiet --json",
                          dir);
  INFO(chk.err);
  REQUIRE(chk.rc == 0);
  CHECK(json_value(chk.json(), "sample") == "\"node\"");
  auto value_in = [](const std::string& toml, const std::string& table, const std::string& key) {
    const auto t = toml.find("[" + table + "]\n");
    REQUIRE(t != std::string::npos);
    const auto k = toml.find("\n" + key + " = ", t);
    REQUIRE(k != std::string::npos);
    return std::strtod(toml.c_str() + k + key.size() + 4, nullptr);
  };
  CHECK(value_in(node_deck, "bonds.internode-internode", "disk_scale") == bds1);
  CHECK(value_in(final_node, "bonds.internode-internode", "disk_scale") == bds1);
  CHECK(value_in(final_node, "bonds.internode-node", "normal_strength") == 1.0e8);
  CHECK(value_in(final_node, "contacts.node-steel", "restitution") ==
        value_in(final_node, "contacts.internode-steel", "restitution"));
  // in a node screening run the node-steel restitution follows the factor e_I-St
  CHECK(value_in(node_deck, "contacts.node-steel", "restitution") ==
        value_in(node_deck, "contacts.internode-steel", "restitution"));
  fs::remove_all(dir);
}

TEST_CASE("culm doe: failing runs are recorded, a killed sweep resumes without redoing finished runs", "[calib_cli]") {
  const fs::path dir = fresh_dir("doe");
  // 2 x 2 full factorial; the runs with max_speed at its low level fail (exploding velocity)
  write(dir / "doe.toml", base_line("internode.toml") + kCoarse +
                              "[design]\nkind = \"full-factorial\"\n"
                              "[[factors]]\nsymbol = \"vmax\"\npath = \"simulation.max_speed\"\nlow = 0.05\nhigh = 500\n"
                              "[[factors]]\nsymbol = \"BDS\"\npath = \"bonds.internode-internode.disk_scale\"\nlow = 0.9\n"
                              "high = 1.8\n");
  const std::string deck = quote((dir / "doe.toml").string());

  // an uninterrupted sweep
  const fs::path ref = dir / "ref";
  const Result a = run_culm("doe " + deck + " --out " + quote(ref.string()) + " --workers 2 --json", dir);
  INFO(a.err);
  REQUIRE(a.rc == 0);
  CHECK(json_number(a.json(), "runs") == 4);
  CHECK(json_number(a.json(), "executed") == 4);
  CHECK(json_number(a.json(), "failed") == 2);
  CHECK(json_number(a.json(), "numerical") == 2);
  CHECK(a.out.find("2 failed") != std::string::npos);
  const std::string ref_csv = slurp(ref / "results.csv");
  const auto rows = lines(ref_csv);
  REQUIRE(rows.size() == 5);  // header + one row per run
  const auto header = cells(rows[0]);
  const int c_status = column(header, "status"), c_fb = column(header, "F_B_N"), c_run = column(header, "run");
  column(header, "seed");
  column(header, "pieces");
  column(header, "bonds_broken");
  column(header, "vmax");
  for (std::size_t k = 1; k < rows.size(); ++k) {
    const auto c = cells(rows[k]);
    CHECK(c[c_run] == std::to_string(k));
    CHECK(c[c_status] == (k % 2 == 1 ? "numerical" : "ok"));  // standard order: vmax low on odd runs
    CHECK(c[c_fb].empty() == (k % 2 == 1));
  }

  // the same sweep, killed after two runs are journaled, then restarted
  const fs::path out = dir / "killed";
  const fs::path journal = out / "journal.jsonl";
  const pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    const std::string o = out.string(), d = (dir / "doe.toml").string();
    const int devnull = ::open("/dev/null", O_WRONLY);
    ::dup2(devnull, 1);
    ::dup2(devnull, 2);
    ::execl(kCulm.c_str(), kCulm.c_str(), "doe", d.c_str(), "--out", o.c_str(), "--workers", "1", "--quiet",
            static_cast<char*>(nullptr));
    ::_exit(127);
  }
  bool killed = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (std::chrono::steady_clock::now() < deadline) {
    const std::string text = fs::exists(journal) ? slurp(journal) : std::string();
    if (std::count(text.begin(), text.end(), '\n') >= 2) {
      killed = ::kill(pid, SIGKILL) == 0;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  int wstatus = 0;
  ::waitpid(pid, &wstatus, 0);
  REQUIRE(killed);
  REQUIRE(WIFSIGNALED(wstatus));
  CHECK(WTERMSIG(wstatus) == SIGKILL);
  CHECK_FALSE(fs::exists(out / "results.csv"));
  const auto journaled = culm::calib::read_journal(journal);
  const int n1 = static_cast<int>(journaled.size());
  REQUIRE(n1 >= 2);
  REQUIRE(n1 < 4);

  const Result b = run_culm("doe " + deck + " --out " + quote(out.string()) + " --workers 2 --json", dir);
  INFO(b.err);
  REQUIRE(b.rc == 0);
  CHECK(json_number(b.json(), "reused") == n1);
  CHECK(json_number(b.json(), "executed") == 4 - n1);
  CHECK(slurp(out / "results.csv") == ref_csv);
  std::map<std::string, int> count;
  for (const auto& l : lines(slurp(journal))) ++count[culm::calib::parse_journal_line(l).first];
  CHECK(count.size() == 4);
  for (const auto& [k, n] : count) {
    INFO(k);
    CHECK(n == 1);  // no finished run ran again
  }
  // once more: nothing to do
  const Result c = run_culm("doe " + deck + " --out " + quote(out.string()) + " --json", dir);
  REQUIRE(c.rc == 0);
  CHECK(json_number(c.json(), "executed") == 0);
  CHECK(slurp(out / "results.csv") == ref_csv);

  // a changed deck does not resume from this folder
  std::string changed = slurp(dir / "doe.toml");
  changed.replace(changed.rfind("high = 1.8"), 10, "high = 1.7");
  write(dir / "doe2.toml", changed);
  const Result d2 = run_culm("doe " + quote((dir / "doe2.toml").string()) + " --out " + quote(out.string()), dir);
  CHECK(d2.rc == 1);
  CHECK(d2.err.find("other parameters") != std::string::npos);
  fs::remove_all(dir);
}

TEST_CASE("culm doe: replicates give the pure error beside the dummies' S, the curve's numbers, a measured curve's RMSE",
          "[calib_cli]") {
  const fs::path dir = fresh_dir("doe_curves");
  // PB-8, 3 factors + 4 dummies, 2 replicates (seeds 1, 2: other ring angles); the curve's
  // numbers within the 0.8 mm stroke
  const std::string curve_keys =
      "bending.stiffness_window = [1e-4, 5e-4]\nbending.force_at = [2e-4, 4e-4]\nbending.work_to = 6e-4\n";
  const std::string deck_text = base_line("internode.toml") + "seeds = [1, 2]\n" + kCoarse + curve_keys +
                                "[design]\nkind = \"plackett-burman\"\nruns = 8\nreplicates = 2\n" + kInternodeFactors;
  write(dir / "doe.toml", deck_text);
  const Result a = run_culm("doe " + quote((dir / "doe.toml").string()) + " --out " + quote((dir / "a").string()) +
                                " --workers 2 --json",
                            dir);
  INFO(a.err << a.out);
  REQUIRE(a.rc == 0);
  CHECK(json_number(a.json(), "runs") == 16);
  CHECK(a.out.find("pure error S_pure") != std::string::npos);
  // effects.csv: the pure error has df = 8 rows x (2 - 1) and t_crit(0.975, 8) = 2.306
  const auto eff = lines(slurp(dir / "a" / "effects.csv"));
  REQUIRE(eff.size() == 1 + 7);
  const auto eh = cells(eff[0]);
  const auto e1 = cells(eff[1]);
  CHECK(e1[column(eh, "pure_df")] == "8");
  CHECK(std::stod(e1[column(eh, "t_crit_pure")]) == Approx(2.306).margin(1e-3));
  CHECK(std::stod(e1[column(eh, "pure_standard_error_N")]) > 0);
  CHECK(e1[column(eh, "decided_by")] == "dummies");
  // t_pure = E / S_pure
  CHECK(std::stod(e1[column(eh, "t_pure")]) ==
        Approx(std::stod(e1[column(eh, "effect_N")]) / std::stod(e1[column(eh, "pure_standard_error_N")])).epsilon(1e-12));

  // results.csv: the curve's numbers, each within what the curve allows
  const auto rows = lines(slurp(dir / "a" / "results.csv"));
  REQUIRE(rows.size() == 17);
  const auto h = cells(rows[0]);
  const int c_fb = column(h, "F_B_N"), c_k = column(h, "stiffness_N_per_mm"), c_f1 = column(h, "F_at_1_N"),
            c_f2 = column(h, "F_at_2_N"), c_f3 = column(h, "F_at_3_N"), c_work = column(h, "work_mJ"),
            c_w = column(h, "deflection_at_max_mm"), c_rmse = column(h, "rmse_N"), c_status = column(h, "status");
  for (std::size_t k = 1; k < rows.size(); ++k) {
    const auto c = cells(rows[k]);
    INFO(rows[k]);
    REQUIRE(c[c_status] == "ok");
    const double fb = std::stod(c[c_fb]), f1 = std::stod(c[c_f1]), f2 = std::stod(c[c_f2]);
    // the slope and the work of the run's own curve.csv (mm, N: N/mm and mJ)
    const auto curve = culm::calib::read_curve_csv(dir / "a" / "runs" / c[column(h, "key")] / "curve.csv");
    CHECK(std::stod(c[c_k]) == Approx(culm::curve_slope(curve.first, curve.second, 0.1, 0.5)).epsilon(1e-9));
    CHECK(std::stod(c[c_work]) == Approx(culm::curve_work_to(curve.first, curve.second, 0.6)).epsilon(1e-9));
    CHECK(f1 <= fb);  // F_B is the smoothed force's maximum over the stroke
    CHECK(f2 <= fb);
    CHECK(c[c_f3].empty());  // two travels given
    const double work = std::stod(c[c_work]);
    CHECK(work > 0);
    CHECK(work <= std::stod(c[column(h, "F_max_raw_N")]) * 0.6);  // the largest force times 0.6 mm (mJ = N mm)
    CHECK(std::stod(c[c_w]) <= 0.8 + 1e-9);
    CHECK(c[c_rmse].empty());  // no measured curve
  }

  // the curve of run 1, seed 1, as a measured curve: the same run compared with it has the
  // RMSE of its smoothing only (the centred mean of 11 samples against the samples, on the
  // measured grid); its F_B is unchanged
  const auto c1 = cells(rows[1]);
  const fs::path measured = dir / "a" / "runs" / c1[column(h, "key")] / "curve.csv";
  REQUIRE(fs::exists(measured));
  write(dir / "doe-m.toml", deck_text + "[measured]\nfiles = [" + quote(measured.string()) + "]\ngrid_mm = 0.02\n");
  const Result b = run_culm("doe " + quote((dir / "doe-m.toml").string()) + " --out " + quote((dir / "b").string()) +
                                " --workers 2 --json",
                            dir);
  INFO(b.err << b.out);
  REQUIRE(b.rc == 0);
  CHECK(lines(slurp(dir / "b" / "measured.csv")).size() > 30);
  const auto rb = lines(slurp(dir / "b" / "results.csv"));
  REQUIRE(rb.size() == 17);
  const auto b1 = cells(rb[1]);
  CHECK(b1[c_fb] == c1[c_fb]);  // bit for bit: a measured curve changes nothing of the run
  const auto raw = culm::calib::read_curve_csv(measured);
  std::vector<double> smooth(raw.second.size());
  const int n = static_cast<int>(raw.second.size());
  for (int k = 0; k < n; ++k) {
    double s = 0;
    for (int m = std::max(0, k - 5); m <= std::min(n - 1, k + 5); ++m) s += raw.second[m];
    smooth[k] = s / (std::min(n - 1, k + 5) - std::max(0, k - 5) + 1);
  }
  const auto grid = culm::calib::read_curve_csv(dir / "b" / "measured.csv").first;
  const double expect = culm::curve_rmse(culm::curve_on_grid(raw.first, smooth, grid),
                                         culm::curve_on_grid(raw.first, raw.second, grid));
  CHECK(expect > 0);
  CHECK(std::stod(b1[c_rmse]) == Approx(expect).epsilon(1e-6));
  for (std::size_t k = 2; k < rb.size(); ++k) CHECK(std::stod(cells(rb[k])[c_rmse]) > 0);
}

TEST_CASE("culm calibrate: a twin experiment (short stroke, two factors) recovers S_N,I-I within 10 % of its range "
          "and its F_B within 0.1 N",
          "[calib_cli]") {
  // the twin: the internode sample at S_N,I-I = 1.8e11 (the base deck has 1.65e11) and two
  // seeds; the calibration starts from the levels of S_N,I-I (5e10 to 25e10) and of
  // mu_S,I-St (0.2 to 0.6), screens a PB-8 (2 factors + 5 dummies) on J of F_B (tolerance
  // 0.1 N) and the RMSE against the twin mean curve (2 N: a run's smoothed curve against
  // the raw twin curves is about 1.1 N off at this speed), ascends and refines. Within
  // 0.8 mm the force is the sample's elastic response: F_B is about 9.6 N and moves by about
  // 0.2 N per 10 % of S_N,I-I's range (2e10) near the truth, the seeds differ by 0.1 N; the
  // steel friction barely moves it. So S_N,I-I must come back within 10 % of its range, and
  // mu_S,I-St is either not significant (reported as not identified) or, if it moves, stays
  // within its levels.
  const fs::path dir = fresh_dir("twin");
  const fs::path out = dir / "out";
  write(dir / "twin.toml",
        base_line("internode.toml") + "name = \"twin\"\nseeds = [1, 2]\n" + kCoarse +
            "[twin]\ntruth = { \"bonds.internode-internode.normal_stiffness\" = 1.8e11, "
            "\"contacts.internode-steel.static_friction\" = 0.4 }\nseeds = [21, 22]\ngrid_mm = 0.01\n"
            "[[objective]]\nresponse = \"F_B\"\ntolerance = 0.1\n"
            "[[objective]]\nresponse = \"rmse\"\ntarget = 0.0\ntolerance = 2.0\n"
            "[design]\nkind = \"plackett-burman\"\nruns = 8\n"
            "[ascent]\nfine_cap = 10\nfine_replicates = 1\n"
            "[refine]\nenabled = true\nmax_runs = 16\nreplicates = 1\nstep = 0.05\n"
            "[[factors]]\nsymbol = \"S_N,I-I\"\npath = \"bonds.internode-internode.normal_stiffness\"\nlow = 5e10\n"
            "high = 25e10\n"
            "[[factors]]\nsymbol = \"mu_S,I-St\"\npath = \"contacts.internode-steel.static_friction\"\nlow = 0.2\n"
            "high = 0.6\n");
  const auto t0 = std::chrono::steady_clock::now();
  const Result r = run_culm("calibrate " + quote((dir / "twin.toml").string()) + " --out " + quote(out.string()) +
                                " --workers 2 --quiet --json",
                            dir);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  INFO(r.err);
  REQUIRE(r.rc == 0);
  const std::string j = r.json();
  INFO(j);
  const double truth = 1.8e11, range = 25e10 - 5e10;
  const double sn = json_number(json_value(j, "twin_recovered"), "bonds.internode-internode.normal_stiffness");
  CHECK(json_value(j, "twin_identified").find("bonds.internode-internode.normal_stiffness") != std::string::npos);
  CHECK(std::abs(sn - truth) <= 0.10 * range);
  const double mu = json_number(json_value(j, "twin_recovered"), "contacts.internode-steel.static_friction");
  CHECK(mu >= 0.2);
  CHECK(mu <= 0.6);
  // F_B: the twin runs' mean against the chosen point's, within its tolerance 0.1 N
  const std::string tv = json_value(j, "twin_values"), fv = json_value(j, "twin_final_values");
  auto mean = [](const std::string& arr) {
    double s = 0;
    int n = 0;
    std::stringstream ss(arr.substr(1, arr.size() - 2));
    std::string item;
    while (std::getline(ss, item, ',')) {
      s += std::stod(item);
      ++n;
    }
    return n ? s / n : NAN;
  };
  CHECK(std::abs(mean(fv) - mean(tv)) <= 0.1);
  CHECK(json_value(json_value(j, "stages"), "met") == "true");
  for (const char* f : {"measured.csv", "curve-twin.csv", "curves-twin.png", "report.md"}) {
    INFO(f);
    CHECK(fs::is_regular_file(out / f));
  }
  const std::string report = slurp(out / "report.md");
  for (const char* s : {"## Twin experiment", "| parameter | deck path | true | recovered |", "runs per minute"}) {
    INFO(s);
    CHECK(report.find(s) != std::string::npos);
  }
  CHECK(wall < 60);
  fs::remove_all(dir);
}

TEST_CASE("culm calibrate and doe: bad decks exit 2 naming the key", "[calib_cli]") {
  const fs::path dir = fresh_dir("bad");
  const std::string good = base_line("internode.toml") + "target = 10.0\n[design]\nruns = 8\n" + kInternodeFactors;
  struct Case {
    std::string name, text, expect;
  };
  const std::vector<Case> cases = {
      {"unknown key", "bogus = 1\n" + good, "'bogus'"},
      {"unknown key in a table", good + "[ascent]\nfine_cpa = 3\n", "'ascent.fine_cpa'"},
      {"missing target", base_line("internode.toml") + kInternodeFactors, "'target'"},
      {"factor path not in the base deck",
       good + "[[factors]]\npath = \"materials.internode.poison\"\nlow = 0.1\nhigh = 0.2\n", "'factors[3].path'"},
      {"low >= high", good + "[[factors]]\npath = \"materials.internode.density\"\nlow = 600\nhigh = 500\n",
       "'factors[3].high'"},
      {"level the base deck rejects",
       good + "[[factors]]\npath = \"contacts.internode-steel.restitution\"\nlow = 0.5\nhigh = 1.5\n",
       "'factors[3].high'"},
      {"no dummy column left", good + kMoreFactors, "dummy columns"},
      {"a path twice", good + "[[factors]]\npath = \"materials.internode.poisson\"\nlow = 0.1\nhigh = 0.2\n",
       "already a factor"},
      {"equality to a missing key",
       good + "[[equalities]]\nfrom = \"contacts.internode-steel.restitution\"\nto = \"contacts.nowhere.restitution\"\n",
       "equalities[0].from"},
      {"missing base deck", "base = \"no-such-deck.toml\"\ntarget = 10.0\n" + std::string(kInternodeFactors),
       "no-such-deck.toml"},
      {"target beside [[objective]]", good + "[[objective]]\nresponse = \"F_B\"\ntarget = 10.0\ntolerance = 1.0\n",
       "'target'"},
      {"objective of an unknown response",
       base_line("internode.toml") + "[design]\nruns = 8\n[[objective]]\nresponse = \"F_C\"\ntarget = 1.0\n"
                                     "tolerance = 1.0\n" + kInternodeFactors,
       "'objective[0].response'"},
      {"objective without a tolerance",
       base_line("internode.toml") + "[design]\nruns = 8\n[[objective]]\nresponse = \"F_B\"\ntarget = 1.0\n" +
           kInternodeFactors,
       "'objective[0].tolerance'"},
      {"refine with fewer runs than replicates", good + "[refine]\nenabled = true\nmax_runs = 1\nreplicates = 2\n",
       "'refine.max_runs'"},
      {"twin truth not in the base deck",
       good + "[twin]\ntruth = { \"materials.internode.poison\" = 0.2 }\nseeds = [5]\n", "materials.internode.poison"},
      {"twin without seeds", good + "[twin]\ntruth = { \"materials.internode.poisson\" = 0.2 }\n", "'twin.seeds'"},
  };
  for (const auto& c : cases) {
    SECTION(c.name) {
      write(dir / "bad.toml", c.text);
      const Result r = run_culm("calibrate " + quote((dir / "bad.toml").string()) + " --out " +
                                quote((dir / "out").string()) + " --quiet",
                            dir);
      INFO(r.err);
      CHECK(r.rc == 2);
      CHECK(r.err.find(c.expect) != std::string::npos);
      CHECK_FALSE(fs::exists(dir / "out" / "journal.jsonl"));  // nothing ran
    }
  }
  SECTION("doe: unknown key in [design]") {
    write(dir / "bad.toml", base_line("internode.toml") + "[design]\nkind = \"full-factorial\"\nrun = 4\n" +
                                kInternodeFactors);
    const Result r = run_culm("doe " + quote((dir / "bad.toml").string()) + " --out " + quote((dir / "out").string()), dir);
    INFO(r.err);
    CHECK(r.rc == 2);
    CHECK(r.err.find("'design.run'") != std::string::npos);
  }
  fs::remove_all(dir);
}

TEST_CASE("culm calibrate and doe: the example decks are valid", "[calib_cli]") {
  const fs::path dir = fresh_dir("examples");
  for (const char* ex : {"calibrate-internode.toml", "calibrate-node.toml", "doe-internode.toml", "twin-internode.toml"}) {
    INFO(ex);
    const bool doe = std::string(ex).rfind("doe", 0) == 0;
    const Result r = run_culm(std::string(doe ? "doe " : "calibrate ") + quote((kSource / "examples" / ex).string()) +
                              " --set dry_run=true --json --out " + quote((dir / "out").string()),
                          dir);
    INFO(r.err);
    REQUIRE(r.rc == 0);
    CHECK(json_value(r.json(), "dry_run") == "true");
    // the calibrate decks replicate each of the 16 rows over 3 seeds
    if (!doe) CHECK(json_number(r.json(), "screening_runs") == 48);
    else CHECK(json_number(r.json(), "runs") == 16);
  }
  fs::remove_all(dir);
}
