// Model-inversion feedforward on the simulated setups (inversion_feedforward.hpp,
// inversion_simulation.hpp), through LoopCore as nanoloopd runs it: on paper 002's piezo stage
// (config/piezo-pi2d.yaml with 1 nm rms of sensor noise) and paper 000's FSM
// (config/fsm-pid-alpha.yaml) a smooth step's following error over the move falls at least
// fivefold; the table ends where the config's plant says (A / P(0), plus the 2DOF controller's
// own c2(0) A for PI2D); a model 20 % off still converges to the reference and still beats
// feedback alone, by the factor |1 - P / P_m| predicts for the one-DOF FSM loop; the config key
// and the moves that cannot be inverted are refused with what is allowed.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/daemon/inversion_simulation.hpp"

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

}  // namespace
}  // namespace nanoloop::daemon
