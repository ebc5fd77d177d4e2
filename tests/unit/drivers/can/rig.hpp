#pragma once
// A socketcan backend opened over a socketpair with a manual clock: the test plays the bus.

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "can_seam.hpp"
#include "nanoloop/drivers/can/socketcan_backend.hpp"

namespace nanoloop::drivers::can::test {

struct Rig {
  /// Default setup: non-blocking only, so receive times are the manual clock at the drain.
  explicit Rig(const hal::Options& options, double period_s = 1e-3,
               SocketSetup setup = SocketSetup::kNonblocking)
      : backend(socketcan_config_from_options(options), period_s, pair.seam(&clock, setup)) {
    backend.open();
    in.resize(backend.inputs().size());
    out.assign(backend.outputs().size(), 0.0);
  }

  hal::CycleStatus read() { return backend.read_inputs(in); }
  hal::CycleStatus write() { return backend.write_outputs(out); }
  [[nodiscard]] const hal::Sample& sample(const std::string& name) const {
    const auto i = hal::find_channel(backend.inputs(), name);
    if (!i) throw std::invalid_argument("no input channel " + name);
    return in[*i];
  }
  void set(const std::string& name, double v) {
    const auto i = hal::find_channel(backend.outputs(), name);
    if (!i) throw std::invalid_argument("no output channel " + name);
    out[*i] = v;
  }
  template <class Frame>
  void send(const Frame& f) {
    send_record(pair.node(), f);
  }
  std::vector<Received> received() { return receive_all(pair.node()); }

  SeamPair pair;
  ManualClock clock;
  SocketCanBackend backend;
  std::vector<hal::Sample> in;
  std::vector<double> out;
};

}  // namespace nanoloop::drivers::can::test
