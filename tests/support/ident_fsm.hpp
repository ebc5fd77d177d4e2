#pragma once
// The identification tests' mirror, one source for the unit, integration and benchmark runs of
// `identify` and `autotune`: an FSM unlike paper 000's (K = 15, w0 = 200 rad/s, zeta = 0.04, 50 us
// dead time, 1e-8 raw/sqrt(Hz) sensor noise: 1 urad rms) at 20 kHz under a PID-alpha designed for
// it; and the phase margin paper 000's rule aims at on a given plant, the truth autotune's
// measured margin is held to.
#include <cmath>
#include <complex>
#include <functional>
#include <string>

namespace nanoloop::daemon::test {

inline constexpr double kIdentK = 15, kIdentW0 = 200, kIdentZeta = 0.04, kIdentDead = 50e-6,
                        kIdentRate = 20000;

/// The config's YAML. `loop_extra`: lines added under `loop:` (e.g. a realtime block, 2-space
/// indented keys of loop); `plant_extra`: keys added to the fsm plant (8 spaces, e.g.
/// "        mass-factor: 1.5\n"); `controller`: the axis's controller mapping (6 spaces), empty:
/// the PID-alpha designed for the plant (its design plant's delay is the dead time plus the
/// hold's T/2: 75 us).
inline std::string ident_fsm_config(const std::string& name, const std::string& loop_extra = "",
                                    const std::string& plant_extra = "",
                                    const std::string& controller = "") {
  return "name: " + name + "\nloop:\n  rate-hz: 20000\n" + loop_extra + R"(backend:
  type: sim
  options:
    seed: 3
    plants:
      - kind: fsm
        gain: 15
        w0-rad-s: 200
        zeta: 0.04
        delay-s: 50.0e-6
)" + plant_extra +
         R"(        sensor:
          noise-density: 1.0e-8
axes:
  - name: x
    sensor: fsm.x.angle
    actuator: fsm.x.current
    controller:
)" +
         (controller.empty() ? std::string(R"(      method: pid-alpha
      plant-gain: 15
      plant-w0: 200
      plant-zeta: 0.04
      delay: 75.0e-6
      fc-hz: 200
      alpha: 3
)")
                             : controller) +
         R"(    limits:
      reference: [-0.0262, 0.0262]
      output: [-2.0, 2.0]
      following-error: 0.005
      saturation-time: 0.01
    safe-output: 0.0
)";
}

/// The phase margin paper 000's rule aims at on plant G (a function of w in rad/s, delays
/// included): C(s) = kp + ki/s + kd s/(s/wt + 1) with eqs (3)-(7) on G (kp = 1/(alpha |G(j wc)|),
/// kd = kp alpha/wc, ki = kp wc/alpha^2, wt = alpha wc), and the margin 180 + arg(C G) at the
/// frequency where |C G| = 1 (found by bisection between wc/3 and 3 wc), in degrees.
inline double pid_alpha_target_phase_margin_deg(
    const std::function<std::complex<double>(double)>& G, double fc_hz, double alpha) {
  using C = std::complex<double>;
  const double wc = 2 * M_PI * fc_hz;
  const double kp = 1 / (alpha * std::abs(G(wc)));
  const double kd = kp * alpha / wc, ki = kp * wc / (alpha * alpha), wt = alpha * wc;
  const auto L = [&](double w) {
    const C s(0, w);
    return (kp + ki / s + kd * s / (s / wt + 1.0)) * G(w);
  };
  double lo = wc / 3, hi = wc * 3;  // |L| falls through 1 in between
  for (int i = 0; i < 200; ++i) {
    const double mid = std::sqrt(lo * hi);
    (std::abs(L(mid)) > 1 ? lo : hi) = mid;
  }
  double pm = 180 + std::arg(L(lo)) * 180 / M_PI;
  while (pm > 180) pm -= 360;
  return pm;
}

}  // namespace nanoloop::daemon::test
