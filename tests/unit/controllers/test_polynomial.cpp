#include <gtest/gtest.h>

#include "nanoloop/controllers/polynomial.hpp"
#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers {
namespace {

TEST(Polynomial, ArithmeticAndEvaluation) {
  const Polynomial p{1, 2, 3};  // 1 + 2s + 3s^2
  const Polynomial q{-1, 1};    // s - 1
  EXPECT_EQ(p * q, (Polynomial{-1, -1, -1, 3}));
  EXPECT_EQ(p + q, (Polynomial{0, 3, 3}));
  EXPECT_EQ(p - p, Polynomial{0.0});
  EXPECT_DOUBLE_EQ(p(2.0), 17.0);
  EXPECT_EQ(Polynomial::descending({3, 2, 1}), p);
  EXPECT_EQ(p.derivative(), (Polynomial{2, 6}));
}

TEST(Polynomial, RootsOfWidelyScaledPolynomialsAreAccurate) {
  // The papers' closed-loop polynomials have roots near 4e3 rad/s and coefficients up to 1e22.
  const std::vector<Complex> r{{-1800, 3600}, {-1800, -3600}, {-3600, 0},
                               {-4e3, 1e3},   {-4e3, -1e3},   {-9e3, 0}};
  const std::vector<Complex> got = Polynomial::from_roots(r).roots();
  ASSERT_EQ(got.size(), r.size());
  for (const Complex& z : r) {
    double best = 1e300;
    for (const Complex& g : got) best = std::min(best, std::abs(g - z));
    EXPECT_LT(best, 1e-8 * std::abs(z)) << z;
  }
}

TEST(Polynomial, FromRootsRejectsUnpairedComplexRoot) {
  EXPECT_THROW((void)Polynomial::from_roots({{-1, 1}}), std::invalid_argument);
}

TEST(Pade, ApproximantMatchesExponentialToOrderTwoNPlusOne) {
  // [n/n] Pade of exp(-x) has error ~ x^(2n+1): halving x divides the error by 2^(2n+1).
  for (int n : {1, 2, 4}) {
    const TransferFunction d = pade_delay(1.0, n);
    const auto err = [&](double x) {
      return std::abs(d(Complex(0, x)) - std::exp(Complex(0, -x)));
    };
    EXPECT_NEAR(err(0.5) / err(0.25), std::pow(2.0, 2 * n + 1), 0.1 * std::pow(2.0, 2 * n + 1))
        << n;
    EXPECT_NEAR(std::abs(d(Complex(0, 3.0))), 1.0, 1e-12);  // all-pass, like the delay itself
  }
  // Paper 002 eq (17) for n = 2: p(s) = 1 + s/2 + s^2/12.
  const TransferFunction d2 = pade_delay(1.0, 2);
  EXPECT_DOUBLE_EQ(d2.den()[1], 0.5);
  EXPECT_DOUBLE_EQ(d2.den()[2], 1.0 / 12.0);
  EXPECT_DOUBLE_EQ(d2.num()[1], -0.5);
}

TEST(TransferFunction, DelayIsAPhaseLagOfOmegaTau) {
  const TransferFunction g{Polynomial{1.0}, Polynomial{1.0, 1.0}, 1e-3};
  const double w = 100.0;
  const Complex ratio = g.at(w) / g.without_delay().at(w);
  EXPECT_NEAR(std::abs(ratio), 1.0, 1e-12);
  EXPECT_NEAR(std::arg(ratio), -0.1, 1e-12);
  EXPECT_THROW((void)(g + g.without_delay()), std::invalid_argument);
}

}  // namespace
}  // namespace nanoloop::controllers
