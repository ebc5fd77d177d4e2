// nanoloopd's model-inversion feedforward for moves (README "Model-inversion feedforward"): on an
// axis whose config says `feedforward: {kind: inversion, cutoff-hz: F}`, a smooth-step or ramp
// gets its one-shot table designed here, on the design worker (RequestHandler::run_deferred: the
// reader thread, and with it stop, disarm and the lease, never waits for it), from the axis's
// current controller (a tune or select is in it) and limits. The table rides in the move's own
// kTrajectory command, so the loop starts both in the same break and plays it from sample 0. The
// samples stay here until the loop has taken the command and no longer points into them
// (feedforward.hpp's ownership rule, judged from the record's one_shot_moves_taken and the
// active and pending ids); each new move frees what the loop has let go.
#include "nanoloop/daemon/inversion_feedforward.hpp"

#include <fmt/format.h>

#include "nanoloop/daemon/dds/request_handler.hpp"

namespace nanoloop::daemon::dds {

bool RequestHandler::inversion_applies(std::size_t axis, const Trajectory& t) const {
  return config_.axes.at(axis).feedforward.kind == FeedforwardConfig::Kind::kInversion &&
         !t.periodic() && t.axis_count() == 1;
}

std::string RequestHandler::push_move_with_inversion(std::size_t i, Command cmd,
                                                     const std::string& what) {
  AxisConfig a = config_.axes[i];
  {
    const std::lock_guard lock(specs_mu_);
    a.controller = specs_[i];
    a.limits = limits_[i];
  }
  InversionFeedforward ff;
  try {
    a.design = design_controller(a.controller);
    a.coefficients =
        discretize_controller(a.controller, a.design, config_.period_s(), a.output,
                              resolve_filters(a.filters, a.design, config_.period_s()));
    ff = design_inversion_feedforward(a, config_.rate_hz, cmd.trajectory, {});
  } catch (const std::invalid_argument& e) {
    throw Rejection(ReplyCode::kOutOfRange,
                    fmt::format("{}: {}", what, sanitize(e.what(), kMaxMessage)));
  }
  const std::lock_guard lock(one_shot_mu_);
  OneShotTables& tables = one_shot_[i];
  // What the loop has let go of: taken, and neither active nor pending.
  const AxisRecord r = latest_().axes[i];
  tables.owned.remove_if([&](const OneShotTable& t) {
    return r.one_shot_moves_taken >= t.ordinal && t.id != r.feedforward_active_id &&
           t.id != r.feedforward_pending_id;
  });
  OneShotTable& t = tables.owned.emplace_back();
  t.id = next_table_id_++;
  t.ordinal = tables.pushed + 1;
  t.samples = std::move(ff.table);
  cmd.feedforward = {t.samples.data(), static_cast<std::uint32_t>(t.samples.size()), t.id, true};
  try {
    push_all({cmd});
  } catch (const Rejection&) {
    tables.owned.pop_back();  // not pushed: the loop never saw it
    throw;
  }
  ++tables.pushed;
  return fmt::format(
      "inversion feedforward on (peak {:.6g}, final {:.6g}, {} samples, below {} Hz)", ff.peak,
      ff.final_value, t.samples.size(), ff.cutoff_hz);
}

}  // namespace nanoloop::daemon::dds
