// `nanoloop move AXIS --trajectory SPEC --learn` (README "Learning feedforward"): the daemon
// learns (start-learning); the client follows the axis's AxisStatus.learning* and prints each
// iteration, then the converged error, or with --json what `simulate --learn --json` prints.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <numbers>
#include <thread>
#include <vector>

#include "nanoloop/daemon/client/detail.hpp"
#include "nanoloop/daemon/dds/protocol.hpp"
#include "nanoloop/daemon/feedforward_learning.hpp"
#include "nanoloop/daemon/learning_law.hpp"
#include "nanoloop/daemon/model_file.hpp"
#include "nanoloop/daemon/trip_report.hpp"

namespace nanoloop::daemon::client::detail {

namespace {

constexpr double kPi = std::numbers::pi;

// What the Status says, as the offline run's result (learn_json, write_learning_plot).
LearnResult result_of(const AxisStatus& a, const DaemonStatus& d, const std::string& spec,
                      const std::string& from_model) {
  const AxisStatus::Learning& l = a.learning;
  LearnResult r;
  r.axis = a.name;
  r.spec = spec;
  r.rate_hz = d.rate_hz;
  r.config_name = d.name;
  try {
    const PeriodicPlan p = periodic_plan(spec, d.rate_hz);
    r.trajectory = p.trajectory;
    r.freq_hz_requested = p.freq_hz_requested;
    if (!p.note.empty()) r.notes.push_back(p.note);
  } catch (const std::exception&) {
  }
  r.period_samples = l.period_samples;
  r.cutoff_hz = l.cutoff_hz;
  r.gain = l.gain;
  r.convergence = {l.rho, l.worst_hz};
  r.model_source = from_model.empty() ? "the daemon's controller" : from_model;
  r.check_source = "the daemon's gate plant";
  for (const AxisStatus::Learning::Iteration& i : l.iterations)
    r.iterations.push_back({i.iteration, i.rms_error, i.max_error, i.feedforward_peak, i.clipped});
  r.best = static_cast<std::size_t>(std::max(0, l.kept_iteration));
  r.error_start = l.error_start;
  r.error_kept = l.error_kept;
  r.units.unit = a.sensor_unit;
  r.units.quantity = a.sensor.empty() ? std::string() : channel_quantity(a.sensor);
  r.stopped = l.detail;
  return r;
}

}  // namespace

namespace {

// The comma-separated parts of `text` ("x,y", "X.json,Y.json"), spaces around them dropped.
std::vector<std::string> split_list(const std::string& text) {
  std::vector<std::string> out;
  std::size_t i = 0;
  for (;;) {
    const std::size_t j = std::min(text.find(',', i), text.size());
    std::string part = text.substr(i, j - i);
    const std::size_t b = part.find_first_not_of(" \t");
    part = b == std::string::npos ? std::string()
                                  : part.substr(b, part.find_last_not_of(" \t") + 1 - b);
    out.push_back(part);
    if (j == text.size()) return out;
    i = j + 1;
  }
}

}  // namespace

void run_learning_move(const Common& c, const LearnMove& m) {
  Session s(endpoint(c));
  const DaemonStatus& d0 = s.wait_for_daemon(s.deadline());
  const std::string daemon = s.daemon();
  // One axis, or a circle's two: the first runs its x, the second its y (start-learning with=).
  const std::vector<std::string> axes = split_list(m.axis);
  const bool circle = [&] {
    try {
      return parse_trajectory(m.spec).axis_count() == 2;
    } catch (const std::exception&) {
      return false;  // the daemon names what is wrong with the spec
    }
  }();
  if (axes.size() > 2 || (axes.size() == 2) != circle)
    throw ClientError(
        kExitUsage,
        fmt::format("move --learn {} {}: {}", m.axis, m.spec,
                    circle ? "a circle drives two axes: give them as X,Y (X runs its x, Y its y)"
                           : "a one-axis scan learns on one axis: give one"));
  for (const std::string& ax : axes)
    if (d0.find_axis(ax) == nullptr)
      throw ClientError(kExitUsage,
                        fmt::format("move --learn: daemon '{}' has no axis '{}'", daemon, ax));
  install_interrupt_handler();
  dds::LearningArgs la;
  la.spec = m.spec;
  la.iterations = m.iterations;
  la.cutoff_hz = m.cutoff_hz;
  la.gain = m.gain;
  la.keep = m.keep_learning;
  if (axes.size() == 2) la.with = axes[1];
  const std::vector<std::string> models =
      m.from_model.empty() ? std::vector<std::string>{} : split_list(m.from_model);
  if (!models.empty() && models.size() != axes.size())
    throw ClientError(kExitUsage,
                      fmt::format("move --learn --from-model {}: {} model(s) for {} axes: give one "
                                  "MODEL.json per axis, comma-separated in the order of {}",
                                  m.from_model, models.size(), axes.size(), m.axis));
  for (std::size_t k = 0; k < models.size(); ++k) {
    // The plant as the offline run takes it (simulate --from-model): the model's delay less the
    // hold's T/2 at the daemon's rate, which the daemon's sampled loop adds back.
    ModelFile f;
    try {
      f = read_model_file(models[k]);
    } catch (const std::exception& e) {
      throw ClientError(kExitUsage, fmt::format("move --learn --from-model: {}", e.what()));
    }
    const double rate_hz = s.daemons().at(daemon).rate_hz;
    if (!(rate_hz > 0.0))
      throw ClientError(kExitNoReply,
                        fmt::format("daemon '{}' has not said its loop rate yet", daemon));
    const controllers::TransferFunction p = model_plant(f, 1.0 / rate_hz);
    (k == 0 ? la.model : la.model2) =
        dds::LearningModel{p.num().ascending(), p.den().ascending(), p.delay_s(),
                           std::filesystem::path(models[k]).filename().string()};
  }
  const std::string args = dds::format_learning_args(la);
  const std::uint64_t before = s.daemons().at(daemon).samples;
  std::vector<double> start_reference;
  for (const std::string& ax : axes) {
    const AxisStatus* a0 = s.daemons().at(daemon).find_axis(ax);
    start_reference.push_back(a0 != nullptr ? a0->reference : 0.0);
  }
  const Reply r = s.command(nanoloop_msg_START_LEARNING, axes[0], args);
  if (r.code != 0)
    throw ClientError(kExitRejected,
                      fmt::format("daemon '{}' rejected move --learn {} {} ({}): {}", daemon,
                                  m.axis, m.spec, code_name(r.code), r.message));
  if (!c.json) std::cout << fmt::format("{}: {}\n", daemon, r.message) << std::flush;
  const auto stop_all = [&] {
    // stop-learning of the first axis stops a circle's second too (the learner pairs them).
    for (nanoloop_msg_CommandKind k : {nanoloop_msg_STOP_LEARNING, nanoloop_msg_STOP_TRAJECTORY}) {
      for (const std::string& ax : axes) {
        const Reply q = s.command(k, ax);
        if (q.code != 0)
          std::cerr << fmt::format("nanoloop move: {} {}: {}\n", dds::to_string(k), ax, q.message);
        if (k == nanoloop_msg_STOP_LEARNING) break;
      }
    }
  };
  // Follow the Status: a sample published after the start (two after the reply's), until no
  // axis's learning is "learning" any more.
  std::vector<std::size_t> printed(axes.size(), 0);
  const auto stall = std::chrono::duration<double>(std::max(2.0, c.timeout_s));
  for (;;) {
    s.wait_status(Clock::now() + std::chrono::milliseconds(200));
    const DaemonStatus& d = s.daemons().at(daemon);
    if (d.lost(Clock::now()) || Clock::now() - d.received > stall)
      throw ClientError(kExitNoReply, s.no_reply_message("(its Status stopped while learning)"));
    if (interrupted()) {
      stop_all();
      throw ClientError(kExitIncomplete,
                        fmt::format("interrupted: learning and the move {} {} stopped on daemon "
                                    "'{}'",
                                    m.axis, m.spec, daemon));
    }
    if (d.samples < before + 2) continue;
    std::vector<const AxisStatus*> st;
    for (const std::string& ax : axes) {
      st.push_back(d.find_axis(ax));
      if (st.back() == nullptr) throw ClientError(kExitUsage, fmt::format("no axis {}", ax));
    }
    bool learning = false;
    for (std::size_t k = 0; k < axes.size(); ++k) {
      const AxisStatus::Learning& l = st[k]->learning;
      learning = learning || l.state == "learning";
      if (c.json) continue;
      const std::string who = axes.size() > 1 ? axes[k] + " " : std::string();
      for (; printed[k] < l.iterations.size(); ++printed[k]) {
        const auto& i = l.iterations[printed[k]];
        std::cout << fmt::format(
                         "  {}iteration {:3}: rms error {:.6g}, max error {:.6g}, feedforward "
                         "peak {:.6g}{}\n",
                         who, i.iteration, i.rms_error, i.max_error, i.feedforward_peak,
                         i.clipped ? fmt::format(" ({} samples clipped)", i.clipped)
                                   : std::string())
                  << std::flush;
      }
    }
    if (learning) continue;
    // Ended on every axis: converged or stopped (a trip, the trajectory ended).
    std::vector<LearnResult> res;
    bool tripped = false;
    for (std::size_t k = 0; k < axes.size(); ++k) {
      res.push_back(result_of(*st[k], d, m.spec, models.empty() ? std::string() : models[k]));
      if (dds::state_name(st[k]->state) == "FAULT") {
        TripReport t;
        t.axis = st[k]->name;
        t.cause = fault_cause_from(st[k]->fault);
        res.back().trips.push_back(t);
        tripped = true;
      }
    }
    const Trajectory& traj = res[0].trajectory;
    if (!m.keep_running && !tripped) {
      // The scan ends where it began (a periodic trajectory's start), so that the next one fits
      // the reference limits as this one did.
      // First the tables fade out over a few periods (stop-learning fade-out, which fades a
      // circle's both): dropped in one cycle, a table's share of the output would step the
      // stage (a following-error trip).
      const Reply f = s.command(nanoloop_msg_STOP_LEARNING, axes[0], "fade-out");
      // The fade takes kFadePeriods periods plus one to swap each copy in; 2 s more for the
      // learner's 20 ms ticks and the Status on the way.
      const double fade_s = 2.0 + (dds::kFadePeriods + 1) / traj.freq_hz();
      std::vector<bool> faded(axes.size(), false);
      const auto all_faded = [&] {
        return std::all_of(faded.begin(), faded.end(), [](bool b) { return b; });
      };
      for (const auto until = Clock::now() + std::chrono::duration<double>(fade_s);
           f.code == 0 && Clock::now() < until && !all_faded();) {
        s.wait_status(Clock::now() + std::chrono::milliseconds(100));
        for (std::size_t k = 0; k < axes.size(); ++k) {
          const AxisStatus* x = s.daemons().at(daemon).find_axis(axes[k]);
          // The learner's own "the table faded out" once the last scaled copy played (the
          // stop's reply says "fading out" at once: stopping the trajectory then drops it).
          faded[k] = faded[k] || x == nullptr ||
                     x->learning.detail.find("the table faded out") != std::string::npos ||
                     x->learning.detail.find("no table to fade") != std::string::npos;
        }
      }
      for (std::size_t k = 0; k < axes.size(); ++k)
        if (!faded[k])
          std::cerr << fmt::format(
              "nanoloop move: the table of {} did not fade out within {:.3g} s ({}): stopping "
              "the trajectory drops it at once\n",
              axes[k], fade_s, f.code == 0 ? "no 'the table faded out' in its status" : f.message);
      // At the scan's own speed, which the loop tracks (the slew limit can be a step to it).
      const double speed = (traj.kind() == TrajectoryKind::kTriangle ? 4.0 : 2.0 * kPi) *
                           std::abs(traj.amplitude()) * traj.freq_hz();
      for (std::size_t k = 0; k < axes.size(); ++k) {
        const Reply q = s.command(nanoloop_msg_STOP_TRAJECTORY, axes[k]);
        const Reply back = q.code == 0 ? s.setpoint(axes[k], start_reference[k], speed) : q;
        if (back.code != 0)
          std::cerr << fmt::format("nanoloop move: stopping {} and back to {}: {}\n", axes[k],
                                   start_reference[k], back.message);
      }
    }
    // A circle as the offline run reports it (feedforward_learning.hpp's LockstepLearnResult),
    // without the contour: each axis measures its own periods on the daemon, not the same one.
    LockstepLearnResult both;
    if (axes.size() > 1) {
      both.spec = m.spec;
      both.trajectory = traj;
      both.freq_hz_requested = res[0].freq_hz_requested;
      both.rate_hz = d.rate_hz;
      both.period_samples = res[0].period_samples;
      both.config_name = d.name;
      for (std::size_t k = 0; k < axes.size(); ++k) {
        res[k].component = k;
        both.axes.push_back(res[k]);
      }
      both.stopped =
          fmt::format("{}: {}; {}: {}", axes[0], res[0].stopped, axes[1], res[1].stopped);
    }
    const auto daemon_side = [&](nlohmann::json& j, std::size_t k) {
      const AxisStatus::Learning& l = st[k]->learning;
      j["daemon"] = daemon;
      j["state"] = l.state;
      j["from_kept"] = l.from_kept;
      j["feedforward_peak"] = res[k].best < res[k].iterations.size()
                                  ? nlohmann::json(res[k].iterations[res[k].best].feedforward_peak)
                                  : nlohmann::json(nullptr);
      j.erase("cycles");
    };
    if (c.json) {
      nlohmann::json j;
      if (axes.size() == 1) {
        j = learn_json(res[0]);
        daemon_side(j, 0);
      } else {
        j = learn_json(both);
        for (std::size_t k = 0; k < axes.size(); ++k) daemon_side(j["axes"][axes[k]], k);
        j["daemon"] = daemon;
        j["contour"] = nullptr;
        j.erase("cycles");
      }
      std::cout << j.dump(2) << "\n";
    } else {
      for (std::size_t k = 0; k < axes.size(); ++k) {
        const AxisStatus::Learning& l = st[k]->learning;
        const std::string who = axes.size() > 1 ? axes[k] + ": " : std::string();
        if (res[k].best < res[k].iterations.size())
          std::cout << fmt::format(
              "  {}converged error {:.6g} (iteration {}; iteration 0: {:.6g}{})\n", who,
              res[k].iterations[res[k].best].rms_error, res[k].best,
              res[k].iterations.front().rms_error,
              l.from_kept ? ", from the kept table" : ", feedback alone");
        std::cout << fmt::format("  {}{}: {}\n", who, l.state, l.detail);
      }
    }
    if (!m.plot.empty()) {
      const std::string title =
          fmt::format("nanoloop move --learn: {} on daemon {}", m.spec, daemon);
      if (axes.size() == 1)
        write_learning_plot(res[0], m.plot, title);
      else
        write_learning_plot(both, m.plot, title);
    }
    for (std::size_t k = 0; k < axes.size(); ++k)
      if (dds::state_name(st[k]->state) == "FAULT")
        throw ClientError(kExitTripped, fmt::format("axis {} tripped ({}) while learning: {}",
                                                    axes[k], st[k]->fault, st[k]->learning.detail));
    for (std::size_t k = 0; k < axes.size(); ++k)
      if (st[k]->learning.state != "converged")
        throw ClientError(kExitIncomplete,
                          fmt::format("learning {}{}: {}", axes.size() > 1 ? axes[k] + " " : "",
                                      st[k]->learning.state, st[k]->learning.detail));
    return;
  }
}

}  // namespace nanoloop::daemon::client::detail
