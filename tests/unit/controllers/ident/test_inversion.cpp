// Model-inversion feedforward (inversion.hpp) against analysis: the inverse of the model's own
// simulated response returns the input; the table ends at amplitude / P(0); with the table added
// to the controller's output, paper 002's PI2D loop on its own model follows a smooth step to
// within what Q leaves (eq (1): the 2DOF part Cy - Cr = c2 cancelled as well), and a model 20 %
// high leaves S (1 - P / P_m) r = 1/6 of the 1-DOF error. Simulated cycle by cycle on the exact
// discrete plant (hold, dead time, one-cycle delay), not on the frequency response the table
// comes from.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <optional>
#include <vector>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/ident/inversion.hpp"
#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/sampled_loop.hpp"

namespace nanoloop::controllers::ident {
namespace {

double rms(const std::vector<double>& x) {
  double s = 0.0;
  for (double v : x) s += v * v;
  return std::sqrt(s / static_cast<double>(x.size()));
}
double max_abs(const std::vector<double>& x) {
  double m = 0.0;
  for (double v : x) m = std::max(m, std::abs(v));
  return m;
}

// The smooth step of daemon/core trajectory.hpp: A (10 s^3 - 15 s^4 + 6 s^5), s = t / T.
std::vector<double> smooth_step(double a, double time_s, double dt, std::size_t samples) {
  std::vector<double> r(samples);
  for (std::size_t k = 0; k < samples; ++k) {
    const double s = std::min(1.0, static_cast<double>(k) * dt / time_s);
    r[k] = a * s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
  }
  return r;
}

// A loop with no feedback (u = 0 + ff): the model's P alone.
RuntimeCoefficients open_loop(double dt) {
  RuntimeCoefficients c;
  c.n = 0;
  c.dt_s = dt;
  return c;
}

// y = P u on the exact discrete plant, u held at its last value after the table.
std::vector<double> simulate_plant(const StateSpace& p, const std::vector<double>& u,
                                   std::size_t samples) {
  Eigen::VectorXd x = Eigen::VectorXd::Zero(p.order());
  std::vector<double> y(samples);
  for (std::size_t k = 0; k < samples; ++k) {
    y[k] = (p.C * x)(0);
    x = p.A * x + p.B.col(0) * u[std::min(k, u.size() - 1)];
  }
  return y;
}

// The FSM of paper 000: K w0^2 / (s^2 + 2 zeta w0 s + w0^2) e^{-s Td}, at 10 kHz.
const double kK = 12.45, kW0 = 130.1, kZeta = 0.06, kTd = 1e-4, kDt = 1e-4;
TransferFunction fsm() {
  return {Polynomial{kK * kW0 * kW0}, Polynomial{kW0 * kW0, 2 * kZeta * kW0, 1.0}, kTd};
}

TEST(Inversion, TheInverseOfTheModelsOwnResponseReturnsTheInput) {
  // u: a smooth step of 0.1 (band-limited far below f_c); y = P u simulated until it rests
  // (zeta w0 = 7.8 /s: 2.5 s are 20 time constants); the inverse of y is u again.
  const SampledLoop loop(fsm(), open_loop(kDt));
  const std::size_t n = 25000;
  const std::vector<double> u = smooth_step(0.1, 0.02, kDt, n);
  const std::vector<double> y = simulate_plant(loop.plant_discrete(), u, n);
  const LoopInverse li = loop_inverse(loop, open_loop(kDt), kK);
  EXPECT_NEAR(li.f0, 1.0 / kK, 1e-12);
  const InversionTable t = invert_move({kDt, 2000.0}, y, li.f, li.f0);
  ASSERT_GE(t.table.size(), n);
  double worst = 0.0;
  for (std::size_t k = 0; k < n; ++k) worst = std::max(worst, std::abs(t.table[k] - u[k]));
  EXPECT_LT(worst, 1e-6 * 0.1);
  // Nothing was asked before the input started: y's first samples are the delay's zeros.
  EXPECT_LT(t.preview_peak, 1e-6 * 0.1);
}

TEST(Inversion, TheTableEndsAtTheAmplitudeOverTheDcGainAndTheModelFollowsTheReference) {
  const SampledLoop loop(fsm(), open_loop(kDt));
  const double a = 2e-3;      // rad
  const std::size_t n = 201;  // the 20 ms move, to its first sample at rest
  const std::vector<double> r = smooth_step(a, 0.02, kDt, n);
  const LoopInverse li = loop_inverse(loop, open_loop(kDt), kK);
  const InversionTable t = invert_move({kDt, 2000.0}, r, li.f, li.f0);
  EXPECT_DOUBLE_EQ(t.final_value, a / kK);
  EXPECT_NEAR(t.table.back(), a / kK, 1e-6 * t.peak);
  // The continuous inverse's peak: (r'' + 2 zeta w0 r' + w0^2 r) / (K w0^2) is at least the
  // final value plus r'''s share; and the table is bounded by it (Q only removes).
  EXPECT_GT(t.peak, a / kK);
  // Open loop, the model driven by the table alone follows r: y = r up to Q and the preview
  // of the start.
  const std::size_t total = 5000;
  const std::vector<double> y = simulate_plant(loop.plant_discrete(), t.table, total);
  std::vector<double> e(total);
  for (std::size_t k = 0; k < total; ++k) e[k] = smooth_step(a, 0.02, kDt, total)[k] - y[k];
  // What is lost is what (2) asks for before sample 0: Q's zero-phase smear of the smooth
  // step's jump in jerk (60 A / T^3 at t = 0) through the inverse's r'' / (K w0^2) term, about
  // 0.07 A/s over Q's width of 1 / f_c: a few 1e-6 against the table's 1.6e-4. Open loop, with
  // nothing to damp the zeta = 0.06 mode it excites, that stays below 0.1 % of the move.
  EXPECT_LT(t.preview_peak, 0.05 * t.peak);
  EXPECT_LT(max_abs(e), 1e-3 * a);
}

// Paper 002's stage and PI2D design (as in test_learning), 30 kHz, 90 us dead time.
struct PiezoLoop {
  Pi2dDesign design;
  RuntimeCoefficients coeffs;
  TransferFunction plant;
  static PiezoLoop make(double gain = 1.0) {
    Pi2dSpec s;
    s.modes = {{51.2, 99.0, 2.025e7},
               {0.05, 7.76, 6.026e7},
               {0.3125, 13.01, 6.61e7},
               {0.6125, 15.86, 9.83e7}};
    s.delay_s = 106.667e-6;
    s.radius_ratio = 0.85;
    Pi2dDesign d = design_pi2d(s);
    RuntimeCoefficients c = discretize(d.two_dof(), 1.0 / 30000.0);
    TransferFunction p = gain * d.plant.with_delay(90e-6);
    return {std::move(d), c, p.with_delay(90e-6)};
  }
};

// The closed loop, cycle by cycle: u = C(r, y) + ff[k] (held after the table).
std::vector<double> closed_loop_error(const PiezoLoop& p, const std::vector<double>& r,
                                      const std::vector<double>& ff, double* last_u = nullptr) {
  const SampledLoop loop(p.plant, p.coeffs);
  const StateSpace& plant = loop.plant_discrete();
  RuntimeController ctl(p.coeffs);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(plant.order());
  std::vector<double> e(r.size());
  double u = 0.0;
  for (std::size_t k = 0; k < r.size(); ++k) {
    const double y = (plant.C * x)(0);
    e[k] = r[k] - y;
    u = ctl.step(r[k], y) + (ff.empty() ? 0.0 : ff[std::min(k, ff.size() - 1)]);
    x = plant.A * x + plant.B.col(0) * u;
  }
  if (last_u != nullptr) *last_u = u;
  return e;
}

TEST(Inversion, WithTheTableThePi2dLoopFollowsASmoothStepOnItsModel) {
  const PiezoLoop p = PiezoLoop::make();
  const double dt = 1.0 / 30000.0, a = 5e-6;
  const std::size_t n = 9000;  // 0.3 s: the 10 ms move and the loop's settling
  const std::vector<double> r = smooth_step(a, 0.01, dt, n);
  const SampledLoop loop(p.plant, p.coeffs);
  const double dc = p.plant.dc_gain();
  EXPECT_NEAR(dc, 51.2 / 2.025e7 + 0.05 / 6.026e7 + 0.3125 / 6.61e7 + 0.6125 / 9.83e7, 1e-15);
  const LoopInverse li = loop_inverse(loop, p.coeffs, dc);
  // Cy - Cr = c2 (paper 002 eq 5): at DC N20 / D20 (Tustin keeps DC).
  const Pi2dCoefficients& k = p.design.coefficients;
  EXPECT_NEAR(li.cy_minus_cr_dc, k.N20 / k.D20, 1e-6 * std::abs(k.N20 / k.D20));
  const InversionTable t = invert_move({dt, 1000.0}, smooth_step(a, 0.01, dt, 301), li.f, li.f0);
  EXPECT_NEAR(t.table.back(), a * (1.0 / dc + k.N20 / k.D20), 1e-6 * t.peak);
  const std::vector<double> e0 = closed_loop_error(p, r, {});
  double u_end = 0.0;
  const std::vector<double> e = closed_loop_error(p, r, t.table, &u_end);
  // Feedback alone leaves tens of nm; with the table only what Q and the lost preview leave.
  EXPECT_GT(rms(e0), 10e-9);
  EXPECT_LT(rms(e), 0.01 * rms(e0)) << rms(e) << " vs " << rms(e0);
  // The plant's input at rest is A / P(0), the table's part and the controller's together.
  EXPECT_NEAR(u_end, a / dc, 1e-4 * a / dc);
}

TEST(Inversion, AModelTwentyPercentHighLeavesOneSixthOfTheOneDofError) {
  // e = S (1 - P / P_m) r on Q's flat part (inversion.hpp): P_m = 1.2 P gives 1/6 of feedback
  // alone's S r when Cr = Cy. The FSM with a proportional loop: 0.05 A/rad, L(0) = 0.62, |L| = 1
  // at 1.27 w0 with about 12 deg of phase margin (stable, lightly damped: S is far from 0).
  RuntimeCoefficients c = discretize(TwoDof::one_dof(TransferFunction::gain(0.05)), kDt);
  const SampledLoop truth(fsm(), c);
  const TransferFunction model = 1.2 * fsm().with_delay(kTd);
  const SampledLoop m(model.with_delay(kTd), c);
  const double a = 1e-3;
  const std::vector<double> r = smooth_step(a, 0.05, kDt, 8000);
  const LoopInverse li = loop_inverse(m, c, 1.2 * kK);
  const InversionTable t = invert_move({kDt, 2000.0}, smooth_step(a, 0.05, kDt, 501), li.f, li.f0);
  const StateSpace& plant = truth.plant_discrete();
  const auto run = [&](const std::vector<double>& ff) {
    RuntimeController ctl(c);
    Eigen::VectorXd x = Eigen::VectorXd::Zero(plant.order());
    std::vector<double> e(r.size());
    for (std::size_t k = 0; k < r.size(); ++k) {
      const double y = (plant.C * x)(0);
      e[k] = r[k] - y;
      const double u = ctl.step(r[k], y) + (ff.empty() ? 0.0 : ff[std::min(k, ff.size() - 1)]);
      x = plant.A * x + plant.B.col(0) * u;
    }
    return e;
  };
  const std::vector<double> e0 = run({}), e = run(t.table);
  std::vector<double> predicted(e0.size());
  for (std::size_t k = 0; k < e0.size(); ++k) predicted[k] = e0[k] / 6.0;
  EXPECT_NEAR(rms(e), rms(predicted), 0.01 * rms(predicted));
}

TEST(Inversion, BadInputIsRefusedNamingTheField) {
  const Response one = [](double) { return std::complex<double>(1.0, 0.0); };
  const std::vector<double> r{0.0, 1.0};
  try {
    (void)invert_move({1e-4, 6000.0}, r, one, 1.0);
    ADD_FAILURE() << "a cut-off above Nyquist was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("cutoff-hz = 6000"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("5000"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)invert_move({1e-4, 1000.0}, {}, one, 1.0), std::invalid_argument);
  const Response inf = [](double) { return std::complex<double>(INFINITY, 0.0); };
  EXPECT_THROW((void)invert_move({1e-4, 1000.0}, r, inf, 1.0), std::invalid_argument);
  const SampledLoop loop(fsm(), open_loop(kDt));
  EXPECT_THROW((void)loop_inverse(loop, open_loop(kDt), 0.0), std::invalid_argument);
}

// ---- periodic trajectories: invert_period (inversion.hpp (3), (4)) ----

// One period of A sin(2 pi m k / N) + B cos(2 pi h k / N) + c: harmonics m and h of the period.
std::vector<double> periodic_reference(std::size_t n, double a, std::size_t m, double b,
                                       std::size_t h, double c) {
  std::vector<double> r(n);
  for (std::size_t k = 0; k < n; ++k) {
    const double ph = 2.0 * std::numbers::pi * static_cast<double>(k) / static_cast<double>(n);
    r[k] =
        a * std::sin(static_cast<double>(m) * ph) + b * std::cos(static_cast<double>(h) * ph) + c;
  }
  return r;
}

TEST(InversionPeriodic, ASineGivesTheTableAmplitudeTimesFWithItsPhase) {
  // r = A sin(w t), w on bin 3 of N = 300 at 10 kHz (100 Hz): the table is the steady-state
  // response of F to it, A |F(w)| sin(w t + arg F(w)), exact on a bin (the DFT of one period).
  const SampledLoop loop(fsm(), open_loop(kDt));
  const LoopInverse li = loop_inverse(loop, open_loop(kDt), kK);
  EXPECT_FALSE(li.integral_action);
  const std::size_t n = 300;
  const double a = 1e-3, w = 2.0 * std::numbers::pi * 100.0;
  const PeriodicInversionTable t =
      invert_period({kDt, 2000.0}, periodic_reference(n, a, 3, 0.0, 1, 0.0), li.f, periodic_dc(li));
  ASSERT_EQ(t.table.size(), n);
  EXPECT_DOUBLE_EQ(t.bin_hz, 1.0 / (static_cast<double>(n) * kDt));
  const std::complex<double> fw = li.f(w);
  const double peak = a * std::abs(fw);
  for (std::size_t k = 0; k < n; ++k)
    ASSERT_NEAR(t.table[k], peak * std::sin(w * static_cast<double>(k) * kDt + std::arg(fw)),
                1e-9 * peak)
        << k;
  EXPECT_NEAR(t.peak, peak, 1e-3 * peak);  // the sampled sine's largest sample
  EXPECT_NEAR(t.mean, 0.0, 1e-12 * peak);
}

TEST(InversionPeriodic, QPassesBelowPointEightFcHalvesAtPointNineAndStopsAtFc) {
  const SampledLoop loop(fsm(), open_loop(kDt));
  const LoopInverse li = loop_inverse(loop, open_loop(kDt), kK);
  const std::size_t n = 1000;  // bins of 10 Hz; f_c = 500 Hz: 450 Hz is bin 45, Q = 1/2
  const double a = 1e-3;
  const auto amplitude_of = [&](std::size_t m) {  // of line m in the table: 2/N |sum ff e^-j..|
    const PeriodicInversionTable t =
        invert_period({kDt, 500.0}, periodic_reference(n, a, m, 0.0, 1, 0.0), li.f, li.f0);
    std::complex<double> sum = 0.0;
    for (std::size_t k = 0; k < n; ++k)
      sum += t.table[k] * std::polar(1.0, -2.0 * std::numbers::pi * static_cast<double>(m * k) /
                                              static_cast<double>(n));
    return 2.0 * std::abs(sum) / static_cast<double>(n);
  };
  const double f400 = a * std::abs(li.f(2.0 * std::numbers::pi * 400.0));
  const double f450 = a * std::abs(li.f(2.0 * std::numbers::pi * 450.0));
  // raised cosine: 0.5 (1 + cos(pi (450 - 400) / (500 - 400))) = 0.5
  EXPECT_NEAR(amplitude_of(40), f400, 1e-9 * f400);
  EXPECT_NEAR(amplitude_of(45), 0.5 * f450, 1e-9 * f450);
  EXPECT_LT(amplitude_of(50), 1e-12 * f450);
  EXPECT_LT(amplitude_of(70), 1e-12 * f450);
}

TEST(InversionPeriodic, TheModelsPeriodicResponseToTheTableIsTheReferenceBelowFc) {
  // r: 40 and 120 Hz and a mean of 0.5 mrad, all below 0.8 f_c; the FSM alone (no feedback, no
  // integral action: DC by (4), F(1) = 1/K) driven by the table repeated for 4 s (zeta w0 = 7.8
  // /s: 31 time constants) follows r in its last period.
  const SampledLoop loop(fsm(), open_loop(kDt));
  const LoopInverse li = loop_inverse(loop, open_loop(kDt), kK);
  const std::size_t n = 500;  // 20 Hz
  const std::vector<double> r = periodic_reference(n, 1e-3, 2, 0.4e-3, 6, 0.5e-3);
  const PeriodicInversionTable t = invert_period({kDt, 2000.0}, r, li.f, periodic_dc(li));
  EXPECT_NEAR(t.mean, 0.5e-3 / kK, 1e-12);
  const std::size_t periods = 80;
  std::vector<double> u(n * periods);
  for (std::size_t k = 0; k < u.size(); ++k) u[k] = t.table[k % n];
  const std::vector<double> y = simulate_plant(loop.plant_discrete(), u, u.size());
  double worst = 0.0;
  for (std::size_t k = 0; k < n; ++k)
    worst = std::max(worst, std::abs(y[(periods - 1) * n + k] - r[k]));
  EXPECT_LT(worst, 1e-9 * 1e-3);
}

TEST(InversionPeriodic, ThePi2dLoopWithIntegralActionFollowsACircleComponentWithAZeroMeanTable) {
  // The y axis of a 100 Hz circle of 5 um: R (1 - cos w t), mean R. PI2D has integral action,
  // so the table is zero-mean ((3): the integrator holds the mean) and the closed loop on its
  // own model follows r in steady state to what Q leaves (nothing: one line at 100 Hz).
  const PiezoLoop p = PiezoLoop::make();
  const double dt = 1.0 / 30000.0, radius = 5e-6;
  const SampledLoop loop(p.plant, p.coeffs);
  const LoopInverse li = loop_inverse(loop, p.coeffs, p.plant.dc_gain());
  EXPECT_TRUE(li.integral_action);
  const std::size_t n = 300;
  const std::vector<double> period = periodic_reference(n, 0.0, 1, -radius, 1, radius);
  const PeriodicInversionTable t = invert_period({dt, 1000.0}, period, li.f, periodic_dc(li));
  EXPECT_NEAR(t.mean, 0.0, 1e-12 * t.peak);
  // 4 s: the start excites the fourth mode (1.58 kHz, zeta 8e-4: 7.9 /s), which the loop barely
  // damps; 4 s are 30 of its time constants.
  const std::size_t periods = 400;
  std::vector<double> r(n * periods), ff(n * periods);
  for (std::size_t k = 0; k < r.size(); ++k) {
    r[k] = period[k % n];
    ff[k] = t.table[k % n];
  }
  const std::vector<double> e0 = closed_loop_error(p, r, {});
  const std::vector<double> e = closed_loop_error(p, r, ff);
  const std::vector<double> last0(e0.end() - static_cast<long>(n), e0.end());
  const std::vector<double> last(e.end() - static_cast<long>(n), e.end());
  EXPECT_GT(rms(last0), 10e-9);
  double mean = 0.0;
  for (double v : last) mean += v / static_cast<double>(n);
  EXPECT_LT(rms(last), 1e-3 * rms(last0)) << rms(last) << " vs " << rms(last0) << " mean " << mean;
}

TEST(InversionPeriodic, WithoutIntegralActionTheMeanIsInTheTableAndTheMeanErrorIsZero) {
  // The proportional FSM loop (0.05 A/rad, no integral action): (4) FF(0) = F(1) R(0), F(1) =
  // 1/K (one-DOF), and the closed loop's steady state has zero mean error; a zero-mean table
  // would leave S(1) R(0) = R(0) / (1 + 0.05 K).
  RuntimeCoefficients c = discretize(TwoDof::one_dof(TransferFunction::gain(0.05)), kDt);
  const SampledLoop loop(fsm(), c);
  const LoopInverse li = loop_inverse(loop, c, kK);
  EXPECT_FALSE(li.integral_action);
  ASSERT_TRUE(periodic_dc(li).has_value());
  EXPECT_NEAR(*periodic_dc(li), 1.0 / kK, 1e-9);
  const std::size_t n = 400;  // 25 Hz
  const std::vector<double> period = periodic_reference(n, 1e-3, 1, 0.0, 1, 1e-3);
  const PeriodicInversionTable t = invert_period({kDt, 2000.0}, period, li.f, periodic_dc(li));
  EXPECT_NEAR(t.mean, 1e-3 / kK, 1e-12);
  const StateSpace& plant = loop.plant_discrete();
  RuntimeController ctl(c);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(plant.order());
  const std::size_t periods = 150;  // 6 s: the loop's slowest pole settles
  double mean_e = 0.0, worst = 0.0;
  for (std::size_t k = 0; k < n * periods; ++k) {
    const double y = (plant.C * x)(0);
    const double rk = period[k % n];
    if (k >= n * (periods - 1)) {
      mean_e += (rk - y) / static_cast<double>(n);
      worst = std::max(worst, std::abs(rk - y));
    }
    x = plant.A * x + plant.B.col(0) * (ctl.step(rk, y) + t.table[k % n]);
  }
  EXPECT_LT(std::abs(mean_e), 1e-9 * 1e-3);
  EXPECT_LT(worst, 1e-9 * 1e-3);
}

TEST(InversionPeriodic, BadInputIsRefusedNamingTheValue) {
  const Response one = [](double) { return std::complex<double>(1.0, 0.0); };
  const auto message = [&](const std::vector<double>& r, std::optional<double> f0,
                           double fc = 1000.0) {
    try {
      (void)invert_period({1e-4, fc}, r, one, f0);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(message({0.0, 1.0, 0.0}, 1.0).find("3 samples: must be 4 to"), std::string::npos);
  EXPECT_NE(message({0.0, 1.0, NAN, 0.0}, 1.0).find("reference sample 2 is nan"),
            std::string::npos);
  EXPECT_NE(message({0.0, 1.0, 0.0, 1.0}, NAN).find("F(0) = nan"), std::string::npos);
  EXPECT_NE(message({0.0, 1.0, 0.0, 1.0}, 1.0, 6000.0).find("cutoff-hz = 6000"), std::string::npos);
  const Response inf = [](double) { return std::complex<double>(INFINITY, 0.0); };
  // A line at 2500 Hz (bin 2 of 8 at 10 kHz), inverted below a 5000 Hz cut-off.
  EXPECT_THROW(
      (void)invert_period({1e-4, 5000.0},
                          std::vector<double>{0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 0.0, -1.0}, inf, 1.0),
      std::invalid_argument);
}

}  // namespace
}  // namespace nanoloop::controllers::ident
