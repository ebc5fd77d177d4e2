// The sampled loop (sampled_loop.hpp): the discrete controller around the held and sampled
// plant, as the RT thread runs it. Every expected value is derived by hand from the discrete
// characteristic polynomial (Jury's conditions for second order) or from the closed form of L on
// the unit circle; the last tests check the analysis against a cycle-by-cycle simulation of the
// same loop (hal's exact plant model is the same modified z-transform; here it is re-run as a
// plain difference equation).

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/pid_alpha.hpp"
#include "nanoloop/controllers/sampled_loop.hpp"
#include "nanoloop/controllers/state_space.hpp"

namespace nanoloop::controllers {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kT = 1e-4;  // 10 kHz: round numbers for the hand derivations

// u = K (r - y): no state.
RuntimeCoefficients gain(double k, double dt = kT) {
  RuntimeCoefficients c;
  c.n = 0;
  c.D = {k, -k};
  c.dt_s = dt;
  return c;
}

const TransferFunction kIntegrator{Polynomial{1.0}, Polynomial{0.0, 1.0}};  // 1/s

// P(s) = 1/s under a ZOH: x[k+1] = x[k] + T u[k], P(z) = T / (z - 1). With u = K (r - y) the
// closed loop's pole is z = 1 - K T: stable for 0 < K T < 2.
TEST(SampledLoop, IntegratorUnderGainHasItsPoleAtOneMinusKT) {
  for (double kt : {0.5, 1.0, 1.9}) {
    const SampledLoop loop(kIntegrator, gain(kt / kT));
    const SampledLoopAnalysis a = loop.analyze();
    ASSERT_GE(a.poles.size(), 1U);
    EXPECT_NEAR(a.poles.front().magnitude, std::abs(1.0 - kt), 1e-9) << "KT = " << kt;
    EXPECT_TRUE(a.stable) << "KT = " << kt;
  }
  EXPECT_FALSE(SampledLoop(kIntegrator, gain(2.1 / kT)).analyze().stable);
}

// L(z) = KT/(z - 1). At z = -1 (Nyquist) L = -KT/2: the gain may rise by 2/(KT). The gain
// crossover is where |e^{jt} - 1| = 2 sin(t/2) = KT, and arg L = -(90 deg + t/2), so the phase
// margin is 90 deg - t/2.
TEST(SampledLoop, IntegratorMarginsMatchTheClosedForm) {
  const double kt = 0.5;
  const SampledLoopAnalysis a = SampledLoop(kIntegrator, gain(kt / kT)).analyze();
  ASSERT_TRUE(a.upper_gain_margin.has_value());
  EXPECT_NEAR(a.upper_gain_margin->db, 20.0 * std::log10(2.0 / kt), 1e-6);
  EXPECT_NEAR(a.upper_gain_margin->frequency_hz, 0.5 / kT, 1e-6);
  EXPECT_FALSE(a.lower_gain_margin.has_value());
  const double theta = 2.0 * std::asin(kt / 2.0);
  EXPECT_NEAR(a.crossover_hz, theta / (2.0 * kPi * kT), 1e-6);
  EXPECT_NEAR(a.phase_margin_deg, 90.0 - theta / 2.0 * 180.0 / kPi, 1e-6);
}

// One whole sample of dead time: P(z) = T / (z (z - 1)); the closed loop's characteristic
// polynomial z^2 - z + KT is stable iff KT < 1 (Jury), with the poles on the unit circle at
// z = (1 +- j sqrt 3)/2 when KT = 1: the phase crossover is at 1/6 of the sample rate and the
// gain margin is 1/(KT).
TEST(SampledLoop, OneSampleDelayHalvesTheStableGainAndMovesTheCrossingToASixthOfTheRate) {
  const TransferFunction p = kIntegrator.with_delay(kT);
  const double kt = 0.5;
  const SampledLoopAnalysis a = SampledLoop(p, gain(kt / kT)).analyze();
  EXPECT_TRUE(a.stable);
  ASSERT_TRUE(a.upper_gain_margin.has_value());
  EXPECT_NEAR(a.upper_gain_margin->db, 20.0 * std::log10(1.0 / kt), 1e-6);
  EXPECT_NEAR(a.upper_gain_margin->frequency_hz, 1.0 / (6.0 * kT), 1e-6);
  // Poles of z^2 - z + 0.5: |z|^2 = 0.5.
  EXPECT_NEAR(a.spectral_radius, std::sqrt(0.5), 1e-9);
  EXPECT_FALSE(SampledLoop(p, gain(1.05 / kT)).analyze().stable);
  EXPECT_TRUE(SampledLoop(p, gain(0.95 / kT)).analyze().stable);
}

// Half a sample of dead time (the modified z-transform, f = 1/2): x[k+1] = x[k] + T/2 u[k] +
// T/2 u[k-1], so the characteristic polynomial is z^2 + (KT/2 - 1) z + KT/2; Jury: stable iff
// KT < 2 (|a0| < 1 binds). Same limit as without delay, but now through a complex pair.
TEST(SampledLoop, HalfSampleDelayIsTheModifiedZTransform) {
  const TransferFunction p = kIntegrator.with_delay(0.5 * kT);
  EXPECT_TRUE(SampledLoop(p, gain(1.9 / kT)).analyze().stable);
  EXPECT_FALSE(SampledLoop(p, gain(2.1 / kT)).analyze().stable);
  // KT = 1: z^2 - z/2 + 1/2, |z|^2 = 1/2.
  EXPECT_NEAR(SampledLoop(p, gain(1.0 / kT)).analyze().spectral_radius, std::sqrt(0.5), 1e-9);
}

// A computation delay is an input dead time: the same loop as a plant with that delay.
TEST(SampledLoop, ComputationDelayAddsToThePlantDeadTime) {
  const SampledLoop a(kIntegrator, gain(0.5 / kT), kT);
  const SampledLoop b(kIntegrator.with_delay(kT), gain(0.5 / kT));
  EXPECT_NEAR(a.analyze().spectral_radius, b.analyze().spectral_radius, 1e-12);
  EXPECT_DOUBLE_EQ(a.delay_s(), kT);
}

// The modified z-transform of a first-order lag a/(s + a) behind (d + f) T, in closed form:
// x[k+1] = e^{-aT} x[k] + (1 - e^{-a(1-f)T}) u[k-d] + e^{-a(1-f)T} (1 - e^{-afT}) u[k-d-1], so
// P(z) = z^{-d} [(1 - e^{-a(1-f)T}) + e^{-a(1-f)T} (1 - e^{-afT}) z^{-1}] / (z - e^{-aT}).
TEST(SampledLoop, DiscretePlantIsTheModifiedZTransformOfAFirstOrderLag) {
  const double a = 1000.0;
  for (double f : {0.0, 0.5, 0.3}) {
    const int d = 2;
    const TransferFunction p({a}, {a, 1.0}, (d + f) * kT);
    const SampledLoop loop(p, gain(1.0));
    for (double hz : {10.0, 300.0, 2000.0, 4900.0}) {
      const double w = 2.0 * kPi * hz;
      const Complex z = std::exp(Complex(0.0, w * kT));
      const double e1 = std::exp(-a * (1.0 - f) * kT);
      const Complex want = std::pow(z, -d) * ((1.0 - e1) + e1 * (1.0 - std::exp(-a * f * kT)) / z) /
                           (z - std::exp(-a * kT));
      EXPECT_NEAR(std::abs(loop.P(w) - want), 0.0, 1e-12 * std::abs(want))
          << "f " << f << " at " << hz << " Hz";
    }
  }
}

// A cycle-by-cycle simulation of the same sampled loop (plant as its difference equation, the
// runtime controller as the RT thread steps it) decays or grows at the spectral radius the
// analysis predicts. The loop is paper 000's FSM under PID-alpha at 20 kHz: fc = 400 Hz is
// stable, fc = 3 kHz (the crossover past what the dead time allows) is not.
double simulated_growth_per_sample(const TransferFunction& plant, const RuntimeCoefficients& c,
                                   int cycles) {
  const DelayedZoh z = zoh_with_delay(realize(plant.without_delay()), plant.delay_s(), c.dt_s);
  const int d = z.delay.whole_samples;
  std::vector<double> u_hist(static_cast<std::size_t>(d + 2), 0.0);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(z.phi.rows());
  x(0) = 1e-6;  // a small initial condition excites every mode
  RuntimeController ctl(c);
  std::vector<double> norm;
  for (int k = 0; k < cycles; ++k) {
    const double y = z.c.dot(x);
    const double u = ctl.step(0.0, y);
    for (std::size_t j = u_hist.size() - 1; j > 0; --j) u_hist[j] = u_hist[j - 1];
    u_hist[0] = u;  // u_hist[j] = u[k - j]
    x = z.phi * x + z.gamma0 * u_hist[static_cast<std::size_t>(d)] +
        z.gamma1 * u_hist[static_cast<std::size_t>(d + 1)];
    norm.push_back(x.norm());
  }
  // Growth per sample between the envelopes (maxima over 50 samples, several periods of the
  // dominant oscillation) in the middle and at the end of the run.
  const auto n = norm.size();
  const auto envelope = [&](std::size_t end) {
    double m = 0.0;
    for (std::size_t i = end - 50; i < end; ++i) m = std::max(m, norm[i]);
    return m;
  };
  return std::pow(envelope(n) / envelope(n / 2), 1.0 / static_cast<double>(n - n / 2));
}

TEST(SampledLoop, SpectralRadiusIsTheGrowthOfASimulatedFsmLoop) {
  for (double fc : {400.0, 3000.0}) {
    PidAlphaSpec s;
    s.plant = {12.45, 130.1, 0.06, 1e-4, 1.0};
    s.fc_hz = fc;
    s.alpha = 3.0;
    s.i_taming_hz = 1.0;
    const PidAlphaDesign d = design_pid_alpha(s);
    // No output limit: the linear loop is what the poles describe.
    const RuntimeCoefficients c = discretize(d.two_dof(), 1.0 / 20e3);
    const SampledLoopAnalysis a = SampledLoop(d.plant, c).analyze();
    // Unstable: few enough cycles not to overflow; stable: long enough for the slow I pole.
    const double growth = simulated_growth_per_sample(d.plant, c, fc < 1000.0 ? 20000 : 400);
    EXPECT_EQ(a.stable, fc < 1000.0) << "fc " << fc;
    if (!a.stable)
      EXPECT_NEAR(growth, a.spectral_radius, 1e-3) << "fc " << fc;
    else
      EXPECT_LT(growth, 1.0) << "fc " << fc;
  }
}

// The margins (from L on the unit circle) and the poles (eigenvalues of the closed loop's state
// matrix) are two independent computations of one fact: scaled by its upper gain margin, the loop
// has a pole on the unit circle; a little less is stable, a little more is not. The loop is paper
// 002's piezo stage (the four modes of eq 15 in m/V, 90 us of dead time) under its 2DOF-PI2D
// experiment design at 30 kHz, whose margin sits at the fourth mode.
RuntimeCoefficients scaled(RuntimeCoefficients c, double k) {
  for (int i = 0; i < c.n; ++i) c.C[static_cast<std::size_t>(i)] *= k;
  c.D[0] *= k;
  c.D[1] *= k;
  return c;
}

TEST(SampledLoop, AtItsGainMarginThePiezoLoopHasAPoleOnTheUnitCircle) {
  Pi2dSpec s;
  s.modes = {
      {51.2, 99, 2.025e7}, {0.05, 7.76, 6.026e7}, {0.3125, 13.01, 6.61e7}, {0.6125, 15.86, 9.83e7}};
  s.delay_s = 106.667e-6;
  s.radius_ratio = 0.85;
  const Pi2dDesign d = design_pi2d(s);
  const RuntimeCoefficients c = discretize(d.two_dof(), 1.0 / 30e3);
  const TransferFunction plant = modal_plant(s.modes, 90e-6);
  const SampledLoopAnalysis a = SampledLoop(plant, c).analyze();
  ASSERT_TRUE(a.stable);
  ASSERT_TRUE(a.upper_gain_margin.has_value());
  EXPECT_NEAR(a.upper_gain_margin->frequency_hz, std::sqrt(9.83e7) / (2.0 * kPi), 5.0);  // mode 4
  const double k = std::pow(10.0, a.upper_gain_margin->db / 20.0);
  EXPECT_NEAR(SampledLoop(plant, scaled(c, k)).analyze().spectral_radius, 1.0, 1e-5);
  EXPECT_TRUE(SampledLoop(plant, scaled(c, 0.99 * k)).analyze().stable);
  EXPECT_FALSE(SampledLoop(plant, scaled(c, 1.01 * k)).analyze().stable);
}

}  // namespace
}  // namespace nanoloop::controllers
