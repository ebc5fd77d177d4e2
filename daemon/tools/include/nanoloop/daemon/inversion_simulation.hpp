#pragma once
// `nanoloop simulate` with model-inversion feedforward (README "Model-inversion feedforward"): the
// move run twice on the configured backend through LoopCore, feedback alone and with the one-shot
// table of inversion_feedforward.hpp played from the move's first sample, and both reported.
// A periodic trajectory (triangle, sine on one axis; a circle on two) the same way with one
// periodic table per axis (simulate_periodic_inversion).

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "nanoloop/daemon/inversion_feedforward.hpp"
#include "nanoloop/daemon/simulate_command.hpp"

namespace nanoloop::daemon {

struct InversionRun {
  InversionFeedforward feedforward;
  SimulationResult feedback_alone;
  SimulationResult with_feedforward;
};

/// Designs the table for `trajectory` on `axis` (the gate's computation delay included) and runs
/// both. Throws std::invalid_argument (inversion_feedforward.hpp) or ConfigError.
[[nodiscard]] InversionRun simulate_inversion(const Config& config, const std::string& axis,
                                              const Trajectory& trajectory, double duration_s,
                                              const InversionOptions& options);

/// {"kind": "inversion", cutoff_hz, model, table_samples, peak, final_value, preview_peak,
///  plant_dc_gain, feedback_alone: {rms_error, max_error}, with_feedforward: {rms_error,
///  max_error, samples}, rms_improvement}: the following errors over the move (its first sample
///  to the end of its duration).
[[nodiscard]] nlohmann::json inversion_json(const InversionRun& r);
/// The same as one line of text.
[[nodiscard]] std::string inversion_text(const InversionRun& r);

/// A periodic trajectory run twice, feedback alone and with a table of one period per axis
/// (design_periodic_inversion, each axis with its own controller, model and cut-off), the
/// trajectory on its whole period (PeriodicPlan). The errors are the steady state's: the whole
/// periods in the second half of the run (at least the last one), after the start transient.
struct PeriodicInversionRun {
  PeriodicPlan plan;
  std::vector<std::string> axes;
  std::vector<PeriodicInversionFeedforward> feedforward;  ///< per axis, component order
  SimulationResult feedback_alone;
  SimulationResult with_feedforward;
  std::size_t window_periods = 0;  ///< periods measured
  std::size_t window_start = 0;    ///< first sample measured (a period boundary)
};

/// Throws std::invalid_argument (inversion_feedforward.hpp; fewer than one whole period in
/// duration_s) or ConfigError.
[[nodiscard]] PeriodicInversionRun simulate_periodic_inversion(const Config& config,
                                                               const std::vector<std::string>& axes,
                                                               const Trajectory& trajectory,
                                                               double duration_s,
                                                               const InversionOptions& options);

/// One side's errors over the window: per axis {rms_error, max_error}; for a circle also
/// contour (the radial error |(x, y) - c| - R, c the circle's centre) and position (the distance
/// of (x, y) from the reference point (r_x, r_y)) as {rms, max}.
struct PeriodicErrors {
  std::vector<double> rms, max;  ///< per axis
  double contour_rms = 0.0, contour_max = 0.0;
  double position_rms = 0.0, position_max = 0.0;
};
[[nodiscard]] PeriodicErrors periodic_errors(const PeriodicInversionRun& run,
                                             const SimulationResult& side);

/// {"kind": "inversion", cutoff_hz (the first axis's), period_samples, freq_hz,
///  freq_hz_requested, note, window: {periods, from_s, to_s}, axes: {NAME: {cutoff_hz, model,
///  table_samples, peak, mean, integral_action, plant_dc_gain, feedback_alone:
///  {rms_error, max_error}, with_feedforward: {...}, rms_improvement}}, and for a circle
///  contour_error and position_error: {feedback_alone: {rms, max}, with_feedforward: {rms, max},
///  rms_improvement}}.
[[nodiscard]] nlohmann::json periodic_inversion_json(const PeriodicInversionRun& r);
/// The same as lines of text (one per axis, one for the contour).
[[nodiscard]] std::vector<std::string> periodic_inversion_text(const PeriodicInversionRun& r);

}  // namespace nanoloop::daemon
