#pragma once
/// \file design.hpp
/// Two-level screening designs (Plackett-Burman, Sylvester-Hadamard, full factorial,
/// user tables read from CSV), their checks, and the map from coded levels to physical
/// parameter values. Pure functions; no simulation lives here.
#include <filesystem>
#include <string>
#include <vector>

namespace culm::calib {

/// A design matrix: one row per run, one column per design column.
/// Two-level designs hold -1/+1; full_factorial_levels() holds level indices 0..L-1.
struct Design {
  std::vector<std::vector<int>> x;  ///< runs x columns
  std::string kind;                 ///< "plackett-burman", "sylvester-hadamard", "full-factorial", "full-factorial-levels", "csv"
  std::vector<std::string> names;   ///< column names (from a CSV header); empty for generated designs

  /// Number of runs (rows).
  int runs() const { return static_cast<int>(x.size()); }
  /// Number of columns (0 for an empty design).
  int columns() const { return x.empty() ? 0 : static_cast<int>(x.front().size()); }
};

/// Plackett-Burman (1946) design for N = 8, 12, 16, 20 or 24 runs and N - 1 columns, from
/// the cyclic generator g (N - 1 signs): x_ij = g[(i - j) mod (N - 1)] for runs
/// i = 0..N-2 (so column 0 is the generator), and run N - 1 all -1.
/// \throws std::invalid_argument for any other N.
Design plackett_burman(int N);

/// Sylvester-Hadamard design: H_1 = [1], H_2n = [[H, H], [H, -H]], N runs; the all-ones
/// first column is dropped, leaving N - 1 balanced two-level columns (run 0 is all +1).
/// \throws std::invalid_argument unless N is a power of two with 2 <= N <= 4096.
Design sylvester_hadamard(int N);

/// Two-level full factorial, 2^k runs and k columns in standard (Yates) order:
/// column j alternates every 2^j runs, run 0 is all -1.
/// \throws std::invalid_argument unless 1 <= k <= 20.
Design full_factorial(int k);

/// Mixed-level full factorial holding level indices 0..levels[j]-1, standard order
/// (column 0 varies fastest). Not a two-level design: is_orthogonal() is false for it.
/// \throws std::invalid_argument for an empty list, a level count < 2, or > 2^20 runs.
Design full_factorial_levels(const std::vector<int>& levels);

/// Reads a design table: a header row of column names, then one row per run with values
/// -1 or +1 ("+1", "1", "-1"; "+" and "-" are accepted too), comma separated, blank lines
/// and lines starting with '#' skipped, surrounding spaces and CR ignored.
/// \throws std::runtime_error naming file, line and what was expected (missing file, empty
/// or duplicate name, wrong number of values, a value that is not +-1, fewer than 2 runs).
Design design_from_csv(const std::filesystem::path& path);

/// True when every entry is +-1 and X^T X = N I (columns mutually orthogonal).
bool is_orthogonal(const Design& d);

/// True when every entry is +-1 and every column has as many +1 as -1 entries.
bool is_balanced(const Design& d);

/// A screened parameter: the dotted deck path it sets and its two levels.
struct Factor {
  std::string path;  ///< dotted deck path, e.g. "bonds.internode.bds"
  double low;        ///< value at coded -1
  double high;       ///< value at coded +1
};

/// Physical value of a coded level: -1 -> low, +1 -> high, 0 -> (low + high) / 2.
/// \throws std::invalid_argument for any other coded value.
double level_value(const Factor& f, int coded);

/// Physical values of every run: result[run][i] = level_value(factors[i], x[run][i]).
/// Factors sit on columns 0..k-1 (the paper's columns 1..k) in order; the rest are dummies.
/// \throws std::invalid_argument when there are more factors than columns.
std::vector<std::vector<double>> run_values(const Design& d, const std::vector<Factor>& factors);

/// Columns 0..n_factors-1 carry the factors (paper numbering 1..k), in order.
/// \throws std::invalid_argument when n_factors is negative or exceeds the column count.
std::vector<int> factor_columns(const Design& d, int n_factors);

/// The remaining columns n_factors..columns-1: dummies (no factor assigned).
/// \throws std::invalid_argument when n_factors is negative or exceeds the column count.
std::vector<int> dummy_columns(const Design& d, int n_factors);

}  // namespace culm::calib
