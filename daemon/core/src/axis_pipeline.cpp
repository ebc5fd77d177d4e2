#include "nanoloop/daemon/axis_pipeline.hpp"

#include <algorithm>
#include <cmath>

namespace nanoloop::daemon {

AxisPipeline::AxisPipeline(const controllers::RuntimeCoefficients& c,
                           const AxisLimits& limits) noexcept
    : controller_(c), limits_(limits), dt_s_(c.dt_s) {
  setpoint_ = clamp_range(0.0);
  reference_ = setpoint_;
}

double AxisPipeline::clamp_range(double v) const noexcept {
  return std::clamp(v, limits_.ref_min, limits_.ref_max);
}

void AxisPipeline::set_setpoint(double value, double velocity) noexcept {
  trajectory_active_ = false;
  setpoint_ = clamp_range(value);
  setpoint_velocity_ = velocity > 0.0 ? velocity : std::numeric_limits<double>::infinity();
}

void AxisPipeline::start_trajectory(
    const Trajectory& t, std::size_t component,
    const std::array<double, Trajectory::kMaxAxes>& start_position) noexcept {
  trajectory_ = t;
  trajectory_.start(start_position);
  component_ = std::min(component, Trajectory::kMaxAxes - 1);
  trajectory_active_ = true;
  trajectory_cycle_ = 0;
  setpoint_velocity_ = std::numeric_limits<double>::infinity();
}

void AxisPipeline::stop_trajectory() noexcept {
  if (!trajectory_active_) return;
  setpoint_ = clamp_range(reference_);
  setpoint_velocity_ = std::numeric_limits<double>::infinity();
  trajectory_active_ = false;
}

void AxisPipeline::hold(double measurement, double output) noexcept {
  trajectory_active_ = false;
  setpoint_ = clamp_range(measurement);
  setpoint_velocity_ = std::numeric_limits<double>::infinity();
  reference_ = setpoint_;
  controller_.reset_to_output(output, reference_, measurement);
}

void AxisPipeline::set_limits(const AxisLimits& limits) noexcept {
  limits_ = limits;
  setpoint_ = clamp_range(setpoint_);
  // The reference is left where it is: when the new range excludes it, step() brings it into the
  // range at the (new) slew limit like any other change of target. Clamping it here jumped it
  // there in one cycle, a step the slew limit exists to prevent (and a following-error trip).
}

void AxisPipeline::swap_controller(const controllers::RuntimeCoefficients& c) noexcept {
  controller_.swap_coefficients(c);
  dt_s_ = c.dt_s;
}

double AxisPipeline::target() const noexcept {
  if (!trajectory_active_) return setpoint_;
  const double t = static_cast<double>(trajectory_cycle_) * dt_s_;
  return clamp_range(trajectory_.sample(t).axis[component_].position);
}

bool AxisPipeline::move_done() const noexcept {
  if (trajectory_active_) {
    const double t = static_cast<double>(trajectory_cycle_) * dt_s_;
    if (!(t >= trajectory_.duration_s())) return false;
  }
  return reference_ == target();
}

AxisSample AxisPipeline::step(double measurement, double reference_offset,
                              double output_offset) noexcept {
  const double wanted = target();
  if (trajectory_active_) ++trajectory_cycle_;
  // Slew limit: the reference moves toward the target by at most slew * dt per cycle (a
  // set-point's own velocity when that is lower; a trajectory has its own profile).
  const double speed =
      trajectory_active_ ? limits_.slew_per_s : std::min(limits_.slew_per_s, setpoint_velocity_);
  const double max_step = speed * dt_s_;
  const double next = std::clamp(wanted, reference_ - max_step, reference_ + max_step);
  AxisSample s;
  s.limited = next != wanted;
  reference_ = next;
  double seen = reference_;
  if (reference_offset != 0.0) {
    seen = clamp_range(reference_ + reference_offset);
    s.limited = s.limited || seen != reference_ + reference_offset;
  }
  s.reference = seen;
  s.measurement = measurement;
  s.error = seen - measurement;
  s.output = controller_.step(seen, measurement, output_offset);
  s.saturated = controller_.saturated();
  return s;
}

}  // namespace nanoloop::daemon
