#pragma once
// Model-inversion feedforward for one axis and one non-periodic move (README "Model-inversion
// feedforward"): the axis's `feedforward: {kind: inversion, cutoff-hz: F}` and its plant model
// turned into the one-shot table the loop plays from the move's first sample (daemon/core
// feedforward.hpp), with the maths of controllers/ident/inversion.hpp. Design time: allocates,
// throws std::invalid_argument with a message naming the trajectory or key, the value and what
// is allowed. Used by `nanoloop simulate` and by nanoloopd's design worker for `nanoloop move`.
//
// The model: the axis's sampled loop (its runtime controller, filters included, and the
// computation delay the stability gate uses) on the controller's design plant, or on a given
// plant (`--from-model MODEL.json`, a deliberately wrong model in the tests); F = 1/P + Cy - Cr
// of inversion.hpp eq (1). Refused: a periodic or two-axis trajectory (periodic scans learn
// their table: "Learning feedforward"), a hard step (its inverse is an impulse: use a
// smooth-step), a move faster than the axis's slew limit (the reference the loop runs would not
// be the one inverted), and a table outside the output limits (the move asks more than the
// actuator has: make it slower or shorter).

#include <optional>
#include <string>
#include <vector>

#include "nanoloop/controllers/transfer_function.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/trajectory.hpp"

namespace nanoloop::daemon {

struct InversionOptions {
  std::optional<double> cutoff_hz;                     ///< overrides feedforward.cutoff-hz
  std::optional<controllers::TransferFunction> model;  ///< P_m instead of the design plant
  std::string model_source;                            ///< what `model` is, for messages
};

struct InversionFeedforward {
  std::vector<double> table;  ///< from the move's first sample; the loop holds the last after
  double cutoff_hz = 0.0;
  double final_value = 0.0;     ///< the table's last value: A (1/P(0) + (Cy - Cr)(0))
  double peak = 0.0;            ///< max |table|
  double preview_peak = 0.0;    ///< what the move asked for before its first sample (not played)
  double plant_dc_gain = 0.0;   ///< P(0) of the model
  double cy_minus_cr_dc = 0.0;  ///< the 2DOF controller's own reference path at DC
  std::size_t move_samples = 0;
  std::string model_source;
};

/// The table for `t` on axis `a` of a loop at rate_hz (a's feedforward cutoff-hz unless
/// options.cutoff_hz). Throws std::invalid_argument (header comment).
[[nodiscard]] InversionFeedforward design_inversion_feedforward(const AxisConfig& a, double rate_hz,
                                                                const Trajectory& t,
                                                                const InversionOptions& options);

}  // namespace nanoloop::daemon
