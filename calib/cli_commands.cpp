#include "calib/cli_commands.hpp"

#include <stdexcept>

namespace culm::calib {
int cmd_doe(Deck&, const std::string&, int, bool, bool) { throw std::runtime_error("culm doe: pending"); }
int cmd_calibrate(Deck&, const std::string&, int, bool, bool) { throw std::runtime_error("culm calibrate: pending"); }
}  // namespace culm::calib
