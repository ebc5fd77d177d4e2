// The safety state machine of LoopCore (issue 4), driven through the simulated backend's fault
// injection: every trip puts the safe value on the actuator in the cycle it is detected, keeps it
// there, and records the cause; only an explicit reset leaves FAULT.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/hal/registry.hpp"
#include "support/fsm_test_config.hpp"

namespace nanoloop::daemon {
namespace {

constexpr double kRate = 50000;
constexpr std::uint64_t kFaultCycle = 2500;  // t_start = 50 ms
constexpr double kSafe = 0.01;               // A: a non-zero safe value, so "safe" is visible

// The FSM axis with what the trips need: a dead time in the design, following-error,
// saturation and staleness limits, ten overruns in a row allowed, and the non-zero kSafe.
std::string config(const std::string& faults, const std::string& output = "[-2, 2]") {
  return test::fsm_test_config({.realtime = "    max-consecutive-overruns: 10\n",
                                .backend_options = faults,
                                .controller = "      delay: 1.0e-4\n",
                                .output = output,
                                .following_error = "0.005",
                                .limits = "      saturation-time: 0.01\n"
                                          "      stale-cycles: 5\n",
                                .safe_output = "0.01"});
}

std::string fault(const std::string& kind, double parameter,
                  const std::string& channel = "fsm.x.angle") {
  return "    faults:\n      - channel: " + channel + "\n        kind: " + kind +
         "\n        t-start-s: 0.05\n        t-end-s: 0.06\n        parameter: " +
         std::to_string(parameter) + "\n";
}

// Wraps the sim backend: records what was written, can fail a read.
class Recording final : public hal::Backend {
 public:
  explicit Recording(std::unique_ptr<hal::Backend> inner) : inner_(std::move(inner)) {}
  std::string_view kind() const noexcept override { return inner_->kind(); }
  std::span<const hal::ChannelInfo> inputs() const noexcept override { return inner_->inputs(); }
  std::span<const hal::ChannelInfo> outputs() const noexcept override { return inner_->outputs(); }
  double sample_period_s() const noexcept override { return inner_->sample_period_s(); }
  void open() override { inner_->open(); }
  void close() noexcept override { inner_->close(); }
  bool is_open() const noexcept override { return inner_->is_open(); }
  hal::CycleStatus read_inputs(std::span<hal::Sample> s) noexcept override {
    hal::CycleStatus st = inner_->read_inputs(s);
    if (reads_++ == fail_read_at) st.error = hal::BackendError::kIoError;
    return st;
  }
  hal::CycleStatus write_outputs(std::span<const double> v) noexcept override {
    written.assign(v.begin(), v.end());
    return inner_->write_outputs(v);
  }
  std::vector<double> written;
  std::uint64_t fail_read_at = ~0ULL;

 private:
  std::unique_ptr<hal::Backend> inner_;
  std::uint64_t reads_ = 0;
};

struct Trace {
  std::vector<AxisState> state;
  std::vector<FaultCause> cause;
  std::vector<double> written;  // what the backend received for fsm.x.current
};

// Arms, waits for RUNNING before the fault window, holds a 0.1 mrad set-point, runs `cycles`.
Trace run(const std::string& text, std::uint64_t cycles = 4000, std::uint64_t fail_read_at = ~0ULL,
          const std::vector<std::pair<std::uint64_t, Command>>& commands = {}) {
  const Config c = load_config_text(text, "safety.yaml");
  auto backend = std::make_unique<Recording>(hal::BackendRegistry::with_builtin_backends().create(
      c.backend_type, c.backend_options, {c.period_s()}));
  backend->fail_read_at = fail_read_at;
  backend->open();
  LoopCore::Options opt;
  opt.arm_cycles = 10;
  LoopCore core(loop_setup(c), *backend, opt);
  const std::size_t current = *hal::find_channel(backend->outputs(), "fsm.x.current");
  Trace t;
  for (std::uint64_t k = 0; k < cycles; ++k) {
    if (k == 1) core.apply(Command{.kind = Command::Kind::kArm});
    if (k == 100) core.apply(Command{.kind = Command::Kind::kSetpoint, .value = 1e-4});
    for (const auto& [at, cmd] : commands)
      if (at == k) core.apply(cmd);
    core.step();
    t.state.push_back(core.state(0));
    t.cause.push_back(core.fault_cause(0));
    t.written.push_back(backend->written[current]);
  }
  return t;
}

// The trip happens at cycle `trip`: running before, FAULT with `cause` from then on, and the
// actuator receives the safe value in that very cycle and every one after.
void expect_trip_at(const Trace& t, std::uint64_t trip, FaultCause cause) {
  ASSERT_LT(trip, t.state.size());
  for (std::uint64_t k = 20; k < trip; ++k) {
    ASSERT_EQ(t.state[k], AxisState::kRunning) << "cycle " << k;
    ASSERT_NE(t.written[k], kSafe) << "cycle " << k << ": the controller should be acting";
  }
  for (std::uint64_t k = trip; k < t.state.size(); ++k) {
    ASSERT_EQ(t.state[k], AxisState::kFault) << "cycle " << k;
    ASSERT_EQ(t.cause[k], cause) << "cycle " << k;
    ASSERT_EQ(t.written[k], kSafe) << "cycle " << k;
  }
}

// One input and one output with the FSM's channel names, and the measurement the test sets:
// errors exactly at a limit, which no plant gives.
class Scripted final : public hal::Backend {
 public:
  std::string_view kind() const noexcept override { return "scripted"; }
  std::span<const hal::ChannelInfo> inputs() const noexcept override { return {&in_, 1}; }
  std::span<const hal::ChannelInfo> outputs() const noexcept override { return {&out_, 1}; }
  double sample_period_s() const noexcept override { return 1.0 / kRate; }
  void open() override { open_ = true; }
  void close() noexcept override { open_ = false; }
  bool is_open() const noexcept override { return open_; }
  hal::CycleStatus read_inputs(std::span<hal::Sample> s) noexcept override {
    s[0] = {measurement, hal::SampleStatus::kOk};
    return {};
  }
  hal::CycleStatus write_outputs(std::span<const double>) noexcept override { return {}; }
  double measurement = 0.0;

 private:
  hal::ChannelInfo in_{"fsm.x.angle", hal::Direction::kInput, "rad", {}, {}};
  hal::ChannelInfo out_{"fsm.x.current", hal::Direction::kOutput, "A", {}, {}};
  bool open_ = false;
};

TEST(Safety, FollowingErrorEqualToTheLimitIsAllowedAndTheNextDoubleAboveTrips) {
  // "following-error: 0.005" is the largest error allowed: |r - y| = 0.005 runs, anything above
  // trips. The reference stays 0 (RUNNING from the start, no set-point), so the error is -y
  // exactly, on both sides.
  const Config c = load_config_text(config(""), "safety.yaml");
  ASSERT_EQ(c.axes[0].following_error_max, 0.005);
  Scripted b;
  LoopCore core(loop_setup(c), b, LoopCore::Options{.start_running = true});
  for (const double y : {-0.005, 0.005, -0.005}) {
    b.measurement = y;
    core.step();
    ASSERT_EQ(core.last().axes[0].sample.error, -y);
    ASSERT_EQ(core.state(0), AxisState::kRunning)
        << "error " << -y << " is at the limit, not over it";
  }
  b.measurement = -std::nextafter(0.005, 1.0);
  core.step();
  EXPECT_EQ(core.state(0), AxisState::kFault);
  EXPECT_EQ(core.fault_cause(0), FaultCause::kFollowingError);
  // And on the negative side, from a fresh start.
  LoopCore again(loop_setup(c), b, LoopCore::Options{.start_running = true});
  b.measurement = std::nextafter(0.005, 1.0);
  again.step();
  EXPECT_EQ(again.fault_cause(0), FaultCause::kFollowingError);
}

TEST(Safety, SensorDropoutLongerThanStaleCyclesTrips) {
  // Stale from cycle 2500; stale-cycles: 5 allows five, the sixth trips.
  expect_trip_at(run(config(fault("dropout", 0))), kFaultCycle + 5, FaultCause::kSensor);
}

TEST(Safety, NanSampleTripsAfterTheAllowanceAndNeverReachesTheController) {
  const Trace t = run(config(fault("nan", 0)));
  expect_trip_at(t, kFaultCycle + 5, FaultCause::kSensor);
  for (std::uint64_t k = kFaultCycle; k < kFaultCycle + 5; ++k)
    EXPECT_TRUE(std::isfinite(t.written[k]));
}

TEST(Safety, SensorAtItsRangeLimitTrips) {
  // Clipped to 5e-5 rad while the mirror sits at 1e-4: out_of_range.
  expect_trip_at(run(config(fault("saturation", 5e-5))), kFaultCycle + 5, FaultCause::kSensor);
}

TEST(Safety, StuckSensorShowsAsFollowingError) {
  // A stuck sensor reports ok; reading 10 mrad against a 0.1 mrad reference is a following
  // error of 9.9 mrad > 5 mrad: trips in the first stuck cycle.
  expect_trip_at(run(config(fault("stuck", 0.01))), kFaultCycle, FaultCause::kFollowingError);
}

TEST(Safety, NoiseBurstTripsOnFollowingError) {
  const Trace t = run(config(fault("noise-burst", 0.02)));
  std::uint64_t trip = 0;
  while (trip < t.state.size() && t.state[trip] != AxisState::kFault) ++trip;
  ASSERT_GE(trip, kFaultCycle);
  ASSERT_LT(trip, kFaultCycle + 50);  // |N(0, 20 mrad)| > 5 mrad has probability 0.8 per cycle
  expect_trip_at(t, trip, FaultCause::kFollowingError);
}

TEST(Safety, TenSlowCyclesInARowTripOnOverrun) {
  expect_trip_at(run(config(fault("slow-cycle", 1e-3, "\"\""))), kFaultCycle + 9,
                 FaultCause::kOverrun);
}

TEST(Safety, OutputSaturatedLongerThanItsLimitTrips) {
  // Output limited to [0.005, 0.3] A: holding 0.1 mrad needs 1e-4 / 0.0957 = 1 mA, so the
  // controller pins the output at 5 mA once the mirror has settled (0.48 mrad, a following error
  // well inside 5 mrad); 0.01 s = 500 cycles of saturation later it trips.
  const Trace t = run(config("", "[0.005, 0.3]"), 4000);
  std::uint64_t trip = 0;
  while (trip < t.state.size() && t.state[trip] != AxisState::kFault) ++trip;
  ASSERT_LT(trip, t.state.size());
  std::uint64_t first_sat = trip;
  while (first_sat > 0 && t.written[first_sat - 1] == 0.005) --first_sat;
  // 500 saturated cycles at 5 mA, the 501st (> 500) trips and already writes the safe value.
  EXPECT_EQ(trip - first_sat, 500u);
  EXPECT_EQ(t.cause.back(), FaultCause::kSaturation);
  for (std::uint64_t k = trip; k < t.state.size(); ++k) ASSERT_EQ(t.written[k], kSafe);
}

TEST(Safety, BackendReadErrorTripsInTheSameCycle) {
  expect_trip_at(run(config(""), 3000, kFaultCycle), kFaultCycle, FaultCause::kBackend);
}

TEST(Safety, FaultIsLatchedUntilAnExplicitReset) {
  // The dropout ends at 60 ms; the axis stays in FAULT until reset-fault, then DISABLED, and a
  // new arm brings it back to RUNNING.
  const Trace t = run(config(fault("dropout", 0)), 6000, ~0ULL,
                      {{4000, Command{.kind = Command::Kind::kArm}},  // ignored in FAULT
                       {4500, Command{.kind = Command::Kind::kResetFault}},
                       {5000, Command{.kind = Command::Kind::kArm}}});
  EXPECT_EQ(t.state[4400], AxisState::kFault);
  EXPECT_EQ(t.state[4600], AxisState::kDisabled);
  EXPECT_EQ(t.written[4600], kSafe);
  EXPECT_EQ(t.state[5005], AxisState::kArmed);
  EXPECT_EQ(t.state[5100], AxisState::kRunning);
}

TEST(Safety, CommandsOutsideRunningAreIgnoredAndCounted) {
  const Config c = load_config_text(config(""), "safety.yaml");
  auto b = hal::BackendRegistry::with_builtin_backends().create(c.backend_type, c.backend_options,
                                                                {c.period_s()});
  b->open();
  LoopCore core(loop_setup(c), *b);
  core.apply(Command{.kind = Command::Kind::kSetpoint, .value = 1e-4});  // DISABLED: ignored
  core.apply(Command{.kind = Command::Kind::kResetFault});               // not in FAULT: ignored
  core.apply(Command{.kind = Command::Kind::kArm, .axis = 7});           // no such axis
  EXPECT_EQ(core.counters().commands_ignored, 3u);
  EXPECT_EQ(core.counters().commands_applied, 0u);
  core.step();
  EXPECT_EQ(core.state(0), AxisState::kDisabled);
  EXPECT_EQ(core.axis(0).target(), 0.0);
}

TEST(Safety, ArmingIsBumplessAndStopRampsToTheSafeValue) {
  const Config c = load_config_text(config(""), "safety.yaml");
  auto b = hal::BackendRegistry::with_builtin_backends().create(c.backend_type, c.backend_options,
                                                                {c.period_s()});
  b->open();
  LoopCore::Options opt;
  opt.arm_cycles = 10;
  opt.stop_ramp_s = 0.01;  // 500 cycles
  LoopCore core(loop_setup(c), *b, opt);
  core.apply(Command{.kind = Command::Kind::kArm});
  std::vector<double> u;
  std::vector<AxisState> st;
  for (int k = 0; k < 40; ++k) {
    core.step();
    u.push_back(core.last().axes[0].sample.output);
    st.push_back(core.state(0));
  }
  // ARMED holds the safe value; the first RUNNING cycle outputs exactly it (the controller state
  // was set for it), after which the controller takes over smoothly.
  std::size_t first = 0;
  while (first < st.size() && st[first] != AxisState::kRunning) ++first;
  ASSERT_EQ(first, 9u);  // the 10th cycle of good sensor samples (arm_cycles = 10)
  for (std::size_t k = 0; k <= first; ++k) EXPECT_NEAR(u[k], kSafe, 1e-12) << k;
  for (std::size_t k = first + 1; k < u.size(); ++k)
    EXPECT_LT(std::abs(u[k] - u[k - 1]), 0.01) << k;
  core.apply(Command{.kind = Command::Kind::kSetpoint, .value = 2e-4});
  for (int k = 0; k < 2000; ++k) core.step();
  const double before = core.last().axes[0].sample.output;
  core.request_stop();
  double prev = before;
  int n = 0;
  while (!core.stopped()) {
    core.step();
    const double v = core.last().axes[0].sample.output;
    EXPECT_LE(std::abs(v - kSafe), std::abs(prev - kSafe) + 1e-12);  // monotone toward safe
    prev = v;
    ++n;
  }
  EXPECT_EQ(n, 500);
  EXPECT_EQ(prev, kSafe);
  EXPECT_EQ(core.state(0), AxisState::kDisabled);
}

}  // namespace
}  // namespace nanoloop::daemon
