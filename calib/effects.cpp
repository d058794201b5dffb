#include "calib/effects.hpp"

#include <boost/math/distributions/students_t.hpp>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace culm::calib {

namespace {

constexpr double nan_v = std::numeric_limits<double>::quiet_NaN();

// t = E / S and |t| > t_crit for every factor and dummy of a, into the members t and
// significant of each row (NaN and false where S is not positive)
void t_test(EffectAnalysis& a, double S, double t_crit, double EffectRow::*t, bool EffectRow::*significant) {
  for (auto* rows : {&a.factors, &a.dummies})
    for (auto& r : *rows) {
      r.*t = S > 0 ? r.effect / S : nan_v;
      r.*significant = std::abs(r.*t) > t_crit;
    }
}

void check_response(const Design& d, const std::vector<double>& y) {
  if (static_cast<int>(y.size()) != d.runs())
    throw std::invalid_argument("effect analysis: " + std::to_string(y.size()) + " responses for a design of " +
                                std::to_string(d.runs()) + " runs");
  for (size_t i = 0; i < y.size(); ++i)
    if (!std::isfinite(y[i]))
      throw std::invalid_argument("effect analysis: response of run " + std::to_string(i + 1) +
                                  " is not finite; the analysis needs one valid response per run (rerun "
                                  "or replace failed runs before analysing)");
}

}  // namespace

std::vector<std::size_t> significant_factors(const EffectAnalysis& a) {
  std::vector<std::size_t> out;
  for (std::size_t j = 0; j < a.factors.size(); ++j)
    if (a.decides(a.factors[j])) out.push_back(j);
  return out;
}

double critical_t(double alpha, int df, bool two_sided) {
  if (!(alpha > 0 && alpha < 1)) throw std::invalid_argument("critical_t: alpha must lie in (0, 1)");
  if (df < 1) throw std::invalid_argument("critical_t: df must be >= 1, got " + std::to_string(df));
  const boost::math::students_t dist(static_cast<double>(df));
  return boost::math::quantile(boost::math::complement(dist, two_sided ? alpha / 2 : alpha));
}

ColumnEffect column_effect(const Design& d, const std::vector<double>& y, int column) {
  check_response(d, y);
  if (column < 0 || column >= d.columns())
    throw std::invalid_argument("effect analysis: column " + std::to_string(column) + " out of range");
  double sum_lo = 0, sum_hi = 0;
  int n_lo = 0, n_hi = 0;
  for (int i = 0; i < d.runs(); ++i) {
    const int v = d.x[i].at(column);
    if (v == 1) {
      sum_hi += y[i];
      ++n_hi;
    } else if (v == -1) {
      sum_lo += y[i];
      ++n_lo;
    } else {
      throw std::invalid_argument("effect analysis: run " + std::to_string(i + 1) + ", column " +
                                  std::to_string(column + 1) + " is " + std::to_string(v) +
                                  ", expected -1 or +1");
    }
  }
  if (n_lo == 0 || n_hi == 0)
    throw std::invalid_argument("effect analysis: column " + std::to_string(column + 1) +
                                " does not contain both levels");
  ColumnEffect e;
  e.mean_lo = sum_lo / n_lo;
  e.mean_hi = sum_hi / n_hi;
  e.effect = 0.5 * (e.mean_hi - e.mean_lo);
  return e;
}

std::vector<double> column_effects(const Design& d, const std::vector<double>& y) {
  std::vector<double> e(d.columns());
  for (int j = 0; j < d.columns(); ++j) e[j] = column_effect(d, y, j).effect;
  return e;
}

double total_variance(const std::vector<double>& y) {
  if (y.empty()) throw std::invalid_argument("total_variance: no responses");
  double mean = 0;
  for (double v : y) {
    if (!std::isfinite(v)) throw std::invalid_argument("total_variance: response is not finite");
    mean += v;
  }
  mean /= static_cast<double>(y.size());
  double ss = 0;
  for (double v : y) ss += (v - mean) * (v - mean);
  return ss / static_cast<double>(y.size());
}

EffectAnalysis analyse_effects(const Design& d, const std::vector<double>& y,
                               const std::vector<std::string>& factor_names, const EffectOptions& opt) {
  check_response(d, y);
  const int k = static_cast<int>(factor_names.size());
  if (k > d.columns())
    throw std::invalid_argument("effect analysis: " + std::to_string(k) + " factors but the design has only " +
                                std::to_string(d.columns()) + " columns");
  const auto dummy_cols = dummy_columns(d, k);
  if (dummy_cols.empty())
    throw std::invalid_argument("effect analysis: the design has no dummy column (" + std::to_string(k) +
                                " factors on " + std::to_string(d.columns()) +
                                " columns); the standard error needs at least one");

  EffectAnalysis a;
  a.runs = d.runs();
  a.alpha = opt.alpha;
  a.two_sided = opt.two_sided;
  a.df = opt.df_rule == DfRule::runs_minus_one ? d.runs() - 1 : static_cast<int>(dummy_cols.size());
  a.t_crit = critical_t(opt.alpha, a.df, opt.two_sided);
  double sum = 0;
  for (double v : y) sum += v;
  a.grand_mean = sum / d.runs();
  a.total_variance = total_variance(y);

  auto make_row = [&](const std::string& name, int col) {
    const ColumnEffect ce = column_effect(d, y, col);
    EffectRow r;
    r.name = name;
    r.column = col;
    r.mean_lo = ce.mean_lo;
    r.mean_hi = ce.mean_hi;
    r.effect = ce.effect;
    r.partial_variance = ce.effect * ce.effect;
    return r;
  };
  for (int j = 0; j < k; ++j) a.factors.push_back(make_row(factor_names[j], j));
  double ss_dummy = 0;
  for (size_t m = 0; m < dummy_cols.size(); ++m) {
    const int col = dummy_cols[m];
    const std::string name = static_cast<int>(d.names.size()) == d.columns() ? d.names[col]
                                                                            : "dummy_" + std::to_string(m + 1);
    a.dummies.push_back(make_row(name, col));
    a.dummy_effects.push_back(a.dummies.back().effect);
    ss_dummy += a.dummies.back().partial_variance;
  }
  a.standard_error = std::sqrt(ss_dummy / static_cast<double>(dummy_cols.size()));
  a.error = opt.error;
  if (!(a.standard_error > 0) && opt.error == ErrorSource::dummies)
    throw std::domain_error("effect analysis: every dummy effect is exactly zero, so the standard error is "
                            "zero and the t-test is undefined");
  t_test(a, a.standard_error, a.t_crit, &EffectRow::t, &EffectRow::significant);
  t_test(a, nan_v, nan_v, &EffectRow::t_pure, &EffectRow::significant_pure);
  a.row_sd.assign(static_cast<std::size_t>(d.runs()), nan_v);
  a.pure_sd = a.pure_standard_error = a.t_crit_pure = nan_v;
  return a;
}

EffectAnalysis analyse_effects(const Design& d, const std::vector<std::vector<double>>& y,
                               const std::vector<std::string>& factor_names, const EffectOptions& opt) {
  if (static_cast<int>(y.size()) != d.runs())
    throw std::invalid_argument("effect analysis: " + std::to_string(y.size()) + " rows of responses for " +
                                std::to_string(d.runs()) + " runs");
  std::vector<double> mean(y.size());
  double ss = 0, inverse_n = 0;
  int df = 0;
  std::vector<double> sd(y.size(), nan_v);
  for (std::size_t i = 0; i < y.size(); ++i) {
    if (y[i].empty()) throw std::invalid_argument("effect analysis: row " + std::to_string(i + 1) + " has no response");
    double m = 0;
    for (double v : y[i]) m += v;
    m /= static_cast<double>(y[i].size());
    double ssi = 0;
    for (double v : y[i]) ssi += (v - m) * (v - m);
    mean[i] = m;
    if (y[i].size() > 1) sd[i] = std::sqrt(ssi / static_cast<double>(y[i].size() - 1));
    ss += ssi;
    df += static_cast<int>(y[i].size()) - 1;
    inverse_n += 1.0 / static_cast<double>(y[i].size());
  }
  if (opt.error == ErrorSource::replicates && df == 0)
    throw std::invalid_argument("effect analysis: the pure error needs replicates (two runs or more of a row)");
  EffectAnalysis a = analyse_effects(d, mean, factor_names, opt);  // checks the means
  a.row_sd = sd;
  if (df == 0) return a;
  a.pure_df = df;
  a.pure_sd = std::sqrt(ss / df);
  a.pure_standard_error = a.pure_sd * std::sqrt(inverse_n) / d.runs();
  a.t_crit_pure = critical_t(opt.alpha, df, opt.two_sided);
  if (!(a.pure_standard_error > 0) && opt.error == ErrorSource::replicates)
    throw std::domain_error("effect analysis: every row's replicates are equal, so the pure error is zero and the "
                            "t-test is undefined");
  t_test(a, a.pure_standard_error, a.t_crit_pure, &EffectRow::t_pure, &EffectRow::significant_pure);
  return a;
}

EffectAnalysis analyse_effects(const Design& d, const std::vector<double>& y, const std::vector<Factor>& factors,
                               const EffectOptions& opt) {
  std::vector<std::string> names;
  names.reserve(factors.size());
  for (const auto& f : factors) names.push_back(f.path);
  return analyse_effects(d, y, names, opt);
}

}  // namespace culm::calib
