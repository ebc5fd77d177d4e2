#pragma once
// `nanoloop identify AXIS --config FILE --excitation SPEC ...`: the identification run offline,
// on the configured (simulated) backend through LoopCore, the same per-cycle code nanoloopd
// runs; then identify.hpp's analysis (README "Identify the plant").

#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/excitation_spec.hpp"
#include "nanoloop/daemon/identify.hpp"
#include "nanoloop/daemon/trip_report.hpp"

namespace nanoloop::daemon {

void add_identify_command(CLI::App& app);

struct IdentifyRun {
  IdentRecord record;             ///< the run's samples (excitation_active cycles, in order)
  std::vector<TripReport> trips;  ///< the axis's trip, if the run tripped it (then record is cut short)
  std::uint64_t cycles = 0;       ///< loop cycles stepped (run and fade)
  AxisUnits units;
  std::vector<std::string> warnings;  ///< the backend's (check_backend)
};

/// Called every `every_samples` samples of the run with the samples done so far.
using IdentifyProgress = std::function<void(std::uint64_t samples_done)>;

/// Runs `plan` on `axis` at `point`, offline: the loop starts RUNNING at rest, the excitation
/// starts in the first cycle and ends with a fade of fade_s. Throws std::invalid_argument when
/// the loop refuses the start (open loop on an axis without finite output limits).
[[nodiscard]] IdentifyRun run_identification(const Config& config, const std::string& axis, const ExcitationPlan& plan,
                                             ExcitationPoint point, const IdentifyProgress& progress = {},
                                             std::uint64_t every_samples = 0, double fade_s = 0.01);

}  // namespace nanoloop::daemon
