// Learning feedforward for one axis (learning_law.hpp): the whole period, the law, its check.
#include "nanoloop/daemon/learning_law.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <stdexcept>

#include "nanoloop/controllers/sampled_loop.hpp"
#include "nanoloop/daemon/backends.hpp"

namespace nanoloop::daemon {

namespace id = controllers::ident;

namespace {

Trajectory periodic_with(TrajectoryKind kind, double amplitude, double freq_hz) {
  switch (kind) {
    case TrajectoryKind::kTriangle:
      return Trajectory::triangle(amplitude, freq_hz);
    case TrajectoryKind::kSine:
      return Trajectory::sine(amplitude, freq_hz);
    case TrajectoryKind::kCircle:
      return Trajectory::circle(amplitude, freq_hz);
    default:
      break;
  }
  throw std::invalid_argument("not a periodic trajectory");
}

}  // namespace

PeriodicPlan whole_period(const Trajectory& given, double rate_hz, const std::string& what) {
  if (!given.periodic())
    throw std::invalid_argument(
        fmt::format("{}: a {} trajectory is not periodic (triangle, sine or circle)", what,
                    to_string(given.kind())));
  PeriodicPlan p;
  p.freq_hz_requested = given.freq_hz();
  const double samples = rate_hz / given.freq_hz();
  const long n = std::lround(samples);
  if (n < 4 || n > (1L << 22))
    throw std::invalid_argument(
        fmt::format("{}: {:.6g} samples per period at {} Hz is not allowed (4 to {})", what,
                    samples, rate_hz, 1L << 22));
  p.period_samples = static_cast<int>(n);
  p.trajectory = periodic_with(given.kind(), given.amplitude(), rate_hz / static_cast<double>(n));
  const double f = p.trajectory.freq_hz();
  if (std::abs(f - given.freq_hz()) > 1e-12 * std::max(std::abs(f), std::abs(given.freq_hz())))
    p.note = fmt::format(
        "frequency {:.10g} Hz moved to {:.10g} Hz: {} loop cycles per period (a table "
        "follows whole cycles)",
        given.freq_hz(), f, n);
  return p;
}

PeriodicPlan periodic_plan(const std::string& spec, double rate_hz, const std::string& what) {
  const Trajectory given = parse_trajectory(spec);
  if (!given.periodic())
    throw std::invalid_argument(fmt::format(
        "{} '{}': learning needs a periodic trajectory (triangle, sine or circle)", what, spec));
  return whole_period(given, rate_hz, fmt::format("{} '{}'", what, spec));
}

LearningParams learning_params(const Config& config, const AxisConfig& axis,
                               std::optional<double> cutoff_hz, std::optional<double> gain,
                               const std::string& how) {
  const FeedforwardConfig& ff = axis.feedforward;
  const bool learning = ff.kind == FeedforwardConfig::Kind::kLearning;
  LearningParams p;
  if (cutoff_hz)
    p.cutoff_hz = *cutoff_hz;
  else if (learning)
    p.cutoff_hz = ff.cutoff_hz;
  else
    throw std::invalid_argument(
        fmt::format("{}: axes.{} has no feedforward.cutoff-hz (what the learning may learn): say "
                    "feedforward: {{kind: learning, cutoff-hz: F}} under the axis, or give {}",
                    config.file, axis.name, how));
  p.gain = gain ? *gain : ff.gain;
  return p;
}

AxisLearningLaw design_axis_learning(const AxisConfig& ac, double period_s, int period_samples,
                                     const LearningParams& params,
                                     const std::optional<controllers::TransferFunction>& model,
                                     const std::string& model_source) {
  AxisLearningLaw r;
  const GatePlant gate = ac.gate_plant.source.empty()
                             ? design_gate_plant(ac, "no backend model was recorded")
                             : ac.gate_plant;
  const controllers::TransferFunction plant = model ? *model : ac.design.plant;
  r.model_source =
      model ? model_source : fmt::format("the {} controller's design plant", ac.design.method);
  r.check_source = gate.source;
  const controllers::SampledLoop model_loop(plant, ac.coefficients, gate.computation_delay_s);
  const controllers::SampledLoop check_loop(gate.model, ac.coefficients, gate.computation_delay_s);
  const id::LearningSpec ls{period_samples, period_s, params.cutoff_hz, params.gain};
  r.law = id::design_learning(ls, [&](double w) { return model_loop.P(w) * model_loop.S(w); });
  r.convergence =
      id::check_convergence(r.law, [&](double w) { return check_loop.P(w) * check_loop.S(w); });
  if (!r.convergence.monotonic())
    throw std::invalid_argument(fmt::format(
        "learning refused on axis {}: the law does not converge monotonically: rho = max |Q (1 - "
        "L G)| = {:.4g} >= 1 at {:.1f} Hz (L from {}, G of {}): the model's phase there is off by "
        "more than acos(gain / 2); lower cutoff-hz below {:.0f} Hz or the gain",
        ac.name, r.convergence.rho, r.convergence.worst_hz, r.model_source, r.check_source,
        r.convergence.worst_hz));
  return r;
}

id::LearningLaw playback_law(double period_s, int period_samples) {
  return id::design_learning({period_samples, period_s, 0.5 / period_s, 0.5},
                             [](double) { return std::complex<double>(1.0); });
}

std::string learning_end_text(const id::LearningRun& run) {
  const auto& h = run.history();
  const int j = run.end_iteration();
  const std::size_t best = run.kept_iteration();
  switch (run.end()) {
    case id::LearningEnd::kRunning:
      return {};
    case id::LearningEnd::kIterationsDone:
      return fmt::format("{} iterations done", run.iterations());
    case id::LearningEnd::kConverged:
      return fmt::format("the error stopped falling in iteration {} (by less than 1 %)", j);
    case id::LearningEnd::kRose: {
      const double now = h.back().rms_error;
      const double before = h[h.size() - 2].rms_error;
      return fmt::format(
          "the error rose in iteration {} ({:.4g} > {:.4g}): its table undone, iteration {} kept",
          j, now, before, best);
    }
    case id::LearningEnd::kTripped:
      if (h.empty()) return "a trip before learning started";
      return fmt::format("a trip in iteration {}: learning frozen, the table of iteration {} kept",
                         j, best);
    case id::LearningEnd::kStopped:
      return fmt::format("stopped in iteration {}: the table of iteration {} kept", j, best);
  }
  return {};
}

}  // namespace nanoloop::daemon
