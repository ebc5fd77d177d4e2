// The `nanoloop` client subcommands: wiring, and the ones that are one request each.
// move, record and scope (the telemetry consumers) are in telemetry_commands.cpp.
#include "nanoloop/daemon/client/commands.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <cerrno>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <vector>

#include "nanoloop/daemon/client/axis_info.hpp"
#include "nanoloop/daemon/client/detail.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/dds/protocol.hpp"
#include "nanoloop/hal/parse.hpp"

namespace nanoloop::daemon {

namespace client::detail {

namespace {
std::atomic<bool> g_interrupted{false};
void on_sigint(int) { g_interrupted.store(true); }
}  // namespace

void install_interrupt_handler() {
  struct sigaction sa {};
  sa.sa_handler = on_sigint;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

bool interrupted() noexcept { return g_interrupted.load(); }

namespace {
// The Common of every client subcommand: the options on the app (--daemon, --domain, --timeout)
// fill all of them; the one subcommand that runs reads its own.
std::vector<Common*>& registered() {
  static std::vector<Common*> all;
  return all;
}
}  // namespace

void add_global_options(CLI::App& app) {
  app.add_option_function<std::string>(
         "--daemon",
         [](const std::string& v) {
           for (Common* c : registered()) c->daemon = v;
         },
         "the daemon's name (its config's name:); default: the only one seen on the domain")
      ->envname("NANOLOOP_DAEMON");
  // Checked the same way from the command line and from the environment.
  const CLI::Validator domain_id(
      [](std::string& v) -> std::string {
        std::uint32_t id = 0;
        if (CLI::detail::lexical_cast(v, id) && id <= 230) return {};
        return "'" + v + "' is not a DDS domain id 0..230 (from --domain or $NANOLOOP_DOMAIN)";
      },
      "0..230");
  app.add_option_function<std::uint32_t>(
         "--domain",
         [](const std::uint32_t& v) {
           for (Common* c : registered()) c->domain = v;
         },
         "DDS domain id (default 0); network setup: CYCLONEDDS_URI")
      ->envname("NANOLOOP_DOMAIN")
      ->check(domain_id);
  app.add_option_function<std::string>(
         "--security",
         [](const std::string& v) {
           for (Common* c : registered()) c->security = v;
         },
         "DDS Security: this client's identity directory (from `nanoloop security add`); "
         "README \"Securing the lab network\"")
      ->envname("NANOLOOP_SECURITY");
  app.add_option_function<double>(
         "--timeout",
         [](const double& v) {
           for (Common* c : registered()) c->timeout_s = v;
         },
         "seconds to wait for the daemon and its reply (default 2)")
      ->check(CLI::PositiveNumber);
  app.add_option_function<std::string>(
      "--steal",
      [](const std::string& v) {
        for (Common* c : registered()) c->steal = v;
      },
      "take the daemon's control lease over from the client that holds it; REASON is logged "
      "by the daemon (README \"One operator at a time\")");
}

void registered_common(Common& c) { registered().push_back(&c); }

void add_common(CLI::App* sub, Common& c) {
  registered().push_back(&c);
  // --daemon, --domain and --timeout are the app's: before the verb or, passed up, after it.
  sub->fallthrough();
  sub->footer(
      "Also, before or after the verb: --daemon NAME ($NANOLOOP_DAEMON), --domain N "
      "($NANOLOOP_DOMAIN), --timeout S, --steal REASON, --security DIR ($NANOLOOP_SECURITY).\n");
  sub->add_flag("--json", c.json, "print the result as JSON");
}

Endpoint endpoint(const Common& c) {
  Endpoint e{c.daemon, c.domain, c.timeout_s, {}};
  e.steal_reason = c.steal;
  e.security_dir = c.security;
  return e;
}

void run(const char* name, const std::function<void()>& f) {
  try {
    f();
  } catch (const CLI::Error&) {
    throw;
  } catch (const ClientError& e) {
    std::cerr << "nanoloop " << name << ": " << e.what() << "\n";
    throw CLI::RuntimeError(e.exit_code());
  } catch (const std::exception& e) {
    std::cerr << "nanoloop " << name << ": " << e.what() << "\n";
    throw CLI::RuntimeError(kExitUsage);
  }
}

std::string code_name(std::int32_t code) {
  return dds::to_string(static_cast<dds::ReplyCode>(code));
}

void report(const Common& c, const Session& s, const std::string& what, const Reply& r) {
  if (c.json) {
    std::cout << nlohmann::json{{"daemon", s.daemon()},        {"request", what},
                                {"request_id", r.request_id},  {"code", r.code},
                                {"result", code_name(r.code)}, {"message", r.message}}
                     .dump()
              << "\n";
  }
  if (r.code != 0)
    throw ClientError(kExitRejected, fmt::format("daemon '{}' rejected {} ({}): {}", s.daemon(),
                                                 what, code_name(r.code), r.message));
  if (!c.json)
    std::cout << fmt::format("{}: {}\n", s.daemon(), r.message.empty() ? "ok" : r.message)
              << std::flush;
}

std::vector<std::size_t> addressed_axes(const DaemonStatus& d, const std::string& axis) {
  std::vector<std::size_t> out;
  for (std::size_t i = 0; i < d.axes.size(); ++i)
    if (axis == dds::kAllAxes || d.axes[i].name == axis) out.push_back(i);
  return out;
}

}  // namespace client::detail

namespace {

using namespace client;
using namespace client::detail;
using nlohmann::json;

std::string read_text_file(const std::string& path) {
  std::ifstream f(path);
  if (!f)
    throw ClientError(kExitUsage, fmt::format("cannot read '{}': {}", path, std::strerror(errno)));
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// The YAML of axes[name == axis].controller in a config file, aliases resolved: the file read
// and validated by the same loader as nanoloopd's (bounds, unknown keys, each controller designed).
std::string controller_yaml_of(const std::string& config, const std::string& axis) {
  Config cfg;
  try {
    cfg = load_config(config);
  } catch (const ConfigError& e) {
    throw ClientError(kExitUsage, fmt::format("--from-config {}", e.what()));
  }
  if (const AxisConfig* a = cfg.find_axis(axis)) {
    // The file is valid; its axes[i].controller as the loader read it, aliases resolved.
    const auto i = static_cast<std::size_t>(a - cfg.axes.data());
    YAML::Emitter out;
    out << YamlNode::load_file(config)
               .required("axes")
               .sequence()
               .at(i)
               .required("controller")
               .raw();
    return out.c_str();
  }
  std::vector<std::string_view> names;
  for (const AxisConfig& x : cfg.axes) names.emplace_back(x.name);
  throw ClientError(kExitUsage, fmt::format("--from-config {}: no axis '{}' (axes: {})", config,
                                            axis, fmt::join(names, ", ")));
}

// After arm/disarm/reset was accepted: wait until Status shows its effect, so that the next
// command of a script finds the axes where this one left them.
void wait_for_effect(Session& s, nanoloop_msg_CommandKind kind, const std::string& axis) {
  const Clock::time_point until = s.deadline();
  for (;;) {
    s.poll_status();
    const DaemonStatus& d = s.daemons().at(s.daemon());
    bool done = true;
    std::string pending;
    for (const std::size_t i : addressed_axes(d, axis)) {
      const AxisStatus& a = d.axes[i];
      bool ok = true;
      if (kind == nanoloop_msg_ARM) {
        if (a.state == nanoloop_msg_FAULT)
          throw ClientError(kExitRejected,
                            fmt::format("daemon '{}': axis {} went to FAULT ({}) while arming",
                                        s.daemon(), a.name, a.fault));
        ok = a.state == nanoloop_msg_RUNNING;
      } else if (kind == nanoloop_msg_DISARM) {
        ok = a.state == nanoloop_msg_DISABLED || a.state == nanoloop_msg_FAULT;
      } else if (kind == nanoloop_msg_RESET_FAULT) {
        ok = a.state != nanoloop_msg_FAULT;
      }
      if (!ok)
        pending +=
            fmt::format("{}{} {}", pending.empty() ? "" : ", ", a.name, dds::state_name(a.state));
      done = done && ok;
    }
    if (done) return;
    if (Clock::now() >= until)
      throw ClientError(kExitIncomplete,
                        fmt::format("daemon '{}' accepted {} {}, but after {:g} s: {}", s.daemon(),
                                    dds::to_string(kind), axis, s.endpoint().timeout_s, pending));
    s.wait_status(std::min(until, Clock::now() + std::chrono::milliseconds(20)));
  }
}

void add_state_command(CLI::App& app, const char* name, nanoloop_msg_CommandKind kind,
                       const char* help) {
  struct Args {
    Common c;
    std::string axis = std::string(dds::kAllAxes);
    bool no_wait = false;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(name, help);
  sub->add_option("axis", a->axis, "axis name, or all")->capture_default_str();
  sub->add_flag(
      "--no-wait", a->no_wait,
      "return on the reply, without waiting for the daemon's status to show the new state");
  add_common(sub, a->c);
  sub->callback([a, name, kind] {
    run(name, [&] {
      Session s(endpoint(a->c));
      const Reply r = s.command(kind, a->axis);
      report(a->c, s, fmt::format("{} {}", dds::to_string(kind), a->axis), r);
      if (!a->no_wait) wait_for_effect(s, kind, a->axis);
    });
  });
}

void add_stop_command(CLI::App& app) {
  struct Args {
    Common c;
    std::string axis = std::string(dds::kAllAxes);
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "stop", "stop a running trajectory: the axis holds its reference where it is");
  sub->add_option("axis", a->axis, "axis name, or all")->capture_default_str();
  add_common(sub, a->c);
  sub->callback([a] {
    run("stop", [&] {
      Session s(endpoint(a->c));
      report(a->c, s, "stop-trajectory " + a->axis,
             s.command(nanoloop_msg_STOP_TRAJECTORY, a->axis));
    });
  });
}

void add_args_command(CLI::App& app, const char* name, nanoloop_msg_CommandKind kind,
                      const char* help, const char* args_help) {
  struct Args {
    Common c;
    std::string axis;
    std::vector<std::string> args;
    bool force = false;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(name, help);
  sub->add_option("axis", a->axis, "axis name")->required();
  sub->add_option("args", a->args, args_help)->required();
  if (kind == nanoloop_msg_TUNE)
    sub->add_flag("--force", a->force,
                  "accept margins below the daemon's stability-gate floors (an unstable loop is "
                  "always refused)");
  add_common(sub, a->c);
  sub->callback([a, name, kind] {
    run(name, [&] {
      // Sent as typed: the daemon knows the axis's design method and is the one judge of it.
      std::string args;
      for (const std::string& kv : a->args) args += (args.empty() ? "" : " ") + kv;
      Session s(endpoint(a->c));
      report(a->c, s, fmt::format("{} {} {}", dds::to_string(kind), a->axis, args),
             s.command(kind, a->axis, args, a->force));
    });
  });
}

// The daemon is the one judge of a setpoint (axis, finite value, reference limits, state) and
// answers it on Reply like a command. The value is sent as parsed: "nan" or "inf" reaches the
// daemon, which refuses it and says so.
void add_setpoint_command(CLI::App& app) {
  struct Args {
    Common c;
    std::string axis, value_text;
    std::optional<double> velocity;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub =
      app.add_subcommand("setpoint", "set an axis's reference (slew-limited by the daemon)");
  sub->add_option("axis", a->axis, "axis name")->required();
  sub->add_option("value", a->value_text, "reference, SI units (m or rad)")->required();
  sub->add_option("--velocity", a->velocity,
                  "move the reference there at this speed [SI/s] (default: the axis's slew limit)");
  add_common(sub, a->c);
  sub->callback([a] {
    run("setpoint", [&] {
      // NaN and Inf go to the daemon, which refuses them with its own message.
      const hal::ParsedNumber parsed = hal::parse_decimal(a->value_text);
      const double value = parsed.value;
      if (parsed.status == hal::NumberStatus::kMalformed ||
          parsed.status == hal::NumberStatus::kOutOfRange)
        throw ClientError(kExitUsage, fmt::format("setpoint {} value: '{}' is not a number",
                                                  a->axis, a->value_text));
      Session s(endpoint(a->c));
      report(a->c, s, fmt::format("setpoint {} {}", a->axis, a->value_text),
             s.setpoint(a->axis, value, a->velocity));
    });
  });
}

// The controller is sent as YAML text and judged by the daemon with the config reader itself;
// the client only finds it: a file holding the mapping, or an axis's controller in a config file.
void add_select_command(CLI::App& app) {
  struct Args {
    Common c;
    std::string axis, file, from_config, from_axis;
    bool force = false;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "select",
      "replace an axis's controller (any method), designed by the daemon and swapped "
      "in bumplessly");
  sub->add_option("axis", a->axis, "axis name")->required();
  CLI::Option* file = sub->add_option("file", a->file,
                                      "YAML file with the controller mapping (method: ... and its "
                                      "keys, as under axes[].controller)");
  CLI::Option* from = sub->add_option("--from-config", a->from_config,
                                      "take the controller of an axis of this config file");
  sub->add_option("--from-axis", a->from_axis,
                  "with --from-config: the axis whose controller to take (default: AXIS)");
  file->excludes(from);
  from->excludes(file);
  sub->add_flag("--force", a->force,
                "accept margins below the daemon's stability-gate floors (an unstable loop is "
                "always refused)");
  add_common(sub, a->c);
  sub->callback([a] {
    run("select", [&] {
      std::string yaml, source;
      if (!a->from_config.empty()) {
        const std::string axis = a->from_axis.empty() ? a->axis : a->from_axis;
        yaml = controller_yaml_of(a->from_config, axis);
        source = fmt::format("{} axis {}", a->from_config, axis);
      } else if (!a->file.empty()) {
        yaml = read_text_file(a->file);
        source = a->file;
      } else {
        throw ClientError(
            kExitUsage, "select: give a controller file, or --from-config CONFIG [--from-axis A]");
      }
      Session s(endpoint(a->c));
      report(a->c, s, fmt::format("select-controller {} from {}", a->axis, source),
             s.command(nanoloop_msg_SELECT_CONTROLLER, a->axis, yaml, a->force));
    });
  });
}

void add_status_command(CLI::App& app) {
  struct Args {
    Common c;
    bool watch = false;
    double interval_s = 0.5;
    double duration_s = 0.0;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "status", "show each daemon's axes, states, faults, counters and loop timing");
  sub->add_flag(
      "--watch", a->watch,
      "refresh until Ctrl-C (or --duration); a daemon whose status deadline passes shows LOST");
  sub->add_option("--interval", a->interval_s, "--watch: seconds between refreshes")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  sub->add_option("--duration", a->duration_s,
                  "--watch: stop after this many seconds (0: until Ctrl-C)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  add_common(sub, a->c);
  sub->callback([a] {
    run("status", [&] {
      Session s(endpoint(a->c));
      const bool tty = isatty(STDOUT_FILENO) != 0;
      const auto print = [&] {
        const Clock::time_point now = Clock::now();
        if (a->c.json) {
          std::cout << status_json(s, now).dump() << std::endl;
        } else {
          if (a->watch && tty) std::cout << "\x1b[H\x1b[2J";
          std::cout << fmt::format("nanoloop status: domain {}, {} daemon(s)\n", a->c.domain,
                                   s.daemons().size())
                    << status_text(s, now) << std::flush;
        }
      };
      if (!a->watch) {
        // With --daemon: until that one is seen; without: until the daemons on the domain are.
        // Every daemon seen is shown: a lab wants to see the others too.
        const Clock::time_point until = s.deadline();
        if (a->c.daemon.empty())
          s.discover(until);
        else
          s.wait_for_daemon(until);
        // The first sample of each is its writer's transient-local last one, which a stuck
        // daemon also has: wait for a second (alive) or for the deadline to pass (LOST).
        for (;;) {
          const Clock::time_point now = Clock::now();
          bool settled = true;
          for (const auto& [name, d] : s.daemons())
            settled = settled && (d.samples >= 2 || d.lost(now));
          if (settled) break;
          s.wait_status(now + std::chrono::milliseconds(20));
        }
        print();
        if (!a->c.daemon.empty() && s.daemons().at(a->c.daemon).lost(Clock::now()))
          throw ClientError(kExitNoReply,
                            fmt::format("daemon '{}' on domain {} is LOST: its status stopped",
                                        a->c.daemon, a->c.domain));
        return;
      }
      install_interrupt_handler();
      const Clock::time_point end =
          a->duration_s > 0 ? Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                                 std::chrono::duration<double>(a->duration_s))
                            : Clock::time_point::max();
      const auto interval =
          std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(a->interval_s));
      Clock::time_point next =
          Clock::now() + std::min(interval, std::chrono::duration_cast<Clock::duration>(
                                                std::chrono::milliseconds(300)));
      while (!interrupted() && Clock::now() < end) {
        s.wait_status(std::min({next, end, Clock::now() + std::chrono::milliseconds(50)}));
        if (Clock::now() >= next) {
          print();
          next += interval;
        }
      }
    });
  });
}

// `nanoloop info AXIS`: a verb of its own, not part of status: status is the periodic summary
// of every daemon, this is one axis's whole controller (tens of coefficients), read once.
void add_info_command(CLI::App& app) {
  struct Args {
    Common c;
    std::string axis;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "info",
      "what an axis runs: method, parameters with units, limits, filters, design plant "
      "and the discrete coefficients (the daemon's AxisInfo)");
  sub->add_option("axis", a->axis, "the axis")->required();
  add_common(sub, a->c);
  sub->callback([a] {
    run("info", [&] {
      Session s(endpoint(a->c));
      AxisInfoCache cache(s.participant());
      const DaemonStatus& d = s.wait_for_daemon(s.deadline());
      if (std::none_of(d.axes.begin(), d.axes.end(),
                       [&](const AxisStatus& x) { return x.name == a->axis; })) {
        std::vector<std::string> names;
        for (const AxisStatus& x : d.axes) names.push_back(x.name);
        throw ClientError(kExitUsage,
                          fmt::format("axis: '{}' is not an axis of daemon '{}'; "
                                      "allowed: {}",
                                      dds::sanitize(a->axis), s.daemon(), fmt::join(names, ", ")));
      }
      const AxisInfoCache::Entry* e = cache.wait(s.daemon(), a->axis, s.deadline());
      if (e == nullptr)
        throw ClientError(
            kExitNoReply,
            fmt::format("daemon '{}' on domain {}: no AxisInfo for axis {} within {:g} s{}",
                        s.daemon(), a->c.domain, a->axis, a->c.timeout_s,
                        cache.last_error().empty() ? std::string(" (a nanoloopd older than the "
                                                                 "AxisInfo topic?)")
                                                   : "; " + cache.last_error()));
      if (a->c.json)
        std::cout << info_json(s.daemon(), a->axis, *e).dump() << std::endl;
      else
        std::cout << info_text(s.daemon(), a->axis, *e) << std::flush;
    });
  });
}

}  // namespace

void add_client_commands(CLI::App& app) {
  client::detail::add_global_options(app);
  add_status_command(app);
  add_info_command(app);
  add_state_command(app, "arm", nanoloop_msg_ARM,
                    "arm axes: DISABLED -> ARMED -> RUNNING once the sensors are good");
  add_state_command(app, "disarm", nanoloop_msg_DISARM,
                    "disarm axes: outputs to their safe values");
  add_state_command(app, "reset", nanoloop_msg_RESET_FAULT,
                    "clear a latched FAULT: FAULT -> DISABLED");
  add_setpoint_command(app);
  add_stop_command(app);
  add_args_command(
      app, "tune", nanoloop_msg_TUNE,
      "new design parameters for an axis's controller, swapped in bumplessly",
      "key=value ... (the keys of the config's controller section, e.g. fc-hz=300 alpha=2.5)");
  add_select_command(app);
  add_args_command(app, "limits", nanoloop_msg_SET_LIMITS,
                   "narrow an axis's reference range or slew limit (inside the config's)",
                   "reference=MIN,MAX and/or slew=V");
  client::detail::add_telemetry_commands(app);
  client::detail::add_security_commands(app);
}

}  // namespace nanoloop::daemon
