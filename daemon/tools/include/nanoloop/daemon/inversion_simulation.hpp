#pragma once
// `nanoloop simulate` with model-inversion feedforward (README "Model-inversion feedforward"): the
// move run twice on the configured backend through LoopCore, feedback alone and with the one-shot
// table of inversion_feedforward.hpp played from the move's first sample, and both reported.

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

}  // namespace nanoloop::daemon
