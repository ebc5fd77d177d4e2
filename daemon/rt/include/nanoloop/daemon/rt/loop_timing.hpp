#pragma once
// The three histograms the RT loop keeps (README "Design"): wake-up latency, execution time,
// period, fed from PeriodicTimer's Cycle. One writer (the RT thread), readers anywhere: see
// histogram.hpp.

#include <cstdint>

#include "nanoloop/daemon/rt/histogram.hpp"
#include "nanoloop/daemon/rt/periodic_timer.hpp"

namespace nanoloop::daemon::rt {

struct LoopTiming {
  Histogram wake_latency;  ///< now - planned deadline, per cycle
  Histogram exec_time;     ///< the caller's work per cycle
  Histogram period;        ///< wake - previous wake (not recorded for the first cycle)

  /// Right after wait(): wake latency, and the period from the second cycle on.
  void record_wake(const Cycle& c) noexcept {
    wake_latency.record(c.wake_latency_ns);
    if (!c.first) period.record(c.period_ns);
  }
  /// At the end of the cycle's work (exec_ns = clock now - c.wake_ns), or with c.prev_exec_ns.
  void record_exec(std::int64_t exec_ns) noexcept { exec_time.record(exec_ns); }

  void reset() noexcept {
    wake_latency.reset();
    exec_time.reset();
    period.reset();
  }
};

}  // namespace nanoloop::daemon::rt
