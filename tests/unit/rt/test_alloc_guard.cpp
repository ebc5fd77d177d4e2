// The RT promise, proved: a loop built from the ring, the seqlock, the histograms and the timer
// runs 100000 cycles on its own thread (after mlockall and prefault) with zero heap allocations
// and zero page faults, while other threads feed and drain it. And the counter is shown to count,
// so a zero means something.

#include <gtest/gtest.h>
#include <sys/mman.h>
#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "nanoloop/daemon/rt/alloc_counter.hpp"
#include "nanoloop/daemon/rt/latest_value.hpp"
#include "nanoloop/daemon/rt/loop_timing.hpp"
#include "nanoloop/daemon/rt/manual_clock.hpp"
#include "nanoloop/daemon/rt/page_faults.hpp"
#include "nanoloop/daemon/rt/periodic_timer.hpp"
#include "nanoloop/daemon/rt/spsc_ring.hpp"
#include "nanoloop/daemon/rt/thread_setup.hpp"

namespace nanoloop::daemon::rt {
namespace {

TEST(AllocCounter, CountsNewAndDeleteOnThisThread) {
  ScopedAllocCount scope;
  auto* volatile p = new std::uint64_t(7);  // volatile: the pair may not be elided
  delete p;
  const AllocCounts c = scope.counts();
  EXPECT_EQ(c.allocations, 1U);
  EXPECT_EQ(c.frees, 1U);
  EXPECT_EQ(c.bytes, sizeof(std::uint64_t));
}

TEST(AllocCounter, CountsMallocStringsAndContainers) {
  ScopedAllocCount scope;
  void* volatile m = std::malloc(100);
  std::free(m);
  const std::string s(200, 'x');  // past the small-string buffer
  std::vector<int> v;
  v.push_back(1);
  const AllocCounts c = scope.counts();
  EXPECT_EQ(c.allocations, 3U);
  EXPECT_GE(c.bytes, 100U + 200U + sizeof(int));
  EXPECT_FALSE(s.empty());
}

TEST(AllocCounter, CountsOnlyTheEnabledThread) {
  std::atomic<int> stage{0};
  std::thread other([&] {
    while (stage.load() != 1) std::this_thread::yield();
    auto* volatile p = new std::vector<double>(1000);
    delete p;
    stage.store(2);
  });  // constructed (and its own allocation made) before counting starts
  AllocCounts seen_here{};
  {
    ScopedAllocCount scope;
    stage.store(1);
    while (stage.load() != 2) std::this_thread::yield();
    seen_here = scope.counts();
  }
  other.join();
  EXPECT_EQ(seen_here.allocations, 0U);
}

TEST(AllocCounter, DisabledOutsideAScopeAndRestoredAfterIt) {
  ThreadAllocCounter& c = this_thread_alloc_counter();
  EXPECT_FALSE(c.enabled.load());
  const AllocCounts before = c.read();
  auto* volatile p = new int(1);
  delete p;
  EXPECT_EQ(c.read().allocations, before.allocations);  // not counted: not enabled
  {
    ScopedAllocCount outer;
    { ScopedAllocCount inner; }
    EXPECT_TRUE(c.enabled.load());  // inner restored outer's state
  }
  EXPECT_FALSE(c.enabled.load());
  const std::uint64_t all = process_allocations();
  auto* volatile q = new int(2);
  delete q;
  EXPECT_GT(process_allocations(), all);  // the process-wide count always counts
}

// --- the loop -----------------------------------------------------------------------------

struct Command {
  std::uint64_t seq;
  double setpoint_m;
};
struct Telemetry {
  std::uint64_t cycle;
  double position_m;
  double output_v;
  std::int64_t wake_latency_ns;
};
struct Setpoint {
  double position_m;
  double gain;
};

struct LoopResult {
  RtSetupReport setup;
  AllocCounts allocs{};
  FaultCounts faults{};
  std::uint64_t cycles = 0;
  std::uint64_t commands = 0;
  double checksum = 0.0;
};

// Everything the loop touches, built before it starts (and allowed to allocate then).
struct Rig {
  SpscRing<Command, 256> commands;
  SpscRing<Telemetry, 4096> telemetry;
  LatestValue<Setpoint> setpoint{Setpoint{0.0, 1.0}};
  LoopTiming timing;
  ManualTime time;
};

// One RT-style loop: timer wait, commands in, seqlock read, a little maths, telemetry out,
// histograms. allocate_every > 0 makes it allocate on purpose (the negative control).
LoopResult run_loop(Rig& rig, int cycles, int allocate_every) {
  LoopResult out;
  // The non-RT side: a command source, a setpoint writer and a telemetry drain, running while
  // the loop runs. It starts first; the loop waits for its first commands before counting, so
  // the rings are exercised even if the scheduler then leaves the feeder waiting.
  std::atomic<bool> stop{false};
  std::thread feeder([&] {
    std::uint64_t seq = 0;
    while (!stop.load(std::memory_order_relaxed)) {
      rig.commands.try_push({seq, 1e-6 * static_cast<double>(seq)});
      rig.setpoint.store({1e-6 * static_cast<double>(seq % 1000), 1.0});
      ++seq;
      Telemetry t{};
      while (rig.telemetry.try_pop(t)) {
      }
      std::this_thread::yield();
    }
  });
  std::thread rt([&] {
    while (rig.commands.size_approx() < 16) std::this_thread::yield();
    out.setup =
        apply_rt_setup({.fifo_priority = 0,  // the fake clock never sleeps: stay SCHED_OTHER
                        .cpu = -1,
                        .lock_memory = true,
                        .stack_prefault_bytes = 256 * 1024,
                        .heap_prefault_bytes = 1024 * 1024});
    PeriodicTimer<ManualClock> timer({.period_ns = 20'000, .overrun = OverrunPolicy::kSkip},
                                     ManualClock(rig.time));
    rig.time.wake_latency_ns = 3'000;
    std::vector<int> sink;  // only used by the negative control
    double x = 0.0;
    const FaultCounts f0 = thread_page_faults();
    {
      ScopedAllocCount scope;
      timer.start();
      Setpoint sp{0.0, 1.0};
      for (int k = 0; k < cycles; ++k) {
        const Cycle c = timer.wait();
        rig.timing.record_wake(c);
        Command cmd{};
        while (rig.commands.try_pop(cmd)) {
          ++out.commands;
          x += 1e-9 * cmd.setpoint_m;
        }
        Setpoint fresh{};
        if (rig.setpoint.try_load(fresh)) sp = fresh;
        x += sp.gain * (sp.position_m - x) * 1e-3;
        rig.telemetry.try_push({c.index, x, 2.0 * x, c.wake_latency_ns});
        if (allocate_every > 0 && k % allocate_every == 0) sink.push_back(k);
        rig.time.advance(5'000 + (k % 7) * 1'000);  // the work: 5-11 us
        rig.timing.record_exec(timer.clock().now_ns() - c.wake_ns);
      }
      out.allocs = scope.counts();
    }
    out.faults = thread_page_faults() - f0;
    out.cycles = timer.cycles();
    out.checksum = x + static_cast<double>(sink.size());
  });
  rt.join();
  stop.store(true);
  feeder.join();
  munlockall();
  return out;
}

TEST(RtPromise, LoopOfRingSeqlockHistogramsAndTimerMakesNoAllocationAndNoFault) {
  auto rig = std::make_unique<Rig>();
  const LoopResult r = run_loop(*rig, 100'000, 0);
  if (r.setup.any_refused() && geteuid() != 0)
    GTEST_SKIP() << "not root, cannot lock memory:\n" << r.setup.problems();
  ASSERT_TRUE(r.setup.all_ok()) << r.setup.describe();
  EXPECT_EQ(r.cycles, 100'000U);
  EXPECT_EQ(r.allocs.allocations, 0U);
  EXPECT_EQ(r.allocs.frees, 0U);
  EXPECT_EQ(r.faults.major, 0U);
  EXPECT_EQ(r.faults.minor, 0U);
  EXPECT_EQ(rig->timing.wake_latency.count(), 100'000U);
  EXPECT_EQ(rig->timing.wake_latency.max(), 3'000U);
  EXPECT_GE(r.commands, 16U) << "the command ring was not exercised";
  std::printf("100000 cycles: %llu commands in, %llu telemetry dropped, %llu minor faults\n",
              static_cast<unsigned long long>(r.commands),
              static_cast<unsigned long long>(rig->telemetry.dropped()),
              static_cast<unsigned long long>(r.faults.minor));
}

TEST(RtPromise, TheSameLoopAllocatingOnPurposeIsCaught) {
  auto rig = std::make_unique<Rig>();
  const LoopResult r = run_loop(*rig, 100'000, 1000);
  // 100 push_backs: a vector grows geometrically, so only log2(100) + 1 = 8 of them allocate.
  EXPECT_EQ(r.allocs.allocations, 8U);
  EXPECT_EQ(r.allocs.frees, 7U);
}

}  // namespace
}  // namespace nanoloop::daemon::rt
