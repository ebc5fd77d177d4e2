#pragma once
// Tracking metrics over a recorded run: what `nanoloop simulate --json` prints per axis and what
// the integration tests compare with the papers (paper 002 Table 1: max and RMS error of a
// triangle; section 6.1.2: settling time t_s and overshoot M_p of a smooth step).
// Offline code: takes whole records, allocates nothing large, throws std::invalid_argument on a
// record it cannot measure.
//
// A record is three equally long sequences: sample times t_s (finite, strictly increasing),
// reference r and measurement y (finite), all SI. Definitions:
//
//   error          e[k] = r[k] - y[k]  (the sign the controller sees: positive = behind)
//   rms_error      sqrt(mean(e[k]^2)) over the samples used. A plain mean over samples, which
//                  is the time average for the fixed-rate records the loop produces.
//   max_error      max |e[k]| over the samples used.
//   final_error    e at the last sample (signed).
//
// Step-like runs (step, smooth-step, ramp): the move goes from `start_reference` (the reference
// before the move: the trajectory's start position) to the final reference r_f = r[last].
// The step size is S = r_f - start_reference, and must be nonzero.
//
//   overshoot_pct     100 * max(0, max_k sgn(S) (y[k] - r_f)) / |S|: how far the measurement
//                     went past the final reference, in percent of the step size (paper 002's
//                     M_p). Relative to the final *reference*, so a loop that settles off target
//                     is not credited with the offset; with integral action the two agree.
//   settling_time_ms  the time, from t_start_s (the start of the move; default t_s[0]), after
//                     which y stays within +-band * |S| of r_f (band = 2 %) until the record ends.
//                     The entry into the band is interpolated linearly between the last sample
//                     outside and the first inside, so the result is not quantised to the sample
//                     period. 0 if y never leaves the band after t_start_s; NaN if the last
//                     sample is outside the band ("never settles", null in JSON).
//
// Periodic runs (triangle, sine, circle per axis): the same error statistics over the samples
// with t >= t_s[0] + transient_s, optionally trimmed to a whole number of periods so a partial
// period does not bias the mean (a sine's error then has RMS exactly amplitude / sqrt(2)).

#include <cstddef>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>

namespace nanoloop::daemon {

struct StepMetrics {
  double overshoot_pct = 0.0;
  double settling_time_ms = 0.0;  ///< NaN if it never settles
  double rms_error = 0.0;
  double max_error = 0.0;
  double final_error = 0.0;
};

struct PeriodicMetrics {
  double rms_error = 0.0;
  double max_error = 0.0;
  double window_start_s = 0.0;  ///< first sample time used
  double window_end_s = 0.0;    ///< last sample time used
  std::size_t samples = 0;      ///< how many samples the window holds
};

// --- the record's error statistics, over all samples ---------------------------------------
[[nodiscard]] double rms_error(std::span<const double> reference,
                               std::span<const double> measurement);
[[nodiscard]] double max_error(std::span<const double> reference,
                               std::span<const double> measurement);
[[nodiscard]] double final_error(std::span<const double> reference,
                                 std::span<const double> measurement);

// --- step-like runs ------------------------------------------------------------------------
[[nodiscard]] double overshoot_pct(std::span<const double> reference,
                                   std::span<const double> measurement, double start_reference);

/// band: half-width of the settling band as a fraction of |S| (0.02 = the usual 2 %).
[[nodiscard]] double settling_time_ms(std::span<const double> t_s,
                                      std::span<const double> reference,
                                      std::span<const double> measurement, double start_reference,
                                      std::optional<double> t_start_s = std::nullopt,
                                      double band = 0.02);

/// All five at once.
[[nodiscard]] StepMetrics step_metrics(std::span<const double> t_s,
                                       std::span<const double> reference,
                                       std::span<const double> measurement, double start_reference,
                                       std::optional<double> t_start_s = std::nullopt,
                                       double band = 0.02);

// --- periodic runs -------------------------------------------------------------------------
/// Error statistics after the first transient_s seconds of the record (transient_s >= 0). If
/// period_s is given (> 0), the window is cut to the largest whole number of periods that fits
/// after the transient; it must hold at least one period.
[[nodiscard]] PeriodicMetrics periodic_metrics(std::span<const double> t_s,
                                               std::span<const double> reference,
                                               std::span<const double> measurement,
                                               double transient_s,
                                               std::optional<double> period_s = std::nullopt);

/// The JSON --json prints: the keys above; a NaN (never settled) becomes null.
[[nodiscard]] nlohmann::json to_json(const StepMetrics& m);
[[nodiscard]] nlohmann::json to_json(const PeriodicMetrics& m);

/// Where a move starts in a record taken from before it: the first sample at or after `from`
/// whose reference (reference(k, i) for axis i) differs from the axis's start reference, or the
/// one before it when the trajectory samples its start position at t = 0 (every kind but a
/// step: that cycle belongs to the move although its reference has not changed yet). nullopt if
/// the reference never moves. Used by `nanoloop move` and nanoloopd's --run move, so both
/// measure from the cycle `nanoloop simulate` starts at.
[[nodiscard]] std::optional<std::size_t> move_start(
    std::size_t samples, const std::function<double(std::size_t k, std::size_t axis)>& reference,
    std::span<const double> start, std::size_t from, bool starts_at_start);

}  // namespace nanoloop::daemon
