// An operator that is connected before the link goes down and sends during the outage: what a
// lab's script does when the network drops under it. Driven by netns_test.sh over stdin/stdout:
//   joins the domain (--security, as the CLI), starts a move (sine on AXIS), prints "moving";
//   on the line "send" from stdin writes one SET_LIMITS (--limits; the link is down by then: a
//   change the daemon logs with its request id when it accepts it) and waits for its Reply
//   (--timeout, long enough to outlast the outage), prints it as one JSON line;
//   on the line "stop" stops the trajectory, prints that Reply, exits 0.
// Exit 3: no reply to the first request (the daemon was not reached).
#include <CLI/CLI.hpp>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>

#include "nanoloop/daemon/client/session.hpp"

namespace cl = nanoloop::daemon::client;

namespace {
nlohmann::json reply_json(const cl::Reply& r) {
  return {{"request_id", r.request_id}, {"code", r.code}, {"message", r.message}};
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"netns test: a session that lives across a network outage"};
  cl::Endpoint e;
  std::string axis = "x", spec = "sine:amplitude=2e-5,freq=2";
  std::string limits = "reference=-0.02,0.02";
  app.add_option("--daemon", e.daemon)->required();
  app.add_option("--domain", e.domain)->required();
  app.add_option("--timeout", e.timeout_s);
  app.add_option("--security", e.security_dir);
  app.add_option("--axis", axis);
  app.add_option("--spec", spec);
  app.add_option("--limits", limits);
  CLI11_PARSE(app, argc, argv);
  try {
    cl::Session s(e);
    (void)s.wait_for_daemon(s.deadline());
    const cl::Reply moved = s.trajectory(axis, spec);
    std::cout << nlohmann::json{{"moving", reply_json(moved)}, {"client", s.client_id()}}.dump()
              << std::endl;
    if (moved.code != 0) return 1;
    std::string line;
    while (std::getline(std::cin, line)) {
      if (line == "send") {
        std::cout << nlohmann::json{{"limits",
                                     reply_json(s.command(nanoloop_msg_SET_LIMITS, axis, limits))}}
                         .dump()
                  << std::endl;
      } else if (line == "stop") {
        std::cout << nlohmann::json{{"stop",
                                     reply_json(s.command(nanoloop_msg_STOP_TRAJECTORY, axis))}}
                         .dump()
                  << std::endl;
        return 0;
      }
    }
    return 0;
  } catch (const cl::ClientError& err) {
    std::cout << nlohmann::json{{"error", err.what()}, {"exit", err.exit_code()}}.dump()
              << std::endl;
    return err.exit_code();
  }
}
