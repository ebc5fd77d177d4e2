#pragma once
// Shared plumbing of the client subcommands (commands.cpp, telemetry_commands.cpp).

#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "nanoloop/daemon/client/session.hpp"

namespace nanoloop::daemon::client::detail {

/// The options every client subcommand has.
struct Common {
  std::string daemon;
  std::uint32_t domain = 0;
  double timeout_s = 2.0;
  bool json = false;
  std::string steal;     ///< --steal REASON
  std::string security;  ///< --security DIR or $NANOLOOP_SECURITY: an identity directory
};

/// --daemon (or $NANOLOOP_DAEMON), --domain (or $NANOLOOP_DOMAIN, 0..230) and --timeout, on the
/// app itself: given before the verb or after it, they fill the Common of every subcommand.
void add_global_options(CLI::App& app);
/// Registers c for those, lets the subcommand pass them up (fallthrough) and adds its --json.
void add_common(CLI::App* sub, Common& c);
/// Registers c for the app's options only (a verb of the tools, identify and autotune, that has
/// its own --json).
void registered_common(Common& c);
/// registered_common, fallthrough, and the footer saying so (identify, autotune).
void add_daemon_options(CLI::App& sub, Common& c);
[[nodiscard]] Endpoint endpoint(const Common& c);

/// Runs a subcommand body: ClientError -> its message on stderr and its exit code; any other
/// exception -> message and kExitUsage.
void run(const char* name, const std::function<void()>& f);

/// Prints an accepted reply (or its JSON); throws ClientError kExitRejected for a rejection.
void report(const Common& c, const Session& s, const std::string& what, const Reply& r);
[[nodiscard]] std::string code_name(std::int32_t code);

/// Indices into d.axes addressed by axis (a name or "all").
[[nodiscard]] std::vector<std::size_t> addressed_axes(const DaemonStatus& d,
                                                      const std::string& axis);

/// SIGINT/SIGTERM set a flag that the long-running commands (status --watch, scope, record)
/// poll, so they end cleanly (and print their summary) on Ctrl-C.
void install_interrupt_handler();
[[nodiscard]] bool interrupted() noexcept;

/// `move AXIS --trajectory SPEC --learn`: start-learning on the daemon, its progress from the
/// Status (learn_commands.cpp).
struct LearnMove {
  std::string axis, spec;
  int iterations = 30;
  std::optional<double> cutoff_hz, gain;
  std::string plot;
  bool keep_running = false;   ///< leave the trajectory (and the kept table) running at the end
  std::string from_model;      ///< MODEL.json of `identify --save`: L from it (model= args)
  bool keep_learning = false;  ///< all the iterations, whatever the error does (keep=1)
};
void run_learning_move(const Common& c, const LearnMove& m);
/// move, record, scope.
void add_telemetry_commands(CLI::App& app);
/// security init, security add (the lab CA: daemon/security/lab_ca.hpp).
void add_security_commands(CLI::App& app);

}  // namespace nanoloop::daemon::client::detail
