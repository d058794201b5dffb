#include "calib/measured.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include "calib/sweep.hpp"
#include "calib/sweep_deck.hpp"
#include "core/curve.hpp"

namespace culm::calib {

namespace fs = std::filesystem;

std::pair<std::vector<double>, std::vector<double>> read_curve_csv(const fs::path& file) {
  std::ifstream in(file);
  if (!in) throw DeckError(file.string() + ": cannot read the measured curve");
  auto split = [](const std::string& line) {
    std::vector<std::string> c;
    std::stringstream ss(line);
    for (std::string f; std::getline(ss, f, ',');) {
      f.erase(0, f.find_first_not_of(" \t\r\""));
      f.erase(f.find_last_not_of(" \t\r\"") + 1);
      c.push_back(f);
    }
    return c;
  };
  std::string line;
  int n = 0;
  long iw = -1, jf = -1;
  std::pair<std::vector<double>, std::vector<double>> curve;
  while (std::getline(in, line)) {
    ++n;
    if (line.find_first_not_of(" \t\r") == std::string::npos || line[0] == '#') continue;
    const auto c = split(line);
    const std::string at = file.string() + ":" + std::to_string(n) + ": ";
    if (iw < 0) {
      iw = std::find(c.begin(), c.end(), "deflection_mm") - c.begin();
      jf = std::find(c.begin(), c.end(), "force_N") - c.begin();
      if (iw == static_cast<long>(c.size()) || jf == static_cast<long>(c.size()))
        throw DeckError(at + "expected a header with the columns deflection_mm and force_N, got '" + line + "'");
      continue;
    }
    double v[2];
    const long col[2] = {iw, jf};
    for (int k = 0; k < 2; ++k) {
      const auto i = static_cast<std::size_t>(col[k]);
      char* end = nullptr;
      v[k] = i < c.size() ? std::strtod(c[i].c_str(), &end) : NAN;
      if (i >= c.size() || end == c[i].c_str() || *end != '\0' || !std::isfinite(v[k]))
        throw DeckError(at + "expected a number in column " + (k ? "force_N" : "deflection_mm") + ", got '" +
                        (i < c.size() ? c[i] : std::string()) + "'");
    }
    if (!curve.first.empty() && !(v[0] > curve.first.back()))
      throw DeckError(at + "expected deflections that increase from line to line, got " + c[static_cast<std::size_t>(iw)] +
                      " after " + num_text(curve.first.back()));
    curve.first.push_back(v[0]);
    curve.second.push_back(v[1]);
  }
  if (curve.first.size() < 2) throw DeckError(file.string() + ": expected two samples of the curve at least");
  return curve;
}

MeasuredCurves mean_curves(const std::vector<fs::path>& files, double grid_mm) {
  MeasuredCurves m;
  m.files = files;
  std::vector<std::pair<std::vector<double>, std::vector<double>>> curves;
  double from = -INFINITY, to = INFINITY;
  for (const auto& f : files) {
    curves.push_back(read_curve_csv(f));
    from = std::max(from, curves.back().first.front());
    to = std::min(to, curves.back().first.back());
  }
  if (!(to > from))
    throw DeckError(files.front().string() + ": the measured curves have no common deflection range (from " +
                    num_text(from) + " mm to " + num_text(to) + " mm)");
  const auto steps = static_cast<long>(std::floor((to - from) / grid_mm * (1 + 1e-12)));
  for (long k = 0; k <= steps; ++k) {
    const double x = from + static_cast<double>(k) * grid_mm;
    double s = 0, ss = 0;
    for (const auto& c : curves) s += curve_value_at(c.first, c.second, x);
    const double mean = s / static_cast<double>(curves.size());
    for (const auto& c : curves) {
      const double d = curve_value_at(c.first, c.second, x) - mean;
      ss += d * d;
    }
    m.deflection_mm.push_back(x);
    m.mean_N.push_back(mean);
    m.sd_N.push_back(curves.size() > 1 ? std::sqrt(ss / static_cast<double>(curves.size() - 1)) : NAN);
  }
  return m;
}

double curve_rmse(const MeasuredCurves& sim, const MeasuredCurves& m) {
  const auto& x = sim.deflection_mm;
  double s = 0;
  int n = 0;
  for (std::size_t i = 0; i < m.deflection_mm.size(); ++i) {
    const double d = m.deflection_mm[i];
    if (x.empty() || d < x.front() || d > x.back()) continue;
    const std::size_t k = static_cast<std::size_t>(std::upper_bound(x.begin(), x.end(), d) - x.begin());
    const std::size_t b = std::min(std::max<std::size_t>(k, 1), x.size() - 1);
    const double f = x.size() == 1 ? sim.mean_N[0]
                                   : sim.mean_N[b - 1] + (sim.mean_N[b] - sim.mean_N[b - 1]) * (d - x[b - 1]) /
                                                             (x[b] - x[b - 1]);
    s += (f - m.mean_N[i]) * (f - m.mean_N[i]);
    ++n;
  }
  return n ? std::sqrt(s / n) : std::numeric_limits<double>::quiet_NaN();
}

std::string measured_csv(const MeasuredCurves& m) {
  std::ostringstream os;
  os << "deflection_mm,force_N,sd_N,curves\n";
  for (std::size_t k = 0; k < m.deflection_mm.size(); ++k)
    os << num_text(m.deflection_mm[k]) << "," << num_text(m.mean_N[k]) << "," << num_text(m.sd_N[k]) << ","
       << m.files.size() << "\n";
  return os.str();
}

bool read_measured(Section& root, const Toml& root_raw, const fs::path& deck_dir, const Protocol& p,
                   MeasuredCurves& out) {
  if (!root.has("measured")) return false;
  Section s = root.sub("measured");
  s.accept("files", "strings");
  const Toml* table = raw_at(root_raw, "measured");
  const Toml* v = table ? raw_at(*table, "files") : nullptr;
  const char* expect = "expected an array of CSV file names (columns deflection_mm, force_N)";
  if (!v || !v->is_array() || v->as_array().empty()) s.fail("files", std::string(expect) + (v ? ", got " + show(*v) : ""));
  std::vector<fs::path> files;
  for (const auto& e : v->as_array()) {
    if (!e.is_string()) s.fail("files", std::string(expect) + ", got " + show(*v));
    const fs::path f = e.as_string().str;
    files.push_back(f.is_absolute() ? f : deck_dir / f);
  }
  const double grid = s.number("grid_mm", 0.05, Range::positive());
  s.done();
  if (p.reference_curve({0, 1}, {0, 0}).empty())
    root.fail("measured", "the protocol '" + p.name() + "' has no curve to compare with a measured one");
  out = mean_curves(files, grid);
  return true;
}

}  // namespace culm::calib
