// Test entry point: initialises the execution backend around the Catch2 session.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>
#include "backends/backend.hpp"

int main(int argc, char* argv[]) {
  culm::backend::ScopeGuard guard(argc, argv);
  return Catch::Session().run(argc, argv);
}
