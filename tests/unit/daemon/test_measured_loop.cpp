// Margins on a measured loop response (what autotune checks before it prints or applies a
// design), against loops whose margins follow in closed form.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <vector>

#include "nanoloop/daemon/measured_loop.hpp"

namespace {

using Complex = std::complex<double>;
namespace d = nanoloop::daemon;

std::vector<double> log_lines(double f0, double f1, int n) {
  std::vector<double> f;
  for (int i = 0; i < n; ++i) f.push_back(f0 * std::pow(f1 / f0, static_cast<double>(i) / (n - 1)));
  return f;
}

// L(s) = wc/s e^{-sT}: |L| = 1 at w = wc exactly, PM = 90 deg - wc T; arg L = -180 deg at
// w T = pi/2, where |L| = wc / w: the gain may rise by 20 log10(pi / (2 wc T)).
TEST(MeasuredLoop, IntegratorWithDelayHasItsClosedFormMargins) {
  const double wc = 2 * M_PI * 100, T = 1e-3;
  const std::vector<double> f = log_lines(1, 2000, 600);
  std::vector<Complex> L;
  for (double x : f) {
    const Complex s(0, 2 * M_PI * x);
    L.push_back(wc / s * std::exp(-s * T));
  }
  const d::MeasuredMargins m = d::measured_margins(f, L);
  EXPECT_NEAR(m.crossover_hz, 100.0, 0.05);
  EXPECT_NEAR(m.phase_margin_deg, 90.0 - wc * T * 180 / M_PI, 0.05);
  ASSERT_TRUE(m.upper_gain_margin);
  EXPECT_NEAR(m.upper_gain_margin->frequency_hz, 1 / (4 * T), 0.2);
  EXPECT_NEAR(m.upper_gain_margin->db, 20 * std::log10(M_PI / (2 * wc * T)), 0.02);
  EXPECT_FALSE(m.lower_gain_margin);
  // |S| = 1/|1 + L|: its peak is where L comes nearest -1, checked on the same lines directly.
  double peak = 0;
  for (const Complex& l : L) peak = std::max(peak, 1 / std::abs(1.0 + l));
  EXPECT_NEAR(m.peak_S_db, 20 * std::log10(peak), 1e-9);
  EXPECT_EQ(m.lines, 600);
}

// L(s) = k (s + 1)^2 / s^3: arg L = -270 + 2 atan(w) deg crosses -180 at w = 1, where
// |L| = 2k: the gain may *drop* by 20 log10(2k). With k = 5 the crossover solves
// w^3 = 5 (1 + w^2); the phase margin is 2 atan(w) - 90 deg there.
TEST(MeasuredLoop, ConditionallyStableLoopHasALowerGainMargin) {
  const double k = 5;
  const std::vector<double> f = log_lines(0.01, 100, 800);
  std::vector<Complex> L;
  for (double x : f) {
    const Complex s(0, 2 * M_PI * x);
    L.push_back(k * (s + 1.0) * (s + 1.0) / (s * s * s));
  }
  double w = 5;
  for (int i = 0; i < 50; ++i) w -= (w * w * w - 5 * (1 + w * w)) / (3 * w * w - 10 * w);  // Newton
  const d::MeasuredMargins m = d::measured_margins(f, L);
  ASSERT_TRUE(m.lower_gain_margin);
  EXPECT_NEAR(m.lower_gain_margin->frequency_hz, 1 / (2 * M_PI), 1e-3);
  EXPECT_NEAR(m.lower_gain_margin->db, 20 * std::log10(2 * k), 0.01);
  EXPECT_FALSE(m.upper_gain_margin);
  EXPECT_NEAR(m.crossover_hz, w / (2 * M_PI), 2e-3);
  EXPECT_NEAR(m.phase_margin_deg, 2 * std::atan(w) * 180 / M_PI - 90, 0.05);
}

TEST(MeasuredLoop, LoopGainIsPlantTimesTheRuntimeFeedbackBlock) {
  // A static block u = 2 r - 2 y: Cy = 2.
  nanoloop::controllers::RuntimeCoefficients c;
  c.n = 0;
  c.D = {2.0, -2.0};
  c.dt_s = 1e-4;
  const std::vector<double> f = {10, 20};
  const std::vector<Complex> P = {{1, 1}, {0.5, -2}};
  const std::vector<Complex> L = d::measured_loop_gain(f, P, c);
  EXPECT_NEAR(std::abs(L[0] - 2.0 * P[0]), 0, 1e-12);
  EXPECT_NEAR(std::abs(L[1] - 2.0 * P[1]), 0, 1e-12);
}

TEST(MeasuredLoop, JudgedAgainstTheGateFloorsInItsStyle) {
  const double wc = 2 * M_PI * 100;
  const std::vector<double> f = log_lines(1, 2000, 400);
  std::vector<Complex> L;
  for (double x : f) {
    const Complex s(0, 2 * M_PI * x);
    L.push_back(wc / s * std::exp(-s * 2.2e-3));  // PM = 90 - 79.2 = 10.8 deg
  }
  const d::MeasuredVerdict bad = d::judge_measured(d::measured_margins(f, L), d::GateFloors{});
  EXPECT_FALSE(bad.accepted);
  EXPECT_NE(bad.text.find("measured margins below the floors: phase margin 10.8 deg < 20.0"),
            std::string::npos)
      << bad.text;
  EXPECT_NE(bad.text.find("measured loop on 400 lines 1 .. 2000 Hz"), std::string::npos)
      << bad.text;
  const d::MeasuredVerdict good =
      d::judge_measured(d::measured_margins(f, L), d::GateFloors{5.0, 3.0, 0.5});
  EXPECT_TRUE(good.accepted) << good.text;
  // Past -180 at the crossover (PM = 90 - 180 * 100 Hz * 5 ms * 2 = -90 deg): unstable, refused
  // even though |PM| is large.
  std::vector<Complex> late;
  for (double x : f) {
    const Complex s(0, 2 * M_PI * x);
    late.push_back(wc / s * std::exp(-s * 5e-3));
  }
  const d::MeasuredMargins lm = d::measured_margins(f, late);
  EXPECT_NEAR(lm.phase_margin_deg, -90.0, 0.1);
  const d::MeasuredVerdict unstable = d::judge_measured(lm, d::GateFloors{});
  EXPECT_FALSE(unstable.accepted);
  EXPECT_NE(unstable.text.find("phase margin -90.0 deg < 20.0"), std::string::npos)
      << unstable.text;
  EXPECT_THROW((void)d::measured_margins(std::vector<double>{1.0}, std::vector<Complex>{1.0}),
               std::invalid_argument);
  EXPECT_THROW(
      (void)d::measured_margins(std::vector<double>{2.0, 1.0}, std::vector<Complex>{1.0, 1.0}),
      std::invalid_argument);
}

}  // namespace
