// The per-axis pipeline: set-points and trajectories are range- and slew-limited before the
// controller sees them (issue 4, "Safety").
#include <gtest/gtest.h>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/daemon/axis_pipeline.hpp"

namespace nanoloop::daemon {
namespace {

// A pure gain controller u = r - y keeps the arithmetic visible.
AxisPipeline pipeline(double ref_min, double ref_max, double slew) {
  const controllers::TwoDof unity =
      controllers::TwoDof::one_dof(controllers::TransferFunction::gain(1.0));
  return AxisPipeline(controllers::discretize(unity, 1e-4), AxisLimits{ref_min, ref_max, slew});
}

TEST(AxisPipeline, SetpointOutsideTheRangeIsClamped) {
  AxisPipeline p = pipeline(-1.0, 2.0, 1e9);
  p.set_setpoint(5.0);
  EXPECT_EQ(p.step(0.0).reference, 2.0);
  p.set_setpoint(-5.0);
  EXPECT_EQ(p.step(0.0).reference, -1.0);
}

TEST(AxisPipeline, ReferenceMovesAtTheSlewLimit) {
  // 10 units/s at 10 kHz: 1e-3 per cycle, so a step of 0.0105 takes 11 cycles.
  AxisPipeline p = pipeline(-1.0, 1.0, 10.0);
  p.set_setpoint(0.0105);
  for (int k = 1; k <= 10; ++k) {
    const AxisSample s = p.step(0.0);
    EXPECT_NEAR(s.reference, 1e-3 * k, 1e-15) << k;
    EXPECT_TRUE(s.limited);
    EXPECT_NEAR(s.output, s.reference,
                1e-15);  // u = r - y with y = 0: the controller saw the limited r
  }
  const AxisSample last = p.step(0.0);
  EXPECT_DOUBLE_EQ(last.reference, 0.0105);
  EXPECT_FALSE(last.limited);
}

TEST(AxisPipeline, ASetpointWithAVelocityMovesThereAtThatSpeedThenTheNextOneAtTheSlewLimit) {
  // 2 units/s at 10 kHz under a 10 units/s slew limit: 2e-4 per cycle, 0.0021 in 11 cycles.
  AxisPipeline p = pipeline(-1.0, 1.0, 10.0);
  p.set_setpoint(0.0021, 2.0);
  for (int k = 1; k <= 10; ++k) EXPECT_NEAR(p.step(0.0).reference, 2e-4 * k, 1e-15) << k;
  EXPECT_DOUBLE_EQ(p.step(0.0).reference, 0.0021);
  // A velocity above the slew limit is held to it (the daemon refuses one; the loop is safe
  // anyway): 1e-3 per cycle.
  p.set_setpoint(0.0, 50.0);
  EXPECT_NEAR(p.step(0.0).reference, 0.0011, 1e-15);
  // The next set-point without a velocity moves at the slew limit again.
  p.set_setpoint(0.0021);
  EXPECT_NEAR(p.step(0.0).reference, 0.0021, 1e-15);
}

TEST(AxisPipeline, NarrowingTheRangeAroundTheReferenceMovesItInAtTheSlewLimit) {
  // 10 units/s at 10 kHz: 1e-3 per cycle. At 0.01, a new range of +-0.001 is 0.009 away: nine
  // cycles of 1e-3 each, never a jump.
  AxisPipeline p = pipeline(-1.0, 1.0, 10.0);
  p.set_setpoint(0.01);
  for (int k = 0; k < 10; ++k) (void)p.step(0.0);
  ASSERT_DOUBLE_EQ(p.reference(), 0.01);
  p.set_limits(AxisLimits{-0.001, 0.001, 10.0});
  EXPECT_DOUBLE_EQ(p.target(), 0.001);
  for (int k = 1; k <= 9; ++k) {
    const AxisSample s = p.step(0.0);
    EXPECT_NEAR(s.reference, 0.01 - 1e-3 * k, 1e-15) << k;
    EXPECT_NEAR(s.output, s.reference, 1e-15) << k;  // the controller saw the slewed reference
  }
  EXPECT_NEAR(p.reference(), 0.001, 1e-15);
  EXPECT_NEAR(p.step(0.0).reference, 0.001, 1e-15);  // and stays at the new limit
  // A trajectory's reference is brought in the same way: a 10 mm sine near its crest when the
  // range narrows to +-1 mm moves 1e-3 per cycle towards +1 mm.
  AxisPipeline q = pipeline(-1.0, 1.0, 10.0);
  q.start_trajectory(Trajectory::sine(0.01, 10.0), 0, {0.0, 0.0});
  for (int k = 0; k < 250; ++k) (void)q.step(0.0);  // a quarter period at 10 kHz
  const double crest = q.reference();
  ASSERT_GT(crest, 0.0099);
  q.set_limits(AxisLimits{-0.001, 0.001, 10.0});
  for (int k = 1; k <= 8; ++k) EXPECT_NEAR(q.step(0.0).reference, crest - 1e-3 * k, 1e-15) << k;
}

TEST(AxisPipeline, TrajectoryIsRangeLimitedToo) {
  AxisPipeline p = pipeline(-0.5, 0.5, 1e9);
  p.start_trajectory(Trajectory::sine(1.0, 10.0), 0, {0.0, 0.0});
  double hi = -1, lo = 1;
  for (int k = 0; k < 1000; ++k) {  // one 10 Hz period at 10 kHz
    const double r = p.step(0.0).reference;
    hi = std::max(hi, r);
    lo = std::min(lo, r);
  }
  EXPECT_EQ(hi, 0.5);
  EXPECT_EQ(lo, -0.5);
}

TEST(AxisPipeline, HoldStartsFromTheMeasurementWithTheGivenOutput) {
  AxisPipeline p = pipeline(-1.0, 1.0, 1e9);
  p.hold(0.3, 0.0);
  const AxisSample s = p.step(0.3);
  EXPECT_DOUBLE_EQ(s.reference, 0.3);
  EXPECT_NEAR(s.output, 0.0, 1e-15);
}

}  // namespace
}  // namespace nanoloop::daemon
