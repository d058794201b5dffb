#include "core/version.hpp"

#include "backends/backend.hpp"
#include "culm/config.hpp"
#include "culm_git_hash.hpp"

namespace culm {
const char* git_hash() { return CULM_GIT_HASH; }
std::string version_string() {
  return std::string(CULM_VERSION) + " (git " + CULM_GIT_HASH + ", backend " + backend::name() + ")";
}
}  // namespace culm
