#pragma once
// `nanoloop serve`: HTTP and WebSocket for browsers and scripts, a DDS client of the daemons
// (README "Dashboard and HTTP API"; the routes and frames: the README's table and frame.hpp).
//
// Threads: two serve the sockets (Boost.Asio, a strand per connection); a pool of four runs
// the requests that wait for a daemon (Session::command, a move); one follows the Status of
// every daemon (the setups, /ws/status); one per daemon with telemetry viewers takes its
// Telemetry and fans it out. A connection's frames wait in its own bounded queue (64 frames;
// when full the oldest is dropped and counted in the next frame's header): a browser that does
// not read loses its frames, nobody else's, and the DDS reader never waits for a socket.

#include <CLI/CLI.hpp>
#include <string>

#include "nanoloop/daemon/client/session.hpp"

namespace nanoloop::daemon::gateway {

/// Exit code of a refused start (sysexits EX_USAGE): a non-loopback address without a token.
inline constexpr int kExitRefusedStart = 64;

struct ServeOptions {
  client::Endpoint
      endpoint;  ///< domain, timeout, security, steal (daemon: ignored, all are served)
  std::string listen = "127.0.0.1:8080";
  std::string token_file;  ///< required for a non-loopback listen address
  std::string www_dir;     ///< empty: the source tree's daemon/gateway/www, else the installed one
  /// >= 0: every thread of the gateway (Cyclone's included) off this CPU, a daemon's
  /// loop.realtime.cpu on the same host; -1: wherever the scheduler puts them.
  int keep_off_cpu = -1;
};

/// Serves until SIGINT or SIGTERM. Throws client::ClientError (kExitRefusedStart: the reason
/// the start is refused; kExitUsage: a bad option).
void serve(const ServeOptions& options);

/// Registers `serve` on the `nanoloop` app (with the client's global options).
void add_serve_command(CLI::App& app);

}  // namespace nanoloop::daemon::gateway
