// How culm's OpenMP threads wait (cli/main.cpp, backends/omp_env.c): passive, with a
// spin of 1000, set before libgomp reads its environment, so that the program need not
// start itself again; the user's own setting wins; and where the early setting did not
// take, the restart still sets it. libgomp shows what it read (OMP_DISPLAY_ENV), once per
// start of the program.
#include <catch2/catch.hpp>

#include <string>

#include "culm/config.hpp"
#include "test_helpers.hpp"

#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
namespace T = culm::test;

namespace {
int count(const std::string& text, const std::string& what) {
  int n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}
/// culm --version with a clean OpenMP environment plus `env`, libgomp showing what it read.
T::CommandResult version_with(const std::string& env) {
  return T::run_command("env -u OMP_WAIT_POLICY -u GOMP_SPINCOUNT -u OMP_MAX_TASK_PRIORITY -u CULM_NO_REEXEC "
                        "OMP_DISPLAY_ENV=verbose " +
                        env + " " + T::quote(CULM_BINARY) + " --version");
}
const char* kBegin = "OPENMP DISPLAY ENVIRONMENT BEGIN";
}  // namespace

TEST_CASE("OpenMP wait policy: passive with GOMP_SPINCOUNT 1000 from the first start, the user's choice kept, "
          "the restart where the early setting did not take",
          "[cli]") {
  SECTION("nothing set: libgomp reads passive and 1000, and the program starts once") {
    const T::CommandResult r = version_with("");
    INFO(r.output);
    CHECK(r.exit_code == 0);
    CHECK(count(r.output, kBegin) == 1);
    CHECK(r.output.find("OMP_WAIT_POLICY = 'PASSIVE'") != std::string::npos);
    CHECK(r.output.find("GOMP_SPINCOUNT = '1000'") != std::string::npos);
  }
  SECTION("the user's OMP_WAIT_POLICY = active is what libgomp reads, no restart") {
    const T::CommandResult r = version_with("OMP_WAIT_POLICY=active");
    INFO(r.output);
    CHECK(r.exit_code == 0);
    CHECK(count(r.output, kBegin) == 1);
    CHECK(r.output.find("OMP_WAIT_POLICY = 'ACTIVE'") != std::string::npos);
    CHECK(r.output.find("GOMP_SPINCOUNT = '1000'") == std::string::npos);
  }
  SECTION("the early setting skipped (the sentinel variable already set): one restart with passive and 1000") {
    const T::CommandResult r = version_with("OMP_MAX_TASK_PRIORITY=3");
    INFO(r.output);
    CHECK(r.exit_code == 0);
    CHECK(count(r.output, kBegin) == 2);
    const std::string second = r.output.substr(r.output.rfind(kBegin));
    CHECK(second.find("OMP_WAIT_POLICY = 'PASSIVE'") != std::string::npos);
    CHECK(second.find("GOMP_SPINCOUNT = '1000'") != std::string::npos);
  }
}
#endif
