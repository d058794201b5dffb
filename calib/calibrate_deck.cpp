#include "calib/calibrate_deck.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <set>

namespace culm::calib {

namespace fs = std::filesystem;

const SweepFactor* factor_by_path(const StageSpec& st, const std::string& path) {
  for (const auto& f : st.factors)
    if (f.path == path) return &f;
  return nullptr;
}

double override_value(const StageSpec& st, const Override& o) {
  if (o.level.empty()) return o.value;
  const SweepFactor* f = factor_by_path(st, o.path);
  return o.level == "low" ? f->low : o.level == "high" ? f->high : 0.5 * (f->low + f->high);
}

namespace {

const std::vector<std::string> kStageKeys = {"name", "target", "design", "factors", "equalities",
                                             "analysis", "ascent", "overrides", "objective", "refine"};

bool valid_name(const std::string& s) {
  if (s.empty()) return false;
  for (char c : s)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_')) return false;
  return true;
}

fs::path relative_to(const fs::path& dir, const std::string& f) {
  return fs::path(f).is_absolute() ? fs::path(f) : dir / f;
}

// Reads the stage keys of a table (the top level of a one-stage deck, or one [[stages]]).
StageSpec read_stage(Section& s, const Toml& raw, const fs::path& dir, const std::string& default_name,
                     bool read_base_and_set, const Protocol& p, bool twin) {
  StageSpec st;
  st.ref = s.where("target");
  st.name = s.text("name", default_name);
  if (!valid_name(st.name)) s.fail("name", "expected letters, digits, '-' and '_' only (it names files), got \"" + st.name + "\"");
  st.objective = read_objective(s, p, twin);
  if (!st.objective.empty()) {
    if (s.has("target"))
      s.fail("target", "not with [[objective]]: the objective's tables give the targets (remove one of them)");
    s.accept("target", "number", "none with [[objective]]");
    st.target = std::numeric_limits<double>::quiet_NaN();
  } else if (twin && !s.has("target")) {
    s.accept("target", "number", "the twin runs' mean");
    st.target = std::numeric_limits<double>::quiet_NaN();
  } else {
    st.target = s.number("target", Range::positive());
  }
  {
    Section r = s.sub("refine");
    st.refine.enabled = r.flag("enabled", false);
    st.refine.max_runs = static_cast<int>(r.integer("max_runs", 24, 1, 100000));
    st.refine.replicates = static_cast<int>(r.integer("replicates", 2, 1, 100));
    st.refine.step = r.number("step", 0.1, Range::open_closed(0, 1));
    st.refine.max_factors = static_cast<int>(r.integer("max_factors", 4, 0, 1000));
    if (!st.objective.empty() && r.has("tolerance"))
      r.fail("tolerance", "not with [[objective]]: each objective table has its tolerance");
    st.refine.tolerance = r.number("tolerance", 0.0, Range::nonnegative());
    if (st.refine.max_runs < st.refine.replicates)
      r.fail("max_runs", "expected at least replicates = " + std::to_string(st.refine.replicates) + " runs");
    r.done();
  }
  if (read_base_and_set) {
    if (s.has("base")) {
      st.base_name = s.text("base");
      st.base = relative_to(dir, st.base_name);
    }
    st.set = read_assignments(s, raw, "set");
  }
  st.design = read_design(s, raw, dir);
  st.factors = read_factors(s);
  if (st.factors.empty()) s.fail("factors", "missing; expected at least one [[factors]] table (symbol, path, low, high)");
  st.equalities = read_equalities(s, raw);
  st.analysis = read_analysis(s, st.design.replicates);
  {
    Section a = s.sub("ascent");
    const Toml& araw = *raw_at(raw, "ascent");
    st.ascent.fine_cap = static_cast<int>(a.integer("fine_cap", 10, 1, 1000));
    st.ascent.fine_replicates = static_cast<int>(a.integer("fine_replicates", 2, 1, 100));
    const long fb = a.integer("fine_batch", 0, 0, 1000);
    st.fine_batch_auto = fb == 0;
    st.ascent.fine_batch = fb == 0 ? 1 : static_cast<int>(fb);
    st.ascent.extra_coarse = static_cast<int>(a.integer("extra_coarse", 0, 0, 1000));
    a.accept("factors", "strings");
    if (const Toml* f = raw_at(araw, "factors")) {
      st.forced_ref = key_ref(a, "factors");
      bool ok = f->is_array();
      if (ok)
        for (const auto& e : f->as_array()) {
          ok = ok && e.is_string();
          if (ok) st.forced.push_back(e.as_string().str);
        }
      if (!ok || st.forced.empty()) a.fail("factors", "expected a non-empty array of factor symbols or paths");
    }
    a.done();
  }
  {
    const auto ov = read_assignments(s, raw, "overrides");
    const std::string ref = key_ref(s, "overrides");
    for (const auto& [path, v] : ov) {
      Override o;
      o.path = path;
      o.ref = ref + " (" + path + ")";
      if (v.is_floating()) o.value = v.as_floating();
      else if (v.is_integer()) o.value = static_cast<double>(v.as_integer());
      else if (v.is_string() && (v.as_string().str == "low" || v.as_string().str == "high" || v.as_string().str == "mid"))
        o.level = v.as_string().str;
      else
        throw DeckError(o.ref + ": expected a number or \"low\", \"high\", \"mid\"");
      st.overrides.push_back(o);
    }
  }
  return st;
}

void check_overrides(const Protocol& p, const StageSpec& st, const Deck& start) {
  for (const auto& o : st.overrides) {
    const SweepFactor* f = factor_by_path(st, o.path);
    if (!o.level.empty() && !f)
      throw DeckError(o.ref + ": \"" + o.level + "\" names a level, but '" + o.path + "' is not a factor of stage " + st.name);
    if (std::isnan(deck_number(resolved(p, start), o.path)))
      throw DeckError(o.ref + ": '" + o.path + "' is not a number of the stage's deck");
    Deck d = start;
    set_number(d, o.path, override_value(st, o));
    try {
      apply_equalities(d, st.equalities);
      p.resolve(d);
    } catch (const DeckError& e) {
      throw DeckError(o.ref + ": the value is not accepted by the deck: " + e.what());
    }
    for (const auto& e : st.equalities)
      if (e.to == o.path) throw DeckError(o.ref + ": '" + o.path + "' is set by an equality");
  }
  for (const auto& name : st.forced) {
    bool found = false;
    for (const auto& f : st.factors) found = found || f.symbol == name || f.path == name;
    if (!found) throw DeckError(st.forced_ref + ": '" + name + "' is not a factor of stage " + st.name);
  }
}

// A number as printf's %g writes it.
std::string short_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

}  // namespace

Deck stage_start(const Calibration& c, std::size_t index, const Deck* previous, const Assignments& carried) {
  const StageSpec& st = c.stages[index];
  const Protocol& proto = *c.protocol;
  const std::string& deck_file = c.deck_file;
  Deck d;
  if (index == 0 || !st.base.empty()) {
    const fs::path file = st.base.empty() ? c.top_base : st.base;
    const std::string name = st.base.empty() ? c.top_base_name : st.base_name;
    Assignments all = c.top_set;
    if (index > 0) all.insert(all.end(), carried.begin(), carried.end());
    all.insert(all.end(), st.set.begin(), st.set.end());
    d = load_base_deck(proto, file, all, deck_file + ": stage " + st.name + ": base deck " + name);
  } else {
    d = *previous;
    try {
      for (const auto& [p, v] : st.set) d.set_value(p, v);
      resolved(proto, d);
    } catch (const DeckError& e) {
      throw DeckError(deck_file + ": stage " + st.name + " ([set] on the previous stage's result): " + e.what());
    }
  }
  check_equalities(resolved(proto, d), st.equalities, "of stage " + st.name);
  try {
    apply_equalities(d, st.equalities);
    resolved(proto, d);
  } catch (const DeckError& e) {
    throw DeckError(deck_file + ": stage " + st.name + " (equalities): " + e.what());
  }
  return d;
}

Calibration read_calibration(Deck& deck, long seed) {
  Calibration c;
  c.deck_file = deck.file;
  std::vector<std::string> own = {"protocol", "base", "set", "seeds", "response", "measured", "plots", "stages",
                                  "dry_run", "twin"};
  own.insert(own.end(), kStageKeys.begin(), kStageKeys.end());
  forward_overrides(deck, own);
  const fs::path dir = fs::path(deck.file).parent_path();
  Section root(deck, deck.root, "");
  c.protocol = &read_protocol(root);
  if (root.has("base") || !root.has("stages")) {
    c.top_base_name = root.text("base");
    c.top_base = relative_to(dir, c.top_base_name);
  }
  c.top_set = read_assignments(root, deck.root, "set");
  c.response = read_response(root, *c.protocol);
  c.has_measured = read_measured(root, deck.root, dir, *c.protocol, c.measured);
  {
    TwinSpec& tw = c.twin;
    tw.enabled = root.has("twin");
    Section s = root.sub("twin");
    tw.ref = key_ref(root, "twin");
    if (tw.enabled) {
      tw.truth = read_assignments(s, *raw_at(deck.root, "twin"), "truth");
      if (tw.truth.empty()) s.fail("truth", "missing; expected a table of deck paths and their true values");
      for (const auto& [path, v] : tw.truth)
        if (!v.is_floating() && !v.is_integer())
          throw DeckError(key_ref(s, "truth") + " (" + path + "): expected a number, got " + show(v));
      if (c.has_measured) s.fail("truth", "not with [measured]: the twin runs make the measured curves");
      std::vector<double> seeds = s.numbers("seeds", 1, 1000);
      for (double x : seeds) {
        if (x < 0 || x != std::floor(x)) s.fail("seeds", "expected non-negative integers");
        tw.seeds.push_back(static_cast<long>(x));
      }
      tw.grid_mm = s.number("grid_mm", 0.05, Range::positive());
    } else {
      s.accept("truth", "table of deck keys");
      s.accept("seeds", "array", "required");
      s.accept("grid_mm", "number", "0.05");
    }
    s.done();
  }
  if (c.has_measured) {
    const auto a = c.protocol->reference_curve(c.measured.deflection_mm, c.measured.mean_N);
    c.top_set.insert(c.top_set.end(), a.begin(), a.end());
  }
  PlotSpec& plots = c.plots;
  {
    Section p = root.sub("plots");
    plots.enabled = p.flag("enabled", true);
    const char* env_python = std::getenv("CULM_PYTHON");
    plots.python = p.text("python", env_python && *env_python ? env_python : "/usr/bin/python3");
    if (p.has("script")) plots.script = relative_to(dir, p.text("script"));
    else p.accept("script", "string", "found beside the binary");
    p.done();
  }
  std::vector<StageSpec>& stages = c.stages;
  if (root.has("stages")) {
    auto secs = root.tables("stages");
    if (secs.empty()) root.fail("stages", "expected at least one [[stages]] table");
    const Toml& arr = *raw_at(deck.root, "stages");
    for (std::size_t k = 0; k < secs.size(); ++k) {
      stages.push_back(
          read_stage(secs[k], arr.as_array()[k], dir, "stage" + std::to_string(k + 1), true, *c.protocol, false));
      secs[k].done();
    }
    if (c.top_base.empty() && stages.front().base.empty())
      secs.front().fail("base", "missing: the first stage needs a base " + c.protocol->name() +
                                    " deck (here or at the top level)");
  } else {
    stages.push_back(read_stage(root, deck.root, dir, "calibration", false, *c.protocol, c.twin.enabled));
  }
  if (c.twin.enabled && root.has("stages"))
    throw DeckError(c.twin.ref + ": a twin experiment calibrates one stage; it cannot be used with [[stages]]");
  // seeds: enough for every replicate any stage asks for
  std::size_t needed = 1;
  for (const auto& st : stages)
    needed = std::max({needed, static_cast<std::size_t>(st.design.replicates),
                       static_cast<std::size_t>(st.ascent.fine_replicates + 1),
                       static_cast<std::size_t>(st.refine.enabled ? st.refine.replicates : 1)});
  c.seeds = read_seeds(root, deck.root, needed, seed);
  c.dry_run = root.flag("dry_run", false);
  root.done();
  {
    std::set<std::string> names;
    for (const auto& st : stages)
      if (!names.insert(st.name).second) throw DeckError(st.ref + ": stage name '" + st.name + "' is used twice");
  }
  // results columns: every factor path of every stage (one symbol per path)
  std::vector<std::string>& col_paths = c.column_paths;
  std::vector<std::string>& col_symbols = c.column_symbols;
  for (const auto& st : stages)
    for (const auto& f : st.factors) {
      const auto it = std::find(col_paths.begin(), col_paths.end(), f.path);
      if (it != col_paths.end()) {
        if (col_symbols[it - col_paths.begin()] != f.symbol)
          throw DeckError(f.ref_path + ": '" + f.path + "' is named '" + col_symbols[it - col_paths.begin()] +
                          "' in an earlier stage; use one symbol per path");
        continue;
      }
      if (std::find(col_symbols.begin(), col_symbols.end(), f.symbol) != col_symbols.end())
        throw DeckError(f.ref_path + ": symbol '" + f.symbol + "' names another path in an earlier stage");
      col_paths.push_back(f.path);
      col_symbols.push_back(f.symbol);
    }
  return c;
}

CalibrationPlan check_calibration(const Calibration& c, bool print) {
  const Protocol& p = *c.protocol;
  CalibrationPlan plan;
  Deck prev;
  Assignments carried;
  for (std::size_t k = 0; k < c.stages.size(); ++k) {
    const StageSpec& st = c.stages[k];
    Deck start = stage_start(c, k, k ? &prev : nullptr, carried);
    check_factors(p, start, st.factors, st.equalities, "of stage " + st.name);
    check_overrides(p, st, start);
    if (k == 0 && c.twin.enabled) {
      Deck d = start;
      for (const auto& [path, v] : c.twin.truth) {
        if (std::isnan(deck_number(resolved(p, start), path)))
          throw DeckError(c.twin.ref + " truth (" + path + "): '" + path + "' is not a number of the base deck");
        d.set_value(path, v);
      }
      try {
        apply_equalities(d, st.equalities);
        p.resolve(d);
      } catch (const DeckError& e) {
        throw DeckError(c.twin.ref + " truth: the true values are not accepted by the deck: " + e.what());
      }
    }
    std::vector<std::string> names;
    const Design d = build_design(st.design, st.factors, names);
    if (d.kind == "full-factorial-levels" || d.columns() <= static_cast<int>(st.factors.size()))
      throw DeckError(st.design.ref + ": the effect analysis needs dummy columns: the design has " +
                      std::to_string(d.columns()) + " columns for " + std::to_string(st.factors.size()) +
                      " factors; use a larger design");
    plan.stage_names.push_back(st.name);
    const int screening = d.runs() * st.design.replicates;
    const int most = screening + 5 + st.ascent.extra_coarse + st.ascent.fine_cap * st.ascent.fine_replicates + 1 +
                     (st.refine.enabled ? st.refine.max_runs : 0) +
                     (k == 0 && c.twin.enabled ? static_cast<int>(c.twin.seeds.size()) : 0);
    plan.screening_runs += screening;
    plan.max_runs += most;
    if (print) {
      const std::string aim = !st.objective.empty()
                                  ? "an objective of " + std::to_string(st.objective.terms.size()) + " targets"
                              : std::isnan(st.target) ? "the target from the twin runs"
                                                      : "target " + short_number(st.target) + " " + c.response.unit;
      std::printf("stage %s: %s sample, %s design N = %d (%zu factors, %d dummies) x %d replicate%s, %s; "
                  "at most %d runs\n",
                  st.name.c_str(), p.describe(resolved(p, start)).c_str(), d.kind.c_str(), d.runs(), st.factors.size(),
                  d.columns() - static_cast<int>(st.factors.size()), st.design.replicates,
                  st.design.replicates == 1 ? "" : "s", aim.c_str(), most);
    }
    for (const auto& f : st.factors) set_number(start, f.path, 0.5 * (f.low + f.high));
    apply_equalities(start, st.equalities);
    for (const auto& f : st.factors) carried.emplace_back(f.path, Toml(deck_number(start, f.path)));
    prev = start;
  }
  return plan;
}

}  // namespace culm::calib
