// The identification excitation in the loop (excitation.hpp, LoopCore): where d goes, that the
// limits and trips stay in force, that removing it is bumpless, and that the RT path allocates
// nothing with it. The plant is a one-cycle-delayed static gain, y[n] = g u[n-1], and the
// controller a proportional one, u = kp (r - y), so every expected value follows by hand; where
// the controller matters (plant input, reference), a twin RuntimeController with the same
// coefficients, fed the recorded reference and measurement, gives C(r - y).
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "nanoloop/controllers/ident/excitation.hpp"
#include "nanoloop/daemon/excitation.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/daemon/rt/alloc_counter.hpp"

namespace nanoloop::daemon {
namespace {

namespace id = controllers::ident;
constexpr double kRate = 10000.0;
constexpr double kInf = std::numeric_limits<double>::infinity();

// y[n] = gain * u[n-1] (+ offset): the output written in cycle n-1 is read in cycle n.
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
    s[0] = {gain_ * last_u_ + offset, hal::SampleStatus::kOk};
    return {};
  }
  hal::CycleStatus write_outputs(std::span<const double> v) noexcept override {
    last_u_ = v[0];
    return {};
  }
  double offset = 0.0;

 private:
  double gain_;
  double last_u_ = 0.0;
  hal::ChannelInfo in_{"y", hal::Direction::kInput, "m", {}, {}};
  hal::ChannelInfo out_{"u", hal::Direction::kOutput, "V", {}, {}};
  bool open_ = false;
};

// u = kp r - kp y, clamped to [umin, umax]; a first-order state x' = ... when integrating (ki > 0:
// a PI, x[k+1] = x + ki dt (r - y), u = x + kp (r - y)).
controllers::RuntimeCoefficients controller(double kp, double ki = 0.0, double umin = -10.0,
                                            double umax = 10.0) {
  controllers::RuntimeCoefficients c;
  c.dt_s = 1.0 / kRate;
  c.limits = {umin, umax};
  c.D = {kp, -kp};
  if (ki > 0.0) {
    c.n = 1;
    c.A[0] = 1.0;
    c.B[0] = ki * c.dt_s;
    c.B[1] = -ki * c.dt_s;
    c.C[0] = 1.0;
  }
  return c;
}

LoopSetup setup(const controllers::RuntimeCoefficients& c, double following_error_max = 0.0,
                double saturation_max_s = 0.0, double safe_output = 0.0) {
  LoopSetup s;
  s.source = "test";
  s.rate_hz = kRate;
  AxisSetup a;
  a.name = "x";
  a.sensor = "y";
  a.actuator = "u";
  a.coefficients = c;
  a.limits = {-1.0, 1.0, kInf};
  a.following_error_max = following_error_max;
  a.saturation_max_s = saturation_max_s;
  a.safe_output = safe_output;
  s.axes.push_back(a);
  return s;
}

Command start(const Excitation& e) {
  return Command{.kind = Command::Kind::kStartExcitation, .excitation = e};
}
Command stop() { return Command{.kind = Command::Kind::kStopExcitation}; }

// A multisine table: 5 lines on a 200-sample period (the ident library's design).
id::Multisine multisine(double amplitude) {
  id::MultisineSpec spec;
  spec.sample_rate_hz = kRate;
  spec.period_samples = 200;
  spec.f_min_hz = 100;
  spec.f_max_hz = 2000;
  spec.lines = 5;
  spec.amplitude = amplitude;
  spec.amplitude_kind = id::AmplitudeKind::kPeak;
  return id::design_multisine(spec);
}

struct Trace {
  std::vector<AxisRecord> rec;
};

Trace run(LoopCore& core, int cycles) {
  Trace r;
  for (int k = 0; k < cycles; ++k) {
    core.step();
    r.rec.push_back(core.last().axes[0]);
  }
  return r;
}

TEST(Excitation, AtThePlantInputTheOutputIsTheControllersPlusTheTableSampleBySample) {
  // PI at the plant input with a set-point: u - C(r - y) must be table[n % N], n the run's sample
  // index, for every sample of the run; the run has exactly `cycles` samples, then fades out.
  const id::Multisine ms = multisine(0.05);
  const auto coeffs = controller(0.4, 300.0);
  DelayedGain plant(1.0);
  LoopCore core(setup(coeffs), plant, LoopCore::Options{.start_running = true});
  core.apply(Command{.kind = Command::Kind::kSetpoint, .value = 0.1});
  controllers::RuntimeController twin(coeffs);
  std::vector<AxisRecord> rec;
  for (int k = 0; k < 300; ++k) {
    core.step();
    rec.push_back(core.last().axes[0]);
  }
  const std::uint64_t cycles = 3 * ms.table.size();
  core.apply(start(Excitation::from_table(ms.table.data(), ms.table.size(), cycles)));
  ASSERT_TRUE(core.excitation_engaged(0));
  const Trace r = run(core, static_cast<int>(cycles) + 50);
  // The twin replays the controller on the recorded reference and measurement.
  for (const AxisRecord& a : rec) (void)twin.step(a.sample.reference, a.sample.measurement);
  std::uint64_t active = 0;
  for (std::size_t k = 0; k < r.rec.size(); ++k) {
    const AxisRecord& a = r.rec[k];
    const double c = twin.step(a.sample.reference, a.sample.measurement);
    if (k < cycles) {
      ASSERT_TRUE(a.excitation_active) << k;
      ASSERT_EQ(a.excitation_index, k);
      ASSERT_EQ(a.sample.excitation, ms.table[k % ms.table.size()]) << k;
      ASSERT_NEAR(a.sample.output - c, ms.table[k % ms.table.size()], 1e-12) << k;
      ++active;
    } else {
      ASSERT_FALSE(a.excitation_active) << k;
    }
  }
  EXPECT_EQ(active, cycles);
  EXPECT_FALSE(core.excitation_engaged(0));
  EXPECT_FALSE(r.rec.back().excitation_engaged);
  EXPECT_EQ(r.rec.back().sample.excitation, 0.0);
}

TEST(Excitation, AtTheReferenceTheControllerSeesRPlusD) {
  const id::Multisine ms = multisine(0.05);
  const auto coeffs = controller(0.4, 300.0);
  DelayedGain plant(1.0);
  LoopCore core(setup(coeffs), plant, LoopCore::Options{.start_running = true});
  core.apply(Command{.kind = Command::Kind::kSetpoint, .value = 0.1});
  controllers::RuntimeController twin(coeffs);
  for (int k = 0; k < 300; ++k) {
    core.step();
    (void)twin.step(core.last().axes[0].sample.reference, core.last().axes[0].sample.measurement);
  }
  core.apply(start(Excitation::from_table(ms.table.data(), ms.table.size(), ms.table.size(),
                                          ExcitationPoint::kReference)));
  const Trace r = run(core, static_cast<int>(ms.table.size()));
  for (std::size_t k = 0; k < r.rec.size(); ++k) {
    const AxisSample& s = r.rec[k].sample;
    ASSERT_NEAR(s.reference, 0.1 + ms.table[k], 1e-15) << k;  // the set-point reached, plus d
    ASSERT_EQ(s.error, s.reference - s.measurement);
    // No d added at the output: it is the controller's own, for the reference r + d.
    ASSERT_EQ(s.output, twin.step(s.reference, s.measurement)) << k;
  }
}

TEST(Excitation, OpenLoopOutputIsTheHeldOutputPlusDClampedAndTheControllerTakesOverWithoutABump) {
  // kp = 0.5 on y = u[n-1]: the loop settles at r = 0.1 with u = kp (r - y) -> u = 0.1/3.
  const auto coeffs = controller(0.5, 0.0, -0.2, 0.2);
  DelayedGain plant(1.0);
  LoopCore core(setup(coeffs), plant, LoopCore::Options{.start_running = true});
  core.apply(Command{.kind = Command::Kind::kSetpoint, .value = 0.1});
  (void)run(core, 200);
  const double hold = core.last().axes[0].sample.output;
  ASSERT_NEAR(hold, 0.1 / 3.0, 1e-12);
  // A table of +0.15, -0.15, 0.3 (the last beyond the output limit 0.2 with the hold).
  const std::vector<double> table = {0.15, -0.15, 0.3};
  constexpr std::uint32_t kFade = 4;
  core.apply(start(
      Excitation::from_table(table.data(), table.size(), 6, ExcitationPoint::kOpenLoop, kFade)));
  const Trace r = run(core, 6 + kFade + 20);
  for (std::size_t k = 0; k < 6; ++k) {
    const double raw = hold + table[k % 3];
    ASSERT_EQ(r.rec[k].sample.output, std::clamp(raw, -0.2, 0.2)) << k;
    ASSERT_EQ(r.rec[k].sample.saturated, raw > 0.2) << k;
    ASSERT_EQ(r.rec[k].sample.reference, 0.1);  // the reference stays
  }
  // Fade: sample k of the fade is the source's value times 1 - k/F; the last is exactly hold.
  for (std::uint32_t k = 1; k <= kFade; ++k) {
    const double d = table[(6 + k - 1) % 3] * (1.0 - static_cast<double>(k) / kFade);
    ASSERT_NEAR(r.rec[6 + k - 1].sample.output, std::clamp(hold + d, -0.2, 0.2), 1e-15) << k;
    ASSERT_FALSE(r.rec[6 + k - 1].excitation_active);
  }
  ASSERT_EQ(r.rec[6 + kFade - 1].sample.output, hold);
  // Then the P controller again: its first output is kp (r - y) with y = the last output (hold),
  // i.e. 0.5 (0.1 - 1/30) = 1/30 = hold: no bump at all in this loop.
  for (std::size_t k = 6 + kFade; k < r.rec.size(); ++k)
    ASSERT_NEAR(r.rec[k].sample.output, hold, 1e-12) << k;
}

TEST(Excitation, OpenLoopIsRefusedOnAnAxisWithoutFiniteOutputLimits) {
  const auto coeffs = controller(0.5, 0.0, -kInf, kInf);
  DelayedGain plant(1.0);
  LoopCore core(setup(coeffs), plant, LoopCore::Options{.start_running = true});
  const std::vector<double> table = {0.1};
  const std::uint64_t ignored = core.counters().commands_ignored;
  core.apply(start(Excitation::from_table(table.data(), 1, 10, ExcitationPoint::kOpenLoop)));
  EXPECT_FALSE(core.excitation_engaged(0));
  EXPECT_EQ(core.counters().commands_ignored, ignored + 1);
  // At the plant input the same axis takes it.
  core.apply(start(Excitation::from_table(table.data(), 1, 10)));
  EXPECT_TRUE(core.excitation_engaged(0));
}

TEST(Excitation, StartsOnlyWhenRunningAndValid) {
  const auto coeffs = controller(0.5);
  DelayedGain plant(1.0);
  LoopCore core(setup(coeffs), plant);  // DISABLED
  const std::vector<double> table = {0.1};
  core.apply(start(Excitation::from_table(table.data(), 1, 10)));
  EXPECT_FALSE(core.excitation_engaged(0));
  LoopCore running(setup(coeffs), plant, LoopCore::Options{.start_running = true});
  running.apply(start(Excitation::from_table(table.data(), 1, 0)));  // a table needs a length
  EXPECT_FALSE(running.excitation_engaged(0));
  running.apply(start(Excitation::from_table(nullptr, 1, 10)));
  EXPECT_FALSE(running.excitation_engaged(0));
  running.apply(start(Excitation{}));
  EXPECT_FALSE(running.excitation_engaged(0));
  EXPECT_EQ(running.counters().commands_ignored, 3U);
}

TEST(Excitation, TooLargeAtThePlantInputTripsTheFollowingErrorLimitAndEndsTheRun) {
  // r = 0, kp = 0.5, y[n] = u[n-1]. A constant d = A from sample 0: u[0] = A, so y = A in the
  // run's second cycle: the error -A. Limit 0.1: A = 0.2 trips there; A = 0.05 never does (|y|
  // stays below A: y converges to A / 1.5 through values between).
  for (const double A : {0.2, 0.05}) {
    DelayedGain plant(1.0);
    LoopCore core(setup(controller(0.5), 0.1, 0.0, 0.003), plant,
                  LoopCore::Options{.start_running = true});
    const std::vector<double> table = {A};
    core.apply(start(Excitation::from_table(table.data(), 1, 1000)));
    const Trace r = run(core, 50);
    if (A == 0.2) {
      EXPECT_EQ(r.rec[0].state, AxisState::kRunning);
      EXPECT_EQ(r.rec[1].state, AxisState::kFault);
      EXPECT_EQ(r.rec[1].cause, FaultCause::kFollowingError);
      EXPECT_EQ(core.trip_detail(0).value, -A);
      EXPECT_EQ(r.rec[1].sample.output, 0.003);  // the safe value in the trip's cycle
      EXPECT_FALSE(r.rec[1].excitation_active);
      EXPECT_FALSE(r.rec[1].excitation_engaged);
      EXPECT_FALSE(core.excitation_engaged(0));
      for (std::size_t k = 1; k < r.rec.size(); ++k) EXPECT_EQ(r.rec[k].sample.output, 0.003);
    } else {
      EXPECT_EQ(core.state(0), AxisState::kRunning);
      EXPECT_NEAR(r.rec.back().sample.measurement, A / 1.5, 1e-9);
    }
  }
}

TEST(Excitation, HeldAtTheOutputClampTripsTheSaturationLimit) {
  // Output limits +-0.2, saturation-time 1 ms = 10 cycles at 10 kHz; d = 0.5 at the plant input
  // on a plant of gain 0.01 (the error stays tiny): the output sits at 0.2 from sample 0, the 11th
  // saturated cycle (sample 10) trips.
  DelayedGain plant(0.01);
  LoopCore core(setup(controller(0.5, 0.0, -0.2, 0.2), 0.1, 1e-3), plant,
                LoopCore::Options{.start_running = true});
  const std::vector<double> table = {0.5};
  core.apply(start(Excitation::from_table(table.data(), 1, 1000)));
  const Trace r = run(core, 30);
  for (std::size_t k = 0; k < 10; ++k) {
    ASSERT_EQ(r.rec[k].state, AxisState::kRunning) << k;
    ASSERT_EQ(r.rec[k].sample.output, 0.2) << k;
    ASSERT_TRUE(r.rec[k].sample.saturated) << k;
  }
  EXPECT_EQ(r.rec[10].state, AxisState::kFault);
  EXPECT_EQ(r.rec[10].cause, FaultCause::kSaturation);
  EXPECT_FALSE(core.excitation_engaged(0));
}

TEST(Excitation, StopFadesDOutByOneFthOfItsValuePerCycle) {
  // A constant table A in open loop: u = hold + d, so the output's steps during the removal are
  // d's: exactly A/F per cycle, for F cycles, and then nothing.
  constexpr double A = 0.08;
  constexpr std::uint32_t F = 16;
  DelayedGain plant(1.0);
  LoopCore core(setup(controller(0.5, 0.0, -0.2, 0.2)), plant,
                LoopCore::Options{.start_running = true});
  const std::vector<double> table = {A};
  core.apply(
      start(Excitation::from_table(table.data(), 1, 1000000, ExcitationPoint::kOpenLoop, F)));
  const Trace before = run(core, 30);
  EXPECT_EQ(before.rec.back().sample.output, A);  // hold = 0 (r = 0, y = 0)
  core.apply(stop());
  const Trace r = run(core, F + 5);
  double prev = before.rec.back().sample.output;
  for (std::uint32_t k = 0; k < F; ++k) {
    ASSERT_NEAR(prev - r.rec[k].sample.output, A / F, 1e-15) << k;
    ASSERT_FALSE(r.rec[k].excitation_active);
    ASSERT_EQ(r.rec[k].excitation_engaged, k + 1 < F) << k;
    prev = r.rec[k].sample.output;
  }
  EXPECT_EQ(r.rec[F - 1].sample.output, 0.0);
  EXPECT_FALSE(core.excitation_engaged(0));
}

TEST(Excitation, StopOfAMultisineAtThePlantInputIsBoundedByTheRamp) {
  // While fading, d[n] = g[n] s[n] with g falling by 1/F per cycle: |d[n] - d[n-1]| <=
  // |s[n] - s[n-1]| + peak / F. Checked on the injected d over the whole removal.
  const id::Multisine ms = multisine(0.05);
  constexpr std::uint32_t F = 50;
  DelayedGain plant(1.0);
  LoopCore core(setup(controller(0.4, 300.0)), plant, LoopCore::Options{.start_running = true});
  core.apply(start(Excitation::from_table(ms.table.data(), ms.table.size(), 100000,
                                          ExcitationPoint::kPlantInput, F)));
  const Trace before = run(core, 137);
  core.apply(stop());
  const Trace r = run(core, F + 2);
  double prev = before.rec.back().sample.excitation;
  const std::size_t N = ms.table.size();
  for (std::uint32_t k = 0; k < F; ++k) {
    const std::size_t n = 137 + k;
    const double ds = std::abs(ms.table[n % N] - ms.table[(n - 1) % N]);
    const double d = r.rec[k].sample.excitation;
    ASSERT_NEAR(d, ms.table[n % N] * (1.0 - (k + 1.0) / F), 1e-15);
    ASSERT_LE(std::abs(d - prev), ds + ms.peak / F + 1e-15) << k;
    prev = d;
  }
  EXPECT_EQ(r.rec[F - 1].sample.excitation, 0.0);
  EXPECT_EQ(r.rec[F].sample.excitation, 0.0);
}

TEST(Excitation, DisarmAndTheLoopsStopRequestEndTheRunAtOnce) {
  const std::vector<double> table = {0.01};
  {
    DelayedGain plant(1.0);
    LoopCore core(setup(controller(0.5)), plant, LoopCore::Options{.start_running = true});
    core.apply(
        start(Excitation::from_table(table.data(), 1, 1000, ExcitationPoint::kPlantInput, 100)));
    (void)run(core, 5);
    core.apply(Command{.kind = Command::Kind::kDisarm});
    EXPECT_FALSE(core.excitation_engaged(0));
  }
  {
    DelayedGain plant(1.0);
    LoopCore core(setup(controller(0.5)), plant, LoopCore::Options{.start_running = true});
    core.apply(
        start(Excitation::from_table(table.data(), 1, 1000, ExcitationPoint::kPlantInput, 100)));
    (void)run(core, 5);
    core.request_stop();
    core.step();
    EXPECT_FALSE(core.excitation_engaged(0));
    EXPECT_EQ(core.last().axes[0].sample.excitation, 0.0);
  }
}

TEST(Excitation, GeneratorsPlayTheirOwnSequenceFromSampleZero) {
  // The axis plays a copy from its start; the caller's generator is left as it was.
  id::SteppedSineSpec ss;
  ss.sample_rate_hz = kRate;
  ss.frequencies_hz = {200, 500};
  ss.amplitude = 0.01;
  const id::SteppedSine stepped = id::design_stepped_sine(ss);
  const id::LogChirpGenerator chirp = id::design_log_chirp(
      {.sample_rate_hz = kRate, .f0_hz = 10, .f1_hz = 1000, .duration_s = 0.05, .amplitude = 0.01});
  const id::PrbsGenerator prbs = id::design_prbs({.order = 7, .amplitude = 0.01, .divider = 3});
  const Excitation all[] = {Excitation::from_stepped_sine(stepped.generator),
                            Excitation::from_chirp(chirp), Excitation::from_prbs(prbs, 1000)};
  for (const Excitation& e : all) {
    DelayedGain plant(1.0);
    LoopCore core(setup(controller(0.5)), plant, LoopCore::Options{.start_running = true});
    (void)run(core, 3);
    core.apply(start(e));
    ASSERT_TRUE(core.excitation_engaged(0)) << to_string(e.source);
    id::SteppedSineGenerator g1 = stepped.generator;
    id::LogChirpGenerator g2 = chirp;
    id::PrbsGenerator g3 = prbs;
    const std::uint64_t length = e.length();
    EXPECT_EQ(length, e.source == ExcitationSource::kSteppedSine
                          ? static_cast<std::uint64_t>(stepped.total_samples)
                      : e.source == ExcitationSource::kLogChirp ? 500U
                                                                : 1000U);
    const Trace r = run(core, static_cast<int>(length) + 3);
    for (std::uint64_t k = 0; k < length; ++k) {
      const double want = e.source == ExcitationSource::kSteppedSine ? g1.next()
                          : e.source == ExcitationSource::kLogChirp  ? g2.next()
                                                                     : g3.next();
      ASSERT_EQ(r.rec[k].sample.excitation, want) << to_string(e.source) << " " << k;
      ASSERT_TRUE(r.rec[k].excitation_active);
    }
    EXPECT_FALSE(r.rec[length].excitation_active);
    EXPECT_FALSE(core.excitation_engaged(0));
  }
  EXPECT_EQ(stepped.generator.step, 0);
  EXPECT_EQ(stepped.generator.n, 0);
}

// The RT promise: every source at every point, started, played, stopped, faded and restarted
// for 200 000 cycles of LoopCore::step() and apply() without reaching the heap (per thread and
// process-wide, nanoloop::alloc_counter).
TEST(ExcitationRealTime, StartPlayStopAndFadeNeverAllocate) {
  const id::Multisine ms = multisine(0.01);
  id::SteppedSineSpec ss;
  ss.sample_rate_hz = kRate;
  ss.frequencies_hz = {200, 500, 1000};
  ss.amplitude = 0.01;
  const id::SteppedSine stepped = id::design_stepped_sine(ss);
  const id::LogChirpGenerator chirp = id::design_log_chirp(
      {.sample_rate_hz = kRate, .f0_hz = 10, .f1_hz = 1000, .duration_s = 0.05, .amplitude = 0.01});
  const id::PrbsGenerator prbs = id::design_prbs({.order = 7, .amplitude = 0.01, .divider = 3});
  std::vector<Command> commands;
  for (const ExcitationPoint p :
       {ExcitationPoint::kPlantInput, ExcitationPoint::kReference, ExcitationPoint::kOpenLoop}) {
    commands.push_back(
        start(Excitation::from_table(ms.table.data(), ms.table.size(), 2000, p, 20)));
    commands.push_back(start(Excitation::from_stepped_sine(stepped.generator, p, 20)));
    commands.push_back(start(Excitation::from_chirp(chirp, p, 20)));
    commands.push_back(start(Excitation::from_prbs(prbs, 2000, p, 20)));
  }
  DelayedGain plant(0.5);
  LoopCore core(setup(controller(0.4, 300.0, -1.0, 1.0), 0.5, 0.1), plant,
                LoopCore::Options{.start_running = true});
  double sum = 0.0;
  std::uint64_t started = 0;
  rt::AllocCounts here{};
  std::uint64_t process = 0;
  {
    const std::uint64_t process_before = rt::process_allocations();
    const rt::ScopedAllocCount scope;
    for (int k = 0; k < 200000; ++k) {
      if (k % 2500 == 0) {
        core.apply(commands[static_cast<std::size_t>(k / 2500) % commands.size()]);
        started += core.excitation_engaged(0) ? 1U : 0U;
      }
      if (k % 2500 == 1200) core.apply(stop());
      core.step();
      sum += core.last().axes[0].sample.excitation + core.last().axes[0].sample.output;
    }
    here = scope.counts();
    process = rt::process_allocations() - process_before;
  }
  EXPECT_EQ(here.allocations, 0U);
  EXPECT_EQ(process, 0U);
  EXPECT_EQ(started, 80U);  // every start taken: each earlier run had ended (no trip)
  EXPECT_EQ(core.state(0), AxisState::kRunning);
  EXPECT_TRUE(std::isfinite(sum));
}

}  // namespace
}  // namespace nanoloop::daemon
