// Wake-up latency of the real PeriodicTimer, the cyclictest way: SCHED_FIFO thread pinned to a
// CPU, memory locked, /dev/cpu_dma_latency held at 0, an empty loop at the configured rate,
// latency = wake - deadline into a Histogram. Reported, not asserted (README "Design": testing).
//
//   bench_rt_latency [--seconds 5] [--rate-hz 50000] [--cpu 1] [--priority 80]
//                    [--mode sleep|hybrid|both] [--spin-us 15] [--policy skip|catch_up]
//
// Compare with: cyclictest -m -p 80 -i 20 -a 1 -l 250000 -q -h 200  (same interval and priority).
// A spinning (hybrid) FIFO thread that uses its whole CPU runs into RT throttling
// (kernel.sched_rt_runtime_us < period): the kernel stops it for the remainder of each second,
// which shows as wake latencies and periods of tens of milliseconds. The "stalls" line lists them.

#include <sys/utsname.h>
#include <unistd.h>

#include <array>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "nanoloop/daemon/rt/histogram.hpp"
#include "nanoloop/daemon/rt/page_faults.hpp"
#include "nanoloop/daemon/rt/periodic_timer.hpp"
#include "nanoloop/daemon/rt/thread_setup.hpp"

namespace rt = nanoloop::daemon::rt;

namespace {

struct Options {
  double seconds = 5.0;
  std::int64_t rate_hz = 50'000;
  int cpu = 1;
  int priority = 80;
  std::string mode = "both";
  double spin_us = 15.0;
  rt::OverrunPolicy policy = rt::OverrunPolicy::kSkip;
};

[[noreturn]] void usage(const char* why) {
  std::fprintf(stderr,
               "bench_rt_latency: %s\nusage: bench_rt_latency [--seconds S] [--rate-hz F] "
               "[--cpu N] [--priority P] [--mode sleep|hybrid|both] [--spin-us U] "
               "[--policy skip|catch_up]\n",
               why);
  std::exit(2);
}

Options parse(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc) usage(("missing value for " + a).c_str());
    const char* v = argv[++i];
    if (a == "--seconds") {
      o.seconds = std::atof(v);
    } else if (a == "--rate-hz") {
      o.rate_hz = std::atoll(v);
    } else if (a == "--cpu") {
      o.cpu = std::atoi(v);
    } else if (a == "--priority") {
      o.priority = std::atoi(v);
    } else if (a == "--mode") {
      o.mode = v;
    } else if (a == "--spin-us") {
      o.spin_us = std::atof(v);
    } else if (a == "--policy") {
      const std::string p = v;
      if (p == "skip") {
        o.policy = rt::OverrunPolicy::kSkip;
      } else if (p == "catch_up") {
        o.policy = rt::OverrunPolicy::kCatchUp;
      } else {
        usage("policy must be skip or catch_up");
      }
    } else {
      usage(("unknown option " + a).c_str());
    }
  }
  if (o.seconds <= 0 || o.rate_hz <= 0) usage("seconds and rate-hz must be > 0");
  if (o.mode != "sleep" && o.mode != "hybrid" && o.mode != "both") usage("bad --mode");
  return o;
}

std::string read_first_line(const char* path) {
  std::ifstream f(path);
  std::string s;
  std::getline(f, s);
  return s.empty() ? "?" : s;
}

struct Stall {
  double at_s;        // since the start of the run
  double latency_us;  // wake latency of the late cycle
};

struct RunResult {
  rt::RtSetupReport setup;
  std::unique_ptr<rt::Histogram> latency = std::make_unique<rt::Histogram>();
  std::unique_ptr<rt::Histogram> period = std::make_unique<rt::Histogram>();
  std::uint64_t cycles = 0;
  std::uint64_t overruns = 0;
  std::uint64_t skipped = 0;
  std::uint64_t max_consecutive = 0;  // what "trip after N consecutive overruns" would have seen
  std::array<Stall, 32> stalls{};
  std::size_t n_stalls = 0;
  std::uint64_t stalls_total = 0;
  rt::FaultCounts faults{};
};

constexpr std::int64_t kStallNs = 1'000'000;  // a wake-up 1 ms late: not jitter, a freeze

RunResult run(const Options& o, rt::WaitMode mode) {
  RunResult r;
  const std::int64_t period_ns = 1'000'000'000 / o.rate_hz;
  const auto cycles = static_cast<std::uint64_t>(o.seconds * static_cast<double>(o.rate_hz));
  std::thread t([&] {
    r.setup = rt::apply_rt_setup({.fifo_priority = o.priority,
                                  .cpu = o.cpu,
                                  .lock_memory = true,
                                  .stack_prefault_bytes = 256 * 1024,
                                  .heap_prefault_bytes = 1024 * 1024});
    rt::PeriodicTimer<> timer({.period_ns = period_ns,
                               .wait = mode,
                               .spin_ns = static_cast<std::int64_t>(o.spin_us * 1000.0),
                               .overrun = o.policy});
    const rt::FaultCounts f0 = rt::thread_page_faults();
    timer.start();
    const std::int64_t t0 = timer.next_deadline_ns();
    for (std::uint64_t k = 0; k < cycles; ++k) {
      const rt::Cycle c = timer.wait();
      r.latency->record(c.wake_latency_ns);
      if (!c.first) r.period->record(c.period_ns);
      if (c.consecutive_overruns > r.max_consecutive) r.max_consecutive = c.consecutive_overruns;
      if (c.wake_latency_ns >= kStallNs) {
        ++r.stalls_total;
        if (r.n_stalls < r.stalls.size())
          r.stalls[r.n_stalls++] = {static_cast<double>(c.deadline_ns - t0) * 1e-9,
                                    static_cast<double>(c.wake_latency_ns) * 1e-3};
      }
    }
    r.faults = rt::thread_page_faults() - f0;
    r.cycles = timer.cycles();
    r.overruns = timer.overruns();
    r.skipped = timer.skipped_periods();
  });
  t.join();
  return r;
}

void print(const Options& o, const char* name, const RunResult& r) {
  if (!r.setup.all_ok())
    std::printf("  setup problems (best effort):\n%s", r.setup.problems().c_str());
  const rt::LatencySummary s = r.latency->summary();
  const rt::LatencySummary p = r.period->summary();
  const auto us = [](std::uint64_t ns) { return static_cast<double>(ns) * 1e-3; };
  std::printf(
      "%-22s cycles %8llu  wake latency us: min %7.2f  p50 %7.2f  p99 %7.2f  "
      "p99.9 %8.2f  max %9.2f  mean %6.2f\n",
      name, static_cast<unsigned long long>(r.cycles), us(s.min_ns), us(s.p50_ns), us(s.p99_ns),
      us(s.p999_ns), us(s.max_ns), s.mean_ns * 1e-3);
  std::printf(
      "%-22s period us: min %7.2f  p50 %7.2f  p99 %7.2f  max %9.2f | overruns %llu "
      "(at most %llu missed in a row), skipped periods %llu, faults in loop %llu minor / %llu "
      "major\n",
      "", us(p.min_ns), us(p.p50_ns), us(p.p99_ns), us(p.max_ns),
      static_cast<unsigned long long>(r.overruns),
      static_cast<unsigned long long>(r.max_consecutive),
      static_cast<unsigned long long>(r.skipped), static_cast<unsigned long long>(r.faults.minor),
      static_cast<unsigned long long>(r.faults.major));
  std::printf("%-22s stalls >= 1 ms: %llu", "", static_cast<unsigned long long>(r.stalls_total));
  for (std::size_t i = 0; i < r.n_stalls; ++i)
    std::printf("%s %.3f s: %.0f us", i == 0 ? " (" : ",", r.stalls[i].at_s,
                r.stalls[i].latency_us);
  std::printf("%s\n", r.n_stalls > 0 ? ")" : "");
  (void)o;
}

}  // namespace

int main(int argc, char** argv) {
  const Options o = parse(argc, argv);
  utsname u{};
  uname(&u);
  std::printf("machine: %s %s %s, %ld CPUs online, sched_rt_runtime_us %s / period %s\n", u.sysname,
              u.release, u.version, sysconf(_SC_NPROCESSORS_ONLN),
              read_first_line("/proc/sys/kernel/sched_rt_runtime_us").c_str(),
              read_first_line("/proc/sys/kernel/sched_rt_period_us").c_str());
  std::printf(
      "loop: %lld Hz (period %lld ns), SCHED_FIFO %d on CPU %d, policy %s, %.1f s per "
      "mode\n",
      static_cast<long long>(o.rate_hz), static_cast<long long>(1'000'000'000 / o.rate_hz),
      o.priority, o.cpu, o.policy == rt::OverrunPolicy::kSkip ? "skip" : "catch_up", o.seconds);
  const rt::DmaLatencyGuard dma = rt::DmaLatencyGuard::hold(0);
  std::printf("%s\n", dma.result().describe().c_str());

  if (o.mode == "sleep" || o.mode == "both") {
    const RunResult r = run(o, rt::WaitMode::kSleep);
    print(o, "sleep", r);
  }
  if (o.mode == "hybrid" || o.mode == "both") {
    char name[64];
    std::snprintf(name, sizeof(name), "hybrid (spin %.1f us)", o.spin_us);
    const RunResult r = run(o, rt::WaitMode::kHybrid);
    print(o, name, r);
  }
  return 0;
}
