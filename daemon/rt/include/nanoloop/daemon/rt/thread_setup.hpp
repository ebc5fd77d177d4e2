#pragma once
// Making a thread real-time: the setup steps of the RT thread (README "Design"), each returning a
// SetupResult (never throwing, except std::bad_alloc for the message) so the caller can decide
// what a refusal means: refuse to start, or run best-effort and say so once.
//
// All of this runs before the loop, on the thread being set up unless a pthread_t is given. None
// of it is for inside the loop: it allocates its messages and makes system calls.
//
// Order apply_rt_setup() uses, and why: the memory steps first, while the thread still runs on
// the CPUs it inherited (nanoloopd's main thread has left the loop's CPU out of them,
// keep_off_cpu): heap options before anything is prefaulted, mlockall before the prefaults
// (MCL_CURRENT then populates what exists and the prefaults cover growth), the clock's pages.
// mlockall populates every mapping of the process and is the slow step; on the loop's CPU a
// busy real-time task of another process would leave an ordinary thread ~5 % of it (RT
// throttling), and start-up took minutes. Then SCHED_FIFO, still off the loop's CPU, and the pin
// last: the thread arrives on its CPU with its priority and runs at once unless a real-time task
// of equal or higher priority keeps that CPU busy. Only the pin can then wait, for as long as
// that task runs: SetupProgress shows the step to a supervisor, and release_thread() gets the
// thread back from there.
//
// On a machine with several NUMA nodes, keep the daemon's CPUs (systemd CPUAffinity=) on the
// loop CPU's node: the prefaulted pages come from the node of the CPU that touched them.

#include <pthread.h>

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace nanoloop::daemon::rt {

enum class SetupStatus : std::uint8_t {
  kOk,
  kRefused,      ///< the kernel said no for lack of privilege or limit (EPERM, EACCES, RLIMIT)
  kUnavailable,  ///< the facility is missing here (no /dev/cpu_dma_latency, CPU not present)
  kFailed,       ///< anything else: bad argument, out of memory, unexpected errno
};

[[nodiscard]] std::string_view to_string(SetupStatus s) noexcept;

struct SetupResult {
  SetupStatus status = SetupStatus::kOk;
  int error = 0;        ///< errno of the failing call, 0 on success
  std::string step;     ///< what was attempted, e.g. "SCHED_FIFO priority 80"
  std::string message;  ///< on failure: what happened and what would fix it

  [[nodiscard]] bool ok() const noexcept { return status == SetupStatus::kOk; }
  [[nodiscard]] bool refused() const noexcept { return status == SetupStatus::kRefused; }
  /// "SCHED_FIFO priority 80: refused (EPERM): ..." or "SCHED_FIFO priority 80: ok".
  [[nodiscard]] std::string describe() const;
};

/// SCHED_FIFO at priority (1..99) for the calling thread / for thread.
[[nodiscard]] SetupResult set_fifo_priority(int priority);
[[nodiscard]] SetupResult set_fifo_priority(pthread_t thread, int priority);

/// Restricts the calling thread / thread to one CPU.
[[nodiscard]] SetupResult pin_to_cpu(int cpu);
[[nodiscard]] SetupResult pin_to_cpu(pthread_t thread, int cpu);

/// Whether `cpu` is one of the calling thread's CPUs (for nanoloopd's main thread at start: the
/// CPUs the process may use, its cpuset and affinity). Unavailable, naming the CPU and the CPUs
/// available, when not: pinning the RT thread there would fail or leave the CPUs given to the
/// process.
[[nodiscard]] SetupResult check_cpu(int cpu);

/// Takes `cpu` out of the calling thread's CPUs, so that it and every thread it creates later
/// (DDS, supervisor: they inherit the mask) leave that CPU to the RT thread, which pins itself
/// there. Without this, on a machine whose CPUs are not isolated, the scheduler can queue a
/// normal thread on the RT CPU behind the spinning loop until load balancing moves it (~1 ms:
/// measured as the DDS reply tail, README Benchmarks). Unavailable (nothing changed) when `cpu`
/// is the only CPU allowed, or is not allowed anyway.
[[nodiscard]] SetupResult keep_off_cpu(int cpu);

/// mlockall(MCL_CURRENT | MCL_FUTURE): no page of the process is paged out, and new mappings
/// (thread stacks, heap growth) are populated when they are made rather than on first touch.
[[nodiscard]] SetupResult lock_memory();

/// Touches bytes of the calling thread's stack below the current frame, so the loop's deepest
/// call chain finds its pages present. Refuses (failed) a size that does not fit in the thread's
/// stack with a margin.
[[nodiscard]] SetupResult prefault_stack(std::size_t bytes);

/// glibc heap for RT: M_MMAP_MAX = 0 (every allocation comes from the arena, never a fresh mmap
/// that would fault on first touch), M_TRIM_THRESHOLD = -1 (freed memory is never returned to
/// the kernel, so it stays prefaulted), then allocates bytes from the calling thread's arena,
/// touches every page and frees it: later allocations up to that size reuse present pages.
[[nodiscard]] SetupResult prefault_heap(std::size_t bytes);

/// Reads CLOCK_MONOTONIC and sleeps to a deadline already past, so the vDSO's data page and,
/// on a VM, the paravirtual clock page are mapped before the loop: they are special mappings
/// that mlockall does not populate, and the process's first clock read faults on them (2 minor
/// faults on a KVM guest with kvm-clock).
[[nodiscard]] SetupResult warm_up_clock();

/// Holds /dev/cpu_dma_latency at a value (0: no deep C-states) for as long as the object lives:
/// the kernel drops the request when the file descriptor closes. Movable, not copyable.
class DmaLatencyGuard {
 public:
  static constexpr const char* kDefaultPath = "/dev/cpu_dma_latency";

  DmaLatencyGuard() = default;
  /// Opens path, writes latency_us as a binary int32, and keeps the descriptor open.
  [[nodiscard]] static DmaLatencyGuard hold(std::int32_t latency_us = 0,
                                            const char* path = kDefaultPath);
  DmaLatencyGuard(DmaLatencyGuard&& o) noexcept;
  DmaLatencyGuard& operator=(DmaLatencyGuard&& o) noexcept;
  DmaLatencyGuard(const DmaLatencyGuard&) = delete;
  DmaLatencyGuard& operator=(const DmaLatencyGuard&) = delete;
  ~DmaLatencyGuard();

  [[nodiscard]] bool active() const noexcept { return fd_ >= 0; }
  [[nodiscard]] const SetupResult& result() const noexcept { return result_; }
  /// Closes the descriptor now (the request ends).
  void release() noexcept;

 private:
  int fd_ = -1;
  SetupResult result_{SetupStatus::kUnavailable, 0, "cpu_dma_latency", "not requested"};
};

/// Makes `thread` an ordinary thread on the calling thread's CPUs again: SCHED_OTHER, and the
/// calling thread's affinity. For the supervisor, to get back an RT thread that a busier
/// real-time task keeps off its CPU (in its pin step, or starved in its loop): there it cannot
/// even exit, since a thread must run to die. Where it then runs, nothing can hold it.
[[nodiscard]] SetupResult release_thread(pthread_t thread);

/// The real-time tasks (SCHED_FIFO, SCHED_RR) of any process with priority >= min_priority whose
/// last CPU was `cpu` and that are runnable, from /proc: "name (pid N, SCHED_FIFO 99), ...";
/// "" when there are none (or /proc cannot be read). For the message that says why the loop's
/// CPU is not given to the RT thread.
[[nodiscard]] std::string realtime_tasks_on_cpu(int cpu, int min_priority);

/// Where apply_rt_setup() is, for another thread to show while it waits, and how to stop it.
struct SetupProgress {
  /// Static text of the step running now ("mlockall", "pin to the loop's CPU", ...); nullptr
  /// before the first step and after the last.
  std::atomic<const char*> step{nullptr};
  /// Set by another thread: apply_rt_setup() runs no further step (the one running finishes).
  std::atomic<bool> cancel{false};
};

/// What apply_rt_setup() does. A zero/negative field skips that step.
struct RtThreadConfig {
  int fifo_priority = 80;  ///< 1..99; 0 leaves the scheduler alone
  int cpu = -1;            ///< >= 0 pins; -1 leaves affinity alone
  bool lock_memory = true;
  std::size_t stack_prefault_bytes = 256 * 1024;
  std::size_t heap_prefault_bytes = 4 * 1024 * 1024;
};

struct RtSetupReport {
  std::vector<SetupResult> steps;
  bool cancelled = false;  ///< SetupProgress::cancel stopped it before its last step

  [[nodiscard]] bool all_ok() const noexcept;
  [[nodiscard]] bool any_refused() const noexcept;
  /// Steps that did not succeed, one line each ("" when all_ok()).
  [[nodiscard]] std::string problems() const;
  /// Every step, one line each.
  [[nodiscard]] std::string describe() const;
};

/// Applies cfg to the calling thread, in the order the header comment gives. Runs every step
/// even after a failure, so the report is complete; stops early only when progress->cancel is
/// set. progress (optional) names each step as it starts.
[[nodiscard]] RtSetupReport apply_rt_setup(const RtThreadConfig& cfg,
                                           SetupProgress* progress = nullptr);

}  // namespace nanoloop::daemon::rt
