// Loop analysis checked against closed-form results for loops simple enough to solve by hand.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstdio>
#include <vector>

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/controllers/positive_feedback.hpp"

namespace nanoloop::controllers {
namespace {

TEST(Analysis, IntegratorLoopHasNinetyDegreesAndFirstOrderStep) {
  // L = wc/s: crossover wc, PM 90 deg, no phase crossing; T = wc/(s + wc): -3 dB at wc;
  // 2 % settling at ln(50)/wc, no overshoot.
  const double wc = 2 * M_PI * 100;
  const Loop l(TransferFunction{Polynomial{wc}, Polynomial{0, 1}},
               TwoDof::one_dof(TransferFunction::gain(1.0)));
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
  const double pm =
      std::atan(2 * zeta / std::sqrt(std::sqrt(1 + 4 * std::pow(zeta, 4)) - 2 * zeta * zeta));
  EXPECT_NEAR(a.phase_margin_deg, pm * 180 / M_PI, 1e-6);
  const double wc = wn * std::sqrt(std::sqrt(1 + 4 * std::pow(zeta, 4)) - 2 * zeta * zeta);
  EXPECT_NEAR(a.crossover_hz, wc / (2 * M_PI), 1e-6);
  EXPECT_NEAR(a.step.overshoot_pct, 100 * std::exp(-M_PI * zeta / std::sqrt(1 - zeta * zeta)),
              0.01);
  const double bw =
      wn * std::sqrt(1 - 2 * zeta * zeta + std::sqrt(4 * std::pow(zeta, 4) - 4 * zeta * zeta + 2));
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
  const Loop l(TransferFunction{Polynomial{k}, Polynomial{0, 1}, tau},
               TwoDof::one_dof(TransferFunction::gain(1.0)));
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
  const Loop l(TransferFunction{Polynomial{1e4}, Polynomial{0, 1}, 2e-4},
               TwoDof::one_dof(TransferFunction::gain(1.0)));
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

TEST(Analysis, HeadlineCrossoverOfAResonantLoopIsTheCrossingNearestMinusOne) {
  // The shipped PVPF piezo loop (config/piezo-pvpf.yaml: paper 002's plant g4, eq 15, and PVPF,
  // eq 25, in SI): |L| crosses 1 several times, and the margin that matters is the one of the
  // crossing whose L is nearest -1, the smallest phase rotation either way. Found here without
  // the analysis: L = P (Ct - Cd) (u = Ct (r - y) + Cd y) from the formulas, on a dense grid,
  // each crossing refined by bisection.
  PositiveFeedbackSpec spec;
  spec.kind = PositiveFeedbackKind::kPvpf;
  spec.modes = {
      {51.2, 99, 2.025e7}, {0.05, 7.76, 6.026e7}, {0.3125, 13.01, 6.61e7}, {0.6125, 15.86, 9.83e7}};
  spec.delay_s = 106.667e-6;
  spec.kt = 3.542e8;
  spec.n1 = -1.89e9;
  spec.n0 = 1.4246e13;
  spec.d1 = 1.298e4;
  spec.d0 = 9.687e7;
  const PositiveFeedbackDesign d = design_positive_feedback(spec);
  const LoopAnalysis a = Loop(d.plant, d.two_dof()).analyze();

  using C = std::complex<double>;
  const auto L = [&](double w) {
    const C s{0.0, w};
    C p = 0.0;
    for (const Mode& m : spec.modes) p += m.sigma2 / (s * s + m.a1 * s + m.w2);
    p *= std::exp(-s * spec.delay_s);
    return p * (spec.kt / s - (spec.n1 * s + spec.n0) / (s * s + spec.d1 * s + spec.d0));
  };
  const auto log_mag = [&](double w) { return std::log(std::abs(L(w))); };
  struct Crossing {
    double hz, margin_deg;
  };
  std::vector<Crossing> found;
  const int n = 200000;  // over the range the analysis covers
  const double lw0 = std::log(a.w_min_rad_s), lw1 = std::log(a.w_max_rad_s);
  double prev_w = a.w_min_rad_s, prev = log_mag(prev_w);
  for (int i = 1; i <= n; ++i) {
    const double w = std::exp(lw0 + (lw1 - lw0) * i / n), v = log_mag(w);
    if ((v > 0) != (prev > 0)) {
      double lo = prev_w, hi = w;
      for (int k = 0; k < 100; ++k) {
        const double mid = std::sqrt(lo * hi);
        ((log_mag(mid) > 0) == (prev > 0) ? lo : hi) = mid;
      }
      const double wc = std::sqrt(lo * hi);
      double m = std::arg(L(wc)) * 180.0 / M_PI + 180.0;  // (0, 360]
      if (m > 180.0) m -= 360.0;
      found.push_back({wc / (2 * M_PI), m});
    }
    prev_w = w;
    prev = v;
  }
  ASSERT_GE(found.size(), 2u) << "not a loop with several crossings";
  std::size_t best = 0;
  for (std::size_t i = 1; i < found.size(); ++i)
    if (std::abs(found[i].margin_deg) < std::abs(found[best].margin_deg)) best = i;
  EXPECT_NE(best, 0u)
      << "the first crossing is the nearest here: the test would not tell them apart";
  ASSERT_EQ(a.gain_crossovers_hz.size(), found.size());
  for (std::size_t i = 0; i < found.size(); ++i)
    EXPECT_NEAR(a.gain_crossovers_hz[i], found[i].hz, 1e-6 * found[i].hz) << i;
  EXPECT_NEAR(a.crossover_hz, found[best].hz, 1e-6 * found[best].hz);
  EXPECT_NEAR(a.phase_margin_deg, found[best].margin_deg, 1e-4);
  std::printf("[ measured ] crossings:");
  for (const Crossing& c : found) std::printf(" %.1f Hz (%+.1f deg)", c.hz, c.margin_deg);
  std::printf("; headline %.1f Hz\n", found[best].hz);
}

}  // namespace
}  // namespace nanoloop::controllers
