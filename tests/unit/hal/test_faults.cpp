// Fault injection: every kind gives the specified value and status inside its window
// [t_start, t_end) and changes nothing outside it. Reference: a twin backend with the same
// configuration and seed but no faults, run in lock step (the plants are deterministic, so
// outside the window the two must agree bit for bit).

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <vector>

#include "nanoloop/hal/sim_backend.hpp"

namespace nanoloop::hal {
namespace {

constexpr double kT = 1e-3;  // 1 kHz: the window [10 ms, 20 ms) is cycles 10..19
constexpr int kStart = 10;
constexpr int kEnd = 20;
constexpr int kCycles = 40;

SimConfig mass_config(std::vector<FaultSpec> faults) {
  PointMassSpec m;  // 1.5 kg, ideal +-10 m position sensor
  return {5, {{"mass", m}}, std::move(faults)};
}

struct Cycle {
  Sample sample;
  CycleStatus status;
};

// Runs `cycles` cycles, force given per cycle; records what read_inputs returned.
std::vector<Cycle> run(SimBackend& b, const std::function<double(int)>& force,
                       int cycles = kCycles) {
  b.open();
  std::vector<Cycle> log;
  std::vector<Sample> in(b.inputs().size());
  std::vector<double> out(b.outputs().size(), 0.0);
  for (int k = 0; k < cycles; ++k) {
    const CycleStatus st = b.read_inputs(in);
    log.push_back({in[0], st});
    out[0] = force(k);
    EXPECT_TRUE(b.write_outputs(out).ok());
  }
  return log;
}

const auto kConstantForce = [](int) { return 1.0; };  // x = (kT)^2 / (2 m): grows from 0

struct Runs {
  std::vector<Cycle> faulty;
  std::vector<Cycle> twin;
};

Runs run_with(const FaultSpec& f, const std::function<double(int)>& force = kConstantForce) {
  SimBackend faulty(mass_config({f}), kT);
  SimBackend twin(mass_config({}), kT);
  return {run(faulty, force), run(twin, force)};
}

FaultSpec input_fault(FaultKind kind, double parameter = 0.0) {
  return {"mass.position", kind, 0.010, 0.020, parameter};
}

void expect_untouched_outside_window(const Runs& r) {
  for (int k = 0; k < kCycles; ++k) {
    if (k >= kStart && k < kEnd) continue;
    const auto i = static_cast<std::size_t>(k);
    EXPECT_EQ(r.faulty[i].sample.value, r.twin[i].sample.value) << "k = " << k;
    EXPECT_EQ(r.faulty[i].sample.status, SampleStatus::kOk) << "k = " << k;
    EXPECT_FALSE(r.faulty[i].status.slow_cycle) << "k = " << k;
  }
}

TEST(Faults, DropoutIsStaleWithTheLastDeliveredValueInsideTheWindowOnly) {
  const Runs r = run_with(input_fault(FaultKind::kDropout));
  expect_untouched_outside_window(r);
  for (int k = kStart; k < kEnd; ++k) {
    const auto i = static_cast<std::size_t>(k);
    EXPECT_EQ(r.faulty[i].sample.status, SampleStatus::kStale) << "k = " << k;
    EXPECT_EQ(r.faulty[i].sample.value, r.twin[kStart - 1].sample.value) << "k = " << k;
  }
  EXPECT_GT(r.twin[kStart - 1].sample.value, 0.0);  // the held value is a real one
}

TEST(Faults, StuckSensorReadsTheParameterWithStatusOk) {
  const Runs r = run_with(input_fault(FaultKind::kStuck, 0.5));
  expect_untouched_outside_window(r);
  for (int k = kStart; k < kEnd; ++k) {
    const auto i = static_cast<std::size_t>(k);
    EXPECT_EQ(r.faulty[i].sample.value, 0.5) << "k = " << k;
    EXPECT_EQ(r.faulty[i].sample.status, SampleStatus::kOk) << "k = " << k;
  }
}

TEST(Faults, StuckOutsideTheChannelRangeIsOutOfRange) {
  const Runs r = run_with(input_fault(FaultKind::kStuck, 12.0));  // the sensor's range is +-10 m
  expect_untouched_outside_window(r);
  EXPECT_EQ(r.faulty[kStart].sample.status, SampleStatus::kOutOfRange);
}

TEST(Faults, NanIsNanWithStatusFault) {
  const Runs r = run_with(input_fault(FaultKind::kNan));
  expect_untouched_outside_window(r);
  for (int k = kStart; k < kEnd; ++k) {
    const auto i = static_cast<std::size_t>(k);
    EXPECT_TRUE(std::isnan(r.faulty[i].sample.value)) << "k = " << k;
    EXPECT_EQ(r.faulty[i].sample.status, SampleStatus::kFault) << "k = " << k;
  }
}

TEST(Faults, SaturationClipsAtTheLevelAndReportsOutOfRangeWhileClipping) {
  // x_k = F (k T)^2 / (2 m) = (k T)^2 / 3 for F = 1 N, m = 1.5 kg: 4.8e-5 at k = 12, 5.6e-5 at k =
  // 13, so a 5e-5 m level clips from k = 13.
  const double level = 5e-5;
  const Runs r = run_with(input_fault(FaultKind::kSaturation, level));
  expect_untouched_outside_window(r);
  for (int k = kStart; k < kEnd; ++k) {
    const auto i = static_cast<std::size_t>(k);
    const double x = r.twin[i].sample.value;
    EXPECT_NEAR(x, (k * kT) * (k * kT) / 3.0, 1e-15);
    if (k < 13) {
      EXPECT_EQ(r.faulty[i].sample.value, x) << "k = " << k;
      EXPECT_EQ(r.faulty[i].sample.status, SampleStatus::kOk) << "k = " << k;
    } else {
      EXPECT_EQ(r.faulty[i].sample.value, level) << "k = " << k;
      EXPECT_EQ(r.faulty[i].sample.status, SampleStatus::kOutOfRange) << "k = " << k;
    }
  }
}

TEST(Faults, SaturationClipsANegativeExcursionAtMinusTheLevel) {
  // The mirror image: F = -1 N gives x_k = -(k T)^2 / 3, past -5e-5 m from k = 13, where the
  // sample must read -level (not +level) and be out of range.
  const double level = 5e-5;
  const Runs r = run_with(input_fault(FaultKind::kSaturation, level), [](int) { return -1.0; });
  expect_untouched_outside_window(r);
  for (int k = kStart; k < kEnd; ++k) {
    const auto i = static_cast<std::size_t>(k);
    const double x = r.twin[i].sample.value;
    EXPECT_NEAR(x, -(k * kT) * (k * kT) / 3.0, 1e-15);
    if (k < 13) {
      EXPECT_EQ(r.faulty[i].sample.value, x) << "k = " << k;
      EXPECT_EQ(r.faulty[i].sample.status, SampleStatus::kOk) << "k = " << k;
    } else {
      EXPECT_EQ(r.faulty[i].sample.value, -level) << "k = " << k;
      EXPECT_EQ(r.faulty[i].sample.status, SampleStatus::kOutOfRange) << "k = " << k;
    }
  }
}

TEST(Faults, SlowCycleIsReportedWithItsLatencyAndTouchesNoSample) {
  const Runs r = run_with({"", FaultKind::kSlowCycle, 0.010, 0.020, 2e-3});
  expect_untouched_outside_window(r);
  for (int k = 0; k < kCycles; ++k) {
    const auto i = static_cast<std::size_t>(k);
    const bool inside = k >= kStart && k < kEnd;
    EXPECT_EQ(r.faulty[i].status.slow_cycle, inside) << "k = " << k;
    EXPECT_EQ(r.faulty[i].status.extra_latency_s, inside ? 2e-3 : 0.0) << "k = " << k;
    EXPECT_EQ(r.faulty[i].sample.value, r.twin[i].sample.value) << "k = " << k;
    EXPECT_EQ(r.faulty[i].sample.status, SampleStatus::kOk);
  }
}

TEST(Faults, NoiseBurstAddsNoiseOfTheGivenSigmaInsideTheWindowOnly) {
  const double sigma = 1e-3;  // m
  const int n = 10000;
  SimBackend faulty(
      mass_config({{"mass.position", FaultKind::kNoiseBurst, 0.1, 0.1 + n * kT, sigma}}), kT);
  SimBackend twin(mass_config({}), kT);
  const int cycles = 100 + n + 100;
  const auto a = run(
      faulty, [](int) { return 0.0; }, cycles);
  const auto b = run(
      twin, [](int) { return 0.0; }, cycles);
  double sum2 = 0.0;
  for (int k = 0; k < cycles; ++k) {
    const auto i = static_cast<std::size_t>(k);
    const double d = a[i].sample.value - b[i].sample.value;
    if (k < 100 || k >= 100 + n) {
      EXPECT_EQ(d, 0.0) << "k = " << k;
    } else {
      sum2 += d * d;
      EXPECT_EQ(a[i].sample.status, SampleStatus::kOk);
    }
  }
  // Standard deviation within 5 standard errors, sigma / sqrt(2 n) = 0.7 %.
  EXPECT_NEAR(std::sqrt(sum2 / n), sigma, 5.0 * sigma / std::sqrt(2.0 * n));
}

// --- faults on the actuator: compared with a twin commanded what the fault makes the plant see.

void expect_same_positions(const std::vector<Cycle>& a, const std::vector<Cycle>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i)
    EXPECT_EQ(a[i].sample.value, b[i].sample.value) << "k = " << i;
}

TEST(Faults, StuckActuatorAppliesTheParameterInsideTheWindow) {
  SimBackend faulty(mass_config({{"mass.force", FaultKind::kStuck, 0.010, 0.020, 2.0}}), kT);
  SimBackend twin(mass_config({}), kT);
  const auto a = run(faulty, kConstantForce);
  const auto b = run(twin, [](int k) { return k >= kStart && k < kEnd ? 2.0 : 1.0; });
  expect_same_positions(a, b);
}

TEST(Faults, ActuatorDropoutKeepsThePreviousValue) {
  SimBackend faulty(mass_config({{"mass.force", FaultKind::kDropout, 0.010, 0.020, 0.0}}), kT);
  SimBackend twin(mass_config({}), kT);
  // Commanded 1 N, then 3 N from cycle 12: the writes of cycles 10..19 are lost, so the plant
  // keeps the 1 N of cycle 9 until cycle 20.
  const auto cmd = [](int k) { return k < 12 ? 1.0 : 3.0; };
  const auto a = run(faulty, cmd);
  const auto b = run(twin, [](int k) { return k < kEnd ? 1.0 : 3.0; });
  expect_same_positions(a, b);
}

TEST(Faults, ActuatorSaturationClipsWhatThePlantReceives) {
  SimBackend faulty(mass_config({{"mass.force", FaultKind::kSaturation, 0.010, 0.020, 0.5}}), kT);
  SimBackend twin(mass_config({}), kT);
  const auto a = run(faulty, kConstantForce);
  const auto b = run(twin, [](int k) { return k >= kStart && k < kEnd ? 0.5 : 1.0; });
  expect_same_positions(a, b);
}

TEST(Faults, ActuatorSaturationClipsANegativeCommandAtMinusTheLevel) {
  SimBackend faulty(mass_config({{"mass.force", FaultKind::kSaturation, 0.010, 0.020, 0.5}}), kT);
  SimBackend twin(mass_config({}), kT);
  const auto a = run(faulty, [](int) { return -1.0; });
  const auto b = run(twin, [](int k) { return k >= kStart && k < kEnd ? -0.5 : -1.0; });
  expect_same_positions(a, b);
}

TEST(Faults, ActuatorNoiseBurstStartsExactlyAtTheWindow) {
  SimBackend faulty(mass_config({{"mass.force", FaultKind::kNoiseBurst, 0.010, 0.020, 0.1}}), kT);
  SimBackend twin(mass_config({}), kT);
  const auto a = run(faulty, kConstantForce);
  const auto b = run(twin, kConstantForce);
  // The force of cycle 10 shows in the position of cycle 11.
  for (int k = 0; k <= kStart; ++k)
    EXPECT_EQ(a[static_cast<std::size_t>(k)].sample.value,
              b[static_cast<std::size_t>(k)].sample.value);
  EXPECT_NE(a[kStart + 1].sample.value, b[kStart + 1].sample.value);
}

TEST(Faults, ScheduleErrorsNameTheEntryAndField) {
  const auto message = [](const FaultSpec& f) -> std::string {
    try {
      SimBackend b(mass_config({f}), kT);
    } catch (const OptionError& e) {
      return e.what();
    }
    return "no error";
  };
  const std::string unknown = message({"mass.positon", FaultKind::kDropout, 0.0, 1.0, 0.0});
  EXPECT_NE(unknown.find("faults[0].channel"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("mass.positon"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("mass.position"), std::string::npos) << unknown;  // the list of channels
  const std::string nan_out = message({"mass.force", FaultKind::kNan, 0.0, 1.0, 0.0});
  EXPECT_NE(nan_out.find("faults[0].kind"), std::string::npos) << nan_out;
  const std::string window = message({"mass.position", FaultKind::kDropout, 1.0, 0.5, 0.0});
  EXPECT_NE(window.find("faults[0].t-end-s"), std::string::npos) << window;
  const std::string sigma = message({"mass.position", FaultKind::kNoiseBurst, 0.0, 1.0, -1.0});
  EXPECT_NE(sigma.find("faults[0].parameter"), std::string::npos) << sigma;
}

}  // namespace
}  // namespace nanoloop::hal
