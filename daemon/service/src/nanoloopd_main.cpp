// nanoloopd: the loop as a service. Threads:
//   RT thread      RtLoop: timer, commands in, LoopCore, telemetry out (rt_loop.cpp)
//   command thread the --run script
//   DDS reader     setpoints, trajectories and commands from the lab: validated, into the command
//                  ring, each command answered (dds/bridge.hpp); shares the ring's one producer
//                  slot with the script through a mutex-protected CommandProducer
//   DDS publisher  the telemetry ring's one consumer: Telemetry batches, Status every 100 ms,
//                  and the --run move recorder (with dds.enabled: false, a plain drain thread)
//   main           the supervisor: signals, systemd (READY, WATCHDOG, STATUS), shutdown
// DDS: domain dds.domain (--domain overrides), Cyclone configured by CYCLONEDDS_URI as usual, plus
// the dds.security files; without them only a loopback-only network is accepted (or
// dds.allow-insecure: true).
#include <fmt/format.h>
#include <signal.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <sys/signalfd.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>
#include <poll.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/dds/bridge.hpp"
#include "nanoloop/daemon/rt_loop.hpp"
#include "nanoloop/daemon/script.hpp"
#include "nanoloop/daemon/simulate_command.hpp"
#include "nanoloop/daemon/tracking_metrics.hpp"
#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/version.hpp"
#include "nanoloop/daemon/log_limiter.hpp"
#include "nanoloop/daemon/trip_report.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nl = nanoloop::daemon;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

json summary_json(const nl::rt::LatencySummary& s) {
  return {{"min", s.min_ns}, {"p50", s.p50_ns}, {"p99", s.p99_ns}, {"p999", s.p999_ns}, {"max", s.max_ns},
          {"mean", s.mean_ns}, {"count", s.count}};
}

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
  void consume(const nl::CycleRecord& r) {
    std::lock_guard lock(mu_);
    if (!recording_) return;
    for (std::size_t k = 0; k < axes_.size(); ++k) {
      const nl::AxisRecord& a = r.axes[axes_[k]];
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

std::string state_line(const nl::RtLoop& loop) {
  const nl::CycleRecord r = loop.latest();
  std::string s;
  for (std::size_t i = 0; i < r.axis_count; ++i) {
    s += fmt::format("{}{} {}", s.empty() ? "" : ", ", loop.rt_setup().loop.axes[i].name, nl::to_string(r.axes[i].state));
    if (r.axes[i].state == nl::AxisState::kFault) s += fmt::format(" ({})", nl::to_string(r.axes[i].cause));
  }
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"nanoloopd: runs the configured feedback loops in a real-time thread"};
  std::string config_file, stats_file, script_text, script_file;
  double duration_s = 0.0;
  int domain = -1;
  bool check_only = false;
  app.add_option("--config", config_file, "configuration file (YAML)")->required();
  app.add_option("--stats-json", stats_file, "on exit, write cycles, overruns, faults and loop timing here");
  app.add_option("--run", script_text, "actions to run once the loop runs, e.g. \"arm all; move x step:amplitude=1e-4\"");
  app.add_option("--run-file", script_file, "the same, from a file");
  app.add_option("--duration", duration_s, "stop (as on SIGTERM) after this many seconds; 0: run until signalled")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--domain", domain, "DDS domain id (overrides dds.domain of the config)")->check(CLI::Range(0, 230));
  app.add_flag("--check", check_only,
               "load and validate the config, judge every controller (the stability gate), print the "
               "verdicts and exit: 0 if it would run, 78 if not; no hardware is opened");
  app.set_version_flag("--version", nl::version_text("nanoloopd"), "print the version and git revision, and exit");
  CLI11_PARSE(app, argc, argv);
  const auto t_main = Clock::now();

  auto log = spdlog::stderr_color_mt("nanoloopd");
  log->set_pattern("%Y-%m-%d %H:%M:%S.%e nanoloopd %l: %v");

  // Signals are taken synchronously (signalfd): by the start-up below while it waits, then by
  // the supervisor. Blocked before any thread exists, so that every thread inherits the mask and
  // a SIGTERM at any moment is seen within the supervisor's next poll.
  // Every terminating signal a person or the system sends goes through the same safe ramp and
  // stats file: SIGTERM (systemd, kill), SIGINT (Ctrl-C), SIGHUP (the SSH session or terminal
  // closed), SIGQUIT (Ctrl-\). Not SIGABRT: systemd's watchdog sends it for a core dump.
  sigset_t signals;
  sigemptyset(&signals);
  for (const int sig : {SIGTERM, SIGINT, SIGHUP, SIGQUIT}) sigaddset(&signals, sig);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  const int sfd = signalfd(-1, &signals, SFD_CLOEXEC);
  const auto take_signal = [sfd](int timeout_ms) -> const char* {
    pollfd p{sfd, POLLIN, 0};
    if (poll(&p, 1, timeout_ms) <= 0) return nullptr;
    signalfd_siginfo si{};
    if (read(sfd, &si, sizeof si) != static_cast<ssize_t>(sizeof si)) return nullptr;
    switch (si.ssi_signo) {
      case SIGTERM: return "SIGTERM";
      case SIGINT: return "SIGINT";
      case SIGHUP: return "SIGHUP";
      case SIGQUIT: return "SIGQUIT";
      default: return "signal";
    }
  };

  // ---- everything that can fail, before the loop exists -------------------------------------
  nl::Config config;
  std::vector<nl::ScriptAction> script;
  std::unique_ptr<nanoloop::hal::Backend> backend;
  try {
    config = nl::load_config(config_file);
    if (!script_file.empty()) {
      std::ifstream f(script_file);
      if (!f) throw std::invalid_argument(fmt::format("--run-file {}: cannot open", script_file));
      script_text += std::string(";") + std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    }
    script = nl::parse_script(script_text, config);
    std::vector<std::string> warnings;
    backend = nl::make_backend(config, &warnings);  // channels checked, every controller through the stability gate
    for (const std::string& w : warnings) log->warn("{}", w);
  } catch (const std::exception& e) {
    log->error("{}", e.what());
    return 78;  // EX_CONFIG: systemd's RestartPreventExitStatus does not retry a bad config
  }
  for (const nl::AxisConfig& a : config.axes)
    log->info("axis {}: {} controller accepted by the stability gate: {}", a.name, a.controller.method(),
              a.gate_text);
  // ---- DDS Security, safe by default (README "Securing the lab network"): the network config is
  // $CYCLONEDDS_URI; with dds.security its files are added to it; without, only loopback runs
  // unless dds.allow-insecure says so -------------------------------------------------------------
  std::string dds_config_uri;
  if (config.dds.enabled) {
    const char* env = std::getenv("CYCLONEDDS_URI");
    const std::string network = env != nullptr ? env : "";
    std::string why;
    if (config.dds.secure) {
      dds_config_uri = (network.find_first_not_of(" \t\r\n") == std::string::npos ? std::string() : network + ",") +
                       nl::security::cyclone_security_xml(config.dds.security);
      log->info("DDS Security: identity {} ({}), permissions {}", config.dds.security.certificate,
                nl::security::certificate_subject(config.dds.security.certificate), config.dds.security.permissions);
    } else if (!nl::security::loopback_only(network, &why)) {
      if (!config.dds.allow_insecure) {
        log->error("{}: DDS without security on a network that is not loopback-only ({}): anyone who reaches this "
                   "host could arm, move, retune and reset a latched fault, and forge this daemon's Status and "
                   "Replies. Configure dds.security (README \"Securing the lab network\"), use a loopback-only "
                   "CYCLONEDDS_URI, or accept the risk with dds.allow-insecure: true",
                   config.file, why);
        return 78;
      }
      log->warn("DDS without security on a network that is not loopback-only ({}): dds.allow-insecure: true lets "
                "anyone who reaches this host command the hardware and forge its Status", why);
    }
  }
  if (check_only) {
    fmt::print("{}: {} axes at {} Hz on the {} backend: would run\n", config.file, config.axes.size(),
               config.rate_hz, config.backend_type);
    for (const nl::AxisConfig& a : config.axes)
      fmt::print("  {} ({} -> {}): {}: {}\n", a.name, a.actuator, a.sensor, a.controller.method(), a.gate_text);
    return 0;
  }

  // The loop's CPU must be one this process may use: with without-privilege: refuse, a CPU it
  // does not have (absent, offline, outside its cpuset or affinity) is a refused real-time
  // resource like SCHED_FIFO; with best-effort the loop runs unpinned.
  bool have_cpu = config.realtime.cpu >= 0;
  if (have_cpu) {
    const nl::rt::SetupResult cpu = nl::rt::check_cpu(config.realtime.cpu);
    if (!cpu.ok() && !config.realtime.best_effort) {
      log->error("loop.realtime.cpu: {}; the configuration says loop.realtime.without-privilege: refuse. Set "
                 "loop.realtime.cpu to one of the CPUs available (-1: do not pin), or without-privilege: "
                 "best-effort to run unpinned.", cpu.describe());
      return 77;
    }
    if (!cpu.ok()) log->warn("loop.realtime.cpu: {}; the RT thread runs unpinned (without-privilege: best-effort)", cpu.describe());
    have_cpu = cpu.ok();
  }
  // Before any thread exists: every thread but the RT one (DDS, Cyclone's own, the supervisor)
  // leaves the loop's CPU to it; they inherit this mask, the RT thread pins itself.
  if (have_cpu) {
    const nl::rt::SetupResult off = nl::rt::keep_off_cpu(config.realtime.cpu);
    if (off.ok()) log->info("{}", off.describe());
    else log->warn("{}", off.describe());
  }

  std::vector<nl::AxisUnits> units;
  for (const nl::AxisConfig& a : config.axes) units.push_back(nl::axis_units(a, *backend));
  // Moves started by --run and over DDS (stats "moves"): the script thread and the DDS reader add.
  std::mutex moves_mu;
  json moves = json::array();
  std::unique_ptr<nl::RtLoop> loop;
  try {
    loop = std::make_unique<nl::RtLoop>(nl::RtSetup{nl::loop_setup(config), config.realtime}, *backend);
  } catch (const std::exception& e) {
    log->error("cannot start the loop: {}", e.what());
    return 77;  // the backend would not open: retrying will not help
  }
  // ---- DDS: participant, readers and writers before the loop runs (a bad CYCLONEDDS_URI or
  // domain is a configuration error, like a bad YAML file) ------------------------------------
  Recorder recorder;
  nl::dds::CommandProducer producer(*loop);
  std::unique_ptr<nl::dds::Bridge> bridge;
  if (config.dds.enabled) {
    nl::dds::BridgeOptions o;
    o.domain = static_cast<dds_domainid_t>(domain >= 0 ? domain : config.dds.domain);
    o.config_uri = dds_config_uri;  // "" : $CYCLONEDDS_URI as it is
    o.telemetry_decimation = config.dds.telemetry_decimation;
    o.telemetry_batch = config.dds.telemetry_batch;
    o.thread_priority = config.dds.thread_priority;  // below the loop's (config.cpp)
    o.warn = [log](std::string_view w) { log->warn("{}", w); };
    // Every lease change, never rate-limited: who took the hardware over, and why.
    o.lease_log = [log](std::string_view w) { log->warn("{}", w); };
    // Every accepted change, with the client that asked (rate-limited); moves into the stats.
    o.on_request = [log, &moves, &moves_mu, &loop, limiter = std::make_shared<nl::LogLimiter>()](
                       const nl::dds::JudgedRequest& q) {
      if (!q.outcome.ok()) return;  // rejected: answered and counted, nothing changed
      if (q.kind == "trajectory") {
        const nl::CycleRecord now = loop->latest();
        const std::lock_guard lock(moves_mu);
        moves.push_back({{"source", "dds"}, {"client", nl::dds::sanitize(q.client)}, {"request_id", q.request_id},
                         {"action", fmt::format("move {} {}", q.axes, q.args)},
                         {"axes", q.axes}, {"spec", q.args}, {"accepted_cycle", now.cycle},
                         {"accepted_loop_time_s", static_cast<double>(now.cycle) / loop->rt_setup().loop.rate_hz}});
      }
      if (!limiter->allow(Clock::now())) return;
      const std::uint64_t left_out = limiter->suppressed();
      // What a peer sent, escaped and cut (a newline in it would forge a log line).
      log->info("request {} from client '{}': {} {}{} -> {}{}", q.request_id, nl::dds::sanitize(q.client),
                q.kind, nl::dds::sanitize(q.axes), q.args.empty() ? "" : " " + nl::dds::sanitize(q.args),
                nl::dds::sanitize(q.outcome.message, nl::dds::kMaxMessage),
                left_out > 0 ? fmt::format(" ({} earlier request lines left out by the rate limit)", left_out) : "");
    };
    try {
      bridge = std::make_unique<nl::dds::Bridge>(config, *loop, producer, o, [&recorder](const nl::CycleRecord& r) { recorder.consume(r); });
    } catch (const std::exception& e) {
      log->error("DDS: {}", e.what());
      return 78;
    }
    log->info("DDS: domain {} as '{}', telemetry every {} cycle(s) in batches of {}", o.domain, config.name,
              o.telemetry_decimation, bridge->batch_size());
  } else {
    log->info("DDS: off (dds.enabled: false)");
  }
  // ---- the RT thread sets itself up (rt/thread_setup.hpp). Meanwhile the supervisor says every
  // second which step it waits for, and SIGTERM/SIGINT (or --duration) stops the start-up: the
  // loop then never runs and no output is ever written ---------------------------------------
  loop->launch();
  constexpr double kMinStartupS = 5.0;
  const char* startup_stop = nullptr;
  for (auto next_report = Clock::now() + std::chrono::seconds(1); loop->setup() == nl::RtLoop::Setup::kPending;) {
    if ((startup_stop = take_signal(20)) != nullptr) break;
    const auto now = Clock::now();
    // --duration bounds the start-up too, but never below what a normal one takes on a loaded
    // machine (mlockall, DDS discovery set-up: a fraction of a second).
    if (duration_s > 0 && now - t_main > std::chrono::duration<double>(std::max(duration_s, kMinStartupS))) {
      startup_stop = "--duration elapsed";
      break;
    }
    if (now >= next_report) {
      const char* step = loop->setup_step();
      std::string why;
      if (step != nullptr && std::string_view(step) == "pin to the loop's CPU") {
        const std::string tasks = nl::rt::realtime_tasks_on_cpu(config.realtime.cpu, config.realtime.priority);
        why = fmt::format(": CPU {} is held by {}", config.realtime.cpu,
                          tasks.empty() ? fmt::format("a real-time task of priority >= {}?", config.realtime.priority) : tasks);
      }
      log->warn("start-up: after {:.0f} s the RT thread is still in its setup step '{}'{} (SIGTERM stops the start-up)",
                std::chrono::duration<double>(now - t_main).count(), step != nullptr ? step : "(between steps)", why);
      next_report += std::chrono::seconds(1);
    }
  }
  if (startup_stop != nullptr) {
    const char* step = loop->setup_step();
    log->warn("{} during start-up (RT thread setup step '{}'): the loop will not run, no output was written",
              startup_stop, step != nullptr ? step : "(between steps)");
    loop->cancel_setup();  // also takes the thread off the loop's CPU: nothing there can hold it
    const auto until = Clock::now() + std::chrono::milliseconds(700);
    while (loop->setup() == nl::RtLoop::Setup::kPending && Clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    if (loop->setup() != nl::RtLoop::Setup::kRunning) {
      const int code = std::string_view(startup_stop) == "--duration elapsed" ? 75 : 0;  // EX_TEMPFAIL
      if (!loop->join_for(std::chrono::milliseconds(200))) {
        // Still in a system call (mlockall of a large process): the kernel ends it with the process.
        log->error("the RT thread is still in '{}': exiting without it", step != nullptr ? step : "?");
        log->flush();
        std::_Exit(code);
      }
      return code;
    }
    // It got past its last step as the stop came: the loop runs, and stops as on SIGTERM below.
  }
  if (loop->setup() == nl::RtLoop::Setup::kRefused) {
    loop->join();
    log->error("cannot start the loop: {}", loop->setup_report());
    return 77;  // refused real-time: retrying will not help
  }
  const nl::RtStats first = loop->stats();
  if (!first.realtime) {
    log->warn("running WITHOUT real-time guarantees (loop.realtime.without-privilege: best-effort):\n{}", first.setup);
  } else {
    log->info("RT thread: {}", first.setup);
  }
  log->info("{}: {} axes at {} Hz on the {} backend", config.file, config.axes.size(), config.rate_hz, config.backend_type);

  // ---- telemetry consumer: the DDS publisher, or a plain drain without DDS --------------------
  std::atomic<bool> quit{false};
  std::thread telemetry;
  if (bridge) {
    bridge->start();
  } else {
    telemetry = std::thread([&] {
      pthread_setname_np(pthread_self(), "nanoloop-drain");
      // Like the DDS threads: above ordinary load, below the loop (the ring holds 164 ms).
      const int priority = config.dds.thread_priority;
      if (priority > 0) {
        const nl::rt::SetupResult res = nl::rt::set_fifo_priority(priority);
        if (!res.ok()) log->warn("telemetry thread: {} (runs with normal scheduling)", res.describe());
      }
      nl::CycleRecord r;
      while (!quit.load()) {
        bool any = false;
        while (loop->pop(r)) {
          recorder.consume(r);
          any = true;
        }
        if (!any) std::this_thread::sleep_for(std::chrono::microseconds(500));
      }
    });
  }

  // ---- command source: the script -----------------------------------------------------------
  std::atomic<bool> script_failed{false};
  std::atomic<bool> script_stop{false};
  std::uint64_t next_id = 1;
  std::thread commands([&] {
    pthread_setname_np(pthread_self(), "nanoloop-script");
    // A wait in the script ends early on a stop: SIGTERM is not held up by `wait 60`.
    const auto nap = [&](double seconds) {
      const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
      for (auto now = Clock::now(); !quit.load() && now < until; now = Clock::now())
        std::this_thread::sleep_for(std::min<Clock::duration>(std::chrono::milliseconds(10), until - now));
    };
    const auto push = [&](nl::Command c) {
      c.id = next_id++;
      while (!producer.try_push(c) && !quit.load()) std::this_thread::sleep_for(std::chrono::microseconds(100));
    };
    for (const nl::ScriptAction& a : script) {
      if (quit.load()) return;
      using K = nl::ScriptAction::Kind;
      // The script is the client here: its changes of state are logged like a DDS client's.
      if (a.kind == K::kMove)
        log->info("--run action '{}' (request {})", a.text, next_id);
      else if (a.kind == K::kArm || a.kind == K::kDisarm || a.kind == K::kReset)
        log->info("--run action '{}' (requests {}..{})", a.text, next_id, next_id + a.axes.size() - 1);
      switch (a.kind) {
        case K::kArm:
        case K::kDisarm:
        case K::kReset:
          for (std::size_t ax : a.axes) {
            nl::Command c;
            c.kind = a.kind == K::kArm ? nl::Command::Kind::kArm
                     : a.kind == K::kDisarm ? nl::Command::Kind::kDisarm : nl::Command::Kind::kResetFault;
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
              log->error("'{}': the axes did not reach RUNNING within 1 s: {}", a.text, state_line(*loop));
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
            const auto from_k0 = [&](const auto& v) { return std::vector(v.begin() + static_cast<std::ptrdiff_t>(*k0), v.end()); };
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
              return f ? static_cast<nl::FaultCause>(traces[i].cause[*k0 + *f]) : nl::FaultCause::kNone;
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
  });

  // ---- supervisor ---------------------------------------------------------------------------
  std::uint64_t watchdog_us = 0;
  const bool watchdog = sd_watchdog_enabled(0, &watchdog_us) > 0;
  sd_notify(0, "READY=1");
  log->info("running{}", watchdog ? fmt::format("; systemd watchdog every {} ms", watchdog_us / 1000) : "");
  const auto t_start = Clock::now();
  auto last_ping = Clock::now();
  auto last_status = Clock::now();
  auto last_beat_change = Clock::now();
  std::uint64_t last_beat = loop->heartbeat();
  bool stalled_reported = false;
  // State changes and trips from the RT thread's event ring, logged here (never there), each
  // kind rate-limited on its own so a flood of one does not hide the other.
  nl::LogLimiter state_limit, trip_limit;
  json trips = json::array();
  const auto left_out = [](nl::LogLimiter& l) {
    return l.suppressed() > 0 ? fmt::format(" ({} earlier lines left out by the rate limit)", l.suppressed()) : std::string();
  };
  const auto log_events = [&] {
    nl::AxisEvent e;
    while (loop->pop_event(e)) {
      const std::string& axis = config.axes[e.axis].name;
      if (e.to == nl::AxisState::kFault) {
        nl::TripReport t;
        t.axis = axis;
        t.cause = e.trip.cause;
        t.cycle = e.trip.cycle;
        t.t_s = e.trip.t_s;
        t.detail = e.trip;
        t.units = units[e.axis];
        if (trips.size() < 100) trips.push_back(nl::trip_json(t));
        if (trip_limit.allow(Clock::now())) log->error("{}{}", nl::trip_text(t), left_out(trip_limit));
        continue;
      }
      if (!state_limit.allow(Clock::now())) continue;
      log->info("axis {}: {} -> {} at cycle {} (loop time {:.6f} s){}{}", axis, nl::to_string(e.from),
                nl::to_string(e.to), e.cycle, e.t_s,
                e.command_id != 0 ? fmt::format(", last request applied {}", e.command_id) : std::string(),
                left_out(state_limit));
    }
  };
  int exit_code = 0;
  std::string reason = "finished";
  for (;;) {
    if (startup_stop != nullptr) {
      reason = startup_stop;
      break;
    }
    if (const char* sig = take_signal(20)) {
      reason = sig;
      break;
    }
    log_events();
    const auto now = Clock::now();
    const std::uint64_t beat = loop->heartbeat();
    if (beat != last_beat) {
      last_beat = beat;
      last_beat_change = now;
      if (stalled_reported) log->warn("RT loop moving again at cycle {}", beat);
      stalled_reported = false;
    }
    const bool healthy = now - last_beat_change < std::chrono::milliseconds(200);
    if (!healthy && !stalled_reported) {
      log->error("RT loop stalled at cycle {}: systemd watchdog pings stopped", beat);
      stalled_reported = true;
    }
    if (watchdog && healthy && now - last_ping > std::chrono::microseconds(watchdog_us / 4)) {
      sd_notify(0, "WATCHDOG=1");
      last_ping = now;
    }
    if (now - last_status > std::chrono::seconds(1)) {
      const nl::RtStats s = loop->stats();
      sd_notifyf(0, "STATUS=%s | %.0f Hz | cycles %llu | overruns %llu | wake p99 %.1f us", state_line(*loop).c_str(),
                 config.rate_hz, static_cast<unsigned long long>(s.cycles), static_cast<unsigned long long>(s.overruns),
                 static_cast<double>(s.wake_latency.p99_ns) / 1e3);
      last_status = now;
    }
    if (script_failed) {
      reason = "script failed";
      exit_code = 4;
      break;
    }
    if (script_stop) {
      reason = "stop in --run";
      break;
    }
    if (duration_s > 0 && now - t_start > std::chrono::duration<double>(duration_s)) {
      reason = "--duration elapsed";
      break;
    }
    if (loop->finished()) {
      reason = "the loop ended";
      break;
    }
  }
  // ---- shutdown: ramp to safe values in the RT thread, then stop --------------------------
  sd_notify(0, "STOPPING=1");
  log->info("{}: ramping outputs to their safe values", reason);
  const auto t_stop = Clock::now();
  if (bridge) bridge->stop_accepting();
  loop->request_stop();
  quit = true;
  commands.join();
  if (!loop->join_for(std::chrono::seconds(1))) {
    // A busier real-time task on its CPU starves it: as an ordinary thread elsewhere it can
    // still run its ramp (cycle-driven: 50 ms of loop time) and end.
    log->warn("the RT loop has not ended its stop ramp within 1 s (starved on CPU {}?): {}", config.realtime.cpu,
              loop->release().describe());
    loop->join();
  }
  if (bridge) bridge->stop();  // drains the ring, writes the last batch and Status
  if (telemetry.joinable()) telemetry.join();
  log_events();
  for (nl::LogLimiter* l : {&state_limit, &trip_limit})
    if (const std::uint64_t n = l->flush(); n > 0) log->warn("{} state or trip lines left out by the rate limit", n);
  log->info("stopped in {:.1f} ms; {}", std::chrono::duration<double, std::milli>(Clock::now() - t_stop).count(),
            state_line(*loop));
  const nl::RtStats s = loop->stats();
  std::uint64_t trip_count = 0;
  for (std::size_t c = 1; c < nl::kFaultCauses; ++c) trip_count += s.loop.trips[c];
  if (!script.empty() && trip_count > 0 && exit_code == 0) {
    log->error("{} trip(s) during the --run: exit {}", trip_count, nl::kExitTripped);
    exit_code = nl::kExitTripped;
  }
  log->info("cycles {}, overruns {}, wake latency p50 {:.1f} / p99 {:.1f} / max {:.1f} us, exec p99 {:.1f} us",
            s.cycles, s.overruns, static_cast<double>(s.wake_latency.p50_ns) / 1e3,
            static_cast<double>(s.wake_latency.p99_ns) / 1e3, static_cast<double>(s.wake_latency.max_ns) / 1e3,
            static_cast<double>(s.exec_time.p99_ns) / 1e3);
  if (!stats_file.empty()) {
    json faults = json::object();
    for (std::size_t c = 1; c < nl::kFaultCauses; ++c)
      faults[std::string(nl::to_string(static_cast<nl::FaultCause>(c)))] = s.loop.trips[c];
    json dds_json = {{"enabled", bridge != nullptr}};
    if (bridge) {
      const nl::dds::Bridge::Counters c = bridge->counters();
      dds_json["domain"] = bridge->participant().domain();
      dds_json["requests_accepted"] = bridge->handler().accepted();
      dds_json["requests_rejected"] = bridge->handler().rejected();
      dds_json["other_daemon_samples"] = bridge->handler().other_daemon();
      dds_json["replies"] = c.replies;
      dds_json["telemetry_messages"] = c.telemetry_messages;
      dds_json["telemetry_samples"] = c.telemetry_samples;
      dds_json["telemetry_batch"] = bridge->batch_size();
      dds_json["status_messages"] = c.status_messages;
      dds_json["write_errors"] = c.write_errors;
      dds_json["publisher_cpu_s"] = c.publisher_cpu_s;  // CPU time of the threads, whole run
      dds_json["reader_cpu_s"] = c.reader_cpu_s;
      dds_json["clients_remembered"] = c.clients_remembered;
      dds_json["clients_evicted"] = c.clients_evicted;
    }
    json axes = json::object();
    const nl::CycleRecord last = loop->latest();
    for (std::size_t i = 0; i < config.axes.size(); ++i)
      axes[config.axes[i].name] = {{"state", nl::to_string(last.axes[i].state)}, {"cause", nl::to_string(last.axes[i].cause)}};
    const json j = {{"rate_hz", config.rate_hz},
                    {"run_time_s", std::chrono::duration<double>(t_stop - t_start).count()},
                    {"cycles", s.cycles},
                    {"overruns", s.overruns},
                    {"skipped_periods", s.skipped_periods},
                    {"faults", faults},
                    {"wake_latency_ns", summary_json(s.wake_latency)},
                    {"exec_time_ns", summary_json(s.exec_time)},
                    {"period_ns", summary_json(s.period)},
                    {"telemetry_dropped", s.telemetry_dropped},
                    {"commands_applied", s.loop.commands_applied},
                    {"commands_ignored", s.loop.commands_ignored},
                    {"realtime", s.realtime},
                    {"wait", config.realtime.wait == nl::rt::WaitMode::hybrid ? "hybrid" : "sleep"},
                    {"rt_thread", {{"allocations", s.rt_allocations.allocations},
                                   {"minor_page_faults", s.rt_page_faults.minor},
                                   {"major_page_faults", s.rt_page_faults.major}}},
                    {"axes", axes},
                    {"moves", moves},
                    {"trips", trips},
                    {"events_dropped", s.events_dropped},
                    {"dds", dds_json},
                    {"stop_reason", reason}};
    std::ofstream f(stats_file);
    f << j.dump(2) << "\n";
    if (!f) {
      log->error("cannot write --stats-json {}", stats_file);
      return 5;
    }
  }
  return exit_code;
}
