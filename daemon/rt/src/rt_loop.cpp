#include "nanoloop/daemon/rt_loop.hpp"

#include <fmt/format.h>

#include <chrono>
#include <stdexcept>

#include "nanoloop/daemon/rt/latest_value.hpp"
#include "nanoloop/daemon/rt/periodic_timer.hpp"

namespace nanoloop::daemon {

namespace {
// The per-axis states the supervisor shows (STATUS=) and the stats report: small, seqlocked.
struct Snapshot {
  std::uint64_t cycle = 0;
  std::array<AxisState, kMaxAxes> state{};
  std::array<FaultCause, kMaxAxes> cause{};
  std::array<double, kMaxAxes> reference{};
  std::array<double, kMaxAxes> measurement{};
  std::array<double, kMaxAxes> output{};
  std::array<bool, kMaxAxes> excitation_engaged{};
  std::array<std::uint64_t, kMaxAxes> excitation_starts{};
  LoopCounters counters{};
};
}  // namespace

struct RtLoop::Latest {
  rt::LatestValue<Snapshot> value{Snapshot{}};
};

RtLoop::RtLoop(const RtSetup& setup, hal::Backend& backend, LoopCore::Options options)
    : setup_(setup),
      backend_(&backend),
      commands_(std::make_unique<CommandRing>()),
      telemetry_(std::make_unique<TelemetryRing>()),
      events_(std::make_unique<EventRing>()),
      timing_(std::make_unique<rt::LoopTiming>()),
      latest_(std::make_unique<Latest>()) {
  backend_->open();
  core_ = std::make_unique<LoopCore>(setup_.loop, *backend_, options);
}

RtLoop::~RtLoop() {
  request_stop();
  if (thread_.joinable()) thread_.join();
  backend_->close();
}

bool RtLoop::push(const Command& c) noexcept { return commands_->try_push(c); }

void RtLoop::launch() {
  thread_ = std::thread([this] {
    thread_main();
    exited_.store(true, std::memory_order_release);
  });
}

void RtLoop::start() {
  launch();
  while (setup() == Setup::kPending) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  if (setup() != Setup::kRunning) {
    thread_.join();
    throw std::runtime_error(setup_report_);
  }
}

void RtLoop::cancel_setup() {
  progress_.cancel.store(true, std::memory_order_release);
  if (thread_.joinable() && !exited_.load(std::memory_order_acquire))
    (void)rt::release_thread(thread_.native_handle());
}

rt::SetupResult RtLoop::release() {
  if (!thread_.joinable() || exited_.load(std::memory_order_acquire))
    return {rt::SetupStatus::kOk, 0, "release the RT thread: it has ended", {}};
  return rt::release_thread(thread_.native_handle());
}

bool RtLoop::join_for(std::chrono::milliseconds timeout) {
  const auto until = std::chrono::steady_clock::now() + timeout;
  while (thread_.joinable() && !exited_.load(std::memory_order_acquire)) {
    if (std::chrono::steady_clock::now() >= until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  join();
  return true;
}

void RtLoop::join() {
  if (thread_.joinable()) thread_.join();
}

void RtLoop::thread_main() {
  // ---- setup, outside the loop: may allocate, make system calls, fail ----------------------
  const rt::RealtimeConfig& rc = setup_.realtime;
  pthread_setname_np(pthread_self(), "nanoloop-rt");  // for top -H, ps -L, perf
  rt::RtThreadConfig tc;
  tc.fifo_priority = rc.priority;
  tc.cpu = rc.cpu;
  const rt::RtSetupReport report = rt::apply_rt_setup(tc, &progress_);
  if (report.cancelled || progress_.cancel.load(std::memory_order_acquire)) {
    setup_report_ = "cancelled before the loop started\n" + report.describe();
    setup_state_.store(static_cast<int>(Setup::kCancelled), std::memory_order_release);
    return;
  }
  rt::DmaLatencyGuard dma = rt::DmaLatencyGuard::hold(0);
  // Every step counts, the CPU pin and cpu_dma_latency as much as SCHED_FIFO and mlockall: a
  // loop on a CPU it did not get, or with deep C-states, has no real-time guarantee either.
  realtime_ = report.all_ok() && dma.result().ok();
  std::string text = report.describe();
  text += dma.result().describe() + "\n";
  if (!realtime_ && !rc.best_effort) {
    std::string problems = report.problems();
    if (!dma.result().ok()) problems += dma.result().describe() + "\n";
    const bool privilege = report.any_refused() || dma.result().refused();
    setup_report_ =
        "the RT thread could not be made real-time and the configuration says "
        "loop.realtime.without-privilege: refuse\n" +
        problems +
        (privilege ? "Run as root, or give the service CAP_SYS_NICE and CAP_IPC_LOCK with "
                     "LimitRTPRIO and "
                     "LimitMEMLOCK (systemd/nanoloopd.service) and the udev rule for "
                     "/dev/cpu_dma_latency "
                     "(systemd/60-nanoloop.rules), or set"
                   : "Fix what the lines above say, or set") +
        std::string(" without-privilege: best-effort to run without real-time guarantees.");
    setup_state_.store(static_cast<int>(Setup::kRefused), std::memory_order_release);
    return;
  }
  setup_report_ = text;
  rt::TimerConfig timer_cfg;
  timer_cfg.period_ns = static_cast<std::int64_t>(std::llround(1e9 / setup_.loop.rate_hz));
  timer_cfg.wait = rc.wait;
  timer_cfg.spin_ns = std::min(static_cast<std::int64_t>(rc.spin_us * 1e3), timer_cfg.period_ns);
  timer_cfg.overrun = rc.overrun_policy;
  timer_.emplace(timer_cfg);  // before setup_state_ is released: stats() reads it after that
  rt::PeriodicTimer<>& timer = *timer_;
  rt::ThreadAllocCounter& allocs = rt::this_thread_alloc_counter();
  setup_state_.store(static_cast<int>(Setup::kRunning), std::memory_order_release);

  // ---- the loop: clock, backend, rings, atomics; nothing else -------------------------------
  Command cmd;
  Snapshot snap;
  AxisEvent event;
  const std::size_t n_axes = core_->axis_count();
  std::array<AxisState, kMaxAxes> before{};
  for (std::size_t i = 0; i < n_axes; ++i) before[i] = core_->state(i);
  // Counted from here to the end of the loop: the loop itself makes no system call but
  // clock_nanosleep (the clock is the vDSO), so the counts are taken outside it.
  const rt::FaultCounts faults0 = rt::thread_page_faults();
  allocs.enabled.store(true, std::memory_order_relaxed);
  const rt::AllocCounts allocs0 = allocs.read();
  timer.start();
  running_.store(true, std::memory_order_release);
  for (;;) {
    const rt::Cycle c = timer.wait();
    timing_->record_wake(c);
    for (int i = 0; i < 8 && commands_->try_pop(cmd); ++i) core_->apply(cmd);
    if (stop_requested_.load(std::memory_order_relaxed)) core_->request_stop();
    core_->note_overruns(c.consecutive_overruns);  // missed periods in a row (periodic_timer.hpp)
    core_->step(c.deadline_ns);
    const CycleRecord& rec = core_->last();
    (void)telemetry_->try_push(rec);
    for (std::size_t i = 0; i < n_axes; ++i) {
      if (rec.axes[i].state == before[i]) continue;
      event.cycle = rec.cycle - 1;  // rec.cycle counts the cycles executed, this one included
      event.t_s = rec.t_s;
      event.axis = static_cast<std::uint8_t>(i);
      event.from = before[i];
      event.to = rec.axes[i].state;
      event.command_id = rec.last_command_id;
      event.trip = core_->trip_detail(i);
      (void)events_->try_push(
          event);  // full: counted (events_dropped), the trip counters still count
      before[i] = rec.axes[i].state;
    }
    snap.cycle = rec.cycle;
    for (std::size_t i = 0; i < n_axes; ++i) {
      snap.state[i] = rec.axes[i].state;
      snap.cause[i] = rec.axes[i].cause;
      snap.reference[i] = rec.axes[i].sample.reference;
      snap.measurement[i] = rec.axes[i].sample.measurement;
      snap.output[i] = rec.axes[i].sample.output;
      snap.excitation_engaged[i] = rec.axes[i].excitation_engaged;
      snap.excitation_starts[i] = rec.axes[i].excitation_starts;
    }
    snap.counters = core_->counters();
    latest_->value.store(snap);
    if (stall_.load(std::memory_order_relaxed)) {
      while (!stop_requested_.load(std::memory_order_relaxed)) rt::cpu_relax();  // test hook only
    }
    heartbeat_.store(c.index + 1, std::memory_order_relaxed);
    timing_->record_exec(timer.clock().now_ns() - c.wake_ns);
    if (core_->stopped()) break;
  }
  allocs.enabled.store(false, std::memory_order_relaxed);
  const rt::AllocCounts a = allocs.read() - allocs0;
  const rt::FaultCounts f = rt::thread_page_faults();
  rt_allocations_.store(a.allocations, std::memory_order_relaxed);
  rt_minor_faults_.store(f.minor - faults0.minor, std::memory_order_relaxed);
  rt_major_faults_.store(f.major - faults0.major, std::memory_order_relaxed);
  running_.store(false, std::memory_order_release);
  finished_.store(true, std::memory_order_release);
}

CycleRecord RtLoop::latest() const noexcept {
  Snapshot s = latest_->value.load();
  CycleRecord r;
  r.cycle = s.cycle;
  r.axis_count = static_cast<std::uint8_t>(core_->axis_count());
  for (std::size_t i = 0; i < core_->axis_count(); ++i) {
    r.axes[i].state = s.state[i];
    r.axes[i].cause = s.cause[i];
    r.axes[i].sample.reference = s.reference[i];
    r.axes[i].sample.measurement = s.measurement[i];
    r.axes[i].sample.output = s.output[i];
    r.axes[i].excitation_engaged = s.excitation_engaged[i];
    r.axes[i].excitation_starts = s.excitation_starts[i];
  }
  return r;
}

RtStats RtLoop::stats() const {
  RtStats s;
  s.cycles = heartbeat();
  if (setup() == Setup::kRunning) {  // the timer exists; its counters are atomics
    s.overruns = timer_->overruns();
    s.skipped_periods = timer_->skipped_periods();
  }
  s.telemetry_dropped = telemetry_->dropped();
  s.commands_dropped = commands_->dropped();
  s.events_dropped = events_->dropped();
  s.loop = latest_->value.load().counters;
  s.wake_latency = timing_->wake_latency.summary();
  s.exec_time = timing_->exec_time.summary();
  s.period = timing_->period.summary();
  s.rate_hz = setup_.loop.rate_hz;
  if (setup_state_.load(std::memory_order_acquire) != 0) s.setup = setup_report_;
  s.realtime = realtime_;
  s.rt_allocations.allocations = rt_allocations_.load(std::memory_order_relaxed);
  s.rt_page_faults.minor = rt_minor_faults_.load(std::memory_order_relaxed);
  s.rt_page_faults.major = rt_major_faults_.load(std::memory_order_relaxed);
  return s;
}

}  // namespace nanoloop::daemon
