#pragma once
// nanoloopd's in-process command source (--run): a short script of lab actions, parsed and
// validated whole before the loop starts, then fed into the command ring by one thread.
//
//   arm [AXIS|all]                 arm, and wait until the axis runs (1 s at most)
//   disarm [AXIS|all]
//   reset [AXIS|all]               leave FAULT (back to DISABLED)
//   setpoint AXIS VALUE            range-checked here, slew-limited in the loop
//   move AXIS[,AXIS2] SPEC [for S] a trajectory (nanoloop simulate's SPEC); records it and
//                                  prints its metrics; S defaults to the move's duration + 50 ms
//   wait S
//   stop                           ramp outputs to their safe values and exit, like SIGTERM
//   debug-stall                    test only: the RT thread stops its heartbeat (proves that the
//                                  supervisor then stops the systemd watchdog pings)
// Actions are separated by ';' or new lines; '#' starts a comment.

#include <string>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/trajectory.hpp"

namespace nanoloop::daemon {

struct ScriptAction {
  enum class Kind { kArm, kDisarm, kReset, kSetpoint, kMove, kWait, kStop, kDebugStall };
  Kind kind = Kind::kWait;
  std::vector<std::size_t> axes;  ///< axis indices in the config
  double value = 0.0;             ///< setpoint value or wait seconds
  Trajectory trajectory{};
  double record_s = 0.0;  ///< move: how long to record
  std::string text;       ///< the action as written
};

/// Throws std::invalid_argument naming the action (its number and text) and the problem.
[[nodiscard]] std::vector<ScriptAction> parse_script(const std::string& text, const Config& config);

}  // namespace nanoloop::daemon
