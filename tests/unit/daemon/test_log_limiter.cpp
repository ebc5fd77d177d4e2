// nanoloopd's log rate limit: a burst per window, the rest counted and reported with the next
// line that is allowed.
#include <gtest/gtest.h>

#include "nanoloop/daemon/log_limiter.hpp"

namespace nanoloop::daemon {
namespace {

using std::chrono::milliseconds;

TEST(LogLimiter, AllowsTheBurstPerWindowAndCountsTheRest) {
  LogLimiter l(3, milliseconds(1000));
  const LogLimiter::Clock::time_point t0{};
  for (int i = 0; i < 3; ++i) {
    EXPECT_TRUE(l.allow(t0 + milliseconds(i)));
    EXPECT_EQ(l.suppressed(), 0u);
  }
  for (int i = 0; i < 7; ++i) EXPECT_FALSE(l.allow(t0 + milliseconds(10 + i)));
  // The next window: allowed again, and the line says how many were left out before it.
  EXPECT_TRUE(l.allow(t0 + milliseconds(1000)));
  EXPECT_EQ(l.suppressed(), 7u);
  EXPECT_TRUE(l.allow(t0 + milliseconds(1001)));
  EXPECT_EQ(l.suppressed(), 0u) << "reported once";
}

TEST(LogLimiter, FlushReturnsWhatNoLineReportedYet) {
  LogLimiter l(1, milliseconds(1000));
  const LogLimiter::Clock::time_point t0{};
  EXPECT_TRUE(l.allow(t0));
  EXPECT_FALSE(l.allow(t0 + milliseconds(1)));
  EXPECT_FALSE(l.allow(t0 + milliseconds(2)));
  EXPECT_EQ(l.flush(), 2u);
  EXPECT_EQ(l.flush(), 0u);
}

}  // namespace
}  // namespace nanoloop::daemon
