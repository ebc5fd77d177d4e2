// How long a DISARM waits while a peer floods the daemon with 64 KiB controllers
// (select-controller, the IDL's bound): the bridge in-process on loopback DDS (domain 203), the
// RT loop on the simulated FSM (config/fsm-pid-alpha.yaml), a raw client that writes FLOOD
// select-controllers back to back and then a DISARM, and times the DISARM's Reply from its write.
// The reader admits each select in microseconds and queues it for the design worker or refuses
// it (busy); the DISARM is answered on the reader, not behind the designs. Prints one line per
// round and the maximum; no pass/fail (tests/bench/README.md).
//
//   bench_disarm_flood [ROUNDS=20] [FLOOD=100]
#include <stdlib.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "nanoloop/daemon/dds/bridge.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nl = nanoloop::daemon;
namespace d = nanoloop::daemon::dds;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

int main(int argc, char** argv) {
  const int rounds = argc > 1 ? std::atoi(argv[1]) : 20;
  const int flood = argc > 2 ? std::atoi(argv[2]) : 100;
  setenv("CYCLONEDDS_URI", "file://" NANOLOOP_CONFIG_DIR "/cyclonedds-loopback.xml", 1);
  nl::Config config = nl::load_config(NANOLOOP_CONFIG_DIR "/fsm-pid-alpha.yaml");
  config.realtime.best_effort = true;
  config.realtime.wait = nl::rt::WaitMode::kSleep;
  config.realtime.cpu = -1;
  auto backend = nanoloop::hal::BackendRegistry::with_builtin_backends().create(
      config.backend_type, config.backend_options, {config.period_s()});
  nl::RtLoop loop(nl::RtSetup{nl::loop_setup(config), config.realtime}, *backend);
  d::CommandProducer producer(loop);
  d::BridgeOptions o;
  o.domain = 203;
  o.thread_priority = 10;
  d::Bridge bridge(config, loop, producer, o);
  loop.start();
  bridge.start();

  const d::Participant p = d::make_participant(203);
  const auto replies = d::create_reader<nanoloop_msg_Reply>(p);
  const auto commands = d::create_writer<nanoloop_msg_Command>(p);
  if (!commands.wait_for_readers(1, 5s)) {
    std::fprintf(stderr, "the bridge's command reader was not matched\n");
    return 1;
  }
  std::string yaml =
      "method: pid-alpha\nplant-gain: 12.45\nplant-w0: 130.1\nplant-zeta: 0.06\ndelay: 1.0e-4\n"
      "fc-hz: 400\nalpha: 3\ni-taming-hz: 1\n# ";
  yaml.resize(d::kMaxArgs - 1, 'p');
  const auto c = std::make_unique<nanoloop_msg_Command>();
  d::put(c->daemon, config.name, "daemon");
  d::put(c->client, "bench-flood", "client");
  std::uint64_t id = 0;
  std::vector<double> ms;
  for (int r = 0; r < rounds; ++r) {
    c->kind = nanoloop_msg_SELECT_CONTROLLER;
    d::put(c->axis, "x", "axis");
    d::put(c->args, yaml, "args");
    for (int k = 0; k < flood; ++k) {
      c->request_id = ++id;
      commands.write(*c);
    }
    c->kind = nanoloop_msg_DISARM;
    d::put(c->axis, "all", "axis");
    d::put(c->args, "", "args");
    c->request_id = ++id;
    const auto sent = Clock::now();
    commands.write(*c);
    bool got = false;
    while (!got && Clock::now() - sent < 10s) {
      (void)replies.take([&](const nanoloop_msg_Reply& rep) { got = got || rep.request_id == id; });
      if (!got) std::this_thread::sleep_for(100us);
    }
    const double t = std::chrono::duration<double, std::milli>(Clock::now() - sent).count();
    ms.push_back(got ? t : -1.0);
    std::printf("round %2d: %d x 64 KiB select-controller, then DISARM answered in %.2f ms%s\n", r,
                flood, t, got ? "" : " (NO REPLY)");
    std::this_thread::sleep_for(200ms);  // the worker drains its queue
    (void)replies.take([](const nanoloop_msg_Reply&) {}, 100000);
  }
  std::sort(ms.begin(), ms.end());
  std::printf(
      "DISARM reply after a flood of %d controllers: median %.2f ms, max %.2f ms (%d rounds)\n",
      flood, ms[ms.size() / 2], ms.back(), rounds);
  bridge.stop_accepting();
  loop.request_stop();
  loop.join();
  bridge.stop();
  return 0;
}
