// `nanoloop simulate` with model-inversion feedforward (inversion_simulation.hpp).
#include "nanoloop/daemon/inversion_simulation.hpp"

#include <fmt/format.h>

#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/tracking_metrics.hpp"

namespace nanoloop::daemon {

using nlohmann::json;

InversionRun simulate_inversion(const Config& config, const std::string& axis,
                                const Trajectory& trajectory, double duration_s,
                                const InversionOptions& options) {
  Config gated = config;  // the gate's plant gives the computation delay the loop is judged with
  (void)make_backend(gated);
  const AxisConfig* a = gated.find_axis(axis);
  if (a == nullptr)
    throw std::invalid_argument(fmt::format("no axis '{}' in {}", axis, config.file));
  InversionRun r;
  r.feedforward = design_inversion_feedforward(*a, config.rate_hz, trajectory, options);
  r.feedback_alone = simulate(config, {axis}, trajectory, duration_s);
  r.with_feedforward = simulate(config, {axis}, trajectory, duration_s, &r.feedforward.table);
  return r;
}

namespace {
// Over the move: from its first sample to the end of its duration.
json errors(const SimulationResult& s) {
  const AxisTrace& t = s.axes.at(0);
  std::size_t n = 0;
  while (n < t.t_s.size() && t.t_s[n] - t.t_s[0] <= s.trajectory.duration_s() + 1e-12) ++n;
  const std::span<const double> r(t.reference.data(), n), y(t.measurement.data(), n);
  return {{"rms_error", rms_error(r, y)}, {"max_error", max_error(r, y)}, {"samples", n}};
}
}  // namespace

json inversion_json(const InversionRun& r) {
  const InversionFeedforward& f = r.feedforward;
  const json alone = errors(r.feedback_alone), with = errors(r.with_feedforward);
  const double ratio = alone["rms_error"].get<double>() / with["rms_error"].get<double>();
  return {{"kind", "inversion"},
          {"cutoff_hz", f.cutoff_hz},
          {"model", f.model_source},
          {"table_samples", f.table.size()},
          {"peak", f.peak},
          {"final_value", f.final_value},
          {"preview_peak", f.preview_peak},
          {"plant_dc_gain", f.plant_dc_gain},
          {"feedback_alone", alone},
          {"with_feedforward", with},
          {"rms_improvement", ratio}};
}

std::string inversion_text(const InversionRun& r) {
  const json j = inversion_json(r);
  return fmt::format(
      "inversion feedforward below {} Hz ({}): peak {:.6g}, final {:.6g}; rms error {:.4g} -> "
      "{:.4g} ({:.3g}x), max error {:.4g} -> {:.4g}",
      r.feedforward.cutoff_hz, r.feedforward.model_source, r.feedforward.peak,
      r.feedforward.final_value, j["feedback_alone"]["rms_error"].get<double>(),
      j["with_feedforward"]["rms_error"].get<double>(), j["rms_improvement"].get<double>(),
      j["feedback_alone"]["max_error"].get<double>(),
      j["with_feedforward"]["max_error"].get<double>());
}

}  // namespace nanoloop::daemon
