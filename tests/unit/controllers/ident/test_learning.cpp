// Iterative learning control (learning.hpp): the law's fixed point and its convergence factor
// from the frequency-domain analysis, checked against trials run cycle by cycle on paper 002's
// piezo stage with its 2DOF-PI2D loop (the exact discrete plant with hold and dead time).
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <vector>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/ident/learning.hpp"
#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/sampled_loop.hpp"

namespace nanoloop::controllers::ident {
namespace {

constexpr double kPi = std::numbers::pi;
using C = std::complex<double>;

double rms(const std::vector<double>& x) {
  double s = 0.0;
  for (double v : x) s += v * v;
  return std::sqrt(s / static_cast<double>(x.size()));
}

TEST(Learning, ConvergenceFactorIsOneMinusAlphaOnTheModelAndGrowsWithPhaseError) {
  LearningSpec spec{1000, 1e-4, 500.0, 0.5};
  const Response model = [](double w) { return C(2.0, 0.0) / C(1.0, w / 3000.0); };
  const LearningLaw law = design_learning(spec, model);
  const Convergence self = check_convergence(law, model);
  EXPECT_NEAR(self.rho, 0.5, 1e-12);  // |1 - alpha| on Q's flat part; less on the roll-off
  // A true plant with a phase error phi on every line: |1 - alpha e^{-j phi}| =
  // sqrt(1 - 2 alpha cos(phi) + alpha^2); monotonic iff cos(phi) > alpha / 2.
  for (const double phi_deg : {30.0, 70.0, 80.0, 120.0}) {
    const double phi = phi_deg * kPi / 180.0;
    const Response truth = [&](double w) { return model(w) * std::polar(1.0, -phi); };
    const Convergence c = check_convergence(law, truth);
    EXPECT_NEAR(c.rho, std::sqrt(1.0 - 2.0 * 0.5 * std::cos(phi) + 0.25), 1e-12) << phi_deg;
    EXPECT_EQ(c.monotonic(), std::cos(phi) > 0.25) << phi_deg;
  }
}

TEST(Learning, OneStepOnAStaticGainInvertsTheLearnedLinesAndDropsTheRest) {
  // G = 4: L = alpha / 4. A line below the cut-off comes back as alpha e / 4, one above it as 0.
  const int n = 1000;
  const double dt = 1e-4;  // 10 Hz bins
  const LearningLaw law = design_learning({n, dt, 400.0, 1.0}, [](double) { return C(4.0, 0.0); });
  std::vector<double> e(n);
  for (int i = 0; i < n; ++i)
    e[static_cast<std::size_t>(i)] =
        std::sin(2 * kPi * 50.0 * i * dt) + 0.3 * std::cos(2 * kPi * 1200.0 * i * dt);
  const std::vector<double> u = learn(law, {}, e);
  for (int i = 0; i < n; ++i)
    EXPECT_NEAR(u[static_cast<std::size_t>(i)], std::sin(2 * kPi * 50.0 * i * dt) / 4.0, 1e-12)
        << i;
  // u + L e accumulates: a second step with the same error adds the same again.
  const std::vector<double> u2 = learn(law, u, e);
  for (int i = 0; i < n; i += 97)
    EXPECT_NEAR(u2[static_cast<std::size_t>(i)], 2.0 * u[static_cast<std::size_t>(i)], 1e-12);
}

TEST(Learning, AContinuousRunKeepsLearningWhereOneUntilConvergedStops) {
  // G = 4, alpha = 1, a 50 Hz line of the error: each update adds e / 4 to the table. The same
  // error twice (a plateau: not 1 % lower) stops a run until converged (kConverged), then one
  // that rises would stop it too (kRose); a continuous run takes every trial and goes on, its
  // table growing by e / 4 per update, for all its iterations.
  const int n = 1000;
  const double dt = 1e-4;
  const LearningLaw law = design_learning({n, dt, 400.0, 1.0}, [](double) { return C(4.0, 0.0); });
  std::vector<double> e(n);
  for (int i = 0; i < n; ++i) e[static_cast<std::size_t>(i)] = std::sin(2 * kPi * 50.0 * i * dt);
  LearningRun until(law, 10, -10.0, 10.0);
  EXPECT_TRUE(until.observe(e));
  EXPECT_FALSE(until.observe(e));
  EXPECT_EQ(until.end(), LearningEnd::kConverged);
  LearningRun keep(law, 10, -10.0, 10.0, {}, LearningMode::kContinuous);
  for (int j = 0; j < 10; ++j) {
    std::vector<double> ej = e;
    for (double& v : ej) v *= 1.0 + 0.1 * j;  // rising: no undo, no stop
    EXPECT_TRUE(keep.observe(ej)) << j;
  }
  EXPECT_FALSE(keep.observe(e));  // the 10th update's trial: iterations done
  EXPECT_EQ(keep.end(), LearningEnd::kIterationsDone);
  ASSERT_EQ(keep.history().size(), 11U);
  EXPECT_EQ(keep.kept_iteration(), 10U);
  // The table the last trial played: the sum of the first ten errors' e / 4.
  double sum = 0.0;
  for (int j = 0; j < 10; ++j) sum += 1.0 + 0.1 * j;
  for (int i = 0; i < n; i += 37)
    EXPECT_NEAR(keep.kept()[static_cast<std::size_t>(i)],
                sum * e[static_cast<std::size_t>(i)] / 4.0, 1e-12)
        << i;
}

TEST(Learning, BadSpecsAndModelsAreRefusedNamingTheField) {
  auto msg = [](const LearningSpec& s) {
    try {
      (void)design_learning(s, [](double) { return C(1.0, 0.0); });
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_NE(msg({2, 1e-4, 100.0, 1.0}).find("period_samples = 2"), std::string::npos);
  EXPECT_NE(msg({1000, 1e-4, 6000.0, 1.0}).find("cutoff-hz = 6000"), std::string::npos);
  EXPECT_NE(msg({1000, 1e-4, 5.0, 1.0}).find("below the period's first harmonic (10 Hz)"),
            std::string::npos);
  EXPECT_NE(msg({1000, 1e-4, 100.0, 1.5}).find("gain = 1.5"), std::string::npos);
  try {
    (void)design_learning({1000, 1e-4, 100.0, 1.0},
                          [](double w) { return w > 400.0 ? C(0.0, 0.0) : C(1.0, 0.0); });
    ADD_FAILURE() << "a model that is zero on a learned line was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("finite and non-zero"), std::string::npos) << e.what();
  }
}

// Paper 002's stage (eq 15, four modes, in m/V) and its PI2D design at R = 0.85 w1, 30 kHz, with
// the simulator's 90 us dead time (the hold's T/2 is in the exact discrete plant).
struct PiezoLoop {
  Pi2dDesign design;
  RuntimeCoefficients coeffs;
  SampledLoop loop;
  static PiezoLoop make() {
    Pi2dSpec s;
    s.modes = {{51.2, 99.0, 2.025e7},
               {0.05, 7.76, 6.026e7},
               {0.3125, 13.01, 6.61e7},
               {0.6125, 15.86, 9.83e7}};
    s.delay_s = 106.667e-6;
    s.radius_ratio = 0.85;
    Pi2dDesign d = design_pi2d(s);
    RuntimeCoefficients c = discretize(d.two_dof(), 1.0 / 30000.0);
    SampledLoop l(d.plant.with_delay(90e-6), c);
    return {std::move(d), c, std::move(l)};
  }
};

// Trials of the loop cycle by cycle: `periods` periods of r with the table u added to the
// controller's output; returns the error of the last period. The state carries over from trial
// to trial, as in the daemon, where a new table is swapped in at a period boundary.
class Trials {
 public:
  explicit Trials(const PiezoLoop& p) : ctl_(p.coeffs), plant_(p.loop.plant_discrete()) {
    x_ = Eigen::VectorXd::Zero(plant_.order());
  }
  std::vector<double> run(const std::vector<double>& r, const std::vector<double>& u, int periods) {
    std::vector<double> e(r.size());
    for (int p = 0; p < periods; ++p)
      for (std::size_t k = 0; k < r.size(); ++k) {
        const double y = (plant_.C * x_)(0);
        e[k] = r[k] - y;
        const double out = ctl_.step(r[k], y) + (u.empty() ? 0.0 : u[k]);
        x_ = plant_.A * x_ + plant_.B.col(0) * out;
      }
    return e;
  }

 private:
  RuntimeController ctl_;
  StateSpace plant_;
  Eigen::VectorXd x_;
};

TEST(Learning, ThePiezoScanConvergesMonotonicallyToTheLawsFixedPoint) {
  // The 35 Hz +-10 um triangle of paper 002's tracking experiment, N = 857 samples at 30 kHz
  // (35.006 Hz). Learned below 1 kHz (under mode 2 at 1235 Hz), alpha = 0.5.
  const PiezoLoop p = PiezoLoop::make();
  const int n = 857;
  const double dt = 1.0 / 30000.0;
  std::vector<double> r(n);
  for (int k = 0; k < n; ++k) {
    const double ph = static_cast<double>(k) / n;
    r[static_cast<std::size_t>(k)] = 10e-6 * (ph < 0.5 ? 4.0 * ph - 1.0 : 3.0 - 4.0 * ph);
  }
  const Response g = [&](double w) { return p.loop.P(w) * p.loop.S(w); };
  const LearningLaw law = design_learning({n, dt, 1000.0, 0.5}, g);
  const Convergence c = check_convergence(law, g);
  ASSERT_TRUE(c.monotonic());
  EXPECT_NEAR(c.rho, 0.5, 1e-9);

  Trials t(p);
  std::vector<double> u;
  const std::vector<double> e0 = t.run(r, u, 4);  // feedback alone, in steady state
  // The fixed point per bin: e* = e0 (1 - Q) / (1 - Q + Q alpha) (from u* = Q (u* + L e*),
  // e* = e0 - G u*, L = alpha / G): zero where Q = 1, e0 where Q = 0.
  std::vector<double> e_star;
  {
    const std::size_t bins = law.q.size();
    std::vector<C> ek(bins);
    for (std::size_t k = 0; k < bins; ++k) {
      C s = 0.0;
      for (int i = 0; i < n; ++i)
        s += e0[static_cast<std::size_t>(i)] *
             std::polar(1.0, -2 * kPi * static_cast<double>(k) * i / n);
      const double q = law.q[k];
      ek[k] = s * (1.0 - q) / (1.0 - q + q * 0.5);
    }
    e_star.assign(n, 0.0);
    for (int i = 0; i < n; ++i) {
      double v = ek[0].real();
      for (std::size_t k = 1; k < bins; ++k)
        v += 2.0 * (ek[k] * std::polar(1.0, 2 * kPi * static_cast<double>(k) * i / n)).real();
      e_star[static_cast<std::size_t>(i)] = v / n;  // n odd: no Nyquist bin
    }
  }
  double last = rms(e0);
  std::vector<double> e = e0;
  for (int j = 0; j < 14; ++j) {
    u = learn(law, u, e);
    e = t.run(r, u, 3);
    // Monotonic, down to the level at which a trial is not in steady state: modes 2-4 (zeta
    // 5e-4 .. 8e-4, time constants 1 / (zeta w) of 0.13 .. 0.26 s, 5-9 periods) ring after each
    // swap of the table, and a 3-period trial sees that as ~1 % of the fixed point's error.
    if (rms(e) > 1.03 * rms(e_star)) {
      EXPECT_LE(rms(e), last * (1.0 + 1e-9)) << "iteration " << j + 1;
    }
    last = rms(e);
  }
  // 0.5^14 of the learned part is left: the error is the fixed point's, what lies above 1 kHz
  // (16.8 nm of feedback alone's 365 nm).
  EXPECT_NEAR(rms(e), rms(e_star), 0.03 * rms(e_star));
  EXPECT_LT(rms(e), rms(e0) / 10.0) << "feedback alone " << rms(e0) << ", learned " << rms(e);
}

TEST(Learning, AModelWithoutTheDelayFailsTheCheckBeforeLearningStarts) {
  // The same loop, modelled without its 90 us dead time, learned up to 3 kHz: the phase error
  // 360 f 90e-6 deg exceeds acos(alpha / 2) = 75.5 deg above 2.3 kHz.
  const PiezoLoop p = PiezoLoop::make();
  const SampledLoop wrong(p.design.plant.without_delay(), p.coeffs);
  const Response g_true = [&](double w) { return p.loop.P(w) * p.loop.S(w); };
  const Response g_model = [&](double w) { return wrong.P(w) * wrong.S(w); };
  const LearningLaw law = design_learning({857, 1.0 / 30000.0, 3000.0, 0.5}, g_model);
  const Convergence c = check_convergence(law, g_true);
  EXPECT_FALSE(c.monotonic()) << c.rho;
  EXPECT_GT(c.worst_hz, 1000.0);
  // Learned only below 500 Hz the same model passes (phase error < 16 deg there... plus the
  // closed loop's sensitivity to it).
  const LearningLaw low = design_learning({857, 1.0 / 30000.0, 500.0, 0.5}, g_model);
  EXPECT_TRUE(check_convergence(low, g_true).monotonic());
}

}  // namespace
}  // namespace nanoloop::controllers::ident
