#pragma once
/// \file effects.hpp
/// Effect analysis of a two-level screening design with dummy columns (paper Eqs. 10-14,
/// Eq. 13 read as the root mean square of the dummy effects): per-column means, effects,
/// partial and total variance, standard error from the dummies, t-test.
///
/// The analysis needs a complete response vector, one finite value per run. Runs that
/// failed must be rerun or handled by the caller before calling it; a NaN is rejected,
/// not skipped, because dropping a run breaks the orthogonality the effects rely on.
#include <string>
#include <vector>

#include "calib/design.hpp"

namespace culm::calib {

/// Means and effect of one design column.
struct ColumnEffect {
  double mean_lo;  ///< mean response of the runs at -1
  double mean_hi;  ///< mean response of the runs at +1
  double effect;   ///< (mean_hi - mean_lo) / 2
};

/// Which degrees of freedom the critical t uses.
enum class DfRule {
  runs_minus_one,  ///< df = N - 1, as the paper (t_crit = 2.13 for N = 16)
  dummies          ///< df = number of dummy columns, consistent with the dummy-based S
};

/// Options of analyse_effects().
struct EffectOptions {
  double alpha = 0.05;                  ///< significance level
  bool two_sided = true;                ///< two-sided test (t quantile at 1 - alpha/2)
  DfRule df_rule = DfRule::runs_minus_one;
};

/// One row of the effect table (a factor or a dummy column).
struct EffectRow {
  std::string name;
  int column = -1;                ///< 0-based design column
  double mean_lo = 0, mean_hi = 0;
  double effect = 0;              ///< E_j = (mean_hi - mean_lo) / 2
  double partial_variance = 0;    ///< V_j = E_j^2
  double t = 0;                   ///< E_j / S
  bool significant = false;       ///< |t| > t_crit
};

/// Result of analyse_effects().
struct EffectAnalysis {
  std::vector<EffectRow> factors;   ///< one row per factor, in factor order
  std::vector<EffectRow> dummies;   ///< one row per dummy column (a significant dummy hints at interactions)
  std::vector<double> dummy_effects;
  double standard_error = 0;        ///< S = sqrt(mean of E_dummy^2)
  double t_crit = 0;
  int df = 0;
  double alpha = 0.05;
  bool two_sided = true;
  double total_variance = 0;        ///< V_Ges = (1/N) sum (y - ybar)^2
  double grand_mean = 0;
  int runs = 0;
};

/// Critical value of Student's t: quantile 1 - alpha/2 (two-sided) or 1 - alpha.
/// \throws std::invalid_argument unless 0 < alpha < 1 and df >= 1.
double critical_t(double alpha, int df, bool two_sided = true);

/// Means and half-difference effect of one column of a two-level design.
/// \throws std::invalid_argument for a size mismatch, a non-finite response, an entry that
/// is not +-1, or a column without both levels.
ColumnEffect column_effect(const Design& d, const std::vector<double>& y, int column);

/// Effects E_j of every column.
std::vector<double> column_effects(const Design& d, const std::vector<double>& y);

/// V_Ges = (1/N) sum (y_i - ybar)^2 (population form, as the paper's Table 6).
/// \throws std::invalid_argument for an empty or non-finite response.
double total_variance(const std::vector<double>& y);

/// Full effect analysis. Factors occupy columns 0..k-1 (k = factor_names.size()) in order,
/// the remaining columns are dummies and give S.
/// \throws std::invalid_argument for a NaN/inf response, a response count other than the
/// run count, a design that is not two-level, more factors than columns, no dummy column,
/// or bad options; std::domain_error when every dummy effect is exactly zero (S = 0, the
/// t-test is undefined).
EffectAnalysis analyse_effects(const Design& d, const std::vector<double>& y,
                               const std::vector<std::string>& factor_names, const EffectOptions& opt = {});

/// Same, naming factors by their deck paths.
EffectAnalysis analyse_effects(const Design& d, const std::vector<double>& y, const std::vector<Factor>& factors,
                               const EffectOptions& opt = {});

}  // namespace culm::calib
