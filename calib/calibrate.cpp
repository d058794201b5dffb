#include "calib/calibrate.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>

#include "calib/ascent.hpp"
#include "calib/calibrate_deck.hpp"
#include "calib/measured.hpp"
#include "calib/objective.hpp"
#include "calib/refine.hpp"
#include "calib/report.hpp"
#include "calib/sweep.hpp"
#include "core/run.hpp"
#include "core/version.hpp"

namespace culm::calib {

namespace fs = std::filesystem;

namespace {

constexpr double nan_v = std::numeric_limits<double>::quiet_NaN();

std::string fmt(double v, int prec = 6) {
  std::ostringstream os;
  os.precision(prec);
  os << v;
  return os.str();
}

// What the stages of a calibration share while they run: the deck, the sweep, the record
// of every run (results.csv, rewritten after each batch) and the output folder.
struct Calibrating {
  const Calibration& c;
  const fs::path& out_dir;
  Sweep& sweep;
  std::vector<RunRecord> records;

  void write_results() const {
    write_text_atomic(out_dir / "results.csv",
                      results_csv(*c.protocol, records, c.column_symbols, true, sweep.placed()));
  }
};

// Everything about one stage that was run.
struct StageRun {
  StageReport report;
  Deck final_deck;
  std::vector<std::string> significant;  ///< symbols
  std::vector<std::string> significant_paths;
  std::map<std::string, double> chosen;  ///< ascent factor path -> value
};

// The report's head of a stage: where its deck comes from, its sample and its design.
void describe_stage(const Calibration& c, std::size_t k, const Deck& start, const Design& d,
                    const std::vector<std::string>& names, StageReport& rep) {
  const StageSpec& st = c.stages[k];
  rep.name = st.name;
  rep.target = st.target;
  rep.response = st.objective.empty() ? c.response.name : "J";
  rep.unit = st.objective.empty() ? c.response.unit : "-";
  if (!st.objective.empty()) rep.target = 1;  // J = 1: every response one tolerance off
  rep.protocol = c.protocol->name();
  rep.command = c.protocol->command();
  rep.base = !st.base.empty() ? st.base_name
             : k == 0         ? c.top_base_name
                              : "the result of stage " + c.stages[k - 1].name;
  rep.sample = c.protocol->describe(resolved(*c.protocol, start));
  rep.design = d;
  rep.column_names = names;
  rep.design_kind = d.kind + " N = " + std::to_string(d.runs()) + ", " + std::to_string(st.factors.size()) +
                    " factors + " + std::to_string(d.columns() - static_cast<int>(st.factors.size())) + " dummies";
  for (const auto& f : st.factors) rep.factor_paths.push_back(f.path);
}

// The number of a run a stage screens and ascends on: the objective J ([[objective]]) or
// the response.
std::string stage_value(const Calibration& c, const StageSpec& st) {
  return st.objective.empty() ? c.response.value : objective_value_name();
}

// 1. Screening: the design's runs on the stage's start deck, the mean response per design
// row. Every row needs a valid run: the effect analysis uses them all.
void screen(Calibrating& cal, const StageSpec& st, const Deck& start, const Design& d, StageReport& rep) {
  ScreeningRuns s = screening_runs(start, st.factors, st.equalities, d, st.design.replicates, cal.c.seeds,
                                   {st.name, "screening", st.name + "-screen", cal.c.column_paths});
  run_screening(cal.sweep, s, st.name + " screening");
  if (!st.objective.empty())
    for (auto& r : s.records) add_objective(st.objective, r.result);
  cal.records.insert(cal.records.end(), s.records.begin(), s.records.end());
  cal.write_results();
  const ScreeningTable t = tabulate(s.records, d.runs(), stage_value(cal.c, st));
  rep.screening = t.mean;
  rep.screening_replicates = t.values;
  rep.screening_pieces = t.pieces;
  if (!t.failed_rows.empty()) {
    std::string failed;
    for (int row : t.failed_rows) failed += (failed.empty() ? "" : ", ") + std::to_string(row);
    throw NumericalError("stage " + st.name + ": screening run(s) " + failed + " gave no valid " + cal.c.response.name +
                         ", and the effect analysis needs every run (first failure: " + t.first_failure +
                         "); narrow the factor ranges or use a smaller time step. Runs so far are in " +
                         (cal.out_dir / "results.csv").string());
  }
}

// 2. Effect analysis of the screening, with the significant factors.
void analyse(const StageSpec& st, const std::vector<std::string>& names, StageRun& sr) {
  StageReport& rep = sr.report;
  std::vector<std::string> symbols;
  for (const auto& f : st.factors) symbols.push_back(f.symbol);
  try {
    rep.effects = analyse_effects(rep.design, rep.screening_replicates, symbols, st.analysis);
    name_dummies(rep.effects, names);
  } catch (const std::domain_error& e) {
    throw std::runtime_error("stage " + st.name + ": " + e.what() +
                             ": there is no error estimate; use replicates with other seeds ([analysis] error = "
                             "\"replicates\" tests against their pure error) or force the ascent factors with "
                             "[ascent] factors");
  }
  rep.analysed = true;
  for (std::size_t j : significant_factors(rep.effects)) {
    sr.significant.push_back(st.factors[j].symbol);
    sr.significant_paths.push_back(st.factors[j].path);
  }
}

// The factors of the ascent and the deck it starts from.
struct AscentPlan {
  std::vector<std::size_t> factors;  ///< indices into the stage's factors
  Deck fixed;                        ///< every other factor at its midpoint or override
  std::vector<FinalParameter> how;   ///< how the fixed ones were chosen

  Deck point(const StageSpec& st, const std::vector<double>& values) const {
    Deck pd = fixed;
    for (std::size_t a = 0; a < factors.size(); ++a) set_number(pd, st.factors[factors[a]].path, values[a]);
    apply_equalities(pd, st.equalities);
    return pd;
  }
};

// 3a. The significant (or forced) factors go into the ascent; the others stay at their
// midpoints or overrides.
AscentPlan plan_ascent(const StageSpec& st, const Deck& start, StageReport& rep) {
  AscentPlan plan;
  // the factors the deciding error finds significant, as the report lists them (not the
  // dummies' test where the pure error decides)
  const std::vector<std::size_t> significant = significant_factors(rep.effects);
  for (std::size_t j = 0; j < st.factors.size(); ++j) {
    const SweepFactor& f = st.factors[j];
    const bool chosen = st.forced.empty()
                            ? std::find(significant.begin(), significant.end(), j) != significant.end()
                            : std::find(st.forced.begin(), st.forced.end(), f.symbol) != st.forced.end() ||
                                  std::find(st.forced.begin(), st.forced.end(), f.path) != st.forced.end();
    if (!chosen) continue;
    bool overridden = false;
    for (const auto& o : st.overrides) overridden = overridden || o.path == f.path;
    if (overridden) {
      rep.ascent_notes.push_back(f.symbol + " is significant but fixed by [overrides]; it is not in the ascent");
      continue;
    }
    if (rep.effects.factors[j].effect == 0) {
      rep.ascent_notes.push_back(f.symbol + " has a zero effect (no direction); it is not in the ascent");
      continue;
    }
    plan.factors.push_back(j);
  }
  if (!st.forced.empty()) rep.ascent_notes.push_back("ascent factors set by [ascent] factors, not by the t-test");
  plan.fixed = start;
  for (std::size_t j = 0; j < st.factors.size(); ++j) {
    if (std::find(plan.factors.begin(), plan.factors.end(), j) != plan.factors.end()) continue;
    const SweepFactor& f = st.factors[j];
    double v = 0.5 * (f.low + f.high);
    std::string h = "midpoint";
    for (const auto& o : st.overrides)
      if (o.path == f.path) {
        v = override_value(st, o);
        h = o.level.empty() ? "override" : "override (" + o.level + " level)";
      }
    set_number(plan.fixed, f.path, v);
    plan.how.push_back({f.symbol, f.path, v, h});
  }
  for (const auto& o : st.overrides)
    if (!factor_by_path(st, o.path)) {
      set_number(plan.fixed, o.path, o.value);
      plan.how.push_back({o.path, o.path, o.value, "override"});
    }
  apply_equalities(plan.fixed, st.equalities);
  for (std::size_t j : plan.factors) {
    rep.ascent_symbols.push_back(st.factors[j].symbol);
    rep.ascent_paths.push_back(st.factors[j].path);
  }
  return plan;
}

// Runs a batch of ascent points as sweep runs; their responses in order (NaN: failed).
std::vector<double> run_points(Calibrating& cal, const StageSpec& st, const AscentPlan& plan,
                               const std::vector<AscentPoint>& pts) {
  std::vector<SweepRun> runs;
  const std::size_t first = cal.records.size();
  for (const auto& p : pts) {
    const long seed = cal.c.seeds.at(static_cast<std::size_t>(p.replicate));
    const std::string key = st.name + "-" + p.phase + zero_padded(p.row, 2) + "-s" + std::to_string(seed);
    runs.push_back(make_run(key, plan.point(st, p.values), seed));
    cal.records.push_back(record_of(st.name, p.phase, p.row, p.replicate, runs.back(), cal.c.column_paths));
  }
  const auto res = cal.sweep.run(runs, st.name + " " + pts.front().phase);
  std::vector<double> y;
  for (std::size_t n = 0; n < res.size(); ++n) {
    JobResult& r = cal.records[first + n].result;
    r = res[n];
    if (st.objective.empty()) {
      y.push_back(response_of(r, cal.c.response.value));
    } else {
      // the ascent runs on -J towards -1 (docs/model.md 8.3)
      add_objective(st.objective, r);
      y.push_back(-response_of(r, objective_value_name()));
    }
  }
  cal.write_results();
  return y;
}

// The closest coarse row when the ascent had no fine phase (no verification run).
void choose_coarse(double target, const std::vector<AscentFactor>& afs, StageReport& rep,
                   std::vector<double>& chosen) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& r : rep.ascent.rows)
    if (std::isfinite(r.mean) && std::abs(r.mean - target) < best) {
      best = std::abs(r.mean - target);
      rep.chosen_row = r.row;
      chosen = r.values;
      rep.final_runs = r.runs;
      rep.final_mean = r.mean;
    }
  if (rep.chosen_row > 0) {
    rep.signed_deviation = (rep.final_mean - target) / std::abs(target);
    rep.deviation = std::abs(rep.signed_deviation);
    rep.ascent_notes.push_back("no fine phase: the closest coarse row (no. " + std::to_string(rep.chosen_row) +
                               ") is taken, without verification runs");
  } else {
    rep.final_mean = nan_v;
    rep.deviation = rep.signed_deviation = nan_v;
    rep.ascent_notes.push_back("no valid ascent run: the factors stay at their midpoints");
    for (const auto& f : afs) chosen.push_back(0.5 * (f.low + f.high));
  }
}

// 3b. The steepest ascent towards the target (or, with no factor to move, runs of the
// fixed deck); the values chosen for the ascent factors.
std::vector<double> ascend(Calibrating& cal, const StageSpec& st, const AscentPlan& plan, StageRun& sr) {
  StageReport& rep = sr.report;
  auto evaluate = [&](const std::vector<AscentPoint>& pts) { return run_points(cal, st, plan, pts); };
  std::vector<double> chosen;
  if (plan.factors.empty()) {
    // nothing to ascend: verify the midpoint deck
    rep.outcome = "no_ascent_factor";
    rep.ascent_notes.push_back(sr.significant.empty() ? "no significant factor: no steepest ascent"
                                                      : "every significant factor is fixed: no steepest ascent");
    std::vector<AscentPoint> pts;
    for (int r = 0; r <= st.ascent.fine_replicates; ++r) pts.push_back({{}, "verify", 0, r, 0});
    rep.final_runs = evaluate(pts);
    if (!st.objective.empty())
      for (double& v : rep.final_runs) v = -v;
    double s = 0;
    int n = 0;
    for (double v : rep.final_runs)
      if (std::isfinite(v)) {
        s += v;
        ++n;
      }
    rep.final_mean = n ? s / n : nan_v;
    rep.signed_deviation = st.objective.empty() ? (rep.final_mean - st.target) / st.target : rep.final_mean - 1;
    rep.deviation = std::abs(rep.signed_deviation);
    return chosen;
  }
  // with [[objective]] the ascent runs on -J (a factor that raises J moves down) towards
  // J = 1 and chooses the fine point with the lowest J (docs/model.md 8.3)
  const bool obj = !st.objective.empty();
  const double aim = obj ? -1.0 : st.target;
  std::vector<AscentFactor> afs;
  for (std::size_t j : plan.factors)
    afs.push_back({st.factors[j].symbol, st.factors[j].low, st.factors[j].high,
                   obj ? -rep.effects.factors[j].effect : rep.effects.factors[j].effect});
  const std::size_t ascent_first = cal.records.size();
  AscentOptions ao = st.ascent;
  ao.choose_best = obj;
  if (st.fine_batch_auto) ao.fine_batch = std::max(1, cal.sweep.workers() / std::max(1, ao.fine_replicates));
  rep.ascent = steepest_ascent(afs, aim, evaluate, ao);
  rep.ascent_run = true;
  const AscentResult& ar = rep.ascent;
  rep.outcome = to_string(ar.outcome);
  for (const auto& n : ar.notes) rep.ascent_notes.push_back(n);
  if (ar.chosen_row > 0) {
    rep.chosen_row = ar.chosen_row;
    chosen = ar.chosen_values;
    rep.final_runs = ar.final_runs;
    rep.final_mean = ar.final_mean;
    rep.deviation = ar.deviation;
    rep.signed_deviation = ar.signed_deviation;
  } else {
    choose_coarse(aim, afs, rep, chosen);
  }
  if (obj) {
    // back from -J to J for the report
    for (auto& r : rep.ascent.rows) {
      for (double& v : r.runs) v = -v;
      r.mean = -r.mean;
    }
    for (double& v : rep.final_runs) v = -v;
    rep.final_mean = -rep.final_mean;
    rep.signed_deviation = rep.final_mean - 1;
    rep.deviation = std::abs(rep.signed_deviation);
  }
  // table rows; the chosen row shows every run (its fine runs and the verification)
  for (const auto& r : ar.rows) {
    AscentTableRow t;
    t.row = r.row;
    t.phase = r.phase;
    t.values = r.values;
    t.runs = r.runs;
    t.mean = r.mean;
    if (r.row == rep.chosen_row) {
      t.chosen = true;
      t.runs = rep.final_runs;
      t.mean = rep.final_mean;
    }
    rep.ascent_rows.push_back(t);
  }
  // runs evaluated ahead of the stopping point
  std::set<std::pair<int, int>> used;
  for (const auto& r : ar.rows)
    for (std::size_t q = 0; q < r.runs.size(); ++q) used.insert({r.row, static_cast<int>(q)});
  for (std::size_t n = ascent_first; n < cal.records.size(); ++n)
    if (cal.records[n].phase == "fine" && !used.count({cal.records[n].run, cal.records[n].replicate}))
      cal.records[n].note = "ran ahead of the stopping point, not used";
  return chosen;
}

// The records of the chosen point's runs (its fine runs and verification, its coarse run, the
// midpoint deck's verification runs, or its refinement runs).
std::vector<const RunRecord*> chosen_records(const Calibrating& cal, const StageSpec& st, const StageReport& rep) {
  std::vector<std::string> phases;
  int row = rep.chosen_row;
  if (rep.refine_taken) {
    phases = {"refine"};
    row = rep.refine.points[static_cast<std::size_t>(rep.refine.best)].index;
  } else if (rep.outcome == "no_ascent_factor") {
    phases = {"verify"};
    row = 0;
  } else if (rep.outcome == "converged" || rep.outcome == "capped") {
    phases = {"fine", "verify"};
  } else {
    phases = {"coarse"};
  }
  std::vector<const RunRecord*> out;
  for (const auto& r : cal.records)
    if (r.stage == st.name && r.run == row && r.note.empty() &&
        std::find(phases.begin(), phases.end(), r.phase) != phases.end())
      out.push_back(&r);
  return out;
}

// The target of the refinement: the stage's objective, or its one target with [refine]
// tolerance (default 1 % of the target).
Objective refine_objective(const Calibration& c, const StageSpec& st) {
  if (!st.objective.empty()) return st.objective;
  Objective o;
  const double tol = st.refine.tolerance > 0 ? st.refine.tolerance : 0.01 * std::abs(st.target);
  o.terms.push_back({c.response, st.target, tol, 1.0, ""});
  return o;
}

// The mean of the finite values.
double finite_mean(const std::vector<double>& v) {
  double s = 0;
  int n = 0;
  for (double x : v)
    if (std::isfinite(x)) {
      s += x;
      ++n;
    }
  return n ? s / n : nan_v;
}

// The objective of a point from its runs: the mean of the runs' J, and whether the mean of
// each response is within its tolerance.
RefineValue point_value(const Objective& o, const std::vector<JobResult>& runs) {
  std::vector<double> j;
  for (const auto& r : runs) j.push_back(o.value(r));
  return {finite_mean(j), o.met(mean_responses(o, runs))};
}

// 3c. The refinement (docs/model.md 8.4): a bounded Nelder-Mead on the ascent factors from
// the chosen point when it misses the targets; its best point replaces the chosen one when it
// meets them or has a lower objective.
void refine(Calibrating& cal, const StageSpec& st, const AscentPlan& plan, StageRun& sr, std::vector<double>& chosen) {
  StageReport& rep = sr.report;
  if (st.objective.empty() && !st.refine.enabled) return;  // the paper's single target: nothing to add
  const Objective o = refine_objective(cal.c, st);
  rep.terms = o.terms;
  std::vector<JobResult> start_runs;
  for (const RunRecord* r : chosen_records(cal, st, rep)) start_runs.push_back(r->result);
  rep.final_responses = mean_responses(o, start_runs);
  rep.final_met = o.met(rep.final_responses);
  if (!st.refine.enabled) return;
  if (plan.factors.empty() || chosen.size() != plan.factors.size()) {
    rep.refine_note = "No refinement: there is no ascent factor to move.";
    return;
  }
  const RefineValue start = point_value(o, start_runs);
  if (start.met) {
    rep.refine_note = "No refinement: the ascent's point meets the targets.";
    return;
  }
  // the ascent factors with the largest |t| (max_factors of them) move; the others keep the
  // ascent's values
  std::vector<std::size_t> moving(plan.factors.size());
  for (std::size_t a = 0; a < moving.size(); ++a) moving[a] = a;
  auto abs_t = [&](std::size_t a) {
    const EffectRow& e = rep.effects.factors[plan.factors[a]];
    return std::abs(rep.effects.error == ErrorSource::replicates ? e.t_pure : e.t);
  };
  std::stable_sort(moving.begin(), moving.end(), [&](std::size_t a, std::size_t b) { return abs_t(a) > abs_t(b); });
  if (st.refine.max_factors > 0 && moving.size() > static_cast<std::size_t>(st.refine.max_factors))
    moving.resize(static_cast<std::size_t>(st.refine.max_factors));
  std::sort(moving.begin(), moving.end());
  std::vector<double> lo, hi, from;
  for (std::size_t a : moving) {
    const SweepFactor& f = st.factors[plan.factors[a]];
    lo.push_back(std::min(f.low, chosen[a]));
    hi.push_back(std::max(f.high, chosen[a]));
    from.push_back(chosen[a]);
    rep.refine_symbols.push_back(f.symbol);
  }
  const std::vector<double> ascent_values = chosen;
  auto full = [&](const std::vector<double>& x) {
    std::vector<double> v = ascent_values;
    for (std::size_t m = 0; m < moving.size(); ++m) v[moving[m]] = x[m];
    return v;
  };
  const int reps = st.refine.replicates;
  int counter = 0;
  std::vector<std::vector<double>> responses;
  auto evaluate = [&](const std::vector<std::vector<double>>& xs) {
    std::vector<SweepRun> runs;
    const std::size_t first = cal.records.size();
    for (const auto& x : xs) {
      ++counter;
      for (int r = 0; r < reps; ++r) {
        const long seed = cal.c.seeds.at(static_cast<std::size_t>(r));
        const std::string key = st.name + "-refine" + zero_padded(counter, 2) + "-s" + std::to_string(seed);
        runs.push_back(make_run(key, plan.point(st, full(x)), seed));
        cal.records.push_back(record_of(st.name, "refine", counter, r, runs.back(), cal.c.column_paths));
      }
    }
    const auto res = cal.sweep.run(runs, st.name + " refine");
    std::vector<RefineValue> out;
    for (std::size_t p = 0; p < xs.size(); ++p) {
      std::vector<JobResult> mine;
      for (int r = 0; r < reps; ++r) {
        JobResult& jr = cal.records[first + p * reps + r].result;
        jr = res[p * reps + r];
        if (!st.objective.empty()) add_objective(st.objective, jr);
        mine.push_back(jr);
      }
      responses.push_back(mean_responses(o, mine));
      out.push_back(point_value(o, mine));
    }
    cal.write_results();
    return out;
  };
  RefineOptions ro;
  ro.max_evaluations = std::max(1, st.refine.max_runs / reps);
  ro.initial_step = st.refine.step;
  rep.refine = refine_nelder_mead(from, lo, hi, evaluate, ro, &start);
  rep.refined = true;
  rep.refine_responses = responses;
  const RefineResult& rr = rep.refine;
  std::string how = "Stopped: " + rr.stop + " after " + std::to_string(rr.evaluations()) + " points (" +
                    std::to_string(rr.evaluations() * reps) + " runs, cap " + std::to_string(st.refine.max_runs) +
                    "); the ascent's point had J = " + fmt(start.value, 4) + ". ";
  if (rr.best < 0) {
    rep.refine_note = how + "No point was evaluated; the ascent's point stays.";
    return;
  }
  const RefinePoint& best = rr.points[static_cast<std::size_t>(rr.best)];
  if (!(best.result.met || best.result.value < start.value)) {
    rep.refine_note = how + "No point improved on it; the ascent's point stays.";
    return;
  }
  rep.refine_note = how + "Point " + std::to_string(best.index) + " (J = " + fmt(best.result.value, 4) + ", " +
                    (best.result.met ? "targets met" : "targets not met") + ") is taken.";
  chosen = full(best.values);
  rep.refine_taken = true;
  std::vector<JobResult> runs;
  for (const RunRecord* r : chosen_records(cal, st, rep)) runs.push_back(r->result);
  rep.final_runs.clear();
  for (const auto& r : runs)
    rep.final_runs.push_back(response_of(r, st.objective.empty() ? cal.c.response.value : objective_value_name()));
  rep.final_mean = finite_mean(rep.final_runs);
  rep.signed_deviation =
      st.objective.empty() ? (rep.final_mean - st.target) / st.target : rep.final_mean - 1;
  rep.deviation = std::abs(rep.signed_deviation);
  rep.final_responses = mean_responses(o, runs);
  rep.final_met = o.met(rep.final_responses);
}

// The mean curve of the chosen point's runs (DIR/runs/KEY/curve.csv) as curve-STAGE.csv, and
// its RMSE against the measured mean curve.
void write_curve(const Calibrating& cal, const StageSpec& st, StageReport& rep) {
  rep.curve_rmse = nan_v;
  std::vector<fs::path> files;
  for (const RunRecord* r : chosen_records(cal, st, rep)) {
    const fs::path f = cal.out_dir / "runs" / r->key / "curve.csv";
    if (r->result.status == "ok" && fs::exists(f)) files.push_back(f);
  }
  if (files.empty()) return;
  const MeasuredCurves& m = cal.c.measured;
  const double grid = cal.c.has_measured && m.deflection_mm.size() > 1 ? m.deflection_mm[1] - m.deflection_mm[0] : 0.05;
  MeasuredCurves sim;
  try {
    sim = mean_curves(files, grid);
  } catch (const DeckError&) {
    return;  // curves without a common range: no mean curve
  }
  rep.curve_file = "curve-" + st.name + ".csv";
  write_text_atomic(cal.out_dir / rep.curve_file, measured_csv(sim));
  if (!cal.c.has_measured) return;
  rep.curve_rmse = curve_rmse(sim, m);
}

// 4. The stage's result: its deck (final-<stage>.toml, and final.toml for the last stage),
// how each parameter was chosen, the stage's run counts.
void finish_stage(Calibrating& cal, const StageSpec& st, bool last, const AscentPlan& plan,
                  const std::vector<double>& chosen, StageRun& sr) {
  StageReport& rep = sr.report;
  const Protocol& p = *cal.c.protocol;
  rep.chosen_values = chosen;
  sr.final_deck = plan.point(st, chosen);
  resolved(p, sr.final_deck);
  std::vector<FinalParameter> how = plan.how;
  for (std::size_t a = 0; a < plan.factors.size(); ++a) {
    const SweepFactor& f = st.factors[plan.factors[a]];
    sr.chosen[f.path] = chosen[a];
    const bool refined = rep.refine_taken && std::find(rep.refine_symbols.begin(), rep.refine_symbols.end(),
                                                       f.symbol) != rep.refine_symbols.end();
    how.push_back({f.symbol, f.path, chosen[a], refined ? "refinement (Nelder-Mead)" : "steepest ascent"});
  }
  std::sort(how.begin(), how.end(), [&](const FinalParameter& a, const FinalParameter& b) {
    auto pos = [&](const std::string& path) {
      for (std::size_t j = 0; j < st.factors.size(); ++j)
        if (st.factors[j].path == path) return j;
      return st.factors.size();
    };
    return pos(a.path) < pos(b.path);
  });
  for (const auto& e : st.equalities)
    how.push_back({e.to, e.to, deck_number(sr.final_deck, e.to), "equality (= " + e.from + ")"});
  rep.final_parameters = how;
  rep.final_deck_file = "final-" + st.name + ".toml";
  const std::string target = "target " + cal.c.response.name + " = " + fmt(st.target) + " " + cal.c.response.unit;
  const std::string header = "# culm calibrate: the result of stage " + st.name + " (" + target +
                             ").\n# Run it with: culm " + p.command() + " " + rep.final_deck_file +
                             "\n# Keys left out take their defaults (culm check lists them).\n\n";
  write_text_atomic(cal.out_dir / rep.final_deck_file, header + toml_text(sr.final_deck.root));
  if (last) {
    const std::string h2 = "# culm calibrate: the final result (stage " + st.name + ", " + target +
                           ").\n# Run it with: culm " + p.command() +
                           " final.toml\n# Keys left out take their defaults (culm check lists them).\n\n";
    write_text_atomic(cal.out_dir / "final.toml", h2 + toml_text(sr.final_deck.root));
  }
  std::vector<RunRecord> mine;
  for (const auto& r : cal.records)
    if (r.stage == st.name) mine.push_back(r);
  const RunCounts counts = count_runs(p, mine);
  rep.runs = counts.runs;
  rep.failed = counts.failed;
  rep.broken = counts.broken;
}

// What the next stage carries over when it loads its own base deck.
void carry(const StageSpec& st, const Deck& final_deck, Assignments& carried) {
  for (const auto& f : st.factors) carried.emplace_back(f.path, Toml(deck_number(final_deck, f.path)));
  for (const auto& o : st.overrides) carried.emplace_back(o.path, Toml(deck_number(final_deck, o.path)));
  for (const auto& e : st.equalities) carried.emplace_back(e.to, Toml(deck_number(final_deck, e.to)));
}

void print_stage(const StageRun& s, const Protocol& p) {
  const StageReport& r = s.report;
  std::string sig;
  for (const auto& x : s.significant) sig += (sig.empty() ? "" : ", ") + x;
  std::printf("stage %s: %d runs (%d failed, %d %s); significant: %s; ascent: %s", r.name.c_str(), r.runs, r.failed,
              r.broken, p.broken_text().c_str(), sig.empty() ? "none" : sig.c_str(), r.outcome.c_str());
  if (r.chosen_row > 0) std::printf(", chosen no. %d", r.chosen_row);
  if (r.objective) {
    std::printf("; J = %.3g, targets %s", r.final_mean, r.final_met ? "met" : "not met");
    for (std::size_t i = 0; i < r.terms.size() && i < r.final_responses.size(); ++i)
      std::printf("%s %s %.4g %s (target %.4g)", i ? "," : ":", r.terms[i].response.name.c_str(), r.final_responses[i],
                  r.terms[i].response.unit.c_str(), r.terms[i].target);
    std::printf("\n");
    return;
  }
  std::printf("; mean %s %.2f %s (%+.2f %% from %.2f %s)", r.response.c_str(), r.final_mean, r.unit.c_str(),
              100 * r.signed_deviation, r.target, r.unit.c_str());
  if (r.refined) std::printf("; refinement: %s, targets %s", r.refine.stop.c_str(), r.final_met ? "met" : "not met");
  std::printf("\n");
}

// Runs one stage: screening, effect analysis, ascent, result.
StageRun run_stage(Calibrating& cal, std::size_t k, const Deck* previous, const Assignments& carried) {
  const StageSpec& st = cal.c.stages[k];
  const double t0 = wall_time();
  const int executed0 = cal.sweep.executed();
  StageRun sr;
  sr.report.objective = !st.objective.empty();
  const Deck start = stage_start(cal.c, k, previous, carried);
  std::vector<std::string> names;
  const Design d = build_design(st.design, st.factors, names);
  describe_stage(cal.c, k, start, d, names, sr.report);
  write_text_atomic(cal.out_dir / ("design-" + st.name + ".csv"), design_csv(d, names));
  screen(cal, st, start, d, sr.report);
  analyse(st, names, sr);
  const AscentPlan plan = plan_ascent(st, start, sr.report);
  std::vector<double> chosen = ascend(cal, st, plan, sr);
  refine(cal, st, plan, sr, chosen);
  cal.write_results();
  finish_stage(cal, st, k + 1 == cal.c.stages.size(), plan, chosen, sr);
  write_curve(cal, st, sr.report);
  sr.report.wall_s = wall_time() - t0;
  sr.report.executed = cal.sweep.executed() - executed0;
  return sr;
}

// results.csv's stage of the twin runs (a stage name has no parentheses, so no stage has it)
constexpr const char* kTwinStage = "(twin)";

// The twin experiment (docs/calibration.md): the first stage's start deck at the true values,
// one run per twin seed; their curves become the measured curves (measured.csv and every
// run's rmse), their mean responses the targets the deck leaves out.
std::vector<RunRecord> run_twin(Calibration& c, Sweep& sweep, const fs::path& out_dir) {
  const TwinSpec& tw = c.twin;
  StageSpec& st = c.stages.front();
  Deck d = stage_start(c, 0, nullptr, {});
  for (const auto& [path, v] : tw.truth) d.set_value(path, v);
  apply_equalities(d, st.equalities);
  std::vector<SweepRun> runs;
  std::vector<RunRecord> records;
  for (std::size_t r = 0; r < tw.seeds.size(); ++r) {
    runs.push_back(make_run("twin-s" + std::to_string(tw.seeds[r]), d, tw.seeds[r]));
    records.push_back(record_of(kTwinStage, "twin", 0, static_cast<int>(r), runs.back(), c.column_paths));
  }
  const auto res = sweep.run(runs, "twin");
  std::vector<fs::path> files;
  std::vector<JobResult> ok;
  for (std::size_t r = 0; r < res.size(); ++r) {
    records[r].result = res[r];
    if (res[r].status != "ok")
      throw NumericalError("twin run " + runs[r].key + " at the true values gave no result (" + res[r].status + ": " +
                           res[r].message + "); check [twin] truth");
    files.push_back(out_dir / "runs" / runs[r].key / "curve.csv");
    ok.push_back(res[r]);
  }
  c.measured = mean_curves(files, tw.grid_mm);
  c.has_measured = true;
  const auto a = c.protocol->reference_curve(c.measured.deflection_mm, c.measured.mean_N);
  c.top_set.insert(c.top_set.end(), a.begin(), a.end());
  if (std::isnan(st.target) && st.objective.empty()) {
    Objective one;
    one.terms.push_back({c.response, 0, 1, 1, ""});
    st.target = mean_responses(one, ok).front();
  }
  const std::vector<double> means = mean_responses(st.objective, ok);
  for (std::size_t i = 0; i < st.objective.terms.size(); ++i)
    if (std::isnan(st.objective.terms[i].target)) st.objective.terms[i].target = means[i];
  return records;
}

// The twin section of the report: the twin runs against the chosen point, and the true
// values against the recovered ones.
TwinReport twin_report(const Calibrating& cal, const std::vector<StageRun>& done) {
  const Calibration& c = cal.c;
  TwinReport tr;
  tr.seeds = c.twin.seeds;
  tr.response = c.response.name;
  tr.unit = c.response.unit;
  std::vector<fs::path> twin_files;
  for (const auto& r : cal.records)
    if (r.stage == kTwinStage && r.phase == "twin") {
      tr.twin_values.push_back(response_of(r.result, c.response.value));
      twin_files.push_back(cal.out_dir / "runs" / r.key / "curve.csv");
    }
  const StageRun& s = done.front();
  const StageSpec& st = c.stages.front();
  for (const RunRecord* r : chosen_records(cal, st, s.report)) tr.final_values.push_back(response_of(r->result, c.response.value));
  double s2 = 0;
  for (double sd : c.measured.sd_N) s2 += std::isfinite(sd) ? sd * sd : 0;
  tr.scatter_rms = c.measured.sd_N.empty() ? nan_v : std::sqrt(s2 / static_cast<double>(c.measured.sd_N.size()));
  tr.curve_rmse = s.report.curve_rmse;
  for (const auto& [path, v] : c.twin.truth) {
    TwinReport::Parameter p;
    p.path = p.symbol = path;
    p.truth = v.is_floating() ? v.as_floating() : static_cast<double>(v.as_integer());
    p.recovered = deck_number(s.final_deck, path);
    p.how = "not a factor of the calibration";
    if (const SweepFactor* f = factor_by_path(st, path)) {
      p.symbol = f->symbol;
      p.low = f->low;
      p.high = f->high;
    }
    for (const auto& fp : s.report.final_parameters)
      if (fp.path == path) {
        p.identified = fp.how == "steepest ascent" || fp.how.rfind("refinement", 0) == 0;
        p.how = p.identified ? fp.how
                : fp.how == "midpoint" ? "not significant in the screening: left at its midpoint"
                                       : fp.how;
      }
    tr.parameters.push_back(p);
  }
  return tr;
}

// The plots of a calibration: the files drawn, or why there are none.
std::vector<std::string> draw_plots(const PlotSpec& plots, const fs::path& out_dir,
                                    const std::vector<StageReport>& reports, std::string& note) {
  std::vector<std::string> files;
  if (!plots.enabled) {
    note = "plots disabled ([plots] enabled = false)";
    return files;
  }
  const fs::path script = plots.script.empty() ? find_plot_script() : plots.script;
  note = script.empty() ? "the plot script tools/plot_calibration.py was not found (set CULM_PLOT_SCRIPT or "
                          "[plots] script)"
                        : run_plots(plots.python, script, out_dir);
  if (!note.empty()) {
    std::fprintf(stderr, "culm calibrate: no plots: %s\n", note.c_str());
    return files;
  }
  for (const auto& r : reports)
    for (const auto& f : {"pareto-" + r.name + ".png", "ascent-" + r.name + ".png", "curves-" + r.name + ".png"})
      if (fs::exists(out_dir / f)) files.push_back(f);
  return files;
}

// 5. The report: results.csv, effects.csv, ascent.csv, plots and report.md.
struct Written {
  std::vector<std::string> plot_files;
  std::string plot_note;
  RunCounts all;
};
Written write_report(const Calibrating& cal, const std::vector<StageRun>& done, double t0) {
  std::vector<StageReport> reports;
  for (const auto& s : done) reports.push_back(s.report);
  cal.write_results();
  write_text_atomic(cal.out_dir / "effects.csv", effects_csv(reports));
  write_text_atomic(cal.out_dir / "ascent.csv", ascent_csv(reports));
  Written w;
  w.plot_files = draw_plots(cal.c.plots, cal.out_dir, reports, w.plot_note);
  w.all = count_runs(*cal.c.protocol, cal.records);
  std::map<std::string, std::string> summary;
  summary["culm"] = version_string();
  summary["runs"] = std::to_string(w.all.runs) + " (" + std::to_string(cal.sweep.executed()) + " ran, " +
                    std::to_string(cal.sweep.reused()) + " from the journal), " + std::to_string(w.all.failed) +
                    " failed (" + std::to_string(w.all.numerical) + " numerical), " + std::to_string(w.all.broken) +
                    " " + cal.c.protocol->broken_text();
  summary["workers"] = std::to_string(cal.sweep.workers());
  const double wall = wall_time() - t0;
  summary["wall"] = fmt(wall, 4) + " s";
  summary["rate"] = fmt(wall > 0 ? 60.0 * cal.sweep.executed() / wall : nan_v, 3) + " (runs that ran, per minute of wall time)";
  const TwinReport twin = cal.c.twin.enabled ? twin_report(cal, done) : TwinReport{};
  write_text_atomic(cal.out_dir / "report.md",
                    report_markdown(reports, fs::path(cal.c.deck_file).filename().string(), summary, w.plot_files,
                                    w.plot_note, cal.c.twin.enabled ? &twin : nullptr));
  return w;
}

// The --json summary: the last stage at the top level, every stage under "stages".
Json summary_json(const Calibrating& cal, const std::vector<StageRun>& done, const Written& w, double wall) {
  const fs::path& out_dir = cal.out_dir;
  auto stage_json = [&](const StageRun& s) {
    const StageReport& r = s.report;
    Json j, chosen, final_values;
    for (const auto& [p, v] : s.chosen) chosen.num(p, v);
    for (const auto& f : r.final_parameters) final_values.num(f.path, f.value);
    j.num("target_N", r.target).strs("significant", s.significant).strs("significant_paths", s.significant_paths)
        .str("outcome", r.outcome).num("chosen_row", r.chosen_row).obj("chosen", chosen)
        .num("mean_F_B_N", r.final_mean).num("final_runs", static_cast<int>(r.final_runs.size()))
        .num("deviation", r.deviation).num("deviation_percent", 100 * r.deviation)
        .num("signed_deviation", r.signed_deviation).obj("final", final_values).num("runs", r.runs)
        .num("failed_runs", r.failed).num("broken_runs", r.broken).str("final_deck", (out_dir / r.final_deck_file).string())
        .boolean("met", r.final_met).nums("final_responses", r.final_responses).num("wall_s", r.wall_s)
        .num("curve_rmse_N", r.curve_rmse);
    if (r.refined) j.str("refine_stop", r.refine.stop).num("refine_points", r.refine.evaluations()).boolean("refine_taken", r.refine_taken);
    return j;
  };
  const StageRun& last = done.back();
  Json stages_json;
  for (const auto& s : done) stages_json.obj(s.report.name, stage_json(s));
  Json chosen, final_values;
  for (const auto& [p, v] : last.chosen) chosen.num(p, v);
  for (const auto& f : last.report.final_parameters) final_values.num(f.path, f.value);
  Json j;
  j.str("command", "calibrate").str("stage", last.report.name).num("target_N", last.report.target)
      .strs("significant", last.significant).strs("significant_paths", last.significant_paths)
      .str("outcome", last.report.outcome).obj("chosen", chosen).obj("final", final_values)
      .num("mean_F_B_N", last.report.final_mean).num("deviation", last.report.deviation)
      .num("deviation_percent", 100 * last.report.deviation).num("runs", w.all.runs)
      .num("executed", cal.sweep.executed()).num("reused", cal.sweep.reused()).num("failed_runs", w.all.failed)
      .num("numerical_runs", w.all.numerical).num("broken_runs", w.all.broken).num("workers", cal.sweep.workers())
      .boolean("plots", !w.plot_files.empty()).str("plot_note", w.plot_note).obj("stages", stages_json)
      .str("report", (out_dir / "report.md").string()).str("final_deck", (out_dir / "final.toml").string())
      .num("wall_s", wall);
  if (cal.sweep.ranks() > 0) j.num("ranks", cal.sweep.ranks());
  if (cal.c.twin.enabled) {
    const TwinReport tr = twin_report(cal, done);
    Json truth, recovered;
    std::vector<std::string> identified;
    for (const auto& p : tr.parameters) {
      truth.num(p.path, p.truth);
      recovered.num(p.path, p.recovered);
      if (p.identified) identified.push_back(p.path);
    }
    j.obj("twin_truth", truth).obj("twin_recovered", recovered).strs("twin_identified", identified)
        .nums("twin_values", tr.twin_values).nums("twin_final_values", tr.final_values)
        .num("twin_scatter_rms_N", tr.scatter_rms).num("twin_curve_rmse_N", tr.curve_rmse);
  }
  return j;
}

}  // namespace

Json run_calibrate(Deck& deck, const fs::path& out_dir, const SweepOptions& options, bool quiet, int& exit_code) {
  const double t0 = wall_time();
  Calibration c = read_calibration(deck, options.seed);
  const CalibrationPlan plan = check_calibration(c, c.dry_run && !quiet);
  if (c.dry_run) {
    exit_code = 0;
    Json j;
    j.str("command", "calibrate").boolean("dry_run", true).strs("stages", plan.stage_names)
        .num("screening_runs", plan.screening_runs).num("max_runs", plan.max_runs).num("wall_s", wall_time() - t0);
    return j;
  }
  fs::create_directories(out_dir);
  SweepOptions so = options;
  so.progress = !quiet && stderr_is_terminal();
  Sweep sweep(*c.protocol, out_dir, so);
  std::vector<RunRecord> twin_records;
  if (c.twin.enabled) twin_records = run_twin(c, sweep, out_dir);
  if (c.has_measured) write_text_atomic(out_dir / "measured.csv", measured_csv(c.measured));
  Calibrating cal{c, out_dir, sweep, twin_records};
  std::vector<StageRun> done;
  done.reserve(c.stages.size());  // a later stage starts from the previous result
  Assignments carried;
  for (std::size_t k = 0; k < c.stages.size(); ++k) {
    done.push_back(run_stage(cal, k, k ? &done.back().final_deck : nullptr, carried));
    carry(c.stages[k], done.back().final_deck, carried);
    if (!quiet) print_stage(done.back(), *c.protocol);
  }
  const Written w = write_report(cal, done, t0);
  const double wall = wall_time() - t0;
  if (!quiet)
    std::printf("wrote %s (report.md, results.csv, effects.csv, ascent.csv, final.toml%s) in %.1f s\n",
                out_dir.string().c_str(), w.plot_files.empty() ? "" : ", plots", wall);
  exit_code = 0;
  return summary_json(cal, done, w, wall);
}

}  // namespace culm::calib
