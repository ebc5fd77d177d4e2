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
// of inversion.hpp eq (1). Refused: a periodic or two-axis trajectory (those get
// design_periodic_inversion() below), a hard step (its inverse is an impulse: use a
// smooth-step), a move faster than the axis's slew limit (the reference the loop runs would not
// be the one inverted), and a table outside the output limits (the move asks more than the
// actuator has: make it slower or shorter).

#include <optional>
#include <string>
#include <vector>

#include "nanoloop/controllers/transfer_function.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/learning_law.hpp"  // PeriodicPlan, whole_period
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

// ---- periodic trajectories: triangle, sine, circle (inversion.hpp (3), (4)) ----
//
// The table of one period of this axis's component of the trajectory (a circle: x component 0,
// y component 1), played over and over (feedforward.hpp's periodic mode, swapped in at a period
// boundary). A table plays whole loop cycles, so the trajectory runs on a whole period: the rule
// of learning's periodic_plan(), N = round(rate / F) cycles, the frequency moved to rate / N
// (and the result says so). The table is made to start with its trajectory, at sample 0, so it
// carries the mean input F(1) R(0) (inversion.hpp (4)) even when the controller has integral
// action: the integrator holds none of it when the move starts, and a zero-mean table (3) would
// step the plant's input by -F(1) R(0) there (the y axis of a 5 um circle on the piezo stage:
// 1.9 V, a following-error trip). With integral action the integrator then corrects only what
// the model's F(1) misses. Refused, naming value and what is allowed: a non-periodic
// trajectory, a period of fewer than 4 or more than 2^22 cycles, a component the trajectory does
// not have, a trajectory faster than the axis's slew limit (triangle 4 A F, sine 2 pi F A,
// circle 2 pi F R on each axis), and a table outside the output limits.

struct PeriodicInversionFeedforward {
  PeriodicPlan plan;          ///< the trajectory as run, its period in cycles, the note
  std::size_t component = 0;  ///< the trajectory's axis component this table is for
  std::vector<double> table;  ///< one period: ff[k] at trajectory sample p N + k
  double cutoff_hz = 0.0;
  double peak = 0.0;             ///< max |table|
  double mean = 0.0;             ///< the table's mean: F(1) R(0) (inversion.hpp (4))
  bool integral_action = false;  ///< the controller has it (LoopInverse::integral_action)
  double plant_dc_gain = 0.0;
  std::string model_source;
};

/// The table of one period of component `component` of the periodic trajectory `t` on axis `a`
/// (the same options as above). Throws std::invalid_argument (comment above).
[[nodiscard]] PeriodicInversionFeedforward design_periodic_inversion(
    const AxisConfig& a, double rate_hz, const Trajectory& t, std::size_t component,
    const InversionOptions& options);

}  // namespace nanoloop::daemon
