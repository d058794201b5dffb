#include "calib/objective.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>

#include "calib/sweep.hpp"

namespace culm::calib {

namespace {
constexpr double nan_v = std::numeric_limits<double>::quiet_NaN();
}

double Objective::value(const std::vector<double>& y) const {
  if (y.size() != terms.size() || terms.empty()) return nan_v;
  double s = 0, w = 0;
  for (std::size_t i = 0; i < terms.size(); ++i) {
    const ObjectiveTerm& t = terms[i];
    if (!std::isfinite(y[i]) || !std::isfinite(t.target)) return nan_v;
    const double d = (y[i] - t.target) / t.tolerance;
    s += t.weight * d * d;
    w += t.weight;
  }
  return s / w;
}

std::vector<double> Objective::responses(const JobResult& r) const {
  std::vector<double> y;
  for (const auto& t : terms) y.push_back(response_of(r, t.response.value));
  return y;
}

double Objective::value(const JobResult& r) const { return value(responses(r)); }

bool Objective::met(const std::vector<double>& means) const {
  if (means.size() != terms.size() || terms.empty()) return false;
  for (std::size_t i = 0; i < terms.size(); ++i)
    if (!(std::abs(means[i] - terms[i].target) <= terms[i].tolerance)) return false;
  return true;
}

void add_objective(const Objective& o, JobResult& r) { r.values[objective_value_name()] = o.value(r); }

std::vector<double> mean_responses(const Objective& o, const std::vector<JobResult>& runs) {
  std::vector<double> m;
  for (const auto& t : o.terms) {
    double s = 0;
    int n = 0;
    for (const auto& r : runs) {
      const double v = response_of(r, t.response.value);
      if (std::isfinite(v)) {
        s += v;
        ++n;
      }
    }
    m.push_back(n ? s / n : nan_v);
  }
  return m;
}

Objective read_objective(Section& parent, const Protocol& p, bool allow_missing_target) {
  Objective o;
  std::set<std::string> seen;
  for (Section& s : parent.tables("objective")) {
    ObjectiveTerm t;
    t.ref = s.where("response");
    const std::string name = s.text("response");
    const auto names = response_names(p);
    if (std::find(names.begin(), names.end(), name) == names.end()) {
      std::string list;
      for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
      s.fail("response", "expected one of " + list + ", got \"" + name + "\"");
    }
    t.response = response_named(p, name);
    if (!seen.insert(t.response.name).second) s.fail("response", "'" + t.response.name + "' has a target already");
    if (s.has("target") || !allow_missing_target) t.target = s.number("target", Range::any());
    else {
      s.accept("target", "number", "the twin runs' mean");
      t.target = nan_v;
    }
    t.tolerance = s.number("tolerance", Range::positive());
    t.weight = s.number("weight", 1.0, Range::positive());
    s.done();
    o.terms.push_back(t);
  }
  return o;
}

}  // namespace culm::calib
