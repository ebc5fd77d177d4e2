// 2DOF-PI2D pole placement, paper 002 (San-Millan, Feliu & Aphale), on the identified stage of
// eq (15). The design mode is its first mode; tau = Ts/2 + tau_fix = 105 us (eq 3).
#include <gtest/gtest.h>

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/positive_feedback.hpp"
#include "paper_tolerance.hpp"

namespace nanoloop::controllers {
namespace {

const Mode kMode1{1.024e7, 99.0, 2.025e7};
const std::vector<Mode> kG4{
    kMode1, {1e4, 7.76, 6.026e7}, {62500, 13.01, 6.61e7}, {122500, 15.86, 9.83e7}};
constexpr double kTau = 105e-6;

Pi2dDesign design(double ratio, double delay, bool ignore_delay,
                  std::vector<Mode> modes = {kMode1}) {
  Pi2dSpec s;
  s.modes = std::move(modes);
  s.radius_ratio = ratio;
  s.delay_s = delay;
  s.ignore_delay = ignore_delay;
  return design_pi2d(s);
}

// Closed-loop characteristic function of g1(s, tau) under c1, c2 (Fig. 1), cleared of
// denominators, computed directly from the plant and the controller (not from eqs 8-14):
//   s^2 (s^2 + a1 s + w2)(s^2 + D21 s + D20) + sigma^2 e^{-tau s} (N1(s) D2(s) + N2(s) s^2)
Complex characteristic(const Pi2dCoefficients& c, const Mode& m, double tau, Complex s) {
  const Complex d2 = s * s + c.D21 * s + c.D20;
  const Complex n1 = c.N11 * s + c.N10;
  const Complex n2 = c.N21 * s + c.N20;
  return s * s * (s * s + m.a1 * s + m.w2) * d2 +
         m.sigma2 * std::exp(-tau * s) * (n1 * d2 + n2 * s * s);
}

double characteristic_scale(const Mode& m, Complex s) {
  // Size of the largest term, to make the residual relative.
  return std::pow(std::abs(s), 6) + m.w2 * std::pow(std::abs(s), 4);
}

TEST(Pi2d, WithoutDelayReproducesEquations18And19) {
  // Section 5.1 states R = w1, but eqs (18)-(19) are reproduced by R = 0.8 w1 (as the issue
  // notes); with R = w1, N11 would be 4550, not 2517.
  const Pi2dCoefficients c = design(0.8, kTau, /*ignore_delay=*/true).coefficients;
  EXPECT_PRINTED(c.N11, 2517, 4);
  EXPECT_PRINTED(c.N10, 2.83e6, 3);
  EXPECT_PRINTED(c.N21, 1.11e4, 3);
  EXPECT_PRINTED(c.N20, -6.371e7, 4);
  EXPECT_PRINTED(c.D21, 1.381e4, 4);
  EXPECT_PRINTED(c.D20, 7.512e7, 4);
}

TEST(Pi2d, WithDelayReproducesEquations20And21) {
  const Pi2dCoefficients c = design(0.8, kTau, false).coefficients;
  EXPECT_PRINTED(c.N11, 2480, 4);
  EXPECT_PRINTED(c.N10, 2.41e6, 3);
  EXPECT_PRINTED(c.N20, -6.01e7, 3);
  EXPECT_PRINTED(c.D21, 1.28e4, 3);
  // N21 and D20 differ from the printed 7812 and 8.554e7 in the fourth digit (7805, 8.551e7):
  // 0.1 % and 0.04 %, consistent with the paper's tau or w1 carrying one more digit than printed.
  EXPECT_NEAR(c.N21, 7812, 0.001 * 7812);
  EXPECT_NEAR(c.D20, 8.554e7, 0.0005 * 8.554e7);
}

TEST(Pi2d, Eq8ErratumSigmaSquaredOnK3) {
  // Multiply out 1 + g1 (c1 + c2) for the delay-free design: the s^3 coefficient of the
  // closed-loop polynomial is sigma^2 (N21 + N11) + D21 w2 + a1 D20, which is K3 of the placed
  // Butterworth polynomial. Eq (8) as printed, (N21 + N11) + ..., drops sigma^2 (= 1e7) from a
  // term that makes up a third of K3.
  const Pi2dDesign d = design(0.8, 0.0, false);
  const Pi2dCoefficients& c = d.coefficients;
  const Polynomial closed =
      Polynomial{0, 0, 1} * Polynomial{kMode1.w2, kMode1.a1, 1} * Polynomial{c.D20, c.D21, 1} +
      kMode1.sigma2 * (Polynomial{c.N10, c.N11} * Polynomial{c.D20, c.D21, 1} +
                       Polynomial{c.N20, c.N21} * Polynomial{0, 0, 1});
  const Polynomial placed = Polynomial::from_roots(butterworth_poles(0.8 * kMode1.w_rad_s()));
  for (int k = 0; k <= 6; ++k) EXPECT_NEAR(closed[k] / placed[k], 1.0, 1e-9) << "s^" << k;
  const double k3_printed_eq8 = (c.N21 + c.N11) + c.D21 * kMode1.w2 + kMode1.a1 * c.D20;
  EXPECT_GT(std::abs(k3_printed_eq8 - placed[3]) / placed[3], 0.3);
}

TEST(Pi2d, DelayDesignPutsTheSixPolesOnTheCircleWithTheExactDelay) {
  // Independent of eqs (11)-(14): the characteristic function with the exact e^{-tau s}
  // vanishes at every placed pole.
  for (double tau : {0.0, 50e-6, kTau, 300e-6}) {
    const Pi2dDesign d = design(0.85, tau, false);
    for (const Complex& p : d.placed_poles) {
      EXPECT_LT(std::abs(characteristic(d.coefficients, kMode1, tau, p)) /
                    characteristic_scale(kMode1, p),
                1e-9)
          << "tau " << tau << " pole " << p;
      EXPECT_NEAR(std::abs(p), 0.85 * kMode1.w_rad_s(), 1e-6 * kMode1.w_rad_s());
    }
  }
}

TEST(Pi2d, RepeatedPolesUseDerivativeConditions) {
  // Six poles at -R: the characteristic function must have a six-fold root there, so halving the
  // distance from the root divides |Q| by 2^6 = 64.
  Pi2dSpec s;
  s.modes = {kMode1};
  s.delay_s = kTau;
  const double R = kMode1.w_rad_s();
  s.poles = std::vector<Complex>(6, Complex(-R, 0));
  const Pi2dDesign d = design_pi2d(s);
  const double h = 0.02 * R;
  const double q1 = std::abs(characteristic(d.coefficients, kMode1, kTau, Complex(-R + h, 0)));
  const double q2 = std::abs(characteristic(d.coefficients, kMode1, kTau, Complex(-R + h / 2, 0)));
  EXPECT_NEAR(q1 / q2, 64.0, 64.0 * 0.05);
  // A double pair plus a pair: multiplicities 2, 2, 1, 1.
  s.poles = {Complex(-R, R),  Complex(-R, -R),    Complex(-R, R),
             Complex(-R, -R), Complex(-2 * R, 0), Complex(-3 * R, 0)};
  const Pi2dDesign d2 = design_pi2d(s);
  for (const Complex& p : s.poles)
    EXPECT_LT(std::abs(characteristic(d2.coefficients, kMode1, kTau, p)) /
                  characteristic_scale(kMode1, p),
              1e-9);
}

TEST(Pi2d, ArbitraryPoleSetWithoutDelayMatchesItsPolynomial) {
  // Eq (7): without delay the K_i are the coefficients of prod (s - p_n).
  const double R = kMode1.w_rad_s();
  const std::vector<Complex> poles{{-0.5 * R, 0.9 * R}, {-0.5 * R, -0.9 * R}, {-R, 0.3 * R},
                                   {-R, -0.3 * R},      {-1.5 * R, 0},        {-0.7 * R, 0}};
  const std::array<double, 6> K = pi2d_place_characteristic(kMode1, poles, 0.0);
  const Polynomial p = Polynomial::from_roots(poles);
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(K[static_cast<std::size_t>(k)] / p[k], 1.0, 1e-9);
}

bool closed_loop_stable(const TransferFunction& plant, const TwoDof& c) {
  for (const Complex& p : Loop(plant, c).closed_loop_poles(6))
    if (p.real() >= 0) return false;
  return true;
}

TEST(Pi2d, DelayFreeDesignLosesStabilityNear230Microseconds) {
  // Section 5.1: the controller of eqs (18)-(19) on g1(s, tau) "becomes unstable" at
  // tau = 230 us. We bracket it: stable at 220 us, unstable at 250 us.
  const TwoDof c = design(0.8, 0.0, false).two_dof();
  EXPECT_TRUE(closed_loop_stable(modal_plant({kMode1}, 220e-6), c));
  EXPECT_FALSE(closed_loop_stable(modal_plant({kMode1}, 250e-6), c));
  // Section 5.2's 863 us limit for the delay-compensated design is not reproduced: with the
  // Butterworth pattern (R = 0.8 w1 or w1) the delay poles cross into the right half plane
  // between 550 and 700 us. The designed six poles stay where they were placed (test above).
}

// Table 2, simulation column: +-3 dB band edges on g4(s, 105 us). The 2DOF-PI2D row is the
// eqs (20)-(21) design (R = 0.8 w1): with R = 0.85 w1 the edge is 162 Hz. The paper's
// simulation and experiment columns differ by up to 0.8 % for PPF and PVPF; we allow 1 %.
TEST(Pi2d, BandEdgesMatchTable2Simulation) {
  const Pi2dDesign d = design(0.8, kTau, false, kG4);
  EXPECT_NEAR(Loop(d.plant, d.two_dof()).analyze().band_edge_3db_hz, 154.4, 0.01 * 154.4);

  PositiveFeedbackSpec ppf;
  ppf.kind = PositiveFeedbackKind::kPpf;
  ppf.modes = kG4;
  ppf.delay_s = kTau;
  ppf.kt = 973.2;  // eq (24)
  ppf.n0 = 3.689e7;
  ppf.d1 = 1.062e4;
  ppf.d0 = 3.977e7;
  const PositiveFeedbackDesign p = design_positive_feedback(ppf);
  EXPECT_NEAR(Loop(p.plant, p.two_dof()).analyze().band_edge_3db_hz, 246.6, 0.01 * 246.6);

  PositiveFeedbackSpec pvpf = ppf;
  pvpf.kind = PositiveFeedbackKind::kPvpf;
  pvpf.kt = 1771;  // eq (25)
  pvpf.n1 = -9450;
  pvpf.n0 = 7.123e7;
  pvpf.d1 = 1.298e4;
  pvpf.d0 = 9.687e7;
  const PositiveFeedbackDesign v = design_positive_feedback(pvpf);
  EXPECT_NEAR(Loop(v.plant, v.two_dof()).analyze().band_edge_3db_hz, 712.2, 0.01 * 712.2);
}

TEST(Pi2d, DoubleIntegratorTracksARampWithoutSteadyError) {
  // c1 = (N11 s + N10)/s^2 makes E(s) = e/r have a double zero at s = 0 (section 3): the error
  // transfer falls 40 dB per decade at low frequency.
  const Pi2dDesign d = design(0.85, kTau, false, kG4);
  const Loop l(d.plant, d.two_dof());
  const double e1 = std::abs(l.E(2 * M_PI * 0.1)), e2 = std::abs(l.E(2 * M_PI * 1.0));
  EXPECT_NEAR(20 * std::log10(e2 / e1), 40.0, 0.5);
}

TEST(Pi2d, RejectsBadPoleSetsWithAMessage) {
  const auto message = [](const std::vector<Complex>& poles) {
    try {
      (void)pi2d_place_characteristic(kMode1, poles, kTau);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const double R = kMode1.w_rad_s();
  EXPECT_NE(message(std::vector<Complex>(5, Complex(-R, 0))).find("exactly 6"), std::string::npos);
  EXPECT_NE(message({{-R, R}, {-R, -R}, {-R, 0.5 * R}, {-R, 0}, {-2 * R, 0}, {-3 * R, 0}})
                .find("conjugate"),
            std::string::npos);
  EXPECT_NE(message({{R, 0}, {-R, -R}, {-R, R}, {-R, 0}, {-2 * R, 0}, {-3 * R, 0}})
                .find("left half plane"),
            std::string::npos);
  Pi2dSpec s;
  s.modes = {Mode{1.0, 1.0, -4.0}};
  try {
    (void)design_pi2d(s);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("mode 1: w^2 = -4"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace nanoloop::controllers
