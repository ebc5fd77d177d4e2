// nanoloopd: the loop as a service: config, backend, RT loop, DDS bridge, then the parts in
// daemon/service: the --run script (script_runner.hpp), the supervisor and its signals
// (supervisor.hpp), the stats file (stats_json.hpp). Threads:
//   RT thread      RtLoop: timer, commands in, LoopCore, telemetry out (rt_loop.cpp)
//   command thread the --run script
//   DDS reader     setpoints, trajectories and commands from the lab: validated, into the command
//                  ring, each command answered (dds/bridge.hpp); shares the ring's one producer
//                  slot with the script through a mutex-protected CommandProducer
//   DDS publisher  the telemetry ring's one consumer: Telemetry batches, Status every 100 ms,
//                  and the --run move recorder (with dds.enabled: false, a plain drain thread)
//   DDS design     tune and select-controller, off the reader (dds/bridge.hpp)
//   main           the supervisor: signals, systemd (READY, WATCHDOG, STATUS), shutdown
// DDS: domain dds.domain (--domain overrides), Cyclone configured by CYCLONEDDS_URI as usual, plus
// the dds.security files; without them only a loopback-only network is accepted (or
// dds.allow-insecure: true).
#include <fmt/format.h>
#include <signal.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <systemd/sd-daemon.h>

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

#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/dds/bridge.hpp"
#include "nanoloop/daemon/log_limiter.hpp"
#include "nanoloop/daemon/rt_loop.hpp"
#include "nanoloop/daemon/script.hpp"
#include "nanoloop/daemon/script_runner.hpp"
#include "nanoloop/daemon/security/network.hpp"
#include "nanoloop/daemon/stats_json.hpp"
#include "nanoloop/daemon/supervisor.hpp"
#include "nanoloop/daemon/version.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nl = nanoloop::daemon;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

int main(int argc, char** argv) {
  CLI::App app{"nanoloopd: runs the configured feedback loops in a real-time thread"};
  std::string config_file, stats_file, script_text, script_file;
  double duration_s = 0.0;
  int domain = -1;
  bool check_only = false;
  std::string ip_policy_file;
  std::vector<std::string> ip_allow;
  std::string feedforward_dir;
  auto* config_opt = app.add_option("--config", config_file, "configuration file (YAML)");
  auto* policy_opt = app.add_option("--ip-policy", ip_policy_file,
                                    "print the systemd drop-in (IPAddressAllow=) that lets the "
                                    "unit reach exactly the peers of this Cyclone "
                                    "DDS config file, and exit (README \"Running as a service\")");
  app.add_option("--allow", ip_allow,
                 "with --ip-policy: also allow this address prefix (e.g. 10.0.0.0/24)")
      ->needs(policy_opt);
  policy_opt->excludes(config_opt);
  app.add_option("--stats-json", stats_file,
                 "on exit, write cycles, overruns, faults and loop timing here");
  app.add_option("--run", script_text,
                 "actions to run once the loop runs, e.g. \"arm all; move x step:amplitude=1e-4\"");
  app.add_option("--run-file", script_file, "the same, from a file");
  app.add_option("--duration", duration_s,
                 "stop (as on SIGTERM) after this many seconds; 0: run until signalled")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--feedforward-dir", feedforward_dir,
                 "keep the tables learned by start-learning (`nanoloop move --learn`) in this "
                 "directory, one file per axis, rate and trajectory, and start from them next "
                 "time (default: in memory only, until the daemon stops)");
  app.add_option("--domain", domain, "DDS domain id (overrides dds.domain of the config)")
      ->check(CLI::Range(0, 230));
  app.add_flag(
      "--check", check_only,
      "load and validate the config, judge every controller (the stability gate), print the "
      "verdicts and exit: 0 if it would run, 78 if not; no hardware is opened");
  app.set_version_flag("--version", nl::version_text("nanoloopd"),
                       "print the version and git revision, and exit");
  CLI11_PARSE(app, argc, argv);
  if (!ip_policy_file.empty()) {
    try {
      const std::string uri =
          ip_policy_file.rfind("file://", 0) == 0 ? ip_policy_file : "file://" + ip_policy_file;
      fmt::print("{}", nl::security::ip_policy_dropin(nl::security::read_network_config(uri),
                                                      ip_allow, ip_policy_file));
      return 0;
    } catch (const std::exception& e) {
      fmt::print(stderr, "nanoloopd --ip-policy: {}\n", e.what());
      return 78;
    }
  }
  if (config_file.empty()) {
    fmt::print(stderr,
               "nanoloopd: --config is required (or --ip-policy FILE, --version, --help)\n");
    return 64;
  }
  const auto t_main = Clock::now();

  auto log = spdlog::stderr_color_mt("nanoloopd");
  log->set_pattern("%Y-%m-%d %H:%M:%S.%e nanoloopd %l: %v");

  // Signals are taken synchronously (signalfd): by the start-up below while it waits, then by
  // the supervisor. Blocked before any thread exists, so that every thread inherits the mask and
  // a SIGTERM at any moment is seen within the supervisor's next poll.
  // Signals are taken synchronously (supervisor.hpp): blocked here, before any thread exists,
  // so that every thread inherits the mask.
  std::unique_ptr<nl::Signals> signals;
  try {
    signals = std::make_unique<nl::Signals>();
  } catch (const std::exception& e) {
    log->error("{}", e.what());
    return 71;  // EX_OSERR
  }
  const auto take_signal = [&signals](int timeout_ms) { return signals->take(timeout_ms); };

  // ---- everything that can fail, before the loop exists -------------------------------------
  nl::Config config;
  std::vector<nl::ScriptAction> script;
  std::unique_ptr<nanoloop::hal::Backend> backend;
  try {
    config = nl::load_config(config_file);
    if (!script_file.empty()) {
      std::ifstream f(script_file);
      if (!f) throw std::invalid_argument(fmt::format("--run-file {}: cannot open", script_file));
      script_text += std::string(";") + std::string((std::istreambuf_iterator<char>(f)),
                                                    std::istreambuf_iterator<char>());
    }
    script = nl::parse_script(script_text, config);
    std::vector<std::string> warnings;
    backend = nl::make_backend(
        config, &warnings);  // channels checked, every controller through the stability gate
    for (const std::string& w : warnings) log->warn("{}", w);
  } catch (const std::exception& e) {
    log->error("{}", e.what());
    return 78;  // EX_CONFIG: systemd's RestartPreventExitStatus does not retry a bad config
  }
  for (const nl::AxisConfig& a : config.axes)
    log->info("axis {}: {} controller accepted by the stability gate: {}", a.name,
              a.controller.method(), a.gate_text);
  // ---- DDS Security, safe by default (README "Securing the lab network"): the network config is
  // $CYCLONEDDS_URI; with dds.security its files are added to it; without, only loopback runs
  // unless dds.allow-insecure says so -------------------------------------------------------------
  std::string dds_config_uri;
  if (config.dds.enabled) {
    const char* env = std::getenv("CYCLONEDDS_URI");
    const std::string network = env != nullptr ? env : "";
    std::string why;
    if (config.dds.secure) {
      dds_config_uri = (network.find_first_not_of(" \t\r\n") == std::string::npos ? std::string()
                                                                                  : network + ",") +
                       nl::security::cyclone_security_xml(config.dds.security);
      log->info("DDS Security: identity {} ({}), permissions {}", config.dds.security.certificate,
                nl::security::certificate_subject(config.dds.security.certificate),
                config.dds.security.permissions);
    } else if (!nl::security::loopback_only(network, &why)) {
      if (!config.dds.allow_insecure) {
        log->error(
            "{}: DDS without security on a network that is not loopback-only ({}): anyone who "
            "reaches this "
            "host could arm, move, retune and reset a latched fault, and forge this daemon's "
            "Status and "
            "Replies. Configure dds.security (README \"Securing the lab network\"), use a "
            "loopback-only "
            "CYCLONEDDS_URI, or accept the risk with dds.allow-insecure: true",
            config.file, why);
        return 78;
      }
      log->warn(
          "DDS without security on a network that is not loopback-only ({}): dds.allow-insecure: "
          "true lets "
          "anyone who reaches this host command the hardware and forge its Status",
          why);
    }
  }
  if (check_only) {
    fmt::print("{}: {} axes at {} Hz on the {} backend: would run\n", config.file,
               config.axes.size(), config.rate_hz, config.backend_type);
    for (const nl::AxisConfig& a : config.axes)
      fmt::print("  {} ({} -> {}): {}: {}\n", a.name, a.actuator, a.sensor, a.controller.method(),
                 a.gate_text);
    return 0;
  }

  // The loop's CPU must be one this process may use: with without-privilege: refuse, a CPU it
  // does not have (absent, offline, outside its cpuset or affinity) is a refused real-time
  // resource like SCHED_FIFO; with best-effort the loop runs unpinned.
  bool have_cpu = config.realtime.cpu >= 0;
  if (have_cpu) {
    const nl::rt::SetupResult cpu = nl::rt::check_cpu(config.realtime.cpu);
    if (!cpu.ok() && !config.realtime.best_effort) {
      log->error(
          "loop.realtime.cpu: {}; the configuration says loop.realtime.without-privilege: refuse. "
          "Set "
          "loop.realtime.cpu to one of the CPUs available (-1: do not pin), or without-privilege: "
          "best-effort to run unpinned.",
          cpu.describe());
      return 77;
    }
    if (!cpu.ok())
      log->warn(
          "loop.realtime.cpu: {}; the RT thread runs unpinned (without-privilege: best-effort)",
          cpu.describe());
    have_cpu = cpu.ok();
  }
  // Before any thread exists: every thread but the RT one (DDS, Cyclone's own, the supervisor)
  // leaves the loop's CPU to it; they inherit this mask, the RT thread pins itself.
  if (have_cpu) {
    const nl::rt::SetupResult off = nl::rt::keep_off_cpu(config.realtime.cpu);
    if (off.ok())
      log->info("{}", off.describe());
    else
      log->warn("{}", off.describe());
  }

  std::vector<nl::AxisUnits> units;
  for (const nl::AxisConfig& a : config.axes) units.push_back(nl::axis_units(a, *backend));
  // Moves started by --run and over DDS (stats "moves"): the script thread and the DDS reader add.
  std::mutex moves_mu;
  json moves = json::array();
  std::unique_ptr<nl::RtLoop> loop;
  try {
    loop = std::make_unique<nl::RtLoop>(nl::RtSetup{nl::loop_setup(config), config.realtime},
                                        *backend);
  } catch (const std::exception& e) {
    log->error("cannot start the loop: {}", e.what());
    return 77;  // the backend would not open: retrying will not help
  }
  // ---- DDS: participant, readers and writers before the loop runs (a bad CYCLONEDDS_URI or
  // domain is a configuration error, like a bad YAML file) ------------------------------------
  nl::Recorder recorder;
  nl::dds::CommandProducer producer(*loop);
  std::unique_ptr<nl::dds::Bridge> bridge;
  if (config.dds.enabled) {
    nl::dds::BridgeOptions o;
    o.domain = static_cast<dds_domainid_t>(domain >= 0 ? domain : config.dds.domain);
    o.config_uri = dds_config_uri;  // "" : $CYCLONEDDS_URI as it is
    o.telemetry_decimation = config.dds.telemetry_decimation;
    o.telemetry_batch = config.dds.telemetry_batch;
    o.decimated_every = config.dds.telemetry_decimated_every;
    o.thread_priority = config.dds.thread_priority;  // below the loop's (config.cpp)
    o.feedforward_dir = feedforward_dir;
    o.warn = [log](std::string_view w) { log->warn("{}", w); };
    // Every lease change, never rate-limited: who took the hardware over, and why.
    o.lease_log = [log](std::string_view w) { log->warn("{}", w); };
    // Every accepted change, with the client that asked (rate-limited); moves into the stats.
    o.on_request = [log, &moves, &moves_mu, &loop,
                    limiter = std::make_shared<nl::LogLimiter>()](const nl::dds::JudgedRequest& q) {
      if (!q.outcome.ok()) return;  // rejected: answered and counted, nothing changed
      if (q.kind == "trajectory") {
        const nl::CycleRecord now = loop->latest();
        const std::lock_guard lock(moves_mu);
        moves.push_back({{"source", "dds"},
                         {"client", nl::dds::sanitize(q.client)},
                         {"request_id", q.request_id},
                         {"action", fmt::format("move {} {}", q.axes, q.args)},
                         {"axes", q.axes},
                         {"spec", q.args},
                         {"accepted_cycle", now.cycle},
                         {"accepted_loop_time_s",
                          static_cast<double>(now.cycle) / loop->rt_setup().loop.rate_hz}});
      }
      if (!limiter->allow(Clock::now())) return;
      const std::uint64_t left_out = limiter->suppressed();
      // What a peer sent, escaped and cut (a newline in it would forge a log line).
      log->info(
          "request {} from client '{}': {} {}{} -> {}{}", q.request_id, nl::dds::sanitize(q.client),
          q.kind, nl::dds::sanitize(q.axes), q.args.empty() ? "" : " " + nl::dds::sanitize(q.args),
          nl::dds::sanitize(q.outcome.message, nl::dds::kMaxMessage),
          left_out > 0
              ? fmt::format(" ({} earlier request lines left out by the rate limit)", left_out)
              : "");
    };
    try {
      bridge = std::make_unique<nl::dds::Bridge>(
          config, *loop, producer, o,
          [&recorder](const nl::CycleRecord& r) { recorder.consume(r); });
    } catch (const std::exception& e) {
      log->error("DDS: {}", e.what());
      return 78;
    }
    log->info("DDS: domain {} as '{}', telemetry every {} cycle(s) in batches of {}", o.domain,
              config.name, o.telemetry_decimation, bridge->batch_size());
    log->info("DDS: decimated telemetry for viewers every {} sample(s) (0: off)",
              bridge->decimated_every());
  } else {
    log->info("DDS: off (dds.enabled: false)");
  }
  // ---- the RT thread sets itself up (rt/thread_setup.hpp). Meanwhile the supervisor says every
  // second which step it waits for, and SIGTERM/SIGINT (or --duration) stops the start-up: the
  // loop then never runs and no output is ever written ---------------------------------------
  loop->launch();
  constexpr double kMinStartupS = 5.0;
  const char* startup_stop = nullptr;
  for (auto next_report = Clock::now() + std::chrono::seconds(1);
       loop->setup() == nl::RtLoop::Setup::kPending;) {
    if ((startup_stop = take_signal(20)) != nullptr) break;
    const auto now = Clock::now();
    // --duration bounds the start-up too, but never below what a normal one takes on a loaded
    // machine (mlockall, DDS discovery set-up: a fraction of a second).
    if (duration_s > 0 &&
        now - t_main > std::chrono::duration<double>(std::max(duration_s, kMinStartupS))) {
      startup_stop = "--duration elapsed";
      break;
    }
    if (now >= next_report) {
      const char* step = loop->setup_step();
      std::string why;
      if (step != nullptr && std::string_view(step) == "pin to the loop's CPU") {
        const std::string tasks =
            nl::rt::realtime_tasks_on_cpu(config.realtime.cpu, config.realtime.priority);
        why = fmt::format(": CPU {} is held by {}", config.realtime.cpu,
                          tasks.empty() ? fmt::format("a real-time task of priority >= {}?",
                                                      config.realtime.priority)
                                        : tasks);
      }
      log->warn(
          "start-up: after {:.0f} s the RT thread is still in its setup step '{}'{} (SIGTERM stops "
          "the start-up)",
          std::chrono::duration<double>(now - t_main).count(),
          step != nullptr ? step : "(between steps)", why);
      next_report += std::chrono::seconds(1);
    }
  }
  if (startup_stop != nullptr) {
    const char* step = loop->setup_step();
    log->warn(
        "{} during start-up (RT thread setup step '{}'): the loop will not run, no output was "
        "written",
        startup_stop, step != nullptr ? step : "(between steps)");
    loop->cancel_setup();  // also takes the thread off the loop's CPU: nothing there can hold it
    const auto until = Clock::now() + std::chrono::milliseconds(700);
    while (loop->setup() == nl::RtLoop::Setup::kPending && Clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    if (loop->setup() != nl::RtLoop::Setup::kRunning) {
      const int code =
          std::string_view(startup_stop) == "--duration elapsed" ? 75 : 0;  // EX_TEMPFAIL
      if (!loop->join_for(std::chrono::milliseconds(200))) {
        // Still in a system call (mlockall of a large process): the kernel ends it with the
        // process.
        log->error("the RT thread is still in '{}': exiting without it",
                   step != nullptr ? step : "?");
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
    log->warn(
        "running WITHOUT real-time guarantees (loop.realtime.without-privilege: best-effort):\n{}",
        first.setup);
  } else {
    log->info("RT thread: {}", first.setup);
  }
  log->info("{}: {} axes at {} Hz on the {} backend", config.file, config.axes.size(),
            config.rate_hz, config.backend_type);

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
        if (!res.ok())
          log->warn("telemetry thread: {} (runs with normal scheduling)", res.describe());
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

  // ---- command source: the script (script_runner.hpp) --------------------------------------
  nl::ScriptRunner commands(config, script, *loop, producer, recorder, units, moves_mu, moves, log);
  commands.start();

  // ---- supervisor (supervisor.hpp) -----------------------------------------------------------
  nl::Supervisor supervisor(config, *loop, units, log);
  const nl::Supervisor::Stop stop = supervisor.run(*signals, commands, duration_s, startup_stop);
  const std::string& reason = stop.reason;
  int exit_code = stop.exit_code;
  // ---- shutdown: ramp to safe values in the RT thread, then stop --------------------------
  sd_notify(0, "STOPPING=1");
  log->info("{}: ramping outputs to their safe values", reason);
  const auto t_stop = Clock::now();
  if (bridge) bridge->stop_accepting();
  loop->request_stop();
  quit = true;
  commands.stop();
  if (!loop->join_for(std::chrono::seconds(1))) {
    // A busier real-time task on its CPU starves it: as an ordinary thread elsewhere it can
    // still run its ramp (cycle-driven: 50 ms of loop time) and end.
    log->warn("the RT loop has not ended its stop ramp within 1 s (starved on CPU {}?): {}",
              config.realtime.cpu, loop->release().describe());
    loop->join();
  }
  if (bridge) bridge->stop();  // drains the ring, writes the last batch and Status
  if (telemetry.joinable()) telemetry.join();
  supervisor.log_events();
  supervisor.flush_limits();
  log->info("stopped in {:.1f} ms; {}",
            std::chrono::duration<double, std::milli>(Clock::now() - t_stop).count(),
            nl::state_line(*loop));
  const nl::RtStats s = loop->stats();
  std::uint64_t trip_count = 0;
  for (std::size_t c = 1; c < nl::kFaultCauses; ++c) trip_count += s.loop.trips[c];
  if (!script.empty() && trip_count > 0 && exit_code == 0) {
    log->error("{} trip(s) during the --run: exit {}", trip_count, nl::kExitTripped);
    exit_code = nl::kExitTripped;
  }
  log->info(
      "cycles {}, overruns {}, wake latency p50 {:.1f} / p99 {:.1f} / max {:.1f} us, exec p99 "
      "{:.1f} us",
      s.cycles, s.overruns, static_cast<double>(s.wake_latency.p50_ns) / 1e3,
      static_cast<double>(s.wake_latency.p99_ns) / 1e3,
      static_cast<double>(s.wake_latency.max_ns) / 1e3,
      static_cast<double>(s.exec_time.p99_ns) / 1e3);
  if (!stats_file.empty()) {
    const json j =
        nl::stats_json({config, *loop, bridge.get(),
                        std::chrono::duration<double>(t_stop - supervisor.started()).count(), moves,
                        supervisor.trips(), reason});
    std::ofstream f(stats_file);
    f << j.dump(2) << "\n";
    if (!f) {
      log->error("cannot write --stats-json {}", stats_file);
      return 5;
    }
  }
  return exit_code;
}
