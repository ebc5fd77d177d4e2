// Dead time, exactly: the whole-sample part is a pure shift, the fractional part is the split
// ZOH. Expected values are the continuous responses written in closed form (a double integrator
// and a second-order system under a held input), evaluated at the sample instants.

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "nanoloop/controllers/state_space.hpp"
#include "nanoloop/hal/delayed_lti.hpp"
#include "nanoloop/hal/fsm.hpp"
#include "nanoloop/hal/point_mass.hpp"
#include "nanoloop/hal/sim_backend.hpp"

namespace nanoloop::hal {
namespace {

namespace ctl = nanoloop::controllers;

TEST(SplitDelay, WholeAndFractionalSamples) {
  const DelaySplit fsm = split_delay(1e-4, 1.0 / 50e3);  // paper 000 eq (8) at 50 kHz
  EXPECT_EQ(fsm.whole_samples, 5);
  EXPECT_EQ(fsm.fraction, 0.0);
  const DelaySplit piezo = split_delay(90e-6, 1.0 / 30e3);  // paper 002 tau_fix at 30 kHz
  EXPECT_EQ(piezo.whole_samples, 2);
  EXPECT_NEAR(piezo.fraction, 0.7, 1e-12);
  const DelaySplit paper_ts = split_delay(90e-6, 30e-6);  // at the paper's Ts: 3 samples
  EXPECT_EQ(paper_ts.whole_samples, 3);
  EXPECT_EQ(paper_ts.fraction, 0.0);
  EXPECT_EQ(split_delay(0.0, 1e-4).whole_samples, 0);
  EXPECT_THROW((void)split_delay(-1e-6, 1e-4), std::invalid_argument);
  EXPECT_THROW((void)split_delay(1e-4, 0.0), std::invalid_argument);
}

TEST(DelayedLti, SplitZohInputMatricesAddUpToTheFullSampleZoh) {
  // Gamma0 + Gamma1 = Gamma(T) = int_0^T e^{As} ds B: the two parts of the sample share the input.
  const ctl::StateSpace sys =
      ctl::realize(ctl::SecondOrderPlant{}.transfer_function().without_delay());
  const double T = 1.0 / 50e3;
  const DelayedLti p = DelayedLti::discretize(sys, 3.4 * T, T);
  EXPECT_EQ(p.delay().whole_samples, 3);
  const Eigen::VectorXd full = ctl::zoh(sys, T).B.col(0);
  const Eigen::VectorXd sum = p.gamma0() + p.gamma1();
  EXPECT_LE((sum - full).norm(), 1e-14 * full.norm());
  EXPECT_GT(p.gamma1().norm(), 0.0);
  const DelayedLti q = DelayedLti::discretize(sys, 3.0 * T, T);
  EXPECT_EQ(q.gamma1().norm(), 0.0);  // f = 0: plain ZOH
}

// x(t) = F (t - tau)^2 / (2 m) for t > tau: a double integrator after a step of force F at t = 0.
double mass_step(double t, double tau, double m) {
  const double s = t - tau;
  return s > 0.0 ? s * s / (2.0 * m) : 0.0;
}

void check_mass_step_and_pulse(int d, double f) {
  const double T = 1e-3;
  const double m = 1.5;
  const double tau = (d + f) * T;
  PointMassSpec spec;
  spec.mass_kg = m;
  spec.delay_s = tau;
  PointMass step(spec, T);
  PointMass pulse(spec, T);
  for (int k = 0; k < 40; ++k) {
    const double t = k * T;
    // Nothing arrives before the whole-sample part has passed: exactly zero up to y[d].
    if (k <= d) {
      EXPECT_EQ(step.position(), 0.0) << "k = " << k;
      EXPECT_EQ(pulse.position(), 0.0) << "k = " << k;
    } else {
      EXPECT_GT(step.position(), 0.0) << "k = " << k;
    }
    // Every sample is the continuous response at kT: the fractional part is exact too.
    const double xs = mass_step(t, tau, m);
    EXPECT_NEAR(step.position(), xs, 1e-12 * (xs + 1e-9)) << "step, k = " << k;
    // A one-sample pulse is a step at 0 minus a step at T.
    const double xp = mass_step(t, tau, m) - mass_step(t, tau + T, m);
    EXPECT_NEAR(pulse.position(), xp, 1e-12 * (std::abs(xp) + 1e-9)) << "pulse, k = " << k;
    step.step(1.0);
    pulse.step(k == 0 ? 1.0 : 0.0);
  }
}

TEST(DelayedLti, MassStepAndPulseAppearExactlyAfterTheWholeSamplesAndFollowTheContinuousResponse) {
  check_mass_step_and_pulse(0, 0.0);
  check_mass_step_and_pulse(3, 0.0);
  check_mass_step_and_pulse(0, 0.35);
  check_mass_step_and_pulse(3, 0.35);
  check_mass_step_and_pulse(7, 0.9);
}

// Step response of K w0 / (s^2 + 2 zeta w0 s + w0^2), underdamped.
double second_order_step(double t, double K, double w0, double zeta) {
  if (t <= 0.0) return 0.0;
  const double wd = w0 * std::sqrt(1.0 - zeta * zeta);
  return K / w0 *
         (1.0 - std::exp(-zeta * w0 * t) * (std::cos(wd * t) + zeta * w0 / wd * std::sin(wd * t)));
}

TEST(DelayedLti, FsmImpulseThroughTheBackendAppearsExactlyAfterFiveSamples) {
  // Paper 000 eq (8): T = 1e-4 s = 5 samples at 50 kHz. A one-sample current pulse written at
  // cycle 0 is read back as exactly 0 up to cycle 5 and non-zero from cycle 6 on (5 samples of
  // dead time plus the one sample any held input needs to move a sampled output).
  const double T = 1.0 / 50e3;
  SimBackend b({1, {{"fsm", FsmSpec{}}}, {}}, T);
  b.open();
  std::vector<Sample> in(b.inputs().size());
  std::vector<double> out(b.outputs().size(), 0.0);
  const std::size_t x_in = *find_channel(b.inputs(), "fsm.x.angle");
  const std::size_t x_out = *find_channel(b.outputs(), "fsm.x.current");
  const ctl::SecondOrderPlant p;
  for (int k = 0; k < 30; ++k) {
    ASSERT_TRUE(b.read_inputs(in).ok());
    const double y = in[x_in].value;
    if (k <= 5) {
      EXPECT_EQ(y, 0.0) << "k = " << k;
    } else {
      // The response to a 1 A pulse of width T, delayed by 5 T: s(t - 5T) - s(t - 6T).
      const double expect = second_order_step(k * T - 5 * T, p.K, p.w0_rad_s, p.zeta) -
                            second_order_step(k * T - 6 * T, p.K, p.w0_rad_s, p.zeta);
      EXPECT_NE(y, 0.0) << "k = " << k;
      EXPECT_NEAR(y, expect, 1e-10 * std::abs(expect)) << "k = " << k;
    }
    out[x_out] = k == 0 ? 1.0 : 0.0;
    ASSERT_TRUE(b.write_outputs(out).ok());
  }
}

TEST(DelayedLti, RejectsModelsItCannotRun) {
  ctl::StateSpace sys = ctl::realize(ctl::SecondOrderPlant{}.transfer_function().without_delay());
  EXPECT_THROW((void)DelayedLti::discretize(ctl::zoh(sys, 1e-4), 0.0, 1e-4), std::invalid_argument);
  ctl::StateSpace with_d = sys;
  with_d.D(0, 0) = 1.0;
  EXPECT_THROW((void)DelayedLti::discretize(with_d, 0.0, 1e-4), std::invalid_argument);
}

}  // namespace
}  // namespace nanoloop::hal
