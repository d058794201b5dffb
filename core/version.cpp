#include "core/version.hpp"

#include "backends/backend.hpp"
#include "backends/pack.hpp"
#include "culm/config.hpp"
#include "culm_git_hash.hpp"

namespace culm {
const char* git_hash() { return CULM_GIT_HASH; }
std::string version_string() {
  // the kernels' SIMD lanes as this run takes them (backends/pack.hpp)
  const int built = math::kLanes, run = math::dispatch_lanes();
  std::string lanes = std::to_string(run) + " lanes";
  switch (math::dispatch_path()) {
    case math::DispatchPath::Avx2: lanes += " (AVX2 copy"; break;
    case math::DispatchPath::Avx2Wide: lanes += " (AVX2 copy, AVX-512 registers in bonds and finish"; break;
    case math::DispatchPath::Avx512: lanes += " (AVX-512 copy of bonds, capsule pairs and capsules' final pass; AVX2 elsewhere"; break;
    default: break;
  }
  if (run != built) lanes += "; built for " + std::to_string(built) + ")";
  return std::string(CULM_VERSION) + " (git " + CULM_GIT_HASH + ", backend " + backend::name() + ", " + lanes + ")";
}
}  // namespace culm
