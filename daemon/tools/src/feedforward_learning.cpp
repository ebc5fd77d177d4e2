// `nanoloop simulate --learn N` (feedforward_learning.hpp): the learning law run between the
// periods of a LoopCore run; the tables reach the loop through kSetFeedforward.
#include "nanoloop/daemon/feedforward_learning.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <list>
#include <memory>

#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/sampled_loop.hpp"
#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/learning_law.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/daemon/svg_plot.hpp"

namespace nanoloop::daemon {

using nlohmann::json;
namespace id = controllers::ident;

namespace {

double peak(const std::vector<double>& u) {
  double p = 0.0;
  for (double v : u) p = std::max(p, std::abs(v));
  return p;
}

}  // namespace

FeedforwardFile to_file(const LearnResult& r) {
  FeedforwardFile f;
  f.axis = r.axis;
  f.rate_hz = r.rate_hz;
  f.kind = r.trajectory.kind();
  f.amplitude = r.trajectory.amplitude();
  f.freq_hz = r.trajectory.freq_hz();
  f.spec = r.spec;
  f.config = r.config_name;
  f.table = r.table;
  return f;
}

controllers::TransferFunction model_plant(const ModelFile& m, double dt_s) {
  const double delay = std::max(0.0, m.delay - (m.delay_includes_hold ? 0.5 * dt_s : 0.0));
  switch (m.kind) {
    case PlantModelKind::kModal: {
      std::vector<controllers::Mode> modes;
      for (const auto& md : m.modes) modes.push_back({md[0], md[1], md[2]});
      return controllers::modal_plant(modes, delay);
    }
    case PlantModelKind::kSecondOrder:
      return {
          controllers::Polynomial{m.plant_gain * m.plant_w0},
          controllers::Polynomial{m.plant_w0 * m.plant_w0, 2.0 * m.plant_zeta * m.plant_w0, 1.0},
          delay};
    case PlantModelKind::kMass:
      return {controllers::Polynomial{1.0}, controllers::Polynomial{0.0, 0.0, m.mass}, delay};
  }
  throw std::invalid_argument("unknown model kind");
}

// --- the learning run ------------------------------------------------------------------------

LearnResult learn_feedforward(const Config& config, const std::string& axis_name,
                              const std::string& spec, const LearnOptions& opt) {
  if (opt.iterations < 0 || opt.iterations > 10000)
    throw std::invalid_argument(
        fmt::format("--learn {} is not allowed (0 to 10000 iterations)", opt.iterations));
  if (opt.iterations == 0 && !opt.start)
    throw std::invalid_argument("--learn 0 plays a table: give it with --load FILE");
  if (opt.settle_periods < 0 || opt.settle_periods > 100)
    throw std::invalid_argument(
        fmt::format("settle periods {} is not allowed (0 to 100)", opt.settle_periods));
  const PeriodicPlan plan = periodic_plan(spec, config.rate_hz);
  if (plan.trajectory.axis_count() != 1)
    throw std::invalid_argument(fmt::format(
        "--trajectory '{}': simulate --learn drives one axis (a triangle or a sine)", spec));

  LearnResult r;
  r.axis = axis_name;
  r.spec = spec;
  r.rate_hz = config.rate_hz;
  r.config_name = config.name;
  r.freq_hz_requested = plan.freq_hz_requested;
  r.period_samples = plan.period_samples;
  r.trajectory = plan.trajectory;
  const auto n = static_cast<std::size_t>(plan.period_samples);
  if (!plan.note.empty()) r.notes.push_back(plan.note);

  Config gated = config;
  std::vector<std::string> warnings;
  const std::unique_ptr<hal::Backend> backend = make_backend(gated, &warnings);
  const AxisConfig* ac =
      gated.find_axis(axis_name);  // null: the core's axis_index() below names the axes
  for (const std::string& w : warnings) r.notes.push_back("warning: " + w);

  LearningParams params;
  if (ac != nullptr && opt.iterations > 0) {
    params = learning_params(config, *ac, opt.cutoff_hz, opt.gain, "--cutoff-hz F");
    r.cutoff_hz = params.cutoff_hz;
    r.gain = params.gain;
  }
  if (opt.start)
    check_feedforward_file(*opt.start, opt.start_source, axis_name, config.rate_hz, r.trajectory,
                           n);

  backend->open();
  LoopCore::Options lo;
  lo.start_running = true;
  LoopCore core(loop_setup(gated), *backend, lo);
  const std::size_t ax = core.axis_index(axis_name);
  ac = &gated.axes[ax];
  const controllers::OutputLimits lim = ac->output;
  r.units = axis_units(*ac, *backend);

  const AxisLearningLaw axis_law =
      opt.iterations > 0
          ? design_axis_learning(*ac, config.period_s(), r.period_samples, params, opt.model,
                                 opt.model_source)
          : AxisLearningLaw{playback_law(config.period_s(), r.period_samples), {}, {}, {}};
  if (opt.iterations > 0) {
    r.convergence = axis_law.convergence;
    r.model_source = axis_law.model_source;
    r.check_source = axis_law.check_source;
  }
  id::LearningRun run(
      axis_law.law, opt.iterations, lim.min, lim.max,
      opt.start ? opt.start->table : std::vector<double>{},
      opt.keep_learning ? id::LearningMode::kContinuous : id::LearningMode::kUntilConverged);

  // The tables the loop may still use: owned here until the record shows neither id (the
  // ownership rule of feedforward.hpp).
  struct Owned {
    std::uint64_t id;
    std::vector<double> u;
  };
  std::list<Owned> owned;
  std::uint64_t next_id = 1;
  const auto hand_over = [&](const std::vector<double>& u) {
    owned.push_back({next_id++, u});
    const Owned& o = owned.back();
    Command c;
    c.kind = Command::Kind::kSetFeedforward;
    c.axis = static_cast<std::uint8_t>(ax);
    c.id = o.id;
    c.feedforward = {o.u.data(), static_cast<std::uint32_t>(o.u.size()), o.id};
    const std::uint64_t ignored = core.counters().commands_ignored;
    core.apply(c);
    if (core.counters().commands_ignored != ignored)
      throw std::logic_error("the loop refused a feedforward table of its own trajectory's period");
    return o.id;
  };
  const auto release = [&] {
    const AxisRecord& a = core.last().axes[ax];
    owned.remove_if([&](const Owned& o) {
      return o.id != a.feedforward_active_id && o.id != a.feedforward_pending_id;
    });
  };

  Command start;
  start.kind = Command::Kind::kTrajectory;
  start.axis = static_cast<std::uint8_t>(ax);
  start.trajectory = r.trajectory;
  core.apply(start);
  std::uint64_t trajectory_cycle = 0;
  // Runs `periods` whole periods; the error of the last one, or nothing after a trip.
  const auto trial = [&](int periods,
                         std::uint64_t table_id) -> std::optional<std::vector<double>> {
    std::vector<double> e(n);
    const auto total = static_cast<std::uint64_t>(periods) * n;
    for (std::uint64_t c = 0; c < total; ++c) {
      core.step();
      ++r.cycles;
      const AxisRecord& a = core.last().axes[ax];
      const std::size_t k = trajectory_cycle++ % n;
      if (core.state(ax) == AxisState::kFault) {
        r.trips.push_back(offline_trip(core, ax, r.cycles - 1, axis_units(*ac, *backend)));
        return std::nullopt;
      }
      if (c + n >= total) {
        // The measured period: played whole by this table, sample for sample.
        if (a.feedforward_active_id != table_id || (table_id != 0 && a.feedforward_index != k))
          throw std::logic_error("the measured period was not played by its table");
        e[k] = a.sample.error;
      }
    }
    release();
    return e;
  };

  // Trial 0 also runs the start transient out; every later one settles after its swap.
  for (int periods = opt.settle_periods + 2;; periods = opt.settle_periods + 1) {
    const std::uint64_t table_id = run.trial().empty() ? 0 : hand_over(run.trial());
    const std::optional<std::vector<double>> e = trial(periods, table_id);
    if (!e) {
      run.trip();
      break;
    }
    const int j = run.trial_iteration();
    const bool more = run.observe(*e);
    const LearnIteration& s = run.history().back();
    if (j > 0 && s.clipped > 0)
      r.notes.push_back(
          fmt::format("iteration {}: {} table samples clipped to the output limits [{}, {}]", j,
                      s.clipped, lim.min, lim.max));
    if (!more) break;
  }
  r.iterations = run.history();
  r.best = run.kept_iteration();
  r.table = run.kept();
  r.error_start = run.error_start();
  r.error_kept = run.error_kept();
  r.stopped = learning_end_text(run);
  backend->close();
  return r;
}

json learn_json(const LearnResult& r) {
  json its = json::array();
  for (const LearnIteration& i : r.iterations)
    its.push_back({{"iteration", i.iteration},
                   {"rms_error", i.rms_error},
                   {"max_error", i.max_error},
                   {"feedforward_peak", i.feedforward_peak},
                   {"clipped", i.clipped}});
  json trips = json::array();
  for (const TripReport& t : r.trips) trips.push_back(trip_json(t));
  const LearnIteration* first = r.iterations.empty() ? nullptr : &r.iterations.front();
  const LearnIteration* kept = r.best < r.iterations.size() ? &r.iterations[r.best] : nullptr;
  return {{"axis", r.axis},
          {"trajectory", r.spec},
          {"freq_hz", r.trajectory.freq_hz()},
          {"freq_hz_requested", r.freq_hz_requested},
          {"rate_hz", r.rate_hz},
          {"period_samples", r.period_samples},
          {"law",
           {{"cutoff_hz", r.cutoff_hz},
            {"gain", r.gain},
            {"rho", r.convergence.rho},
            {"worst_hz", r.convergence.worst_hz},
            {"model", r.model_source},
            {"checked_against", r.check_source}}},
          {"start", first ? json{{"rms_error", first->rms_error},
                                 {"max_error", first->max_error},
                                 {"feedforward_peak", first->feedforward_peak}}
                          : json(nullptr)},
          {"iterations", its},
          {"kept_iteration", r.best},
          {"converged_error", kept ? json(kept->rms_error) : json(nullptr)},
          {"converged_max_error", kept ? json(kept->max_error) : json(nullptr)},
          {"feedforward_peak", peak(r.table)},
          {"stopped", r.stopped},
          {"notes", r.notes},
          {"trips", trips},
          {"cycles", r.cycles}};
}

std::vector<std::string> learn_text(const LearnResult& r) {
  std::vector<std::string> out;
  out.push_back(fmt::format(
      "learning on axis {}: {} ({} samples per period at {} Hz), Q cut-off {} Hz, gain {}, rho "
      "{:.4g}",
      r.axis, r.spec, r.period_samples, r.rate_hz, r.cutoff_hz, r.gain, r.convergence.rho));
  for (const LearnIteration& i : r.iterations)
    out.push_back(fmt::format(
        "  iteration {:3}: rms error {:.6g}, max error {:.6g}, feedforward peak {:.6g}{}",
        i.iteration, i.rms_error, i.max_error, i.feedforward_peak,
        i.clipped ? fmt::format(" ({} samples clipped)", i.clipped) : std::string()));
  out.push_back(fmt::format("  stopped: {}", r.stopped));
  for (const std::string& n : r.notes) out.push_back("  note: " + n);
  return out;
}

namespace {
std::string label(const std::string& quantity, const std::string& unit) {
  return unit.empty() ? quantity : fmt::format("{} [{}]", quantity, unit);
}
}  // namespace

void write_learning_plot(const LearnResult& r, const std::string& path, const std::string& title) {
  Figure fig;
  fig.title = title;
  fig.panel_width = 900;
  fig.panel_height = 300;
  for (const std::string& line : learn_text(r)) fig.notes.push_back(line);
  if (fig.notes.size() > 3) fig.notes.resize(1);  // the law's line; the iterations are plotted
  const std::string unit = r.units.unit;
  Panel it;
  it.title = fmt::format("axis {}: RMS error of the measured period, per iteration", r.axis);
  it.x_label = "iteration";
  it.y_label = label("RMS error", unit);
  it.log_y = true;
  it.legend = LegendPlace::kRight;
  Series rms{"RMS error", {}, {}};
  for (const LearnIteration& i : r.iterations) {
    rms.x.push_back(i.iteration);
    rms.y.push_back(i.rms_error);
  }
  it.series.push_back(rms);
  if (r.best < r.iterations.size()) {
    const LearnIteration& k = r.iterations[r.best];
    it.markers.push_back(
        {static_cast<double>(k.iteration), k.rms_error, fmt::format("kept: {:.3g}", k.rms_error)});
  }
  if (!r.iterations.empty() && r.iterations.front().rms_error > 0.0)
    it.hlines.push_back({r.iterations.front().rms_error,
                         fmt::format("iteration 0: {:.3g}", r.iterations.front().rms_error)});
  fig.panels.push_back(it);
  if (!r.error_start.empty() && r.period_samples > 0) {
    Panel e;
    e.title = fmt::format("axis {}: error over one period, before and after learning", r.axis);
    e.x_label = "time in the period [ms]";
    e.y_label = label("error", unit);
    e.legend = LegendPlace::kRight;
    const double period_ms = 1e3 * static_cast<double>(r.period_samples) / r.rate_hz;
    const auto series = [&](const std::string& label, const std::vector<double>& v) {
      Series s{label, {}, v};
      for (std::size_t j = 0; j < v.size(); ++j)
        s.x.push_back(period_ms * static_cast<double>(j) / static_cast<double>(v.size()));
      return s;
    };
    const bool from_table = !r.iterations.empty() && r.iterations.front().feedforward_peak > 0.0;
    e.series.push_back(
        series(from_table ? "iteration 0 (the loaded table)" : "feedback alone (iteration 0)",
               r.error_start));
    e.series.push_back(series(fmt::format("learned (iteration {})", r.best), r.error_kept));
    fig.panels.push_back(e);
  }
  write_svg(fig, path);
}

}  // namespace nanoloop::daemon
