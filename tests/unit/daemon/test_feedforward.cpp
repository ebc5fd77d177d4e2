// The feedforward table in the loop (feedforward.hpp, LoopCore): u = [C(r - y) + ff[k]] with k
// the trajectory's sample index mod N, the swap of a new table exactly at a period boundary, the
// tables dropped when the move ends, the limits and trips in force as for any output, and no
// allocation on the RT path. The plant is a one-cycle-delayed static gain, y[n] = g u[n-1], the
// controller a PI; a twin RuntimeController with the same coefficients, fed the recorded reference
// and measurement, gives C(r - y), so every expected value is the controller's plus a table entry
// the test wrote itself.
#include <gtest/gtest.h>

#include <cmath>
#include <numeric>
#include <vector>

#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/daemon/rt/alloc_counter.hpp"

namespace nanoloop::daemon {
namespace {

constexpr double kRate = 10000.0;
constexpr std::uint32_t kN = 100;  // a 100 Hz triangle at 10 kHz: 100 samples per period
constexpr double kInf = std::numeric_limits<double>::infinity();

// y[n] = gain * u[n-1]; the sensor reports `stale` from cycle bad_from on.
class DelayedGain final : public hal::Backend {
 public:
  explicit DelayedGain(double gain) : gain_(gain) {}
  std::string_view kind() const noexcept override { return "delayed-gain"; }
  std::span<const hal::ChannelInfo> inputs() const noexcept override { return {&in_, 1}; }
  std::span<const hal::ChannelInfo> outputs() const noexcept override { return {&out_, 1}; }
  double sample_period_s() const noexcept override { return 1.0 / kRate; }
  void open() override { open_ = true; }
  void close() noexcept override { open_ = false; }
  bool is_open() const noexcept override { return open_; }
  hal::CycleStatus read_inputs(std::span<hal::Sample> s) noexcept override {
    const bool bad = cycle_++ >= bad_from;
    s[0] = {gain_ * last_u_, bad ? hal::SampleStatus::kStale : hal::SampleStatus::kOk};
    return {};
  }
  hal::CycleStatus write_outputs(std::span<const double> v) noexcept override {
    last_u_ = v[0];
    return {};
  }
  std::uint64_t bad_from = std::numeric_limits<std::uint64_t>::max();

 private:
  double gain_;
  double last_u_ = 0.0;
  std::uint64_t cycle_ = 0;
  hal::ChannelInfo in_{"y", hal::Direction::kInput, "m", {}, {}};
  hal::ChannelInfo out_{"u", hal::Direction::kOutput, "V", {}, {}};
  bool open_ = false;
};

// A PI, u = x + kp (r - y), x[k+1] = x + ki dt (r - y), clamped to [-umax, umax].
controllers::RuntimeCoefficients pi(double umax = 10.0) {
  controllers::RuntimeCoefficients c;
  c.dt_s = 1.0 / kRate;
  c.limits = {-umax, umax};
  c.D = {0.4, -0.4};
  c.n = 1;
  c.A[0] = 1.0;
  c.B[0] = 300.0 * c.dt_s;
  c.B[1] = -300.0 * c.dt_s;
  c.C[0] = 1.0;
  return c;
}

// A dropped table fades out over 3 ms = 30 cycles (feedforward.hpp), within the tests' runs.
constexpr double kFade_s = 0.003;
constexpr int kFadeCycles = 30;

LoopSetup setup(double saturation_max_s = 0.0) {
  LoopSetup s;
  s.source = "test";
  s.rate_hz = kRate;
  AxisSetup a;
  a.name = "x";
  a.sensor = "y";
  a.actuator = "u";
  a.coefficients = pi();
  a.limits = {-1.0, 1.0, kInf};
  a.saturation_max_s = saturation_max_s;
  a.stale_max_cycles = 3;
  a.safe_output = 0.25;
  a.feedforward_fade_s = kFade_s;
  s.axes.push_back(a);
  return s;
}

Command triangle(double freq_hz = kRate / kN) {
  return Command{.kind = Command::Kind::kTrajectory,
                 .trajectory = Trajectory::triangle(0.1, freq_hz)};
}
Command set(const std::vector<double>& t, std::uint64_t id) {
  return Command{.kind = Command::Kind::kSetFeedforward,
                 .feedforward = {t.data(), static_cast<std::uint32_t>(t.size()), id}};
}
Command kind(Command::Kind k) { return Command{.kind = k}; }

// Table entries that say where they come from: id * 1e-3 + k * 1e-5 (all well inside the limits).
std::vector<double> table(std::uint64_t id, std::uint32_t n = kN) {
  std::vector<double> t(n);
  for (std::uint32_t k = 0; k < n; ++k) t[k] = static_cast<double>(id) * 1e-3 + k * 1e-5;
  return t;
}

// Runs `cycles` cycles; checks, with the twin, that each output is C(r - y) plus the
// feedforward the record reports, and returns the records.
std::vector<AxisRecord> run(LoopCore& core, controllers::RuntimeController& twin, int cycles) {
  std::vector<AxisRecord> out;
  for (int k = 0; k < cycles; ++k) {
    core.step();
    const AxisRecord& a = core.last().axes[0];
    const double c = twin.step(a.sample.reference, a.sample.measurement);
    EXPECT_DOUBLE_EQ(a.sample.output, c + a.sample.feedforward) << "cycle " << k;
    out.push_back(a);
  }
  return out;
}

TEST(Feedforward, TheOutputIsTheControllersPlusTheTableAtTheTrajectorysSampleIndexModN) {
  DelayedGain plant(0.5);
  LoopCore core(setup(), plant, LoopCore::Options{.start_running = true});
  controllers::RuntimeController twin(pi());
  (void)run(core, twin,
            37);  // not at a multiple of N: the index is the trajectory's, not the loop's
  const std::vector<double> t = table(7);
  core.apply(triangle());
  core.apply(set(t, 7));  // the same break as the start: plays from the trajectory's sample 0
  EXPECT_EQ(core.counters().commands_ignored, 0U);
  const std::vector<AxisRecord> r = run(core, twin, 5 * static_cast<int>(kN) + 13);
  for (std::size_t j = 0; j < r.size(); ++j) {
    EXPECT_EQ(r[j].sample.feedforward, t[j % kN]) << j;
    EXPECT_EQ(r[j].feedforward_index, j % kN) << j;
    EXPECT_EQ(r[j].feedforward_period, j / kN) << j;
    EXPECT_EQ(r[j].feedforward_active_id, 7U) << j;
    EXPECT_EQ(r[j].feedforward_pending_id, 0U) << j;
  }
  // The trajectory really is at sample j: the reference is the triangle's (+A at a quarter period).
  EXPECT_NEAR(r[kN / 4].sample.reference - r[0].sample.reference, 0.1, 1e-12);
}

TEST(Feedforward, ANewTableSwapsInExactlyAtThePeriodBoundaryAndTheLastOneSetWins) {
  DelayedGain plant(0.5);
  LoopCore core(setup(), plant, LoopCore::Options{.start_running = true});
  controllers::RuntimeController twin(pi());
  const std::vector<double> a = table(1), b = table(2), c = table(3);
  core.apply(triangle());
  core.apply(set(a, 1));
  std::vector<AxisRecord> r = run(core, twin, 250);  // into period 2, at its sample 50
  core.apply(set(b, 2));                             // never plays: replaced before the boundary
  std::vector<AxisRecord> r2 = run(core, twin, 20);
  core.apply(set(c, 3));
  std::vector<AxisRecord> r3 = run(core, twin, 130);
  r.insert(r.end(), r2.begin(), r2.end());
  r.insert(r.end(), r3.begin(), r3.end());
  for (std::size_t j = 0; j < r.size(); ++j) {
    const bool swapped = j >= 3 * kN;  // the boundary after the set: sample 300
    EXPECT_EQ(r[j].sample.feedforward, (swapped ? c : a)[j % kN]) << j;
    EXPECT_EQ(r[j].feedforward_active_id, swapped ? 3U : 1U) << j;
    const std::uint64_t pending = j < 250 || swapped ? 0U : (j < 270 ? 2U : 3U);
    EXPECT_EQ(r[j].feedforward_pending_id, pending) << j;
  }
}

TEST(Feedforward, TablesThatDoNotFitTheRunningTrajectoryAreIgnored) {
  DelayedGain plant(0.5);
  LoopCore core(setup(), plant, LoopCore::Options{.start_running = true});
  const std::vector<double> t = table(1), longer = table(2, kN + 1);
  core.apply(set(t, 1));  // no trajectory
  EXPECT_EQ(core.counters().commands_ignored, 1U);
  core.apply(Command{.kind = Command::Kind::kTrajectory,
                     .trajectory = Trajectory::smooth_step(0.1, 0.05)});
  core.apply(set(t, 1));  // not periodic
  EXPECT_EQ(core.counters().commands_ignored, 2U);
  core.apply(triangle(kRate / (kN + 0.5)));  // a period of 100.5 cycles: no table fits it
  core.apply(set(t, 1));
  EXPECT_EQ(core.counters().commands_ignored, 3U);
  core.apply(triangle());
  core.apply(set(longer, 2));  // 101 samples for a 100-sample period
  core.apply(set(std::vector<double>{}, 3));
  core.apply(set(t, 0));  // id 0 means none
  EXPECT_EQ(core.counters().commands_ignored, 6U);
  core.step();
  EXPECT_EQ(core.last().axes[0].feedforward_active_id, 0U);
  EXPECT_EQ(core.last().axes[0].sample.feedforward, 0.0);
}

// The fade of a dropped table's last value ff: ff (F - j) / F in the j-th cycle after the drop
// (j = 1 .. F), then 0; no table id from the drop on.
void expect_fade(const std::vector<AxisRecord>& r, double ff, const char* what) {
  for (std::size_t j = 0; j < r.size(); ++j) {
    const double want =
        j + 1 < kFadeCycles ? ff * static_cast<double>(kFadeCycles - 1 - j) / kFadeCycles : 0.0;
    ASSERT_DOUBLE_EQ(r[j].sample.feedforward, want) << what << ", cycle " << j;
    ASSERT_EQ(r[j].feedforward_active_id, 0U) << what;
    ASSERT_EQ(r[j].feedforward_pending_id, 0U) << what;
  }
}

TEST(Feedforward, StoppingTheMoveSettingAPointOrClearingFadesTheTableOutDisarmingDropsIt) {
  DelayedGain plant(0.5);
  LoopCore core(setup(), plant, LoopCore::Options{.start_running = true});
  controllers::RuntimeController twin(pi());
  const std::vector<double> t = table(5), u = table(6);
  for (const Command::Kind end : {Command::Kind::kStopTrajectory, Command::Kind::kSetpoint,
                                  Command::Kind::kClearFeedforward, Command::Kind::kTrajectory}) {
    core.apply(triangle());
    core.apply(set(t, 5));
    (void)run(core, twin, 150);
    core.apply(set(u, 6));  // pending: dropped too
    (void)run(core, twin, 10);
    ASSERT_EQ(core.last().axes[0].feedforward_active_id, 5U);
    const double last = core.last().axes[0].sample.feedforward;
    ASSERT_EQ(last, t[159 % kN]);
    core.apply(end == Command::Kind::kTrajectory ? triangle() : kind(end));
    expect_fade(run(core, twin, 2 * static_cast<int>(kN)), last,
                "after a stop, set-point, clear "
                "or new trajectory");
  }
  // A fade is no table: a clear during it is ignored, and a new table plays on top of it.
  core.apply(triangle());
  core.apply(set(t, 5));
  (void)run(core, twin, 10);
  const double last = core.last().axes[0].sample.feedforward;
  core.apply(kind(Command::Kind::kStopTrajectory));
  (void)run(core, twin, 5);
  const std::uint64_t ignored = core.counters().commands_ignored;
  core.apply(kind(Command::Kind::kClearFeedforward));
  EXPECT_EQ(core.counters().commands_ignored, ignored + 1);
  EXPECT_TRUE(core.feedforward(0).fading());
  core.apply(triangle());
  core.apply(set(u, 6));
  const std::vector<AxisRecord> r = run(core, twin, 3);
  // The new trajectory has no table to drop: the fade goes on as it was (its 6th step), and the
  // new table adds to it.
  EXPECT_DOUBLE_EQ(r[0].sample.feedforward,
                   u[0] + last * static_cast<double>(kFadeCycles - 6) / kFadeCycles);
  EXPECT_EQ(r[0].feedforward_active_id, 6U);
  (void)run(core, twin, kFadeCycles);
  core.apply(triangle());
  core.apply(set(t, 5));
  (void)run(core, twin, 10);
  core.apply(kind(Command::Kind::kStopTrajectory));
  core.step();
  ASSERT_TRUE(core.feedforward(0).fading());
  core.apply(kind(Command::Kind::kDisarm));  // the safe value at once: the fade goes too
  core.step();
  EXPECT_EQ(core.state(0), AxisState::kDisabled);
  EXPECT_EQ(core.last().axes[0].feedforward_active_id, 0U);
  EXPECT_EQ(core.last().axes[0].sample.feedforward, 0.0);
  EXPECT_FALSE(core.feedforward(0).engaged());
  EXPECT_FALSE(core.feedforward(0).fading());
}

TEST(Feedforward, AFadeTimeOfZeroDropsTheTableInOneCycle) {
  DelayedGain plant(0.5);
  LoopSetup s = setup();
  s.axes[0].feedforward_fade_s = 0.0;
  LoopCore core(s, plant, LoopCore::Options{.start_running = true});
  controllers::RuntimeController twin(pi());
  const std::vector<double> t = table(5);
  core.apply(triangle());
  core.apply(set(t, 5));
  (void)run(core, twin, 150);
  core.apply(kind(Command::Kind::kStopTrajectory));
  for (const AxisRecord& a : run(core, twin, 10)) {
    EXPECT_EQ(a.sample.feedforward, 0.0);
    EXPECT_EQ(a.feedforward_active_id, 0U);
  }
  EXPECT_FALSE(core.feedforward(0).fading());
}

TEST(Feedforward, ATableBeyondTheOutputLimitIsClampedAndTripsOnSaturationLikeAnyOutput) {
  // limits.saturation-time 2 ms = 20 cycles: the 21st saturated cycle trips (safety model).
  DelayedGain plant(0.0);  // y = 0: C(r - y) stays small, the table alone saturates
  LoopCore core(setup(0.002), plant, LoopCore::Options{.start_running = true});
  const std::vector<double> big(kN, 25.0);  // the output limit is 10
  core.apply(triangle());
  core.apply(set(big, 9));
  for (int k = 0; k < 20; ++k) {
    core.step();
    EXPECT_EQ(core.last().axes[0].sample.output, 10.0) << k;
    EXPECT_TRUE(core.last().axes[0].sample.saturated) << k;
    EXPECT_EQ(core.state(0), AxisState::kRunning) << k;
  }
  core.step();
  EXPECT_EQ(core.state(0), AxisState::kFault);
  EXPECT_EQ(core.fault_cause(0), FaultCause::kSaturation);
  EXPECT_EQ(core.last().axes[0].sample.output, 0.25);  // the safe value, in the trip's cycle
  EXPECT_EQ(core.trip_detail(0).output, 10.0);
  EXPECT_EQ(core.last().axes[0].feedforward_active_id, 0U);
}

TEST(Feedforward, ATripWithATableActiveActsAsWithoutOne) {
  // The sensor goes stale at cycle 230 (into the third period): with stale-cycles 3 the 4th bad
  // sample trips, at cycle 233, with or without the table; the safe value from then on, and the
  // table gone: after reset-fault and arm no feedforward comes back.
  std::vector<std::vector<AxisRecord>> runs;
  for (const bool with_table : {false, true}) {
    DelayedGain plant(0.5);
    plant.bad_from = 230;
    LoopCore core(setup(), plant, LoopCore::Options{.start_running = true});
    const std::vector<double> t = table(4);
    core.apply(triangle());
    if (with_table) core.apply(set(t, 4));
    std::vector<AxisRecord> r;
    for (int k = 0; k < 400; ++k) {
      core.step();
      r.push_back(core.last().axes[0]);
    }
    EXPECT_EQ(core.fault_cause(0), FaultCause::kSensor);
    EXPECT_EQ(core.trip_detail(0).cycle, 233U);
    EXPECT_EQ(core.counters().trips[static_cast<std::size_t>(FaultCause::kSensor)], 1U);
    EXPECT_FALSE(core.feedforward(0).engaged());
    runs.push_back(std::move(r));
  }
  for (std::size_t k = 233; k < 400; ++k) {
    EXPECT_EQ(runs[1][k].sample.output, 0.25) << k;
    EXPECT_EQ(runs[1][k].sample.output, runs[0][k].sample.output) << k;
    EXPECT_EQ(runs[1][k].state, runs[0][k].state) << k;
    EXPECT_EQ(runs[1][k].feedforward_active_id, 0U) << k;
  }
  EXPECT_EQ(runs[1][232].feedforward_active_id, 4U);  // it was playing up to the trip
}

TEST(Feedforward, TheControllersAntiWindupSeesTheTable) {
  // y = 0, so the error is the reference: a 1 Hz triangle of 0.1 (10000 cycles a period), up for
  // 0.5 s, then below 0. A table of 8 (the limit is 10): the sum saturates once the PI's own
  // output reaches 2, after about 0.18 s (C = 0.4 r + 300 * 0.2 t^2 with r = 0.4 t). The PI's
  // integrator, judged on the sum, holds there; the output leaves the clamp within a few cycles
  // of the error's sign change at 0.5 s. Judged on its own output (never clamped: it reaches
  // 300 * 0.025 = 7.5 by 0.5 s) it winds up to 7.5 and the sum stays clamped until 300 * 0.2
  // tau^2 = 7.5 - 2, tau = 0.3 s = 3000 cycles after the sign change.
  DelayedGain plant(0.0);
  LoopCore core(setup(), plant, LoopCore::Options{.start_running = true});
  const std::uint32_t n = 10000;
  const std::vector<double> t(n, 8.0);
  core.apply(triangle(kRate / n));
  core.apply(set(t, 3));
  ASSERT_EQ(core.counters().commands_ignored, 0U);
  int release = -1;
  for (int k = 0; k < 9000; ++k) {
    core.step();
    const AxisSample& a = core.last().axes[0].sample;
    if (k == 4000) {
      EXPECT_EQ(a.output, 10.0);
      EXPECT_TRUE(a.saturated);
    }
    if (k > 5000 && release < 0 && a.output < 10.0) release = k - 5000;
  }
  EXPECT_GE(release, 0);
  EXPECT_LE(release, 5);
}

// --- one-shot tables (a non-periodic move, model inversion) ---------------------------------

Command smooth_step(const std::vector<double>& t, std::uint64_t id) {
  return Command{.kind = Command::Kind::kTrajectory,
                 .trajectory = Trajectory::smooth_step(0.1, 0.02),
                 .feedforward = {t.data(), static_cast<std::uint32_t>(t.size()), id, true}};
}
Command set_once(const std::vector<double>& t, std::uint64_t id) {
  Command c = set(t, id);
  c.feedforward.one_shot = true;
  return c;
}

TEST(FeedforwardOneShot, PlaysOnceFromTheMovesFirstSampleThenHoldsItsLastValue) {
  DelayedGain plant(0.5);
  LoopCore core(setup(), plant, LoopCore::Options{.start_running = true});
  controllers::RuntimeController twin(pi());
  (void)run(core, twin, 37);
  const std::vector<double> t = table(3);
  core.apply(smooth_step(t, 3));  // the move and its table in one command
  EXPECT_EQ(core.counters().commands_ignored, 0U);
  const std::vector<AxisRecord> r = run(core, twin, 5 * static_cast<int>(kN));
  for (std::size_t j = 0; j < r.size(); ++j) {
    const std::size_t k = std::min<std::size_t>(j, kN - 1);  // no wrap: the last sample held
    EXPECT_EQ(r[j].sample.feedforward, t[k]) << j;
    EXPECT_EQ(r[j].feedforward_index, k) << j;
    EXPECT_EQ(r[j].feedforward_period, j < kN ? 0U : 1U) << j;
    EXPECT_EQ(r[j].feedforward_active_id, 3U) << j;
    EXPECT_EQ(r[j].feedforward_sets, 1U) << j;  // the table riding with its move counts as a set
  }
  // The move is at its sample j: 20 ms = 200 samples to the end of the smooth step.
  EXPECT_NEAR(r[200].sample.reference - r[0].sample.reference, 0.1, 1e-12);
}

TEST(FeedforwardOneShot, ASetBeforeTheFirstSampleIsTakenLaterOrForAPeriodicMoveIsNot) {
  DelayedGain plant(0.5);
  LoopCore core(setup(), plant, LoopCore::Options{.start_running = true});
  controllers::RuntimeController twin(pi());
  const std::vector<double> t = table(5), u = table(6);
  core.apply(Command{.kind = Command::Kind::kTrajectory,
                     .trajectory = Trajectory::smooth_step(0.1, 0.02)});
  core.apply(set_once(t, 5));  // before the move's first cycle: plays from sample 0
  EXPECT_EQ(core.counters().commands_ignored, 0U);
  std::vector<AxisRecord> r = run(core, twin, 3);
  EXPECT_EQ(r[0].sample.feedforward, t[0]);
  EXPECT_EQ(r[2].sample.feedforward, t[2]);
  core.apply(set_once(u, 6));  // the move has begun: sample 0 is gone, refused
  EXPECT_EQ(core.counters().commands_ignored, 1U);
  r = run(core, twin, 2);
  EXPECT_EQ(r[1].feedforward_active_id, 5U);
  EXPECT_EQ(r[1].feedforward_pending_id, 0U);
  // A periodic move takes no one-shot table, and a one-shot table refuses the periodic move
  // whole: the trajectory running before stays.
  core.apply(triangle());
  core.apply(set_once(u, 6));
  EXPECT_EQ(core.counters().commands_ignored, 2U);
  Command both = triangle();
  both.feedforward = {u.data(), kN, 6, true};
  core.apply(both);
  EXPECT_EQ(core.counters().commands_ignored, 3U);
  // A periodic table does not ride with a move either.
  Command periodic_with_move = smooth_step(u, 6);
  periodic_with_move.feedforward.one_shot = false;
  core.apply(periodic_with_move);
  EXPECT_EQ(core.counters().commands_ignored, 4U);
  core.step();
  EXPECT_EQ(core.last().axes[0].feedforward_active_id, 0U);  // the triangle's clear stands
  EXPECT_EQ(core.last().axes[0].feedforward_pending_id, 0U);
}

TEST(FeedforwardOneShot, ATripOrADisarmDropsTheTableAStopOrANewMoveFadesItOut) {
  for (const Command::Kind end :
       {Command::Kind::kStopTrajectory, Command::Kind::kTrajectory, Command::Kind::kDisarm}) {
    DelayedGain plant(0.5);
    LoopCore core(setup(), plant, LoopCore::Options{.start_running = true});
    controllers::RuntimeController twin(pi());
    const std::vector<double> t = table(8);
    core.apply(smooth_step(t, 8));
    (void)run(core, twin, 150);  // past the table: holding its last value
    EXPECT_EQ(core.last().axes[0].sample.feedforward, t[kN - 1]);
    core.apply(end == Command::Kind::kTrajectory
                   ? Command{.kind = end, .trajectory = Trajectory::smooth_step(-0.1, 0.02)}
                   : kind(end));
    core.step();
    // The held steady-state input fades out (a disarm: the safe value, at once).
    const double want = end == Command::Kind::kDisarm
                            ? 0.0
                            : t[kN - 1] * static_cast<double>(kFadeCycles - 1) / kFadeCycles;
    EXPECT_DOUBLE_EQ(core.last().axes[0].sample.feedforward, want) << static_cast<int>(end);
    EXPECT_EQ(core.last().axes[0].feedforward_active_id, 0U) << static_cast<int>(end);
  }
  // A trip: the sensor goes stale while the table holds.
  DelayedGain plant(0.5);
  plant.bad_from = 160;
  LoopCore core(setup(), plant, LoopCore::Options{.start_running = true});
  const std::vector<double> t = table(9);
  core.apply(smooth_step(t, 9));
  for (int k = 0; k < 170; ++k) core.step();
  EXPECT_EQ(core.state(0), AxisState::kFault);
  EXPECT_EQ(core.last().axes[0].feedforward_active_id, 0U);
  EXPECT_EQ(core.last().axes[0].sample.output, 0.25);  // the safe value
}

// The RT promise: sets, swaps, clears, trajectory restarts and a trip with tables for 200 000
// cycles of LoopCore::step() and apply() without reaching the heap (per thread and process-wide).
TEST(FeedforwardRealTime, SetSwapClearAndRestartNeverAllocate) {
  std::vector<std::vector<double>> tables;
  for (std::uint64_t id = 1; id <= 4; ++id) tables.push_back(table(id));
  std::vector<Command> commands;
  for (std::uint64_t id = 1; id <= 4; ++id) commands.push_back(set(tables[id - 1], id));
  DelayedGain plant(0.5);
  LoopCore core(setup(0.002), plant, LoopCore::Options{.start_running = true});
  const Command start = triangle();
  double sum = 0.0;
  std::uint64_t swaps = 0, last_id = 0;
  rt::AllocCounts here{};
  std::uint64_t process = 0;
  {
    const std::uint64_t process_before = rt::process_allocations();
    const rt::ScopedAllocCount scope;
    for (int k = 0; k < 200000; ++k) {
      if (k % 5000 == 0) core.apply(start);
      if (k % 170 == 3) core.apply(commands[static_cast<std::size_t>(k / 170) % commands.size()]);
      if (k % 5000 == 4000) core.apply(kind(Command::Kind::kClearFeedforward));
      core.step();
      const AxisRecord& a = core.last().axes[0];
      if (a.feedforward_active_id != last_id) ++swaps;
      last_id = a.feedforward_active_id;
      sum += a.sample.output + a.sample.feedforward;
    }
    here = scope.counts();
    process = rt::process_allocations() - process_before;
  }
  EXPECT_EQ(here.allocations, 0U);
  EXPECT_EQ(process, 0U);
  EXPECT_GT(swaps, 1000U);
  EXPECT_EQ(core.state(0), AxisState::kRunning);
  EXPECT_TRUE(std::isfinite(sum));
}

// The same for one-shot tables: moves started with their tables, played and held, new moves
// and stops, for 200 000 cycles without reaching the heap.
TEST(FeedforwardRealTime, OneShotTablesPlayingAndHeldNeverAllocate) {
  const std::vector<double> up = table(1), down = table(2);
  Command go_up = smooth_step(up, 1);
  Command go_down = smooth_step(down, 2);
  go_down.trajectory = Trajectory::smooth_step(-0.1, 0.02);
  DelayedGain plant(0.5);
  LoopCore core(setup(0.002), plant, LoopCore::Options{.start_running = true});
  double sum = 0.0;
  std::uint64_t held = 0, played = 0;
  rt::AllocCounts here{};
  std::uint64_t process = 0;
  {
    const std::uint64_t process_before = rt::process_allocations();
    const rt::ScopedAllocCount scope;
    for (int k = 0; k < 200000; ++k) {
      if (k % 1000 == 0) core.apply((k / 1000) % 2 == 0 ? go_up : go_down);
      if (k % 7000 == 900) core.apply(kind(Command::Kind::kStopTrajectory));
      core.step();
      const AxisRecord& a = core.last().axes[0];
      if (a.feedforward_active_id != 0) (a.feedforward_period == 0 ? played : held) += 1;
      sum += a.sample.output + a.sample.feedforward;
    }
    here = scope.counts();
    process = rt::process_allocations() - process_before;
  }
  EXPECT_EQ(here.allocations, 0U);
  EXPECT_EQ(process, 0U);
  EXPECT_GT(played, 10000U);
  EXPECT_GT(held, 10000U);
  EXPECT_EQ(core.state(0), AxisState::kRunning);
  EXPECT_TRUE(std::isfinite(sum));
}

}  // namespace
}  // namespace nanoloop::daemon
