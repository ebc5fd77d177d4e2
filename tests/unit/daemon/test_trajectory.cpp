// Trajectory generator: the shapes against their closed forms (the quintic of paper 002 section
// 6.1.2, the triangle of section 6.1.1, the circle of section 6.3, the ramp), the SPEC parser's
// messages for each kind of mistake, and the RT promise (sample() never allocates).
//
// Expected values come from the formulas (derivatives of the quintic, the triangle's slope, the
// circle's geometry), never from this program's own output.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "nanoloop/daemon/rt/alloc_counter.hpp"
#include "nanoloop/daemon/trajectory.hpp"

namespace nanoloop::daemon {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kFs_hz = 50e3;  // the fastest loop rate nanoloop runs
constexpr double kDt_s = 1.0 / kFs_hz;
constexpr double kRel = 1e-12;  // a few hundred ulps: closed forms evaluated in double

// Paper 002's stage: +-10 um strokes; an arbitrary non-zero start so "relative to the start"
// is actually exercised.
constexpr double kA_m = 10e-6;
constexpr double kX0_m = 3e-6;
constexpr double kY0_m = -2e-6;

double pos(const Trajectory& tr, double t, std::size_t axis = 0) {
  return tr.sample(t).axis[axis].position;
}
double vel(const Trajectory& tr, double t, std::size_t axis = 0) {
  return tr.sample(t).axis[axis].velocity;
}

// --- step ----------------------------------------------------------------------------------

TEST(Trajectory, StepJumpsByAmplitudeAtTimeZeroAndHoldsBefore) {
  Trajectory tr = Trajectory::step(-kA_m);
  tr.start(kX0_m);
  EXPECT_EQ(pos(tr, -kDt_s), kX0_m);
  EXPECT_EQ(pos(tr, 0.0), kX0_m - kA_m);
  EXPECT_EQ(pos(tr, 1.0), kX0_m - kA_m);
  EXPECT_EQ(vel(tr, 0.0), 0.0);
  EXPECT_EQ(tr.duration_s(), 0.0);
  EXPECT_EQ(tr.final_position(), kX0_m - kA_m);
  EXPECT_EQ(tr.axis_count(), 1U);
  EXPECT_FALSE(tr.periodic());
}

TEST(Trajectory, DefaultConstructedHoldsTheStart) {
  Trajectory tr;
  tr.start(kX0_m, kY0_m);
  for (const double t : {-1.0, 0.0, 1e-3, 1e3}) {
    EXPECT_EQ(pos(tr, t, 0), kX0_m);
    EXPECT_EQ(pos(tr, t, 1), kY0_m);
    EXPECT_EQ(vel(tr, t, 0), 0.0);
  }
  EXPECT_EQ(tr.final_position(), kX0_m);
}

// --- smooth step (paper 002 section 6.1.2) -------------------------------------------------
// p(s) = 10 s^3 - 15 s^4 + 6 s^5, s = t/T:  p' = 30 s^2 (1-s)^2,  p'' = 60 s (1-s)(1-2s).

constexpr double kT_s = 5e-3;  // paper 002 Fig. 10 settles within ~5 ms; the move is that long

TEST(Trajectory, SmoothStepStartsAndEndsAtRestAtTheRightPlaces) {
  Trajectory tr = Trajectory::smooth_step(kA_m, kT_s);
  tr.start(kX0_m);
  EXPECT_EQ(pos(tr, 0.0), kX0_m);
  EXPECT_EQ(vel(tr, 0.0), 0.0);
  EXPECT_EQ(pos(tr, kT_s), kX0_m + kA_m);
  EXPECT_EQ(vel(tr, kT_s), 0.0);
  EXPECT_EQ(pos(tr, 10.0 * kT_s), kX0_m + kA_m);
  // Continuous at the end: p(1 - e) = 1 - 10 e^3 + O(e^4).
  const double e = 1e-3;
  EXPECT_NEAR(pos(tr, (1.0 - e) * kT_s), kX0_m + kA_m * (1.0 - 10.0 * e * e * e),
              kA_m * 20.0 * e * e * e * e);
  // Antisymmetric about the midpoint: p(1/2) = 1/2.
  EXPECT_NEAR(pos(tr, 0.5 * kT_s), kX0_m + 0.5 * kA_m, kRel * kA_m);
  EXPECT_EQ(tr.duration_s(), kT_s);
  EXPECT_EQ(tr.final_position(), kX0_m + kA_m);
}

TEST(Trajectory, SmoothStepVelocityAndAccelerationVanishAtBothEnds) {
  Trajectory tr = Trajectory::smooth_step(kA_m, kT_s);
  tr.start(kX0_m);
  // The acceleration, as the velocity's difference quotient over h at each end, equals
  // (A/T^2) 30 s (1-s)^2 with s = h/T (from p' above) and so goes to zero linearly with h.
  // The peak acceleration, at s = (3 - sqrt 3)/6, is (10/sqrt 3) A/T^2 ~ 5.77 A/T^2.
  const double a_scale = kA_m / (kT_s * kT_s);
  for (const double s : {1e-2, 1e-3, 1e-4}) {
    const double h = s * kT_s;
    const double expected = a_scale * 30.0 * s * (1.0 - s) * (1.0 - s);
    const double a_start = (vel(tr, h) - vel(tr, 0.0)) / h;
    const double a_end = (vel(tr, kT_s) - vel(tr, kT_s - h)) / h;
    EXPECT_NEAR(a_start, expected, 1e-9 * a_scale) << "s = " << s;
    EXPECT_NEAR(a_end, -expected, 1e-9 * a_scale) << "s = " << s;
    EXPECT_LT(std::abs(a_start), 31.0 * s * a_scale);
  }
  // ... while in between it is not small: at the analytic peak it is (10/sqrt 3) A/T^2.
  const double s_pk = (3.0 - std::sqrt(3.0)) / 6.0;
  const double h = 1e-6 * kT_s;
  const double a_pk = (vel(tr, s_pk * kT_s + h) - vel(tr, s_pk * kT_s - h)) / (2.0 * h);
  EXPECT_NEAR(a_pk, 10.0 / std::sqrt(3.0) * a_scale, 1e-6 * a_scale);
}

TEST(Trajectory, SmoothStepPeakVelocityIs1875AOverTAtMidMove) {
  Trajectory tr = Trajectory::smooth_step(kA_m, kT_s);
  tr.start(kX0_m);
  const double v_pk = 1.875 * kA_m / kT_s;  // 30 (1/2)^2 (1/2)^2 = 15/8
  EXPECT_NEAR(vel(tr, 0.5 * kT_s), v_pk, kRel * v_pk);
  double v_max = 0.0;
  for (int k = 0; k <= 250; ++k) v_max = std::max(v_max, vel(tr, k * kDt_s));  // s = k/250
  EXPECT_NEAR(v_max, v_pk, kRel * v_pk);  // k = 125 is the midpoint
}

TEST(Trajectory, SmoothStepVelocityIsTheDerivativeOfPosition) {
  Trajectory tr = Trajectory::smooth_step(-kA_m, kT_s);  // a move down, too
  tr.start(kX0_m);
  const double h = 1e-7 * kT_s;
  for (const double s : {0.1, 0.3, 0.5, 0.77, 0.95}) {
    const double t = s * kT_s;
    const double dp = (pos(tr, t + h) - pos(tr, t - h)) / (2.0 * h);
    // Central difference: truncation ~ h^2 p'''/6, rounding ~ eps |p| / h; both < 1e-6 A/T.
    EXPECT_NEAR(vel(tr, t), dp, 1e-6 * kA_m / kT_s) << "s = " << s;
    EXPECT_LT(vel(tr, t), 0.0);
  }
}

// --- ramp ----------------------------------------------------------------------------------

TEST(Trajectory, RampReachesDistanceAtDOverVAndStops) {
  constexpr double V = 2.0;  // paper 001 section V's 2 m/s ramp
  constexpr double D = 0.5;
  Trajectory tr = Trajectory::ramp(V, D);
  tr.start(kX0_m);
  EXPECT_EQ(tr.duration_s(), D / V);
  EXPECT_NEAR(pos(tr, 0.1), kX0_m + V * 0.1, kRel);
  EXPECT_EQ(vel(tr, 0.1), V);
  EXPECT_EQ(pos(tr, D / V), kX0_m + D);
  EXPECT_EQ(vel(tr, D / V), 0.0);
  EXPECT_EQ(pos(tr, 1.0), kX0_m + D);
  EXPECT_EQ(tr.final_position(), kX0_m + D);
  // Just before the end it is a sample's travel short of D.
  EXPECT_NEAR(pos(tr, D / V - kDt_s), kX0_m + D - V * kDt_s, kRel);
}

TEST(Trajectory, RampWithNegativeDistanceMovesDownAtTheGivenSpeed) {
  Trajectory tr = Trajectory::ramp(1e-3, -kA_m);
  tr.start(kX0_m);
  EXPECT_EQ(tr.duration_s(), kA_m / 1e-3);
  EXPECT_EQ(vel(tr, 0.0), -1e-3);
  EXPECT_EQ(pos(tr, tr.duration_s()), kX0_m - kA_m);
}

// --- triangle (paper 002 section 6.1.1) ------------------------------------------------------

TEST(Trajectory, TriangleSlopeIs4AFAndExtremesArePlusMinusA) {
  constexpr double F = 35.0;  // paper 002 Fig. 9 / Table 1
  Trajectory tr = Trajectory::triangle(kA_m, F);
  tr.start(kX0_m);
  const double slope = 4.0 * kA_m * F;

  // Phase: starts at the start going up, +A at P/4, back through the start at P/2, -A at 3P/4.
  EXPECT_EQ(pos(tr, 0.0), kX0_m);
  EXPECT_EQ(vel(tr, 0.0), slope);
  EXPECT_NEAR(pos(tr, 0.25 / F), kX0_m + kA_m, kRel * kA_m);
  EXPECT_NEAR(pos(tr, 0.50 / F), kX0_m, kRel * kA_m);
  EXPECT_NEAR(pos(tr, 0.75 / F), kX0_m - kA_m, kRel * kA_m);

  // On a 50 kHz grid over ten periods: the velocity is +-4AF everywhere, position differences
  // away from the corners have exactly that slope, and the extremes are +-A up to one sample's
  // travel (the grid does not hit the corners).
  double p_max = -kInf, p_min = kInf;
  const int n = static_cast<int>(10.0 / F * kFs_hz);
  for (int k = 0; k < n; ++k) {
    const double t = k * kDt_s;
    const AxisReference r = tr.sample(t).axis[0];
    p_max = std::max(p_max, r.position);
    p_min = std::min(p_min, r.position);
    EXPECT_NEAR(std::abs(r.velocity), slope, kRel * slope);
    const double u = std::fmod(F * t, 1.0);
    const double u_next = std::fmod(F * (t + kDt_s), 1.0);
    const bool same_segment =
        (u < 0.25) == (u_next < 0.25) && (u < 0.75) == (u_next < 0.75) && u_next > u;
    if (same_segment) {
      EXPECT_NEAR((pos(tr, t + kDt_s) - r.position) / kDt_s, r.velocity, 1e-6 * slope);
    }
  }
  EXPECT_LE(p_max, kX0_m + kA_m * (1.0 + kRel));
  EXPECT_GE(p_max, kX0_m + kA_m - slope * kDt_s);
  EXPECT_GE(p_min, kX0_m - kA_m * (1.0 + kRel));
  EXPECT_LE(p_min, kX0_m - kA_m + slope * kDt_s);
}

TEST(Trajectory, TriangleIsPeriodicAndKeepsItsPhaseOverLongRuns) {
  constexpr double F = 100.0;
  Trajectory tr = Trajectory::triangle(kA_m, F);
  tr.start(kX0_m);
  EXPECT_EQ(tr.duration_s(), kInf);
  EXPECT_TRUE(tr.periodic());
  EXPECT_TRUE(std::isnan(tr.final_position()));
  for (const double t : {0.0013, 0.0042, 0.0089}) {
    EXPECT_NEAR(pos(tr, t + 1.0 / F), pos(tr, t), kRel * kA_m);
    // After a day of running (8.64e6 periods) only rounding separates the two: F t near 8.6e6
    // carries ~3e-9 periods of it, and the triangle moves 4 A per period, so ~1.3e-8 A.
    EXPECT_NEAR(pos(tr, t + 86400.0), pos(tr, t), 5e-8 * kA_m);
  }
}

// --- sine ----------------------------------------------------------------------------------

TEST(Trajectory, SineStartsAtTheStartGoingUpWithAmplitudeA) {
  constexpr double F = 200.0;
  Trajectory tr = Trajectory::sine(kA_m, F);
  tr.start(kX0_m);
  const double w = 2.0 * kPi * F;
  EXPECT_EQ(pos(tr, 0.0), kX0_m);
  EXPECT_NEAR(vel(tr, 0.0), kA_m * w, kRel * kA_m * w);
  EXPECT_NEAR(pos(tr, 0.25 / F), kX0_m + kA_m, kRel * kA_m);
  EXPECT_NEAR(vel(tr, 0.25 / F), 0.0, kRel * kA_m * w);
  EXPECT_NEAR(pos(tr, 0.75 / F), kX0_m - kA_m, kRel * kA_m);
  EXPECT_EQ(tr.duration_s(), kInf);
}

// --- circle (paper 002 section 6.3) --------------------------------------------------------

TEST(Trajectory, CircleHasConstantRadiusAndItsAxesInQuadrature) {
  constexpr double R = 5e-6;
  constexpr double F = 200.0;  // paper 002 Fig. 12 (a)
  Trajectory tr = Trajectory::circle(R, F);
  tr.start(kX0_m, kY0_m);
  ASSERT_EQ(tr.axis_count(), 2U);
  const double w = 2.0 * kPi * F;
  const double cx = kX0_m, cy = kY0_m + R;  // documented: the start is the circle's bottom
  const double P = 1.0 / F;

  EXPECT_EQ(pos(tr, 0.0, 0), kX0_m);  // no jump at the start
  EXPECT_EQ(pos(tr, 0.0, 1), kY0_m);
  for (int k = 0; k < 1000; ++k) {
    const double t = k * kDt_s;  // four turns
    const TrajectorySample s = tr.sample(t);
    const double dx = s.axis[0].position - cx, dy = s.axis[1].position - cy;
    EXPECT_NEAR(std::hypot(dx, dy), R, kRel * R) << "t = " << t;
    // Speed R w, tangent to the circle, turning counterclockwise (positive cross product).
    const double vx = s.axis[0].velocity, vy = s.axis[1].velocity;
    EXPECT_NEAR(std::hypot(vx, vy), R * w, kRel * R * w);
    EXPECT_NEAR(dx * vx + dy * vy, 0.0, kRel * R * R * w);
    EXPECT_GT(dx * vy - dy * vx, 0.0);
    // Quadrature: y around its centre is x around its centre a quarter period earlier.
    const double dx_earlier = pos(tr, t + 0.75 * P, 0) - cx;  // = x(t - P/4), by periodicity
    EXPECT_NEAR(dy, dx_earlier, kRel * R);
  }
  EXPECT_EQ(tr.duration_s(), kInf);
  EXPECT_TRUE(std::isnan(tr.final_position(0)));
  EXPECT_TRUE(std::isnan(tr.final_position(1)));
}

TEST(Trajectory, SingleAxisKindsHoldTheSecondAxis) {
  Trajectory tr = Trajectory::sine(kA_m, 50.0);
  tr.start({kX0_m, kY0_m});
  for (const double t : {0.0, 0.003, 0.02}) {
    EXPECT_EQ(pos(tr, t, 1), kY0_m);
    EXPECT_EQ(vel(tr, t, 1), 0.0);
  }
  Trajectory st = Trajectory::step(kA_m);
  st.start(kX0_m, kY0_m);
  EXPECT_EQ(st.final_position(1), kY0_m);
  EXPECT_TRUE(std::isnan(st.final_position(2)));
}

TEST(Trajectory, EveryKindHoldsTheStartBeforeTimeZeroAndOnANaNClock) {
  const std::vector<Trajectory> all = {
      Trajectory::step(kA_m),       Trajectory::smooth_step(kA_m, kT_s),
      Trajectory::ramp(1e-3, kA_m), Trajectory::triangle(kA_m, 10.0),
      Trajectory::sine(kA_m, 10.0), Trajectory::circle(kA_m, 10.0)};
  for (Trajectory tr : all) {
    tr.start(kX0_m, kY0_m);
    for (const double t : {-1e-9, -1.0, std::numeric_limits<double>::quiet_NaN()}) {
      const TrajectorySample s = tr.sample(t);
      EXPECT_EQ(s.axis[0].position, kX0_m) << to_string(tr.kind());
      EXPECT_EQ(s.axis[1].position, kY0_m) << to_string(tr.kind());
      EXPECT_EQ(s.axis[0].velocity, 0.0) << to_string(tr.kind());
    }
  }
}

// --- parser --------------------------------------------------------------------------------

TEST(TrajectoryParse, EveryKindReadsItsParameters) {
  const Trajectory st = parse_trajectory("step:amplitude=-1e-5");
  EXPECT_EQ(st.kind(), TrajectoryKind::kStep);
  EXPECT_EQ(st.amplitude(), -1e-5);

  const Trajectory ss = parse_trajectory("smooth-step:amplitude=10e-6,time=0.005");
  EXPECT_EQ(ss.kind(), TrajectoryKind::kSmoothStep);
  EXPECT_EQ(ss.amplitude(), 10e-6);
  EXPECT_EQ(ss.time_s(), 0.005);

  const Trajectory ra = parse_trajectory("ramp:velocity=2,distance=-0.5");
  EXPECT_EQ(ra.kind(), TrajectoryKind::kRamp);
  EXPECT_EQ(ra.velocity(), 2.0);
  EXPECT_EQ(ra.distance(), -0.5);

  const Trajectory tri = parse_trajectory("triangle:amplitude=1e-5,freq=35");
  EXPECT_EQ(tri.kind(), TrajectoryKind::kTriangle);
  EXPECT_EQ(tri.amplitude(), 1e-5);
  EXPECT_EQ(tri.freq_hz(), 35.0);

  const Trajectory si = parse_trajectory("sine:amplitude=+2e-6,freq=200");
  EXPECT_EQ(si.kind(), TrajectoryKind::kSine);
  EXPECT_EQ(si.amplitude(), 2e-6);
  EXPECT_EQ(si.freq_hz(), 200.0);

  const Trajectory ci = parse_trajectory("circle:radius=5e-6,freq=200");
  EXPECT_EQ(ci.kind(), TrajectoryKind::kCircle);
  EXPECT_EQ(ci.amplitude(), 5e-6);
  EXPECT_EQ(ci.freq_hz(), 200.0);
  EXPECT_EQ(ci.axis_count(), 2U);
}

TEST(TrajectoryParse, KeysInAnyOrderAndSpacesAroundTokens) {
  const Trajectory a = parse_trajectory(" smooth-step : time = 0.002 , amplitude = 3e-6 ");
  EXPECT_EQ(a.kind(), TrajectoryKind::kSmoothStep);
  EXPECT_EQ(a.amplitude(), 3e-6);
  EXPECT_EQ(a.time_s(), 0.002);
}

TEST(TrajectoryParse, KindNamesRoundTrip) {
  for (const auto kind :
       {TrajectoryKind::kStep, TrajectoryKind::kSmoothStep, TrajectoryKind::kRamp,
        TrajectoryKind::kTriangle, TrajectoryKind::kSine, TrajectoryKind::kCircle}) {
    EXPECT_NE(trajectory_grammar().find(std::string(to_string(kind)) + ":"), std::string::npos);
  }
  EXPECT_EQ(to_string(TrajectoryKind::kSmoothStep), "smooth-step");
}

// Parses spec, expects std::invalid_argument, and checks that the message quotes the spec and
// contains every needle.
void expect_rejected(const std::string& spec, const std::vector<std::string>& needles) {
  try {
    (void)parse_trajectory(spec);
    ADD_FAILURE() << "\"" << spec << "\" was accepted";
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("\"" + spec + "\""), std::string::npos)
        << "message \"" << what << "\" does not quote the spec";
    for (const std::string& n : needles) {
      EXPECT_NE(what.find(n), std::string::npos)
          << "message \"" << what << "\" lacks \"" << n << "\"";
    }
  }
}

TEST(TrajectoryParse, UnknownKindListsTheKinds) {
  expect_rejected("square:amplitude=1,freq=2", {"unknown kind", "\"square\"", "step", "smooth-step",
                                                "ramp", "triangle", "sine", "circle"});
  expect_rejected("Step:amplitude=1", {"unknown kind", "\"Step\""});  // names are exact
  expect_rejected("", {"empty", "smooth-step"});
  expect_rejected(":amplitude=1", {"no kind", "triangle"});
}

TEST(TrajectoryParse, UnknownKeyNamesItAndTheAllowedKeys) {
  expect_rejected("step:amplitude=1,time=2", {"unknown key \"time\"", "step", "amplitude"});
  expect_rejected("triangle:amplitude=1,frequency=2",
                  {"unknown key \"frequency\"", "amplitude, freq"});
  expect_rejected("circle:radius=1,freq=2,phase=0", {"unknown key \"phase\"", "radius, freq"});
  expect_rejected("sine:amp=1,freq=2", {"unknown key \"amp\""});  // no abbreviations
}

TEST(TrajectoryParse, MissingKeyNamesItAndTheFullForm) {
  expect_rejected("smooth-step:amplitude=1e-5",
                  {"missing key \"time\"", "smooth-step:amplitude=VALUE,time=VALUE"});
  expect_rejected("ramp:distance=1", {"missing key \"velocity\""});
  expect_rejected("step", {"missing key \"amplitude\""});
  expect_rejected("step:", {"missing key \"amplitude\"", "step:amplitude=VALUE"});
  expect_rejected("sine:freq=2,", {"empty parameter", "sine:amplitude=VALUE,freq=VALUE"});
}

TEST(TrajectoryParse, DuplicateKeyIsAnError) {
  expect_rejected("sine:amplitude=1,amplitude=2,freq=3", {"duplicate key \"amplitude\""});
  expect_rejected("sine:freq=3,amplitude=1,freq=3", {"duplicate key \"freq\""});
}

TEST(TrajectoryParse, NonNumericValueNamesKeyAndValue) {
  expect_rejected("sine:amplitude=abc,freq=3", {"\"abc\"", "\"amplitude\"", "not a number"});
  expect_rejected("sine:amplitude=10um,freq=3", {"\"10um\"", "not a number"});  // SI, no units
  expect_rejected("sine:amplitude=1,freq=", {"\"freq\"", "not a number"});
  expect_rejected("sine:amplitude=1,freq=0x10", {"\"0x10\"", "not a number"});
  expect_rejected("step:amplitude=1e999", {"\"1e999\"", "out of the range"});
}

TEST(TrajectoryParse, NaNAndInfinityAreRejected) {
  expect_rejected("sine:amplitude=nan,freq=3", {"\"amplitude\"", "finite"});
  expect_rejected("ramp:velocity=inf,distance=1", {"\"velocity\"", "finite"});
  expect_rejected("step:amplitude=-infinity", {"\"amplitude\"", "finite"});
}

TEST(TrajectoryParse, ZeroAndNegativeValuesWhereNotAllowed) {
  expect_rejected("step:amplitude=0", {"\"amplitude\"", "nonzero"});
  expect_rejected("smooth-step:amplitude=-0,time=1", {"\"amplitude\"", "nonzero"});
  expect_rejected("smooth-step:amplitude=1,time=0", {"\"time\"", "> 0", "got 0"});
  expect_rejected("ramp:velocity=-2,distance=1", {"\"velocity\"", "> 0", "got -2", "speed"});
  expect_rejected("ramp:velocity=2,distance=0", {"\"distance\"", "nonzero"});
  expect_rejected("triangle:amplitude=1,freq=-5", {"\"freq\"", "> 0", "got -5"});
  expect_rejected("triangle:amplitude=-1,freq=5", {"\"amplitude\"", "> 0", "got -1"});
  expect_rejected("sine:amplitude=1,freq=0", {"\"freq\"", "> 0"});
  expect_rejected("circle:radius=0,freq=5", {"\"radius\"", "> 0"});
}

TEST(TrajectoryParse, MalformedParameterLists) {
  expect_rejected("step:amplitude", {"\"amplitude\"", "no value"});
  expect_rejected("step:=1", {"no key"});
  expect_rejected("sine:amplitude=1,,freq=2", {"empty parameter"});
  expect_rejected("sine:amplitude=1,freq=2,", {"empty parameter"});
  expect_rejected("sine:amplitude=1;freq=2", {"\"1;freq=2\"", "not a number"});
}

TEST(TrajectoryFactories, RejectBadParametersNamingThem) {
  const auto rejected = [](auto make, const std::string& needle) {
    try {
      (void)make();
      ADD_FAILURE() << "accepted; expected a message with " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  rejected([] { return Trajectory::circle(-1.0, 2.0); }, "circle: radius must be > 0");
  rejected([] { return Trajectory::smooth_step(1.0, 0.0); }, "smooth-step: time must be > 0");
  rejected([] { return Trajectory::step(std::nan("")); }, "step: amplitude must be a finite");
}

// --- real-time promise ---------------------------------------------------------------------

// All trajectories are built (and allowed to allocate) before counting starts; then a million
// samples and restarts across every kind must not reach the heap (operator new or the C
// allocator, through nanoloop::alloc_counter). The samples run on this thread, which the
// ScopedAllocCount watches; the process-wide count covers any other thread as well.
TEST(TrajectoryRealTime, SampleAndStartNeverAllocate) {
  std::array<Trajectory, 6> all = {parse_trajectory("step:amplitude=1e-6"),
                                   parse_trajectory("smooth-step:amplitude=1e-5,time=5e-3"),
                                   parse_trajectory("ramp:velocity=2,distance=0.5"),
                                   parse_trajectory("triangle:amplitude=1e-5,freq=35"),
                                   parse_trajectory("sine:amplitude=1e-5,freq=200"),
                                   parse_trajectory("circle:radius=5e-6,freq=200")};
  double sum = 0.0;
  rt::AllocCounts here{};
  std::uint64_t process = 0;
  {
    const std::uint64_t process_before = rt::process_allocations();
    const rt::ScopedAllocCount scope;
    for (int k = 0; k < 1000000; ++k) {
      Trajectory& tr = all[static_cast<std::size_t>(k) % all.size()];
      if (k % 100000 == 0) tr.start(1e-6 * k, -1e-6 * k);
      const TrajectorySample s = tr.sample((k - 10) * kDt_s);
      sum += s.axis[0].position + s.axis[1].velocity +
             (tr.periodic() ? 0.0 : tr.duration_s() + tr.final_position());
    }
    here = scope.counts();
    process = rt::process_allocations() - process_before;
  }
  EXPECT_EQ(here.allocations, 0U);
  EXPECT_EQ(process, 0U);
  EXPECT_TRUE(std::isfinite(sum));
}

TEST(TrajectoryRealTime, AllocationCounterSeesHeapUse) {
  // Guards the test above against a counter that never counts: both the per-thread and the
  // process-wide count see the object and its buffer.
  rt::AllocCounts here{};
  std::uint64_t process = 0;
  {
    const std::uint64_t process_before = rt::process_allocations();
    const rt::ScopedAllocCount scope;
    std::vector<double>* volatile p = new std::vector<double>(16);  // volatile: not elided
    EXPECT_EQ(p->size(), 16U);
    delete p;
    here = scope.counts();
    process = rt::process_allocations() - process_before;
  }
  EXPECT_GE(here.allocations, 2U);
  EXPECT_GE(process, 2U);
}

}  // namespace
}  // namespace nanoloop::daemon
