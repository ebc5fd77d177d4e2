// PeriodicTimer's policy arithmetic on a ManualClock: no test here depends on how fast the
// machine is. Times are in ns with a 1000 ns period so the expected numbers read directly.

#include <gtest/gtest.h>

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "nanoloop/daemon/rt/loop_timing.hpp"
#include "nanoloop/daemon/rt/manual_clock.hpp"
#include "nanoloop/daemon/rt/periodic_timer.hpp"

namespace nanoloop::daemon::rt {
namespace {

constexpr std::int64_t kP = 1000;  // period

using Timer = PeriodicTimer<ManualClock>;

static_assert(noexcept(std::declval<Timer&>().wait()));
static_assert(noexcept(std::declval<PeriodicTimer<>&>().wait()));
static_assert(TimerClock<MonotonicClock>);

Timer make_timer(ManualTime& t, OverrunPolicy policy, WaitMode mode = WaitMode::kSleep,
                 std::int64_t spin_ns = 0) {
  return Timer({.period_ns = kP, .wait = mode, .spin_ns = spin_ns, .overrun = policy},
               ManualClock(t));
}

TEST(PeriodicTimer, OnTimeCyclesFollowTheAbsoluteTimeline) {
  ManualTime t;
  t.wake_latency_ns = 17;  // the kernel wakes us 17 ns late every time
  Timer timer = make_timer(t, OverrunPolicy::kCatchUp);
  timer.start_at(1000);
  for (std::uint64_t k = 0; k < 5; ++k) {
    const Cycle c = timer.wait();
    SCOPED_TRACE(k);
    EXPECT_EQ(c.index, k);
    EXPECT_EQ(c.deadline_ns, 1000 + static_cast<std::int64_t>(k) * kP);  // no drift from latency
    EXPECT_EQ(c.wake_ns, c.deadline_ns + 17);
    EXPECT_EQ(c.wake_latency_ns, 17);
    EXPECT_EQ(c.first, k == 0);
    EXPECT_EQ(c.period_ns, k == 0 ? 0 : kP);
    EXPECT_EQ(c.prev_exec_ns, k == 0 ? 0 : 300);
    EXPECT_FALSE(c.overrun);
    EXPECT_EQ(c.consecutive_overruns, 0U);
    t.advance(300);  // the cycle's work
  }
  EXPECT_EQ(t.sleeps, 5U);
  EXPECT_EQ(timer.cycles(), 5U);
  EXPECT_EQ(timer.overruns(), 0U);
}

TEST(PeriodicTimer, StartPutsTheFirstDeadlineOnePeriodAhead) {
  ManualTime t;
  t.now_ns = 123'456;
  Timer timer = make_timer(t, OverrunPolicy::kCatchUp);
  timer.start();
  EXPECT_EQ(timer.next_deadline_ns(), 123'456 + kP);
  EXPECT_EQ(timer.wait().wake_ns, 123'456 + kP);
}

// A stall of 3.5 periods inside cycle 0 (deadline 1000, work until 4500). catch_up keeps the
// timeline: the cycles due at 2000, 3000 and 4000 run at once, back to back, then 5000 on time.
TEST(PeriodicTimer, CatchUpAfterA35PeriodStallRunsThreeCyclesBackToBack) {
  ManualTime t;
  Timer timer = make_timer(t, OverrunPolicy::kCatchUp);
  timer.start_at(1000);
  (void)timer.wait();
  t.advance(3 * kP + kP / 2);  // now 4500
  const std::uint64_t sleeps_before = t.sleeps;
  for (std::uint64_t k = 1; k <= 3; ++k) {
    const Cycle c = timer.wait();  // no work in the catch-up cycles
    SCOPED_TRACE(k);
    EXPECT_TRUE(c.overrun);
    EXPECT_EQ(c.index, k);
    EXPECT_EQ(c.deadline_ns, 1000 + static_cast<std::int64_t>(k) * kP);
    EXPECT_EQ(c.wake_ns, 4500);
    EXPECT_EQ(c.wake_latency_ns, 4500 - c.deadline_ns);  // 2500, 1500, 500
    EXPECT_EQ(c.consecutive_overruns, k);
    EXPECT_EQ(c.skipped, 0U);
  }
  EXPECT_EQ(t.sleeps, sleeps_before);  // back to back: no sleep
  const Cycle on_time = timer.wait();
  EXPECT_FALSE(on_time.overrun);
  EXPECT_EQ(on_time.index, 4U);
  EXPECT_EQ(on_time.deadline_ns, 5000);
  EXPECT_EQ(on_time.wake_latency_ns, 0);
  EXPECT_EQ(on_time.consecutive_overruns, 0U);
  EXPECT_EQ(t.sleeps, sleeps_before + 1);
  EXPECT_EQ(timer.overruns(), 3U);
  EXPECT_EQ(timer.skipped_periods(), 0U);
}

// The same stall under skip: the deadlines 2000, 3000, 4000 are jumped (3 skipped periods), the
// loop waits for 5000, which is still on the original grid.
TEST(PeriodicTimer, SkipAfterA35PeriodStallCountsThreeSkippedPeriods) {
  ManualTime t;
  Timer timer = make_timer(t, OverrunPolicy::kSkip);
  timer.start_at(1000);
  (void)timer.wait();
  t.advance(3 * kP + kP / 2);  // now 4500
  const Cycle c = timer.wait();
  EXPECT_TRUE(c.overrun);
  EXPECT_EQ(c.skipped, 3U);
  EXPECT_EQ(c.index, 4U);
  EXPECT_EQ(c.deadline_ns, 5000);
  EXPECT_EQ(c.wake_ns, 5000);
  EXPECT_EQ(c.wake_latency_ns, 0);
  EXPECT_EQ(c.consecutive_overruns, 3U);  // the periods it missed, as catch_up would count them
  EXPECT_EQ(timer.skipped_periods(), 3U);
  EXPECT_EQ(timer.overruns(), 1U);
  const Cycle next = timer.wait();
  EXPECT_FALSE(next.overrun);
  EXPECT_EQ(next.index, 5U);
  EXPECT_EQ(next.deadline_ns, 6000);
  EXPECT_EQ(next.skipped, 0U);
  EXPECT_EQ(next.consecutive_overruns, 0U);
}

// A stall ending exactly on a deadline: that deadline is on time (not skipped, not an overrun
// of its own), the ones before it are.
TEST(PeriodicTimer, SkipLandingExactlyOnADeadlineKeepsIt) {
  ManualTime t;
  Timer timer = make_timer(t, OverrunPolicy::kSkip);
  timer.start_at(1000);
  (void)timer.wait();
  t.advance(2 * kP);  // now 3000: the deadline 2000 passed, 3000 is now
  const Cycle c = timer.wait();
  EXPECT_EQ(c.skipped, 1U);
  EXPECT_EQ(c.deadline_ns, 3000);
  EXPECT_EQ(c.wake_latency_ns, 0);
}

// Work of 1.2 periods three times in a row, then short work: the counter climbs 1, 2, 3 and is
// back at 0 on the first on-time cycle; a later overrun starts again from 1.
TEST(PeriodicTimer, ConsecutiveOverrunCounterResetsOnAnOnTimeCycle) {
  for (const OverrunPolicy policy : {OverrunPolicy::kCatchUp, OverrunPolicy::kSkip}) {
    SCOPED_TRACE(policy == OverrunPolicy::kSkip ? "skip" : "catch_up");
    ManualTime t;
    Timer timer = make_timer(t, policy);
    timer.start_at(1000);
    (void)timer.wait();
    std::vector<std::uint64_t> seen;
    const std::vector<std::int64_t> work = {1200, 1200, 1200, 100, 100, 100, 1200, 100};
    for (const std::int64_t w : work) {
      t.advance(w);
      const Cycle c = timer.wait();
      seen.push_back(c.consecutive_overruns);
      // The published copy matches what the cycle reports.
      EXPECT_EQ(timer.consecutive_overruns(), c.consecutive_overruns);
    }
    // The same missed periods under either policy. catch_up: late by 200, 400, 600; the 100-ns
    // cycles then catch up (wait() at 4700 + 100 = 4800 for the 5000 deadline is on time). skip:
    // each 1200-ns cycle jumps one deadline and lands on the grid, one period missed each.
    EXPECT_EQ(seen, (std::vector<std::uint64_t>{1, 2, 3, 0, 0, 0, 1, 0}));
    if (policy == OverrunPolicy::kSkip) {
      EXPECT_EQ(timer.skipped_periods(), 4U);
    }
    EXPECT_EQ(timer.overruns(), 4U);
  }
}

// How the caller trips the safe state: on the cycle where the counter reaches N, not before.
TEST(PeriodicTimer, TripAfterNConsecutiveOverrunsHappensOnTheNthLateCycle) {
  constexpr std::uint32_t kTripAfter = 5;
  ManualTime t;
  Timer timer = make_timer(t, OverrunPolicy::kSkip);
  timer.start_at(1000);
  int tripped_at = -1;
  for (int k = 0; k < 20 && tripped_at < 0; ++k) {
    const Cycle c = timer.wait();
    if (c.consecutive_overruns >= kTripAfter) tripped_at = k;
    t.advance(k >= 3 ? 1500 : 200);  // cycles 3, 4, ... overrun
  }
  EXPECT_EQ(tripped_at, 3 + static_cast<int>(kTripAfter));  // waits after cycles 3..7 are late
}

TEST(PeriodicTimer, HybridSleepsUntilSpinStartThenSpinsToTheDeadline) {
  ManualTime t;
  t.tick_ns = 10;  // each clock read advances 10 ns: what a spin loop sees
  Timer timer = make_timer(t, OverrunPolicy::kCatchUp, WaitMode::kHybrid, 300);
  timer.start_at(1000);
  const std::uint64_t reads_before = t.reads;
  const Cycle c = timer.wait();
  EXPECT_EQ(t.sleeps, 1U);
  EXPECT_EQ(t.last_sleep_target_ns, 700);  // deadline - spin
  EXPECT_EQ(c.wake_ns, 1000);              // the first read at or past the deadline
  EXPECT_EQ(c.wake_latency_ns, 0);
  // One read on entry, then reads at 700, 710, ..., 1000: 31 of them.
  EXPECT_EQ(t.reads - reads_before, 1U + 31U);
}

TEST(PeriodicTimer, HybridWakingPastTheDeadlineDoesNotSpin) {
  ManualTime t;
  t.wake_latency_ns = 450;  // the sleep overshoots the 300 ns spin window
  Timer timer = make_timer(t, OverrunPolicy::kCatchUp, WaitMode::kHybrid, 300);
  timer.start_at(1000);
  const std::uint64_t reads_before = t.reads;
  const Cycle c = timer.wait();
  EXPECT_EQ(c.wake_latency_ns, 150);      // 700 + 450 - 1000
  EXPECT_EQ(t.reads - reads_before, 2U);  // entry, and one read after the sleep
}

TEST(PeriodicTimer, HybridCalledInsideTheSpinWindowDoesNotSleep) {
  ManualTime t;
  t.now_ns = 800;
  t.tick_ns = 50;
  Timer timer = make_timer(t, OverrunPolicy::kCatchUp, WaitMode::kHybrid, 300);
  timer.start_at(1000);
  const Cycle c = timer.wait();
  EXPECT_EQ(t.sleeps, 0U);
  EXPECT_EQ(c.wake_ns, 1000);
}

TEST(PeriodicTimer, RejectsAPeriodOrSpinThatCannotWork) {
  ManualTime t;
  const auto message = [&](const TimerConfig& cfg) -> std::string {
    try {
      Timer timer(cfg, ManualClock(t));
    } catch (const std::invalid_argument& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_NE(message({.period_ns = 0}).find("period_ns must be > 0, got 0"), std::string::npos);
  EXPECT_NE(message({.period_ns = 1000, .wait = WaitMode::kHybrid, .spin_ns = 0})
                .find("spin_ns must be in (0, period_ns = 1000], got 0"),
            std::string::npos);
  EXPECT_NE(message({.period_ns = 1000, .wait = WaitMode::kHybrid, .spin_ns = 1001}).find("1001"),
            std::string::npos);
  EXPECT_EQ(message({.period_ns = 1000, .wait = WaitMode::kSleep, .spin_ns = 0}), "");
}

TEST(LoopTiming, RecordsLatencyEveryCycleAndPeriodFromTheSecond) {
  ManualTime t;
  t.wake_latency_ns = 25;
  Timer timer = make_timer(t, OverrunPolicy::kCatchUp);
  LoopTiming stats;
  timer.start_at(1000);
  for (int k = 0; k < 10; ++k) {
    const Cycle c = timer.wait();
    stats.record_wake(c);
    t.advance(400);
    stats.record_exec(timer.clock().now_ns() - c.wake_ns);
  }
  EXPECT_EQ(stats.wake_latency.count(), 10U);
  EXPECT_EQ(stats.wake_latency.max(), 25U);
  EXPECT_EQ(stats.period.count(), 9U);
  EXPECT_EQ(stats.period.min(), static_cast<std::uint64_t>(kP));
  EXPECT_EQ(stats.exec_time.max(), 400U);
}

// The real clock: only orderings, never durations (the machine may be loaded).
TEST(PeriodicTimer, MonotonicClockNeverWakesBeforeTheDeadline) {
  for (const WaitMode mode : {WaitMode::kSleep, WaitMode::kHybrid}) {
    PeriodicTimer<> timer({.period_ns = 200'000, .wait = mode, .spin_ns = 50'000});
    timer.start();
    std::int64_t last_deadline = 0;
    for (int k = 0; k < 50; ++k) {
      const Cycle c = timer.wait();
      EXPECT_GE(c.wake_latency_ns, 0);
      EXPECT_GT(c.deadline_ns, last_deadline);
      last_deadline = c.deadline_ns;
    }
    EXPECT_EQ(timer.cycles(), 50U);
  }
}

}  // namespace
}  // namespace nanoloop::daemon::rt
