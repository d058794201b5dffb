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

/// Which standard error decides which factors are significant (both are computed where
/// the rows are replicated).
enum class ErrorSource {
  dummies,    ///< S from the dummy effects, as the paper
  replicates  ///< the pure error of the rows' replicates
};

/// Options of analyse_effects().
struct EffectOptions {
  double alpha = 0.05;                  ///< significance level
  bool two_sided = true;                ///< two-sided test (t quantile at 1 - alpha/2)
  DfRule df_rule = DfRule::runs_minus_one;
  ErrorSource error = ErrorSource::dummies;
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
  double t_pure = 0;              ///< E_j / S_pure (NaN without replicates)
  bool significant_pure = false;  ///< |t_pure| > t_crit_pure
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
  // the pure error, from the replicates of the rows (NaN and 0 without replicates):
  // s^2 = sum_i sum_r (y_ir - ybar_i)^2 / df, df = sum_i (n_i - 1), and, as an effect is
  // E_j = (1/N) sum_i x_ij ybar_i, S_pure = s sqrt(sum_i 1/n_i) / N (s / sqrt(n N) for n
  // replicates of every row); t_crit_pure from Student's t with that df
  std::vector<double> row_sd;        ///< sample standard deviation of each row's replicates (NaN for one)
  double pure_sd = 0;                ///< s
  double pure_standard_error = 0;    ///< S_pure
  double t_crit_pure = 0;
  int pure_df = 0;
  ErrorSource error = ErrorSource::dummies;  ///< which one decides
  /// Whether a row is significant by the standard error that decides.
  bool decides(const EffectRow& r) const { return error == ErrorSource::replicates ? r.significant_pure : r.significant; }
};

/// Indices of the factors significant by the standard error that decides (`a.error`): the
/// one set that both the report and the steepest ascent use.
std::vector<std::size_t> significant_factors(const EffectAnalysis& a);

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

/// Same from the replicates of each row (y[i]: the responses of row i, one at least):
/// the analysis of the row means with the dummies' S, and beside it the pure error when
/// some row has two replicates or more. With opt.error = replicates the pure error decides.
/// \throws std::invalid_argument as above, for a row without responses, or for
/// opt.error = replicates without a replicated row; std::domain_error when the standard
/// error that decides is zero.
EffectAnalysis analyse_effects(const Design& d, const std::vector<std::vector<double>>& y,
                               const std::vector<std::string>& factor_names, const EffectOptions& opt = {});

/// Same, naming factors by their deck paths.
EffectAnalysis analyse_effects(const Design& d, const std::vector<double>& y, const std::vector<Factor>& factors,
                               const EffectOptions& opt = {});

}  // namespace culm::calib
