#pragma once
// One axis of the loop, the code the RT thread runs every cycle (README "Design": one cycle):
//   setpoint / trajectory generator -> range and slew limits -> controller.step(ref, meas)
//   (output clamp and anti-windup inside the runtime block).
// `nanoloop simulate` runs exactly this code. Built outside the RT thread; every member called
// per cycle is noexcept and allocation-free. Time is counted in cycles, so a run is
// deterministic.

#include <cstddef>
#include <cstdint>
#include <limits>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/daemon/trajectory.hpp"

namespace nanoloop::daemon {

struct AxisLimits {
  double ref_min = -std::numeric_limits<double>::infinity();  ///< reference range [SI]
  double ref_max = std::numeric_limits<double>::infinity();
  double slew_per_s = std::numeric_limits<double>::infinity();  ///< max |d ref / dt| [SI/s]
};

struct AxisSample {
  double reference = 0.0;  ///< after range and slew limits: what the controller sees
  double measurement = 0.0;
  double error = 0.0;   ///< reference - measurement
  double output = 0.0;  ///< clamped actuator command
  bool saturated = false;
  bool limited = false;  ///< the reference was range- or slew-limited this cycle
  /// The identification excitation d injected this cycle (excitation.hpp; 0 without one): at the
  /// plant input or in open loop `output` includes it (before the clamp), at the reference
  /// `reference` does (before the range clamp).
  double excitation = 0.0;
  /// The feedforward table's sample added to the controller's output this cycle, plus what is
  /// left of a dropped table's fade (feedforward.hpp; 0 without either), before the clamp:
  /// `output` includes it.
  double feedforward = 0.0;
};

class AxisPipeline {
 public:
  AxisPipeline() = default;
  AxisPipeline(const controllers::RuntimeCoefficients& c, const AxisLimits& limits) noexcept;

  // ---- commands, applied between cycles ----------------------------------------------------
  /// A new target; it is range-limited here and reached at the slew limit, or at `velocity`
  /// (> 0, SI/s; 0 or less: the slew limit) when that is lower: a move to this set-point at that
  /// speed. A later set-point, trajectory or hold ends it.
  void set_setpoint(double value,
                    double velocity = std::numeric_limits<double>::infinity()) noexcept;
  /// Starts `t` at the current reference; `component` picks x (0) or y (1) of a two-axis
  /// trajectory. start_position is the reference of every axis the trajectory spans.
  void start_trajectory(const Trajectory& t, std::size_t component,
                        const std::array<double, Trajectory::kMaxAxes>& start_position) noexcept;
  void stop_trajectory() noexcept;
  /// Reference := measurement, controller state set so its output is `output`: arming without
  /// a bump from wherever the axis is.
  void hold(double measurement, double output) noexcept;
  /// Controller state set so its next output is `output` for the current reference and this
  /// measurement; the reference and target stay (the end of an open-loop excitation).
  void rehold(double measurement, double output) noexcept {
    controller_.reset_to_output(output, reference_, measurement);
  }
  void swap_controller(const controllers::RuntimeCoefficients& c) noexcept;
  void reset_controller() noexcept { controller_.reset(); }
  /// New range and slew limits. The target is clamped into the new range; a reference outside
  /// it moves into it at the slew limit, from the next step() on.
  void set_limits(const AxisLimits& limits) noexcept;

  // ---- the cycle ---------------------------------------------------------------------------
  /// reference_offset: added to the limited reference (then clamped to the reference range) for
  /// this cycle only: what the controller sees, not where the reference moves (an excitation at
  /// the reference, excitation.hpp). output_offset: added to the controller's output before its
  /// clamp (a feedforward sample, an excitation at the plant input): the output is
  /// clamp(C(r - y) + output_offset), and the controller's anti-windup judges that sum
  /// (RuntimeController::step).
  [[nodiscard]] AxisSample step(double measurement, double reference_offset = 0.0,
                                double output_offset = 0.0) noexcept;

  [[nodiscard]] double reference() const noexcept { return reference_; }
  [[nodiscard]] double target() const noexcept;
  [[nodiscard]] bool trajectory_active() const noexcept { return trajectory_active_; }
  /// The trajectory running (or last run).
  [[nodiscard]] const Trajectory& trajectory() const noexcept { return trajectory_; }
  /// Trajectory samples used so far (0: the trajectory has not played its first sample): before
  /// step(), the index of the sample it will use (t = index x dt; meaningful while
  /// trajectory_active()).
  [[nodiscard]] std::uint64_t trajectory_cycle() const noexcept { return trajectory_cycle_; }
  /// True once a finite trajectory has ended and the limited reference has reached its end.
  [[nodiscard]] bool move_done() const noexcept;
  [[nodiscard]] const controllers::RuntimeController& controller() const noexcept {
    return controller_;
  }
  [[nodiscard]] const AxisLimits& limits() const noexcept { return limits_; }

 private:
  [[nodiscard]] double clamp_range(double v) const noexcept;

  controllers::RuntimeController controller_{};
  AxisLimits limits_{};
  double dt_s_ = 0.0;
  double setpoint_ = 0.0;
  double setpoint_velocity_ = std::numeric_limits<double>::infinity();  ///< of the last set-point
  double reference_ = 0.0;
  Trajectory trajectory_{};
  std::size_t component_ = 0;
  bool trajectory_active_ = false;
  std::uint64_t trajectory_cycle_ = 0;
};

}  // namespace nanoloop::daemon
