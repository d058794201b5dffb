#pragma once
/// \file profile.hpp
/// Named model profiles (docs/fidelity.md): each fixes the defaults of the [bonds] keys that
/// choose among the bond model's alternatives where EDEM's behaviour is not documented. A
/// deck selects one with `[model] profile = "NAME"`; a [bonds] key it sets itself overrides
/// the profile's value. "culm-1" is culm's model before the investigation of
/// docs/fidelity.md: a deck that names it gives the results it gave then. "edem" is the
/// alternative that reproduces the paper's node screening best (docs/fidelity.md 6).
#include <string>
#include <vector>

namespace culm {

struct ModelProfile {
  const char* name;
  const char* summary;                 ///< what it is, in one line
  bool bonded_contacts;                ///< [bonds] bonded_contacts
  bool bonded_rolling_friction;        ///< [bonds] bonded_rolling_friction
  bool moment_feedback;                ///< [bonds] moment_feedback
  double damping;                      ///< [bonds] damping
  double contact_radius_factor;        ///< [bonds] contact_radius_factor
  const char* bond_point;              ///< [bonds] bond_point: "anchors", "centres", "closest"
  const char* disk_radius;             ///< [bonds] disk_radius: "cap", "contact"
  const char* range;                   ///< [bonds] range: "unlimited", "contact-radius"
  const char* stress;                  ///< [bonds] stress: "potyondy-cundall", "printed", "forces"
};

/// The profile a deck without [model] profile takes.
extern const char* const kDefaultProfile;

/// The profile of that name (std::invalid_argument if there is none).
const ModelProfile& model_profile(const std::string& name);

/// The names of the profiles, the default first.
std::vector<std::string> profile_names();

}  // namespace culm
