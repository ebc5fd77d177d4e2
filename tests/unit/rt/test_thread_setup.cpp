// RT thread setup on the real kernel. Runs as root on the lab PC and in CI here; where a
// facility is missing the test skips and prints why. Nothing here changes a system-wide setting:
// scheduling, affinity and memory locks are per thread or per process, and the cpu_dma_latency
// request ends when its file descriptor closes.

#include <alloca.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sched.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "nanoloop/daemon/rt/page_faults.hpp"
#include "nanoloop/daemon/rt/thread_setup.hpp"

namespace nanoloop::daemon::rt {
namespace {

bool contains(const std::string& s, const std::string& needle) {
  return s.find(needle) != std::string::npos;
}

// Kilobytes locked by this process, from /proc/self/status (VmLck).
long locked_kib() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmLck:", 0) == 0) return std::strtol(line.c_str() + 6, nullptr, 10);
  return -1;
}

TEST(ThreadSetup, SchedFifoOnASpawnedThreadIsWhatTheKernelReports) {
  SetupResult r;
  int policy = -1;
  sched_param sp{};
  std::thread t([&] {
    r = set_fifo_priority(10);  // low: this thread does nothing, but be a polite neighbour
    policy = sched_getscheduler(0);
    int pol = 0;
    pthread_getschedparam(pthread_self(), &pol, &sp);
  });
  t.join();
  if (r.refused() && geteuid() != 0) GTEST_SKIP() << "not root and: " << r.describe();
  ASSERT_TRUE(r.ok()) << r.describe();
  EXPECT_EQ(policy, SCHED_FIFO);
  EXPECT_EQ(sp.sched_priority, 10);
  EXPECT_EQ(r.describe(), "SCHED_FIFO priority 10: ok");
}

TEST(ThreadSetup, SchedFifoOnAnotherThreadByHandle) {
  std::atomic<bool> go{false};
  int policy = -1;
  std::thread t([&] {
    while (!go.load()) std::this_thread::yield();
    policy = sched_getscheduler(0);
  });
  const SetupResult r = set_fifo_priority(t.native_handle(), 5);
  go.store(true);
  t.join();
  if (r.refused() && geteuid() != 0) GTEST_SKIP() << "not root and: " << r.describe();
  ASSERT_TRUE(r.ok()) << r.describe();
  EXPECT_EQ(policy, SCHED_FIFO);
}

TEST(ThreadSetup, SchedFifoPriorityOutOfRangeFailsNamingTheRange) {
  const SetupResult r = set_fifo_priority(100);
  EXPECT_EQ(r.status, SetupStatus::kFailed);
  EXPECT_TRUE(contains(r.message, "SCHED_FIFO takes 1..99")) << r.message;
  EXPECT_EQ(sched_getscheduler(0), SCHED_OTHER);  // untouched
}

// As a process without privilege the kernel refuses, and the messages say what would fix it.
// A forked child drops RLIMIT_RTPRIO and RLIMIT_MEMLOCK to 0 and, if root, becomes nobody (root
// keeps CAP_SYS_NICE and CAP_IPC_LOCK whatever the limits).
TEST(ThreadSetup, WithoutPrivilegeFifoAndMlockAreRefusedWithAnActionableMessage) {
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    close(fds[0]);
    const rlimit zero{0, 0};
    setrlimit(RLIMIT_RTPRIO, &zero);
    setrlimit(RLIMIT_MEMLOCK, &zero);
    if (geteuid() == 0 && (setgid(65534) != 0 || setuid(65534) != 0)) _exit(3);
    const SetupResult fifo = set_fifo_priority(10);
    const SetupResult lock = lock_memory();
    char out[4] = {static_cast<char>(fifo.status), static_cast<char>(lock.status),
                   static_cast<char>(contains(fifo.message, "CAP_SYS_NICE") &&
                                     contains(fifo.message, "LimitRTPRIO")),
                   static_cast<char>(contains(lock.message, "CAP_IPC_LOCK") &&
                                     contains(lock.message, "LimitMEMLOCK"))};
    _exit(write(fds[1], out, sizeof(out)) == sizeof(out) ? 0 : 4);
  }
  close(fds[1]);
  char in[4] = {};
  const ssize_t n = read(fds[0], in, sizeof(in));
  close(fds[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  ASSERT_EQ(WEXITSTATUS(status), 0) << "child could not drop privileges";
  ASSERT_EQ(n, 4);
  EXPECT_EQ(static_cast<SetupStatus>(in[0]), SetupStatus::kRefused);
  EXPECT_EQ(static_cast<SetupStatus>(in[1]), SetupStatus::kRefused);
  EXPECT_EQ(in[2], 1) << "FIFO refusal message should name CAP_SYS_NICE and LimitRTPRIO";
  EXPECT_EQ(in[3], 1) << "mlockall refusal message should name CAP_IPC_LOCK and LimitMEMLOCK";
}

TEST(ThreadSetup, PinningMovesTheThreadToThatCpu) {
  cpu_set_t allowed;
  ASSERT_EQ(sched_getaffinity(0, sizeof(allowed), &allowed), 0);
  int target = -1;
  for (int c = CPU_SETSIZE - 1; c >= 0 && target < 0; --c)
    if (CPU_ISSET(static_cast<std::size_t>(c), &allowed)) target = c;  // the highest allowed
  SetupResult r;
  int ran_on = -1;
  int mask_count = 0;
  std::thread t([&] {
    r = pin_to_cpu(target);
    sched_yield();
    ran_on = sched_getcpu();
    cpu_set_t now;
    sched_getaffinity(0, sizeof(now), &now);
    mask_count = CPU_COUNT(&now);
  });
  t.join();
  ASSERT_TRUE(r.ok()) << r.describe();
  EXPECT_EQ(ran_on, target);
  EXPECT_EQ(mask_count, 1);
}

TEST(ThreadSetup, KeepOffCpuLeavesItToTheRtThreadAndIsInheritedByNewThreads) {
  cpu_set_t allowed;
  ASSERT_EQ(sched_getaffinity(0, sizeof(allowed), &allowed), 0);
  if (CPU_COUNT(&allowed) < 2) GTEST_SKIP() << "one CPU: nothing to keep off";
  int rt_cpu = -1;
  for (int c = CPU_SETSIZE - 1; c >= 0 && rt_cpu < 0; --c)
    if (CPU_ISSET(static_cast<std::size_t>(c), &allowed)) rt_cpu = c;
  SetupResult off, pin, again;
  bool child_on_rt_cpu = true, rt_thread_pinned = false;
  std::thread supervisor([&] {  // a thread of its own: the test process keeps its mask
    off = keep_off_cpu(rt_cpu);
    std::thread other([&] {  // created after: inherits the mask
      cpu_set_t m;
      sched_getaffinity(0, sizeof(m), &m);
      child_on_rt_cpu = CPU_ISSET(static_cast<std::size_t>(rt_cpu), &m);
    });
    other.join();
    std::thread rt([&] {  // the RT thread still pins itself to the CPU its parent left
      pin = pin_to_cpu(rt_cpu);
      sched_yield();
      rt_thread_pinned = sched_getcpu() == rt_cpu;
    });
    rt.join();
    // Now rt_cpu is the only one not allowed... and keeping off it again finds it absent.
    again = keep_off_cpu(rt_cpu);
  });
  supervisor.join();
  ASSERT_TRUE(off.ok()) << off.describe();
  EXPECT_FALSE(child_on_rt_cpu);
  ASSERT_TRUE(pin.ok()) << pin.describe();
  EXPECT_TRUE(rt_thread_pinned);
  EXPECT_EQ(again.status, SetupStatus::kUnavailable) << again.describe();
  EXPECT_TRUE(contains(again.message, "is not among this thread's CPUs")) << again.message;
}

TEST(ThreadSetup, PinningToAnAbsentCpuSaysWhichCpusAreAllowed) {
  const SetupResult r = pin_to_cpu(CPU_SETSIZE - 1);  // 1023: no such CPU here
  EXPECT_EQ(r.status, SetupStatus::kUnavailable) << r.describe();
  EXPECT_TRUE(contains(r.message, "allowed: ")) << r.message;
  EXPECT_EQ(pin_to_cpu(-1).status, SetupStatus::kFailed);
}

TEST(ThreadSetup, LockMemoryLocksTheProcess) {
  const SetupResult r = lock_memory();
  if (r.refused() && geteuid() != 0) GTEST_SKIP() << "not root and: " << r.describe();
  ASSERT_TRUE(r.ok()) << r.describe();
  EXPECT_GT(locked_kib(), 0);
  munlockall();  // the rest of this program does not need it
  EXPECT_EQ(locked_kib(), 0);
}

[[gnu::noinline]] void use_stack(std::size_t bytes) {
  auto* p = static_cast<volatile unsigned char*>(alloca(bytes));
  for (std::size_t off = 0; off < bytes; off += 1024) p[off] = 2;
}

// On a fresh thread (an untouched 8 MiB stack mapping), after the prefault, running that deep
// takes no page fault.
TEST(ThreadSetup, PrefaultedStackDepthTakesNoFault) {
  SetupResult r;
  FaultCounts during{};
  std::thread t([&] {
    r = prefault_stack(512 * 1024);
    const FaultCounts f0 = thread_page_faults();
    use_stack(448 * 1024);
    during = thread_page_faults() - f0;
  });
  t.join();
  ASSERT_TRUE(r.ok()) << r.describe();
  EXPECT_EQ(during.minor, 0U);
  EXPECT_EQ(during.major, 0U);
}

TEST(ThreadSetup, PrefaultStackLargerThanTheStackFailsAndSaysSo) {
  const SetupResult r = prefault_stack(std::size_t{1} << 34);  // 16 GiB
  EXPECT_EQ(r.status, SetupStatus::kFailed);
  EXPECT_TRUE(contains(r.message, "does not fit")) << r.message;
}

// After the heap prefault (mmap off, trim off), an allocation of up to that size comes from
// pages that are already present: touching it takes no fault.
TEST(ThreadSetup, PrefaultedHeapServesALaterAllocationWithoutFaults) {
  SetupResult r;
  FaultCounts during{};
  std::thread t([&] {
    r = prefault_heap(8 * 1024 * 1024);
    const FaultCounts f0 = thread_page_faults();
    auto* p = static_cast<volatile unsigned char*>(std::malloc(4 * 1024 * 1024));
    for (std::size_t off = 0; off < 4 * 1024 * 1024; off += 4096) p[off] = 3;
    during = thread_page_faults() - f0;
    std::free(const_cast<unsigned char*>(p));
  });
  t.join();
  ASSERT_TRUE(r.ok()) << r.describe();
  EXPECT_EQ(during.minor, 0U);
  EXPECT_EQ(during.major, 0U);
}

TEST(ThreadSetup, DmaLatencyIsHeldAtZeroWhileTheGuardLives) {
  const char* path = DmaLatencyGuard::kDefaultPath;
  if (access(path, F_OK) != 0)
    GTEST_SKIP() << path
                 << " is missing: this kernel has no CPU latency QoS (CONFIG_CPU_IDLE "
                    "or PM QoS off); nothing to hold";
  DmaLatencyGuard g = DmaLatencyGuard::hold(0);
  if (g.result().refused()) GTEST_SKIP() << "no write access: " << g.result().describe();
  ASSERT_TRUE(g.active()) << g.result().describe();
  // Reading the device gives the current system-wide target as an int32.
  const int fd = open(path, O_RDONLY | O_CLOEXEC);
  ASSERT_GE(fd, 0);
  std::int32_t value = -1;
  ASSERT_EQ(read(fd, &value, sizeof(value)), static_cast<ssize_t>(sizeof(value)));
  EXPECT_EQ(value, 0);
  // Moving keeps the one request alive; release ends it.
  DmaLatencyGuard moved = std::move(g);
  EXPECT_FALSE(g.active());  // NOLINT(bugprone-use-after-move): the moved-from state is defined
  EXPECT_TRUE(moved.active());
  moved.release();
  EXPECT_FALSE(moved.active());
  std::int32_t after = -1;
  ASSERT_EQ(pread(fd, &after, sizeof(after), 0), static_cast<ssize_t>(sizeof(after)));
  close(fd);
  // Not asserted: another process may hold its own request.
  std::printf("cpu_dma_latency while held: %d us, after release: %d us\n", value, after);
}

TEST(ThreadSetup, DmaLatencyOnAMissingDeviceIsUnavailableNotFailed) {
  const DmaLatencyGuard g = DmaLatencyGuard::hold(0, "/nonexistent/cpu_dma_latency");
  EXPECT_FALSE(g.active());
  EXPECT_EQ(g.result().status, SetupStatus::kUnavailable);
  EXPECT_TRUE(contains(g.result().message, "ENOENT")) << g.result().message;
}

TEST(ThreadSetup, ApplyRtSetupReportsEveryStepOnASpawnedThread) {
  RtSetupReport report;
  int policy = -1;
  int cpu = -1;
  std::thread t([&] {
    report = apply_rt_setup({.fifo_priority = 10,
                             .cpu = 0,
                             .lock_memory = true,
                             .stack_prefault_bytes = 128 * 1024,
                             .heap_prefault_bytes = 1024 * 1024});
    policy = sched_getscheduler(0);
    cpu = sched_getcpu();
  });
  t.join();
  munlockall();
  if (report.any_refused() && geteuid() != 0) GTEST_SKIP() << "not root:\n" << report.problems();
  ASSERT_TRUE(report.all_ok()) << report.describe();
  EXPECT_EQ(report.problems(), "");
  ASSERT_EQ(report.steps.size(), 6U);  // heap, mlockall, stack, clock, FIFO, pin
  EXPECT_EQ(report.steps[0].step, "heap: no mmap, no trim, prefault 1024 KiB");
  EXPECT_EQ(report.steps[4].step, "SCHED_FIFO priority 10");
  EXPECT_EQ(report.steps[5].step, "pin to CPU 0");
  EXPECT_EQ(policy, SCHED_FIFO);
  EXPECT_EQ(cpu, 0);
  std::printf("%s", report.describe().c_str());
}

TEST(ThreadSetup, ProgressNamesEachStepAndACancelStopsBeforeTheNext) {
  // The steps announce themselves in order; a cancel set while one runs lets it finish and
  // runs no other. Here the cancel comes from the first announcement itself.
  SetupProgress progress;
  std::vector<std::string> seen;
  RtSetupReport report;
  std::thread watcher;
  std::atomic<bool> done{false};
  watcher = std::thread([&] {
    const char* last = nullptr;
    while (!done.load()) {
      const char* s = progress.step.load();
      if (s != nullptr && s != last) {
        seen.emplace_back(s);
        last = s;
        progress.cancel.store(true);
      }
    }
  });
  std::thread t([&] {
    report = apply_rt_setup({.fifo_priority = 0,
                             .cpu = -1,
                             .lock_memory = false,
                             .stack_prefault_bytes = 64 * 1024,
                             .heap_prefault_bytes = 16 * 1024 * 1024},
                            &progress);
  });
  t.join();
  done = true;
  watcher.join();
  ASSERT_FALSE(seen.empty());
  EXPECT_EQ(seen.front(), "heap prefault");
  EXPECT_TRUE(report.cancelled);
  EXPECT_LT(report.steps.size(), 3U)
      << report.describe();  // heap, and at most the step running when the cancel came
  EXPECT_EQ(progress.step.load(), nullptr);
  // Without a cancel every step runs and none is left announced.
  SetupProgress quiet;
  const RtSetupReport all = apply_rt_setup({.fifo_priority = 0,
                                            .cpu = -1,
                                            .lock_memory = false,
                                            .stack_prefault_bytes = 64 * 1024,
                                            .heap_prefault_bytes = 1024 * 1024},
                                           &quiet);
  EXPECT_FALSE(all.cancelled);
  EXPECT_EQ(all.steps.size(), 3U) << all.describe();  // heap, stack, clock
  EXPECT_EQ(quiet.step.load(), nullptr);
}

TEST(ThreadSetup, CheckCpuNamesTheCpuAndTheCpusAvailable) {
  cpu_set_t mine;
  CPU_ZERO(&mine);
  ASSERT_EQ(sched_getaffinity(0, sizeof mine, &mine), 0);
  std::size_t first = 0;
  while (!CPU_ISSET(first, &mine)) ++first;
  EXPECT_TRUE(check_cpu(static_cast<int>(first)).ok());
  const SetupResult r = check_cpu(CPU_SETSIZE - 1);
  EXPECT_EQ(r.status, SetupStatus::kUnavailable);
  EXPECT_TRUE(contains(r.message, "CPU 1023 is not available to this process (CPUs available: "))
      << r.message;
  EXPECT_EQ(check_cpu(-1).status, SetupStatus::kUnavailable);
}

TEST(ThreadSetup, ReleaseMakesAnRtThreadAnOrdinaryOneOnTheCallersCpus) {
  std::atomic<int> state{0};  // 1: FIFO and pinned, -1: refused
  std::atomic<bool> go{false};
  int policy = -1;
  cpu_set_t after;
  CPU_ZERO(&after);
  std::thread t([&] {
    state = set_fifo_priority(5).ok() && pin_to_cpu(0).ok() ? 1 : -1;
    while (!go.load()) std::this_thread::yield();
    policy = sched_getscheduler(0);
    sched_getaffinity(0, sizeof after, &after);
  });
  while (state.load() == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  const SetupResult r = state.load() == 1 ? release_thread(t.native_handle()) : SetupResult{};
  go = true;
  t.join();
  if (state.load() != 1) GTEST_SKIP() << "SCHED_FIFO or the pin refused (not root?)";
  ASSERT_TRUE(r.ok()) << r.describe();
  EXPECT_EQ(policy, SCHED_OTHER);
  cpu_set_t mine;
  CPU_ZERO(&mine);
  ASSERT_EQ(sched_getaffinity(0, sizeof mine, &mine), 0);
  EXPECT_TRUE(CPU_EQUAL(&after, &mine));
}

TEST(ThreadSetup, RealtimeTasksOnACpuListsABusyFifoTaskOfAnotherProcess) {
  // A child process spins at SCHED_FIFO 1 on CPU 0 for a moment: listed at a minimum priority
  // of 1, not of 2. This process's own threads never count (the RT thread waiting for its CPU).
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t pid = fork();
  if (pid == 0) {
    cpu_set_t one;
    CPU_ZERO(&one);
    CPU_SET(0, &one);
    sched_param sp{};
    sp.sched_priority = 1;
    const bool ok =
        sched_setaffinity(0, sizeof one, &one) == 0 && sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
    const char c = ok ? 'y' : 'n';
    if (write(fds[1], &c, 1) != 1 || !ok) _exit(1);
    // Long enough to be seen from a loaded machine (the parent kills it once it has looked).
    for (const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(3000);
         std::chrono::steady_clock::now() < until;) {
    }
    _exit(0);
  }
  char c = 0;
  const bool got = read(fds[0], &c, 1) == 1;
  close(fds[0]);
  close(fds[1]);
  const std::string tag = "(pid " + std::to_string(pid) + ", SCHED_FIFO 1)";
  std::string at1, at2;
  for (int i = 0; got && c == 'y' && i < 500 && at1.find(tag) == std::string::npos; ++i) {
    at1 = realtime_tasks_on_cpu(0, 1);
    at2 = realtime_tasks_on_cpu(0, 2);
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  kill(pid, SIGKILL);
  int st = 0;
  waitpid(pid, &st, 0);
  if (c != 'y') GTEST_SKIP() << "SCHED_FIFO refused (not root?)";
  EXPECT_NE(at1.find(tag), std::string::npos) << at1;
  EXPECT_EQ(at2.find(tag), std::string::npos) << at2;
}

}  // namespace
}  // namespace nanoloop::daemon::rt
