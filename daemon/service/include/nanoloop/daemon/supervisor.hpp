#pragma once
// nanoloopd's supervisor (the main thread once the loop runs): the terminating signals through a
// signalfd, the RT heartbeat and systemd's READY/WATCHDOG/STATUS, and the log of the RT thread's
// events (state changes, trips), rate-limited. Never the RT thread's.

#include <spdlog/spdlog.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/log_limiter.hpp"
#include "nanoloop/daemon/rt_loop.hpp"
#include "nanoloop/daemon/trip_report.hpp"

namespace nanoloop::daemon {

/// SIGTERM, SIGINT, SIGHUP and SIGQUIT, blocked in every thread (construct it before any thread
/// exists: they inherit the mask) and taken synchronously from a signalfd. Each one stops the
/// daemon through the safe ramp and the stats file.
class Signals {
 public:
  Signals();
  ~Signals();
  Signals(const Signals&) = delete;
  Signals& operator=(const Signals&) = delete;
  /// The name of a signal that arrived within timeout_ms ("SIGHUP"), or nullptr.
  [[nodiscard]] const char* take(int timeout_ms) const;

 private:
  int fd_ = -1;
};

class ScriptRunner;

class Supervisor {
 public:
  Supervisor(const Config& config, RtLoop& loop, std::vector<AxisUnits> units,
             std::shared_ptr<spdlog::logger> log);

  struct Stop {
    std::string reason;
    int exit_code = 0;
  };
  /// READY=1, then supervises until a signal, the script's end or failure, --duration (> 0),
  /// or the loop's end.
  /// startup_stop: a signal that came as the start-up ended (the loop runs): stop at once.
  Stop run(const Signals& signals, const ScriptRunner& script, double duration_s,
           const char* startup_stop = nullptr);
  /// Logs what the RT thread's event ring holds (also after the loop stopped).
  void log_events();
  /// Reports the lines the rate limits left out.
  void flush_limits();
  [[nodiscard]] const nlohmann::json& trips() const noexcept { return trips_; }
  /// When run() began (the run time of the stats).
  [[nodiscard]] std::chrono::steady_clock::time_point started() const noexcept { return t_start_; }

 private:
  const Config& config_;
  RtLoop* loop_;
  std::vector<AxisUnits> units_;
  std::shared_ptr<spdlog::logger> log_;
  // State changes and trips, each kind rate-limited on its own so a flood of one does not hide
  // the other.
  LogLimiter state_limit_, trip_limit_;
  nlohmann::json trips_ = nlohmann::json::array();
  std::chrono::steady_clock::time_point t_start_{};
};

}  // namespace nanoloop::daemon
