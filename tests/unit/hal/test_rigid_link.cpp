// The 1-DOF link of paper 001 section V (J = 0.002 kg m^2) with Coulomb and viscous friction.
// Expected values are the closed-form solutions of J w' = tau - b w - Fc sgn(w) for a held
// torque, at the sample instants.

#include <gtest/gtest.h>

#include <cmath>

#include "nanoloop/controllers/state_space.hpp"
#include "nanoloop/hal/delayed_lti.hpp"
#include "nanoloop/hal/rigid_link.hpp"

namespace nanoloop::hal {
namespace {

constexpr double kT = 1e-4;  // 10 kHz
constexpr double kJ = 0.002;

RigidLinkSpec link(double b, double Fc, double Fs) {
  RigidLinkSpec s;
  s.J_kg_m2 = kJ;
  s.viscous_n_m_s = b;
  s.coulomb_n_m = Fc;
  s.static_n_m = Fs;
  return s;
}

TEST(RigidLink, TorqueBelowTheCoulombLevelLeavesTheLinkExactlyAtRest) {
  for (const double tau : {0.9 * 5e-3, -0.9 * 5e-3, 5e-3, 0.0}) {
    RigidLink l(link(1e-3, 5e-3, 5e-3), kT);
    for (int k = 0; k < 20000; ++k) {
      l.step(tau);
      ASSERT_EQ(l.velocity(), 0.0) << "tau = " << tau << ", k = " << k;
      ASSERT_EQ(l.angle(), 0.0) << "tau = " << tau << ", k = " << k;
    }
  }
}

TEST(RigidLink, TorqueAboveTheCoulombLevelAcceleratesAtTheNetTorqueOverJ) {
  // b = 0: w = (tau - Fc) t / J, theta = (tau - Fc) t^2 / (2 J), in both directions.
  const double Fc = 5e-3;
  for (const double tau : {3.0 * Fc, -3.0 * Fc, 1.01 * Fc}) {
    RigidLink l(link(0.0, Fc, Fc), kT);
    const double net = tau - (tau > 0 ? Fc : -Fc);
    for (int k = 1; k <= 5000; ++k) {
      l.step(tau);
      const double t = k * kT;
      ASSERT_NEAR(l.velocity(), net * t / kJ, 1e-12 * std::abs(net * t / kJ)) << "k = " << k;
      ASSERT_NEAR(l.angle(), net * t * t / (2 * kJ), 1e-12 * std::abs(net * t * t / kJ))
          << "k = " << k;
    }
  }
}

TEST(RigidLink, WithViscousFrictionTheVelocityApproachesNetTorqueOverB) {
  // w(t) = (tau - Fc)/b (1 - e^{-b t / J}),  theta(t) = (tau - Fc)/b (t - J/b (1 - e^{-b t / J})).
  const double b = 1e-3;
  const double Fc = 5e-3;
  const double tau = 0.02;
  RigidLink l(link(b, Fc, Fc), kT);
  const double w_inf = (tau - Fc) / b;
  for (int k = 1; k <= 50000; ++k) {  // 5 s = 1.25 time constants J/b = 4 s
    l.step(tau);
    const double t = k * kT;
    const double e = -std::expm1(-b * t / kJ);
    ASSERT_NEAR(l.velocity(), w_inf * e, 1e-10 * w_inf * e) << "k = " << k;
    const double theta = w_inf * (t - kJ / b * e);
    ASSERT_NEAR(l.angle(), theta, 1e-9 * theta) << "k = " << k;
  }
}

TEST(RigidLink, StictionHoldsUpToTheStaticLevelThenSlidesAgainstCoulomb) {
  const double Fc = 5e-3;
  const double Fs = 2.0 * Fc;
  {
    RigidLink l(link(0.0, Fc, Fs), kT);
    for (int k = 0; k < 1000; ++k) l.step(1.5 * Fc);  // above Fc, below Fs: stuck
    EXPECT_EQ(l.velocity(), 0.0);
    EXPECT_EQ(l.angle(), 0.0);
  }
  {
    RigidLink l(link(0.0, Fc, Fs), kT);
    const double tau = 2.5 * Fc;  // breaks away; then only Fc opposes
    for (int k = 0; k < 1000; ++k) l.step(tau);
    const double t = 1000 * kT;
    EXPECT_NEAR(l.velocity(), (tau - Fc) * t / kJ, 1e-12);
  }
}

TEST(RigidLink, ASlidingLinkStopsExactlyWhereCoulombFrictionSaysAndStaysThere) {
  // Spin up with tau1 for n1 samples (b = 0), then no torque: it decelerates at Fc / J, stops
  // after J w1 / Fc and has travelled a further J w1^2 / (2 Fc); no creeping, no chatter.
  const double Fc = 5e-3;
  const double tau1 = 0.05;
  const int n1 = 100;
  RigidLink l(link(0.0, Fc, Fc), kT);
  for (int k = 0; k < n1; ++k) l.step(tau1);
  const double t1 = n1 * kT;
  const double w1 = (tau1 - Fc) * t1 / kJ;
  const double th1 = (tau1 - Fc) * t1 * t1 / (2 * kJ);
  const double t_stop = kJ * w1 / Fc;  // 0.09 s: 900 samples
  const double th_stop = th1 + kJ * w1 * w1 / (2 * Fc);
  for (int k = 1; k <= 3000; ++k) {
    l.step(0.0);
    const double t = k * kT;
    if (t < t_stop - kT / 2) {
      ASSERT_NEAR(l.velocity(), w1 - Fc * t / kJ, 1e-11) << "k = " << k;
    } else if (t > t_stop + kT / 2) {
      ASSERT_EQ(l.velocity(), 0.0) << "k = " << k;
      ASSERT_NEAR(l.angle(), th_stop, 1e-12) << "k = " << k;
    }
  }
}

TEST(RigidLink, ATorqueAgainstTheMotionStopsThenReversesTheLink) {
  // Moving at w1 > 0, then tau = -3 Fc (b = 0): decelerates at 4 Fc / J to a stop at
  // t0 = J w1 / (4 Fc), then since |tau| > Fs accelerates backwards at 2 Fc / J.
  const double Fc = 5e-3;
  RigidLink l(link(0.0, Fc, Fc), kT);
  for (int k = 0; k < 100; ++k) l.step(0.05);
  const double w1 = (0.05 - Fc) * 100 * kT / kJ;
  const double t0 = kJ * w1 / (4 * Fc);
  for (int k = 1; k <= 1000; ++k) {
    l.step(-3 * Fc);
    const double t = k * kT;
    const double w = t < t0 ? w1 - 4 * Fc * t / kJ : -2 * Fc * (t - t0) / kJ;
    ASSERT_NEAR(l.velocity(), w, 1e-11) << "k = " << k;
  }
}

TEST(RigidLink, WithoutCoulombFrictionItIsTheZohOfItsLinearModelEvenWithFractionalDelay) {
  // Cross-check of the closed-form integrator against controllers::zoh + the split ZOH.
  RigidLinkSpec s = link(1e-3, 0.0, 0.0);
  s.delay_s = 2.3 * kT;
  RigidLink l(s, kT);
  DelayedLti lin = DelayedLti::discretize(
      controllers::realize(l.continuous_model().without_delay()), s.delay_s, kT);
  for (int k = 0; k < 5000; ++k) {
    ASSERT_NEAR(l.angle(), lin.output(), 1e-12 * (std::abs(lin.output()) + 1e-9)) << "k = " << k;
    const double tau = 0.01 * std::sin(0.003 * k) + 0.004 * std::cos(0.05 * k);
    l.step(tau);
    lin.step(tau);
  }
}

}  // namespace
}  // namespace nanoloop::hal
