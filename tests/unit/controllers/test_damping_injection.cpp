// Damping injection, paper 001 (Tadele, de Vries & Stramigioli), section V example:
// m = 1.5 kg, zeta = 1, A = 15, vmax = 2 m/s, emax = 0.1 m.
#include <gtest/gtest.h>

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/controllers/damping_injection.hpp"
#include "paper_tolerance.hpp"

namespace nanoloop::controllers {
namespace {

DampingInjectionDesign paper() { return design_damping_injection({1.5, 1.0, 15.0, 2.0, 0.1}); }

TEST(DampingInjection, SectionVExampleMatchesPaper) {
  const DampingInjectionDesign d = paper();
  EXPECT_PRINTED(d.wm_rad_s, 93.3, 3);
  EXPECT_PRINTED(d.kc, 2400, 4);
  EXPECT_PRINTED(d.b, 120, 3);
  EXPECT_PRINTED(d.mc, 0.1, 1);
  EXPECT_PRINTED(d.k, 36000, 5);
}

TEST(DampingInjection, Eq19ErratumSignOfTwoBOverA) {
  // The maximum phase lead of C(jw), found numerically, and where it occurs.
  const DampingInjectionDesign d = paper();
  double best = -1, w_best = 0;
  for (double w = 1; w < 1e4; w *= 1.0001) {
    const double ph = std::arg(d.C.at(w)) * 180 / M_PI;
    if (ph > best) {
      best = ph;
      w_best = w;
    }
  }
  EXPECT_NEAR(d.phi_max_deg, best, 1e-3);
  EXPECT_NEAR(w_best, d.wm_rad_s, 0.01 * d.wm_rad_s);  // eq (15)/(17): the lead peaks at w_m
  // Eq (19) as printed (+2B/A in the denominator) gives 64.6 deg: not the controller's phase.
  const double A = 15, z = 1, B = d.B;
  const double printed = std::atan(2 * z * A * std::sqrt(B) /
                                   (B * B / (A * A) + 2 * B / A + 4 * B * z * z - B + A + 1)) *
                         180 / M_PI;
  EXPECT_NEAR(printed, 64.6, 0.05);
  EXPECT_GT(best - printed, 0.9);
  EXPECT_NEAR(best, 65.6, 0.05);  // "choosing a phase lead of 65 deg, A = 15" (Fig. 8)
}

TEST(DampingInjection, Eq15AndEq17AgreeOnTheLeadFrequency) {
  const DampingInjectionDesign d = paper();
  const DampingInjectionDesign n = damping_injection_network(1.5, d.kc, d.k, d.b, d.mc);
  EXPECT_NEAR(n.wm_rad_s, d.wm_rad_s, 1e-9 * d.wm_rad_s);
  EXPECT_NEAR(n.phi_max_deg, d.phi_max_deg, 1e-9);
}

TEST(DampingInjection, MaxErrorRuleOfEq21GivesEmax) {
  const DampingInjectionDesign d = paper();
  EXPECT_NEAR(2 * 1.0 * std::sqrt(1.5 / d.kc) * 2.0, 0.1, 1e-12);  // eq (21)
}

TEST(DampingInjection, ControllerIsPassive) {
  // An interconnection of masses, springs and dampers is positive real: Re C(jw) >= 0.
  const DampingInjectionDesign d = paper();
  for (double w = 0.01; w < 1e6; w *= 1.01) EXPECT_GE(d.C.at(w).real(), 0.0) << w;
}

TEST(DampingInjection, ClosedLoopIsTheMassSpringDamperOfEquationOne) {
  // The closed-loop poles are those of the mechanical network of eq (1): with Laplace
  // variables, det [[m s^2 + k, -k], [-k, mc s^2 + b s + k + kc]]:
  //   (m s^2 + k)(mc s^2 + b s + k + kc) - k^2.
  const DampingInjectionDesign d = paper();
  const Polynomial ms2k{d.k, 0, 1.5};
  const Polynomial det = ms2k * Polynomial{d.k + d.kc, d.b, d.mc} - Polynomial{d.k * d.k};
  // zeta = 1 makes a near-double root, which rounding may split either way: compare the
  // polynomials, not the roots.
  const Polynomial got = Polynomial::from_roots(Loop(d.plant, d.two_dof()).closed_loop_poles(0));
  ASSERT_EQ(got.degree(), 4);
  for (int k = 0; k <= 4; ++k)
    EXPECT_NEAR(got[k] / (det[k] / det.leading()), 1.0, 1e-8) << "s^" << k;
  // Unit DC gain (the spring kc pulls to the set-point) and no overshoot for zeta = 1.
  const LoopAnalysis a = Loop(d.plant, d.two_dof()).analyze();
  EXPECT_NEAR(a.step.final_value, 1.0, 1e-9);
  EXPECT_LT(a.step.overshoot_pct, 1.0);
}

TEST(DampingInjection, RejectsBadSpecNamingTheField) {
  try {
    (void)design_damping_injection({1.5, 1.0, 0.5, 2.0, 0.1});
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("A = 0.5"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)design_damping_injection({-1, 1, 15, 2, 0.1}), std::invalid_argument);
  EXPECT_THROW((void)design_damping_injection({1.5, 1, 15, 2, 0}), std::invalid_argument);
}

}  // namespace
}  // namespace nanoloop::controllers
