// The discrete runtime block: Tustin discretization, frequency response, time response,
// anti-windup, bumpless coefficient swap, and the RT promise (no allocation in step/swap).
//
// Expected values come from analysis (Tustin's frequency map, the trapezoidal rule's step
// response, the conditional-integration argument) or from the continuous designs, never from
// this program's own output.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <functional>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/state_space.hpp"
#include "nanoloop/daemon/rt/alloc_counter.hpp"
#include "support/expect_rejected.hpp"

namespace nanoloop::controllers {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kFs_hz = 50e3;  // paper 000 runs its FSM loop at 50 kHz
constexpr double kT_s = 1.0 / kFs_hz;

// --- the designs under test ----------------------------------------------------------------

// paper 000 eq (1): G(s) = K w0 / (s^2 + 2 zeta w0 s + w0^2), K = 12.45, w0 = 130.1, zeta = 0.06
TransferFunction fsm_plant() {
  constexpr double K = 12.45;
  constexpr double w0 = 130.1;
  constexpr double zeta = 0.06;
  return {Polynomial{K * w0}, Polynomial::descending({1.0, 2.0 * zeta * w0, w0 * w0})};
}

struct PidAlphaGains {
  double kp, ki, kd, wt;
};

// paper 000 eqs (4)-(7), by hand from the rule (not through the library's pid_alpha design).
PidAlphaGains pid_alpha_gains(double alpha, double fc_hz = 400.0) {
  const double wc = 2.0 * kPi * fc_hz;
  const double g = std::abs(fsm_plant().at(wc));
  PidAlphaGains p{};
  p.kp = 1.0 / (alpha * g);            // eq (4)
  p.kd = p.kp * alpha / wc;            // eq (5), k'_d
  p.ki = p.kp * wc / (alpha * alpha);  // eq (7)
  p.wt = alpha * wc;                   // eq (6): D tamed at w_t = alpha w_c
  return p;
}

// C(s) = kp + ki/s + k'_d s / (s/wt + 1)   paper 000 eqs (2), (6)
TransferFunction pid_alpha(const PidAlphaGains& p) {
  return TransferFunction::gain(p.kp) + TransferFunction(Polynomial{p.ki}, Polynomial{0.0, 1.0}) +
         TransferFunction(Polynomial{0.0, p.kd}, Polynomial{1.0, 1.0 / p.wt});
}

TwoDof pid_alpha_3() { return TwoDof::one_dof(pid_alpha(pid_alpha_gains(3.0))); }

// paper 002 eqs (20)-(21)
TwoDof pi2d() {
  const TransferFunction c1(Polynomial::descending({2480.0, 2.41e6}),
                            Polynomial::descending({1.0, 0.0, 0.0}));
  const TransferFunction c2(Polynomial::descending({7812.0, -6.01e7}),
                            Polynomial::descending({1.0, 1.28e4, 8.554e7}));
  return TwoDof::tracking_damping(c1, c2);
}

// paper 002 eq (25)
TwoDof pvpf() {
  const TransferFunction ct(Polynomial{1771.0}, Polynomial{0.0, 1.0});
  const TransferFunction cd(Polynomial::descending({-9450.0, 7.123e7}),
                            Polynomial::descending({1.0, 1.298e4, 9.687e7}));
  return TwoDof::tracking_positive_feedback(ct, cd);
}

// The continuous block, evaluated straight from the polynomials (independent of realize()):
// u = Cr r - Cy y, so input 0 sees Cr and input 1 sees -Cy.
Complex continuous_response(const TwoDof& c, Complex s, int in) {
  return in == 0 ? c.cr(s) : -c.cy(s);
}

// --- analysis helpers ----------------------------------------------------------------------

// Tustin maps z = exp(j w T) to s = j (2/T) tan(w T / 2) = j w (1 + delta(w)).
double warp(double w_rad_s) {
  return std::tan(w_rad_s * kT_s / 2.0) / (w_rad_s * kT_s / 2.0) - 1.0;
}

// Upper bound B on |d ln H / d ln w| along s = jw. d ln H / d ln s = sum_zeros s/(s - z) -
// sum_poles s/(s - p), and max over w of |jw / (jw - r)| is |r| / |Re r| (1 for r = 0).
double log_slope_bound(const Polynomial& p) {
  // Roots at s = 0 are counted exactly from the trailing zero coefficients, so the eigenvalue
  // solver never sees a multiple root at the origin (where it is least accurate).
  const std::vector<double>& c = p.ascending();
  std::size_t zeros_at_origin = 0;
  while (zeros_at_origin + 1 < c.size() && c[zeros_at_origin] == 0.0) ++zeros_at_origin;
  double b = static_cast<double>(zeros_at_origin);
  const Polynomial rest(
      std::vector<double>(c.begin() + static_cast<long>(zeros_at_origin), c.end()));
  for (const Complex& r : rest.roots()) b += std::abs(r) / std::abs(r.real());
  return b;
}
double log_slope_bound(const TransferFunction& tf) {
  return log_slope_bound(tf.num()) + log_slope_bound(tf.den());
}

// Because H_d(e^{jwT}) = H_c(j w (1 + delta)) exactly, the gap to the unwarped H_c(jw) is the
// change of H_c over [w, w (1 + delta)]. With |d ln H / d ln v| <= B, |H(jv)| <= |H(jw)| (v/w)^B
// and |H_c(jw(1+delta)) - H_c(jw)| <= |H_c(jw)| B int_w^{w(1+delta)} (v/w)^B dv/v
//                                   = |H_c(jw)| ((1 + delta)^B - 1).
// A small floor covers rounding in the 4th-order realizations (see the identity test).
double warping_tolerance(double w_rad_s, double b) {
  return std::pow(1.0 + warp(w_rad_s), b) - 1.0 + 1e-9;
}

std::vector<double> log_grid_rad_s(double f_lo_hz, double f_hi_hz, int points) {
  std::vector<double> w;
  for (int i = 0; i < points; ++i) {
    const double f = f_lo_hz * std::pow(f_hi_hz / f_lo_hz, static_cast<double>(i) / (points - 1));
    w.push_back(2.0 * kPi * f);
  }
  return w;
}

double relative_error(Complex got, Complex want) { return std::abs(got - want) / std::abs(want); }

struct NamedDesign {
  const char* name;
  TwoDof c;
};

std::vector<NamedDesign> designs() {
  return {{"PID-alpha 3 (paper 000)", pid_alpha_3()},
          {"2DOF-PI2D (paper 002 eqs 20-21)", pi2d()},
          {"PVPF (paper 002 eq 25)", pvpf()}};
}

// --- frequency domain ----------------------------------------------------------------------

// Tustin is exact at the warped frequency: H_d(e^{jwT}) = H_c(j (2/T) tan(wT/2)), an identity of
// the bilinear map. 1e-9 relative leaves room for rounding: the worst conditioning is the double
// integrator of c1 (eq 20), where (zI - A) is ill-conditioned like 1/(wT)^2 ~ 6e5 at 10 Hz, times
// the 2.2e-16 of a double, i.e. ~1e-10.
TEST(Discrete, TustinResponseEqualsContinuousAtWarpedFrequency) {
  for (const NamedDesign& d : designs()) {
    const RuntimeCoefficients c = discretize(d.c, kT_s);
    for (const double w : log_grid_rad_s(10.0, 0.4 * kFs_hz, 60)) {
      const Complex s_warped(0.0, 2.0 / kT_s * std::tan(w * kT_s / 2.0));
      for (int in = 0; in < 2; ++in) {
        EXPECT_LT(
            relative_error(frequency_response(c, w, in), continuous_response(d.c, s_warped, in)),
            1e-9)
            << d.name << ", input " << in << ", f = " << w / (2.0 * kPi) << " Hz";
      }
    }
  }
}

TEST(Discrete, FrequencyWarpingAtTenthOfSampleRateIsThreePointFourPercent) {
  // The number the accuracy test is built on: tan(pi/10)/(pi/10) - 1.
  EXPECT_NEAR(warp(2.0 * kPi * kFs_hz / 10.0), 0.0343, 1e-4);
}

// Below fs/10 the discrete block follows the unwarped continuous design within the bound
// (1 + delta(w))^B - 1 derived above, B from each design's poles and zeros. At fs/10 this is
// e.g. 15 % for PID-alpha 3 (B = 4.35: two zeros with zeta = 0.85, poles at 0 and -w_t), but it
// shrinks like w^2 (delta ~ (wT)^2/12), so a wrong discretization fails at low frequency too.
TEST(Discrete, TustinResponseMatchesContinuousBelowTenthOfSampleRate) {
  for (const NamedDesign& d : designs()) {
    const RuntimeCoefficients c = discretize(d.c, kT_s);
    const double bound[2] = {log_slope_bound(d.c.cr), log_slope_bound(d.c.cy)};
    for (const double w : log_grid_rad_s(1.0, kFs_hz / 10.0, 80)) {
      for (int in = 0; in < 2; ++in) {
        const Complex want = continuous_response(d.c, Complex(0.0, w), in);
        EXPECT_LT(relative_error(frequency_response(c, w, in), want),
                  warping_tolerance(w, bound[in]))
            << d.name << ", input " << in << ", f = " << w / (2.0 * kPi)
            << " Hz, B = " << bound[in];
      }
    }
  }
}

// Prewarping at w_p makes the map exact there: a = tan(w_p T/2)/w_p sends e^{j w_p T} to j w_p.
// Checked at the crossover (400 Hz) and at fs/10, where unwarped Tustin is visibly off.
TEST(Discrete, PrewarpedResponseIsExactAtPrewarpFrequency) {
  for (const NamedDesign& d : designs()) {
    for (const double wp : {2.0 * kPi * 400.0, 2.0 * kPi * kFs_hz / 10.0}) {
      const RuntimeCoefficients warped = discretize(d.c, kT_s, {}, wp);
      const RuntimeCoefficients plain = discretize(d.c, kT_s);
      for (int in = 0; in < 2; ++in) {
        const Complex want = continuous_response(d.c, Complex(0.0, wp), in);
        EXPECT_LT(relative_error(frequency_response(warped, wp, in), want), 1e-9)
            << d.name << ", input " << in << ", wp = " << wp;
        // Without prewarping the same point is off by about B * delta (>= 1e-4 here): proves the
        // check above can tell the two apart.
        EXPECT_GT(relative_error(frequency_response(plain, wp, in), want), 1e-5)
            << d.name << ", input " << in << ", wp = " << wp;
      }
    }
  }
}

// --- time domain ---------------------------------------------------------------------------

// Trapezoidal rule on ki/s: y[k] = y[k-1] + ki T/2 (e[k] + e[k-1]), e[-1] = 0, so a unit step
// gives y[k] = ki T (k + 1/2): the continuous ki t_k plus exactly half a sample of integral.
// Hence the PI step response u[k] = kp + ki T (k + 1/2), and |u[k] - u_c(kT)| = ki T / 2.
TEST(Discrete, PiStepResponseLeadsContinuousByHalfSampleOfIntegral) {
  const PidAlphaGains g = pid_alpha_gains(3.0);
  const TransferFunction pi =
      TransferFunction::gain(g.kp) + TransferFunction(Polynomial{g.ki}, Polynomial{0.0, 1.0});
  RuntimeController block(discretize(TwoDof::one_dof(pi), kT_s));
  for (int k = 0; k < 2000; ++k) {
    const double u = block.step(1.0, 0.0);
    const double t = k * kT_s;
    const double exact = g.kp + g.ki * kT_s * (k + 0.5);
    const double continuous = g.kp + g.ki * t;
    ASSERT_NEAR(u, exact, 1e-10 * std::abs(exact)) << "k = " << k;
    ASSERT_NEAR(u - continuous, g.ki * kT_s / 2.0, 1e-10 * std::abs(exact)) << "k = " << k;
  }
}

// The I-tamed PI kp + ki/(s + wi) (paper 000 tames I below 1 Hz). Tustin gives
// ki a (z + 1) / ((1 + a wi) z - (1 - a wi)), a = T/2: a geometric step response
// y[k] = (ki/wi) (1 - p^k / (1 + a wi)), p = (1 - a wi)/(1 + a wi). Since ln p <= -2 a wi,
// p^k <= e^{-wi kT}, so the discrete response stays ahead of the continuous (ki/wi)(1 - e^{-wi t})
// by at most ki a / (1 + a wi) < ki T/2, as for the pure integrator.
TEST(Discrete, TamedPiStepResponseMatchesContinuousWithinHalfSampleOfIntegral) {
  const PidAlphaGains g = pid_alpha_gains(3.0);
  const double wi = 2.0 * kPi * 1.0;
  const double a = kT_s / 2.0;
  const double p = (1.0 - a * wi) / (1.0 + a * wi);
  const TransferFunction pi =
      TransferFunction::gain(g.kp) + TransferFunction(Polynomial{g.ki}, Polynomial{wi, 1.0});
  RuntimeController block(discretize(TwoDof::one_dof(pi), kT_s));
  for (int k = 0; k < 5000; ++k) {
    const double u = block.step(1.0, 0.0);
    const double exact = g.kp + g.ki / wi * (1.0 - std::pow(p, k) / (1.0 + a * wi));
    const double continuous = g.kp + g.ki / wi * (1.0 - std::exp(-wi * k * kT_s));
    ASSERT_NEAR(u, exact, 1e-10 * std::abs(exact)) << "k = " << k;
    ASSERT_GE(u - continuous, -1e-10 * std::abs(exact)) << "k = " << k;
    ASSERT_LE(u - continuous, g.ki * kT_s / 2.0 + 1e-10 * std::abs(exact)) << "k = " << k;
  }
}

// The whole PID-alpha: by linearity, the P, I and tamed-D parts add. Tustin of
// k'_d s/(s/wt + 1) = k'_d wt s/(s + wt) is k'_d wt (z - 1)/((1 + a wt) z - (1 - a wt)), whose step
// response is k'_d wt p^k / (1 + a wt), p = (1 - a wt)/(1 + a wt): the derivative kick starts
// 1/(1 + a wt) below the continuous k'_d wt e^{-wt t} and decays geometrically.
TEST(Discrete, PidAlphaStepResponseMatchesTustinOfEachTerm) {
  const PidAlphaGains g = pid_alpha_gains(3.0);
  const double a = kT_s / 2.0;
  const double p = (1.0 - a * g.wt) / (1.0 + a * g.wt);
  RuntimeController block(discretize(pid_alpha_3(), kT_s));
  for (int k = 0; k < 2000; ++k) {
    const double u = block.step(1.0, 0.0);
    const double exact =
        g.kp + g.ki * kT_s * (k + 0.5) + g.kd * g.wt * std::pow(p, k) / (1.0 + a * g.wt);
    ASSERT_NEAR(u, exact, 1e-10 * std::max(std::abs(exact), g.kd * g.wt)) << "k = " << k;
  }
}

// Measurement enters with the opposite sign: u = Cr r - Cy y, so for a 1-DOF block a step in
// meas is exactly the negated step in ref.
TEST(Discrete, MeasurementStepIsNegatedReferenceStepForOneDof) {
  RuntimeController by_ref(discretize(pid_alpha_3(), kT_s));
  RuntimeController by_meas(discretize(pid_alpha_3(), kT_s));
  for (int k = 0; k < 500; ++k) {
    const double ur = by_ref.step(1.0, 0.0);
    const double um = by_meas.step(0.0, 1.0);
    ASSERT_NEAR(um, -ur, 1e-12 * std::abs(ur)) << "k = " << k;
  }
}

// --- anti-windup ---------------------------------------------------------------------------

// PI with L = kp + 20 ki T: a unit error saturates it after about 20 samples. The error is held
// for N samples, then reversed. Naive (unlimited block, clamped outside): after j reversed
// samples the trapezoidal integral is ki T (N - j - 1/2) and the output -kp + ki T (N - j - 1/2),
// which drops below L only for j > N - 20.5 - 2 kp / (ki T): it stays saturated for nearly as
// long as the error was held. Conditional integration stopped the integral at the limit, so
// -kp + (about L - kp) < L at once.
TEST(Discrete, AntiWindupLeavesSaturationWithinAFewSamplesOfErrorReversal) {
  const PidAlphaGains g = pid_alpha_gains(3.0);
  const TwoDof pi = TwoDof::one_dof(TransferFunction::gain(g.kp) +
                                    TransferFunction(Polynomial{g.ki}, Polynomial{0.0, 1.0}));
  const double kiT = g.ki * kT_s;
  const double L = g.kp + 20.0 * kiT;
  RuntimeController guarded(discretize(pi, kT_s, {-L, L}));
  RuntimeController naive(discretize(pi, kT_s));
  auto clamp = [L](double u) { return std::clamp(u, -L, L); };

  constexpr int N = 2500;  // 50 ms of sustained error
  for (int k = 0; k < N; ++k) {
    const double ug = guarded.step(1.0, 0.0);
    const double un = clamp(naive.step(1.0, 0.0));
    if (k > 30) {
      ASSERT_EQ(ug, L) << "k = " << k;
      ASSERT_TRUE(guarded.saturated()) << "k = " << k;
      ASSERT_EQ(un, L) << "k = " << k;
    }
  }
  int guarded_release = -1;
  int naive_release = -1;
  for (int j = 0; j < 2 * N && (guarded_release < 0 || naive_release < 0); ++j) {
    const double ug = guarded.step(-1.0, 0.0);
    const double un = clamp(naive.step(-1.0, 0.0));
    if (guarded_release < 0 && ug < L) {
      guarded_release = j;
      EXPECT_FALSE(guarded.saturated());
    }
    if (naive_release < 0 && un < L) naive_release = j;
  }
  const double naive_expected = std::floor(N - 20.5 - 2.0 * g.kp / kiT) + 1.0;
  EXPECT_LE(guarded_release, 2);
  EXPECT_NEAR(naive_release, naive_expected, 1.0);
  EXPECT_GT(naive_release, 100 * (guarded_release + 1));
}

TEST(Discrete, LowLimitHoldsAndReleasesSymmetrically) {
  const PidAlphaGains g = pid_alpha_gains(3.0);
  const TwoDof pi = TwoDof::one_dof(TransferFunction::gain(g.kp) +
                                    TransferFunction(Polynomial{g.ki}, Polynomial{0.0, 1.0}));
  const double L = g.kp + 20.0 * g.ki * kT_s;
  RuntimeController block(discretize(pi, kT_s, {-L, L}));
  for (int k = 0; k < 2500; ++k) (void)block.step(0.0, 1.0);  // error -1
  EXPECT_EQ(block.last_output(), -L);
  EXPECT_TRUE(block.saturated());
  EXPECT_GT(block.step(0.0, -1.0), -L);
  EXPECT_FALSE(block.saturated());
}

// A feedforward (or a plant-input excitation) ff added to the block's output: the sum saturates
// while the block's own output is still far inside its limits. PI with L = kp + 2000 ki T and
// ff = L / 2, a unit error held for N samples, then reversed.
// Clamping the sum inside the block (the fix): conditional integration stops the integral I
// where kp + I + ff reaches L, and the reversal's proportional drop of 2 kp brings the sum below
// L at once. Clamping the block's own output first and the sum after (what the loop did): the
// block sees no clamp until kp + I = L, so I winds up to L - kp; after j reversed samples the
// sum is -kp + (L - kp) - (j - 1/2) ki T + ff (trapezoidal rule: the reversal sample integrates
// (1 - 1) / 2), which falls below L only for j > (ff - 2 kp) / (ki T) + 1/2: hundreds of samples.
TEST(Discrete, AntiWindupSeesTheOutputOffset) {
  const PidAlphaGains g = pid_alpha_gains(3.0);
  const TwoDof pi = TwoDof::one_dof(TransferFunction::gain(g.kp) +
                                    TransferFunction(Polynomial{g.ki}, Polynomial{0.0, 1.0}));
  const double kiT = g.ki * kT_s;
  const double L = g.kp + 2000.0 * kiT;
  const double ff = 0.5 * L;
  ASSERT_GT(ff - 2.0 * g.kp, 100.0 * kiT);  // the case is one where the difference shows
  RuntimeController sum(discretize(pi, kT_s, {-L, L}));
  RuntimeController own(discretize(pi, kT_s, {-L, L}));
  auto clamp = [L](double u) { return std::clamp(u, -L, L); };

  constexpr int N = 5000;  // 100 ms: the block's own output reaches L after about 2000 samples
  for (int k = 0; k < N; ++k) {
    const double us = sum.step(1.0, 0.0, ff);
    const double uo = clamp(own.step(1.0, 0.0) + ff);
    if (k > 2100) {
      ASSERT_EQ(us, L) << "k = " << k;
      ASSERT_TRUE(sum.saturated()) << "k = " << k;
      ASSERT_EQ(uo, L) << "k = " << k;
    }
  }
  // The block's own output stopped where the sum reached the limit: L - ff, not L.
  EXPECT_NEAR(sum.step(1.0, 0.0, 0.0), L - ff, 2.0 * kiT);
  EXPECT_NEAR(own.step(1.0, 0.0), L, 2.0 * kiT);
  (void)sum.step(1.0, 0.0, ff);
  (void)own.step(1.0, 0.0);
  int sum_release = -1;
  int own_release = -1;
  for (int j = 0; j < 2 * N && (sum_release < 0 || own_release < 0); ++j) {
    const double us = sum.step(-1.0, 0.0, ff);
    const double uo = clamp(own.step(-1.0, 0.0) + ff);
    if (sum_release < 0 && us < L) {
      sum_release = j;
      EXPECT_FALSE(sum.saturated());
      EXPECT_NEAR(us, L - 2.0 * g.kp, 2.0 * kiT);  // the proportional drop, nothing wound up
    }
    if (own_release < 0 && uo < L) own_release = j;
  }
  EXPECT_LE(sum_release, 2);
  EXPECT_NEAR(own_release, std::floor((ff - 2.0 * g.kp) / kiT + 0.5) + 1.0, 2.0);
  EXPECT_GT(own_release, 100 * (sum_release + 1));
}

TEST(Discrete, AnOffsetThatClampsTheLowLimitHoldsTheStateToo) {
  // The low side, with the offset pulling: the block's own output never leaves its limits, the
  // sum does. Held at the low clamp for 100 ms, the sum leaves it as soon as the error reverses.
  const PidAlphaGains g = pid_alpha_gains(3.0);
  const TwoDof pi = TwoDof::one_dof(TransferFunction::gain(g.kp) +
                                    TransferFunction(Polynomial{g.ki}, Polynomial{0.0, 1.0}));
  const double L = g.kp + 2000.0 * g.ki * kT_s;
  RuntimeController block(discretize(pi, kT_s, {-L, L}));
  for (int k = 0; k < 5000; ++k) (void)block.step(0.0, 1.0, -0.5 * L);  // error -1
  EXPECT_EQ(block.last_output(), -L);
  EXPECT_TRUE(block.saturated());
  EXPECT_GT(block.step(0.0, -1.0, -0.5 * L), -L);
  EXPECT_FALSE(block.saturated());
}

// --- bumpless swap -------------------------------------------------------------------------

struct Plant {
  StateSpace ss;
  Eigen::VectorXd x;
  double output() const { return (ss.C * x)(0); }  // G strictly proper: no feedthrough
  void advance(double u) { x = ss.A * x + ss.B * u; }
};

Plant fsm_plant_zoh() {
  Plant p{zoh(realize(fsm_plant()), kT_s), {}};
  p.x = Eigen::VectorXd::Zero(p.ss.order());
  return p;
}

// Closed loop: ZOH FSM plant (paper 000 eq (1)) with the alpha = 3 PID, a 1 mrad reference step,
// swap to the alpha = 3.5 design after 3 ms, while the loop is still moving (400 Hz crossover,
// ~10 ms settling in paper 000). Bumpless: the swap cycle outputs exactly what the old block
// would have (an identity, checked against an untouched copy), so the output change at the swap
// is the loop's own per-cycle change, below the largest one of the last millisecond. A naive
// swap (new coefficients on the raw state) must jump by more, or the test could not fail.
TEST(Discrete, BumplessSwapKeepsOutputContinuous) {
  constexpr double r = 1e-3;
  constexpr std::size_t swap_at = 150;
  constexpr std::size_t window = 50;  // the last 1 ms before the swap
  Plant plant = fsm_plant_zoh();
  const RuntimeCoefficients c_new =
      discretize(TwoDof::one_dof(pid_alpha(pid_alpha_gains(3.5))), kT_s);
  RuntimeController block(discretize(pid_alpha_3(), kT_s));
  std::vector<double> u;
  std::vector<double> y;
  for (std::size_t k = 0; k < swap_at; ++k) {
    y.push_back(plant.output());
    u.push_back(block.step(r, y.back()));
    plant.advance(u.back());
  }
  double largest_change = 0.0;
  for (std::size_t k = swap_at - window; k < swap_at; ++k)
    largest_change = std::max(largest_change, std::abs(u[k] - u[k - 1]));

  const double y_now = plant.output();
  // What a naive swap would output: the new coefficients on the raw old state.
  double naive = c_new.D[0] * r + c_new.D[1] * y_now;
  for (std::size_t i = 0; i < static_cast<std::size_t>(c_new.n); ++i)
    naive += c_new.C[i] * block.state()[i];
  RuntimeController untouched = block;

  block.swap_coefficients(c_new);
  const double u_swap = block.step(r, y_now);
  const double u_old_block = untouched.step(r, y_now);
  EXPECT_NEAR(u_swap, u_old_block, 1e-12 * std::abs(u_old_block));
  EXPECT_LT(std::abs(u_swap - u.back()), largest_change);
  EXPECT_GT(std::abs(naive - u.back()), largest_change);
  // Matching only the last output for the last inputs (C_new x + D_new w[k-1] = u[k-1]) would
  // leave u[k] - u[k-1] = D_new (w[k] - w[k-1]): the tamed-D feedthrough ~ kp (1 + alpha^2) times
  // the plant's per-cycle motion, a kick the loop itself never makes. This is why the swap waits
  // for this cycle's inputs.
  EXPECT_GT(std::abs(c_new.D[1] * (y_now - y.back())), largest_change);

  // After the swap the loop runs on with the new design. The least-norm correction moves the
  // state along C_new and could excite the new block's modes; it must not show as a transient.
  // The alpha = 3.5 design has (1 + 3.5^2)/3.5 : (1 + 3^2)/3 = 1.14 times the high-frequency gain
  // kp (1 + alpha^2), so the loop's own per-cycle pace may rise by about that; twice the pre-swap
  // pace leaves room for it and is still 25 times below the naive jump.
  plant.advance(u_swap);
  double prev = u_swap;
  double largest_after = 0.0;
  for (std::size_t k = 0; k < window; ++k) {
    const double uk = block.step(r, plant.output());
    plant.advance(uk);
    largest_after = std::max(largest_after, std::abs(uk - prev));
    prev = uk;
  }
  EXPECT_LT(largest_after, 2.0 * largest_change);
}

// Swapping between designs of different order (PID-alpha, n = 2, to 2DOF-PI2D, n = 4, and back)
// still hands over exactly the old block's output for the swap cycle's inputs.
TEST(Discrete, SwapBetweenOrdersHandsOverTheOldOutput) {
  const RuntimeCoefficients c2 = discretize(pid_alpha_3(), kT_s);
  const RuntimeCoefficients c4 = discretize(pi2d(), kT_s);
  ASSERT_EQ(c2.n, 2);
  ASSERT_EQ(c4.n, 4);
  RuntimeController block(c2);
  double t = 0.0;
  auto ref = [&t] { return 1e-3 * std::sin(2.0 * kPi * 50.0 * t); };
  auto meas = [&t] { return 0.9e-3 * std::sin(2.0 * kPi * 50.0 * t - 0.2); };
  for (const RuntimeCoefficients* next : {&c4, &c2, &c4}) {
    for (int k = 0; k < 200; ++k, t += kT_s) (void)block.step(ref(), meas());
    RuntimeController untouched = block;
    block.swap_coefficients(*next);
    EXPECT_EQ(block.coefficients().n, next->n);
    const double want = untouched.step(ref(), meas());
    EXPECT_NEAR(block.step(ref(), meas()), want, 1e-12 * std::abs(want) + 1e-15);
    t += kT_s;
  }
  // States beyond the active order stay zero (a later swap to a higher order relies on it).
  block.swap_coefficients(c2);
  (void)block.step(ref(), meas());
  for (std::size_t i = 2; i < block.state().size(); ++i) EXPECT_EQ(block.state()[i], 0.0);
}

// A saturated block hands over at its limit: the actuator sits at L, so the new block (here
// without limits, so nothing would clamp for it) starts exactly at L, not at the old block's
// unclamped output (above L by up to one sample of integration, where conditional integration
// froze it), and follows the reversed error down at once.
TEST(Discrete, SwapWhileSaturatedHandsOverAtTheLimit) {
  const PidAlphaGains g = pid_alpha_gains(3.0);
  const double L = g.kp + 20.0 * g.ki * kT_s;
  RuntimeController block(discretize(pid_alpha_3(), kT_s, {-L, L}));
  for (int k = 0; k < 500; ++k) (void)block.step(1.0, 0.0);
  ASSERT_TRUE(block.saturated());
  block.swap_coefficients(discretize(TwoDof::one_dof(pid_alpha(pid_alpha_gains(3.5))), kT_s));
  EXPECT_NEAR(block.step(1.0, 0.0), L, 1e-12 * L);
  EXPECT_FALSE(block.saturated());
  EXPECT_LT(block.step(-1.0, 0.0), L);
}

// --- reset ---------------------------------------------------------------------------------

// reset_to_output picks x = C^T (u - D w) / |C|^2, so C x + D w = u: the next step with the same
// inputs returns u (to rounding), for a 2nd- and a 4th-order block.
TEST(Discrete, ResetToOutputMakesNextStepReturnRequestedOutput) {
  for (const NamedDesign& d : designs()) {
    RuntimeController block(discretize(d.c, kT_s));
    for (int k = 0; k < 100; ++k) (void)block.step(1e-3, 0.5e-3);  // some unrelated history
    constexpr double u = 0.37;
    constexpr double ref = 2e-4;
    constexpr double meas = -1e-4;
    block.reset_to_output(u, ref, meas);
    EXPECT_DOUBLE_EQ(block.last_output(), u) << d.name;
    EXPECT_NEAR(block.step(ref, meas), u, 1e-12) << d.name;
  }
}

TEST(Discrete, ResetToOutputIsTheLeastNormState) {
  RuntimeController block(discretize(pi2d(), kT_s));
  block.reset_to_output(0.37, 2e-4, -1e-4);
  const RuntimeCoefficients& c = block.coefficients();
  // Least norm <=> x parallel to C.
  double cx = 0.0, cc = 0.0, xx = 0.0;
  for (std::size_t i = 0; i < static_cast<std::size_t>(c.n); ++i) {
    cx += c.C[i] * block.state()[i];
    cc += c.C[i] * c.C[i];
    xx += block.state()[i] * block.state()[i];
  }
  EXPECT_NEAR(cx * cx, cc * xx, 1e-12 * cc * xx);
}

// A pure gain has no state to move: reset_to_output can only zero it, the output is D w.
TEST(Discrete, ResetToOutputOfStatelessGainGivesItsFeedthrough) {
  RuntimeController block(discretize(TwoDof::one_dof(TransferFunction::gain(2.0)), kT_s));
  ASSERT_EQ(block.coefficients().n, 0);
  block.reset_to_output(5.0, 1.0, 0.25);
  EXPECT_DOUBLE_EQ(block.step(1.0, 0.25), 2.0 * (1.0 - 0.25));
}

TEST(Discrete, ResetZeroesStateAndOutput) {
  RuntimeController block(discretize(pi2d(), kT_s));
  for (int k = 0; k < 100; ++k) (void)block.step(1e-3, 0.0);
  block.reset();
  EXPECT_EQ(block.last_output(), 0.0);
  EXPECT_FALSE(block.saturated());
  for (const double x : block.state()) EXPECT_EQ(x, 0.0);
  EXPECT_EQ(block.step(0.0, 0.0), 0.0);
}

// --- real-time promise ---------------------------------------------------------------------

// Counts heap allocations (operator new and the C allocator, through nanoloop::alloc_counter)
// over 100000 steps and a few swaps; all the coefficient sets are built (and allowed to allocate)
// before counting starts. The steps run on this thread, which the ScopedAllocCount watches; the
// process-wide count covers any other thread as well.
TEST(Discrete, StepAndSwapNeverAllocate) {
  const RuntimeCoefficients a = discretize(pid_alpha_3(), kT_s, {-10.0, 10.0});
  const RuntimeCoefficients b = discretize(pi2d(), kT_s, {-10.0, 10.0});
  const RuntimeCoefficients c = discretize(pvpf(), kT_s, {-10.0, 10.0});
  RuntimeController block(a);
  double sum = 0.0;
  daemon::rt::AllocCounts here{};
  std::uint64_t process = 0;
  {
    const std::uint64_t process_before = daemon::rt::process_allocations();
    const daemon::rt::ScopedAllocCount scope;
    for (int k = 0; k < 100000; ++k) {
      const double phase = 2.0 * kPi * 100.0 * k * kT_s;
      sum += block.step(1e-3 * std::sin(phase), 1e-3 * std::cos(phase));
      if (k % 20000 == 10000) block.swap_coefficients(k % 40000 == 10000 ? b : c);
      if (k == 50000) block.reset_to_output(0.0, 0.0, 0.0);
      if (k == 70000) block.reset();
    }
    here = scope.counts();
    process = daemon::rt::process_allocations() - process_before;
  }
  EXPECT_EQ(here.allocations, 0U);
  EXPECT_EQ(process, 0U);
  EXPECT_TRUE(std::isfinite(sum));
}

TEST(Discrete, AllocationCounterSeesHeapUse) {
  // Guards the test above against a counter that never counts: both the per-thread and the
  // process-wide count see the object and its buffer.
  daemon::rt::AllocCounts here{};
  std::uint64_t process = 0;
  {
    const std::uint64_t process_before = daemon::rt::process_allocations();
    const daemon::rt::ScopedAllocCount scope;
    std::vector<double>* volatile p = new std::vector<double>(16);  // volatile: not elided
    EXPECT_EQ(p->size(), 16U);
    delete p;
    here = scope.counts();
    process = daemon::rt::process_allocations() - process_before;
  }
  EXPECT_GE(here.allocations, 2U);
  EXPECT_GE(process, 2U);
}

// --- bad input -----------------------------------------------------------------------------

using test::expect_rejected;

TEST(Discrete, DiscretizeRejectsBadInputNamingTheField) {
  const TwoDof ok = pid_alpha_3();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  expect_rejected([&] { (void)discretize(ok, 0.0); }, {"dt_s", "got 0"});
  expect_rejected([&] { (void)discretize(ok, -1e-5); }, {"dt_s", "got -1e-05"});
  expect_rejected([&] { (void)discretize(ok, nan); }, {"dt_s", "nan"});
  expect_rejected([&] { (void)discretize(ok, inf); }, {"dt_s", "inf"});

  const OutputLimits inverted{1.0, -1.0};
  const OutputLimits nan_min{nan, 1.0};
  const OutputLimits nan_max{-1.0, nan};
  expect_rejected([&] { (void)discretize(ok, kT_s, inverted); },
                  {"limits.min (1)", "limits.max (-1)"});
  expect_rejected([&] { (void)discretize(ok, kT_s, nan_min); }, {"limits.min", "NaN"});
  expect_rejected([&] { (void)discretize(ok, kT_s, nan_max); }, {"limits.max", "NaN"});

  const double nyquist_rad_s = kPi / kT_s;
  expect_rejected([&] { (void)discretize(ok, kT_s, {}, nyquist_rad_s); },
                  {"prewarp_rad_s", "Nyquist"});
  expect_rejected([&] { (void)discretize(ok, kT_s, {}, 1.2 * nyquist_rad_s); }, {"prewarp_rad_s"});
  expect_rejected([&] { (void)discretize(ok, kT_s, {}, -1.0); }, {"prewarp_rad_s (-1)"});
  expect_rejected([&] { (void)discretize(ok, kT_s, {}, nan); }, {"prewarp_rad_s (nan)"});

  // s^2 / (s + 1): numerator degree above the denominator's.
  const TransferFunction improper(Polynomial{0.0, 0.0, 1.0}, Polynomial{1.0, 1.0});
  const TwoDof improper_cr{improper, ok.cy};
  const TwoDof improper_cy{ok.cr, improper};
  expect_rejected([&] { (void)discretize(improper_cr, kT_s); },
                  {"controller.cr", "improper", "degree 2", "degree 1"});
  expect_rejected([&] { (void)discretize(improper_cy, kT_s); }, {"controller.cy", "improper"});

  // paper 000 eq (8)'s 1e-4 s dead time belongs to the plant, never to the controller.
  const TwoDof delayed_cr{ok.cr.with_delay(1e-4), ok.cy};
  const TwoDof delayed_cy{ok.cr, ok.cy.with_delay(1e-4)};
  expect_rejected([&] { (void)discretize(delayed_cr, kT_s); }, {"controller.cr", "dead time"});
  expect_rejected([&] { (void)discretize(delayed_cy, kT_s); },
                  {"controller.cy", "dead time", "0.0001"});

  // 1 / (s + 1000)^13: order 13, one above what the runtime holds (12).
  const TransferFunction too_high(
      Polynomial{1.0}, Polynomial::from_roots(std::vector<Complex>(13, Complex(-1000.0))));
  expect_rejected([&] { (void)discretize(TwoDof::one_dof(too_high), kT_s); },
                  {"order 13", "kMaxRuntimeOrder = 12"});
}

TEST(Discrete, ToRuntimeRejectsModelsOfTheWrongShape) {
  const StateSpace continuous = realize(pid_alpha_3());
  expect_rejected([&] { (void)to_runtime(continuous); }, {"continuous", "discretize"});
  const StateSpace one_input = tustin(realize(pid_alpha(pid_alpha_gains(3.0))), kT_s);
  expect_rejected([&] { (void)to_runtime(one_input); }, {"2 inputs", "got 1"});
  StateSpace two_outputs = tustin(continuous, kT_s);
  two_outputs.C = Eigen::MatrixXd::Ones(2, two_outputs.order());
  two_outputs.D = Eigen::MatrixXd::Zero(2, 2);
  expect_rejected([&] { (void)to_runtime(two_outputs); }, {"1 output", "got 2"});
  const StateSpace fine = tustin(continuous, kT_s);
  const OutputLimits inverted{2.0, 1.0};
  expect_rejected([&] { (void)to_runtime(fine, inverted); }, {"limits.min (2)"});
  const RuntimeCoefficients c = discretize(pid_alpha_3(), kT_s);
  expect_rejected([&] { (void)frequency_response(c, 1.0, 2); }, {"in must be 0", "got 2"});
}

// to_runtime copies the discrete model as it is: row-major A, B, and C, D.
TEST(Discrete, ToRuntimeKeepsEveryCoefficient) {
  const StateSpace d = tustin(realize(pi2d()), kT_s);
  const RuntimeCoefficients c = to_runtime(d, {-3.0, 4.0});
  ASSERT_EQ(c.n, d.order());
  const auto n = static_cast<std::size_t>(c.n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto r = static_cast<Eigen::Index>(i);
    for (std::size_t j = 0; j < n; ++j)
      EXPECT_EQ(c.A[i * n + j], d.A(r, static_cast<Eigen::Index>(j)));
    EXPECT_EQ(c.B[2 * i], d.B(r, 0));
    EXPECT_EQ(c.B[2 * i + 1], d.B(r, 1));
    EXPECT_EQ(c.C[i], d.C(0, r));
  }
  EXPECT_EQ(c.D[0], d.D(0, 0));
  EXPECT_EQ(c.D[1], d.D(0, 1));
  EXPECT_EQ(c.dt_s, kT_s);
  EXPECT_EQ(c.limits.min, -3.0);
  EXPECT_EQ(c.limits.max, 4.0);
}

}  // namespace
}  // namespace nanoloop::controllers
