// The deck fuzzer: mutations of every example deck (a value of another type, extremes, NaN
// and infinities, huge and tiny numbers, numbers no double or 64-bit integer holds, a key or
// a table removed, an element of an array of tables repeated, a line repeated or removed,
// a table repeated, a contact table under the linear law), each run through `culm check`
// and the command the deck is for, with short settings written into the deck before the
// mutation so that runs that pass are short. What must hold for every one:
//   - no exit status but 0 (done), 2 (bad input) and 3 (numerical failure);
//   - exit 2 writes nothing into --out, and a deck `culm check` refused is refused by the run;
//   - a deck `culm check` accepted is not refused by the run (exit 0 or 3);
//   - exit 0 reports a finite, non-empty result (steps > 0, finite energy or F_B, a curve),
//     and `culm check` finite derived quantities;
//   - exit 3 leaves no result file.
// CULM_FUZZ_COUNT (default 300) and CULM_FUZZ_SEED (default 40) set the count and the seed:
// the cases are the same for a seed on every machine (std::mt19937_64, integer draws only).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <iomanip>
#include <iterator>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "core/check.hpp"
#include "core/deck.hpp"
#include "test_helpers.hpp"

namespace T = culm::test;
namespace fs = std::filesystem;
using culm::Toml;

namespace {

long env_long(const char* name, long def) {
  const char* v = std::getenv(name);
  return v && *v ? std::strtol(v, nullptr, 10) : def;
}

/// What a deck is for: the command that runs it, and whether the fuzzer runs it or checks it only.
enum class Kind { bend, scene, doe, calibrate };

struct Example {
  std::string name, text;
  Kind kind;
};

/// The examples with short settings written in: bending tests of a few thousand steps,
/// scenes of a few milliseconds (the sweeps' base decks are the short bending decks).
std::vector<Example> examples() {
  std::vector<Example> out;
  for (const auto& e : fs::directory_iterator(fs::path(CULM_SOURCE_DIR) / "examples")) {
    if (e.path().extension() != ".toml") continue;
    // the larger bale tiers place 1e5 to 1e6 elements at every check (seconds each): bale-s
    // stands for them (the same keys; tests/CMakeLists.txt checks each of them once)
    const std::string stem = e.path().stem().string();
    if (stem.rfind("bale-", 0) == 0 && stem != "bale-s") continue;
    culm::Deck d = culm::Deck::load(e.path().string());
    // a calibrate deck as culm check tells it (calib/cli_commands.cpp)
    const bool cal = d.find("stages") || d.find("target") || d.find("objective") || d.find("twin") || d.find("refine");
    Kind k = cal ? Kind::calibrate : d.find("base") ? Kind::doe
             : d.find("sample") || d.find("bending")                                ? Kind::bend
                                                                                      : Kind::scene;
    if (k == Kind::bend) {
      d.set("bending.speed", "0.5");
      d.set("bending.settle_time", "0.0005");
      d.set("bending.stroke", "0.0005");
    } else if (k == Kind::scene) {
      d.set("simulation.duration", "0.002");
      d.set("output.interval", "0.0005");
    }
    out.push_back({e.path().stem().string(), d.text(), k});
  }
  std::sort(out.begin(), out.end(), [](const Example& a, const Example& b) { return a.name < b.name; });
  return out;
}

/// A place in the tree: a key of a table or an element of an array.
struct Slot {
  Toml* parent;
  std::string key;  ///< table key ("" for an array element)
  std::size_t index = 0;
  Toml& value() const { return key.empty() ? parent->as_array()[index] : parent->as_table().at(key); }
};

void slots(Toml& v, std::vector<Slot>& out) {
  if (v.is_table()) {
    for (auto& kv : v.as_table()) {
      out.push_back({&v, kv.first});
      slots(kv.second, out);
    }
  } else if (v.is_array()) {
    for (std::size_t k = 0; k < v.as_array().size(); ++k) {
      out.push_back({&v, "", k});
      slots(v.as_array()[k], out);
    }
  }
}

Toml parse_value(const std::string& text) {
  std::istringstream is("v = " + text + "\n");
  return toml::parse<toml::discard_comments, std::map, std::vector>(is, "fuzz").as_table().at("v");
}

std::string text_of(const Toml& root) {
  std::ostringstream os;
  os << std::setprecision(17) << root;
  return os.str();
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream is(text);
  for (std::string l; std::getline(is, l);) out.push_back(l);
  return out;
}

std::string joined(const std::vector<std::string>& lines) {
  std::string s;
  for (const auto& l : lines) s += l + "\n";
  return s;
}

/// Numbers: extremes, infinities, NaN, huge and tiny (as TOML text).
const std::vector<std::string> kNumbers = {
    "0", "-1", "1", "0.5", "-0.0", "1e308", "-1e308", "1e-300", "2.2250738585072014e-308", "inf", "-inf", "nan",
    "9223372036854775807", "-9223372036854775808", "2147483648", "1e20", "1e-20", "1e6", "1e-6"};
/// Values of other types.
const std::vector<std::string> kOthers = {"\"text\"", "\"\"", "true", "[]", "{}", "[1, 2, 3]", "[\"a\"]", "[[1], 2]"};
/// Numbers as text that no double or 64-bit integer holds.
const std::vector<std::string> kUnholdable = {"1e400", "-1e400", "1e-400", "5e-324", "99999999999999999999",
                                              "0x1_0000_0000_0000_0000"};

/// One mutation of a deck's text; `what` gets what it did.
std::string mutate_once(const std::string& text, const std::string& name, std::mt19937_64& rng, std::string& what) {
  auto pick = [&](std::size_t n) { return static_cast<std::size_t>(rng() % n); };
  const int kind = static_cast<int>(pick(20));
  if (kind < 14) {
    culm::Deck d;
    try {
      d = culm::Deck::parse_string(text, name);
    } catch (const culm::DeckError&) {
      return text;   // an earlier mutation broke the syntax: nothing more to mutate in the tree
    }
    Toml* contacts = d.root.is_table() && d.root.contains("contacts") ? &d.root.as_table().at("contacts") : nullptr;
    if (kind == 13 && contacts && contacts->is_table() && !contacts->as_table().empty()) {
      // a contact table under the linear law, its stiffness an extreme or a plausible one
      auto it = contacts->as_table().begin();
      std::advance(it, static_cast<long>(pick(contacts->as_table().size())));
      static const std::vector<std::string> stiffness = {"1e3", "1e5", "1e7", "1e300", "0", "-1", "nan", "inf"};
      const std::string k = stiffness[pick(stiffness.size())];
      what += "contacts." + it->first + " linear, normal_stiffness = " + k + "; ";
      if (it->second.is_table()) {
        it->second.as_table()["law"] = Toml("linear");
        it->second.as_table()["normal_stiffness"] = parse_value(k);
      }
      return text_of(d.root);
    }
    std::vector<Slot> all, numbers;
    slots(d.root, all);
    for (const Slot& s : all)
      if (s.value().is_floating() || s.value().is_integer()) numbers.push_back(s);
    if (all.empty()) return text;
    const bool numeric = kind < 10 && !numbers.empty();
    const Slot s = numeric ? numbers[pick(numbers.size())] : all[pick(all.size())];
    const std::string where = s.key.empty() ? "[" + std::to_string(s.index) + "]" : s.key;
    Toml& v = s.value();
    if (numeric && kind < 5) {
      const std::string t = kNumbers[pick(kNumbers.size())];
      what += where + " = " + t + "; ";
      v = parse_value(t);
    } else if (numeric) {
      static const double scale[] = {1e6, 1e-6, 1e3, 1e-3, -1, 1e100, 1e-100, 1e20, 1e-20, 0.5, 2, 10};
      const double x = (v.is_floating() ? v.as_floating() : static_cast<double>(v.as_integer())) * scale[pick(12)];
      std::ostringstream os;
      os << std::setprecision(17) << x;
      what += where + " scaled to " + os.str() + "; ";
      v = Toml(x);
    } else if (kind == 10) {
      const std::string t = kOthers[pick(kOthers.size())];
      what += where + " = " + t + "; ";
      v = parse_value(t);
    } else if (kind == 11 && s.key.empty()) {
      what += "element " + where + " repeated; ";
      Toml copy = v;
      s.parent->as_array().insert(s.parent->as_array().begin() + static_cast<long>(s.index), copy);
    } else if (kind == 12 && v.is_table()) {
      what += "unknown key zz added to " + where + "; ";
      v.as_table()["zz"] = Toml(1.0);
    } else {
      what += where + " removed; ";
      if (s.key.empty()) s.parent->as_array().erase(s.parent->as_array().begin() + static_cast<long>(s.index));
      else s.parent->as_table().erase(s.key);
    }
    return text_of(d.root);
  }
  // mutations of the text
  std::vector<std::string> lines = lines_of(text);
  if (lines.empty()) return text;
  const std::size_t at = pick(lines.size());
  if (kind == 14) {
    what += "line " + std::to_string(at + 1) + " repeated: " + lines[at] + "; ";
    lines.insert(lines.begin() + static_cast<long>(at), lines[at]);
  } else if (kind == 15) {
    what += "line " + std::to_string(at + 1) + " removed: " + lines[at] + "; ";
    lines.erase(lines.begin() + static_cast<long>(at));
  } else if (kind == 16) {
    // a whole [table] (or [[table]] element) repeated at the end
    std::size_t h = at;
    while (h > 0 && (lines[h].empty() || lines[h][0] != '[')) --h;
    std::size_t e = h + 1;
    while (e < lines.size() && (lines[e].empty() || lines[e][0] != '[')) ++e;
    what += "table at line " + std::to_string(h + 1) + " repeated: " + lines[h] + "; ";
    for (std::size_t k = h; k < e; ++k) lines.push_back(lines[k]);
  } else {
    // the value of a `key = number` line as text that no double or integer holds
    std::size_t k = at;
    for (std::size_t n = 0; n < lines.size(); ++n, k = (k + 1) % lines.size()) {
      const auto eq = lines[k].find(" = ");
      if (eq != std::string::npos && lines[k].size() > eq + 3 &&
          (std::isdigit(static_cast<unsigned char>(lines[k][eq + 3])) || lines[k][eq + 3] == '-'))
        break;
    }
    const auto eq = lines[k].find(" = ");
    if (eq != std::string::npos) lines[k] = lines[k].substr(0, eq) + " = " + kUnholdable[pick(kUnholdable.size())];
    what += "line " + std::to_string(k + 1) + " set to " + lines[k] + "; ";
  }
  return joined(lines);
}

/// One to three mutations.
std::string mutate(const Example& ex, std::mt19937_64& rng, std::string& what) {
  std::string text = ex.text;
  const int n = 1 + static_cast<int>(rng() % 3);
  for (int k = 0; k < n; ++k) text = mutate_once(text, ex.name, rng, what);
  return text;
}

bool has_part_files(const fs::path& dir) {
  for (const auto& f : T::files_under(dir))
    if (f.extension() == ".part") return true;
  return false;
}

}  // namespace

TEST_CASE("deck fuzzer: mutations of every example exit 0, 2 or 3 only, exit 2 writes nothing and check agrees with "
          "the run, exit 0 has a finite, non-empty result",
          "[fuzz][cli]") {
  const long count = env_long("CULM_FUZZ_COUNT", 300);
  const long seed = env_long("CULM_FUZZ_SEED", 40);
  const std::vector<Example> ex = examples();
  REQUIRE(ex.size() >= 7);
  T::ScratchDir dir("fuzz");
  // the sweeps' base decks, short, beside the mutated deck
  for (const Example& e : ex)
    if (e.kind == Kind::bend) T::write_file(dir.path / (e.name + ".toml"), e.text);
  int refused = 0, ran = 0, numerical = 0, sized_only = 0;
  for (long n = 0; n < count; ++n) {
    std::mt19937_64 rng(static_cast<std::uint64_t>(seed) * 1000003u + static_cast<std::uint64_t>(n));
    const Example& e = ex[static_cast<std::size_t>(n) % ex.size()];
    std::string what;
    const std::string text = mutate(e, rng, what);
    const fs::path deck = dir.path / "case.toml", out = dir.path / ("out" + std::to_string(n));
    T::write_file(deck, text);
    INFO("case " << n << " (seed " << seed << "): " << e.name << ": " << what << "\n--- deck:\n" << text);
    const T::CommandResult check = T::run_culm("check " + T::quote(deck.string()) + " --json");
    INFO("check: exit " << check.exit_code << ": " << T::last_line(check.output));
    REQUIRE((check.exit_code == 0 || check.exit_code == 2));
    const bool sweep = e.kind == Kind::doe || e.kind == Kind::calibrate;
    // a sweep deck is checked only (a doe's runs are the bending runs above), save every
    // eighth doe, which runs on the short base decks
    if (sweep && (e.kind == Kind::calibrate || n % 8 != 0 || check.exit_code != 0)) continue;
    const std::string json = T::last_line(check.output);
    if (!sweep && check.exit_code == 0) {
      CHECK(json.find("null") == std::string::npos);   // every derived quantity finite
      // runs that pass are short: at most 2e6 element-steps and 2e5 element-frames
      const double elements = T::json_number(json, "elements"), steps = T::json_number(json, "steps"),
                   frames = T::json_number(json, "frames");
      if (!(elements * steps <= 2e6 && elements * frames <= 2e5)) { ++sized_only; continue; }
    }
    const std::string command = e.kind == Kind::bend ? "bend" : e.kind == Kind::scene ? "run" : "doe";
    const T::CommandResult run = T::run_culm(command + " " + T::quote(deck.string()) + " --quiet --json --out " +
                                             T::quote(out.string()) + (sweep ? " --workers 2" : ""));
    INFO(command << ": exit " << run.exit_code << ":\n" << run.output);
    REQUIRE((run.exit_code == 0 || run.exit_code == 2 || run.exit_code == 3));
    // check judges a deck as what it looks like (a bending deck or a scene); a mutation may
    // have made one look like the other
    bool same_kind = true;
    try {
      same_kind = sweep || culm::is_bend_deck(culm::Deck::parse_string(text, "case")) == (e.kind == Kind::bend);
    } catch (const culm::DeckError&) {
    }
    if (check.exit_code == 2 || run.exit_code == 2) {
      if (same_kind) CHECK(check.exit_code == 2);
      CHECK(run.exit_code == 2);
      CHECK(run.output.find("culm: bad input: ") != std::string::npos);
      CHECK(T::files_under(out).empty());
      ++refused;
    } else if (run.exit_code == 3) {
      CHECK(!fs::exists(out / "result.h5"));
      CHECK(!has_part_files(out));
      ++numerical;
    } else {
      const std::string r = T::last_line(run.output);
      CHECK(!has_part_files(out));
      if (command == "doe") {
        CHECK(T::json_number(r, "runs") > 0);
        CHECK(fs::exists(out / "results.csv"));
      } else {
        CHECK(T::json_number(r, "steps") > 0);
        CHECK(std::isfinite(T::json_number(r, command == "bend" ? "F_max_N" : "kinetic_energy_J")));
        // no non-finite number; the forces at given travels are null where the stroke
        // did not reach them, and the RMSE where the deck gives no measured curve
        // (docs/output.md), and only there
        std::string no_unreached = r;
        const auto fa = no_unreached.find("\"force_at_N\":[");
        if (fa != std::string::npos) no_unreached.erase(fa, no_unreached.find(']', fa) - fa + 1);
        const auto rm = no_unreached.find("\"rmse_N\":null");
        if (rm != std::string::npos && text.find("measured_force") == std::string::npos)
          no_unreached.erase(rm, 13);
        CHECK(no_unreached.find("null") == std::string::npos);
        const std::string curve = T::read_file(out / "curve.csv");
        if (command == "bend" && fs::exists(out / "curve.csv"))   // a header and a sample at least
          CHECK(std::count(curve.begin(), curve.end(), '\n') >= 2);
      }
      ++ran;
    }
    std::error_code ec;
    fs::remove_all(out, ec);
  }
  WARN("deck fuzzer: " << count << " cases (seed " << seed << "): " << ran << " ran, " << numerical << " numerical, "
                       << refused << " refused, " << sized_only << " sized only (longer than the fuzzer runs)");
}
