// Model-inversion feedforward on the simulated setups (inversion_feedforward.hpp,
// inversion_simulation.hpp), through LoopCore as nanoloopd runs it: on paper 002's piezo stage
// (config/piezo-pi2d.yaml with 1 nm rms of sensor noise) and paper 000's FSM
// (config/fsm-pid-alpha.yaml) a smooth step's following error over the move falls at least
// fivefold; the table ends where the config's plant says (A / P(0), plus the 2DOF controller's
// own c2(0) A for PI2D); a model 20 % off still converges to the reference and still beats
// feedback alone, by the factor |1 - P / P_m| predicts for the one-DOF FSM loop; the config key
// and the moves that cannot be inverted are refused with what is allowed. Periodic trajectories
// (a table of one period per axis): a 100 Hz circle on both axes of the piezo stage, its
// steady-state error per axis and its contour error at least fivefold lower (a 4 um radius); with
// the model's modes 20 % off, the ratio inversion.hpp's e = S (1 - P/P_m) r predicts at the
// circle's frequency; the table of a sine is A |F(w)| sin(w t + arg F(w)) of the configured model.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <sstream>

#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/sampled_loop.hpp"
#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/inversion_simulation.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/daemon/rt/alloc_counter.hpp"

namespace nanoloop::daemon {
namespace {

std::string read_file(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}
std::string config_path(const std::string& name) {
  return std::string(NANOLOOP_CONFIG_DIR) + "/" + name;
}
std::string replace_once(std::string s, const std::string& from, const std::string& to) {
  const std::size_t pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  if (pos != std::string::npos) s.replace(pos, from.size(), to);
  return s;
}

// config/piezo-pi2d.yaml with 1 nm rms of sensor noise (2e5 V/m: 2e-4 V rms over 15 kHz, as
// test_identify) and the x axis's feedforward key.
Config piezo(const std::string& feedforward = "{kind: inversion, cutoff-hz: 1000}") {
  std::string text = read_file(config_path("piezo-pi2d.yaml"));
  text = replace_once(text, "        name: stage\n",
                      "        name: stage\n        sensor:\n          noise-density: 1.63e-6\n");
  text = replace_once(
      text, "    safe-output: 0.0                   # 100 V bias: the middle of the stroke\n",
      "    safe-output: 0.0\n    feedforward: " + feedforward + "\n");
  return load_config_text(text, "piezo-inversion.yaml");
}
Config fsm() {
  std::string text = read_file(config_path("fsm-pid-alpha.yaml"));
  // The first axis's `safe-output: 0.0` line.
  const std::size_t pos = text.find("    safe-output: 0.0");
  EXPECT_NE(pos, std::string::npos);
  const std::size_t eol = text.find('\n', pos);
  text.insert(eol + 1, "    feedforward: {kind: inversion, cutoff-hz: 2000}\n");
  return load_config_text(text, "fsm-inversion.yaml");
}

double rms_improvement(const InversionRun& r) {
  return inversion_json(r)["rms_improvement"].get<double>();
}
double error_of(const InversionRun& r, const char* which, const char* what = "rms_error") {
  return inversion_json(r)[which][what].get<double>();
}
// The mean error over the last `n` samples: where the loop rests.
double final_error(const SimulationResult& s, std::size_t n) {
  const AxisTrace& t = s.axes.at(0);
  double sum = 0.0;
  for (std::size_t k = t.error.size() - n; k < t.error.size(); ++k) sum += t.error[k];
  return sum / static_cast<double>(n);
}

// 5 um in 10 ms (a quarter of the stroke; 0.94 mm/s at its middle), 60 ms simulated.
const double kA = 5e-6;
const Trajectory kMove = Trajectory::smooth_step(kA, 0.01);

TEST(InversionFeedforward, ThePiezoSmoothStepsErrorFallsAtLeastFivefoldWithSensorNoise) {
  const Config cfg = piezo();
  const InversionRun r = simulate_inversion(cfg, "x", kMove, 0.06, {});
  EXPECT_TRUE(r.feedback_alone.trips.empty());
  EXPECT_TRUE(r.with_feedforward.trips.empty());
  const double alone = error_of(r, "feedback_alone"), with = error_of(r, "with_feedforward");
  EXPECT_GE(alone / with, 5.0) << alone << " -> " << with;
  std::printf(
      "[ measured ] piezo smooth step rms error over the move: %.4g -> %.4g m (%.3gx), max %.4g -> "
      "%.4g, peak %.4g V\n",
      alone, with, alone / with, error_of(r, "feedback_alone", "max_error"),
      error_of(r, "with_feedforward", "max_error"), r.feedforward.peak);
  EXPECT_DOUBLE_EQ(rms_improvement(r), alone / with);
  // The table's end, from the config: P(0) = sum sigma^2 / w^2 of the modes (paper 002 eq 15),
  // and PI2D's own reference path Cy - Cr = c2, c2(0) = N20 / D20 (eq 5) of the design on them.
  const double p0 = 51.2 / 2.025e7 + 0.05 / 6.026e7 + 0.3125 / 6.61e7 + 0.6125 / 9.83e7;
  controllers::Pi2dSpec s;
  s.modes = {
      {51.2, 99, 2.025e7}, {0.05, 7.76, 6.026e7}, {0.3125, 13.01, 6.61e7}, {0.6125, 15.86, 9.83e7}};
  s.delay_s = 106.667e-6;
  s.radius_ratio = 0.85;
  const controllers::Pi2dCoefficients& k = controllers::design_pi2d(s).coefficients;
  EXPECT_NEAR(r.feedforward.plant_dc_gain, p0, 1e-12 * p0);
  EXPECT_NEAR(r.feedforward.final_value, kA * (1.0 / p0 + k.N20 / k.D20), 1e-6 * kA * (1.0 / p0));
  EXPECT_NEAR(r.feedforward.table.back(), r.feedforward.final_value, 1e-6 * r.feedforward.peak);
  // And the plant's input at rest is A / P(0): the table and the controller's output together.
  const AxisTrace& t = r.with_feedforward.axes[0];
  double u = 0.0;
  for (std::size_t j = t.output.size() - 300; j < t.output.size(); ++j) u += t.output[j];
  EXPECT_NEAR(u / 300.0, kA / p0, 0.01 * kA / p0);
}

TEST(InversionFeedforward, TheFsmSmoothStepsErrorFallsAtLeastFivefoldAndTheTableEndsAtAOverP0) {
  const Config cfg = fsm();
  const double a = 2e-3;  // 2 mrad in 20 ms
  const InversionRun r = simulate_inversion(cfg, "x", Trajectory::smooth_step(a, 0.02), 0.05, {});
  EXPECT_TRUE(r.with_feedforward.trips.empty());
  EXPECT_GE(rms_improvement(r), 5.0)
      << error_of(r, "feedback_alone") << " -> " << error_of(r, "with_feedforward");
  std::printf(
      "[ measured ] fsm smooth step rms error over the move: %.4g -> %.4g rad (%.3gx), peak %.4g "
      "A\n",
      error_of(r, "feedback_alone"), error_of(r, "with_feedforward"), rms_improvement(r),
      r.feedforward.peak);
  // PID-alpha is one-DOF: the table ends at A / P(0), paper 000's plant K w0 / (s^2 + 2 zeta w0
  // s + w0^2) with the config's plant-gain K = 12.45 and plant-w0 = 130.1: P(0) = K / w0.
  const double p0 = 12.45 / 130.1;
  EXPECT_NEAR(r.feedforward.plant_dc_gain, p0, 1e-12 * p0);
  EXPECT_NEAR(r.feedforward.final_value, a / p0, 1e-9 * a / p0);
  EXPECT_NEAR(r.feedforward.table.back(), a / p0, 1e-6 * r.feedforward.peak);
  EXPECT_EQ(r.feedforward.cy_minus_cr_dc, 0.0);
}

TEST(InversionFeedforward, AModelTwentyPercentOffStillConvergesAndBeatsFeedbackAlone) {
  // Piezo (PI2D: integral action), the model's gain 0.8 and 1.2 times the plant's.
  const Config cfg = piezo();
  const AxisConfig& ax = *cfg.find_axis("x");
  for (const double g : {0.8, 1.2}) {
    InversionOptions o;
    o.model = g * ax.design.plant;
    o.model = o.model->with_delay(ax.design.plant.delay_s());
    o.model_source = fmt::format("{} x the design plant", g);
    const InversionRun r = simulate_inversion(cfg, "x", kMove, 0.06, o);
    EXPECT_TRUE(r.with_feedforward.trips.empty()) << g;
    EXPECT_LT(error_of(r, "with_feedforward"), error_of(r, "feedback_alone")) << g;
    EXPECT_GT(rms_improvement(r), 2.0) << g;
    std::printf("[ measured ] piezo, model x %.1f: %.3gx, final error %.3g m\n", g,
                rms_improvement(r), final_error(r.with_feedforward, 300));
    // Converged: the mean error over the last 10 ms is within the 1 nm sensor noise.
    EXPECT_LT(std::abs(final_error(r.with_feedforward, 300)), 1e-9) << g;
  }
  // The one-DOF FSM loop: e = S (1 - P / P_m) r (inversion.hpp), 1/6 of feedback alone's S r
  // for P_m = 1.2 P; the Q, the lost preview and the 16-bit sensor move it by a few per cent.
  const Config f = fsm();
  const AxisConfig& fx = *f.find_axis("x");
  InversionOptions o;
  o.model = (1.2 * fx.design.plant).with_delay(fx.design.plant.delay_s());
  o.model_source = "1.2 x the design plant";
  const InversionRun r = simulate_inversion(f, "x", Trajectory::smooth_step(2e-3, 0.02), 0.05, o);
  EXPECT_NEAR(rms_improvement(r), 6.0, 0.6);
  std::printf("[ measured ] fsm, model x 1.2: %.3gx\n", rms_improvement(r));
}

TEST(InversionFeedforward, MovesThatCannotBeInvertedAreRefusedSayingWhatIsAllowed) {
  const Config gated = [] {
    Config c = fsm();
    return c;
  }();
  const AxisConfig& a = *gated.find_axis("x");
  const auto err = [&](const Trajectory& t, InversionOptions o = {}) {
    try {
      (void)design_inversion_feedforward(a, gated.rate_hz, t, o);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_NE(err(Trajectory::step(1e-3))
                .find("step is not allowed (the inverse of a step is an "
                      "impulse: use smooth-step"),
            std::string::npos)
      << err(Trajectory::step(1e-3));
  EXPECT_NE(err(Trajectory::triangle(1e-3, 10)).find("a triangle trajectory is not allowed"),
            std::string::npos);
  // 20 mrad in 0.1 ms: 375 rad/s at its middle, above the config's slew limit 100 rad/s.
  EXPECT_NE(err(Trajectory::smooth_step(0.02, 1e-4)).find("above the axis's slew limit 100/s"),
            std::string::npos)
      << err(Trajectory::smooth_step(0.02, 1e-4));
  // 20 mrad in 2 ms: r'' / (K w0^2) alone peaks at 5.77 A / T^2 / (K w0^2) = 2.2 A > 2 A.
  EXPECT_NE(err(Trajectory::smooth_step(0.02, 2e-3)).find("outside the output limits [-2, 2]"),
            std::string::npos)
      << err(Trajectory::smooth_step(0.02, 2e-3));
  InversionOptions high;
  high.cutoff_hz = 30000.0;
  EXPECT_NE(err(Trajectory::smooth_step(1e-3, 0.02), high)
                .find("cutoff-hz 30000 is not allowed (0 < cutoff-hz <= 25000"),
            std::string::npos);
  EXPECT_EQ(err(Trajectory::ramp(0.05, 1e-3)), "(accepted)");
}

// ---- periodic trajectories ----

// config/piezo-pi2d.yaml with 1 nm rms sensor noise and `kind: inversion` on both axes.
Config piezo_xy() {
  std::string text = read_file(config_path("piezo-pi2d.yaml"));
  text = replace_once(text, "        name: stage\n",
                      "        name: stage\n        sensor:\n          noise-density: 1.63e-6\n");
  const std::string key = "    feedforward: {kind: inversion, cutoff-hz: 1000}\n";
  text = replace_once(
      text, "    safe-output: 0.0                   # 100 V bias: the middle of the stroke\n",
      "    safe-output: 0.0\n" + key);
  text = replace_once(text, "    safe-output: 0.0\n# The stability gate",
                      "    safe-output: 0.0\n" + key + "# The stability gate");
  return load_config_text(text, "piezo-xy-inversion.yaml");
}

// The paper 002 modes of the config, their frequencies times `f` (damping ratios and sigma^2 kept).
std::vector<controllers::Mode> piezo_modes(double f = 1.0) {
  std::vector<controllers::Mode> m = {
      {51.2, 99, 2.025e7}, {0.05, 7.76, 6.026e7}, {0.3125, 13.01, 6.61e7}, {0.6125, 15.86, 9.83e7}};
  for (controllers::Mode& x : m) {
    x.a1 *= f;
    x.w2 *= f * f;
  }
  return m;
}

// The 100 Hz circle of 4 um: 300 cycles per period at 30 kHz; 0.2 s = 20 periods, the last 10
// measured. Feedback alone lags it by a large part of a micron (PI2D's bandwidth is a few hundred
// Hz). From the middle of the stroke y goes up to 8 um: clear of the stage's +-10 um end stops
// (the simulated stage clips its position there, which no linear model explains).
const double kRadius = 4e-6;
const Trajectory kCircle = Trajectory::circle(kRadius, 100.0);

double axis_error(const nlohmann::json& j, const std::string& axis, const char* side) {
  return j["axes"][axis][side]["rms_error"].get<double>();
}

TEST(InversionFeedforwardPeriodic,
     ACircleOnThePiezoStageHasAFifthOfTheErrorPerAxisAndOnTheContour) {
  const Config cfg = piezo_xy();
  const PeriodicInversionRun r = simulate_periodic_inversion(cfg, {"x", "y"}, kCircle, 0.2, {});
  EXPECT_TRUE(r.feedback_alone.trips.empty());
  EXPECT_TRUE(r.with_feedforward.trips.empty());
  EXPECT_EQ(r.plan.period_samples, 300);
  EXPECT_TRUE(r.plan.note.empty());  // 30000 / 100 is whole
  EXPECT_EQ(r.window_periods, 10U);
  const nlohmann::json j = periodic_inversion_json(r);
  // The tables start with the circle, so they carry the mean input F(1) R(0) (inversion.hpp
  // (4)): x's reference R sin has none, y's R (1 - cos) has R, F(1) = 1/P(0) + c2(0) from the
  // config's modes and PI2D design (as for the smooth step above).
  const double dc = 51.2 / 2.025e7 + 0.05 / 6.026e7 + 0.3125 / 6.61e7 + 0.6125 / 9.83e7;
  controllers::Pi2dSpec s;
  s.modes = piezo_modes();
  s.delay_s = 106.667e-6;
  s.radius_ratio = 0.85;
  const controllers::Pi2dCoefficients& pk = controllers::design_pi2d(s).coefficients;
  const double mean_y = kRadius * (1.0 / dc + pk.N20 / pk.D20);
  for (const std::string axis : {"x", "y"}) {
    const double alone = axis_error(j, axis, "feedback_alone");
    const double with = axis_error(j, axis, "with_feedforward");
    EXPECT_GE(alone / with, 5.0) << axis << ": " << alone << " -> " << with;
    EXPECT_TRUE(j["axes"][axis]["integral_action"].get<bool>());  // PI2D's integrator
    EXPECT_NEAR(j["axes"][axis]["mean"].get<double>(), axis == "x" ? 0.0 : mean_y, 1e-6 * mean_y);
    std::printf("[ measured ] circle axis %s rms error %.4g -> %.4g m (%.3gx), peak %.4g V\n",
                axis.c_str(), alone, with, alone / with, j["axes"][axis]["peak"].get<double>());
  }
  const double c0 = j["contour_error"]["feedback_alone"]["rms"].get<double>();
  const double c1 = j["contour_error"]["with_feedforward"]["rms"].get<double>();
  const double p0 = j["position_error"]["feedback_alone"]["rms"].get<double>();
  const double p1 = j["position_error"]["with_feedforward"]["rms"].get<double>();
  EXPECT_GE(c0 / c1, 5.0) << c0 << " -> " << c1;
  EXPECT_GE(p0 / p1, 5.0) << p0 << " -> " << p1;
  std::printf("[ measured ] circle contour error rms %.4g -> %.4g m, position %.4g -> %.4g m\n", c0,
              c1, p0, p1);
}

TEST(InversionFeedforwardPeriodic,
     WithTheModesTwentyPercentOffTheErrorIsWhatOneMinusPOverPmLeaves) {
  // The model's modes 20 % higher in frequency than the stage's. With F from P_m, e = S (1 - P /
  // P_m) r, feedback alone e0 = S (1 + P (Cy - Cr)) r (inversion.hpp): on each axis's single
  // line at 100 Hz (its DC is the integrator's) the ratio of the steady-state errors is
  // |1 - P / P_m| / |1 + P (Cy - Cr)| at 100 Hz, P the simulated stage (the gate's plant),
  // evaluated here from the sampled loops, not from the run.
  Config cfg = piezo_xy();
  Config gated = cfg;
  (void)make_backend(gated);
  const AxisConfig& a = *gated.find_axis("x");
  InversionOptions o;
  o.model = controllers::modal_plant(piezo_modes(1.2), a.design.plant.delay_s());
  o.model_source = "the modes 1.2 x higher";
  const PeriodicInversionRun r = simulate_periodic_inversion(cfg, {"x", "y"}, kCircle, 0.6, o);
  ASSERT_TRUE(r.with_feedforward.trips.empty());
  const nlohmann::json j = periodic_inversion_json(r);
  const controllers::SampledLoop truth(a.gate_plant.model, a.coefficients,
                                       a.gate_plant.computation_delay_s);
  const controllers::SampledLoop model(*o.model, a.coefficients, a.gate_plant.computation_delay_s);
  const double w = 2.0 * std::numbers::pi * 100.0;
  const std::complex<double> p = truth.P(w), pm = model.P(w);
  const std::complex<double> c2 = truth.Cy(w) - truth.Cr(w);
  const double predicted = std::abs(1.0 - p / pm) / std::abs(1.0 + p * c2);
  for (const std::string axis : {"x", "y"}) {
    const double ratio =
        axis_error(j, axis, "with_feedforward") / axis_error(j, axis, "feedback_alone");
    // 5 %: what the prediction leaves out, the stage's -40 dB cross-coupling (1 % of the other
    // axis's motion, 40 nm against errors of 200-350 nm, mostly the same in both runs) and the
    // 1 nm sensor noise.
    EXPECT_NEAR(ratio, predicted, 0.05 * predicted) << axis;
    std::printf("[ measured ] modes 1.2x, axis %s: error ratio %.4g, predicted %.4g\n",
                axis.c_str(), ratio, predicted);
  }
}

TEST(InversionFeedforwardPeriodic, TheTableOfASineIsAmplitudeTimesFOfTheConfiguredModel) {
  // F = 1/P + Cy - Cr (inversion.hpp (1)) from the x axis's sampled loop on the controller's
  // design plant: on the bin of a 100 Hz sine the table is A |F| sin(w t + arg F).
  Config gated = piezo_xy();
  (void)make_backend(gated);
  const AxisConfig& a = *gated.find_axis("x");
  const double amp = 2e-6, f = 100.0, dt = 1.0 / 30000.0;
  const PeriodicInversionFeedforward t =
      design_periodic_inversion(a, gated.rate_hz, Trajectory::sine(amp, f), 0, {});
  ASSERT_EQ(t.table.size(), 300U);
  const controllers::SampledLoop loop(a.design.plant, a.coefficients,
                                      a.gate_plant.computation_delay_s);
  const double w = 2.0 * std::numbers::pi * f;
  const std::complex<double> fw = 1.0 / loop.P(w) + loop.Cy(w) - loop.Cr(w);
  const double peak = amp * std::abs(fw);
  for (std::size_t k = 0; k < t.table.size(); ++k)
    ASSERT_NEAR(t.table[k], peak * std::sin(w * static_cast<double>(k) * dt + std::arg(fw)),
                1e-6 * peak)
        << k;
  // 35 Hz is 857.14 cycles: moved to 30000 / 857 Hz, as learning's periodic_plan() does.
  const PeriodicInversionFeedforward m =
      design_periodic_inversion(a, gated.rate_hz, Trajectory::triangle(amp, 35.0), 0, {});
  EXPECT_EQ(m.plan.period_samples, 857);
  EXPECT_DOUBLE_EQ(m.plan.trajectory.freq_hz(), 30000.0 / 857.0);
  EXPECT_NE(m.plan.note.find("frequency 35 Hz moved to"), std::string::npos) << m.plan.note;
}

TEST(InversionFeedforwardPeriodic, WhatCannotBePlayedIsRefusedNamingTheValueAndWhatIsAllowed) {
  Config gated = fsm();
  (void)make_backend(gated);
  const AxisConfig& a = *gated.find_axis("x");
  const auto err = [&](const Trajectory& t, std::size_t component = 0) {
    try {
      (void)design_periodic_inversion(a, gated.rate_hz, t, component, {});
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_EQ(err(Trajectory::sine(1e-3, 50.0)), "(accepted)");
  // 2 pi 2000 Hz 10 mrad = 126 rad/s, above the FSM config's slew limit 100 rad/s.
  EXPECT_NE(err(Trajectory::sine(0.01, 2000.0))
                .find("up to 125.664/s, above the axis's slew "
                      "limit 100/s"),
            std::string::npos)
      << err(Trajectory::sine(0.01, 2000.0));
  // 5 mrad at 300 Hz (9.4 rad/s): |1/P| ~ w^2 / (P(0) w0^2), P(0) = 12.45 / 130.1 rad/A, is
  // 2190 A/rad there: 11 A, above the 2 A range.
  EXPECT_NE(err(Trajectory::sine(0.005, 300.0)).find("outside the output limits [-2, 2]"),
            std::string::npos)
      << err(Trajectory::sine(0.005, 300.0));
  EXPECT_NE(err(Trajectory::sine(1e-3, 20000.0))
                .find("2.5 samples per period at 50000 Hz is "
                      "not allowed (4 to"),
            std::string::npos)
      << err(Trajectory::sine(1e-3, 20000.0));
  EXPECT_NE(err(Trajectory::sine(1e-3, 50.0), 1).find("component 1 is not allowed (a sine has 1)"),
            std::string::npos);
  EXPECT_NE(err(Trajectory::smooth_step(1e-3, 0.01)).find("smooth-step trajectory is not periodic"),
            std::string::npos);
}

TEST(InversionFeedforwardPeriodic, PeriodicTablesOnTwoAxesPlayWithoutAllocating) {
  // The simulated piezo stage through LoopCore, as nanoloopd's RT thread runs it: a circle with a
  // table per axis from its first sample, and every 3000 cycles the tables set again under new
  // ids (each swapped in at the next period boundary), 30000 cycles counted.
  Config gated = piezo_xy();
  const std::unique_ptr<hal::Backend> backend = make_backend(gated);
  std::vector<PeriodicInversionFeedforward> ff;
  for (std::size_t k = 0; k < 2; ++k)
    ff.push_back(design_periodic_inversion(gated.axes[k], gated.rate_hz, kCircle, k, {}));
  backend->open();
  LoopCore core(loop_setup(gated), *backend, LoopCore::Options{.start_running = true});
  Command go{.kind = Command::Kind::kTrajectory, .trajectory = ff[0].plan.trajectory};
  go.axis = 0;
  go.axis2 = 1;
  const auto set = [&](std::size_t k, std::uint64_t id) {
    Command c;
    c.kind = Command::Kind::kSetFeedforward;
    c.axis = static_cast<std::uint8_t>(k);
    c.feedforward = {ff[k].table.data(), static_cast<std::uint32_t>(ff[k].table.size()), id};
    return c;
  };
  std::array<std::array<Command, 2>, 2> sets{};  // [generation][axis], ids 1..4
  for (std::size_t g = 0; g < 2; ++g)
    for (std::size_t k = 0; k < 2; ++k) sets[g][k] = set(k, 1 + 2 * g + k);
  std::array<std::uint64_t, 2> playing{};
  std::uint64_t swaps = 0;
  std::array<std::uint64_t, 2> last_id{};
  rt::AllocCounts here{};
  std::uint64_t process = 0;
  {
    const std::uint64_t process_before = rt::process_allocations();
    const rt::ScopedAllocCount scope;
    core.apply(go);
    for (int c = 0; c < 30000; ++c) {
      if (c % 3000 == 0)
        for (const Command& s : sets[static_cast<std::size_t>(c / 3000) % 2]) core.apply(s);
      core.step();
      for (std::size_t k = 0; k < 2; ++k) {
        const std::uint64_t id = core.last().axes[k].feedforward_active_id;
        if (id != 0) ++playing[k];
        if (id != last_id[k] && last_id[k] != 0) ++swaps;
        last_id[k] = id;
      }
    }
    here = scope.counts();
    process = rt::process_allocations() - process_before;
  }
  backend->close();
  EXPECT_EQ(here.allocations, 0U);
  EXPECT_EQ(process, 0U);
  EXPECT_EQ(playing[0], 30000U);  // from sample 0 on, every cycle
  EXPECT_EQ(playing[1], 30000U);
  EXPECT_EQ(swaps, 2U * 9U);  // nine new generations per axis
  EXPECT_EQ(core.state(0), AxisState::kRunning);
  EXPECT_EQ(core.state(1), AxisState::kRunning);
}

TEST(InversionFeedforwardPeriodic, TablesRidingInTheCirclesOwnCommandPlayFromItsFirstSample) {
  // nanoloopd sends a circle and its two tables as one kTrajectory (Command::feedforward and
  // feedforward2): the loop cannot drain the ring between them, so each plays from the
  // trajectory's sample 0. A table that does not fit the period refuses the whole command.
  Config gated = piezo_xy();
  const std::unique_ptr<hal::Backend> backend = make_backend(gated);
  std::vector<PeriodicInversionFeedforward> ff;
  for (std::size_t k = 0; k < 2; ++k)
    ff.push_back(design_periodic_inversion(gated.axes[k], gated.rate_hz, kCircle, k, {}));
  backend->open();
  LoopCore core(loop_setup(gated), *backend, LoopCore::Options{.start_running = true});
  const auto n = static_cast<std::uint32_t>(ff[0].table.size());
  Command go{.kind = Command::Kind::kTrajectory, .trajectory = ff[0].plan.trajectory};
  go.axis = 0;
  go.axis2 = 1;
  go.feedforward = {ff[0].table.data(), n, 1};
  go.feedforward2 = {ff[1].table.data(), n, 2};
  core.apply(go);
  EXPECT_EQ(core.counters().commands_ignored, 0U);
  for (std::uint32_t c = 0; c < n + 5; ++c) {
    core.step();
    for (std::size_t k = 0; k < 2; ++k) {
      const AxisRecord& a = core.last().axes[k];
      ASSERT_EQ(a.feedforward_active_id, k + 1) << "axis " << k << " cycle " << c;
      ASSERT_EQ(a.feedforward_index, c % n) << "axis " << k;
      ASSERT_EQ(a.sample.feedforward, ff[k].table[c % n]) << "axis " << k << " cycle " << c;
      ASSERT_EQ(a.feedforward_sets, 1U);  // the learner's count: a table riding counts as a set
    }
  }
  // y's table one sample short: the command is refused whole, the circle and its tables go on.
  Command bad = go;
  bad.feedforward = {ff[0].table.data(), n, 3};
  bad.feedforward2 = {ff[1].table.data(), n - 1, 4};
  core.apply(bad);
  EXPECT_EQ(core.counters().commands_ignored, 1U);
  core.step();
  for (std::size_t k = 0; k < 2; ++k) {
    EXPECT_EQ(core.last().axes[k].feedforward_active_id, k + 1);
    EXPECT_EQ(core.last().axes[k].feedforward_index, (n + 5) % n);  // not restarted
    EXPECT_EQ(core.last().axes[k].feedforward_sets, 2U);            // taken, ignored
  }
  // A one-shot table does not ride with a periodic trajectory, nor a second table with one axis.
  Command one_shot = go;
  one_shot.feedforward.one_shot = true;
  core.apply(one_shot);
  Command one_axis{.kind = Command::Kind::kTrajectory,
                   .trajectory = Trajectory::sine(1e-6, ff[0].plan.trajectory.freq_hz())};
  one_axis.feedforward2 = {ff[1].table.data(), n, 5};
  core.apply(one_axis);
  EXPECT_EQ(core.counters().commands_ignored, 3U);
  backend->close();
}

}  // namespace
}  // namespace nanoloop::daemon
