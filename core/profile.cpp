#include "core/profile.hpp"

#include <stdexcept>

namespace culm {

namespace {
// name, summary, bonded_contacts, bonded_rolling_friction, moment_feedback, damping,
// contact_radius_factor, bond_point, disk_radius, range, stress
const ModelProfile kProfiles[] = {
    {"culm-1", "culm's model before docs/fidelity.md: Hertz-Mindlin overlaid on bonded pairs, body-fixed anchors",
     true, true, true, 0.0, 1.1, "anchors", "cap", "unlimited", "potyondy-cundall"},
    {"edem", "culm-1 with EDEM's bond range: a bond acts only while the contact radii of its elements overlap",
     true, true, true, 0.0, 1.1, "anchors", "cap", "contact-radius", "potyondy-cundall"},
};
}  // namespace

const char* const kDefaultProfile = "culm-1";

const ModelProfile& model_profile(const std::string& name) {
  for (const ModelProfile& p : kProfiles)
    if (name == p.name) return p;
  throw std::invalid_argument("no model profile named '" + name + "'");
}

std::vector<std::string> profile_names() {
  std::vector<std::string> n{kDefaultProfile};
  for (const ModelProfile& p : kProfiles)
    if (n.front() != p.name) n.emplace_back(p.name);
  return n;
}

}  // namespace culm
