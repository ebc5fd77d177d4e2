#pragma once
// What a configured axis' loop is predicted to do, from the continuous analysis of its design
// (the one `nanoloop design` prints): the design's plant model, dead time included, under the
// continuous two-DOF controller, step response with the dead time as a Pade approximant.
//
// The sampled loop (LoopCore at the loop rate, in `nanoloop simulate` and in nanoloopd) differs
// from it by the zero-order hold, which delays the actuation by half a sample on average (T/2 =
// 10 us at 50 kHz; Tustin keeps the controller's phase within 1.5 deg at the crossover). So the
// continuous loop with T/2 more dead time is the prediction for the sampled one:
// tests/unit/daemon/test_simulate.cpp shows it within 0.5 point of overshoot on paper 000's
// Fig. 4 loops.

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/daemon/config.hpp"

namespace nanoloop::daemon::test {

/// The zero-order hold's average delay at `rate_hz`: half a sample.
inline double hold_delay_s(double rate_hz) { return 0.5 / rate_hz; }

/// The continuous loop of the axis' design with `extra_delay_s` added to the plant's dead time.
inline controllers::LoopAnalysis continuous_loop(const AxisConfig& a, double extra_delay_s = 0.0) {
  const controllers::TransferFunction p = a.design.plant.with_delay(a.design.plant.delay_s() + extra_delay_s);
  return controllers::Loop(p, a.design.two_dof).analyze();
}

}  // namespace nanoloop::daemon::test
