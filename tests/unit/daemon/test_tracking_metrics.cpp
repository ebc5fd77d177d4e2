// Tracking metrics on synthetic records whose answers are known in closed form: a first-order
// step response (2 % settling at tau ln 50), underdamped second-order steps (overshoot
// exp(-pi zeta / sqrt(1 - zeta^2))), a ramp followed with a constant lag, and a sinusoidal error
// (RMS = amplitude / sqrt 2). Tolerances are bounds on what sampling and interpolation can
// change, derived next to each assertion.

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "nanoloop/daemon/tracking_metrics.hpp"

namespace nanoloop::daemon {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kFs_hz = 50e3;
constexpr double kDt_s = 1.0 / kFs_hz;
constexpr double kA_m = 10e-6;  // paper 002's +-10 um stroke
constexpr double kX0_m = 3e-6;  // start position, non-zero on purpose

struct Record {
  std::vector<double> t, r, y;
};

// n samples at 50 kHz from t = 0; reference and measurement from functions of t.
Record make_record(std::size_t n, const std::function<double(double)>& ref,
                   const std::function<double(double)>& meas) {
  Record rec;
  for (std::size_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * kDt_s;
    rec.t.push_back(t);
    rec.r.push_back(ref(t));
    rec.y.push_back(meas(t));
  }
  return rec;
}

// --- first-order step: y = 1 - exp(-t/tau) ---------------------------------------------------

constexpr double kTau_s = 1e-3;

TEST(TrackingMetrics, FirstOrderStepSettlesAtTauLn50) {
  // |y - r_f| = A exp(-t/tau) = 0.02 A  <=>  t = tau ln 50.
  const Record rec = make_record(
      1001, [](double) { return kX0_m + kA_m; },
      [](double t) { return kX0_m + kA_m * (1.0 - std::exp(-t / kTau_s)); });
  const StepMetrics m = step_metrics(rec.t, rec.r, rec.y, kX0_m);

  // Linear interpolation of a convex curve between samples moves the crossing by at most
  // (dt^2 / 8) |y''| / |y'| = dt^2 / (8 tau) = 5e-8 s = 5e-5 ms.
  EXPECT_NEAR(m.settling_time_ms, 1e3 * kTau_s * std::log(50.0), 1e-4);
  EXPECT_EQ(m.overshoot_pct, 0.0);  // monotone: never past the target
  // The error is A q^(k/2) with q = exp(-2 dt/tau): a geometric series gives the RMS exactly.
  const double q = std::exp(-2.0 * kDt_s / kTau_s);
  const double n = static_cast<double>(rec.t.size());
  const double rms = kA_m * std::sqrt((1.0 - std::pow(q, n)) / ((1.0 - q) * n));
  EXPECT_NEAR(m.rms_error, rms, 1e-9 * rms);
  EXPECT_NEAR(m.max_error, kA_m, 1e-12 * kA_m);  // at t = 0, before the response moves
  EXPECT_NEAR(m.final_error, kA_m * std::exp(-20.0), 1e-12 * kA_m);  // t = 20 tau
}

TEST(TrackingMetrics, SettlingTimeCountsFromTheStartOfTheMove) {
  // 2 ms at rest, then the same first-order move: settling counts from the move, not the record.
  constexpr double t_m = 2e-3;
  const Record rec = make_record(
      1101, [](double t) { return t < t_m ? kX0_m : kX0_m - kA_m; },  // a move down
      [](double t) {
        return t < t_m ? kX0_m : kX0_m - kA_m * (1.0 - std::exp(-(t - t_m) / kTau_s));
      });
  const double expected_ms = 1e3 * kTau_s * std::log(50.0);
  EXPECT_NEAR(settling_time_ms(rec.t, rec.r, rec.y, kX0_m, t_m), expected_ms, 1e-4);
  EXPECT_NEAR(settling_time_ms(rec.t, rec.r, rec.y, kX0_m), expected_ms + 1e3 * t_m, 1e-4);
  EXPECT_EQ(overshoot_pct(rec.r, rec.y, kX0_m), 0.0);
}

TEST(TrackingMetrics, WiderBandSettlesEarlier) {
  // 5 % band: exp(-t/tau) = 0.05  <=>  t = tau ln 20.
  const Record rec = make_record(
      1001, [](double) { return 1.0; }, [](double t) { return 1.0 - std::exp(-t / kTau_s); });
  EXPECT_NEAR(settling_time_ms(rec.t, rec.r, rec.y, 0.0, std::nullopt, 0.05),
              1e3 * kTau_s * std::log(20.0), 1e-4);
}

// --- underdamped second order ----------------------------------------------------------------
// y = 1 - exp(-zeta wn t) sin(wd t + phi) / sqrt(1 - zeta^2), wd = wn sqrt(1 - zeta^2),
// phi = acos zeta; first peak at t_p = pi / wd with overshoot M_p = exp(-pi zeta / sqrt(1-zeta^2)).

TEST(TrackingMetrics, UnderdampedStepOvershootMatchesExpPiZeta) {
  constexpr double wn = 2.0 * kPi * 500.0;
  for (const double zeta : {0.1, 0.3, 0.7}) {
    const double root = std::sqrt(1.0 - zeta * zeta);
    const double wd = wn * root;
    const double phi = std::acos(zeta);
    const auto y = [&](double t) {
      return kX0_m + kA_m * (1.0 - std::exp(-zeta * wn * t) * std::sin(wd * t + phi) / root);
    };
    const Record rec = make_record(
        2501, [](double) { return kX0_m + kA_m; }, y);
    const StepMetrics m = step_metrics(rec.t, rec.r, rec.y, kX0_m);

    const double Mp = std::exp(-kPi * zeta / root);
    // The grid misses the peak by at most dt/2, where y' = 0, so the sampled peak is low by at
    // most 1/2 max|y''| (dt/2)^2, and |y''| <= A wn^2 exp(-zeta wn t) / sqrt(1 - zeta^2), whose
    // envelope at t_p - dt/2 is M_p exp(zeta wn dt/2) / sqrt(1 - zeta^2) (in units of A).
    const double y2_max = wn * wn * Mp * std::exp(zeta * wn * kDt_s / 2.0) / root;
    const double tol_pct = 100.0 * 0.5 * y2_max * (kDt_s / 2.0) * (kDt_s / 2.0);
    EXPECT_LE(m.overshoot_pct, 100.0 * Mp + 1e-9) << "zeta = " << zeta;
    EXPECT_GE(m.overshoot_pct, 100.0 * Mp - tol_pct) << "zeta = " << zeta;

    // Settling: the envelope exp(-zeta wn t) / sqrt(1 - zeta^2) enters the 2 % band at
    // t_env = ln(50 / sqrt(1 - zeta^2)) / (zeta wn), so the response settles no later; and where
    // it settles, it is on the band's edge (up to the chord's error, (dt^2/8) max|y''| < 1e-4 A).
    const double t_env_ms = 1e3 * std::log(50.0 / root) / (zeta * wn);
    ASSERT_TRUE(std::isfinite(m.settling_time_ms)) << "zeta = " << zeta;
    EXPECT_LE(m.settling_time_ms, t_env_ms + 1e-6) << "zeta = " << zeta;
    EXPECT_NEAR(std::abs(y(1e-3 * m.settling_time_ms) - (kX0_m + kA_m)), 0.02 * kA_m, 1e-4 * kA_m)
        << "zeta = " << zeta;
  }
}

TEST(TrackingMetrics, OvershootIsRelativeToTheFinalReferenceAndTheStepSize) {
  // A step down from 5 to 3 (S = -2): the measurement dips to 2.8, i.e. 0.2 past the target,
  // 10 % of |S|, then settles 0.01 *above* the target, which must not reduce the overshoot.
  const std::vector<double> t = {0.0, 1e-3, 2e-3, 3e-3, 4e-3};
  const std::vector<double> r = {3.0, 3.0, 3.0, 3.0, 3.0};
  const std::vector<double> y = {5.0, 3.5, 2.8, 3.05, 3.01};
  EXPECT_NEAR(overshoot_pct(r, y, 5.0), 10.0, 1e-12);
  EXPECT_NEAR(final_error(r, y), -0.01, 1e-15);
  EXPECT_NEAR(max_error(r, y), 2.0, 1e-15);
  // Settling: last sample outside +-0.04 of 3 is 3.05 at 3 ms; the next is inside; the entry at
  // 3.04 lies a quarter of the way from 3.05 to 3.01, at 3.25 ms.
  EXPECT_NEAR(settling_time_ms(t, r, y, 5.0), 3.25, 1e-12);
}

TEST(TrackingMetrics, NeverSettlingGivesNaNAndJsonNull) {
  // A sustained +-5 % oscillation never stays inside the 2 % band.
  const Record rec = make_record(
      1000, [](double) { return kA_m; },
      [](double t) { return kA_m * (1.0 + 0.05 * std::cos(2.0 * kPi * 1e3 * t)); });
  const StepMetrics m = step_metrics(rec.t, rec.r, rec.y, 0.0);
  EXPECT_TRUE(std::isnan(m.settling_time_ms));
  EXPECT_NEAR(m.overshoot_pct, 5.0, 1e-9);  // cos reaches 1 on the grid at t = 0, 1 ms, ...
  const nlohmann::json j = to_json(m);
  EXPECT_TRUE(j.at("settling_time_ms").is_null());
  EXPECT_TRUE(j.at("overshoot_pct").is_number());
  for (const char* key : {"overshoot_pct", "rms_error", "max_error", "final_error"})
    EXPECT_TRUE(j.contains(key)) << key;
}

TEST(TrackingMetrics, InsideTheBandThroughoutSettlesAtOnce) {
  const std::vector<double> t = {0.0, 1e-3, 2e-3};
  const std::vector<double> r = {1.0, 1.0, 1.0};
  const std::vector<double> y = {0.99, 1.01, 1.0};
  EXPECT_EQ(settling_time_ms(t, r, y, 0.0), 0.0);
}

TEST(TrackingMetrics, RampWithConstantLagHasErrorVTau) {
  // y(t) = r(t - tau) on a ramp r = V t: the error is V tau everywhere (paper 001 section V's
  // 2 m/s ramp; a 50 ms lag gives its 0.1 m).
  constexpr double V = 2.0, tau = 0.05;
  const Record rec = make_record(
      5000, [](double t) { return V * t; }, [](double t) { return V * (t - tau); });
  const double e = V * tau;
  EXPECT_NEAR(rms_error(rec.r, rec.y), e, 1e-12);
  EXPECT_NEAR(max_error(rec.r, rec.y), e, 1e-12);
  EXPECT_NEAR(final_error(rec.r, rec.y), e, 1e-12);
}

// --- periodic --------------------------------------------------------------------------------

TEST(TrackingMetrics, SineErrorHasRmsAmplitudeOverSqrt2AfterTheTransient) {
  // r = A sin(w t); after the transient the loop lags with error E sin(w t + 0.3); during the
  // transient the error is a large 5 E that must not count. 100 Hz at 50 kHz: 500 samples per
  // period, over which sum(sin^2) = 250 exactly (discrete orthogonality), so RMS = E / sqrt 2.
  constexpr double F = 100.0, E = 0.2e-6, transient_s = 0.02;
  const double w = 2.0 * kPi * F;
  const Record rec = make_record(
      5000, [&](double t) { return kA_m * std::sin(w * t); },
      [&](double t) {
        const double e = t < transient_s - 0.5 * kDt_s ? 5.0 * E : E * std::sin(w * t + 0.3);
        return kA_m * std::sin(w * t) - e;
      });

  const PeriodicMetrics m = periodic_metrics(rec.t, rec.r, rec.y, transient_s, 1.0 / F);
  EXPECT_NEAR(m.rms_error, E / std::sqrt(2.0), 1e-9 * E);
  // The grid comes within half a sample (pi/500 rad) of the error's peak.
  EXPECT_LE(m.max_error, E * (1.0 + 1e-9));
  EXPECT_GE(m.max_error, E * std::cos(kPi / 500.0) * (1.0 - 1e-9));
  EXPECT_EQ(m.samples, 4000U);  // 8 whole periods after 20 ms of a 100 ms record
  EXPECT_NEAR(m.window_start_s, transient_s, 1e-12);

  // A transient that is not a whole number of periods: the window is cut to 7 whole periods
  // (floor((100 - 23.7) ms / 10 ms)), and the RMS is still exactly E / sqrt 2.
  const PeriodicMetrics m7 = periodic_metrics(rec.t, rec.r, rec.y, 0.0237, 1.0 / F);
  EXPECT_EQ(m7.samples, 3500U);
  EXPECT_NEAR(m7.rms_error, E / std::sqrt(2.0), 1e-9 * E);

  // Without the transient window the 5 E stretch dominates: 20 % of samples at 5 E and 80 % at
  // RMS E / sqrt 2 give sqrt(0.2 * 25 + 0.8 * 0.5) E.
  EXPECT_NEAR(rms_error(rec.r, rec.y), std::sqrt(0.2 * 25.0 + 0.8 * 0.5) * E, 1e-9 * E);
}

TEST(TrackingMetrics, PeriodicWindowWithoutPeriodUsesEverySampleAfterTheTransient) {
  const Record rec = make_record(
      100, [](double) { return 0.0; }, [](double t) { return t < 1e-3 - 0.5 * kDt_s ? 1.0 : 0.5; });
  const PeriodicMetrics m = periodic_metrics(rec.t, rec.r, rec.y, 1e-3);
  EXPECT_EQ(m.samples, 50U);  // samples 50..99: t = 1 ms .. 1.98 ms
  EXPECT_NEAR(m.rms_error, 0.5, 1e-15);
  EXPECT_NEAR(m.window_end_s, 99 * kDt_s, 1e-15);
  const nlohmann::json j = to_json(m);
  EXPECT_EQ(j.at("samples").get<std::size_t>(), 50U);
}

// --- bad records -------------------------------------------------------------------------------

void expect_rejected(const std::function<void()>& f, const std::vector<std::string>& needles) {
  try {
    f();
    ADD_FAILURE() << "no exception; expected one mentioning " << needles.front();
  } catch (const std::invalid_argument& e) {
    for (const std::string& n : needles) {
      EXPECT_NE(std::string(e.what()).find(n), std::string::npos)
          << "message \"" << e.what() << "\" lacks \"" << n << "\"";
    }
  }
}

TEST(TrackingMetrics, RejectsRecordsItCannotMeasureSayingWhy) {
  const std::vector<double> t = {0.0, 1.0, 2.0, 3.0};
  const std::vector<double> r = {1.0, 1.0, 1.0, 1.0};
  const std::vector<double> y = {0.0, 0.5, 0.9, 1.0};
  const std::vector<double> short_y = {0.0, 0.5};
  const std::vector<double> nan_y = {0.0, 0.5, 0.9, std::numeric_limits<double>::quiet_NaN()};
  const std::vector<double> bad_t = {0.0, 1.0, 1.0, 3.0};
  const std::vector<double> empty;

  expect_rejected([&] { (void)rms_error(r, short_y); }, {"4 samples", "2"});
  expect_rejected([&] { (void)rms_error(empty, empty); }, {"empty"});
  expect_rejected([&] { (void)max_error(r, nan_y); }, {"measurement[3]", "nan", "finite"});
  expect_rejected([&] { (void)settling_time_ms(bad_t, r, y, 0.0); }, {"increase strictly", "t[2]"});
  expect_rejected([&] { (void)step_metrics(t, r, y, 1.0); }, {"step of zero"});
  expect_rejected([&] { (void)settling_time_ms(t, r, y, 0.0, std::nullopt, 0.0); },
                  {"band", "> 0"});
  expect_rejected([&] { (void)settling_time_ms(t, r, y, 0.0, 5.0); }, {"outside the record"});
  expect_rejected([&] { (void)periodic_metrics(t, r, y, 10.0); },
                  {"no sample after the transient"});
  expect_rejected([&] { (void)periodic_metrics(t, r, y, -1.0); }, {"transient", ">= 0"});
  expect_rejected([&] { (void)periodic_metrics(t, r, y, 0.0, 10.0); }, {"less than one period"});
  expect_rejected([&] { (void)periodic_metrics(t, r, y, 0.0, 0.0); }, {"period", "> 0"});
}

}  // namespace
}  // namespace nanoloop::daemon

namespace nanoloop::daemon {
namespace {

TEST(MoveStart, AStepStartsAtItsJumpOtherKindsOneSampleBeforeAndAnyAxisCounts) {
  // Axis 0 holds 0 until sample 5; axis 1 holds 2 until sample 7.
  const auto ref = [](std::size_t k, std::size_t i) {
    return i == 0 ? (k < 5 ? 0.0 : 1e-4) : (k < 7 ? 2.0 : 2.5);
  };
  const std::vector<double> start0 = {0.0};
  EXPECT_EQ(move_start(10, ref, start0, 0, false), std::optional<std::size_t>(5));
  EXPECT_EQ(move_start(10, ref, start0, 0, true), std::optional<std::size_t>(4));
  EXPECT_EQ(move_start(10, ref, start0, 5, true),
            std::optional<std::size_t>(5));  // not before from
  // Two axes: the first to move.
  const std::vector<double> start2 = {1e-4, 2.0};
  EXPECT_EQ(move_start(10, ref, start2, 0, false),
            std::optional<std::size_t>(0));  // axis 0 differs at once
  const std::vector<double> start_y = {0.0, 2.0};
  EXPECT_EQ(move_start(10, ref, start_y, 0, false), std::optional<std::size_t>(5));
  EXPECT_EQ(move_start(5, ref, start0, 0, false), std::nullopt);  // never moves in the record
}

}  // namespace
}  // namespace nanoloop::daemon
