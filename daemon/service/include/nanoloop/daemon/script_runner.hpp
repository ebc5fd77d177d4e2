#pragma once
// nanoloopd's --run script (README "nanoloopd"): an in-process command source on a thread of its
// own, sharing the command ring's producer slot with the DDS reader, and the recorder that keeps
// the telemetry of the axes a `move` measures (fed by the telemetry ring's one consumer).
// Never the RT thread's.

#include <spdlog/spdlog.h>

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/dds/command_producer.hpp"
#include "nanoloop/daemon/rt_loop.hpp"
#include "nanoloop/daemon/script.hpp"
#include "nanoloop/daemon/trip_report.hpp"

namespace nanoloop::daemon {

// Telemetry consumer: keeps the samples of the axes being recorded.
class Recorder {
 public:
  struct Trace {
    std::vector<double> t, ref, meas, err, out;
    std::vector<std::uint8_t> state, cause;
  };
  void begin(const std::vector<std::size_t>& axes) {
    std::lock_guard lock(mu_);
    axes_ = axes;
    traces_.assign(axes.size(), {});
    recording_ = true;
  }
  std::vector<Trace> end() {
    std::lock_guard lock(mu_);
    recording_ = false;
    return std::move(traces_);
  }
  void consume(const CycleRecord& r) {
    std::lock_guard lock(mu_);
    if (!recording_) return;
    for (std::size_t k = 0; k < axes_.size(); ++k) {
      const AxisRecord& a = r.axes[axes_[k]];
      traces_[k].t.push_back(r.t_s);
      traces_[k].ref.push_back(a.sample.reference);
      traces_[k].meas.push_back(a.sample.measurement);
      traces_[k].err.push_back(a.sample.error);
      traces_[k].out.push_back(a.sample.output);
      traces_[k].state.push_back(static_cast<std::uint8_t>(a.state));
      traces_[k].cause.push_back(static_cast<std::uint8_t>(a.cause));
    }
  }

 private:
  std::mutex mu_;
  bool recording_ = false;
  std::vector<std::size_t> axes_;
  std::vector<Trace> traces_;
};

/// "x RUNNING, y FAULT (sensor)": the axes' states for log lines and systemd's STATUS=.
[[nodiscard]] std::string state_line(const RtLoop& loop);

/// Runs the script's actions in order on its own thread (start()); a wait or a move's recording
/// ends early on stop(). A `move` is measured as `nanoloop simulate` measures it, logged, and
/// added to moves (under moves_mu: the DDS reader adds its moves there too).
class ScriptRunner {
 public:
  ScriptRunner(const Config& config, std::vector<ScriptAction> script, RtLoop& loop,
               dds::CommandProducer& producer, Recorder& recorder, std::vector<AxisUnits> units,
               std::mutex& moves_mu, nlohmann::json& moves, std::shared_ptr<spdlog::logger> log);
  ~ScriptRunner() { stop(); }
  ScriptRunner(const ScriptRunner&) = delete;
  ScriptRunner& operator=(const ScriptRunner&) = delete;

  void start();
  /// Ends the script (its current wait cut short) and joins the thread.
  void stop();
  /// An arm did not reach RUNNING: the run failed (exit 4).
  [[nodiscard]] bool failed() const noexcept { return script_failed.load(); }
  /// The script's `stop` action ran.
  [[nodiscard]] bool stopped() const noexcept { return script_stop.load(); }

 private:
  void run();

  const Config& config;
  std::vector<ScriptAction> script;
  RtLoop* loop;
  dds::CommandProducer& producer;
  Recorder& recorder;
  std::vector<AxisUnits> units;
  std::mutex& moves_mu;
  nlohmann::json& moves;
  std::shared_ptr<spdlog::logger> log;
  std::atomic<bool> quit{false};
  std::atomic<bool> script_failed{false};
  std::atomic<bool> script_stop{false};
  std::uint64_t next_id = 1;
  std::thread thread_;
};

}  // namespace nanoloop::daemon
