// nanoloopd's model-inversion feedforward for moves (README "Model-inversion feedforward"): on an
// axis whose config says `feedforward: {kind: inversion, cutoff-hz: F}`, a smooth-step or ramp
// gets its one-shot table designed here, on the design worker (RequestHandler::run_deferred: the
// reader thread, and with it stop, disarm and the lease, never waits for it), from the axis's
// current controller (a tune or select is in it) and limits. The table rides in the move's own
// kTrajectory command, so the loop starts both in the same break and plays it from sample 0. The
// samples are owned by the learner, as the periodic tables below, until the loop has taken the
// command and no longer points into them (feedforward.hpp's ownership rule, judged from the
// records the learner is fed: RtLoop::latest() has no feedforward fields, and a check made from
// it never freed a table).
//
// A periodic trajectory (a triangle or sine, or a circle on two axes) gets one periodic table per
// axis whose config says kind: inversion, each from that axis's controller, model and cut-off
// (design_periodic_inversion), on the trajectory moved to a whole period (the reply says so).
// The tables ride in the trajectory's own kTrajectory command (Command::feedforward and, for a
// circle's second axis, feedforward2), so the loop starts the trajectory and the tables in the
// same cycle and each plays from the trajectory's first sample, as it was designed to (with the
// mean input: inversion_feedforward.hpp). Pushed as separate commands, the loop could drain the
// ring between them: a table then started a period late, and one with a mean (y of a circle)
// stepped the input by the mean the integrator had taken over meanwhile (on the piezo stage
// some 1.4 V for a 4 um circle: enough to trip it).
// The periodic tables are owned by the learner (Learner::push_trajectory_with_tables): it
// already follows the axis's count of sets and the active and pending ids from every
// record and frees a table once the loop has let it go (a new move or a stop ends the
// trajectory, and with it the table), and one count of the sets per axis, whoever pushes them,
// is what makes that rule hold.
#include "nanoloop/daemon/inversion_feedforward.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "nanoloop/daemon/dds/learner.hpp"
#include "nanoloop/daemon/dds/request_handler.hpp"

namespace nanoloop::daemon::dds {

bool RequestHandler::inversion_applies(std::size_t axis, const Trajectory& t) const {
  if (config_.axes.at(axis).feedforward.kind != FeedforwardConfig::Kind::kInversion) return false;
  return t.periodic() || t.axis_count() == 1;
}

namespace {
// The axis as it runs now: its config with the current controller and limits, designed.
AxisConfig running_axis(const Config& config, std::size_t i, const ControllerSpec& spec,
                        const AxisLimits& limits) {
  AxisConfig a = config.axes[i];
  a.controller = spec;
  a.limits = limits;
  a.design = design_controller(a.controller);
  a.coefficients = discretize_controller(a.controller, a.design, config.period_s(), a.output,
                                         resolve_filters(a.filters, a.design, config.period_s()));
  return a;
}
}  // namespace

std::string RequestHandler::push_periodic_with_inversion(Command cmd, const std::string& what) {
  std::vector<std::size_t> axes{cmd.axis};
  if (cmd.trajectory.axis_count() == 2) axes.push_back(cmd.axis2);
  std::vector<PeriodicInversionFeedforward> ff(axes.size());
  std::vector<bool> on(axes.size(), false);
  try {
    for (std::size_t k = 0; k < axes.size(); ++k) {
      const std::size_t i = axes[k];
      if (config_.axes[i].feedforward.kind != FeedforwardConfig::Kind::kInversion) continue;
      ControllerSpec spec;
      AxisLimits limits;
      {
        const std::lock_guard lock(specs_mu_);
        spec = specs_[i];
        limits = limits_[i];
      }
      const AxisConfig a = running_axis(config_, i, spec, limits);
      ff[k] = design_periodic_inversion(a, config_.rate_hz, cmd.trajectory, k, {});
      on[k] = true;
    }
  } catch (const std::invalid_argument& e) {
    throw Rejection(ReplyCode::kOutOfRange,
                    fmt::format("{}: {}", what, sanitize(e.what(), kMaxMessage)));
  }
  const std::size_t first = on[0] ? 0 : 1;
  cmd.trajectory = ff[first].plan.trajectory;  // on its whole period (the same for every axis)
  std::vector<const std::vector<double>*> tables;
  for (std::size_t k = 0; k < axes.size(); ++k) tables.push_back(on[k] ? &ff[k].table : nullptr);
  learner_->push_trajectory_with_tables(cmd, axes, tables);
  std::vector<std::string> parts;
  for (std::size_t k = 0; k < axes.size(); ++k) {
    const std::string& name = config_.axes[axes[k]].name;
    if (!on[k])
      parts.push_back(
          fmt::format("{}: feedback alone (its feedforward is not kind: inversion)", name));
    else
      parts.push_back(fmt::format(
          "{}: inversion feedforward on (peak {:.6g}, mean {:.6g}, {} samples per period, below "
          "{} Hz)",
          name, ff[k].peak, ff[k].mean, ff[k].table.size(), ff[k].cutoff_hz));
  }
  const std::string note = ff[first].plan.note.empty() ? "" : "; " + ff[first].plan.note;
  return fmt::format("{}{}", fmt::join(parts, "; "), note);
}

std::string RequestHandler::push_move_with_inversion(std::size_t i, Command cmd,
                                                     const std::string& what) {
  if (cmd.trajectory.periodic()) return push_periodic_with_inversion(cmd, what);
  AxisConfig a = config_.axes[i];
  {
    const std::lock_guard lock(specs_mu_);
    a.controller = specs_[i];
    a.limits = limits_[i];
  }
  InversionFeedforward ff;
  try {
    a = running_axis(config_, i, a.controller, a.limits);
    ff = design_inversion_feedforward(a, config_.rate_hz, cmd.trajectory, {});
  } catch (const std::invalid_argument& e) {
    throw Rejection(ReplyCode::kOutOfRange,
                    fmt::format("{}: {}", what, sanitize(e.what(), kMaxMessage)));
  }
  // The table rides in the move's command; the learner owns it until the loop lets it go.
  learner_->push_trajectory_with_tables(cmd, {i}, {&ff.table}, true);
  return fmt::format(
      "inversion feedforward on (peak {:.6g}, final {:.6g}, {} samples, below {} Hz)", ff.peak,
      ff.final_value, ff.table.size(), ff.cutoff_hz);
}

}  // namespace nanoloop::daemon::dds
