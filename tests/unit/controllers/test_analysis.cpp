// Loop analysis checked against closed-form results for loops simple enough to solve by hand.
#include "nanoloop/controllers/analysis.hpp"

#include <gtest/gtest.h>

namespace nanoloop::controllers {
namespace {

TEST(Analysis, IntegratorLoopHasNinetyDegreesAndFirstOrderStep) {
  // L = wc/s: crossover wc, PM 90 deg, no phase crossing; T = wc/(s + wc): -3 dB at wc;
  // 2 % settling at ln(50)/wc, no overshoot.
  const double wc = 2 * M_PI * 100;
  const Loop l(TransferFunction{Polynomial{wc}, Polynomial{0, 1}}, TwoDof::one_dof(TransferFunction::gain(1.0)));
  const LoopAnalysis a = l.analyze();
  EXPECT_NEAR(a.crossover_hz, 100.0, 1e-6);
  EXPECT_NEAR(a.phase_margin_deg, 90.0, 1e-6);
  EXPECT_FALSE(a.lower_gain_margin.has_value());
  EXPECT_FALSE(a.upper_gain_margin.has_value());
  EXPECT_NEAR(a.bandwidth_hz, 100.0, 1e-6);
  EXPECT_NEAR(a.step.overshoot_pct, 0.0, 1e-9);
  EXPECT_NEAR(a.step.settling_time_s, std::log(50.0) / wc, a.step.dt_s);
  EXPECT_LT(a.peak_S_db, 1e-3);
}

TEST(Analysis, SecondOrderLoopMatchesClassicalFormulas) {
  // L = wn^2 / (s (s + 2 zeta wn)); T is the standard second-order system.
  const double wn = 1000, zeta = 0.4;
  const Loop l(TransferFunction{Polynomial{wn * wn}, Polynomial{0, 2 * zeta * wn, 1}},
               TwoDof::one_dof(TransferFunction::gain(1.0)));
  const LoopAnalysis a = l.analyze();
  const double pm = std::atan(2 * zeta / std::sqrt(std::sqrt(1 + 4 * std::pow(zeta, 4)) - 2 * zeta * zeta));
  EXPECT_NEAR(a.phase_margin_deg, pm * 180 / M_PI, 1e-6);
  const double wc = wn * std::sqrt(std::sqrt(1 + 4 * std::pow(zeta, 4)) - 2 * zeta * zeta);
  EXPECT_NEAR(a.crossover_hz, wc / (2 * M_PI), 1e-6);
  EXPECT_NEAR(a.step.overshoot_pct, 100 * std::exp(-M_PI * zeta / std::sqrt(1 - zeta * zeta)), 0.01);
  const double bw = wn * std::sqrt(1 - 2 * zeta * zeta + std::sqrt(4 * std::pow(zeta, 4) - 4 * zeta * zeta + 2));
  EXPECT_NEAR(a.bandwidth_hz, bw / (2 * M_PI), 1e-6);
  const double mr = 1 / (2 * zeta * std::sqrt(1 - zeta * zeta));
  EXPECT_NEAR(a.peak_T_db, 20 * std::log10(mr), 1e-6);
  ASSERT_EQ(a.closed_loop_poles.size(), 2u);
  EXPECT_NEAR(a.closed_loop_poles[0].real(), -zeta * wn, 1e-6);
}

TEST(Analysis, DeadTimeGivesUpperGainMarginAtPhaseCrossing) {
  // L = k e^{-tau s}/s: crossover at k, PM = 90 - k tau (deg), phase -180 at w = pi/(2 tau)
  // where |L| = 2 k tau / pi.
  const double k = 1000, tau = 2e-4;
  const Loop l(TransferFunction{Polynomial{k}, Polynomial{0, 1}, tau}, TwoDof::one_dof(TransferFunction::gain(1.0)));
  const LoopAnalysis a = l.analyze();
  EXPECT_NEAR(a.phase_margin_deg, 90 - k * tau * 180 / M_PI, 1e-6);
  ASSERT_TRUE(a.upper_gain_margin.has_value());
  EXPECT_NEAR(a.upper_gain_margin->frequency_hz, M_PI / (2 * tau) / (2 * M_PI), 1e-6);
  EXPECT_NEAR(a.upper_gain_margin->db, -20 * std::log10(2 * k * tau / M_PI), 1e-6);
  EXPECT_EQ(a.pade_order, 6);
  EXPECT_TRUE(a.stable);
}

TEST(Analysis, UnstableLoopIsReportedUnstable) {
  // k e^{-tau s}/s is unstable once k tau > pi/2.
  const Loop l(TransferFunction{Polynomial{1e4}, Polynomial{0, 1}, 2e-4}, TwoDof::one_dof(TransferFunction::gain(1.0)));
  EXPECT_FALSE(l.analyze().stable);
}

TEST(Analysis, TwoDofReferenceAndLoopTransfersAreDistinct) {
  // Prefilter-only change: Cr = 0.5 Cy halves T but leaves L and S alone.
  const TransferFunction p{Polynomial{1e6}, Polynomial{0, 0, 1}};
  const TransferFunction c{Polynomial{1e3, 1.0}, Polynomial{1e4, 1}};
  const Loop one(p, TwoDof::one_dof(c));
  const Loop two(p, TwoDof{0.5 * c, c});
  for (double w : {10.0, 1e3, 1e4}) {
    EXPECT_LT(std::abs(two.T(w) - 0.5 * one.T(w)), 1e-12 * std::abs(one.T(w)));
    EXPECT_LT(std::abs(two.S(w) - one.S(w)), 1e-12 * std::abs(one.S(w)));
    EXPECT_LT(std::abs(two.E(w) - (1.0 - two.T(w))), 1e-12);
  }
}

}  // namespace
}  // namespace nanoloop::controllers
