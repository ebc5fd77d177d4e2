#pragma once
// How the RT thread is set up and paced (the config's loop.realtime section, as plain data).

#include "nanoloop/daemon/rt/periodic_timer.hpp"

namespace nanoloop::daemon::rt {

struct RealtimeConfig {
  int priority = 80;                  ///< SCHED_FIFO priority, 1..99
  int cpu = -1;                       ///< CPU to pin the RT thread to; -1: do not pin
  WaitMode wait = WaitMode::kHybrid;  ///< hybrid with spin_us 0 is read as sleep
  double spin_us =
      20.0;  ///< hybrid: spin this long before each deadline (default: at most a period)
  bool best_effort = false;  ///< without SCHED_FIFO/mlockall: false refuses to start
  OverrunPolicy overrun_policy = OverrunPolicy::kCatchUp;
  int max_consecutive_overruns = 10;  ///< this many in a row trip the safe state
};

}  // namespace nanoloop::daemon::rt
