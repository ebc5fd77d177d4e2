// PID-alpha tuning, paper 000 (Csencsics & Schitter). Inputs are the paper's: the plant of
// eq (1) K = 12.45, w0 = 130.1 rad/s, zeta = 0.06, crossover 400 Hz.
#include <gtest/gtest.h>

#include <cmath>

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/controllers/pid_alpha.hpp"
#include "paper_tolerance.hpp"

namespace nanoloop::controllers {
namespace {

PidAlphaDesign paper_design(double alpha, double delay_s = 0.0, double i_taming_hz = 0.0) {
  PidAlphaSpec s;
  s.plant = {12.45, 130.1, 0.06, delay_s, 1.0};
  s.fc_hz = 400.0;
  s.alpha = alpha;
  s.i_taming_hz = i_taming_hz;
  return design_pid_alpha(s);
}

LoopAnalysis analyse(const PidAlphaDesign& d) { return Loop(d.plant, d.two_dof()).analyze(); }

TEST(PidAlpha, GainsFollowEquationsThreeToSeven) {
  const PidAlphaDesign d = paper_design(3.0);
  const double wc = 2 * M_PI * 400.0;
  const double g = std::abs(d.plant.at(wc));
  EXPECT_DOUBLE_EQ(d.kp, 1.0 / (3.0 * g));  // eq (4)
  EXPECT_DOUBLE_EQ(d.kd, d.kp * 3.0 / wc);  // eq (5)
  EXPECT_DOUBLE_EQ(d.ki, d.kp * wc / 9.0);  // eq (7)
  EXPECT_DOUBLE_EQ(d.wd_rad_s, wc / 3.0);   // eq (3)
  EXPECT_DOUBLE_EQ(d.wi_rad_s, wc / 9.0);   // II-B: w_i = w_c / 9 for alpha = 3
  EXPECT_DOUBLE_EQ(d.wt_rad_s, 3.0 * wc);   // eq (6)
  // The controller is kp + ki/s + kd s/(s/wt + 1) (eqs 2, 6) at any frequency.
  for (double w : {10.0, 1e3, 1e4, 1e5}) {
    const Complex s(0, w);
    const Complex expected = d.kp + d.ki / s + d.kd * s / (s / d.wt_rad_s + 1.0);
    EXPECT_NEAR(std::abs(d.controller(s) - expected) / std::abs(expected), 0.0, 1e-12);
  }
}

// Table I. The paper rounds to 0.1. Our PM agrees to 0.15 deg. Our gain margins are larger than
// the table's by 0.07 dB at alpha = 1.5 growing to 0.48 dB at alpha = 4.5: the phase crossing
// sits where |L| falls at -40 dB/decade (below the D action), so a 1 % error in the paper's
// crossing frequency (a coarse frequency grid) moves the GM by 0.2 dB. 0.5 dB bounds that.
struct TableIRow {
  double alpha, pm_deg, gm_db;
};
class PidAlphaTableI : public ::testing::TestWithParam<TableIRow> {};

TEST_P(PidAlphaTableI, PhaseAndLowerGainMarginMatchTableI) {
  const TableIRow row = GetParam();
  const LoopAnalysis a = analyse(paper_design(row.alpha));
  EXPECT_NEAR(a.phase_margin_deg, row.pm_deg, 0.2);
  ASSERT_TRUE(a.lower_gain_margin.has_value());
  EXPECT_NEAR(a.lower_gain_margin->db, row.gm_db, 0.5);
  // Without dead time the phase never reaches -180 deg above the crossover: no upper margin.
  EXPECT_FALSE(a.upper_gain_margin.has_value());
  EXPECT_TRUE(a.stable);
}

INSTANTIATE_TEST_SUITE_P(Paper000, PidAlphaTableI,
                         ::testing::Values(TableIRow{1.5, 21.0, 8.2}, TableIRow{2.0, 37.4, 13.1},
                                           TableIRow{2.5, 47.2, 17.0}, TableIRow{3.0, 53.9, 20.5},
                                           TableIRow{3.5, 58.8, 23.7}, TableIRow{4.0, 62.6, 27.0},
                                           TableIRow{4.5, 65.5, 30.5}));

TEST(PidAlpha, MinusThreeDbBandwidthsMatchSectionIIC) {
  // "615 Hz for alpha = 4.5, 706 Hz for alpha = 3 and 770 Hz for alpha = 2" (3 digits printed;
  // we allow 2 Hz, a quarter of a percent).
  EXPECT_NEAR(analyse(paper_design(4.5)).bandwidth_hz, 615.0, 2.0);
  EXPECT_NEAR(analyse(paper_design(3.0)).bandwidth_hz, 706.0, 2.0);
  EXPECT_NEAR(analyse(paper_design(2.0)).bandwidth_hz, 770.0, 2.0);
}

TEST(PidAlpha, SensitivityPeakForAlphaTwoMatchesSectionIID) {
  // "maximum disturbance amplification of 4.4 dB at 550 Hz" (alpha = 2).
  const LoopAnalysis a = analyse(paper_design(2.0));
  EXPECT_NEAR(a.peak_S_db, 4.4, 0.05);
  EXPECT_NEAR(a.peak_S_hz, 550.0, 10.0);
  // "the peaking in the complementary sensitivity function ... is 5 dB for alpha = 2".
  EXPECT_NEAR(a.peak_T_db, 5.0, 0.5);
  // "With alpha-values of 3 and 4.5 the peaking can be reduced below 2 dB": true for 4.5 (1.4 dB);
  // for alpha = 3 the model of eq (1) gives 2.3 dB, which the paper's Fig. 3b rounds down.
  EXPECT_LT(analyse(paper_design(4.5)).peak_T_db, 2.0);
}

TEST(PidAlpha, TableIICornerFrequenciesWithITamingAtOneHertz) {
  // Table II lists the implemented controllers of the form of eq (9). Its w_z and zeta are
  // those of the untamed design (eqs 3-7): the 1 Hz taming shifts w_z by 1-2 %, more than the
  // table's three digits allow, so the table was computed before taming; w_p2 = 6.28 rad/s is
  // the taming pole itself.
  struct Row {
    double alpha, wz, zeta, wp1;
  };
  for (const Row r :
       {Row{2.0, 795, 0.71, 5.03e3}, Row{3.0, 459, 0.85, 7.54e3}, Row{4.5, 257, 1.05, 1.13e4}}) {
    const PidAlphaDesign d = paper_design(r.alpha);
    EXPECT_PRINTED(d.wz_rad_s, r.wz, 3) << "alpha " << r.alpha;
    EXPECT_PRINTED(d.zeta_z, r.zeta, 2) << "alpha " << r.alpha;
    EXPECT_PRINTED(d.wp1_rad_s, r.wp1, 3) << "alpha " << r.alpha;
    const PidAlphaDesign tamed = paper_design(r.alpha, 0.0, 1.0);
    EXPECT_PRINTED(tamed.wp2_rad_s, 6.28, 3);
  }
}

TEST(PidAlpha, TableIIGainRatioHoldsExceptTheInconsistentAlphaThreeEntry) {
  // Table II's K is in other units, but ratios are unit-free. The eq (9) gain is
  // kp + kd wt = kp (1 + alpha^2) with kp proportional to 1/alpha, so K(alpha) ~ (1 +
  // alpha^2)/alpha.
  const double k2 = paper_design(2.0).eq9_gain;
  const double k3 = paper_design(3.0).eq9_gain;
  const double k45 = paper_design(4.5).eq9_gain;
  EXPECT_NEAR(k45 / k2, 75.9 / 40.2, 0.005 * 75.9 / 40.2);  // table: 1.888
  // The table prints 40.2 for both alpha = 2 and alpha = 3, but the rule gives a ratio of 4/3:
  // the alpha = 3 entry of Table II is inconsistent with eqs (4)-(6) (it should read 53.6).
  EXPECT_NEAR(k3 / k2, (10.0 / 3.0) / (5.0 / 2.0), 1e-12);
  EXPECT_GT(std::abs(k3 / k2 - 40.2 / 40.2), 0.3);
}

TEST(PidAlpha, StepOvershootMatchesSectionIID) {
  // "moderate overshoot of 25 % and 15 % (alpha 3, 4.5) ... large overshoot of 50 % (alpha 2)",
  // read off Fig. 4a and rounded to 5 %: +-3 % points.
  const LoopAnalysis a2 = analyse(paper_design(2.0));
  const LoopAnalysis a3 = analyse(paper_design(3.0));
  const LoopAnalysis a45 = analyse(paper_design(4.5));
  EXPECT_NEAR(a2.step.overshoot_pct, 50.0, 3.0);
  EXPECT_NEAR(a3.step.overshoot_pct, 25.0, 3.0);
  EXPECT_NEAR(a45.step.overshoot_pct, 15.0, 3.0);
  // "The shortest settling time was achieved with alpha = 3."
  ASSERT_TRUE(a2.step.settled && a3.step.settled && a45.step.settled);
  EXPECT_LT(a3.step.settling_time_s, a2.step.settling_time_s);
  EXPECT_LT(a3.step.settling_time_s, a45.step.settling_time_s);
  EXPECT_NEAR(a3.step.final_value, 1.0, 1e-9);  // integral action
}

TEST(PidAlpha, DeadTimeOfEquationEightCostsPhaseAsSectionIIIStates) {
  // III-B: "alpha = 1.5 would already result in a PM of less than 5 deg"; III-C: alpha = 3 gives
  // "PM = 40 deg" (Fig. 5, read off a plot: +-1.5 deg). The dead time removes wc T = 15.3 deg at
  // 424 Hz from the delay-free 54 deg.
  const LoopAnalysis a15 = analyse(paper_design(1.5, 1e-4, 1.0));
  const LoopAnalysis a3 = analyse(paper_design(3.0, 1e-4, 1.0));
  EXPECT_LT(a15.phase_margin_deg, 5.0);
  EXPECT_GT(a15.phase_margin_deg, 0.0);
  EXPECT_NEAR(a3.phase_margin_deg, 40.0, 1.5);
  const LoopAnalysis a3_free = analyse(paper_design(3.0));
  EXPECT_NEAR(a3_free.phase_margin_deg - a3.phase_margin_deg,
              a3.crossover_hz * 2 * M_PI * 1e-4 * 180 / M_PI, 0.2);
  // The dead time adds a phase crossing above the crossover: an upper gain margin appears.
  ASSERT_TRUE(a3.upper_gain_margin.has_value());
  EXPECT_GT(a3.upper_gain_margin->frequency_hz, a3.crossover_hz);
}

TEST(PidAlpha, FiftyPercentMoreMassLowersCrossoverAndRaisesOvershoot) {
  // Section II-D: a 50 % larger mass lowers the mass line, so the crossover drops and the PM
  // shrinks; the least robust controller (alpha = 2) suffers most.
  for (double alpha : {2.0, 3.0, 4.5}) {
    PidAlphaSpec s;
    s.alpha = alpha;
    s.plant.mass_factor = 1.5;
    const PidAlphaDesign heavy = design_pid_alpha(s);
    const LoopAnalysis nominal = analyse(paper_design(alpha));
    const LoopAnalysis a = analyse(heavy);
    EXPECT_LT(a.crossover_hz, nominal.crossover_hz);
    EXPECT_GE(a.step.overshoot_pct, nominal.step.overshoot_pct - 0.5);
    if (alpha == 2.0) {
      EXPECT_LT(a.phase_margin_deg, nominal.phase_margin_deg);
      EXPECT_GT(a.step.overshoot_pct, nominal.step.overshoot_pct + 5.0);
    }
  }
}

TEST(PidAlpha, RejectsAlphaNotAboveOneWithAMessage) {
  PidAlphaSpec s;
  s.alpha = 1.0;
  try {
    (void)design_pid_alpha(s);
    FAIL() << "alpha = 1 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("alpha must be > 1"), std::string::npos) << e.what();
  }
  s.alpha = 3.0;
  s.fc_hz = -1.0;
  EXPECT_THROW((void)design_pid_alpha(s), std::invalid_argument);
  s.fc_hz = 400.0;
  s.i_taming_hz = 100.0;  // above w_i = 44 Hz
  try {
    (void)design_pid_alpha(s);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("I taming"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace nanoloop::controllers
