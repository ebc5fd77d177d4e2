#pragma once
// `nanoloop simulate --learn N`: learning feedforward for a periodic trajectory, offline, through
// LoopCore on the configured backend (README "Learning feedforward"). The loop runs the
// trajectory; after each trial (a table swapped in at a period boundary, `settle` periods for the
// lightly damped modes to ring out, then one period whose error is taken from the cycle record)
// the next table u_{j+1} = Q (u_j + L e_j) is computed off the cycle path
// (controllers/ident/learning.hpp) and handed to the loop with kSetFeedforward; the core swaps it
// in at the next period boundary.
//
// L from the axis's plant model: G = P S of the sampled loop (the axis's runtime controller, its
// filters included) on the controller's design plant, or on a MODEL.json of `nanoloop identify`
// (--from-model). Before the first trial the law's convergence factor rho = max |Q (1 - L G)| is
// checked against the plant the stability gate judges with (the simulator's own plant): rho >= 1
// refuses, naming the frequency. Learning stops after N iterations, or when the error stops
// falling (an iteration that lowers the RMS error by less than 1 %; one that raises it is undone:
// the previous table is kept), or at a trip (the table is dropped by the core, learning freezes);
// with keep_learning it never stops on the error (repetitive control, LearningMode::kContinuous).
// A table sample beyond the output limits is clipped to them and the result says how many were.
//
// The trajectory's period must be a whole number of loop cycles for a table to follow it: a
// frequency F with rate/F not whole is moved to rate/round(rate/F), and the result says so.
//
// A circle (two axes) learns both axes in lockstep in one run (learn_feedforward_lockstep):
// every trial hands each axis its next table before the same period boundary, settles, and
// measures the same period on both. Each axis has its own law (its controller, its cut-off and
// gain, its model; rho checked per axis, a refusal names the axis) and its own LearningRun on its
// own error. An axis whose run has ended plays its kept table on (handed back in when its last
// table was undone) while the other goes on; the run ends when every axis's has. A trip on
// either axis freezes both: the circle is broken. The contour error of each trial is the
// distance of the measured point from the reference point, |(e_x, e_y)| per sample.

#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "nanoloop/controllers/ident/learning.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/feedforward_file.hpp"
#include "nanoloop/daemon/model_file.hpp"
#include "nanoloop/daemon/trajectory.hpp"
#include "nanoloop/daemon/trip_report.hpp"

namespace nanoloop::daemon {

struct LearnOptions {
  int iterations = 0;      ///< --learn N: at most N updates (0: play a --load table)
  int settle_periods = 2;  ///< periods after a swap before the period that is measured
  /// --keep-learning: LearningMode::kContinuous, all `iterations` updates whatever the error does
  /// (with settle_periods 0: repetitive control, each period learned from the one before).
  bool keep_learning = false;
  std::optional<double> cutoff_hz;  ///< overrides the axis's feedforward.cutoff-hz
  std::optional<double> gain;       ///< overrides feedforward.gain
  std::optional<controllers::TransferFunction> model;  ///< --from-model: L from this plant
  std::string model_source;
  std::optional<FeedforwardFile> start;  ///< --load: the first table
  std::string start_source;
};

/// One trial: iteration 0 before learning (feedback alone, or the --load table).
using LearnIteration = controllers::ident::TrialStats;

struct LearnResult {
  std::string axis;
  std::size_t component = 0;  ///< which of the trajectory's axes (a circle's 0 x, 1 y)
  std::string spec;           ///< as given
  Trajectory trajectory;      ///< as run (its frequency moved to a whole period)
  double freq_hz_requested = 0.0;
  double rate_hz = 0.0;
  int period_samples = 0;
  double cutoff_hz = 0.0, gain = 0.0;
  controllers::ident::Convergence convergence;
  std::string model_source, check_source;
  std::vector<LearnIteration> iterations;  ///< [0] before learning
  std::size_t best = 0;                    ///< the iteration whose table is kept
  std::vector<double> table;               ///< the kept table
  std::vector<double> error_start;         ///< the error of iteration 0's measured period
  std::vector<double> error_kept;          ///< ... and of the kept table's
  AxisUnits units;                         ///< the axis's quantities, for the plot
  std::string stopped;                     ///< why learning ended
  std::vector<std::string> notes;          ///< frequency moved, samples clipped, ...
  std::vector<TripReport> trips;
  std::string config_name;
  std::uint64_t cycles = 0;
};

/// Runs the learning (header comment). Throws std::invalid_argument (bad trajectory, no
/// cut-off, a --load table for another axis/rate/trajectory, a law that does not converge on the
/// gate's plant) or ConfigError.
[[nodiscard]] LearnResult learn_feedforward(const Config& config, const std::string& axis,
                                            const std::string& spec, const LearnOptions& options);

/// The contour error of one trial of a circle: e_c[k] = |(e_x[k], e_y[k])|, the distance of the
/// measured point from the reference point, over the measured period.
struct ContourStats {
  int iteration = 0;  ///< the trial, counted as the runs count theirs (0: before learning)
  double rms_error = 0.0;
  double max_error = 0.0;
};

/// A trajectory of several axes (a circle) learned in lockstep (header comment).
struct LockstepLearnResult {
  std::string spec;
  Trajectory trajectory;
  double freq_hz_requested = 0.0;
  double rate_hz = 0.0;
  int period_samples = 0;
  std::vector<LearnResult> axes;      ///< axes[i] runs the trajectory's component i
  std::vector<ContourStats> contour;  ///< per trial
  /// The trial in which every axis played its kept table (when an axis's last table was undone,
  /// one more trial plays the kept ones); none after a trip.
  std::optional<std::size_t> contour_kept;
  std::string stopped;
  std::vector<std::string> notes;  ///< frequency moved, backend warnings (the axes' own: theirs)
  std::vector<TripReport> trips;
  std::string config_name;
  std::uint64_t cycles = 0;
};

/// Learns a trajectory of axes.size() axes (a circle: two, axes[0] runs its x) in lockstep,
/// options[i] axis i's (its --from-model, --load, cut-off and gain; settle_periods the same for
/// all). Throws as learn_feedforward does, naming the axis; nothing runs when any axis is
/// refused.
[[nodiscard]] LockstepLearnResult learn_feedforward_lockstep(
    const Config& config, const std::vector<std::string>& axes, const std::string& spec,
    const std::vector<LearnOptions>& options);

/// The plant of a MODEL.json (`nanoloop identify --save`) for --from-model: modal (paper 002 eq
/// 15), second-order (paper 000) or mass (paper 001), with its delay less the hold's T/2 when the
/// fit included it (the sampled loop models the hold itself); dt_s the loop period.
[[nodiscard]] controllers::TransferFunction model_plant(const ModelFile& m, double dt_s);

/// --json: per iteration rms_error, max_error, feedforward_peak, clipped; feedback_alone,
/// converged_error, feedforward_peak, the law (cutoff, gain, rho, worst_hz), stopped, notes.
[[nodiscard]] nlohmann::json learn_json(const LearnResult& r);
/// The same as lines of text.
[[nodiscard]] std::vector<std::string> learn_text(const LearnResult& r);
/// The kept table as --save writes it.
[[nodiscard]] FeedforwardFile to_file(const LearnResult& r);
/// --plot: the RMS error per iteration (log scale) and the last period's error against
/// feedback alone's (iteration 0), over the period's time.
void write_learning_plot(const LearnResult& r, const std::string& path, const std::string& title);

/// A circle's --json: "axes" (by name, each what learn_json gives for one axis, plus
/// "component"), "contour" (per iteration rms_error and max_error, kept_iteration,
/// converged_error, converged_max_error, start), trajectory, rate, period, stopped, notes, trips.
[[nodiscard]] nlohmann::json learn_json(const LockstepLearnResult& r);
[[nodiscard]] std::vector<std::string> learn_text(const LockstepLearnResult& r);
/// --plot: every axis's RMS error per iteration and the contour's on one log panel, then per
/// axis its last period's error against iteration 0's.
void write_learning_plot(const LockstepLearnResult& r, const std::string& path,
                         const std::string& title);

}  // namespace nanoloop::daemon
