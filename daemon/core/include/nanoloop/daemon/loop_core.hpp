#pragma once
// One cycle of the loop, as the RT thread of nanoloopd and `nanoloop simulate` both run it:
//   commands -> backend.read_inputs() -> per axis: safety checks, pipeline ->
//   backend.write_outputs()
//   -> cycle record (telemetry).
// Built outside the RT thread (channel lookups, buffers sized once); everything called per
// cycle is noexcept and allocates nothing.
//
// Safety, per axis (README "Design": safety model):
//   DISABLED --arm--> ARMED --(sensor ok for arm_cycles)--> RUNNING
//   any --trip--> FAULT (latched) --reset-fault--> DISABLED;  ARMED/RUNNING --disarm--> DISABLED
// Outside RUNNING the actuator holds its safe value. Trips: sensor not ok for more than
// stale-cycles in a row, |following error| over its limit, output saturated longer than its
// limit, too many consecutive overruns, a backend error. A trip acts in the same cycle: the
// output written that cycle is the safe value, the controller is reset, the cause recorded.

#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/daemon/axis_pipeline.hpp"
#include "nanoloop/daemon/excitation.hpp"
#include "nanoloop/daemon/feedforward.hpp"
#include "nanoloop/daemon/plausibility.hpp"
#include "nanoloop/hal/backend.hpp"

namespace nanoloop::daemon {

inline constexpr std::size_t kMaxAxes = 8;
/// A dropped feedforward table fades out over this long by default (feedforward.hpp; the axis's
/// `feedforward: {fade-time: S}`), and at most over kMaxFeedforwardFade_s.
inline constexpr double kDefaultFeedforwardFade_s = 0.05;
inline constexpr double kMaxFeedforwardFade_s = 10.0;

/// One axis as the loop runs it: plain data (the loader makes it from the YAML config,
/// loop_setup() in config.hpp; tests and tools may fill it directly).
struct AxisSetup {
  std::string name;
  std::string sensor;                             ///< input channel name of the backend
  std::string actuator;                           ///< output channel name of the backend
  controllers::RuntimeCoefficients coefficients;  ///< the controller at the loop period
  AxisLimits limits;
  double safe_output = 0.0;          ///< actuator value in DISABLED/ARMED/FAULT
  double following_error_max = 0.0;  ///< |ref - meas| above this trips (0: off)
  double saturation_max_s = 0.0;     ///< output saturated longer than this trips (0: off)
  int stale_max_cycles = 3;          ///< sensor not ok for more cycles than this trips
  PlausibilityModel plausibility{};  ///< innovation check (plausibility.hpp); order 0: off
  /// A feedforward table dropped by the end of its trajectory or kClearFeedforward fades out
  /// over this long [s] (feedforward.hpp; 0: at once; clamped to kMaxFeedforwardFade_s).
  double feedforward_fade_s = kDefaultFeedforwardFade_s;
};

struct LoopSetup {
  std::string source;  ///< where it came from (the config file), for messages
  double rate_hz = 0.0;
  int max_consecutive_overruns = 10;  ///< this many missed periods in a row trip every axis
  std::vector<AxisSetup> axes;

  [[nodiscard]] double period_s() const noexcept { return 1.0 / rate_hz; }
};

enum class AxisState : std::uint8_t { kDisabled, kArmed, kRunning, kFault };
enum class FaultCause : std::uint8_t {
  kNone,
  kSensor,
  kFollowingError,
  kSaturation,
  kOverrun,
  kBackend,
  kPlausibility
};
inline constexpr std::size_t kFaultCauses = 7;

[[nodiscard]] std::string_view to_string(AxisState s) noexcept;
[[nodiscard]] std::string_view to_string(FaultCause c) noexcept;

/// What reaches the loop through the command ring: plain data, validated before it is pushed.
///   kStartExcitation  starts `excitation` on `axis` (excitation.hpp): only in RUNNING, only when
///                     no run is engaged there, only a valid() one, and kOpenLoop only on an axis
///                     with finite output limits; otherwise ignored (commands_ignored).
///   kStopExcitation   fades the axis's run out (bumpless); ignored when none is playing.
/// During an open-loop run kSwapController is ignored (the controller is out of the loop).
///   kSetFeedforward   makes `feedforward` the axis's pending table, swapped in at the next period
///                     boundary of its running periodic trajectory (feedforward.hpp: when it is
///                     accepted, when the tables are dropped, who owns the samples).
///                     A one-shot table (feedforward.hpp) only on a non-periodic trajectory
///                     that has not played its first sample yet.
///   kClearFeedforward drops the axis's tables, fading out what they played (feedforward.hpp);
///                     ignored when it has none.
///   kTrajectory       may carry a one-shot `feedforward` table for its non-periodic, one-axis
///                     trajectory: started together, the table plays from sample 0. A table that
///                     does not fit (not one-shot, a periodic or two-axis trajectory) makes the
///                     whole command ignored: nothing is half-applied.
struct Command {
  enum class Kind : std::uint8_t {
    kArm,
    kDisarm,
    kResetFault,
    kSetpoint,
    kTrajectory,
    kStopTrajectory,
    kSwapController,
    kSetLimits,
    kStartExcitation,
    kStopExcitation,
    kSetFeedforward,
    kClearFeedforward,
  };
  Kind kind = Kind::kArm;
  std::uint8_t axis = 0;
  std::uint8_t axis2 = 0xff;  ///< second axis of a two-axis trajectory
  std::uint64_t id = 0;       ///< request id, echoed in the telemetry
  double value = 0.0;         ///< setpoint
  double velocity = 0.0;      ///< setpoint: its speed (> 0), or 0 for the slew limit
  Trajectory trajectory{};
  controllers::RuntimeCoefficients coefficients{};
  AxisLimits limits{};
  Excitation excitation{};  ///< kStartExcitation
  /// kSetFeedforward; kTrajectory (optional): a one-shot table of a non-periodic one-axis move,
  /// or a periodic table of one period of a periodic trajectory, for `axis`.
  FeedforwardTable feedforward{};
  /// kTrajectory of two axes (optional): axis2's periodic table. A table riding with its
  /// trajectory plays from the trajectory's first sample, however the ring is drained.
  FeedforwardTable feedforward2{};
};

/// What a trip saw, kept by LoopCore for the axis's latest trip: plain data, filled in the cycle
/// the trip acts, so a thread outside the loop can report it (nanoloopd's log, simulate).
///   sensor           value = bad samples in a row, limit = limits.stale-cycles; `sensor` is the
///                    status of the sample that tripped
///   following_error  value = the error reference - measurement, limit = limits.following-error
///   saturation       value = time the output has been at its clamp [s], limit =
///                    limits.saturation-time; `output` is the clamped output
///   overrun          value = missed periods (or slow backend cycles) in a row, limit =
///                    loop.realtime.max-consecutive-overruns
///   backend          `backend` is the read's or the write's error (`in_write` says which)
///   plausibility     value = the innovation (measurement - the model's prediction), limit =
///                    limits.plausibility.bound, exceeded limits.plausibility.cycles in a row
struct TripDetail {
  FaultCause cause = FaultCause::kNone;
  std::uint64_t cycle = 0;  ///< the cycle the trip acted in, counted from 0 (t_s = cycle x period;
                            ///< that cycle's CycleRecord::cycle, cycles executed, is one more)
  double t_s = 0.0;         ///< its loop time
  double value = 0.0;
  double limit = 0.0;
  double reference = 0.0;    ///< what the loop had in that cycle
  double measurement = 0.0;  ///< the sensor's value (the sample's, whatever its status)
  double output = 0.0;       ///< the controller's output before the safe value replaced it
  hal::SampleStatus sensor = hal::SampleStatus::kOk;
  hal::BackendError backend = hal::BackendError::kNone;
  bool in_write = false;
};

struct AxisRecord {
  /// reference, measurement (the sensor's value, whatever its status), error = reference - the
  /// measurement the loop used (the last good one while the sensor is not ok), output.
  AxisSample sample;
  hal::SampleStatus sensor = hal::SampleStatus::kOk;
  AxisState state = AxisState::kDisabled;
  FaultCause cause = FaultCause::kNone;
  /// Identification (excitation.hpp): sample.excitation is the d injected this cycle;
  /// excitation_active: this cycle is sample excitation_index of the run (the source played; a
  /// recorder keeps exactly these); excitation_engaged: a run is playing or fading out.
  bool excitation_active = false;
  bool excitation_engaged = false;
  std::uint64_t excitation_index = 0;
  /// kStartExcitation commands for this axis the loop has taken from its ring so far, applied or
  /// ignored: a caller that pushed N of them knows the loop holds no pointer into the N-th's
  /// storage once this is N and excitation_engaged is false (excitation.hpp's ownership rule).
  std::uint64_t excitation_starts = 0;
  /// Feedforward (feedforward.hpp): the ids of the table in use and of the one waiting for the
  /// next period boundary (0: none), and the period count and index (trajectory sample index =
  /// feedforward_period x N + feedforward_index) of the active table's sample played this cycle.
  std::uint64_t feedforward_active_id = 0;
  std::uint64_t feedforward_pending_id = 0;
  std::uint64_t feedforward_period = 0;
  std::uint32_t feedforward_index = 0;
  /// kSetFeedforward commands for this axis the loop has taken from its ring so far, and
  /// kTrajectory commands carrying a table for it (periodic or one-shot), applied or ignored: a
  /// table whose
  /// command was the N-th is no longer in the ring once this is N (the learner's half of the
  /// ownership rule, as excitation_starts is for excitation runs).
  std::uint64_t feedforward_sets = 0;
};

/// What one cycle produced: the telemetry record.
struct CycleRecord {
  std::uint64_t cycle = 0;
  double t_s = 0.0;         ///< loop time: cycle * period (a skipped period does not advance it)
  std::int64_t due_ns = 0;  ///< CLOCK_MONOTONIC deadline of this cycle (nanoloopd; 0 in simulate)
  std::array<AxisRecord, kMaxAxes> axes{};
  std::uint8_t axis_count = 0;
  hal::CycleStatus read{};
  hal::CycleStatus write{};
  std::uint64_t last_command_id = 0;
};

struct LoopCounters {
  std::array<std::uint64_t, kFaultCauses> trips{};  ///< by cause
  std::uint64_t commands_applied = 0;
  std::uint64_t commands_ignored = 0;  ///< not valid in the axis's state
};

class LoopCore {
 public:
  struct Options {
    bool start_running = false;  ///< simulate: axes start RUNNING (no arming sequence)
    int arm_cycles = 100;        ///< ARMED -> RUNNING after this many cycles of good sensors
    double stop_ramp_s = 0.05;   ///< request_stop(): ramp outputs to their safe values this long
  };

  /// Resolves every axis's sensor and actuator channel in the backend. Throws
  /// std::invalid_argument naming the axis, the channel and the channels the backend has.
  LoopCore(const LoopSetup& setup, hal::Backend& backend);
  LoopCore(const LoopSetup& setup, hal::Backend& backend, const Options& options);

  /// Applies a command between cycles (the RT thread drains its ring into this).
  void apply(const Command& c) noexcept;
  /// consecutive missed periods as the timer counts them; trips every active axis at the limit.
  void note_overruns(std::uint64_t consecutive) noexcept { consecutive_overruns_ = consecutive; }
  /// Starts ramping every output to its safe value; stopped() once done.
  void request_stop() noexcept;
  [[nodiscard]] bool stopped() const noexcept { return stopped_; }

  /// One cycle. due_ns: when the RT loop's timer planned it (CLOCK_MONOTONIC), for the record.
  void step(std::int64_t due_ns = 0) noexcept;

  [[nodiscard]] std::size_t axis_count() const noexcept { return axes_.size(); }
  [[nodiscard]] AxisPipeline& axis(std::size_t i) noexcept { return axes_[i].pipeline; }
  [[nodiscard]] const AxisPipeline& axis(std::size_t i) const noexcept { return axes_[i].pipeline; }
  [[nodiscard]] AxisState state(std::size_t i) const noexcept { return axes_[i].state; }
  [[nodiscard]] FaultCause fault_cause(std::size_t i) const noexcept { return axes_[i].cause; }
  /// The axis's latest trip (cause kNone: it never tripped).
  [[nodiscard]] const TripDetail& trip_detail(std::size_t i) const noexcept {
    return axes_[i].trip;
  }
  /// Index of the axis called name; throws std::invalid_argument listing the axes otherwise.
  [[nodiscard]] std::size_t axis_index(const std::string& name) const;
  [[nodiscard]] const std::string& axis_name(std::size_t i) const noexcept { return axes_[i].name; }
  [[nodiscard]] const CycleRecord& last() const noexcept { return record_; }
  [[nodiscard]] const LoopCounters& counters() const noexcept { return counters_; }
  [[nodiscard]] double period_s() const noexcept { return period_s_; }
  /// An excitation run is playing or fading on axis i (excitation.hpp).
  [[nodiscard]] bool excitation_engaged(std::size_t i) const noexcept {
    return axes_[i].excitation.engaged();
  }
  /// Axis i's feedforward tables (feedforward.hpp), for the loop's own thread.
  [[nodiscard]] const FeedforwardPlayer& feedforward(std::size_t i) const noexcept {
    return axes_[i].feedforward;
  }
  /// The last value read from each axis's sensor.
  [[nodiscard]] double measurement(std::size_t i) const noexcept;
  /// The axis's last innovation (measurement - the model's prediction; 0 without
  /// limits.plausibility).
  [[nodiscard]] double innovation(std::size_t i) const noexcept {
    return axes_[i].monitor.innovation();
  }

 private:
  struct Axis {
    std::string name;
    std::size_t sensor = 0;
    std::size_t actuator = 0;
    AxisPipeline pipeline;
    double safe_output = 0.0;
    double following_error_max = 0.0;
    std::uint64_t saturation_max_cycles = 0;
    std::uint64_t stale_max_cycles = 0;
    AxisState state = AxisState::kDisabled;
    FaultCause cause = FaultCause::kNone;
    std::uint64_t bad_sensor_cycles = 0;
    std::uint64_t saturated_cycles = 0;
    std::uint64_t good_sensor_cycles = 0;
    double last_good_measurement = 0.0;
    InnovationMonitor monitor{};
    double output = 0.0;
    double stop_from = 0.0;
    TripDetail trip{};
    ExcitationPlayer excitation;
    double open_loop_hold = 0.0;          ///< u_hold of an open-loop run
    std::uint64_t excitation_starts = 0;  ///< AxisRecord::excitation_starts
    FeedforwardPlayer feedforward;
    std::uint64_t feedforward_sets = 0;         ///< AxisRecord::feedforward_sets
    std::uint32_t feedforward_fade_cycles = 0;  ///< AxisSetup::feedforward_fade_s in cycles
  };
  /// Trips `a` with `cause`; the detail's value and limit as TripDetail says for the cause.
  void trip(Axis& a, FaultCause cause, double value = 0.0, double limit = 0.0) noexcept;
  [[nodiscard]] double run_axis(Axis& a, const hal::Sample& s, AxisRecord& r) noexcept;

  hal::Backend* backend_;
  Options options_;
  std::vector<Axis> axes_;
  std::vector<hal::Sample> inputs_;
  std::vector<double> outputs_;
  CycleRecord record_{};
  LoopCounters counters_{};
  double period_s_ = 0.0;
  std::uint64_t max_consecutive_overruns_ = 0;
  std::uint64_t consecutive_overruns_ = 0;
  std::uint64_t slow_cycles_ = 0;  // consecutive cycles the backend reported slow
  bool stopping_ = false;
  bool stopped_ = false;
  std::uint64_t stop_cycle_ = 0;
  std::uint64_t stop_cycles_ = 1;
};

}  // namespace nanoloop::daemon
