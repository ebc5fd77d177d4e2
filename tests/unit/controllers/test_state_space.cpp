#include <gtest/gtest.h>

#include "nanoloop/controllers/state_space.hpp"

namespace nanoloop::controllers {
namespace {

TEST(StateSpace, RealizationHasTheTransferFunctionsResponse) {
  // c2 of paper 002 eq (21): coefficients from 1 to 8.5e7, exactly the case frequency scaling
  // exists for.
  const TransferFunction tf{Polynomial{-6.01e7, 7812}, Polynomial{8.554e7, 1.28e4, 1}};
  const StateSpace ss = realize(tf);
  ASSERT_EQ(ss.order(), 2);
  for (double w : {1.0, 1e3, 9e3, 1e6}) {
    EXPECT_LT(std::abs(ss.frequency_response(w) - tf.at(w)) / std::abs(tf.at(w)), 1e-12) << w;
  }
}

TEST(StateSpace, TwoDofRealizationIsMinimalWhenDenominatorsNest) {
  // c1 = N1/s^2 and c1 + c2 share s^2: one fourth-order realization, not sixth.
  const TransferFunction c1{Polynomial{2.41e6, 2480}, Polynomial{0, 0, 1}};
  const TransferFunction c2{Polynomial{-6.01e7, 7812}, Polynomial{8.554e7, 1.28e4, 1}};
  const TwoDof c = TwoDof::tracking_damping(c1, c2);
  const StateSpace ss = realize(c);
  EXPECT_EQ(ss.order(), 4);
  for (double w : {10.0, 1e3, 1e5}) {
    EXPECT_LT(std::abs(ss.frequency_response(w, 0) - c1.at(w)) / std::abs(c1.at(w)), 1e-10);
    const Complex cy = c1.at(w) + c2.at(w);
    EXPECT_LT(std::abs(ss.frequency_response(w, 1) + cy) / std::abs(cy), 1e-10);  // u = ... - Cy y
  }
}

TEST(StateSpace, ZohOfAnIntegratorIsTheSampledIntegral) {
  // x' = u held over dt: x[k+1] = x[k] + dt u[k] exactly.
  const StateSpace d = zoh(realize(TransferFunction{Polynomial{1.0}, Polynomial{0.0, 1.0}}), 1e-3);
  EXPECT_NEAR(d.A(0, 0), 1.0, 1e-15);
  EXPECT_NEAR(d.B(0, 0) * d.C(0, 0), 1e-3, 1e-15);
}

TEST(StateSpace, ZohOfFirstOrderLagMatchesClosedForm) {
  // a/(s + a): pole maps to exp(-a dt), DC gain kept.
  const double a = 500.0, dt = 1e-4;
  const StateSpace d = zoh(realize(TransferFunction{Polynomial{a}, Polynomial{a, 1.0}}), dt);
  EXPECT_NEAR(d.A(0, 0), std::exp(-a * dt), 1e-14);
  EXPECT_NEAR(d.B(0, 0) * d.C(0, 0) / (1.0 - d.A(0, 0)), 1.0, 1e-12);
}

TEST(StateSpace, TustinOfAnIntegratorIsTheTrapezoidalRule) {
  // 1/s -> (dt/2)(z + 1)/(z - 1) at every frequency below Nyquist.
  const double dt = 2e-5;
  const StateSpace d = tustin(realize(TransferFunction{Polynomial{1.0}, Polynomial{0.0, 1.0}}), dt);
  for (double w : {10.0, 1e3, 1e5}) {
    const Complex z = std::exp(Complex(0, w * dt));
    const Complex expected = dt / 2.0 * (z + 1.0) / (z - 1.0);
    EXPECT_LT(std::abs(d.frequency_response(w) - expected) / std::abs(expected), 1e-10) << w;
  }
  EXPECT_THROW((void)tustin(d, dt), std::invalid_argument);  // already discrete
}

TEST(StateSpace, DividesDetectsNestedDenominators) {
  const Polynomial s2{0, 0, 1};
  const Polynomial d2{8.554e7, 1.28e4, 1};
  EXPECT_TRUE(divides(s2, s2 * d2));
  EXPECT_FALSE(divides(Polynomial{1.0, 1.0}, s2 * d2));
}

}  // namespace
}  // namespace nanoloop::controllers
