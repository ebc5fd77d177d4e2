#pragma once
// Comparing with numbers printed in the papers: a value printed with d significant digits
// stands for the interval of half a unit in its last digit.

#include <gtest/gtest.h>

#include <cmath>

namespace nanoloop::testing {

/// Half a unit in the last of `digits` significant digits of `printed`.
inline double half_ulp(double printed, int digits) {
  const double e = std::floor(std::log10(std::abs(printed)));
  return 0.5 * std::pow(10.0, e - digits + 1);
}

/// EXPECT that value rounds to the printed figure (digits significant digits).
#define EXPECT_PRINTED(value, printed, digits) \
  EXPECT_NEAR((value), (printed), ::nanoloop::testing::half_ulp((printed), (digits)))

}  // namespace nanoloop::testing
