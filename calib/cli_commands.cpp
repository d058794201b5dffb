#include "calib/cli_commands.hpp"

#include <iostream>

#include "calib/calibrate.hpp"
#include "calib/doe.hpp"

namespace culm::calib {

int cmd_doe(Deck& deck, const std::string& out_dir, const SweepOptions& options, bool quiet, bool json) {
  int rc = 0;
  const Json j = run_doe(deck, out_dir, options, quiet, rc);
  std::cout.flush();
  if (json) std::cout << j.line() << "\n";
  return rc;
}

int cmd_calibrate(Deck& deck, const std::string& out_dir, const SweepOptions& options, bool quiet, bool json) {
  int rc = 0;
  const Json j = run_calibrate(deck, out_dir, options, quiet, rc);
  std::cout.flush();
  if (json) std::cout << j.line() << "\n";
  return rc;
}

bool is_sweep_deck(const Deck& deck) {
  return deck.find("base") != nullptr || deck.find("factors") != nullptr || deck.find("stages") != nullptr;
}

int cmd_check_sweep(Deck& deck, const std::string& out_dir, bool json, long seed, bool quiet) {
  // a calibrate deck has a target, stages, an objective, a twin or a refinement; a doe deck
  // has none of them
  bool calibrate = false;
  for (const char* k : {"target", "stages", "objective", "twin", "refine"}) calibrate = calibrate || deck.find(k) != nullptr;
  deck.set_value("dry_run", Toml(true));
  SweepOptions o;
  o.workers = 1;
  o.seed = seed;
  return calibrate ? cmd_calibrate(deck, out_dir, o, quiet, json) : cmd_doe(deck, out_dir, o, quiet, json);
}

}  // namespace culm::calib
