// nanoloop: the engineer's tool: design, simulate, and the DDS client verbs (status, arm, move,
// record, ...).
#include <CLI/CLI.hpp>

#include "nanoloop/daemon/autotune_command.hpp"
#include "nanoloop/daemon/client/commands.hpp"
#include "nanoloop/daemon/design_command.hpp"
#include "nanoloop/daemon/gateway/gateway.hpp"
#include "nanoloop/daemon/identify_command.hpp"
#include "nanoloop/daemon/simulate_command.hpp"
#include "nanoloop/daemon/version.hpp"

int main(int argc, char** argv) {
  CLI::App app{"nanoloop: design, simulate, move and record nanoloop controllers"};
  app.require_subcommand(1);
  app.set_version_flag("--version", nanoloop::daemon::version_text("nanoloop"),
                       "print the version and git revision, and exit");
  nanoloop::daemon::add_design_command(app);
  nanoloop::daemon::add_simulate_command(app);
  // identify and autotune: offline with --config, on the daemon over DDS without it
  const auto daemon = nanoloop::daemon::client::daemon_runner();
  nanoloop::daemon::add_identify_command(app, daemon);
  nanoloop::daemon::add_autotune_command(app, daemon);
  nanoloop::daemon::add_client_commands(app);
  nanoloop::daemon::gateway::add_serve_command(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::RuntimeError& e) {
    return e.get_exit_code();  // message already printed by the command
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  return 0;
}
