// Sensor plausibility (limits.plausibility): the innovation, measurement minus the plant model's
// one-step prediction from the outputs actually written, beyond a bound for N cycles in a row
// trips with FaultCause::kPlausibility. Driven through the simulated FSM (paper 000 eq (1), dead
// time 1e-4 s) and its fault injection (hal/sim faults.hpp), at 5 kHz:
//   - a sensor frozen at its value, an output that never reaches the actuator: invisible at rest
//     (nothing moves either way), caught within N + 3 cycles of the first move;
//   - 0.5 A of noise on the output: caught within 100 cycles;
//   - a healthy run, 0.5 urad of sensor noise and two moves over 2 s: never trips.
//
// The bound comes from the configured noise, by analysis: the model's deadbeat predictor makes
// the innovation of a healthy plant e[k] = A(q) v[k], A(z) = 1 + a1 z^-1 + a2 z^-2 the discrete
// plant's denominator (plausibility.hpp), so sigma_e = sigma_v sqrt(1 + a1^2 + a2^2), with
// a1 = -2 r cos(theta), a2 = r^2 from the continuous poles -zeta w0 +- j w0 sqrt(1 - zeta^2)
// mapped by z = e^{sT}. Bound = 6 sigma_e: a healthy sample beyond it has probability 2e-9, three
// in a row (N = 3) far less over the 10000 cycles of the run.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <string>

#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/daemon/rt/alloc_counter.hpp"
#include "nanoloop/daemon/trip_report.hpp"

namespace nanoloop::daemon {
namespace {

constexpr double kRate = 5000.0;
constexpr double kT = 1.0 / kRate;
// The simulated FSM's x axis (hal/sim fsm.hpp defaults, paper 000 eq (1)).
constexpr double kW0 = 130.1;
constexpr double kZeta = 0.06;
constexpr double kSigmaV = 0.5e-6;  // rad, the sensor noise the runs configure
constexpr std::uint32_t kCycles = 3;
constexpr std::uint64_t kFaultCycle = 500;  // faults start at 0.1 s
constexpr std::uint64_t kMoveCycle = 600;   // the first move: a 5 mrad set-point
constexpr double kMove = 5e-3;

/// sqrt(1 + a1^2 + a2^2) of the discretized second-order plant.
double noise_gain() {
  const double r = std::exp(-kZeta * kW0 * kT);
  const double theta = kW0 * std::sqrt(1.0 - kZeta * kZeta) * kT;
  const double a1 = -2.0 * r * std::cos(theta);
  const double a2 = r * r;
  return std::sqrt(1.0 + a1 * a1 + a2 * a2);
}
double bound() { return 6.0 * kSigmaV * noise_gain(); }

std::string num(double v) {
  char b[40];
  std::snprintf(b, sizeof b, "%.17g", v);
  return b;
}

std::string config(const std::string& faults, const std::string& plausibility = "default") {
  // noise-density [rad/sqrt(Hz)] = sigma / sqrt(fs / 2) (hal/sim sensor.hpp).
  const double density = kSigmaV / std::sqrt(kRate / 2.0);
  const std::string p = plausibility == "default"
                            ? "      plausibility: {bound: " + num(bound()) +
                                  ", cycles: " + std::to_string(kCycles) + "}\n"
                            : plausibility;
  return "name: t\nloop:\n  rate-hz: 5000\nbackend:\n  type: sim\n  options:\n    seed: 7\n"
         "    plants:\n      - kind: fsm\n        sensor: {noise-density: " +
         num(density) + "}\n" + faults +
         R"(axes:
  - name: x
    sensor: fsm.x.angle
    actuator: fsm.x.current
    controller:
      method: pid-alpha
      plant-gain: 12.45
      plant-w0: 130.1
      plant-zeta: 0.06
      delay: 1.0e-4
      fc-hz: 100
      alpha: 3
    limits:
      reference: [-0.02, 0.02]
      output: [-2, 2]
      following-error: 0.01
)" + p + "    safe-output: 0\n";
}

std::string fault(const std::string& channel, const std::string& kind, double parameter) {
  return "    faults:\n      - {channel: " + channel + ", kind: " + kind +
         ", t-start-s: 0.1, parameter: " + num(parameter) + "}\n";
}

struct Outcome {
  std::uint64_t trip_cycle = 0;  // 0: none
  FaultCause cause = FaultCause::kNone;
  TripDetail detail{};
  double noise_gain = 0.0;
  double innovation_rms = 0.0;  // over the cycles from 50 on
};

// Arms at cycle 1, a 5 mrad set-point at kMoveCycle and back to 0 at 5000, `cycles` in all.
Outcome run(const std::string& text, std::uint64_t cycles) {
  Config c = load_config_text(text, "plausibility.yaml");
  auto backend = make_backend(c);  // gate_plant: the sim's own model of fsm.x
  backend->open();
  LoopCore::Options opt;
  opt.arm_cycles = 10;
  const LoopSetup setup = loop_setup(c);
  LoopCore core(setup, *backend, opt);
  Outcome r;
  double sum2 = 0.0;
  std::uint64_t n = 0;
  r.noise_gain = setup.axes[0].plausibility.noise_gain;
  for (std::uint64_t k = 0; k < cycles; ++k) {
    if (k == 1) core.apply(Command{.kind = Command::Kind::kArm});
    if (k == kMoveCycle) core.apply(Command{.kind = Command::Kind::kSetpoint, .value = kMove});
    if (k == 5000) core.apply(Command{.kind = Command::Kind::kSetpoint, .value = 0.0});
    core.step();
    if (k >= 50) {
      sum2 += core.innovation(0) * core.innovation(0);
      ++n;
      r.innovation_rms = std::sqrt(sum2 / static_cast<double>(n));
    }
    if (core.state(0) == AxisState::kFault) {
      r.trip_cycle = k;
      r.cause = core.fault_cause(0);
      r.detail = core.trip_detail(0);
      break;
    }
  }
  std::printf("trip: cycle %llu, cause %s, innovation %.3g, bound %.3g, innovation rms %.3g\n",
              static_cast<unsigned long long>(r.trip_cycle),
              std::string(to_string(r.cause)).c_str(), r.detail.value, r.detail.limit,
              r.innovation_rms);
  return r;
}

TEST(Plausibility, TheLoadersNoiseGainIsTheDiscretePlantsDenominatorNorm) {
  const Outcome r = run(config(""), 20);
  EXPECT_NEAR(r.noise_gain, noise_gain(), 1e-9 * noise_gain());
  // A fast-sampled second-order plant: close to sqrt(6), the second difference of the noise.
  EXPECT_NEAR(r.noise_gain, std::sqrt(6.0), 0.05);
}

TEST(Plausibility, AHealthyRunWithSensorNoiseNeverTrips) {
  const Outcome r = run(config(""), 10000);
  EXPECT_EQ(r.trip_cycle, 0u) << "tripped: " << to_string(r.cause) << ", innovation "
                              << r.detail.value << " over " << r.detail.limit;
  // The analysis holds: the innovation's deviation is sigma_v x the noise gain (9950 samples:
  // the estimate's own relative deviation is 1/sqrt(2 n) = 0.7 %), moves included.
  EXPECT_NEAR(r.innovation_rms, kSigmaV * noise_gain(), 0.05 * kSigmaV * noise_gain());
}

TEST(Plausibility, ASensorFrozenAtItsValueTripsAtTheFirstMove) {
  // At rest at 0 (the plant starts there and nothing moves it): the sensor freezes at its value.
  const Outcome r = run(config(fault("fsm.x.angle", "stuck", 0.0)), 2000);
  ASSERT_NE(r.trip_cycle, 0u) << "the frozen sensor was not caught";
  EXPECT_EQ(r.cause, FaultCause::kPlausibility);
  // Nothing to see before the move (the model predicts rest, the sensor says rest). From the move
  // on the controller pushes (its P action alone: > 1 A for 5 mrad at a 100 Hz crossover), the
  // model predicts about K w0 T^2 = 6.5e-5 rad of motion per ampere per cycle, the sensor shows
  // none: the innovation is beyond the 7e-6 rad bound from the first cycle the output reaches
  // the prediction (kMoveCycle + 1), so the N-th such cycle trips.
  EXPECT_GE(r.trip_cycle, kMoveCycle + 1);
  EXPECT_LE(r.trip_cycle, kMoveCycle + kCycles + 3);
  EXPECT_GT(std::abs(r.detail.value), r.detail.limit);
  EXPECT_DOUBLE_EQ(r.detail.limit, bound());
}

TEST(Plausibility, AnOutputThatNeverReachesTheActuatorTripsAtTheFirstMove) {
  // From 0.1 s on every write is lost: the plant keeps the last current (0, at rest).
  const Outcome r = run(config(fault("fsm.x.current", "dropout", 0.0)), 2000);
  ASSERT_NE(r.trip_cycle, 0u) << "the lost output was not caught";
  EXPECT_EQ(r.cause, FaultCause::kPlausibility);
  EXPECT_GE(r.trip_cycle, kMoveCycle + 1);
  // As the frozen sensor, with the sensor noise on top: one sample of it may interrupt the run
  // of N, hence N more cycles of allowance.
  EXPECT_LE(r.trip_cycle, kMoveCycle + 2 * kCycles + 3);
}

TEST(Plausibility, HalfAnAmpereOfOutputNoiseTripsWithin100Cycles) {
  // Output noise w of 0.5 A adds B(q) w to the innovation: sigma about 0.5 A x K w0 T^2 ~ 3e-5
  // rad, four times the bound; a sample is beyond it with probability ~0.75, three in a row
  // about every 2.4 cycles: 100 cycles without such a run has probability < 1e-10.
  const Outcome r = run(config(fault("fsm.x.current", "noise-burst", 0.5)), 2000);
  ASSERT_NE(r.trip_cycle, 0u) << "the output noise was not caught";
  EXPECT_EQ(r.cause, FaultCause::kPlausibility);
  EXPECT_GE(r.trip_cycle, kFaultCycle);
  EXPECT_LT(r.trip_cycle, kFaultCycle + 100);
}

TEST(Plausibility, OffByDefaultSoTheSameFaultsTripNothingWithoutIt) {
  // The faults nothing else catches: without the key the frozen sensor runs on (the following
  // error stays at the 5 mrad of the move, below its 10 mrad limit).
  const Outcome r = run(config(fault("fsm.x.angle", "stuck", 0.0), ""), 2000);
  EXPECT_EQ(r.trip_cycle, 0u) << to_string(r.cause);
}

TEST(Plausibility, BadKeysAreRefusedNamingThem) {
  const auto message = [](const std::string& p) {
    try {
      (void)load_config_text(config("", p), "p.yaml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  std::string m = message("      plausibility: {bound: 0, cycles: 3}\n");
  EXPECT_NE(m.find("limits.plausibility.bound"), std::string::npos) << m;
  m = message("      plausibility: {bound: 1.0e-5, cycles: 0}\n");
  EXPECT_NE(m.find("limits.plausibility.cycles"), std::string::npos) << m;
  m = message("      plausibility: {bound: 1.0e-5}\n");
  EXPECT_NE(m.find("cycles"), std::string::npos) << m;
  m = message("      plausibility: {bound: 1.0e-5, cycles: 3, sigma: 2}\n");
  EXPECT_NE(m.find("sigma"), std::string::npos) << m;
  m = message("      plausibility: 3\n");
  EXPECT_NE(m.find("limits.plausibility"), std::string::npos) << m;
}

TEST(Plausibility, TheCheckAllocatesNothingOnTheRtPath) {
  // Healthy cycles, the move, then the output noise and the trip: every path of the monitor.
  Config c = load_config_text(config(fault("fsm.x.current", "noise-burst", 0.5)), "p.yaml");
  auto backend = make_backend(c);
  backend->open();
  LoopCore::Options opt;
  opt.arm_cycles = 10;
  LoopCore core(loop_setup(c), *backend, opt);
  rt::AllocCounts inside{};
  for (std::uint64_t k = 0; k < 1000; ++k) {
    if (k == 1) core.apply(Command{.kind = Command::Kind::kArm});
    if (k == 400) core.apply(Command{.kind = Command::Kind::kSetpoint, .value = kMove});
    rt::ScopedAllocCount count;
    core.step();
    inside.allocations += count.counts().allocations;
  }
  EXPECT_EQ(core.fault_cause(0), FaultCause::kPlausibility);
  EXPECT_EQ(inside.allocations, 0u);
}

TEST(Plausibility, TheTripReportNamesTheCause) {
  EXPECT_EQ(to_string(FaultCause::kPlausibility), "plausibility");
  EXPECT_EQ(fault_cause_from("plausibility"), FaultCause::kPlausibility);
}

}  // namespace
}  // namespace nanoloop::daemon
