#include "nanoloop/daemon/loop_core.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <ranges>
#include <stdexcept>

namespace nanoloop::daemon {

std::string_view to_string(AxisState s) noexcept {
  switch (s) {
    case AxisState::kDisabled:
      return "DISABLED";
    case AxisState::kArmed:
      return "ARMED";
    case AxisState::kRunning:
      return "RUNNING";
    case AxisState::kFault:
      return "FAULT";
  }
  return "?";
}

std::string_view to_string(FaultCause c) noexcept {
  switch (c) {
    case FaultCause::kNone:
      return "none";
    case FaultCause::kSensor:
      return "sensor";
    case FaultCause::kFollowingError:
      return "following_error";
    case FaultCause::kSaturation:
      return "saturation";
    case FaultCause::kOverrun:
      return "overrun";
    case FaultCause::kBackend:
      return "backend";
    case FaultCause::kPlausibility:
      return "plausibility";
  }
  return "?";
}

namespace {
std::string channel_list(std::span<const hal::ChannelInfo> channels) {
  if (channels.empty()) return "none";
  return fmt::format("{}",
                     fmt::join(channels | std::views::transform(&hal::ChannelInfo::name), ", "));
}
}  // namespace

LoopCore::LoopCore(const LoopSetup& setup, hal::Backend& backend)
    : LoopCore(setup, backend, Options{}) {}

LoopCore::LoopCore(const LoopSetup& setup, hal::Backend& backend, const Options& options)
    : backend_(&backend), options_(options), period_s_(setup.period_s()) {
  if (setup.axes.size() > kMaxAxes)
    throw std::invalid_argument(fmt::format("{}: {} axes configured, at most {} are supported",
                                            setup.source, setup.axes.size(), kMaxAxes));
  for (const AxisSetup& a : setup.axes) {
    const auto in = hal::find_channel(backend.inputs(), a.sensor);
    if (!in)
      throw std::invalid_argument(fmt::format(
          "{}: axes.{}.sensor: '{}' is not an input channel of the {} backend (inputs: {})",
          setup.source, a.name, a.sensor, backend.kind(), channel_list(backend.inputs())));
    const auto out = hal::find_channel(backend.outputs(), a.actuator);
    if (!out)
      throw std::invalid_argument(fmt::format(
          "{}: axes.{}.actuator: '{}' is not an output channel of the {} backend (outputs: {})",
          setup.source, a.name, a.actuator, backend.kind(), channel_list(backend.outputs())));
    Axis ax;
    ax.name = a.name;
    ax.sensor = *in;
    ax.actuator = *out;
    ax.pipeline = AxisPipeline(a.coefficients, a.limits);
    ax.safe_output = a.safe_output;
    ax.output = a.safe_output;
    ax.following_error_max = a.following_error_max;
    ax.saturation_max_cycles =
        a.saturation_max_s > 0
            ? static_cast<std::uint64_t>(std::ceil(a.saturation_max_s * setup.rate_hz))
            : 0;
    ax.stale_max_cycles = static_cast<std::uint64_t>(a.stale_max_cycles);
    ax.feedforward_fade_cycles = static_cast<std::uint32_t>(
        std::llround(std::clamp(a.feedforward_fade_s, 0.0, kMaxFeedforwardFade_s) * setup.rate_hz));
    ax.state = options.start_running ? AxisState::kRunning : AxisState::kDisabled;
    if (a.plausibility.enabled()) ax.monitor = InnovationMonitor(a.plausibility, a.safe_output);
    axes_.push_back(std::move(ax));
  }
  max_consecutive_overruns_ = static_cast<std::uint64_t>(setup.max_consecutive_overruns);
  stop_cycles_ = std::max<std::uint64_t>(
      1, static_cast<std::uint64_t>(std::llround(options.stop_ramp_s * setup.rate_hz)));
  inputs_.resize(backend.inputs().size());
  outputs_.assign(backend.outputs().size(), 0.0);
  for (const Axis& a : axes_) outputs_[a.actuator] = a.safe_output;
  record_.axis_count = static_cast<std::uint8_t>(axes_.size());
}

std::size_t LoopCore::axis_index(const std::string& name) const {
  for (std::size_t i = 0; i < axes_.size(); ++i)
    if (axes_[i].name == name) return i;
  throw std::invalid_argument(fmt::format(
      "no axis '{}' in the configuration (axes: {})", name,
      fmt::join(
          axes_ | std::views::transform([](const auto& a) -> const std::string& { return a.name; }),
          ", ")));
}

double LoopCore::measurement(std::size_t i) const noexcept {
  return inputs_[axes_[i].sensor].value;
}

void LoopCore::apply(const Command& c) noexcept {
  record_.last_command_id = c.id;
  if (c.kind == Command::Kind::kStartExcitation && c.axis < axes_.size())
    ++axes_[c.axis].excitation_starts;
  if (c.kind == Command::Kind::kTrajectory && c.feedforward.valid() && c.axis < axes_.size()) {
    ++axes_[c.axis].feedforward_sets;
  }
  if (c.kind == Command::Kind::kTrajectory && c.feedforward2.valid() && c.axis2 < axes_.size())
    ++axes_[c.axis2].feedforward_sets;
  if (c.kind == Command::Kind::kSetFeedforward && c.axis < axes_.size())
    ++axes_[c.axis].feedforward_sets;
  if (c.axis >= axes_.size() || stopping_) {
    ++counters_.commands_ignored;
    return;
  }
  Axis& a = axes_[c.axis];
  const bool running = a.state == AxisState::kRunning;
  bool ok = true;
  switch (c.kind) {
    case Command::Kind::kArm:
      ok = a.state == AxisState::kDisabled;
      if (ok) {
        a.state = AxisState::kArmed;
        a.good_sensor_cycles = 0;
        a.bad_sensor_cycles = 0;
      }
      break;
    case Command::Kind::kDisarm:
      ok = a.state == AxisState::kArmed || running;
      if (ok) {
        a.state = AxisState::kDisabled;
        a.pipeline.reset_controller();
        a.excitation.abort();
        a.feedforward.clear();
      }
      break;
    case Command::Kind::kResetFault:
      ok = a.state == AxisState::kFault;
      if (ok) {
        a.state = AxisState::kDisabled;
        a.cause = FaultCause::kNone;
      }
      break;
    case Command::Kind::kSetpoint:
      ok = running;
      if (ok) {
        a.pipeline.set_setpoint(c.value, c.velocity);   // 0: at the slew limit
        a.feedforward.drop(a.feedforward_fade_cycles);  // the trajectory has ended: fade out
      }
      break;
    case Command::Kind::kTrajectory: {
      const bool two = c.trajectory.axis_count() == 2;
      ok = running && (!two || (c.axis2 < axes_.size() && c.axis2 != c.axis &&
                                axes_[c.axis2].state == AxisState::kRunning));
      // A one-shot table rides with its own non-periodic one-axis move, a periodic table (one
      // per axis) with a periodic trajectory of exactly its period, or the move is refused.
      const bool table = c.feedforward.valid(), table2 = c.feedforward2.valid();
      const auto one_period = [&](const FeedforwardTable& f) {
        const double periods = static_cast<double>(f.size) * c.trajectory.freq_hz() * period_s_;
        return !f.one_shot && c.trajectory.periodic() && std::abs(periods - 1.0) <= 1e-9;
      };
      ok = ok && (!table || (c.feedforward.one_shot ? !two && !c.trajectory.periodic()
                                                    : one_period(c.feedforward)));
      ok = ok && (!table2 || (two && one_period(c.feedforward2)));
      if (ok) {
        std::array<double, Trajectory::kMaxAxes> start{a.pipeline.reference(), 0.0};
        if (two) start[1] = axes_[c.axis2].pipeline.reference();
        a.pipeline.start_trajectory(c.trajectory, 0, start);
        // A table belongs to the trajectory it was made for: the old one fades out.
        a.feedforward.drop(a.feedforward_fade_cycles);
        if (table) (void)a.feedforward.set(c.feedforward);  // plays from sample 0
        if (two) {
          Axis& b = axes_[c.axis2];
          b.pipeline.start_trajectory(c.trajectory, 1, start);
          b.feedforward.drop(b.feedforward_fade_cycles);
          if (table2) (void)b.feedforward.set(c.feedforward2);  // plays from sample 0
        }
      }
      break;
    }
    case Command::Kind::kStopTrajectory:
      a.pipeline.stop_trajectory();
      a.feedforward.drop(a.feedforward_fade_cycles);
      break;
    case Command::Kind::kSwapController:
      // Bumpless whatever the state: outside RUNNING the controller is idle anyway. Not during an
      // open-loop excitation, which re-holds the controller at its end.
      ok = !(a.excitation.engaged() && a.excitation.point() == ExcitationPoint::kOpenLoop);
      if (ok) a.pipeline.swap_controller(c.coefficients);
      break;
    case Command::Kind::kSetLimits:
      a.pipeline.set_limits(c.limits);
      break;
    case Command::Kind::kStartExcitation: {
      const controllers::OutputLimits& lim = a.pipeline.controller().coefficients().limits;
      const bool bounded = std::isfinite(lim.min) && std::isfinite(lim.max);
      ok = running && (c.excitation.point != ExcitationPoint::kOpenLoop || bounded) &&
           a.excitation.start(c.excitation);
      if (ok) a.open_loop_hold = a.output;
      break;
    }
    case Command::Kind::kStopExcitation:
      ok = a.excitation.engaged();
      a.excitation.stop();
      break;
    case Command::Kind::kSetFeedforward: {
      // Only for the periodic trajectory running now, and only a table of exactly its period.
      // A one-shot table only for a non-periodic move that has not played its first sample.
      const Trajectory& t = a.pipeline.trajectory();
      const double periods = static_cast<double>(c.feedforward.size) * t.freq_hz() * period_s_;
      const bool fits = c.feedforward.one_shot ? !t.periodic() && t.axis_count() == 1 &&
                                                     a.pipeline.trajectory_cycle() == 0
                                               : t.periodic() && std::abs(periods - 1.0) <= 1e-9;
      ok = running && a.pipeline.trajectory_active() && fits && a.feedforward.set(c.feedforward);
      break;
    }
    case Command::Kind::kClearFeedforward:
      ok = a.feedforward.engaged();
      a.feedforward.drop(a.feedforward_fade_cycles);
      break;
  }
  if (ok)
    ++counters_.commands_applied;
  else
    ++counters_.commands_ignored;
}

void LoopCore::request_stop() noexcept {
  if (stopping_) return;
  stopping_ = true;
  stop_cycle_ = 0;
  for (Axis& a : axes_) {
    a.stop_from = a.output;
    a.feedforward.clear();
  }
}

void LoopCore::trip(Axis& a, FaultCause cause, double value, double limit) noexcept {
  a.state = AxisState::kFault;
  a.cause = cause;
  a.trip = TripDetail{};
  a.trip.cause = cause;
  a.trip.cycle = record_.cycle;
  a.trip.t_s = static_cast<double>(record_.cycle) * period_s_;
  a.trip.value = value;
  a.trip.limit = limit;
  a.trip.reference = a.pipeline.reference();
  a.trip.measurement = inputs_[a.sensor].value;
  a.trip.output = a.output;
  a.trip.sensor = inputs_[a.sensor].status;
  a.pipeline.reset_controller();
  a.excitation.abort();
  // A trip ends the move: the table is dropped (feedforward.hpp), the safe value has the output.
  a.feedforward.clear();
  ++counters_.trips[static_cast<std::size_t>(cause)];
}

double LoopCore::run_axis(Axis& a, const hal::Sample& s, AxisRecord& r) noexcept {
  const bool sensor_ok = s.status == hal::SampleStatus::kOk;
  const bool plausible = a.monitor.model().enabled();
  if (plausible) {
    if (sensor_ok)
      (void)a.monitor.measure(s.value);
    else
      a.monitor.bad();
  }
  if (sensor_ok) {
    a.last_good_measurement = s.value;
    a.bad_sensor_cycles = 0;
    ++a.good_sensor_cycles;
  } else {
    ++a.bad_sensor_cycles;
    a.good_sensor_cycles = 0;
  }
  const bool active = a.state == AxisState::kArmed || a.state == AxisState::kRunning;
  if (active && a.bad_sensor_cycles > a.stale_max_cycles)
    trip(a, FaultCause::kSensor, static_cast<double>(a.bad_sensor_cycles),
         static_cast<double>(a.stale_max_cycles));
  if (a.state == AxisState::kArmed &&
      a.good_sensor_cycles >= static_cast<std::uint64_t>(options_.arm_cycles)) {
    // Bumpless start: the reference is where the axis is, the controller outputs the safe value.
    a.pipeline.hold(a.last_good_measurement, a.safe_output);
    a.saturated_cycles = 0;
    a.monitor.restart_count();
    a.state = AxisState::kRunning;
  }
  if (a.state != AxisState::kRunning) {
    // The error as the loop would see it, also while it does not act on it (after a trip it
    // shows how far the axis is from where it was meant to be).
    r.sample = AxisSample{a.pipeline.reference(),
                          s.value,
                          a.pipeline.reference() - a.last_good_measurement,
                          a.safe_output,
                          false,
                          false,
                          0.0};
    return a.safe_output;
  }
  // A bad sample (within the stale allowance) never reaches the controller: it sees the last
  // good one.
  const bool exciting = a.excitation.engaged();
  const ExcitationPoint point = a.excitation.point();
  const double d = exciting ? a.excitation.next() : 0.0;
  AxisSample out;
  const controllers::OutputLimits& lim = a.pipeline.controller().coefficients().limits;
  if (exciting && point == ExcitationPoint::kOpenLoop) {
    // The controller is out of the loop: u = [u_hold + d]; the reference stays.
    const double raw = a.open_loop_hold + d;
    out.reference = a.pipeline.reference();
    out.error = out.reference - a.last_good_measurement;
    out.output = std::clamp(raw, lim.min, lim.max);
    out.saturated = out.output != raw;
  } else {
    // The feedforward table's sample for the trajectory sample this step uses (feedforward.hpp),
    // and an excitation at the plant input: both are added to the controller's output inside
    // its clamp, u = [C(r - y) + ff[k] + d], so its anti-windup sees when the sum saturates.
    // A dropped table fades out (feedforward.hpp); without table or fade next() gives 0.
    if (a.feedforward.engaged() && !a.pipeline.trajectory_active())
      a.feedforward.drop(a.feedforward_fade_cycles);
    const double ff = a.feedforward.next(a.pipeline.trajectory_cycle());
    const double dp = exciting && point == ExcitationPoint::kPlantInput ? d : 0.0;
    out = a.pipeline.step(a.last_good_measurement,
                          exciting && point == ExcitationPoint::kReference ? d : 0.0, ff + dp);
    out.feedforward = ff;
  }
  out.excitation = d;
  out.measurement = s.value;
  r.excitation_active = a.excitation.last_active();
  r.excitation_index = a.excitation.last_index();
  a.saturated_cycles = out.saturated ? a.saturated_cycles + 1 : 0;
  // Strictly above: `following-error: 0.005` is the largest error allowed, so an error of exactly
  // 0.005 runs (Safety.FollowingErrorEqualToTheLimitIsAllowedAndTheNextDoubleAboveTrips).
  if (a.following_error_max > 0 && std::abs(out.error) > a.following_error_max) {
    trip(a, FaultCause::kFollowingError, out.error, a.following_error_max);
  } else if (a.saturation_max_cycles > 0 && a.saturated_cycles > a.saturation_max_cycles) {
    trip(a, FaultCause::kSaturation, static_cast<double>(a.saturated_cycles) * period_s_,
         static_cast<double>(a.saturation_max_cycles) * period_s_);
  } else if (plausible && a.monitor.tripped()) {
    trip(a, FaultCause::kPlausibility, a.monitor.innovation(), a.monitor.model().bound);
  }
  if (a.state == AxisState::kFault) {  // the trip acts in this cycle
    a.trip.reference = out.reference;
    a.trip.output = out.output;
    out.output = a.safe_output;
    r.excitation_active = false;  // not applied: the safe value was
  } else if (exciting && point == ExcitationPoint::kOpenLoop && !a.excitation.engaged()) {
    // The open-loop run's fade is over: the controller continues from this output.
    a.pipeline.rehold(a.last_good_measurement, out.output);
  }
  r.sample = out;
  return out.output;
}

void LoopCore::step(std::int64_t due_ns) noexcept {
  record_.read = backend_->read_inputs(inputs_);
  // A backend that reports a slow cycle (a late DAQ, an injected slow_cycle fault) counts like
  // an overrun of the timer: either, N times in a row, trips.
  slow_cycles_ = record_.read.slow_cycle ? slow_cycles_ + 1 : 0;
  const bool overrun_trip =
      max_consecutive_overruns_ > 0 && (consecutive_overruns_ >= max_consecutive_overruns_ ||
                                        slow_cycles_ >= max_consecutive_overruns_);
  for (std::size_t i = 0; i < axes_.size(); ++i) {
    Axis& a = axes_[i];
    AxisRecord& r = record_.axes[i];
    const bool active = a.state == AxisState::kArmed || a.state == AxisState::kRunning;
    if (active && !record_.read.ok()) {
      trip(a, FaultCause::kBackend);
      a.trip.backend = record_.read.error;
    }
    if (active && overrun_trip && a.state != AxisState::kFault)
      trip(a, FaultCause::kOverrun,
           static_cast<double>(std::max(consecutive_overruns_, slow_cycles_)),
           static_cast<double>(max_consecutive_overruns_));
    const hal::Sample& s = inputs_[a.sensor];
    r.sensor = s.status;
    r.excitation_active = false;
    double u = 0.0;
    if (!stopping_) {
      u = run_axis(a, s, r);
    } else {
      // Shutting down: the controller is out of the loop (its output is no longer applied, so
      // its checks would only trip on the ramp itself). The output ramps from where it was when
      // the stop came to the safe value; then the axis is DISABLED. A FAULT stays a FAULT.
      a.excitation.abort();
      const double f =
          std::min(1.0, static_cast<double>(stop_cycle_ + 1) / static_cast<double>(stop_cycles_));
      u = a.stop_from + (a.safe_output - a.stop_from) * f;
      if (a.state == AxisState::kRunning || a.state == AxisState::kArmed) {
        a.pipeline.reset_controller();
        if (f >= 1.0) a.state = AxisState::kDisabled;
      }
      const double used = s.status == hal::SampleStatus::kOk ? s.value : a.last_good_measurement;
      r.sample = AxisSample{
          a.pipeline.reference(), s.value, a.pipeline.reference() - used, u, false, false, 0.0};
    }
    a.output = u;
    outputs_[a.actuator] = u;
    r.excitation_engaged = a.excitation.engaged();
    r.excitation_starts = a.excitation_starts;
    r.feedforward_active_id = a.feedforward.active_id();
    r.feedforward_pending_id = a.feedforward.pending_id();
    r.feedforward_period = a.feedforward.last_period();
    r.feedforward_index = a.feedforward.last_index();
    r.feedforward_sets = a.feedforward_sets;
    if (a.monitor.model().enabled()) a.monitor.advance(u);  // the output actually written
    r.state = a.state;
    r.cause = a.cause;
  }
  record_.write = backend_->write_outputs(outputs_);
  if (!record_.write.ok()) {
    for (std::size_t i = 0; i < axes_.size(); ++i) {
      Axis& a = axes_[i];
      if (a.state != AxisState::kArmed && a.state != AxisState::kRunning) continue;
      trip(a, FaultCause::kBackend);
      a.trip.backend = record_.write.error;
      a.trip.in_write = true;
      record_.axes[i].state = a.state;  // the record of this cycle shows the trip
      record_.axes[i].cause = a.cause;
      record_.axes[i].excitation_active = false;
      record_.axes[i].excitation_engaged = false;
    }
  }
  if (stopping_ && ++stop_cycle_ >= stop_cycles_) stopped_ = true;
  record_.t_s = static_cast<double>(record_.cycle) * period_s_;
  record_.due_ns = due_ns;
  ++record_.cycle;
}

}  // namespace nanoloop::daemon
