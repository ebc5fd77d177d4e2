// `nanoloop move AXIS --trajectory SPEC --learn` (README "Learning feedforward"): the daemon
// learns (start-learning); the client follows the axis's AxisStatus.learning* and prints each
// iteration, then the converged error, or with --json what `simulate --learn --json` prints.
#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <iostream>
#include <numbers>
#include <thread>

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

void run_learning_move(const Common& c, const LearnMove& m) {
  Session s(endpoint(c));
  const DaemonStatus& d0 = s.wait_for_daemon(s.deadline());
  const std::string daemon = s.daemon();
  if (d0.find_axis(m.axis) == nullptr && m.axis.find(',') != std::string::npos)
    throw ClientError(kExitUsage, fmt::format("move --learn {}: learning drives one axis", m.axis));
  install_interrupt_handler();
  dds::LearningArgs la{m.spec, m.iterations, m.cutoff_hz, m.gain, std::nullopt, m.keep_learning};
  if (!m.from_model.empty()) {
    // The plant as the offline run takes it (simulate --from-model): the model's delay less the
    // hold's T/2 at the daemon's rate, which the daemon's sampled loop adds back.
    ModelFile f;
    try {
      f = read_model_file(m.from_model);
    } catch (const std::exception& e) {
      throw ClientError(kExitUsage, fmt::format("move --learn --from-model: {}", e.what()));
    }
    const double rate_hz = s.daemons().at(daemon).rate_hz;
    if (!(rate_hz > 0.0))
      throw ClientError(kExitNoReply,
                        fmt::format("daemon '{}' has not said its loop rate yet", daemon));
    const controllers::TransferFunction p = model_plant(f, 1.0 / rate_hz);
    la.model = dds::LearningModel{p.num().ascending(), p.den().ascending(), p.delay_s(),
                                  std::filesystem::path(m.from_model).filename().string()};
  }
  const std::string args = dds::format_learning_args(la);
  const std::uint64_t before = s.daemons().at(daemon).samples;
  const AxisStatus* a0 = s.daemons().at(daemon).find_axis(m.axis);
  const double start_reference = a0 != nullptr ? a0->reference : 0.0;
  const Reply r = s.command(nanoloop_msg_START_LEARNING, m.axis, args);
  if (r.code != 0)
    throw ClientError(kExitRejected,
                      fmt::format("daemon '{}' rejected move --learn {} {} ({}): {}", daemon,
                                  m.axis, m.spec, code_name(r.code), r.message));
  if (!c.json) std::cout << fmt::format("{}: {}\n", daemon, r.message) << std::flush;
  const auto stop_all = [&] {
    for (nanoloop_msg_CommandKind k : {nanoloop_msg_STOP_LEARNING, nanoloop_msg_STOP_TRAJECTORY}) {
      const Reply q = s.command(k, m.axis);
      if (q.code != 0)
        std::cerr << fmt::format("nanoloop move: {} {}: {}\n", dds::to_string(k), m.axis,
                                 q.message);
    }
  };
  // Follow the Status: a sample published after the start (two after the reply's), until the
  // learning is no longer "learning".
  std::size_t printed = 0;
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
    const AxisStatus* a = d.find_axis(m.axis);
    if (a == nullptr) throw ClientError(kExitUsage, fmt::format("no axis {}", m.axis));
    const AxisStatus::Learning& l = a->learning;
    if (!c.json)
      for (; printed < l.iterations.size(); ++printed) {
        const auto& i = l.iterations[printed];
        std::cout << fmt::format(
                         "  iteration {:3}: rms error {:.6g}, max error {:.6g}, feedforward peak "
                         "{:.6g}{}\n",
                         i.iteration, i.rms_error, i.max_error, i.feedforward_peak,
                         i.clipped ? fmt::format(" ({} samples clipped)", i.clipped)
                                   : std::string())
                  << std::flush;
      }
    if (l.state == "learning") continue;
    // Ended: converged or stopped (a trip, the trajectory ended).
    LearnResult res = result_of(*a, d, m.spec, m.from_model);
    const bool tripped = dds::state_name(a->state) == "FAULT";
    if (tripped) {
      TripReport t;
      t.axis = a->name;
      t.cause = fault_cause_from(a->fault);
      res.trips.push_back(t);
    }
    if (!m.keep_running && !tripped) {
      // The scan ends where it began (a periodic trajectory's start), so that the next one fits
      // the reference limits as this one did.
      // First the table fades out over a few periods (stop-learning fade-out): dropped in one
      // cycle, its share of the output would step the stage (a following-error trip).
      const Reply f = s.command(nanoloop_msg_STOP_LEARNING, m.axis, "fade-out");
      // The fade takes kFadePeriods periods plus one to swap each copy in; 2 s more for the
      // learner's 20 ms ticks and the Status on the way.
      const double fade_s = 2.0 + (dds::kFadePeriods + 1) / res.trajectory.freq_hz();
      bool faded = false;
      for (const auto until = Clock::now() + std::chrono::duration<double>(fade_s);
           f.code == 0 && Clock::now() < until;) {
        s.wait_status(Clock::now() + std::chrono::milliseconds(100));
        const AxisStatus* x = s.daemons().at(daemon).find_axis(m.axis);
        // The learner's own "the table faded out" once the last scaled copy played (the
        // stop's reply says "fading out" at once: stopping the trajectory then drops the table).
        if (x == nullptr || x->learning.detail.find("the table faded out") != std::string::npos ||
            x->learning.detail.find("no table to fade") != std::string::npos) {
          faded = true;
          break;
        }
      }
      if (!faded)
        std::cerr << fmt::format(
            "nanoloop move: the table of {} did not fade out within {:.3g} s ({}): stopping the "
            "trajectory drops it at once\n",
            m.axis, fade_s, f.code == 0 ? "no 'the table faded out' in its status" : f.message);
      const Reply q = s.command(nanoloop_msg_STOP_TRAJECTORY, m.axis);
      // At the scan's own speed, which the loop tracks (the slew limit can be a step to it).
      const double speed = (res.trajectory.kind() == TrajectoryKind::kTriangle ? 4.0 : 2.0 * kPi) *
                           std::abs(res.trajectory.amplitude()) * res.trajectory.freq_hz();
      const Reply back = q.code == 0 ? s.setpoint(m.axis, start_reference, speed) : q;
      if (back.code != 0)
        std::cerr << fmt::format("nanoloop move: stopping {} and back to {}: {}\n", m.axis,
                                 start_reference, back.message);
    }
    if (c.json) {
      nlohmann::json j = learn_json(res);
      j["daemon"] = daemon;
      j["state"] = l.state;
      j["from_kept"] = l.from_kept;
      j["feedforward_peak"] = res.best < res.iterations.size()
                                  ? nlohmann::json(res.iterations[res.best].feedforward_peak)
                                  : nlohmann::json(nullptr);
      j.erase("cycles");
      std::cout << j.dump(2) << "\n";
    } else {
      if (res.best < res.iterations.size())
        std::cout << fmt::format("  converged error {:.6g} (iteration {}; iteration 0: {:.6g}{})\n",
                                 res.iterations[res.best].rms_error, res.best,
                                 res.iterations.front().rms_error,
                                 l.from_kept ? ", from the kept table" : ", feedback alone");
      std::cout << fmt::format("  {}: {}\n", l.state, l.detail);
    }
    if (!m.plot.empty())
      write_learning_plot(res, m.plot,
                          fmt::format("nanoloop move --learn: {} on daemon {}", m.spec, daemon));
    if (tripped)
      throw ClientError(kExitTripped, fmt::format("axis {} tripped ({}) while learning: {}", m.axis,
                                                  a->fault, l.detail));
    if (l.state != "converged")
      throw ClientError(kExitIncomplete, fmt::format("learning {}: {}", l.state, l.detail));
    return;
  }
}

}  // namespace nanoloop::daemon::client::detail
