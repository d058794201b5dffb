#pragma once
/// \file report.hpp
/// What `culm calibrate` writes besides results.csv: report.md with tables in the form of
/// the paper's Tables 6-9, the same tables as CSV (effects.csv, ascent.csv), complete
/// bending decks (final.toml) and the PNG plots drawn by tools/plot_calibration.py.
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "calib/ascent.hpp"
#include "calib/design.hpp"
#include "calib/effects.hpp"
#include "calib/objective.hpp"
#include "calib/refine.hpp"
#include "core/deck.hpp"

namespace culm::calib {

/// TOML text of a table tree: plain keys first, then [sub.tables], numbers in their
/// shortest exact form, so the text reads back to the same values.
std::string toml_text(const Toml& root);

/// How a parameter of the final deck was chosen.
struct FinalParameter {
  std::string symbol, path;
  double value = 0;
  std::string how;  ///< "ascent", "midpoint", "override", "equality", ...
};

/// One row of the ascent table of a stage.
struct AscentTableRow {
  int row = 0;
  std::string phase;
  std::vector<double> values;
  std::vector<double> runs;
  double mean = 0;
  bool chosen = false;
};

/// Everything the report needs about one stage.
struct StageReport {
  std::string name;
  double target = 0;
  std::string response = "F_B";  ///< what the target is of (the protocol's response)
  std::string unit = "N";        ///< of the response
  std::string protocol = "bending";  ///< Protocol::name()
  std::string command = "bend";      ///< the culm subcommand that runs the final deck
  std::string base;         ///< where the stage's deck came from (text)
  std::string sample;       ///< sample kind
  std::string design_kind;  ///< e.g. "plackett-burman N = 16"
  Design design;
  std::vector<std::string> column_names;  ///< factor symbols, then dummies
  std::vector<std::string> factor_paths;
  std::vector<double> screening;          ///< response per design run
  std::vector<std::vector<double>> screening_replicates;  ///< the valid responses of each design run's replicates
  std::vector<int> screening_pieces;      ///< most pieces of a design run's replicates
  bool analysed = false;
  EffectAnalysis effects;
  std::vector<std::string> ascent_symbols, ascent_paths;
  std::vector<std::string> ascent_notes;  ///< forced factors, overrides that took a factor out, ...
  bool ascent_run = false;
  AscentResult ascent;
  std::vector<AscentTableRow> ascent_rows;  ///< coarse and fine rows, then nothing else
  std::string outcome;
  int chosen_row = 0;
  std::vector<double> chosen_values;   ///< of the ascent factors
  std::vector<double> final_runs;
  double final_mean = 0, deviation = 0, signed_deviation = 0;
  std::vector<FinalParameter> final_parameters;
  std::string final_deck_file;  ///< file name in DIR
  int runs = 0, failed = 0, broken = 0;
  // the multi-response objective and the refinement (docs/model.md 8.3, 8.4)
  bool objective = false;                ///< the stage screened and ascended on J
  std::vector<ObjectiveTerm> terms;      ///< the objective's targets (the refinement's, without [[objective]])
  std::vector<double> final_responses;   ///< the chosen point's mean of each term's response
  bool final_met = false;                ///< every mean within its tolerance
  bool refined = false;                  ///< the refinement ran
  bool refine_taken = false;             ///< and its best point replaced the ascent's
  RefineResult refine;
  std::vector<std::vector<double>> refine_responses;  ///< per refinement point: the mean of each term's response
  std::string refine_note;
  std::vector<std::string> refine_symbols;  ///< the factors the refinement moved
  std::string curve_file;   ///< curve-STAGE.csv: the mean curve of the chosen point's runs ("" when none)
  double curve_rmse = 0;    ///< of that curve against the measured mean (NaN without one)
  double wall_s = 0;        ///< the stage's wall time
  int executed = 0;         ///< its runs that ran (not from the journal)
};

/// The twin experiment of a calibration: what the twin runs gave and what was recovered.
struct TwinReport {
  struct Parameter {
    std::string symbol, path;
    double truth = 0, recovered = 0, low = 0, high = 0;
    std::string how;          ///< how the recovered value was chosen
    bool identified = false;  ///< moved by the ascent or the refinement
  };
  std::vector<long> seeds;
  std::string response, unit;
  std::vector<double> twin_values;   ///< the response of each twin run
  std::vector<double> final_values;  ///< of each run of the chosen point
  double scatter_rms = 0;            ///< RMS over the grid of the twin curves' standard deviation
  double curve_rmse = 0;             ///< the chosen point's mean curve against the twin mean curve
  std::vector<Parameter> parameters;
};

/// effects.csv: stage, kind, symbol, path, column, means, effect, variance, t, significant,
/// and the stage's S, t_crit, df.
std::string effects_csv(const std::vector<StageReport>& stages);
/// ascent.csv: stage, row, phase, one column per ascent factor (union over stages), runs
/// (';'-separated), mean, chosen, target.
std::string ascent_csv(const std::vector<StageReport>& stages);
/// report.md.
std::string report_markdown(const std::vector<StageReport>& stages, const std::string& deck_name,
                             const std::map<std::string, std::string>& summary,
                             const std::vector<std::string>& plot_files, const std::string& plot_note,
                             const TwinReport* twin = nullptr);

/// Where tools/plot_calibration.py is: $CULM_PLOT_SCRIPT, or next to the executable
/// (<exe>/../../tools, <exe>/../tools, <exe>/../share/culm/tools). Empty when not found.
std::filesystem::path find_plot_script();
/// Runs the plot script on DIR with the given python; returns "" on success, else why not.
/// The script's output goes to DIR/plots.log.
std::string run_plots(const std::string& python, const std::filesystem::path& script, const std::filesystem::path& dir);

}  // namespace culm::calib
