// `nanoloop simulate` with model-inversion feedforward (inversion_simulation.hpp).
#include "nanoloop/daemon/inversion_simulation.hpp"

#include <fmt/format.h>

#include <cmath>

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

PeriodicInversionRun simulate_periodic_inversion(const Config& config,
                                                 const std::vector<std::string>& axes,
                                                 const Trajectory& trajectory, double duration_s,
                                                 const InversionOptions& options) {
  Config gated = config;
  (void)make_backend(gated);
  PeriodicInversionRun r;
  r.plan = whole_period(trajectory, config.rate_hz, "inversion feedforward");
  if (axes.size() != trajectory.axis_count())
    throw std::invalid_argument(
        fmt::format("the {} trajectory drives {} axis(es); {} given with --axis",
                    to_string(trajectory.kind()), trajectory.axis_count(), axes.size()));
  r.axes = axes;
  std::vector<std::vector<double>> tables;
  for (std::size_t k = 0; k < axes.size(); ++k) {
    const AxisConfig* a = gated.find_axis(axes[k]);
    if (a == nullptr)
      throw std::invalid_argument(fmt::format("no axis '{}' in {}", axes[k], config.file));
    r.feedforward.push_back(
        design_periodic_inversion(*a, config.rate_hz, r.plan.trajectory, k, options));
    tables.push_back(r.feedforward.back().table);
  }
  const auto n = static_cast<std::size_t>(r.plan.period_samples);
  const auto cycles = static_cast<std::size_t>(std::llround(duration_s * config.rate_hz));
  const std::size_t periods = cycles / n;
  if (periods < 1)
    throw std::invalid_argument(
        fmt::format("--duration {} s holds no whole period of {} cycles ({:.6g} s): make it longer",
                    duration_s, n, static_cast<double>(n) / config.rate_hz));
  r.window_periods = std::max<std::size_t>(1, periods / 2);
  r.window_start = (periods - r.window_periods) * n;
  r.feedback_alone = simulate(config, axes, r.plan.trajectory, duration_s);
  r.with_feedforward = simulate(config, axes, r.plan.trajectory, duration_s, nullptr, &tables);
  return r;
}

PeriodicErrors periodic_errors(const PeriodicInversionRun& run, const SimulationResult& side) {
  PeriodicErrors e;
  const std::size_t from = run.window_start;
  const std::size_t to =
      from + run.window_periods * static_cast<std::size_t>(run.plan.period_samples);
  for (const AxisTrace& t : side.axes) {
    const std::size_t end = std::min(to, t.t_s.size());  // a trip cuts the record short
    double s2 = 0.0, m = 0.0;
    for (std::size_t k = from; k < end; ++k) {
      const double d = t.reference[k] - t.measurement[k];
      s2 += d * d;
      m = std::max(m, std::abs(d));
    }
    e.rms.push_back(end > from ? std::sqrt(s2 / static_cast<double>(end - from)) : NAN);
    e.max.push_back(m);
  }
  if (side.axes.size() == 2 && run.plan.trajectory.kind() == TrajectoryKind::kCircle) {
    const AxisTrace &x = side.axes[0], &y = side.axes[1];
    const double radius = run.plan.trajectory.amplitude();
    // The centre: (x0, y0 + R) (trajectory.hpp).
    const double cx = x.start_reference, cy = y.start_reference + radius;
    const std::size_t end = std::min({to, x.t_s.size(), y.t_s.size()});
    double c2 = 0.0, p2 = 0.0;
    for (std::size_t k = from; k < end; ++k) {
      const double radial = std::hypot(x.measurement[k] - cx, y.measurement[k] - cy) - radius;
      const double dist =
          std::hypot(x.reference[k] - x.measurement[k], y.reference[k] - y.measurement[k]);
      c2 += radial * radial;
      p2 += dist * dist;
      e.contour_max = std::max(e.contour_max, std::abs(radial));
      e.position_max = std::max(e.position_max, dist);
    }
    const double count = static_cast<double>(end > from ? end - from : 0);
    e.contour_rms = count > 0 ? std::sqrt(c2 / count) : NAN;
    e.position_rms = count > 0 ? std::sqrt(p2 / count) : NAN;
  }
  return e;
}

json periodic_inversion_json(const PeriodicInversionRun& r) {
  const PeriodicErrors alone = periodic_errors(r, r.feedback_alone);
  const PeriodicErrors with = periodic_errors(r, r.with_feedforward);
  const double rate = r.feedback_alone.rate_hz;
  const auto n = static_cast<std::size_t>(r.plan.period_samples);
  json axes = json::object();
  for (std::size_t k = 0; k < r.axes.size(); ++k) {
    const PeriodicInversionFeedforward& f = r.feedforward[k];
    axes[r.axes[k]] = {
        {"cutoff_hz", f.cutoff_hz},
        {"model", f.model_source},
        {"table_samples", f.table.size()},
        {"peak", f.peak},
        {"mean", f.mean},
        {"integral_action", f.integral_action},
        {"plant_dc_gain", f.plant_dc_gain},
        {"feedback_alone", {{"rms_error", alone.rms[k]}, {"max_error", alone.max[k]}}},
        {"with_feedforward", {{"rms_error", with.rms[k]}, {"max_error", with.max[k]}}},
        {"rms_improvement", alone.rms[k] / with.rms[k]}};
  }
  json j = {{"kind", "inversion"},
            {"cutoff_hz", r.feedforward.at(0).cutoff_hz},
            {"period_samples", r.plan.period_samples},
            {"freq_hz", r.plan.trajectory.freq_hz()},
            {"freq_hz_requested", r.plan.freq_hz_requested},
            {"note", r.plan.note},
            {"window",
             {{"periods", r.window_periods},
              {"from_s", static_cast<double>(r.window_start) / rate},
              {"to_s", static_cast<double>(r.window_start + r.window_periods * n) / rate}}},
            {"axes", axes}};
  if (r.plan.trajectory.kind() == TrajectoryKind::kCircle && r.axes.size() == 2) {
    j["contour_error"] = {
        {"feedback_alone", {{"rms", alone.contour_rms}, {"max", alone.contour_max}}},
        {"with_feedforward", {{"rms", with.contour_rms}, {"max", with.contour_max}}},
        {"rms_improvement", alone.contour_rms / with.contour_rms}};
    j["position_error"] = {
        {"feedback_alone", {{"rms", alone.position_rms}, {"max", alone.position_max}}},
        {"with_feedforward", {{"rms", with.position_rms}, {"max", with.position_max}}},
        {"rms_improvement", alone.position_rms / with.position_rms}};
  }
  return j;
}

std::vector<std::string> periodic_inversion_text(const PeriodicInversionRun& r) {
  const json j = periodic_inversion_json(r);
  std::vector<std::string> lines;
  lines.push_back(fmt::format(
      "inversion feedforward, {} samples per period ({:.10g} Hz){}; errors over the last {} "
      "period(s), {:.6g} to {:.6g} s",
      r.plan.period_samples, r.plan.trajectory.freq_hz(),
      r.plan.note.empty() ? std::string() : "; " + r.plan.note, r.window_periods,
      j["window"]["from_s"].get<double>(), j["window"]["to_s"].get<double>()));
  for (std::size_t k = 0; k < r.axes.size(); ++k) {
    const json& a = j["axes"][r.axes[k]];
    const PeriodicInversionFeedforward& f = r.feedforward[k];
    lines.push_back(fmt::format(
        "axis {}: table below {} Hz ({}): peak {:.6g}, mean {:.6g}; rms error {:.4g} -> {:.4g} "
        "({:.3g}x), max error {:.4g} -> {:.4g}",
        r.axes[k], f.cutoff_hz, f.model_source, f.peak, f.mean,
        a["feedback_alone"]["rms_error"].get<double>(),
        a["with_feedforward"]["rms_error"].get<double>(), a["rms_improvement"].get<double>(),
        a["feedback_alone"]["max_error"].get<double>(),
        a["with_feedforward"]["max_error"].get<double>()));
  }
  if (j.contains("contour_error")) {
    const json& c = j["contour_error"];
    const json& p = j["position_error"];
    lines.push_back(fmt::format(
        "contour (radial) error rms {:.4g} -> {:.4g} ({:.3g}x), max {:.4g} -> {:.4g}; position "
        "error rms {:.4g} -> {:.4g}",
        c["feedback_alone"]["rms"].get<double>(), c["with_feedforward"]["rms"].get<double>(),
        c["rms_improvement"].get<double>(), c["feedback_alone"]["max"].get<double>(),
        c["with_feedforward"]["max"].get<double>(), p["feedback_alone"]["rms"].get<double>(),
        p["with_feedforward"]["rms"].get<double>()));
  }
  return lines;
}

}  // namespace nanoloop::daemon
