#pragma once
// The configuration the config, safety and DDS-config tests start from: one axis of the
// simulated fast steering mirror (paper 000 eq (8)) under PID-alpha, alpha = 3 and a 400 Hz
// crossover, at 50 kHz. With the defaults it is the smallest valid configuration; each test adds
// what it is about through FsmTestConfig (extra keys are whole lines, indented for where they go)
// or appends a top-level section to the text.
//
// The fields all have initializers so that a designated initializer may name only the ones a
// test changes (-Wmissing-field-initializers).
//
// Line numbers. Errors name file:line, so tests/unit/daemon/test_config.cpp expects the lines of
// the default text: 3 loop.rate-hz, 8 plants[0].kind, 10 the axis, 14 the controller (its first
// key, method), 16 plant-w0, 19 alpha, 20 limits, 21 reference, 23 following-error, 25 the
// first line after the text. A field changed from its default moves the lines after it.

#include <string>

namespace nanoloop::daemon::test {

struct FsmTestConfig {
  std::string name = "t";          ///< top-level `name` (required); empty: no key
  std::string realtime{};          ///< keys of loop.realtime ("    key: v\n"); empty: no section
  std::string backend_options{};   ///< keys of backend.options after plants, e.g. faults
  std::string controller{};        ///< more controller keys ("      key: v\n"), before fc-hz
  std::string output = "[-2, 2]";  ///< limits.output [A]
  std::string following_error = "0.005";  ///< limits.following-error [rad]; empty: no key
  std::string limits{};                   ///< more limits keys ("      key: v\n"), after output
  std::string safe_output = "0";          ///< [A]
};

/// The YAML text; load it with load_config_text.
inline std::string fsm_test_config(const FsmTestConfig& o = {}) {
  std::string s;
  if (!o.name.empty()) s += "name: " + o.name + "\n";
  s += "loop:\n"
       "  rate-hz: 50000\n";
  if (!o.realtime.empty()) s += "  realtime:\n" + o.realtime;
  s += R"(backend:
  type: sim
  options:
    plants:
      - kind: fsm
)" + o.backend_options +
       R"(axes:
  - name: x
    sensor: fsm.x.angle
    actuator: fsm.x.current
    controller:
      method: pid-alpha
      plant-gain: 12.45
      plant-w0: 130.1
      plant-zeta: 0.06
)" + o.controller +
       R"(      fc-hz: 400
      alpha: 3
    limits:
      reference: [-0.02, 0.02]
      output: )" +
       o.output + "\n";
  if (!o.following_error.empty()) s += "      following-error: " + o.following_error + "\n";
  s += o.limits + "    safe-output: " + o.safe_output + "\n";
  return s;
}

}  // namespace nanoloop::daemon::test
