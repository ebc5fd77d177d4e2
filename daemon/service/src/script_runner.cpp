#include "nanoloop/daemon/script_runner.hpp"

#include <fmt/format.h>

#include <chrono>
#include <optional>

#include "nanoloop/daemon/simulate_command.hpp"
#include "nanoloop/daemon/tracking_metrics.hpp"

namespace nanoloop::daemon {

namespace nl = nanoloop::daemon;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

std::string state_line(const RtLoop& loop) {
  const CycleRecord r = loop.latest();
  std::string s;
  for (std::size_t i = 0; i < r.axis_count; ++i) {
    s += fmt::format("{}{} {}", s.empty() ? "" : ", ", loop.rt_setup().loop.axes[i].name,
                     to_string(r.axes[i].state));
    if (r.axes[i].state == AxisState::kFault) s += fmt::format(" ({})", to_string(r.axes[i].cause));
  }
  return s;
}

ScriptRunner::ScriptRunner(const Config& config_, std::vector<ScriptAction> script_, RtLoop& loop_,
                           dds::CommandProducer& producer_, Recorder& recorder_,
                           std::vector<AxisUnits> units_, std::mutex& moves_mu_, json& moves_,
                           std::shared_ptr<spdlog::logger> log_)
    : config(config_),
      script(std::move(script_)),
      loop(&loop_),
      producer(producer_),
      recorder(recorder_),
      units(std::move(units_)),
      moves_mu(moves_mu_),
      moves(moves_),
      log(std::move(log_)) {}

void ScriptRunner::start() {
  thread_ = std::thread([this] { run(); });
}

void ScriptRunner::stop() {
  quit = true;
  if (thread_.joinable()) thread_.join();
}

void ScriptRunner::run() {
  pthread_setname_np(pthread_self(), "nanoloop-script");
  // A wait in the script ends early on a stop: SIGTERM is not held up by `wait 60`.
  const auto nap = [&](double seconds) {
    const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                          std::chrono::duration<double>(seconds));
    for (auto now = Clock::now(); !quit.load() && now < until; now = Clock::now())
      std::this_thread::sleep_for(
          std::min<Clock::duration>(std::chrono::milliseconds(10), until - now));
  };
  const auto push = [&](nl::Command c) {
    c.id = next_id++;
    while (!producer.try_push(c) && !quit.load())
      std::this_thread::sleep_for(std::chrono::microseconds(100));
  };
  for (const nl::ScriptAction& a : script) {
    if (quit.load()) return;
    using K = nl::ScriptAction::Kind;
    // The script is the client here: its changes of state are logged like a DDS client's.
    if (a.kind == K::kMove)
      log->info("--run action '{}' (request {})", a.text, next_id);
    else if (a.kind == K::kArm || a.kind == K::kDisarm || a.kind == K::kReset)
      log->info("--run action '{}' (requests {}..{})", a.text, next_id,
                next_id + a.axes.size() - 1);
    switch (a.kind) {
      case K::kArm:
      case K::kDisarm:
      case K::kReset:
        for (std::size_t ax : a.axes) {
          nl::Command c;
          c.kind = a.kind == K::kArm      ? nl::Command::Kind::kArm
                   : a.kind == K::kDisarm ? nl::Command::Kind::kDisarm
                                          : nl::Command::Kind::kResetFault;
          c.axis = static_cast<std::uint8_t>(ax);
          push(c);
        }
        if (a.kind == K::kArm) {
          const auto until = Clock::now() + std::chrono::seconds(1);
          bool all = false;
          while (!all && Clock::now() < until && !quit.load()) {
            std::this_thread::sleep_for(std::chrono::milliseconds(1));
            const nl::CycleRecord r = loop->latest();
            all = true;
            for (std::size_t ax : a.axes) all = all && r.axes[ax].state == nl::AxisState::kRunning;
          }
          if (!all) {
            log->error("'{}': the axes did not reach RUNNING within 1 s: {}", a.text,
                       state_line(*loop));
            script_failed = true;
            return;
          }
          log->info("'{}': {}", a.text, state_line(*loop));
        }
        break;
      case K::kSetpoint: {
        nl::Command c;
        c.kind = nl::Command::Kind::kSetpoint;
        c.axis = static_cast<std::uint8_t>(a.axes[0]);
        c.value = a.value;
        push(c);
        break;
      }
      case K::kMove: {
        nl::Command c;
        c.kind = nl::Command::Kind::kTrajectory;
        c.axis = static_cast<std::uint8_t>(a.axes[0]);
        if (a.axes.size() > 1) c.axis2 = static_cast<std::uint8_t>(a.axes[1]);
        c.trajectory = a.trajectory;
        std::vector<double> start;
        const nl::CycleRecord before = loop->latest();
        for (std::size_t ax : a.axes) start.push_back(before.axes[ax].sample.reference);
        recorder.begin(a.axes);
        push(c);
        nap(a.record_s);
        const std::vector<Recorder::Trace> traces = recorder.end();
        // Measured as `nanoloop simulate` and `nanoloop move` do (simulate_command.hpp,
        // tracking_metrics.hpp): from the cycle the move starts in, for the recorded window.
        json m = {{"action", a.text}, {"source", "run"}};
        try {
          const std::size_t n = traces.empty() ? 0 : traces[0].t.size();
          const std::optional<std::size_t> k0 = nl::move_start(
              n, [&](std::size_t k, std::size_t i) { return traces[i].ref[k]; }, start, 0,
              a.trajectory.kind() != nl::TrajectoryKind::kStep);
          if (!k0) throw std::invalid_argument("the reference never moved");
          nl::SimulationResult res;
          res.trajectory = a.trajectory;
          res.duration_s = a.record_s;
          res.rate_hz = config.rate_hz;
          res.cycles = n - *k0;
          res.status_column = "state";
          const auto from_k0 = [&](const auto& v) {
            return std::vector(v.begin() + static_cast<std::ptrdiff_t>(*k0), v.end());
          };
          for (std::size_t k = 0; k < a.axes.size(); ++k) {
            const Recorder::Trace& t = traces[k];
            nl::AxisTrace x;
            x.name = config.axes[a.axes[k]].name;
            x.start_reference = start[k];
            x.units = units[a.axes[k]];
            x.t_s = from_k0(t.t);
            x.reference = from_k0(t.ref);
            x.measurement = from_k0(t.meas);
            x.error = from_k0(t.err);
            x.output = from_k0(t.out);
            x.sensor_status = from_k0(t.state);
            res.axes.push_back(std::move(x));
          }
          // A trip in the move: its cause as the loop recorded it in the tripping cycle.
          nl::mark_trips_from_states(res, [&](std::size_t i) {
            const std::optional<std::size_t> f = nl::first_fault(res.axes[i].sensor_status);
            return f ? static_cast<nl::FaultCause>(traces[i].cause[*k0 + *f])
                     : nl::FaultCause::kNone;
          });
          const json axes = nl::metrics_json(res)["axes"];
          for (const nl::AxisTrace& x : res.axes) {
            m[x.name] = axes[x.name];
            m[x.name]["samples"] = x.t_s.size();
            log->info("'{}': {} ({} samples)", a.text, nl::axis_metrics_text(x.name, m[x.name]),
                      x.t_s.size());
          }
          for (const std::string& line : nl::trip_lines(res)) log->error("'{}': {}", a.text, line);
        } catch (const std::exception& e) {
          log->error("'{}': cannot measure the move: {}", a.text, e.what());
          for (std::size_t ax : a.axes) m[config.axes[ax].name] = {{"error", e.what()}};
        }
        {
          const std::lock_guard lock(moves_mu);
          moves.push_back(m);
        }
        break;
      }
      case K::kWait:
        nap(a.value);
        break;
      case K::kStop:
        script_stop = true;
        return;
      case K::kDebugStall:
        log->warn("'{}': stalling the RT thread on purpose (test hook)", a.text);
        loop->debug_stall();
        break;
    }
  }
}

}  // namespace nanoloop::daemon
