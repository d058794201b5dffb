#pragma once
/// \file measured.hpp
/// Measured curves for a sweep (`[measured]` of a doe or calibrate deck): one CSV or more
/// with columns deflection_mm and force_N, averaged on a common deflection grid (the travel
/// all curves cover, in steps of grid_mm), written as DIR/measured.csv and given to every
/// run, whose `rmse` response is the RMSE of its smoothed curve against the mean curve.
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "calib/protocol.hpp"
#include "core/deck.hpp"

namespace culm::calib {

/// A mean of measured curves on a common grid.
struct MeasuredCurves {
  std::vector<std::filesystem::path> files;
  std::vector<double> deflection_mm;  ///< the grid
  std::vector<double> mean_N;         ///< mean force over the curves at each grid point
  std::vector<double> sd_N;           ///< their sample deviation (NaN for one curve)
};

/// Reads one curve: a header naming deflection_mm and force_N (other columns ignored), then
/// one sample a line with increasing deflections. \throws DeckError naming file and line.
std::pair<std::vector<double>, std::vector<double>> read_curve_csv(const std::filesystem::path& file);

/// The mean of the curves on the grid from the largest first deflection to the smallest last
/// one in steps of grid_mm. \throws DeckError when they have no common range.
MeasuredCurves mean_curves(const std::vector<std::filesystem::path>& files, double grid_mm);

/// The RMSE of a mean curve `sim` against the measured mean `m` at the grid points of m that
/// sim covers (sim interpolated linearly); NaN when it covers none.
double curve_rmse(const MeasuredCurves& sim, const MeasuredCurves& m);

/// measured.csv: deflection_mm, force_N (the mean), sd_N, curves.
std::string measured_csv(const MeasuredCurves& m);

/// Reads `[measured]` (files: CSV names relative to deck_dir; grid_mm = 0.05) of a sweep
/// deck into out; false when the deck has none. \throws DeckError for a protocol without a
/// curve, or a file that is not a curve.
bool read_measured(Section& root, const Toml& root_raw, const std::filesystem::path& deck_dir, const Protocol& p,
                   MeasuredCurves& out);

}  // namespace culm::calib
