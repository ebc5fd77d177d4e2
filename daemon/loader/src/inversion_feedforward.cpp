// Model-inversion feedforward for an axis's move (inversion_feedforward.hpp).
#include "nanoloop/daemon/inversion_feedforward.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "nanoloop/controllers/ident/inversion.hpp"
#include "nanoloop/controllers/sampled_loop.hpp"

namespace nanoloop::daemon {

namespace id = controllers::ident;

namespace {

// The largest speed of the move's reference (trajectory.hpp shapes).
double peak_speed(const Trajectory& t) {
  switch (t.kind()) {
    case TrajectoryKind::kSmoothStep:
      return 1.875 * std::abs(t.amplitude()) / t.time_s();
    case TrajectoryKind::kRamp:
      return t.velocity();
    case TrajectoryKind::kTriangle:
      return 4.0 * t.amplitude() * t.freq_hz();
    case TrajectoryKind::kSine:
    case TrajectoryKind::kCircle:
      return 2.0 * std::numbers::pi * t.freq_hz() * t.amplitude();
    default:
      return 0.0;
  }
}

// The loop runs the trajectory at most at the axis's slew limit: faster, it would run another
// reference than the one inverted.
void check_slew(const AxisConfig& a, const Trajectory& t, const std::string& what,
                const char* advice) {
  const double speed = peak_speed(t);
  if (speed > a.limits.slew_per_s)
    throw std::invalid_argument(fmt::format(
        "{}: the {} moves at up to {:.6g}/s, above the axis's slew limit {:.6g}/s (the loop "
        "would run another reference than the one inverted): {}",
        what, to_string(t.kind()), speed, a.limits.slew_per_s, advice));
}

double cutoff_of(const AxisConfig& a, double rate_hz, const InversionOptions& o,
                 const std::string& what) {
  double fc = a.feedforward.cutoff_hz;
  if (o.cutoff_hz) fc = *o.cutoff_hz;
  if (!(fc > 0.0 && fc <= 0.5 * rate_hz))
    throw std::invalid_argument(fmt::format(
        "{}: cutoff-hz {} is not allowed (0 < cutoff-hz <= {:g}, half the loop rate; the axis's "
        "feedforward: {{kind: inversion, cutoff-hz: F}} or --cutoff-hz)",
        what, fc, 0.5 * rate_hz));
  return fc;
}

}  // namespace

InversionFeedforward design_inversion_feedforward(const AxisConfig& a, double rate_hz,
                                                  const Trajectory& t, const InversionOptions& o) {
  const std::string what = fmt::format("inversion feedforward on axis {}", a.name);
  if (t.periodic() || t.axis_count() != 1)
    throw std::invalid_argument(fmt::format(
        "{}: a {} trajectory is not allowed (a one-axis move: smooth-step or ramp; a periodic "
        "trajectory gets a table of one period: design_periodic_inversion)",
        what, to_string(t.kind())));
  if (t.kind() == TrajectoryKind::kStep)
    throw std::invalid_argument(
        fmt::format("{}: step is not allowed (the inverse of a step is an impulse: use "
                    "smooth-step:amplitude=A,time=T, or a ramp)",
                    what));
  const double fc = cutoff_of(a, rate_hz, o, what);
  check_slew(a, t, what, "make it slower");

  const double dt = 1.0 / rate_hz;
  const controllers::TransferFunction model = o.model ? *o.model : a.design.plant;
  InversionFeedforward out;
  out.cutoff_hz = fc;
  out.model_source =
      o.model ? o.model_source : fmt::format("the {} controller's design plant", a.design.method);
  const controllers::SampledLoop loop(model, a.coefficients, a.gate_plant.computation_delay_s);
  out.plant_dc_gain = model.dc_gain();
  const id::LoopInverse li = id::loop_inverse(loop, a.coefficients, out.plant_dc_gain);
  out.cy_minus_cr_dc = li.cy_minus_cr_dc;

  // The reference as the loop samples it (AxisPipeline: r[k] at t = k T), relative to the start,
  // up to the first sample at rest.
  Trajectory rel = t;
  rel.start(0.0, 0.0);
  const auto n = static_cast<std::size_t>(std::ceil(t.duration_s() * rate_hz)) + 2;
  std::vector<double> r(n);
  for (std::size_t k = 0; k < n; ++k)
    r[k] = rel.sample(static_cast<double>(k) * dt).axis[0].position;
  const id::InversionTable it = id::invert_move({dt, fc}, r, li.f, li.f0);
  out.table = it.table;
  out.final_value = it.final_value;
  out.peak = it.peak;
  out.preview_peak = it.preview_peak;
  out.move_samples = n;
  const auto [lo, hi] = std::minmax_element(out.table.begin(), out.table.end());
  if (*lo < a.output.min || *hi > a.output.max)
    throw std::invalid_argument(fmt::format(
        "{}: the {} needs a feedforward of [{:.6g}, {:.6g}], outside the output limits [{}, {}]: "
        "make the move slower or shorter",
        what, to_string(t.kind()), *lo, *hi, a.output.min, a.output.max));
  return out;
}

PeriodicInversionFeedforward design_periodic_inversion(const AxisConfig& a, double rate_hz,
                                                       const Trajectory& t, std::size_t component,
                                                       const InversionOptions& o) {
  const std::string what = fmt::format("inversion feedforward on axis {}", a.name);
  PeriodicInversionFeedforward out;
  out.plan = whole_period(t, rate_hz, what);
  if (component >= t.axis_count())
    throw std::invalid_argument(fmt::format("{}: component {} is not allowed (a {} has {})", what,
                                            component, to_string(t.kind()), t.axis_count()));
  out.component = component;
  out.cutoff_hz = cutoff_of(a, rate_hz, o, what);
  const Trajectory& run = out.plan.trajectory;
  check_slew(a, run, what, "make it slower or smaller");

  const double dt = 1.0 / rate_hz;
  const controllers::TransferFunction model = o.model ? *o.model : a.design.plant;
  out.model_source =
      o.model ? o.model_source : fmt::format("the {} controller's design plant", a.design.method);
  const controllers::SampledLoop loop(model, a.coefficients, a.gate_plant.computation_delay_s);
  out.plant_dc_gain = model.dc_gain();
  const id::LoopInverse li = id::loop_inverse(loop, a.coefficients, out.plant_dc_gain);

  // One period of the component as the loop samples it (r[k] at t = k T), relative to the start.
  Trajectory rel = run;
  rel.start(0.0, 0.0);
  const auto n = static_cast<std::size_t>(out.plan.period_samples);
  std::vector<double> r(n);
  for (std::size_t k = 0; k < n; ++k)
    r[k] = rel.sample(static_cast<double>(k) * dt).axis[component].position;
  // The table starts with its trajectory (sample 0), where the integrator holds none of the
  // mean input yet: it carries the mean, (4), with or without integral action (header comment).
  const id::PeriodicInversionTable it = id::invert_period({dt, out.cutoff_hz}, r, li.f, li.f0);
  out.table = it.table;
  out.peak = it.peak;
  out.mean = it.mean;
  out.integral_action = li.integral_action;
  const auto [lo, hi] = std::minmax_element(out.table.begin(), out.table.end());
  if (*lo < a.output.min || *hi > a.output.max)
    throw std::invalid_argument(fmt::format(
        "{}: the {} needs a feedforward of [{:.6g}, {:.6g}], outside the output limits [{}, {}]: "
        "make it slower or smaller",
        what, to_string(t.kind()), *lo, *hi, a.output.min, a.output.max));
  return out;
}

}  // namespace nanoloop::daemon
