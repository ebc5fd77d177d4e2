#pragma once
// The RT thread of nanoloopd: LoopCore driven by the periodic timer, fed by a command ring,
// feeding a telemetry ring (README "Design": the real-time thread).
//
// In the RT thread, per cycle: timer.wait() (the clock and clock_nanosleep), drain the command
// ring, LoopCore::step() (the backend's read and write), push the telemetry record, push an
// AxisEvent for every axis whose state changed (trips with their detail), store the heartbeat, one
// more clock read for the execution time. Nothing else: no allocation, no lock, no log, no
// exception. Setup (scheduler, affinity, mlockall, prefault, cpu_dma_latency) runs on the thread
// before the loop and reports what it could not do; while it runs, another thread can see which
// step it is in and cancel it (launch(), setup_step(), cancel_setup()).

#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <thread>

#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/daemon/rt/alloc_counter.hpp"
#include "nanoloop/daemon/rt/histogram.hpp"
#include "nanoloop/daemon/rt/loop_timing.hpp"
#include "nanoloop/daemon/rt/page_faults.hpp"
#include "nanoloop/daemon/rt/periodic_timer.hpp"
#include "nanoloop/daemon/rt/realtime_config.hpp"
#include "nanoloop/daemon/rt/spsc_ring.hpp"
#include "nanoloop/daemon/rt/thread_setup.hpp"

namespace nanoloop::daemon {

inline constexpr std::size_t kCommandRingSize = 64;
inline constexpr std::size_t kTelemetryRingSize = 8192;  ///< 164 ms at 50 kHz

inline constexpr std::size_t kEventRingSize = 256;

/// A change of an axis's state as the RT thread saw it, with what a trip saw: plain data, pushed
/// into a ring of its own (not the telemetry ring, which drops under load) for the supervisor to
/// log. The RT thread only copies it.
struct AxisEvent {
  std::uint64_t cycle = 0;  ///< counted from 0: loop time t_s = cycle x period
  double t_s = 0.0;
  std::uint8_t axis = 0;
  AxisState from = AxisState::kDisabled;
  AxisState to = AxisState::kDisabled;
  std::uint64_t command_id = 0;  ///< the last command applied up to this cycle (0: none)
  TripDetail trip{};             ///< to == kFault: what the trip saw
};

using CommandRing = rt::SpscRing<Command, kCommandRingSize>;
using TelemetryRing = rt::SpscRing<CycleRecord, kTelemetryRingSize>;
using EventRing = rt::SpscRing<AxisEvent, kEventRingSize>;

/// Everything the RT loop runs: the loop core's axes and the real-time setup (plain data; the
/// service makes it from the config: {loop_setup(config), config.realtime}).
struct RtSetup {
  LoopSetup loop;
  rt::RealtimeConfig realtime;
};

/// Counters and timing, readable from any thread while the loop runs.
struct RtStats {
  std::uint64_t cycles = 0;
  std::uint64_t overruns = 0;
  std::uint64_t skipped_periods = 0;
  std::uint64_t telemetry_dropped = 0;
  std::uint64_t commands_dropped = 0;
  std::uint64_t events_dropped = 0;  ///< axis events the event ring had no room for
  LoopCounters loop{};
  rt::LatencySummary wake_latency, exec_time, period;
  double rate_hz = 0.0;
  std::string setup;                 ///< what the RT setup did, one line per step
  bool realtime = false;             ///< SCHED_FIFO and mlockall both in effect
  rt::AllocCounts rt_allocations{};  ///< made on the RT thread inside the loop
  rt::FaultCounts rt_page_faults{};  ///< taken by the RT thread inside the loop (after warm-up)
};

class RtLoop {
 public:
  /// The backend must outlive the loop; it is opened here (throws std::runtime_error).
  RtLoop(const RtSetup& setup, hal::Backend& backend, LoopCore::Options options = {});
  ~RtLoop();
  RtLoop(const RtLoop&) = delete;
  RtLoop& operator=(const RtLoop&) = delete;

  /// How far the RT thread is: setting itself up, running its loop, or never to run it (its
  /// setup was refused, or cancelled).
  enum class Setup : int { kPending = 0, kRunning = 1, kRefused = -1, kCancelled = -2 };

  /// Spawns the RT thread and returns at once. The thread sets itself up (rt::apply_rt_setup;
  /// setup_step() says which step it is in) and then runs the loop, unless a real-time resource
  /// was not granted (any step, the CPU pin and cpu_dma_latency included) and the config says
  /// loop.realtime.without-privilege: refuse, or the setup was cancelled.
  void launch();
  /// launch(), then waits for the setup. Throws std::runtime_error (with the setup report) when
  /// it was refused.
  void start();
  [[nodiscard]] Setup setup() const noexcept {
    return static_cast<Setup>(setup_state_.load(std::memory_order_acquire));
  }
  /// The setup step running now (static text), nullptr when none is.
  [[nodiscard]] const char* setup_step() const noexcept {
    return progress_.step.load(std::memory_order_acquire);
  }
  /// What each setup step did, or why the setup refused; once setup() is no longer kPending.
  [[nodiscard]] const std::string& setup_report() const noexcept { return setup_report_; }
  /// Stops a setup in progress: no further step runs and the loop never starts, so no output
  /// is ever written. The thread is released (rt::release_thread) so that a busier real-time
  /// task on the loop's CPU cannot hold it there: the step running ends, and join() returns.
  void cancel_setup();
  /// join() with a time limit; false if the thread has not ended by then.
  [[nodiscard]] bool join_for(std::chrono::milliseconds timeout);
  /// Makes the RT thread an ordinary thread off its CPU (rt::release_thread): for a loop that a
  /// busier real-time task starves, so that it can still run its stop ramp and end.
  rt::SetupResult release();
  /// From the one command-producing thread. False when the ring is full (counted).
  bool push(const Command& c) noexcept;
  /// From the one telemetry-consuming thread.
  bool pop(CycleRecord& out) noexcept { return telemetry_->try_pop(out); }
  /// From the one event-consuming thread (nanoloopd's supervisor): state changes and trips.
  bool pop_event(AxisEvent& out) noexcept { return events_->try_pop(out); }
  /// Ramp to safe values, stop the loop; returns at once. join() waits.
  void request_stop() noexcept { stop_requested_.store(true, std::memory_order_relaxed); }
  void join();
  [[nodiscard]] bool running() const noexcept { return running_.load(std::memory_order_acquire); }
  [[nodiscard]] bool finished() const noexcept { return finished_.load(std::memory_order_acquire); }
  /// Advances once per cycle: the supervisor's proof of life.
  [[nodiscard]] std::uint64_t heartbeat() const noexcept {
    return heartbeat_.load(std::memory_order_relaxed);
  }
  [[nodiscard]] RtStats stats() const;
  /// The loop's timing histograms (one writer, the RT thread; any reader: histogram.hpp), for
  /// Status's bins, which must come from the same snapshot as its percentiles.
  [[nodiscard]] const rt::LoopTiming& timing() const noexcept { return *timing_; }
  /// Latest state of each axis (written by the RT thread every cycle, read without locks): only
  /// `cycle`, `axis_count` and per axis `state`, `cause`, the sample's reference, measurement and
  /// output, `excitation_engaged` and `excitation_starts`. Every other field (the feedforward
  /// ids and counts, the error, the counters) is zero here: read those from the telemetry
  /// records.
  [[nodiscard]] CycleRecord latest() const noexcept;
  [[nodiscard]] const RtSetup& rt_setup() const noexcept { return setup_; }
  /// The backend (its channel list is fixed once built: readable from any thread).
  [[nodiscard]] const hal::Backend& backend() const noexcept { return *backend_; }
  /// Test hook: the RT thread stops beating its heartbeat and spins (a stalled loop), to prove
  /// the watchdog stops. Never used by the service itself.
  void debug_stall() noexcept { stall_.store(true, std::memory_order_relaxed); }

 private:
  void thread_main();

  RtSetup setup_;
  hal::Backend* backend_;
  std::unique_ptr<LoopCore> core_;
  std::unique_ptr<CommandRing> commands_;
  std::unique_ptr<TelemetryRing> telemetry_;
  std::unique_ptr<EventRing> events_;
  std::unique_ptr<rt::LoopTiming> timing_;
  std::optional<rt::PeriodicTimer<>> timer_;  ///< made on the RT thread; counters read by stats()
  std::thread thread_;
  std::atomic<bool> stop_requested_{false};
  std::atomic<bool> stall_{false};
  std::atomic<bool> running_{false};
  std::atomic<bool> finished_{false};
  std::atomic<int> setup_state_{0};  // Setup: 0 pending, 1 running, -1 refused, -2 cancelled
  std::atomic<bool> exited_{false};  // thread_main has returned (whichever way)
  rt::SetupProgress progress_;
  std::atomic<std::uint64_t> heartbeat_{0};
  std::string setup_report_;  // written before setup_state_ is released
  bool realtime_ = false;
  std::atomic<std::uint64_t> rt_allocations_{0};
  std::atomic<std::uint64_t> rt_minor_faults_{0};
  std::atomic<std::uint64_t> rt_major_faults_{0};
  struct Latest;
  std::unique_ptr<Latest> latest_;
};

}  // namespace nanoloop::daemon
