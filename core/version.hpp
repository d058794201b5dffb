#pragma once
/// \file version.hpp
/// What this binary is: version, the git commit it was built from, backend.
#include <string>

namespace culm {
/// "0.1.0 (git 0123456789ab, backend openmp)"; the hash is taken at build time and ends in
/// "-dirty" when tracked files had uncommitted changes.
std::string version_string();
/// The git hash alone.
const char* git_hash();
}  // namespace culm
