#include "nanoloop/daemon/rt/thread_setup.hpp"

#include <alloca.h>
#include <fcntl.h>
#include <malloc.h>
#include <sched.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <utility>

namespace nanoloop::daemon::rt {
namespace {

std::string errno_text(int err) {
  const char* name = strerrorname_np(err);
  const char* desc = strerrordesc_np(err);
  return std::string(name != nullptr ? name : "errno " + std::to_string(err)) + ", " +
         (desc != nullptr ? desc : "unknown error");
}

SetupResult success(std::string step) { return {SetupStatus::kOk, 0, std::move(step), {}}; }

SetupResult failure(SetupStatus s, int err, std::string step, std::string what) {
  std::string msg = std::move(what);
  if (err != 0) msg += " (" + errno_text(err) + ")";
  return {s, err, std::move(step), std::move(msg)};
}

std::string rlimit_text(int resource) {
  rlimit rl{};
  if (getrlimit(resource, &rl) != 0) return "unknown";
  if (rl.rlim_cur == RLIM_INFINITY) return "unlimited";
  return std::to_string(rl.rlim_cur);
}

std::size_t page_size() {
  const long p = sysconf(_SC_PAGESIZE);
  return p > 0 ? static_cast<std::size_t>(p) : 4096;
}

std::string cpu_list(const cpu_set_t& set) {
  std::string out;
  constexpr std::size_t kMax = CPU_SETSIZE;
  for (std::size_t c = 0; c < kMax; ++c) {
    if (!CPU_ISSET(c, &set)) continue;
    std::size_t last = c;
    while (last + 1 < kMax && CPU_ISSET(last + 1, &set)) ++last;
    if (!out.empty()) out += ',';
    out += std::to_string(c);
    if (last > c) out += '-' + std::to_string(last);
    c = last;
  }
  return out.empty() ? "none" : out;
}

// noinline: the alloca'd block must live in a frame below the caller's, not be merged into it.
[[gnu::noinline]] void touch_stack(std::size_t bytes, std::size_t page) {
  auto* p = static_cast<volatile unsigned char*>(alloca(bytes));
  // From the current frame downwards, the order the stack grows in.
  for (std::size_t off = bytes; off >= page; off -= page) p[off - page] = 0;
  p[0] = 0;
}

}  // namespace

std::string_view to_string(SetupStatus s) noexcept {
  switch (s) {
    case SetupStatus::kOk:
      return "ok";
    case SetupStatus::kRefused:
      return "refused";
    case SetupStatus::kUnavailable:
      return "unavailable";
    case SetupStatus::kFailed:
      return "failed";
  }
  return "?";
}

std::string SetupResult::describe() const {
  std::string out = step + ": " + std::string(to_string(status));
  if (!ok() && !message.empty()) out += ": " + message;
  return out;
}

SetupResult set_fifo_priority(int priority) { return set_fifo_priority(pthread_self(), priority); }

SetupResult set_fifo_priority(pthread_t thread, int priority) {
  std::string step = "SCHED_FIFO priority " + std::to_string(priority);
  const int lo = sched_get_priority_min(SCHED_FIFO);
  const int hi = sched_get_priority_max(SCHED_FIFO);
  if (priority < lo || priority > hi) {
    return failure(SetupStatus::kFailed, 0, std::move(step),
                   "priority out of range: SCHED_FIFO takes " + std::to_string(lo) + ".." +
                       std::to_string(hi));
  }
  sched_param sp{};
  sp.sched_priority = priority;
  const int rc = pthread_setschedparam(thread, SCHED_FIFO, &sp);
  if (rc == 0) return success(std::move(step));
  if (rc == EPERM) {
    return failure(SetupStatus::kRefused, rc, std::move(step),
                   "the kernel refused real-time scheduling: needs CAP_SYS_NICE or RLIMIT_RTPRIO "
                   ">= " +
                       std::to_string(priority) + " (now " + rlimit_text(RLIMIT_RTPRIO) +
                       "; systemd: LimitRTPRIO= / AmbientCapabilities=CAP_SYS_NICE), and a "
                       "cgroup with real-time runtime if CONFIG_RT_GROUP_SCHED is on");
  }
  return failure(SetupStatus::kFailed, rc, std::move(step), "pthread_setschedparam failed");
}

SetupResult pin_to_cpu(int cpu) { return pin_to_cpu(pthread_self(), cpu); }

SetupResult pin_to_cpu(pthread_t thread, int cpu) {
  std::string step = "pin to CPU " + std::to_string(cpu);
  if (cpu < 0 || cpu >= CPU_SETSIZE) {
    return failure(SetupStatus::kFailed, 0, std::move(step),
                   "CPU number out of range 0.." + std::to_string(CPU_SETSIZE - 1));
  }
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  const bool know_allowed = sched_getaffinity(0, sizeof(allowed), &allowed) == 0;
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(static_cast<std::size_t>(cpu), &set);
  const int rc = pthread_setaffinity_np(thread, sizeof(set), &set);
  if (rc == 0) return success(std::move(step));
  const std::string allowed_text = know_allowed ? cpu_list(allowed) : "unknown";
  if (rc == EINVAL) {
    return failure(SetupStatus::kUnavailable, rc, std::move(step),
                   "CPU " + std::to_string(cpu) +
                       " is offline, absent, or outside this "
                       "process's cpuset (allowed: " +
                       allowed_text + ")");
  }
  if (rc == EPERM) {
    return failure(SetupStatus::kRefused, rc, std::move(step),
                   "not permitted to change this thread's affinity (needs CAP_SYS_NICE for "
                   "another user's thread)");
  }
  return failure(SetupStatus::kFailed, rc, std::move(step), "pthread_setaffinity_np failed");
}

SetupResult check_cpu(int cpu) {
  std::string step = "CPU " + std::to_string(cpu) + " for the RT thread";
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  if (sched_getaffinity(0, sizeof(allowed), &allowed) != 0)
    return failure(SetupStatus::kFailed, errno, std::move(step), "sched_getaffinity failed");
  if (cpu < 0 || cpu >= CPU_SETSIZE || !CPU_ISSET(static_cast<std::size_t>(cpu), &allowed))
    return failure(SetupStatus::kUnavailable, 0, std::move(step),
                   "CPU " + std::to_string(cpu) +
                       " is not available to this process (CPUs available: " + cpu_list(allowed) +
                       ")");
  return success(std::move(step));
}

SetupResult keep_off_cpu(int cpu) {
  std::string step = "other threads off CPU " + std::to_string(cpu);
  if (cpu < 0 || cpu >= CPU_SETSIZE) {
    return failure(SetupStatus::kFailed, 0, std::move(step),
                   "CPU number out of range 0.." + std::to_string(CPU_SETSIZE - 1));
  }
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  if (sched_getaffinity(0, sizeof(allowed), &allowed) != 0)
    return failure(SetupStatus::kFailed, errno, std::move(step), "sched_getaffinity failed");
  const auto c = static_cast<std::size_t>(cpu);
  if (!CPU_ISSET(c, &allowed))
    return failure(SetupStatus::kUnavailable, 0, std::move(step),
                   "CPU " + std::to_string(cpu) + " is not among this thread's CPUs (" +
                       cpu_list(allowed) + ")");
  if (CPU_COUNT(&allowed) < 2)
    return failure(SetupStatus::kUnavailable, 0, std::move(step),
                   "it is the only CPU allowed (" + cpu_list(allowed) + "): everything shares it");
  CPU_CLR(c, &allowed);
  if (sched_setaffinity(0, sizeof(allowed), &allowed) != 0)
    return failure(SetupStatus::kFailed, errno, std::move(step), "sched_setaffinity failed");
  step += " (on " + cpu_list(allowed) + ")";
  return success(std::move(step));
}

SetupResult lock_memory() {
  std::string step = "mlockall(MCL_CURRENT|MCL_FUTURE)";
  if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) return success(std::move(step));
  const int err = errno;
  if (err == EPERM || err == ENOMEM) {
    // Without CAP_IPC_LOCK, ENOMEM means RLIMIT_MEMLOCK is smaller than the process.
    return failure(SetupStatus::kRefused, err, std::move(step),
                   "memory locking refused: needs CAP_IPC_LOCK or an RLIMIT_MEMLOCK larger than "
                   "the process (now " +
                       rlimit_text(RLIMIT_MEMLOCK) +
                       " bytes; systemd: LimitMEMLOCK=infinity or "
                       "AmbientCapabilities=CAP_IPC_LOCK)");
  }
  return failure(SetupStatus::kFailed, err, std::move(step), "mlockall failed");
}

SetupResult prefault_stack(std::size_t bytes) {
  std::string step = "prefault " + std::to_string(bytes / 1024) + " KiB of stack";
  if (bytes == 0) return success(std::move(step));
  pthread_attr_t attr;
  const int rc = pthread_getattr_np(pthread_self(), &attr);
  if (rc != 0)
    return failure(SetupStatus::kFailed, rc, std::move(step), "pthread_getattr_np failed");
  void* stack_lo = nullptr;
  std::size_t stack_size = 0;
  const int rc2 = pthread_attr_getstack(&attr, &stack_lo, &stack_size);
  pthread_attr_destroy(&attr);
  if (rc2 != 0) {
    return failure(SetupStatus::kFailed, rc2, std::move(step), "pthread_attr_getstack failed");
  }
  // The stack grows down from stack_lo + stack_size; what is left lies between here and stack_lo.
  const unsigned char here = 0;
  const auto left = static_cast<std::size_t>(reinterpret_cast<std::uintptr_t>(&here) -
                                             reinterpret_cast<std::uintptr_t>(stack_lo));
  constexpr std::size_t kMargin = 64 * 1024;  // for touch_stack's own frame and signal frames
  if (bytes + kMargin > left) {
    return failure(SetupStatus::kFailed, 0, std::move(step),
                   "does not fit: " + std::to_string(left / 1024) +
                       " KiB of stack left below this frame (thread stack " +
                       std::to_string(stack_size / 1024) + " KiB, margin " +
                       std::to_string(kMargin / 1024) + " KiB)");
  }
  touch_stack(bytes, page_size());
  return success(std::move(step));
}

SetupResult prefault_heap(std::size_t bytes) {
  std::string step = "heap: no mmap, no trim, prefault " + std::to_string(bytes / 1024) + " KiB";
  if (mallopt(M_MMAP_MAX, 0) != 1) {
    return failure(SetupStatus::kFailed, 0, std::move(step), "mallopt(M_MMAP_MAX, 0) failed");
  }
  if (mallopt(M_TRIM_THRESHOLD, -1) != 1) {
    return failure(SetupStatus::kFailed, 0, std::move(step),
                   "mallopt(M_TRIM_THRESHOLD, -1) failed");
  }
  if (bytes == 0) return success(std::move(step));
  auto* p = static_cast<volatile unsigned char*>(std::malloc(bytes));
  if (p == nullptr) {
    return failure(SetupStatus::kFailed, ENOMEM, std::move(step),
                   "could not allocate the prefault block from the arena (a thread arena holds "
                   "at most 64 MiB once mmap is off)");
  }
  const std::size_t page = page_size();
  for (std::size_t off = 0; off < bytes; off += page) p[off] = 1;
  p[bytes - 1] = 1;
  std::free(const_cast<unsigned char*>(p));
  return success(std::move(step));
}

SetupResult warm_up_clock() {
  std::string step = "map the clock's vDSO pages";
  timespec ts{};
  if (clock_gettime(CLOCK_MONOTONIC, &ts) != 0) {
    return failure(SetupStatus::kFailed, errno, std::move(step), "clock_gettime failed");
  }
  const int rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr);  // already past
  if (rc != 0 && rc != EINTR) {
    return failure(SetupStatus::kFailed, rc, std::move(step), "clock_nanosleep failed");
  }
  return success(std::move(step));
}

DmaLatencyGuard DmaLatencyGuard::hold(std::int32_t latency_us, const char* path) {
  DmaLatencyGuard g;
  std::string step = std::string("hold ") + path + " at " + std::to_string(latency_us) + " us";
  const int fd = ::open(path, O_WRONLY | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    if (err == ENOENT || err == ENODEV || err == ENXIO) {
      g.result_ = failure(SetupStatus::kUnavailable, err, std::move(step),
                          "this kernel has no CPU latency QoS device; deep C-states stay allowed");
    } else if (err == EACCES || err == EPERM) {
      g.result_ = failure(SetupStatus::kRefused, err, std::move(step),
                          "no write access (root-only by default; a udev rule or running as root "
                          "grants it); deep C-states stay allowed");
    } else {
      g.result_ = failure(SetupStatus::kFailed, err, std::move(step), "open failed");
    }
    return g;
  }
  const ssize_t n = ::write(fd, &latency_us, sizeof(latency_us));
  if (n != static_cast<ssize_t>(sizeof(latency_us))) {
    const int err = n < 0 ? errno : EIO;
    ::close(fd);
    g.result_ = failure(SetupStatus::kFailed, err, std::move(step), "writing the request failed");
    return g;
  }
  g.fd_ = fd;
  g.result_ = success(std::move(step));
  return g;
}

DmaLatencyGuard::DmaLatencyGuard(DmaLatencyGuard&& o) noexcept
    : fd_(std::exchange(o.fd_, -1)), result_(std::move(o.result_)) {}

DmaLatencyGuard& DmaLatencyGuard::operator=(DmaLatencyGuard&& o) noexcept {
  if (this != &o) {
    release();
    fd_ = std::exchange(o.fd_, -1);
    result_ = std::move(o.result_);
  }
  return *this;
}

DmaLatencyGuard::~DmaLatencyGuard() { release(); }

void DmaLatencyGuard::release() noexcept {
  if (fd_ >= 0) {
    ::close(fd_);
    fd_ = -1;
  }
}

SetupResult release_thread(pthread_t thread) {
  std::string step = "release the RT thread (SCHED_OTHER";
  cpu_set_t mine;
  CPU_ZERO(&mine);
  if (sched_getaffinity(0, sizeof(mine), &mine) != 0)
    return failure(SetupStatus::kFailed, errno, step + ")", "sched_getaffinity failed");
  step += ", CPUs " + cpu_list(mine) + ")";
  sched_param sp{};
  sp.sched_priority = 0;
  // Scheduler first: off its CPU at RT priority it would still preempt whatever runs there.
  const int rc = pthread_setschedparam(thread, SCHED_OTHER, &sp);
  if (rc != 0)
    return failure(SetupStatus::kFailed, rc, std::move(step), "pthread_setschedparam failed");
  const int rc2 = pthread_setaffinity_np(thread, sizeof(mine), &mine);
  if (rc2 != 0)
    return failure(SetupStatus::kFailed, rc2, std::move(step), "pthread_setaffinity_np failed");
  return success(std::move(step));
}

std::string realtime_tasks_on_cpu(int cpu, int min_priority) {
  namespace fs = std::filesystem;
  std::string out;
  std::error_code ec;
  const std::string self = std::to_string(getpid());
  for (const fs::directory_entry& proc : fs::directory_iterator("/proc", ec)) {
    const std::string pid = proc.path().filename().string();
    if (pid.empty() || pid.find_first_not_of("0123456789") != std::string::npos || pid == self)
      continue;
    std::error_code ec2;
    for (const fs::directory_entry& task : fs::directory_iterator(proc.path() / "task", ec2)) {
      std::ifstream f(task.path() / "stat");
      std::string line;
      if (!std::getline(f, line)) continue;
      // "tid (comm) state ..."; comm may hold spaces and parentheses: it ends at the last ')'.
      const std::size_t open = line.find('(');
      const std::size_t close = line.rfind(')');
      if (open == std::string::npos || close == std::string::npos || close < open) continue;
      std::istringstream rest(line.substr(close + 1));
      std::vector<std::string> field;  // field[0] is proc(5)'s field 3, state
      std::string tok;
      while (rest >> tok) field.push_back(tok);
      if (field.size() < 39) continue;
      const int processor = std::atoi(field[36].c_str());    // field 39
      const int rt_priority = std::atoi(field[37].c_str());  // field 40
      const int policy = std::atoi(field[38].c_str());       // field 41
      if (field[0] != "R" || processor != cpu || rt_priority < min_priority) continue;
      if (policy != SCHED_FIFO && policy != SCHED_RR) continue;
      if (!out.empty()) out += ", ";
      out += line.substr(open + 1, close - open - 1) + " (pid " + pid + ", " +
             (policy == SCHED_FIFO ? "SCHED_FIFO " : "SCHED_RR ") + std::to_string(rt_priority) +
             ")";
    }
  }
  return out;
}

bool RtSetupReport::all_ok() const noexcept {
  for (const SetupResult& s : steps)
    if (!s.ok()) return false;
  return true;
}

bool RtSetupReport::any_refused() const noexcept {
  for (const SetupResult& s : steps)
    if (s.refused()) return true;
  return false;
}

std::string RtSetupReport::problems() const {
  std::string out;
  for (const SetupResult& s : steps)
    if (!s.ok()) out += s.describe() + '\n';
  return out;
}

std::string RtSetupReport::describe() const {
  std::string out;
  for (const SetupResult& s : steps) out += s.describe() + '\n';
  return out;
}

RtSetupReport apply_rt_setup(const RtThreadConfig& cfg, SetupProgress* progress) {
  RtSetupReport r;
  // Each step is announced before it runs; a cancel stops before the next one.
  const auto next = [&](const char* name) {
    if (progress == nullptr) return true;
    if (progress->cancel.load(std::memory_order_acquire)) {
      r.cancelled = true;
      return false;
    }
    progress->step.store(name, std::memory_order_release);
    return true;
  };
  const auto run = [&]() {
    if (!next("heap prefault")) return;
    r.steps.push_back(prefault_heap(cfg.heap_prefault_bytes));
    if (cfg.lock_memory) {
      if (!next("mlockall")) return;
      r.steps.push_back(lock_memory());
    }
    if (cfg.stack_prefault_bytes > 0) {
      if (!next("stack prefault")) return;
      r.steps.push_back(prefault_stack(cfg.stack_prefault_bytes));
    }
    if (!next("clock warm-up")) return;
    r.steps.push_back(warm_up_clock());
    if (cfg.fifo_priority > 0) {
      if (!next("SCHED_FIFO")) return;
      r.steps.push_back(set_fifo_priority(cfg.fifo_priority));
    }
    if (cfg.cpu >= 0) {
      if (!next("pin to the loop's CPU")) return;
      r.steps.push_back(pin_to_cpu(cfg.cpu));
    }
  };
  run();
  if (progress != nullptr) progress->step.store(nullptr, std::memory_order_release);
  return r;
}

}  // namespace nanoloop::daemon::rt
