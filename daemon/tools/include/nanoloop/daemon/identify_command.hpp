#pragma once
// `nanoloop identify AXIS --config FILE --excitation SPEC ...`: the identification run offline,
// on the configured (simulated) backend through LoopCore, the same per-cycle code nanoloopd
// runs; then identify.hpp's analysis (README "Identify the plant"). Without --config the same
// verb runs against a running nanoloopd over DDS through a DaemonRunner, which the client
// (daemon/client) provides: one verb, one option parser, two runners; tools know no DDS.

#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/excitation_spec.hpp"
#include "nanoloop/daemon/identify.hpp"
#include "nanoloop/daemon/trip_report.hpp"

namespace nanoloop::daemon {

struct IdentifyRun {
  IdentRecord record;  ///< the run's samples (excitation_active cycles, in order)
  std::vector<TripReport>
      trips;                 ///< the axis's trip, if the run tripped it (then record is cut short)
  std::uint64_t cycles = 0;  ///< loop cycles stepped (run and fade)
  AxisUnits units;
  std::vector<std::string> warnings;  ///< the backend's (check_backend)
};

/// Called every `every_samples` samples of the run with the samples done so far.
using IdentifyProgress = std::function<void(std::uint64_t samples_done)>;

/// Runs `plan` on `axis` at `point`, offline: the loop starts RUNNING at rest, the excitation
/// starts in the first cycle and ends with a fade of fade_s. Throws std::invalid_argument when
/// the loop refuses the start (open loop on an axis without finite output limits).
[[nodiscard]] IdentifyRun run_identification(const Config& config, const std::string& axis,
                                             const ExcitationPlan& plan, ExcitationPoint point,
                                             const IdentifyProgress& progress = {},
                                             std::uint64_t every_samples = 0, double fade_s = 0.01);

/// The progress line (stderr) of a run of `plan`: "nanoloop VERB AXIS: period 3 of 8, 2.1 s
/// left", rewritten 5 times a second on a terminal, a line a second otherwise; shown on a
/// terminal or when `force` (--progress); empty (no progress) otherwise.
[[nodiscard]] IdentifyProgress progress_printer(const std::string& verb, const std::string& axis,
                                                const ExcitationPlan& plan, bool force);
/// Exit code of identify and autotune when Ctrl-C stopped the run (128 + SIGINT).
inline constexpr int kExitInterrupted = 130;

/// A run on a running daemon: the plan as the daemon designed it (at its rate), the record.
struct DaemonIdentifyRun {
  ExcitationPlan plan;
  IdentifyRun run;
  std::string source;  ///< "daemon 'fsm-demo'", for the headers
};

/// identify and autotune without --config: against a running nanoloopd (the client fills it).
/// Each function reports its own failures (message on stderr) and throws CLI::RuntimeError with
/// the exit code: the client's (1 rejected, 3 no reply, 4 incomplete), kExitInterrupted after
/// Ctrl-C stopped the run (bumpless, nothing saved).
struct DaemonRunner {
  /// Lets sub take the client's --daemon, --domain, --timeout, --steal, --security.
  std::function<void(CLI::App& sub)> add_options;
  /// Starts `spec` at `point` on the daemon's axis, records its telemetry until the run ends, and
  /// returns what the offline runner returns. progress(plan) makes the progress callback.
  std::function<DaemonIdentifyRun(
      const std::string& verb, const std::string& axis, const std::string& spec,
      ExcitationPoint point,
      const std::function<IdentifyProgress(const ExcitationPlan&)>& progress)>
      identify;
  /// select-controller AXIS YAML on the daemon (its stability gate judges it again); returns the
  /// daemon's reply as "DAEMON: MESSAGE" (a refusal: printed, and CLI::RuntimeError).
  std::function<std::string(const std::string& verb, const std::string& axis,
                            const std::string& yaml)>
      select;
};

/// Registers `identify`; with a runner, --config is optional (without it: the daemon runs it).
void add_identify_command(CLI::App& app, std::shared_ptr<const DaemonRunner> daemon = nullptr);

}  // namespace nanoloop::daemon
