#include "calib/report.hpp"

#include "core/json.hpp"

#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "calib/sweep.hpp"

namespace culm::calib {

namespace fs = std::filesystem;

namespace {

// ---- TOML ---------------------------------------------------------------------------

std::string toml_key(const std::string& k) {
  bool bare = !k.empty();
  for (char c : k)
    bare = bare && (std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-');
  if (bare) return k;
  std::string o = "\"";
  for (char c : k) {
    if (c == '"' || c == '\\') o += '\\';
    o += c;
  }
  return o + "\"";
}

std::string toml_string(const std::string& s) {
  // a TOML basic string escapes exactly as a JSON string does
  return Json::quote(s);
}

std::string toml_float(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  std::string s(buf, r.ptr);
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s;
}

bool is_table_array(const Toml& v) {
  if (!v.is_array() || v.as_array().empty()) return false;
  for (const auto& e : v.as_array())
    if (!e.is_table()) return false;
  return true;
}

std::string toml_inline(const Toml& v) {
  switch (v.type()) {
    case toml::value_t::boolean: return v.as_boolean() ? "true" : "false";
    case toml::value_t::integer: return std::to_string(v.as_integer());
    case toml::value_t::floating: return toml_float(v.as_floating());
    case toml::value_t::string: return toml_string(v.as_string().str);
    case toml::value_t::array: {
      std::string o = "[";
      bool first = true;
      for (const auto& e : v.as_array()) {
        o += (first ? "" : ", ") + toml_inline(e);
        first = false;
      }
      return o + "]";
    }
    case toml::value_t::table: {
      std::string o = "{";
      bool first = true;
      for (const auto& [k, e] : v.as_table()) {
        o += (first ? " " : ", ") + toml_key(k) + " = " + toml_inline(e);
        first = false;
      }
      return o + (first ? "}" : " }");
    }
    default: {
      std::ostringstream os;
      os << v;
      return os.str();
    }
  }
}

void emit_table(std::ostringstream& os, const Toml& t, const std::string& path) {
  for (const auto& [k, v] : t.as_table())
    if (!v.is_table() && !is_table_array(v)) os << toml_key(k) << " = " << toml_inline(v) << "\n";
  for (const auto& [k, v] : t.as_table()) {
    const std::string p = path.empty() ? toml_key(k) : path + "." + toml_key(k);
    if (v.is_table()) {
      os << "\n[" << p << "]\n";
      emit_table(os, v, p);
    } else if (is_table_array(v)) {
      for (const auto& e : v.as_array()) {
        os << "\n[[" << p << "]]\n";
        emit_table(os, e, p);
      }
    }
  }
}

// ---- numbers for tables ---------------------------------------------------------------

std::string f2(double v) {
  if (!std::isfinite(v)) return "-";
  char b[64];
  std::snprintf(b, sizeof b, "%.2f", v);
  return b;
}

std::string g(double v, int prec = 5) {
  if (!std::isfinite(v)) return "-";
  char b[64];
  std::snprintf(b, sizeof b, "%.*g", prec, v);
  return b;
}

std::string md(const std::string& s) {  // a table cell: escape pipes
  std::string o;
  for (char c : s) {
    if (c == '|') o += "\\|";
    else o += c;
  }
  return o;
}

std::string runs_text(const std::vector<double>& runs, const char* sep) {
  std::string o;
  for (std::size_t k = 0; k < runs.size(); ++k) o += (k ? sep : "") + (std::isfinite(runs[k]) ? f2(runs[k]) : std::string("failed"));
  return o;
}

std::string shell_quote(const std::string& s) {
  std::string o = "'";
  for (char c : s) {
    if (c == '\'') o += "'\\''";
    else o += c;
  }
  return o + "'";
}

std::string tail_of(const fs::path& p, std::size_t n) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  std::string s = ss.str();
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  if (s.size() > n) s = "..." + s.substr(s.size() - n);
  std::replace(s.begin(), s.end(), '\n', ' ');
  return s;
}

}  // namespace

std::string toml_text(const Toml& root) {
  std::ostringstream os;
  emit_table(os, root, "");
  std::string s = os.str();
  if (!s.empty() && s.front() == '\n') s.erase(0, 1);
  return s;
}

std::string effects_csv(const std::vector<StageReport>& stages) {
  std::ostringstream os;
  os << "stage,kind,symbol,path,column,mean_lo_N,mean_hi_N,effect_N,partial_variance_N2,t,abs_t,significant,"
        "standard_error_N,t_crit,df,alpha,total_variance_N2,grand_mean_N,t_pure,significant_pure,"
        "pure_standard_error_N,t_crit_pure,pure_df,decided_by\n";
  for (const auto& st : stages) {
    if (!st.analysed) continue;
    const EffectAnalysis& e = st.effects;
    auto row = [&](const EffectRow& r, const char* kind, const std::string& path) {
      os << csv_field(st.name) << "," << kind << "," << csv_field(r.name) << "," << csv_field(path) << "," << r.column + 1
         << "," << num_text(r.mean_lo) << "," << num_text(r.mean_hi) << "," << num_text(r.effect) << ","
         << num_text(r.partial_variance) << "," << num_text(r.t) << "," << num_text(std::abs(r.t)) << ","
         << (r.significant ? 1 : 0) << "," << num_text(e.standard_error) << "," << num_text(e.t_crit) << "," << e.df
         << "," << num_text(e.alpha) << "," << num_text(e.total_variance) << "," << num_text(e.grand_mean) << ","
         << num_text(r.t_pure) << "," << (e.pure_df > 0 ? (r.significant_pure ? "1" : "0") : "") << ","
         << num_text(e.pure_standard_error) << "," << num_text(e.t_crit_pure) << "," << e.pure_df << ","
         << (e.error == ErrorSource::replicates ? "replicates" : "dummies") << "\n";
    };
    for (std::size_t j = 0; j < e.factors.size(); ++j)
      row(e.factors[j], "factor", j < st.factor_paths.size() ? st.factor_paths[j] : "");
    for (const auto& r : e.dummies) row(r, "dummy", "");
  }
  return os.str();
}

std::string ascent_csv(const std::vector<StageReport>& stages) {
  std::vector<std::string> cols;
  for (const auto& st : stages)
    for (const auto& s : st.ascent_symbols)
      if (std::find(cols.begin(), cols.end(), s) == cols.end()) cols.push_back(s);
  std::ostringstream os;
  os << "stage,row,phase";
  for (const auto& c : cols) os << "," << csv_field(c);
  os << ",runs_N,n_runs,mean_N,chosen,target_N\n";
  for (const auto& st : stages) {
    for (const auto& r : st.ascent_rows) {
      os << csv_field(st.name) << "," << r.row << "," << r.phase;
      for (const auto& c : cols) {
        const auto it = std::find(st.ascent_symbols.begin(), st.ascent_symbols.end(), c);
        os << "," << (it == st.ascent_symbols.end() ? std::string() : num_text(r.values[it - st.ascent_symbols.begin()]));
      }
      std::string runs;
      for (std::size_t k = 0; k < r.runs.size(); ++k) runs += (k ? ";" : "") + (std::isfinite(r.runs[k]) ? num_text(r.runs[k]) : "NaN");
      os << "," << runs << "," << r.runs.size() << "," << num_text(r.mean) << "," << (r.chosen ? 1 : 0) << ","
         << num_text(st.target) << "\n";
    }
  }
  return os.str();
}

namespace {

double mean_of(const std::vector<double>& v, double& sd, int& n) {
  double s = 0, s2 = 0;
  n = 0;
  for (double x : v)
    if (std::isfinite(x)) {
      s += x;
      ++n;
    }
  const double m = n ? s / n : NAN;
  for (double x : v)
    if (std::isfinite(x)) s2 += (x - m) * (x - m);
  sd = n > 1 ? std::sqrt(s2 / (n - 1)) : NAN;
  return m;
}

// The twin experiment: the response and the curve against the twin runs' scatter, the
// recovered parameters against the true ones.
std::string twin_markdown(const TwinReport& tw) {
  std::ostringstream os;
  os << "## Twin experiment\n\n";
  os << "The measured curves are " << tw.seeds.size() << " runs of the base deck at the true parameters (seeds";
  for (long s : tw.seeds) os << " " << s;
  os << "); the calibration started from the factors' levels.\n\n";
  double sd_t = NAN, sd_f = NAN;
  int n_t = 0, n_f = 0;
  const double m_t = mean_of(tw.twin_values, sd_t, n_t), m_f = mean_of(tw.final_values, sd_f, n_f);
  const double se = std::sqrt((n_t > 1 ? sd_t * sd_t / n_t : 0) + (n_f > 1 ? sd_f * sd_f / n_f : 0));
  os << "| | twin runs (true parameters) | chosen point | within the seed scatter |\n|---|---|---|---|\n";
  os << "| " << md(tw.response) << " (" << tw.unit << ") | " << g(m_t) << " (sd " << g(sd_t, 3) << ", " << n_t
     << " runs) | " << g(m_f) << " (sd " << g(sd_f, 3) << ", " << n_f << " runs) | "
     << (std::abs(m_f - m_t) <= 2 * se ? "yes" : "no") << ": |difference| " << g(std::abs(m_f - m_t), 3)
     << " against 2 standard errors " << g(2 * se, 3) << " |\n";
  os << "| mean curve | RMS of the curves' sd " << g(tw.scatter_rms, 3) << " N | RMSE " << g(tw.curve_rmse, 3)
     << " N against the twin mean | " << (tw.curve_rmse <= tw.scatter_rms ? "yes" : "no") << " |\n\n";
  os << "| parameter | deck path | true | recovered | error (% of the range) | moved by the calibration |\n|---|---|---|---|---|---|\n";
  for (const auto& p : tw.parameters) {
    os << "| " << md(p.symbol) << " | `" << p.path << "` | " << g(p.truth) << " | " << g(p.recovered) << " | ";
    if (p.high > p.low) os << g(100 * (p.recovered - p.truth) / (p.high - p.low), 3);
    else os << "-";
    os << " | " << (p.identified ? "yes (" + md(p.how) + ")" : "no: " + md(p.how)) << " |\n";
  }
  os << "\nA factor the screening does not find significant stays at its midpoint (or its override): "
        "these data cannot identify it, and its error says nothing of the method. A factor that moved and "
        "still misses its true value while the response and the curve agree within the seed scatter is not "
        "identified either: the data admit other values (factors that act alike, as two stiffnesses, trade "
        "one for the other).\n\n";
  return os.str();
}

}  // namespace

std::string report_markdown(const std::vector<StageReport>& stages, const std::string& deck_name,
                            const std::map<std::string, std::string>& summary,
                            const std::vector<std::string>& plot_files, const std::string& plot_note,
                            const TwinReport* twin) {
  std::ostringstream os;
  auto get = [&](const char* k) {
    const auto it = summary.find(k);
    return it == summary.end() ? std::string() : it->second;
  };
  os << "# Calibration report\n\n";
  os << "| | |\n|---|---|\n";
  os << "| deck | `" << deck_name << "` |\n";
  os << "| culm | " << get("culm") << " |\n";
  os << "| runs | " << get("runs") << " |\n";
  os << "| concurrent runs | " << get("workers") << " |\n";
  os << "| wall time | " << get("wall") << " |\n";
  os << "| runs per minute | " << get("rate") << " |\n\n";
  if (stages.size() > 1) {
    os << "Stages, each starting from the result of the one before: ";
    for (std::size_t k = 0; k < stages.size(); ++k) os << (k ? ", " : "") << "`" << stages[k].name << "`";
    os << ".\n\n";
  }
  for (const auto& st : stages) {
    const std::string& u = st.unit;
    if (st.objective) {
      os << "## Stage `" << st.name << "`: objective J of " << st.terms.size() << " targets\n\n";
    } else {
      os << "## Stage `" << st.name << "`: target " << st.response << " = " << f2(st.target) << " " << u << "\n\n";
    }
    if (!st.terms.empty()) {
      os << (st.objective ? "J = sum w_i ((y_i - t_i) / tol_i)^2 / sum w_i, the weighted mean of the squared "
                            "deviations in tolerances (docs/model.md 8.3); a point meets the targets when the mean "
                            "of each response is within its tolerance.\n\n"
                          : "The refinement's target (docs/model.md 8.4): the mean within the tolerance.\n\n");
      os << "| response | target | tolerance | weight | chosen point | within |\n|---|---|---|---|---|---|\n";
      for (std::size_t i = 0; i < st.terms.size(); ++i) {
        const ObjectiveTerm& tm = st.terms[i];
        const double y = i < st.final_responses.size() ? st.final_responses[i] : NAN;
        os << "| " << md(tm.response.name) << " (" << tm.response.unit << ") | " << g(tm.target) << " | "
           << g(tm.tolerance) << " | " << g(tm.weight) << " | " << g(y) << " | "
           << (std::abs(y - tm.target) <= tm.tolerance ? "yes" : "no") << " |\n";
      }
      os << "\nTargets " << (st.final_met ? "met" : "not met") << " at the chosen point.\n\n";
    }
    os << "The stage's wall time: " << g(st.wall_s, 4) << " s, " << st.executed << " runs ran ("
       << (st.wall_s > 0 ? g(60.0 * st.executed / st.wall_s, 3) : std::string("-")) << " per minute).\n\n";
    os << "Base: " << st.base << "; sample: " << st.sample << "; design: " << st.design_kind << "; " << st.runs
       << " runs, " << st.failed << " failed, " << st.broken << " broken into more than one piece.\n\n";

    // screening runs (the paper's Tables A1/A2 are of this form)
    os << "### Screening runs\n\n| run |";
    for (const auto& n : st.column_names) os << " " << md(n) << " |";
    // with replicates: the row's mean, and its replicates' spread (sample deviation, n)
    bool replicated = false;
    for (const auto& r : st.screening_replicates) replicated = replicated || r.size() > 1;
    os << " " << st.response << " (" << u << ") |" << (replicated ? " sd (" + u + ") | n |" : "") << " pieces |\n|---|";
    for (std::size_t c = 0; c < st.column_names.size(); ++c) os << "---|";
    os << (replicated ? "---|---|---|---|\n" : "---|---|\n");
    for (int i = 0; i < st.design.runs(); ++i) {
      const auto row = static_cast<std::size_t>(i);
      os << "| " << i + 1 << " |";
      for (int v : st.design.x[i]) os << " " << (v > 0 ? "+" : "-") << " |";
      os << " " << f2(row < st.screening.size() ? st.screening[row] : NAN) << " |";
      if (replicated) {
        const std::size_t n = row < st.screening_replicates.size() ? st.screening_replicates[row].size() : 0;
        const double sd = st.analysed && row < st.effects.row_sd.size() ? st.effects.row_sd[row] : NAN;
        os << " " << (std::isfinite(sd) ? f2(sd) : "-") << " | " << n << " |";
      }
      os << " " << (row < st.screening_pieces.size() ? st.screening_pieces[row] : 1) << " |\n";
    }
    os << "\n";

    if (st.analysed) {
      const EffectAnalysis& e = st.effects;
      os << "### Effect analysis (in the form of the paper's Tables 6 and 8)\n\n";
      // beside the dummies' test, the pure error's where the rows are replicated
      const bool pure = e.pure_df > 0;
      os << "| factor | mean at -1 (" << u << ") | mean at +1 (" << u << ") | effect (" << u << ") | partial variance ("
         << u << "²) | t | significant |" << (pure ? " t (pure error) | significant (pure error) |" : "") << "\n";
      os << "|---|---|---|---|---|---|---|" << (pure ? "---|---|" : "") << "\n";
      auto pure_cells = [&](const EffectRow& r) {
        return pure ? " " + f2(r.t_pure) + " | " + (r.significant_pure ? "yes" : "no") + " |" : std::string();
      };
      for (const auto& r : e.factors)
        os << "| " << md(r.name) << " | " << f2(r.mean_lo) << " | " << f2(r.mean_hi) << " | " << f2(r.effect) << " | "
           << f2(r.partial_variance) << " | " << f2(r.t) << " | " << (r.significant ? "yes" : "no") << " |"
           << pure_cells(r) << "\n";
      for (const auto& r : e.dummies)
        os << "| *" << md(r.name) << "* (dummy) | " << f2(r.mean_lo) << " | " << f2(r.mean_hi) << " | " << f2(r.effect)
           << " | " << f2(r.partial_variance) << " | " << f2(r.t) << " | " << (r.significant ? "yes (interactions?)" : "no")
           << " |" << pure_cells(r) << "\n";
      os << "\nGrand mean " << f2(e.grand_mean) << " " << u << "; total variance V_Ges = " << f2(e.total_variance)
         << " " << u << "²; standard error S = " << g(e.standard_error, 4) << " " << u << " (RMS of " << e.dummies.size()
         << " dummy effects); critical t = " << g(e.t_crit, 4) << " (alpha = " << g(e.alpha, 3) << ", "
         << (e.two_sided ? "two-sided" : "one-sided") << ", df = " << e.df << ").";
      if (pure)
        os << " Pure error of the replicates: s = " << g(e.pure_sd, 4) << " " << u << ", S_pure = s sqrt(sum 1/n_i) / N = "
           << g(e.pure_standard_error, 4) << " " << u << ", critical t = " << g(e.t_crit_pure, 4) << " (df = "
           << e.pure_df << ").";
      os << " The " << (e.error == ErrorSource::replicates ? "pure error" : "dummies' S")
         << " decides which factors are significant.\n\n";
    }

    os << "### Steepest ascent (in the form of the paper's Tables 7 and 9)\n\n";
    if (st.ascent_run) {
      os << "| no. |";
      for (const auto& s : st.ascent_symbols) os << " " << md(s) << " |";
      os << " runs " << st.response << " (" << u << ") | mean (" << u << ") |\n|---|";
      for (std::size_t c = 0; c < st.ascent_symbols.size(); ++c) os << "---|";
      os << "---|---|\n";
      for (const auto& r : st.ascent_rows) {
        os << "| " << (r.chosen ? "**" + std::to_string(r.row) + "**" : std::to_string(r.row)) << " |";
        for (double v : r.values) os << " " << g(v) << " |";
        os << " " << runs_text(r.runs, ", ") << " | " << (r.chosen ? "**" + f2(r.mean) + "**" : f2(r.mean)) << " |\n";
      }
      os << "\nCoarse rows span the levels in quarter steps (one run each); fine rows are tenth steps from the "
            "last coarse point below the target (replicated runs); the chosen row (bold) has its verification "
            "run too.\n\n";
    }
    os << "Outcome: " << st.outcome << ".";
    if (st.refine_taken) os << " Chosen: the refinement's point " << st.refine.points[static_cast<std::size_t>(st.refine.best)].index << ".";
    else if (st.chosen_row > 0) os << " Chosen: no. " << st.chosen_row << ".";
    if (st.objective)
      os << " Mean J of its " << st.final_runs.size() << " run" << (st.final_runs.size() == 1 ? "" : "s") << ": "
         << g(st.final_mean, 4) << "; targets " << (st.final_met ? "met" : "not met") << ".\n\n";
    else
      os << " Mean of " << st.final_runs.size() << " run" << (st.final_runs.size() == 1 ? "" : "s") << ": "
         << f2(st.final_mean) << " " << u << " ("
         << (std::isfinite(st.signed_deviation) ? g(100 * st.signed_deviation, 3) : "-") << " % from the target "
         << f2(st.target) << " " << u << ").\n\n";
    for (const auto& n : st.ascent_notes) os << "- " << n << "\n";
    if (!st.ascent_notes.empty()) os << "\n";

    if (st.refined || !st.refine_note.empty()) {
      os << "### Refinement (bounded Nelder-Mead, docs/model.md 8.4)\n\n";
      if (st.refined) {
        os << "| no. | move |";
        for (const auto& s : st.refine_symbols) os << " " << md(s) << " |";
        for (const auto& tm : st.terms) os << " " << md(tm.response.name) << " |";
        os << " J | met |\n|---|---|";
        for (std::size_t c = 0; c < st.refine_symbols.size() + st.terms.size(); ++c) os << "---|";
        os << "---|---|\n";
        for (std::size_t k = 0; k < st.refine.points.size(); ++k) {
          const RefinePoint& pt = st.refine.points[k];
          const bool best = static_cast<int>(k) == st.refine.best;
          os << "| " << (best ? "**" + std::to_string(pt.index) + "**" : std::to_string(pt.index)) << " | " << pt.move
             << " |";
          for (double v : pt.values) os << " " << g(v) << " |";
          for (std::size_t i = 0; i < st.terms.size(); ++i)
            os << " " << g(k < st.refine_responses.size() ? st.refine_responses[k][i] : NAN) << " |";
          os << " " << g(pt.result.value, 4) << " | " << (pt.result.met ? "yes" : "no") << " |\n";
        }
        os << "\n";
      }
      os << st.refine_note << "\n\n";
    }

    os << "### Final parameters\n\n| parameter | deck path | value | chosen by |\n|---|---|---|---|\n";
    for (const auto& p : st.final_parameters)
      os << "| " << md(p.symbol) << " | `" << p.path << "` | " << g(p.value, 6) << " | " << md(p.how) << " |\n";
    os << "\nThe complete " << st.protocol << " deck is `" << st.final_deck_file << "` (`culm " << st.command << " " << st.final_deck_file
       << "`).\n\n";
    if (!st.curve_file.empty()) {
      os << "The mean curve of the chosen point's runs is `" << st.curve_file << "`";
      if (std::isfinite(st.curve_rmse)) os << "; its RMSE against the measured mean curve is " << g(st.curve_rmse, 4) << " N";
      os << ".\n\n";
    }
    // a measured curve is what gives the RMSE; without one the curves plot has the simulated mean only
    const char* curves_title = std::isfinite(st.curve_rmse) ? "Measured and simulated mean curves" : "Simulated mean curve";
    for (const auto& f : plot_files)
      if (f == "pareto-" + st.name + ".png" || f == "ascent-" + st.name + ".png" || f == "curves-" + st.name + ".png")
        os << "![" << (f[0] == 'p' ? "Pareto chart of |t|" : f[0] == 'a' ? "Steepest-ascent path" : curves_title) << "](" << f
           << ")\n\n";
  }
  if (twin) os << twin_markdown(*twin);
  if (plot_files.empty() && !plot_note.empty()) os << "No plots: " << plot_note << ".\n\n";
  os << "Files: `results.csv` (every run), `effects.csv`, `ascent.csv`, `final.toml` (the last stage's deck), "
        "`runs/<key>/` (each run's deck.toml, result.h5, curve.csv), `journal.jsonl` (what a restart reuses).\n";
  return os.str();
}

fs::path find_plot_script() {
  const char* env = std::getenv("CULM_PLOT_SCRIPT");
  if (env && *env) return fs::path(env);
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return {};
  const fs::path dir = exe.parent_path();
  for (const fs::path& c : {dir / ".." / ".." / "tools", dir / ".." / "tools", dir / ".." / "share" / "culm" / "tools"}) {
    const fs::path p = c / "plot_calibration.py";
    if (fs::exists(p, ec)) return fs::weakly_canonical(p, ec);
  }
  return {};
}

std::string run_plots(const std::string& python, const fs::path& script, const fs::path& dir) {
  std::error_code ec;
  if (!fs::exists(script, ec)) return "the plot script " + script.string() + " does not exist";
  if (::access(python.c_str(), X_OK) != 0 && python.find('/') != std::string::npos)
    return python + " is not an executable python (set CULM_PYTHON or [plots] python)";
  const fs::path log = dir / "plots.log";
  const std::string cmd = shell_quote(python) + " " + shell_quote(script.string()) + " " + shell_quote(dir.string()) +
                          " > " + shell_quote(log.string()) + " 2>&1";
  const int rc = std::system(cmd.c_str());
  if (rc != 0)
    return python + " " + script.filename().string() + " failed (status " + std::to_string(rc) + "; is matplotlib installed?): " +
           tail_of(log, 400);
  return "";
}

}  // namespace culm::calib
