// Effect analysis (docs/model.md 7.2): exact recovery on synthetic responses, the variance identity,
// the dummy-based standard error and t-test, and the paper's Table 6.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "calib/design.hpp"
#include "calib/effects.hpp"

using namespace culm::calib;

namespace {

// y_i = b0 + sum_j b_j x_ij over every column.
std::vector<double> linear_response(const Design& d, double b0, const std::vector<double>& b) {
  std::vector<double> y(d.runs(), b0);
  for (int i = 0; i < d.runs(); ++i)
    for (int j = 0; j < d.columns(); ++j) y[i] += b[j] * d.x[i][j];
  return y;
}

std::vector<std::string> names(int k) {
  std::vector<std::string> n;
  for (int j = 0; j < k; ++j) n.push_back("f" + std::to_string(j + 1));
  return n;
}

}  // namespace

TEST_CASE("Effects of a linear response are its coefficients (abs 1e-12), V_Ges = sum E_j^2 (rel 1e-12)",
          "[calib][effects]") {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-50, 50);
  std::vector<Design> designs{plackett_burman(8),     plackett_burman(12),    plackett_burman(16),
                              plackett_burman(20),    plackett_burman(24),    sylvester_hadamard(32),
                              full_factorial(4)};
  for (const Design& d : designs) {
    INFO(d.kind << " N = " << d.runs());
    std::vector<double> b(d.columns());
    for (auto& v : b) v = u(rng);
    const auto y = linear_response(d, 78.75, b);
    const auto e = column_effects(d, y);
    for (int j = 0; j < d.columns(); ++j) CHECK(std::abs(e[j] - b[j]) < 1e-12);
    // the half-difference equals (1/N) sum x_ij y_i for a balanced column
    for (int j = 0; j < d.columns(); ++j) {
      double s = 0;
      for (int i = 0; i < d.runs(); ++i) s += d.x[i][j] * y[i];
      CHECK(std::abs(e[j] - s / d.runs()) < 1e-12);
    }
    if (d.columns() == d.runs() - 1) {  // saturated: the identity holds for any response
      std::vector<double> r(d.runs());
      for (auto& v : r) v = u(rng);
      double ss = 0;
      for (double ej : column_effects(d, r)) ss += ej * ej;
      CHECK(std::abs(total_variance(r) - ss) <= 1e-12 * ss);
      double sb = 0;
      for (double bj : b) sb += bj * bj;
      CHECK(std::abs(total_variance(y) - sb) <= 1e-12 * sb);
    }
  }
}

TEST_CASE("Dummies with known effects give S = RMS(dummy effects) and t = E/S (rel 1e-12)", "[calib][effects]") {
  const Design d = plackett_burman(12);  // 8 factors + 3 dummies
  const std::vector<double> b{20, -15, 7.5, 0.5, -3, 11, 2, -9, 3, -4, 12};
  const auto y = linear_response(d, 100, b);
  const double S = std::sqrt((9.0 + 16.0 + 144.0) / 3.0);

  const EffectAnalysis a = analyse_effects(d, y, names(8));
  REQUIRE(a.factors.size() == 8u);
  REQUIRE(a.dummies.size() == 3u);
  CHECK(a.runs == 12);
  CHECK(a.standard_error == Approx(S).epsilon(1e-12));
  CHECK(a.grand_mean == Approx(100).epsilon(1e-12));
  CHECK(a.df == 11);
  CHECK(a.t_crit == Approx(2.200985).margin(1e-6));  // t(0.975, 11)
  for (int j = 0; j < 8; ++j) {
    INFO("factor " << j);
    CHECK(a.factors[j].name == "f" + std::to_string(j + 1));
    CHECK(a.factors[j].column == j);
    CHECK(a.factors[j].effect == Approx(b[j]).epsilon(1e-12));
    CHECK(a.factors[j].mean_hi - a.factors[j].mean_lo == Approx(2 * b[j]).epsilon(1e-12));
    CHECK(a.factors[j].partial_variance == Approx(b[j] * b[j]).epsilon(1e-12));
    CHECK(a.factors[j].t == Approx(b[j] / S).epsilon(1e-12));
    CHECK(a.factors[j].significant == (std::abs(b[j] / S) > a.t_crit));
  }
  CHECK(a.dummy_effects[0] == Approx(3).epsilon(1e-12));
  CHECK(a.dummy_effects[1] == Approx(-4).epsilon(1e-12));
  CHECK(a.dummy_effects[2] == Approx(12).epsilon(1e-12));
  CHECK(a.dummies[2].name == "dummy_3");
  CHECK(a.dummies[2].column == 10);

  EffectOptions o;
  o.df_rule = DfRule::dummies;
  const EffectAnalysis ad = analyse_effects(d, y, names(8), o);
  CHECK(ad.df == 3);
  CHECK(ad.t_crit == Approx(3.182446).margin(1e-6));  // t(0.975, 3)
}

TEST_CASE("Critical t from Student's t: t(0.975,15) = 2.131, t(0.975,2) = 4.303, one-sided t(0.95,2) = 2.920 (1e-3)",
          "[calib][effects]") {
  CHECK(std::abs(critical_t(0.05, 15) - 2.131) < 1e-3);
  CHECK(std::abs(critical_t(0.05, 2) - 4.303) < 1e-3);
  CHECK(std::abs(critical_t(0.05, 3) - 3.182) < 1e-3);
  CHECK(std::abs(critical_t(0.05, 2, false) - 2.920) < 1e-3);
  CHECK_THROWS_AS(critical_t(0.05, 0), std::invalid_argument);
  CHECK_THROWS_AS(critical_t(1.5, 3), std::invalid_argument);
}

TEST_CASE("Paper Table 6 (internodes, PB-16, 13 factors + 2 dummies): t within 0.01, the four significant factors",
          "[calib][effects][paper]") {
  struct Row {
    const char* name;
    double lo, hi, effect, variance, t;
  };
  // Table 6 as printed (N, N^2).
  const std::vector<Row> table{
      {"nu_I", 89.44, 68.05, -10.70, 114.44, -1.05},          {"E_I", 66.82, 90.67, 11.93, 142.23, 1.17},
      {"e_I-St", 54.25, 103.24, 24.49, 599.95, 2.39},          {"mu_S,I-St", 69.79, 87.70, 8.95, 80.19, 0.88},
      {"mu_R,I-St", 83.82, 73.68, -5.07, 25.71, -0.50},        {"e_I-I", 69.24, 88.25, 9.50, 90.31, 0.93},
      {"mu_S,I-I", 73.67, 83.82, 5.08, 25.78, 0.50},           {"mu_R,I-I", 106.49, 51.00, -27.75, 769.79, -2.71},
      {"S_N,I-I", 41.68, 115.81, 37.06, 1373.80, 3.62},        {"S_T,I-I", 97.66, 59.83, -18.92, 357.81, -1.85},
      {"sigma_max,I-I", 86.23, 71.26, -7.48, 56.01, -0.73},    {"tau_max,I-I", 64.62, 92.87, 14.12, 199.47, 1.38},
      {"BDS_I-I", 34.98, 122.51, 43.76, 1915.22, 4.28}};
  const Design d = plackett_burman(16);
  std::vector<double> b;
  std::vector<std::string> n;
  for (const auto& r : table) {
    b.push_back(r.effect);
    n.push_back(r.name);
  }
  b.push_back(10.23);  // dummies A, B: RMS 10.23 N (docs/model.md 7.3 back-computed S)
  b.push_back(-10.23);
  const auto y = linear_response(d, 78.75, b);

  const EffectAnalysis a = analyse_effects(d, y, n);
  CHECK(a.df == 15);
  CHECK(std::abs(a.t_crit - 2.131) < 1e-3);
  CHECK(a.standard_error == Approx(10.23).epsilon(1e-12));
  CHECK(a.grand_mean == Approx(78.75).epsilon(1e-12));
  // V_Ges printed 5,960 N^2 (rounded); ours from the rounded effects: within 1 N^2
  CHECK(std::abs(a.total_variance - 5960) < 1.0);
  REQUIRE(a.factors.size() == table.size());
  std::vector<std::string> significant;
  for (size_t j = 0; j < table.size(); ++j) {
    const auto& r = a.factors[j];
    INFO(r.name);
    CHECK(std::abs(r.t - table[j].t) < 0.01);
    // means as printed to 0.02 N (printed effects and grand mean are rounded to 0.01)
    CHECK(std::abs(r.mean_lo - table[j].lo) < 0.02);
    CHECK(std::abs(r.mean_hi - table[j].hi) < 0.02);
    // printed V_j comes from the unrounded E_j (+-0.005): |dV| <= 2|E| 0.005 + 0.005
    CHECK(std::abs(r.partial_variance - table[j].variance) <= 2 * std::abs(table[j].effect) * 0.005 + 0.005);
    if (r.significant) significant.push_back(r.name);
  }
  CHECK(significant == std::vector<std::string>{"e_I-St", "mu_R,I-I", "S_N,I-I", "BDS_I-I"});
  for (const auto& dm : a.dummies) CHECK_FALSE(dm.significant);

  // With df = n_DV = 2 nothing passes (BDS 4.28 < 4.303), as docs/model.md 7.2 notes.
  EffectOptions o;
  o.df_rule = DfRule::dummies;
  const EffectAnalysis a2 = analyse_effects(d, y, n, o);
  CHECK(a2.df == 2);
  for (const auto& r : a2.factors) CHECK_FALSE(r.significant);
}

TEST_CASE("Effect analysis rejects incomplete responses and designs without dummies", "[calib][effects]") {
  const Design d = plackett_burman(8);
  std::vector<double> y{1, 2, 3, 4, 5, 6, 7, 8};
  CHECK_NOTHROW(analyse_effects(d, y, names(5)));
  auto ybad = y;
  ybad[4] = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(analyse_effects(d, ybad, names(5)), Catch::Contains("run 5") && Catch::Contains("not finite"));
  ybad[4] = std::numeric_limits<double>::infinity();
  CHECK_THROWS_AS(analyse_effects(d, ybad, names(5)), std::invalid_argument);
  CHECK_THROWS_WITH(analyse_effects(d, y, names(7)), Catch::Contains("no dummy column"));
  CHECK_THROWS_AS(analyse_effects(d, y, names(8)), std::invalid_argument);
  CHECK_THROWS_AS(analyse_effects(d, std::vector<double>(7, 1.0), names(5)), std::invalid_argument);
  // dummies exactly zero: S = 0, t undefined
  const auto yz = linear_response(d, 5, {1, 2, 3, 4, 5, 0, 0});
  CHECK_THROWS_AS(analyse_effects(d, yz, names(5)), std::domain_error);
  // a level-index design is not two-level
  CHECK_THROWS_AS(analyse_effects(full_factorial_levels({3, 3}), std::vector<double>(9, 1.0), names(1)),
                  std::invalid_argument);
  // factors given as deck paths name the rows
  const std::vector<Factor> f{{"a.b", 0, 1}, {"c.d", 0, 1}};
  CHECK(analyse_effects(d, y, f).factors[1].name == "c.d");
}

namespace {

// The replicates of a screening without a solver: y_ir = b0 + sum_j b_j x_ij + e_ir, e
// normal with deviation sigma, `n` replicates per row.
std::vector<std::vector<double>> noisy_rows(const Design& d, const std::vector<double>& b, double sigma, int n,
                                            std::mt19937_64& rng) {
  std::normal_distribution<double> e(0.0, sigma);
  const auto mean = linear_response(d, 100.0, b);
  std::vector<std::vector<double>> y(mean.size());
  for (std::size_t i = 0; i < mean.size(); ++i)
    for (int r = 0; r < n; ++r) y[i].push_back(mean[i] + e(rng));
  return y;
}

}  // namespace

TEST_CASE("Pure error of replicates: S_pure = s / sqrt(n N) exactly, and the rows' deviations", "[calib][effects]") {
  const Design d = plackett_burman(8);
  // rows 100 + 2 x_1 with replicates +-1 around it (two each): s = sqrt(2), S = sqrt(2)/sqrt(16)
  std::vector<std::vector<double>> y(8);
  for (int i = 0; i < 8; ++i) y[i] = {100 + 2.0 * d.x[i][0] - 1, 100 + 2.0 * d.x[i][0] + 1};
  EffectOptions o;
  o.error = ErrorSource::replicates;
  const auto a = analyse_effects(d, y, names(3), o);
  CHECK(a.pure_df == 8);
  CHECK(a.pure_sd == Approx(std::sqrt(2.0)).epsilon(1e-12));
  CHECK(a.pure_standard_error == Approx(std::sqrt(2.0) / 4).epsilon(1e-12));
  CHECK(a.t_crit_pure == Approx(2.306).margin(1e-3));  // t(0.975, 8)
  for (double sd : a.row_sd) CHECK(sd == Approx(std::sqrt(2.0)).epsilon(1e-12));
  CHECK(a.factors[0].effect == Approx(2.0).epsilon(1e-12));
  CHECK(a.factors[0].t_pure == Approx(2.0 / (std::sqrt(2.0) / 4)).epsilon(1e-12));
  CHECK(a.decides(a.factors[0]));
  CHECK_FALSE(a.decides(a.factors[1]));
  CHECK(significant_factors(a) == std::vector<std::size_t>{0});
  // the dummies' S is zero here (a linear response): with the pure error deciding it is not
  // needed, with the dummies deciding it is an error
  CHECK(a.standard_error == 0);
  o.error = ErrorSource::dummies;
  CHECK_THROWS_AS(analyse_effects(d, y, names(3), o), std::domain_error);
  // unreplicated rows have no pure error
  std::vector<std::vector<double>> one(8);
  for (int i = 0; i < 8; ++i) one[i] = {y[i][0] + 0.01 * i * i};
  const auto b = analyse_effects(d, one, names(3));
  CHECK(b.pure_df == 0);
  CHECK(std::isnan(b.pure_standard_error));
  o.error = ErrorSource::replicates;
  CHECK_THROWS_AS(analyse_effects(d, one, names(3), o), std::invalid_argument);
}

TEST_CASE("Pure error on a PB-16 with seeded noise: real effects found, false positives at alpha (4 binomial sigma)",
          "[calib][effects]") {
  // 13 factors + 2 dummies as the paper's internode screening, 3 replicates, sigma = 1:
  // S_pure estimates sigma / sqrt(48) = 0.144. Factors 1-4 have effects of 1 (t about 7,
  // found in nearly every draw), factors 5-13 none: each is significant in a fraction alpha
  // of the draws, since under normal noise E_j / S_pure follows Student's t with 32 df.
  const Design d = plackett_burman(16);
  std::vector<double> b(15, 0.0);
  for (int j = 0; j < 4; ++j) b[j] = 1.0;
  std::mt19937_64 rng(2026);
  const int draws = 2000;
  int found = 0, false_pos = 0, false_dummy = 0, nulls = 0;
  EffectOptions o;
  o.error = ErrorSource::replicates;
  for (int k = 0; k < draws; ++k) {
    const auto a = analyse_effects(d, noisy_rows(d, b, 1.0, 3, rng), names(13), o);
    REQUIRE(a.pure_df == 32);
    for (int j = 0; j < 13; ++j) {
      if (j < 4) found += a.factors[j].significant_pure;
      else { false_pos += a.factors[j].significant_pure; ++nulls; }
    }
    // the dummies' S with df = N - 1 (the paper's rule) has only two dummies behind it:
    // it is far noisier, so its test finds false effects far more often than alpha
    for (int j = 4; j < 13; ++j) false_dummy += a.factors[j].significant;
  }
  CHECK(found >= static_cast<int>(0.99 * 4 * draws));
  const double rate = static_cast<double>(false_pos) / nulls, alpha = 0.05;
  CHECK(std::abs(rate - alpha) < 4 * std::sqrt(alpha * (1 - alpha) / nulls));
  CHECK(static_cast<double>(false_dummy) / nulls > 2 * alpha);
}

TEST_CASE("significant_factors: the set of the error that decides, where the dummies' test and the pure error differ",
          "[calib][effects]") {
  // PB-8, 3 factors + 4 dummies: rows 100 + 2 x_1 + 0.5 x_2 + 3 x_4, an effect of 3 on the
  // first dummy column as an interaction would put there (S = RMS(3, 0, 0, 0) = 1.5), each
  // row's two replicates at +-0.1 (s = 0.141, S_pure = s sqrt(8 / 2) / 8 = 0.035). The
  // dummies' test (df 7, t_crit 2.36) finds neither x_1 (t 1.33) nor x_2 (0.33); the pure
  // error (df 8) finds both (t 57 and 14).
  const Design d = plackett_burman(8);
  std::vector<std::vector<double>> y(8);
  for (int i = 0; i < 8; ++i) {
    const double m = 100 + 2.0 * d.x[i][0] + 0.5 * d.x[i][1] + 3.0 * d.x[i][3];
    y[i] = {m - 0.1, m + 0.1};
  }
  EffectOptions o;
  o.error = ErrorSource::dummies;
  const auto dum = analyse_effects(d, y, names(3), o);
  o.error = ErrorSource::replicates;
  const auto pure = analyse_effects(d, y, names(3), o);
  REQUIRE(dum.standard_error == Approx(1.5).epsilon(1e-12));  // RMS of the dummy effects 3, 0, 0, 0
  CHECK(significant_factors(dum).empty());                    // 2 / 1.5 and 0.5 / 1.5 below t_crit
  CHECK(significant_factors(pure) == std::vector<std::size_t>{0, 1});
  // the flags of both tests are in every analysis; only the deciding one is the set
  CHECK(pure.factors[0].significant == dum.factors[0].significant);
  CHECK(significant_factors(pure) != significant_factors(dum));
}
