// The stability gate on the config path (make_backend): no controller reaches a loop before the
// sampled loop at the loop's rate, on the simulator's own plant, has been judged.
//
// The expected margins come from the continuous loop plus the half-sample lag of the hold: for a
// crossover well below the Nyquist frequency the sampled loop's phase at w is the continuous
// one minus w T / 2 (the ZOH), the controller's Tustin phase error being O((wT)^3). The
// expectation is computed here from the design's continuous controller and the simulator's
// plant model, independently of controllers::SampledLoop.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <numbers>
#include <sstream>

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/controllers/filters.hpp"
#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/config.hpp"
#include "support/fsm_test_config.hpp"

namespace nanoloop::daemon {
namespace {

constexpr double kPi = std::numbers::pi;

#define EXPECT_CONTAINS(haystack, needle) \
  EXPECT_NE((haystack).find(needle), std::string::npos) << "message: " << (haystack)

std::string replace(std::string s, const std::string& from, const std::string& to) {
  const auto pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  return s.replace(pos, from.size(), to);
}

// The test config (simulated FSM, PID-alpha alpha = 3) at `rate_hz` with crossover `fc_hz`.
std::string fsm(double rate_hz, double fc_hz, const std::string& controller_extra = "") {
  test::FsmTestConfig o;
  o.controller = controller_extra;
  std::string s = test::fsm_test_config(o);
  s = replace(s, "rate-hz: 50000", fmt::format("rate-hz: {}", rate_hz));
  return replace(s, "fc-hz: 400", fmt::format("fc-hz: {}", fc_hz));
}

std::string gate_error(const std::string& text) {
  try {
    Config c = load_config_text(text, "test.yaml");
    (void)make_backend(c);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(accepted)";
}

// 180 + arg(C P) at w, minus the hold's w T / 2, in degrees (see the header).
double predicted_margin_deg(const AxisConfig& a, const controllers::TransferFunction& plant,
                            double w, double dt) {
  const controllers::Complex l = a.design.two_dof.cy.at(w) * plant.at(w);
  double m = std::arg(l) * 180.0 / kPi + 180.0 - w * dt / 2.0 * 180.0 / kPi;
  while (m > 180.0) m -= 360.0;
  while (m <= -180.0) m += 360.0;
  return m;
}

TEST(SafetyGate, TheShippedDesignIsAcceptedWithItsSampledMarginsAgainstTheSimulatorsPlant) {
  Config c = load_config_text(fsm(50000, 400), "test.yaml");
  const auto backend = make_backend(c);
  const AxisConfig& a = c.axes[0];
  EXPECT_TRUE(a.gate_plant.from_backend);
  EXPECT_CONTAINS(a.gate_plant.source, "fsm.x.current -> fsm.x.angle");
  EXPECT_CONTAINS(a.gate_text, "stable: sampled loop at 50000 Hz");
  EXPECT_CONTAINS(a.gate_text, "phase margin");
  // The margin the gate reports is the continuous loop's minus the hold's half sample.
  const GateVerdict v = judge_controller(a.gate_plant, a.coefficients, c.gate, false);
  ASSERT_TRUE(v.accepted);
  const double wc = 2.0 * kPi * v.analysis.crossover_hz;
  EXPECT_NEAR(v.analysis.phase_margin_deg,
              predicted_margin_deg(a, a.gate_plant.model, wc, c.period_s()), 0.3);
  // PID-alpha's phase lead at crossover is asin((alpha^2 - 1)/(alpha^2 + 1)) = 53.1 deg for
  // alpha = 3 (paper 000); the 100 us dead time and the 10 us half sample take 15.8 deg at 400 Hz.
  EXPECT_NEAR(std::abs(v.analysis.phase_margin_deg), 53.13 - 360.0 * 400.0 * 110e-6, 2.0);
}

// The case: 3 kHz on a 20 kHz loop with 100 us of dead time (108 deg of lag at the
// crossover, twice PID-alpha's lead) is unstable, and the config does not load.
TEST(SafetyGate, AnUnstableControllerInTheConfigIsRefusedWithItsPolesNamed) {
  const std::string e = gate_error(fsm(20000, 3000));
  EXPECT_CONTAINS(e, "test.yaml:");
  EXPECT_CONTAINS(e, "axes.x.controller (pid-alpha): refused by the stability gate: unstable");
  EXPECT_CONTAINS(e, "closed-loop pole(s) on or outside the unit circle: z = ");
  EXPECT_CONTAINS(e, "the sim backend's plant model");
}

// 900 Hz at 20 kHz: the continuous loop keeps 53.1 - 360 * 900 * 100e-6 = 20.7 deg, above the
// 20 deg floor, but the hold takes another 360 * 900 * 25e-6 = 8.1 deg: the loop that runs has
// about 12.6 deg. The gate judges the loop that runs.
TEST(SafetyGate, TheHoldsHalfSampleIsWhatPushesALoopBelowTheFloor) {
  Config c = load_config_text(fsm(20000, 900), "test.yaml");
  const AxisConfig& a = c.axes[0];
  const controllers::Loop continuous(a.design.plant, a.design.two_dof);
  EXPECT_GT(std::abs(continuous.analyze().phase_margin_deg), 20.0);  // design alone would pass
  const std::string e = gate_error(fsm(20000, 900));
  EXPECT_CONTAINS(e, "refused by the stability gate: margins below the floors: phase margin");
  EXPECT_CONTAINS(e, "allow-low-margin: true");
  // The number in the message is the prediction's, on the simulator's plant.
  Config forced = load_config_text(fsm(20000, 900, "      allow-low-margin: true\n"), "test.yaml");
  (void)make_backend(forced);
  const GateVerdict v = judge_controller(forced.axes[0].gate_plant, a.coefficients, c.gate, false);
  EXPECT_TRUE(v.stable);
  EXPECT_FALSE(v.accepted);
  const double wc = 2.0 * kPi * v.analysis.crossover_hz;
  EXPECT_NEAR(v.analysis.phase_margin_deg,
              predicted_margin_deg(a, forced.axes[0].gate_plant.model, wc, c.period_s()), 0.5);
  EXPECT_LT(std::abs(v.analysis.phase_margin_deg), 20.0);
}

TEST(SafetyGate, AllowLowMarginAcceptsALowMarginButNeverAnUnstableLoop) {
  Config c = load_config_text(fsm(20000, 900, "      allow-low-margin: true\n"), "test.yaml");
  (void)make_backend(c);
  EXPECT_CONTAINS(c.axes[0].gate_text, "LOW MARGIN accepted on request");
  EXPECT_CONTAINS(gate_error(fsm(20000, 3000, "      allow-low-margin: true\n")), "unstable");
}

TEST(SafetyGate, TheFloorsAreConfigurable) {
  // 37 deg passes the default 20 deg floor (above) but not a 45 deg one.
  const std::string strict = fsm(50000, 400) + "safety-gate:\n  phase-margin-deg: 45\n";
  EXPECT_CONTAINS(gate_error(strict), "phase margin 37.");
  EXPECT_CONTAINS(gate_error(strict), "< 45.0");
  // 900 Hz at 20 kHz also has only 2 dB of upper gain margin.
  const std::string lax =
      fsm(20000, 900) + "safety-gate:\n  phase-margin-deg: 10\n  upper-gain-margin-db: 1\n";
  EXPECT_EQ(gate_error(lax), "(accepted)");
  EXPECT_NE(gate_error(fsm(50000, 400) + "safety-gate:\n  phase-margin-deg: 120\n"), "(accepted)");
}

TEST(SafetyGate, AnAxisOnAChannelTheBackendDoesNotHaveIsAConfigError) {
  const std::string e =
      gate_error(replace(fsm(50000, 400), "sensor: fsm.x.angle", "sensor: fsm.z.angle"));
  EXPECT_CONTAINS(
      e,
      "axes[0].sensor: 'fsm.z.angle' is not allowed (an input channel of the sim backend: "
      "fsm.x.angle, fsm.y.angle)");
}

// ---- filters: part of the loop the gate judges ---------------------------------------------

std::string shipped(const std::string& name) {
  std::ifstream in(std::string(NANOLOOP_CONFIG_DIR) + "/" + name);
  std::stringstream ss;
  ss << in.rdbuf();
  EXPECT_FALSE(ss.str().empty()) << name;
  return ss.str();
}

// Every axis of `text` gets `filters` (YAML list items, indented for an axis key).
std::string with_axis_filters(std::string text, const std::string& filters) {
  std::size_t pos = 0;
  while ((pos = text.find("\n    safe-output:", pos)) != std::string::npos) {
    const std::string block = "\n    filters:\n" + filters;
    text.insert(pos, block);
    pos += block.size() + 1;
  }
  return text;
}

TEST(SafetyGate, AutoNotchesTakeThePiezoStagesResonancesOutOfItsGainMargin) {
  // config/piezo-pi2d.yaml: the PI2D design shapes the first mode; the sampled loop's upper gain
  // margin sits at the fourth (1578 Hz = sqrt(9.83e7) / 2 pi, zeta 8e-4), which the design does
  // not see. `notch: auto` notches modes 2-4 (above the crossover, the first left alone): the
  // margin then no longer sits on a resonance, and the phase margin pays the notches' lag at the
  // crossover, computed here from the three sections themselves.
  const std::string text = shipped("piezo-pi2d.yaml");
  Config plain = load_config_text(text, "piezo.yaml");
  (void)make_backend(plain);
  Config notched = load_config_text(with_axis_filters(text, "      - notch: auto\n"), "piezo.yaml");
  (void)make_backend(notched);
  const double f4 = std::sqrt(9.83e7) / (2.0 * kPi), f2 = std::sqrt(6.026e7) / (2.0 * kPi);
  for (std::size_t i = 0; i < 2; ++i) {
    const AxisConfig& a = plain.axes[i];
    const AxisConfig& b = notched.axes[i];
    ASSERT_EQ(b.filter_sections.size(), 3u) << b.name;
    EXPECT_EQ(b.coefficients.n, a.coefficients.n + 6);
    EXPECT_CONTAINS(b.gate_text, "filters: notch 1235 Hz, 40 dB deep");
    const GateVerdict va = judge_controller(a.gate_plant, a.coefficients, GateFloors{}, true);
    const GateVerdict vb = judge_controller(b.gate_plant, b.coefficients, GateFloors{}, true);
    ASSERT_TRUE(va.analysis.upper_gain_margin && vb.analysis.upper_gain_margin);
    EXPECT_NEAR(va.analysis.upper_gain_margin->frequency_hz, f4, 0.01 * f4) << va.text;
    EXPECT_LT(vb.analysis.upper_gain_margin->frequency_hz, 0.5 * f2) << vb.text;
    EXPECT_GT(vb.analysis.upper_gain_margin->db, va.analysis.upper_gain_margin->db) << vb.text;
    const double fc = va.analysis.crossover_hz;
    double lag_deg = 0.0;
    for (const controllers::FilterSection& f : b.filter_sections)
      lag_deg -=
          std::arg(
              controllers::discretize(f, plain.period_s()).frequency_response(2.0 * kPi * fc)) *
          180.0 / kPi;
    EXPECT_GT(lag_deg, 1.0);
    EXPECT_NEAR(va.analysis.phase_margin_deg - vb.analysis.phase_margin_deg, lag_deg, 0.2)
        << vb.text;
  }
}

TEST(SafetyGate, ALowPassCostsThePhaseMarginItsPhaseLagAtTheCrossover) {
  // A maximally flat low-pass at 5 kHz has |H| = 1 / sqrt(1 + (f/fc)^4) ~ 1 - 3e-5 at the FSM
  // loop's 425 Hz crossover, so the crossover stays put and the phase margin drops by the
  // filter's lag there, arg H(e^{jwT}) (the prewarped Tustin section's own value).
  Config plain = load_config_text(fsm(50000, 400), "test.yaml");
  (void)make_backend(plain);
  const std::string lp = replace(
      fsm(50000, 400),
      "\n    safe-output:", "\n    filters:\n      - low-pass: {f-hz: 5000}\n    safe-output:");
  Config filtered = load_config_text(lp, "test.yaml");
  (void)make_backend(filtered);
  const GatePlant& plant = plain.axes[0].gate_plant;
  const GateVerdict a = judge_controller(plant, plain.axes[0].coefficients, GateFloors{}, false);
  const GateVerdict b = judge_controller(plant, filtered.axes[0].coefficients, GateFloors{}, false);
  const double fc = a.analysis.crossover_hz;
  const controllers::StateSpace h =
      controllers::discretize(controllers::FilterSection::low_pass(5000.0), plain.period_s());
  const double lag_deg = -std::arg(h.frequency_response(2.0 * kPi * fc)) * 180.0 / kPi;
  EXPECT_GT(lag_deg, 6.0);  // 2 zeta r / (1 - r^2) = 0.121 rad = 6.9 deg at r = 0.085
  EXPECT_NEAR(b.analysis.crossover_hz, fc, 0.01 * fc);
  EXPECT_NEAR(a.analysis.phase_margin_deg - b.analysis.phase_margin_deg, lag_deg, 0.1);
}

TEST(SafetyGate, BadFiltersAreConfigErrorsNamingTheEntry) {
  const std::string base = fsm(50000, 400);
  auto with = [&](const std::string& f) {
    return replace(base, "\n    safe-output:", "\n    filters:\n" + f + "    safe-output:");
  };
  auto err = [&](const std::string& f) {
    try {
      (void)load_config_text(with(f), "test.yaml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_CONTAINS(err("      - notch: {f-hz: 30000, depth-db: 20, width-hz: 100}\n"),
                  "filters[0]: notch.f-hz = 30000");
  EXPECT_CONTAINS(err("      - notch: {f-hz: 30000, depth-db: 20, width-hz: 100}\n"), "25000");
  EXPECT_CONTAINS(err("      - notch: sometimes\n"),
                  "'sometimes' is not allowed (auto, or a mapping");
  EXPECT_CONTAINS(err("      - notch: {f-hz: 800, depth-db: 20}\n"),
                  "missing required key 'width-hz'");
  EXPECT_CONTAINS(err("      - band-stop: {f-hz: 800}\n"), "band-stop");
  EXPECT_CONTAINS(err("      - {notch: auto, low-pass: {f-hz: 5000}}\n"),
                  "exactly one of notch or low-pass");
  EXPECT_CONTAINS(err("      - low-pass: {f-hz: 5000, zeta: 0}\n"), "low-pass.zeta = 0");
  std::string six;
  for (int i = 0; i < 6; ++i) six += "      - low-pass: {f-hz: 5000}\n";
  EXPECT_CONTAINS(err(six), "6 sections is not allowed (at most 5)");
}

}  // namespace
}  // namespace nanoloop::daemon
