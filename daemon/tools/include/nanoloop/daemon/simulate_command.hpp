#pragma once
// `nanoloop simulate`: the configured backend and controllers, cycle by cycle as fast as the CPU
// allows (no RT, no DDS), through LoopCore, the same per-cycle code nanoloopd runs.

#include <CLI/CLI.hpp>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/svg_plot.hpp"
#include "nanoloop/daemon/trajectory.hpp"
#include "nanoloop/daemon/trip_report.hpp"

namespace nanoloop::daemon {

void add_simulate_command(CLI::App& app);

/// One axis's record of a run.
struct AxisTrace {
  std::string name;
  std::vector<double> t_s, reference, measurement, error, output;
  std::vector<std::uint8_t> sensor_status;
  double start_reference = 0.0;
  AxisUnits units;  ///< from the axis's channels (empty where unknown)
};

struct SimulationResult {
  std::vector<AxisTrace> axes;  ///< the axes the trajectory drives, in its component order
  Trajectory trajectory;
  double duration_s = 0.0;
  double rate_hz = 0.0;
  std::uint64_t cycles = 0;
  std::uint64_t outputs_clamped = 0;
  /// What AxisTrace::sensor_status holds, the CSV's last column per axis: the sensor's status
  /// (simulate), or the axis state (`nanoloop move`, from telemetry).
  std::string status_column = "sensor";
  std::vector<std::string> warnings;  ///< check_backend's, for the caller to print
  /// Every trip of the run (any axis, driven or not), in the order they happened. A driven
  /// axis's metrics cover its samples up to and including the cycle its trip acted in.
  std::vector<TripReport> trips;
  std::string config_name;  ///< the config's `name:` (the daemon's name), for the CSV header
  std::string config_file;
  std::string source = "nanoloop simulate";  ///< what made the record, for the CSV header
};

/// Runs `trajectory` on the named axes (one, or two for a circle) for duration_s. Throws
/// ConfigError / std::invalid_argument with a message naming the problem. one_shot: a one-shot
/// feedforward table for the first axis (feedforward.hpp; model inversion), played from the
/// trajectory's first sample. periodic: per driven axis (component order) a periodic table of
/// one period (empty: none), each set before the first cycle so it plays from sample 0 (model
/// inversion of a periodic trajectory; the trajectory must run on a whole period).
[[nodiscard]] SimulationResult simulate(const Config& config, const std::vector<std::string>& axes,
                                        const Trajectory& trajectory, double duration_s,
                                        const std::vector<double>* one_shot = nullptr,
                                        const std::vector<std::vector<double>>* periodic = nullptr);

/// Per axis: overshoot_pct, settling_time_ms, rms_error, max_error, final_error (null where a
/// value does not apply, e.g. overshoot of a sine, or cannot be measured), cut_short (the axis
/// tripped: the values cover the samples up to its trip) and trip (null, or trip_json()); at the
/// top, trips: every trip of the run.
[[nodiscard]] nlohmann::json metrics_json(const SimulationResult& r);
/// One axis of metrics_json() as a line: "axis x: rms error .., max error .., final error ..[,
/// overshoot .. %, settling (2 %) .. ms]", prefixed "CUT SHORT by a trip (cause at t): " when
/// the axis tripped (simulate, `nanoloop move`, nanoloopd's --run log).
[[nodiscard]] std::string axis_metrics_text(const std::string& axis, const nlohmann::json& m);
/// The first FAULT sample of each driven axis in a record whose status column holds the axis
/// state (`nanoloop move`, nanoloopd's --run moves), as trips: cause from cause_of(axis index),
/// loop cycle from the sample's loop time, time into the move from the first sample.
void mark_trips_from_states(SimulationResult& r,
                            const std::function<FaultCause(std::size_t axis)>& cause_of);
/// The trips as lines of text, one each (empty when there were none).
[[nodiscard]] std::vector<std::string> trip_lines(const SimulationResult& r);
/// The CSV of simulate --csv and move --csv (README "CSV files"): a line of column names
/// (t_s, then per axis x_reference, x_measurement, x_error, x_output, x_sensor or x_state), '#'
/// lines with the source, the config's name, units and the status legend, then one line per
/// sample with all 17 digits. path "-": standard output.
void write_csv(const SimulationResult& r, const std::string& path);
/// The CSV comment lines every CSV shares: what *_error is, and what the numbers of the state
/// column mean ("*_state: axis state, 0 DISABLED, ..."; status_column "sensor": the statuses).
[[nodiscard]] std::vector<std::string> csv_legend(const std::string& status_column);
/// What --plot draws, per axis: reference and measurement, error, output, against the time since
/// the move started, each y axis with its quantity and unit (from the channels), a trip marked
/// by a red line with its cause on every panel of the axis, the metrics and trips as notes.
[[nodiscard]] Figure simulation_figure(const SimulationResult& r, const std::string& title);
void write_simulation_plot(const SimulationResult& r, const std::string& path,
                           const std::string& title);

}  // namespace nanoloop::daemon
