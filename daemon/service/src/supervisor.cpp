#include "nanoloop/daemon/supervisor.hpp"

#include <fmt/format.h>
#include <poll.h>
#include <signal.h>
#include <sys/signalfd.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

#include "nanoloop/daemon/script_runner.hpp"

namespace nanoloop::daemon {

using Clock = std::chrono::steady_clock;

// Every terminating signal a person or the system sends goes through the same safe ramp and
// stats file: SIGTERM (systemd, kill), SIGINT (Ctrl-C), SIGHUP (the SSH session or terminal
// closed), SIGQUIT (Ctrl-\). Not SIGABRT: systemd's watchdog sends it for a core dump.
Signals::Signals() {
  sigset_t set;
  sigemptyset(&set);
  for (const int sig : {SIGTERM, SIGINT, SIGHUP, SIGQUIT}) sigaddset(&set, sig);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  fd_ = signalfd(-1, &set, SFD_CLOEXEC);
  if (fd_ < 0) throw std::runtime_error(fmt::format("signalfd: {}", std::strerror(errno)));
}

Signals::~Signals() {
  if (fd_ >= 0) close(fd_);
}

const char* Signals::take(int timeout_ms) const {
  pollfd p{fd_, POLLIN, 0};
  if (poll(&p, 1, timeout_ms) <= 0) return nullptr;
  signalfd_siginfo si{};
  if (read(fd_, &si, sizeof si) != static_cast<ssize_t>(sizeof si)) return nullptr;
  switch (si.ssi_signo) {
    case SIGTERM:
      return "SIGTERM";
    case SIGINT:
      return "SIGINT";
    case SIGHUP:
      return "SIGHUP";
    case SIGQUIT:
      return "SIGQUIT";
    default:
      return "signal";
  }
}

Supervisor::Supervisor(const Config& config, RtLoop& loop, std::vector<AxisUnits> units,
                       std::shared_ptr<spdlog::logger> log)
    : config_(config), loop_(&loop), units_(std::move(units)), log_(std::move(log)) {}

namespace {
std::string left_out(LogLimiter& l) {
  return l.suppressed() > 0
             ? fmt::format(" ({} earlier lines left out by the rate limit)", l.suppressed())
             : std::string();
}
}  // namespace

// State changes and trips from the RT thread's event ring, logged here (never there).
void Supervisor::log_events() {
  AxisEvent e;
  while (loop_->pop_event(e)) {
    const std::string& axis = config_.axes[e.axis].name;
    if (e.to == AxisState::kFault) {
      TripReport t;
      t.axis = axis;
      t.cause = e.trip.cause;
      t.cycle = e.trip.cycle;
      t.t_s = e.trip.t_s;
      t.detail = e.trip;
      t.units = units_[e.axis];
      if (trips_.size() < 100) trips_.push_back(trip_json(t));
      if (trip_limit_.allow(Clock::now())) log_->error("{}{}", trip_text(t), left_out(trip_limit_));
      continue;
    }
    if (!state_limit_.allow(Clock::now())) continue;
    log_->info(
        "axis {}: {} -> {} at cycle {} (loop time {:.6f} s){}{}", axis, to_string(e.from),
        to_string(e.to), e.cycle, e.t_s,
        e.command_id != 0 ? fmt::format(", last request applied {}", e.command_id) : std::string(),
        left_out(state_limit_));
  }
}

void Supervisor::flush_limits() {
  for (LogLimiter* l : {&state_limit_, &trip_limit_})
    if (const std::uint64_t n = l->flush(); n > 0)
      log_->warn("{} state or trip lines left out by the rate limit", n);
}

Supervisor::Stop Supervisor::run(const Signals& signals, const ScriptRunner& script,
                                 double duration_s, const char* startup_stop) {
  std::uint64_t watchdog_us = 0;
  const bool watchdog = sd_watchdog_enabled(0, &watchdog_us) > 0;
  sd_notify(0, "READY=1");
  log_->info("running{}",
             watchdog ? fmt::format("; systemd watchdog every {} ms", watchdog_us / 1000) : "");
  t_start_ = Clock::now();
  auto last_ping = Clock::now();
  auto last_status = Clock::now();
  auto last_beat_change = Clock::now();
  std::uint64_t last_beat = loop_->heartbeat();
  bool stalled_reported = false;
  Stop stop{"finished", 0};
  for (;;) {
    if (startup_stop != nullptr) {
      stop.reason = startup_stop;
      break;
    }
    if (const char* sig = signals.take(20)) {
      stop.reason = sig;
      break;
    }
    log_events();
    const auto now = Clock::now();
    const std::uint64_t beat = loop_->heartbeat();
    if (beat != last_beat) {
      last_beat = beat;
      last_beat_change = now;
      if (stalled_reported) log_->warn("RT loop moving again at cycle {}", beat);
      stalled_reported = false;
    }
    const bool healthy = now - last_beat_change < std::chrono::milliseconds(200);
    if (!healthy && !stalled_reported) {
      log_->error("RT loop stalled at cycle {}: systemd watchdog pings stopped", beat);
      stalled_reported = true;
    }
    if (watchdog && healthy && now - last_ping > std::chrono::microseconds(watchdog_us / 4)) {
      sd_notify(0, "WATCHDOG=1");
      last_ping = now;
    }
    if (now - last_status > std::chrono::seconds(1)) {
      const RtStats s = loop_->stats();
      sd_notifyf(0, "STATUS=%s | %.0f Hz | cycles %llu | overruns %llu | wake p99 %.1f us",
                 state_line(*loop_).c_str(), config_.rate_hz,
                 static_cast<unsigned long long>(s.cycles),
                 static_cast<unsigned long long>(s.overruns),
                 static_cast<double>(s.wake_latency.p99_ns) / 1e3);
      last_status = now;
    }
    if (script.failed()) {
      stop.reason = "script failed";
      stop.exit_code = 4;
      break;
    }
    if (script.stopped()) {
      stop.reason = "stop in --run";
      break;
    }
    if (duration_s > 0 && now - t_start_ > std::chrono::duration<double>(duration_s)) {
      stop.reason = "--duration elapsed";
      break;
    }
    if (loop_->finished()) {
      stop.reason = "the loop ended";
      break;
    }
  }
  return stop;
}

}  // namespace nanoloop::daemon
