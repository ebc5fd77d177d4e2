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
/// The same for a parsed trajectory (model inversion of a periodic move): the frequency moved to
/// rate / round(rate / F), the period's rule above. Throws std::invalid_argument naming `what`.
[[nodiscard]] PeriodicPlan whole_period(const Trajectory& given, double rate_hz,
                                        const std::string& what);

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

/// A law that only plays a table (0 iterations: it is never asked for a new one).
[[nodiscard]] controllers::ident::LearningLaw playback_law(double period_s, int period_samples);

/// Why a run ended, for people: "30 iterations done", "the error stopped falling in iteration 9
/// (by less than 1 %)", "the error rose in iteration 4 (...): its table undone, iteration 3
/// kept", "a trip in iteration 2: learning frozen, the table of iteration 1 kept", "stopped in
/// iteration 5: the table of iteration 4 kept". Empty while it runs.
[[nodiscard]] std::string learning_end_text(const controllers::ident::LearningRun& run);

}  // namespace nanoloop::daemon
