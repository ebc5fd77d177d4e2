#pragma once
// The loop's clock: an absolute timeline of deadlines, a wait per cycle, and the overrun policy.
// The cyclictest method (rt-tests' cyclictest): deadline, sleep until it, latency = now - deadline,
// advance.
//
//   PeriodicTimer<> timer({.period_ns = 20'000, .wait = WaitMode::kHybrid, .spin_ns = 5'000});
//   timer.start();
//   while (running) {
//     const Cycle c = timer.wait();          // returns at (or after) the next deadline
//     stats.record_wake(c);
//     if (c.consecutive_overruns >= trip_after) trip_safe_state();
//     ... read, step, write ...
//     stats.exec_time.record(timer.clock().now_ns() - c.wake_ns);
//   }
//
// On the RT path wait() calls only Clock::now_ns and Clock::sleep_until_ns; with MonotonicClock
// that is clock_gettime (vDSO, no system call) and clock_nanosleep(TIMER_ABSTIME). The clock is a
// template parameter so tests drive the policy arithmetic with a ManualClock instead of time.
//
// Overrun: wait() is called after the deadline it is about to wait for (the previous cycle's
// work, or a stall, ran past it). Policies:
//   catch_up  keep the timeline; every cycle whose deadline has passed runs at once, back to back,
//             each one an overrun. A stall of 3.5 periods gives 3 late cycles, then on time.
//   skip      move the deadline forward by whole periods to the first one not yet passed and
//             wait for it; the periods jumped are counted in skipped. A 3.5-period stall gives
//             one overrun with skipped = 3, and the next cycle starts on the old timeline's grid.
// consecutive_overruns counts the periods missed in a row and returns to 0 on the first on-time
// cycle: one per late cycle under catch_up, the periods jumped under skip (a 50 ms freeze at
// 50 kHz is 2500, not 1). It is what "trip the safe state after N consecutive overruns" compares
// against, the same count under either policy.
//
// A deadline equal to now is on time (clock_nanosleep returns at once, latency 0).
//
// The period is a whole number of nanoseconds: 50 kHz is exact (20000 ns); 30 kHz as 33333 ns
// runs 10 ppm fast, less than a PC's crystal error.

#include <time.h>

#include <atomic>
#include <cerrno>
#include <concepts>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>

#include "nanoloop/daemon/rt/cache_line.hpp"

namespace nanoloop::daemon::rt {

/// CLOCK_MONOTONIC: never steps with NTP or settimeofday, which would make deadlines jump.
struct MonotonicClock {
  [[nodiscard]] std::int64_t now_ns() const noexcept {
    timespec ts{};
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return std::int64_t{ts.tv_sec} * 1'000'000'000 + ts.tv_nsec;
  }
  void sleep_until_ns(std::int64_t t_ns) const noexcept {
    timespec ts{};
    ts.tv_sec = static_cast<time_t>(t_ns / 1'000'000'000);
    ts.tv_nsec = static_cast<long>(t_ns % 1'000'000'000);
    // Absolute deadline: a signal interrupting the sleep just sleeps again to the same instant.
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
    }
  }
};

// What PeriodicTimer needs of a clock. (clang-format 14 mangles requires-expressions.)
// clang-format off
template <class C>
concept TimerClock = requires(C& c, std::int64_t t) {
  { c.now_ns() } noexcept -> std::same_as<std::int64_t>;
  { c.sleep_until_ns(t) } noexcept;
};
// clang-format on

enum class WaitMode : std::uint8_t {
  kSleep,   ///< clock_nanosleep to the deadline: costs no CPU, wakes as late as the kernel does
  kHybrid,  ///< kSleep to deadline - spin_ns, then spin on the clock: burns spin_ns of CPU a cycle
};
enum class OverrunPolicy : std::uint8_t { kCatchUp, kSkip };

struct TimerConfig {
  std::int64_t period_ns = 20'000;
  WaitMode wait = WaitMode::kSleep;
  std::int64_t spin_ns = 0;  ///< hybrid only: 0 < spin_ns <= period_ns
  OverrunPolicy overrun = OverrunPolicy::kCatchUp;
};

/// What wait() reports about the cycle it starts.
struct Cycle {
  std::uint64_t index = 0;       ///< position on the timeline: deadline = first + index * period
  std::int64_t deadline_ns = 0;  ///< planned start
  std::int64_t wake_ns = 0;      ///< actual start (the clock read after the wait)
  std::int64_t wake_latency_ns = 0;  ///< wake - deadline, the cyclictest figure
  std::int64_t period_ns = 0;        ///< wake - previous wake; 0 for the first cycle
  std::int64_t prev_exec_ns = 0;     ///< previous wake to this wait() call; 0 for the first cycle
  std::uint64_t skipped = 0;         ///< periods jumped before this cycle (skip policy)
  std::uint64_t consecutive_overruns = 0;  ///< periods missed in a row, this one included
  bool overrun = false;  ///< wait() was called after this cycle's (original) deadline
  bool first = false;    ///< the first cycle since start(): no period, no prev_exec
};

template <TimerClock Clock = MonotonicClock>
class PeriodicTimer {
 public:
  /// Throws std::invalid_argument for a period <= 0 or a hybrid spin outside (0, period].
  explicit PeriodicTimer(const TimerConfig& cfg, Clock clock = Clock{})
      : cfg_(cfg), clock_(std::move(clock)) {
    if (cfg_.period_ns <= 0)
      throw std::invalid_argument("timer period_ns must be > 0, got " +
                                  std::to_string(cfg_.period_ns));
    if (cfg_.wait == WaitMode::kHybrid && (cfg_.spin_ns <= 0 || cfg_.spin_ns > cfg_.period_ns))
      throw std::invalid_argument(
          "hybrid wait: spin_ns must be in (0, period_ns = " + std::to_string(cfg_.period_ns) +
          "], got " + std::to_string(cfg_.spin_ns));
  }

  /// The first wait() returns at now + period.
  void start() noexcept { start_at(clock_.now_ns() + cfg_.period_ns); }
  /// The first wait() returns at first_deadline_ns (at once if that has passed).
  void start_at(std::int64_t first_deadline_ns) noexcept {
    next_deadline_ = first_deadline_ns;
    next_index_ = 0;
    last_wake_ = 0;
    started_ = false;
    consecutive_ = 0;
    store(consecutive_overruns_, 0);
  }

  /// Waits for the next deadline according to the policy. RT-safe: no allocation, no lock, no
  /// system call but the clock's.
  [[nodiscard]] Cycle wait() noexcept {
    const std::int64_t entry = clock_.now_ns();
    Cycle c;
    c.first = !started_;
    if (started_) c.prev_exec_ns = entry - last_wake_;
    c.overrun = entry > next_deadline_;
    if (c.overrun) {
      if (cfg_.overrun == OverrunPolicy::kCatchUp) ++consecutive_;
      store(overruns_, overruns_.load(std::memory_order_relaxed) + 1);
      if (cfg_.overrun == OverrunPolicy::kSkip) {
        // First deadline on the grid that is not yet past.
        const std::int64_t behind = entry - next_deadline_;
        const auto k = static_cast<std::uint64_t>((behind + cfg_.period_ns - 1) / cfg_.period_ns);
        next_deadline_ += static_cast<std::int64_t>(k) * cfg_.period_ns;
        next_index_ += k;
        c.skipped = k;
        consecutive_ += k;
        store(skipped_, skipped_.load(std::memory_order_relaxed) + k);
      }
    } else {
      consecutive_ = 0;
    }

    std::int64_t wake = entry;
    if (entry < next_deadline_) {
      if (cfg_.wait == WaitMode::kHybrid) {
        const std::int64_t spin_from = next_deadline_ - cfg_.spin_ns;
        if (entry < spin_from) clock_.sleep_until_ns(spin_from);
        while ((wake = clock_.now_ns()) < next_deadline_) cpu_relax();
      } else {
        clock_.sleep_until_ns(next_deadline_);
        wake = clock_.now_ns();
      }
    }
    // else catch_up behind the timeline, or a deadline of exactly now: run at once.

    c.index = next_index_;
    c.deadline_ns = next_deadline_;
    c.wake_ns = wake;
    c.wake_latency_ns = wake - next_deadline_;
    if (started_) c.period_ns = wake - last_wake_;
    c.consecutive_overruns = consecutive_;
    last_wake_ = wake;
    started_ = true;
    next_deadline_ += cfg_.period_ns;
    ++next_index_;
    store(cycles_, cycles_.load(std::memory_order_relaxed) + 1);
    store(consecutive_overruns_, consecutive_);
    return c;
  }

  // Readable from any thread (relaxed: counters, not synchronization). cycles() is the RT
  // heartbeat a supervisor watches.
  [[nodiscard]] std::uint64_t cycles() const noexcept { return load(cycles_); }
  [[nodiscard]] std::uint64_t overruns() const noexcept { return load(overruns_); }
  [[nodiscard]] std::uint64_t skipped_periods() const noexcept { return load(skipped_); }
  [[nodiscard]] std::uint64_t consecutive_overruns() const noexcept {
    return load(consecutive_overruns_);
  }

  /// The deadline the next wait() will aim for (before any skip). RT thread only.
  [[nodiscard]] std::int64_t next_deadline_ns() const noexcept { return next_deadline_; }
  [[nodiscard]] const TimerConfig& config() const noexcept { return cfg_; }
  [[nodiscard]] Clock& clock() noexcept { return clock_; }

 private:
  static void store(std::atomic<std::uint64_t>& a, std::uint64_t v) noexcept {
    a.store(v, std::memory_order_relaxed);
  }
  static std::uint64_t load(const std::atomic<std::uint64_t>& a) noexcept {
    return a.load(std::memory_order_relaxed);
  }

  TimerConfig cfg_;
  Clock clock_;
  // RT thread's own state.
  std::int64_t next_deadline_ = 0;
  std::uint64_t next_index_ = 0;
  std::int64_t last_wake_ = 0;
  std::uint64_t consecutive_ = 0;
  bool started_ = false;
  // Published counters, on their own line so a reader does not disturb the state above.
  alignas(kCacheLineBytes) std::atomic<std::uint64_t> cycles_{0};
  std::atomic<std::uint64_t> overruns_{0};
  std::atomic<std::uint64_t> skipped_{0};
  std::atomic<std::uint64_t> consecutive_overruns_{0};
};

}  // namespace nanoloop::daemon::rt
