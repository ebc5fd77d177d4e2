#pragma once
// The `nanoloop` subcommands that drive a running nanoloopd over DDS (README "The client"):
//
//   status [--watch]          each daemon's axes, states, faults, counters, loop timing; a daemon
//                             whose Status deadline passed is shown LOST
//   arm | disarm | reset [AXIS|all]
//   setpoint AXIS VALUE
//   move AXIS SPEC            a trajectory run by the loop; prints the metrics of
//                             `nanoloop simulate --json` measured on the daemon's telemetry
//                             (Ctrl-C stops the trajectory; a killed client leaves it running)
//   stop [AXIS|all]           stop a running trajectory (the axis holds where it is)
//   limits AXIS reference=MIN,MAX slew=V
//   tune AXIS key=value...    new design parameters, swapped in bumplessly
//   record --duration S --csv FILE
//   scope AXIS                live terminal view of reference, measurement, error
//
// Every one takes --daemon NAME (default $NANOLOOP_DAEMON, else the only daemon on the domain),
// --domain N (default $NANOLOOP_DOMAIN, else 0), --timeout S (2 s), before or after the verb,
// and Cyclone's CYCLONEDDS_URI.
// Exit codes: see session.hpp (0 ok, 1 rejected, 2 usage, 3 no reply, 4 incomplete).

#include <CLI/CLI.hpp>
#include <functional>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>

#include "nanoloop/daemon/client/session.hpp"
#include "nanoloop/daemon/identify_command.hpp"
#include "nanoloop/daemon/simulate_command.hpp"

namespace nanoloop::daemon {

/// Registers the client subcommands on the `nanoloop` app.
void add_client_commands(CLI::App& app);

namespace client {

/// The status of every daemon as `status --json` prints it (one object per refresh).
[[nodiscard]] nlohmann::json status_json(const Session& s, Clock::time_point now);
/// The same as text, one block per daemon.
[[nodiscard]] std::string status_text(const Session& s, Clock::time_point now);

/// Where a move begins in a record taken across it: the first sample whose reference of any of
/// the axes `axes` differs from `start` (from sample `from` on), one sample earlier for kinds
/// whose reference starts exactly at the start position (all but the step). nullopt: not yet.
[[nodiscard]] std::optional<std::size_t> find_move_start(const TelemetryRecord& r,
                                                         const std::vector<std::size_t>& axes,
                                                         const std::vector<double>& start,
                                                         std::size_t from, bool starts_at_start);

/// The move's record as a SimulationResult (the samples from k0 within window_s), so that its
/// metrics are computed by exactly the code `nanoloop simulate` uses (metrics_json).
[[nodiscard]] SimulationResult to_simulation_result(const TelemetryRecord& r,
                                                    const std::vector<std::size_t>& axes,
                                                    const std::vector<double>& start,
                                                    std::size_t k0, double window_s,
                                                    double sample_period_s,
                                                    const Trajectory& trajectory, double rate_hz);

/// `identify` and `autotune` without --config, on the daemon over DDS (README "Identify the
/// plant"): START_EXCITATION, the run's telemetry recorded into an IdentRecord
/// (ExcitationCapture), Ctrl-C a STOP_EXCITATION; autotune --apply a SELECT_CONTROLLER. Takes
/// the global --daemon, --domain, --timeout, --steal, --security.
[[nodiscard]] std::shared_ptr<const DaemonRunner> daemon_runner();

/// What `nanoloop move` runs (its arguments).
struct MoveRequest {
  std::string axes, spec;
  double settle_s = 0.1;      ///< step-like moves: measured this long after the reference stops
  double for_s = 0.0;         ///< periodic moves: measured this long (0: 6 periods)
  bool keep_running = false;  ///< periodic moves: not stopped after the window
};

struct MoveOutcome {
  Reply reply;                ///< the daemon's answer to the trajectory (code != 0: nothing else)
  SimulationResult result;    ///< the move's samples; result.trips: the axes that tripped
  nlohmann::json metrics;     ///< what `nanoloop move --json` prints
  std::uint64_t lost = 0;     ///< telemetry samples lost in the window
  bool short_record = false;  ///< the telemetry stopped before covering window_s
  double covered_s = 0.0, window_s = 0.0;
};

/// A move as `nanoloop move` runs and measures it (and `nanoloop serve` for its REST move): the
/// trajectory sent on s, its telemetry from rec (on s's participant, already running), its
/// metrics computed by the code of `nanoloop simulate`. Every use of s is under session_mu (a
/// gateway shares its session between threads). on_accepted: called when the daemon accepted;
/// stop_requested: polled, true stops the trajectory (ClientError kExitIncomplete). Throws
/// ClientError kExitNoReply / kExitIncomplete as the verb exits.
[[nodiscard]] MoveOutcome run_move(Session& s, std::mutex& session_mu, TelemetryRecorder& rec,
                                   double rate_hz, const MoveRequest& m,
                                   const std::function<void(const Reply&)>& on_accepted,
                                   const std::function<bool()>& stop_requested);

}  // namespace client
}  // namespace nanoloop::daemon
