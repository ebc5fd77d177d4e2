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

#include <stdexcept>
#include <string>

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/hal/fsm.hpp"

namespace nanoloop::daemon::test {

/// The zero-order hold's average delay at `rate_hz`: half a sample.
inline double hold_delay_s(double rate_hz) { return 0.5 / rate_hz; }

/// The continuous loop of the axis' design with `extra_delay_s` added to the plant's dead time.
inline controllers::LoopAnalysis continuous_loop(const AxisConfig& a, double extra_delay_s = 0.0) {
  const controllers::TransferFunction p =
      a.design.plant.with_delay(a.design.plant.delay_s() + extra_delay_s);
  return controllers::Loop(p, a.design.two_dof).analyze();
}

/// The overshoot a daemon or simulate run of an FSM config's axis should show for a step of
/// `step` (rad), and how far it may be from it: 0.5 point for the hold taken as a dead time
/// (tests/unit/daemon/test_simulate.cpp), plus the configured sensor's quantisation, which
/// reads the peak to half an LSB (the FSM sensor's range, the OIM101's +-26.2 mrad, in
/// 2^adc_bits codes: 16 bits is 0.4 urad, 0.4 point of a 0.1 mrad step).
struct OvershootPrediction {
  double pct = 0.0;
  double tolerance_pct = 0.0;
};
inline OvershootPrediction fsm_step_overshoot(const Config& c, const std::string& axis,
                                              double step) {
  const AxisConfig* a = c.find_axis(axis);
  const std::string* adc_bits = c.backend_options.find("plants[0].sensor.adc-bits");
  if (a == nullptr || adc_bits == nullptr)
    throw std::invalid_argument("not an FSM config with axis " + axis + " and a sensor adc-bits");
  hal::SensorSpec sensor = hal::FsmSpec{}.sensor;
  sensor.adc_bits = std::stoi(*adc_bits);
  const double half_lsb_pct = 0.5 * sensor.lsb_raw() / sensor.raw_per_si / step * 100.0;
  return {continuous_loop(*a, hold_delay_s(c.rate_hz)).step.overshoot_pct, 0.5 + half_lsb_pct};
}

}  // namespace nanoloop::daemon::test
