// The piezo stage of paper 002 around its linear model: the amplifier of section 4, the 20 um
// stroke, the DC gain of eq (15), -40 dB coupling, and the optional Bouc-Wen hysteresis and
// creep (off by default).

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "nanoloop/hal/piezo_stage.hpp"
#include "nanoloop/hal/sim_backend.hpp"

namespace nanoloop::hal {
namespace {

constexpr double kT = 1.0 / 30e3;

// DC gain of eq (15), sum sigma_i^2 / w_i^2, from the paper's numbers: 0.5080 V/V.
constexpr double kEq15DcGain =
    1.024e7 / 2.025e7 + 10000.0 / 6.026e7 + 62500.0 / 6.61e7 + 122500.0 / 9.83e7;
constexpr double kMetresPerSensorVolt = 50e-6 / 10.0;

PiezoStageSpec plain() {
  PiezoStageSpec s;
  s.sensor.adc_bits = 0;
  return s;
}

// Holds u on both axes for `seconds`; long enough for the slowest mode (7.76/2 /s) to settle
// to e^-31 after 8 s.
void hold(PiezoStage& p, double ux, double uy, double seconds) {
  const long n = std::lround(seconds / kT);
  for (long k = 0; k < n; ++k) p.step({ux, uy});
}

TEST(PiezoStage, AmplifierMapsDaqVoltsToTwentyTimesPlusHundredVoltsOnTheStack) {
  SimBackend b({1, {{"stage", plain()}}, {}}, kT);
  b.open();
  const std::size_t ux = *find_channel(b.outputs(), "stage.x.u");
  const std::size_t uy = *find_channel(b.outputs(), "stage.y.u");
  const std::size_t vx = *find_channel(b.inputs(), "stage.x.stack_voltage");
  const std::size_t vy = *find_channel(b.inputs(), "stage.y.stack_voltage");
  std::vector<Sample> in(b.inputs().size());
  std::vector<double> out(b.outputs().size(), 0.0);
  ASSERT_TRUE(b.read_inputs(in).ok());
  EXPECT_EQ(in[vx].value, 100.0);  // u = 0: the bias (section 4: "biased to +100 V")
  for (const auto& [u, v] : std::vector<std::pair<double, double>>{
           {2.5, 150.0}, {-5.0, 0.0}, {5.0, 200.0}, {-1.0, 80.0}}) {
    out[ux] = u;
    out[uy] = -u;
    const CycleStatus st = b.write_outputs(out);
    EXPECT_EQ(st.outputs_clamped, 0);
    ASSERT_TRUE(b.read_inputs(in).ok());
    EXPECT_DOUBLE_EQ(in[vx].value, v) << "u = " << u;
    EXPECT_DOUBLE_EQ(in[vy].value, 200.0 - v) << "u = " << -u;
  }
  out[ux] = 7.0;  // beyond the DAQ's +-5 V: clamped and counted
  out[uy] = 0.0;
  const CycleStatus st = b.write_outputs(out);
  EXPECT_EQ(st.outputs_clamped, 1);
  ASSERT_TRUE(b.read_inputs(in).ok());
  EXPECT_DOUBLE_EQ(in[vx].value, 200.0);
}

TEST(PiezoStage, StaticDisplacementIsTheDcGainOfEq15OverTheSensorGain) {
  PiezoStage p(plain(), kT);
  hold(p, 1.0, 0.0, 8.0);
  const double own = kEq15DcGain * 1.0 * kMetresPerSensorVolt;  // 2.54 um per DAQ volt
  EXPECT_NEAR(p.own_position(0), own, 1e-9 * own);
  EXPECT_NEAR(p.own_position(1), 0.0, 1e-20);
  // The y sensor sees -40 dB of the x motion (section 4).
  EXPECT_NEAR(p.position(1), 0.01 * own, 1e-9 * own);
  EXPECT_NEAR(p.position(0), own, 1e-9 * own);
}

TEST(PiezoStage, DisplacementIsClippedToTheTwentyMicrometreStroke) {
  // 5 V asks for 0.508 * 5 V * 5 um/V = 12.7 um: beyond the +-10 um about the bias point.
  PiezoStage p(plain(), kT);
  hold(p, 5.0, -5.0, 8.0);
  EXPECT_EQ(p.own_position(0), 10e-6);
  EXPECT_EQ(p.own_position(1), -10e-6);
  EXPECT_NEAR(p.position(0), 10e-6 - 0.01 * 10e-6, 1e-18);
}

TEST(PiezoStage, BoucWenJumpIsIntegratedExactlyWhateverTheStepSize) {
  // For a monotonic rise from h = 0: dh/dv = alpha - (beta + gamma) h, so
  // h(dv) = alpha / (beta + gamma) (1 - e^{-(beta + gamma) dv}).
  BoucWenSpec s;
  s.enabled = true;
  BoucWen one(s);
  BoucWen many(s);
  one.reset(100.0);
  many.reset(100.0);
  const double k1 = s.beta_per_v + s.gamma_per_v;
  one.update(160.0);
  for (int i = 1; i <= 6000; ++i) many.update(100.0 + 0.01 * i);
  const double expect = s.alpha / k1 * (1.0 - std::exp(-k1 * 60.0));
  EXPECT_NEAR(one.h(), expect, 1e-12);
  EXPECT_NEAR(many.h(), expect, 1e-11);
  // Down through h = 0 and beyond: the path in one jump equals the path in small steps.
  one.update(40.0);
  for (int i = 1; i <= 12000; ++i) many.update(160.0 - 0.01 * i);
  EXPECT_NEAR(one.h(), many.h(), 1e-11);
  EXPECT_LT(one.h(), 0.0);
  EXPECT_GT(one.h(), -s.alpha / k1);  // bounded by the saturation level
}

TEST(PiezoStage, HysteresisWhenEnabledOpensALoopBetweenRisingAndFallingBranches) {
  PiezoStageSpec spec = plain();
  spec.hysteresis.enabled = true;
  PiezoStage p(spec, kT);
  // A 1 Hz triangle of +-3 V (quasi-static: the first mode is at 716 Hz). At u = 0 the rising
  // branch lags (v_eff = v - h, h > 0) and the falling one leads. Ten periods: the start-up
  // transient decays as exp(-beta * 480 V) per period (0.15), gone by the tenth.
  const int period = 30000;
  const int periods = 10;
  double up = 0.0;
  double down = 0.0;
  for (int k = 0; k < periods * period; ++k) {
    const double ph = static_cast<double>(k % period) / period;
    const double u = ph < 0.25 ? 12.0 * ph : (ph < 0.75 ? 6.0 - 12.0 * ph : 12.0 * ph - 12.0);
    p.step({u, 0.0});
    if (k == (periods - 1) * period) up = p.own_position(0);                 // rising through 0
    if (k == (periods - 1) * period + period / 2) down = p.own_position(0);  // falling through 0
  }
  // The periodic loop in closed form (gamma = 0): on a branch dh/dv = alpha - beta h (rising) and
  // its mirror (falling). The stack sweeps P = 20 V/V * 6 V = 120 V per branch; the turning
  // points are +-H with H = (alpha / beta) tanh(beta P / 2), and at the bias point, half way up
  // from -H, h_b = alpha / beta - (H + alpha / beta) exp(-beta P / 2). The branches are 2 h_b
  // apart in stack volts: / 20 V per DAQ volt, * eq 15's DC gain * 5 um per sensor volt.
  ASSERT_EQ(spec.hysteresis.gamma_per_v, 0.0);
  const double a = spec.hysteresis.alpha;
  const double b = spec.hysteresis.beta_per_v;
  const double P = 120.0;
  const double H = a / b * std::tanh(b * P / 2.0);
  const double h_b = a / b - (H + a / b) * std::exp(-b * P / 2.0);
  const double width = 2.0 * h_b / 20.0 * kEq15DcGain * kMetresPerSensorVolt;
  // 2 %: the plant's lag behind the 12 V/s ramp (its modes, ~0.1 ms) shifts both samples.
  EXPECT_NEAR(down - up, width, 0.02 * width) << "closed form " << width;
}

TEST(PiezoStage, CreepWhenEnabledAddsItsGainWithItsTimeConstant) {
  PiezoStageSpec spec = plain();
  spec.creep.enabled = true;
  spec.creep.gain = 0.05;
  spec.creep.time_constant_s = 1.0;
  PiezoStage p(spec, kT);
  // After a 1 V step the control voltage seen by the modes is 1 + 0.05 (1 - e^{-t/1 s}); the
  // modes follow it quasi-statically (lag ~1e-4 s against a 1 s creep: 5e-6 relative; mode 2
  // leaves 3e-4 * e^-3.9 = 6e-6). Tolerance 1e-4 relative.
  hold(p, 1.0, 0.0, 1.0);
  const double base = kEq15DcGain * kMetresPerSensorVolt;
  EXPECT_NEAR(p.own_position(0), base * (1.0 + 0.05 * (1.0 - std::exp(-1.0))), 1e-4 * base);
  hold(p, 1.0, 0.0, 9.0);
  EXPECT_NEAR(p.own_position(0), base * (1.0 + 0.05 * (1.0 - std::exp(-10.0))), 1e-4 * base);
}

TEST(PiezoStage, DefaultsAreThePapersModel) {
  const PiezoStageSpec s;
  EXPECT_FALSE(s.hysteresis.enabled);
  EXPECT_FALSE(s.creep.enabled);
  EXPECT_EQ(s.tau_fix_s, 90e-6);
  ASSERT_EQ(s.modes.size(), 4U);
  EXPECT_EQ(s.modes[0].sigma2, 1.024e7);
  EXPECT_EQ(s.modes[3].w2, 9.83e7);
  EXPECT_EQ(s.amplifier.gain, 20.0);
  EXPECT_EQ(s.amplifier.bias_v, 100.0);
  EXPECT_EQ(s.stroke_m, 20e-6);
  EXPECT_EQ(s.coupling, 0.01);
}

}  // namespace
}  // namespace nanoloop::hal
