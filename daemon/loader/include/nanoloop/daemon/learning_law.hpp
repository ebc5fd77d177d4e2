#pragma once
// Learning feedforward for one axis of a config (README "Learning feedforward"): what
// `nanoloop simulate --learn` and nanoloopd's learner both do before and after the trials that
// controllers/ident/learning.hpp's LearningRun drives: the trajectory moved to a whole period,
// the law designed from the axis's controller and checked against the gate's plant (refused,
// naming the frequency, when it cannot converge), and the sentence that says why learning ended.

#include <optional>
#include <string>

#include "nanoloop/controllers/ident/learning.hpp"
#include "nanoloop/controllers/transfer_function.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/trajectory.hpp"

namespace nanoloop::daemon {

/// A periodic trajectory on a whole number of loop cycles (a circle: both axes' period).
struct PeriodicPlan {
  Trajectory trajectory;  ///< as run (its frequency moved to rate / N)
  int period_samples = 0;
  double freq_hz_requested = 0.0;
  std::string note;  ///< "frequency F moved to F' ..." when it was moved; empty otherwise
};
/// Throws std::invalid_argument naming `what` and the spec: not a periodic trajectory (triangle,
/// sine, circle), or a period of fewer than 4 or more than 2^22 cycles.
[[nodiscard]] PeriodicPlan periodic_plan(const std::string& spec, double rate_hz,
                                         const std::string& what = "--trajectory");

/// The law's parameters from the axis's `feedforward:` and the overrides (--cutoff-hz,
/// --learn-gain, or a command's cutoff-hz=, gain=). Throws std::invalid_argument when no
/// cut-off is configured or given (`how` says how to give one).
struct LearningParams {
  double cutoff_hz = 0.0;
  double gain = 0.5;
};
[[nodiscard]] LearningParams learning_params(const Config& config, const AxisConfig& axis,
                                             std::optional<double> cutoff_hz,
                                             std::optional<double> gain, const std::string& how);

struct AxisLearningLaw {
  controllers::ident::LearningLaw law;
  controllers::ident::Convergence convergence;
  std::string model_source;  ///< where L comes from
  std::string check_source;  ///< the plant rho was checked against
};
/// L from G = P S of the sampled loop (the axis's runtime controller) on `model` (default: the
/// controller's design plant), rho checked against the gate's plant. Throws std::invalid_argument
/// "learning refused on axis A: ... rho = ... at F Hz ..." when rho >= 1, or the law's own
/// refusal of a bad cut-off or gain.
[[nodiscard]] AxisLearningLaw design_axis_learning(
    const AxisConfig& axis, double period_s, int period_samples, const LearningParams& params,
    const std::optional<controllers::TransferFunction>& model = std::nullopt,
    const std::string& model_source = {});

/// The constant a learned table carries when it plays from the trajectory's first sample (a
/// kept table at a restart): F(0) m, with m the mean of the trajectory's component over one
/// period relative to its start (0 for a triangle, a sine and a circle's x; R for a circle's
/// y = y0 + R (1 - cos w t)) and F(0) = 1/P(0) + (Cy - Cr)(1) of `model` (default: the design
/// plant) in the axis's loop (controllers/ident/inversion.hpp eq (1)): the steady-state input
/// per unit of offset. Why: with integral action the law learns no mean (G(0) = 0, Q(0) = 0):
/// in the steady state it learned in, the integrator held the mean's input. Played from the
/// first sample, before the integrator has wound up, the table alone would lack it (on the
/// piezo stage a 4 um circle's y table drives the stage 5 um below its reference: a
/// following-error trip); with the offset, the table is the whole steady-state input, whose
/// value at a circle's phase 0 is the start's (y starts at rest), and the integrator stays
/// where the start held it. Every later table of that run carries the same offset (the law's
/// tables have no mean), so the swaps and the fade-out do not move it. A run from feedback
/// alone (trial 0 without a table) needs none: the integrator takes the mean in the first
/// periods, as without learning. 0 when the model cannot hold a position (P(0) = 0).
[[nodiscard]] double table_offset(const AxisConfig& axis, const Trajectory& trajectory,
                                  std::size_t component, int period_samples, double dt_s,
                                  const std::optional<controllers::TransferFunction>& model = {});

/// A law that only plays a table (0 iterations: it is never asked for a new one).
[[nodiscard]] controllers::ident::LearningLaw playback_law(double period_s, int period_samples);

/// Why a run ended, for people: "30 iterations done", "the error stopped falling in iteration 9
/// (by less than 1 %)", "the error rose in iteration 4 (...): its table undone, iteration 3
/// kept", "a trip in iteration 2: learning frozen, the table of iteration 1 kept", "stopped in
/// iteration 5: the table of iteration 4 kept". Empty while it runs.
[[nodiscard]] std::string learning_end_text(const controllers::ident::LearningRun& run);

}  // namespace nanoloop::daemon
