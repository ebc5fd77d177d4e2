// `nanoloop simulate --learn N` (feedforward_learning.hpp): the learning law run between the
// periods of a LoopCore run; the tables reach the loop through kSetFeedforward.
#include "nanoloop/daemon/feedforward_learning.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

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
  f.component = r.component;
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

LockstepLearnResult learn_feedforward_lockstep(const Config& config,
                                               const std::vector<std::string>& axis_names,
                                               const std::string& spec,
                                               const std::vector<LearnOptions>& opts) {
  const std::size_t m = axis_names.size();
  if (m == 0 || m > Trajectory::kMaxAxes || opts.size() != m)
    throw std::invalid_argument(fmt::format(
        "learning in lockstep: {} axes with {} sets of options (1 or 2 axes, one set each)", m,
        opts.size()));
  for (std::size_t i = 0; i < m; ++i) {
    const LearnOptions& opt = opts[i];
    if (opt.iterations < 0 || opt.iterations > 10000)
      throw std::invalid_argument(
          fmt::format("--learn {} is not allowed (0 to 10000 iterations)", opt.iterations));
    if (opt.iterations == 0 && !opt.start)
      throw std::invalid_argument(
          m == 1 ? std::string("--learn 0 plays a table: give it with --load FILE")
                 : fmt::format("--learn 0 plays a table: give one for axis {} with --load",
                               axis_names[i]));
    if (opt.settle_periods < 0 || opt.settle_periods > 100)
      throw std::invalid_argument(
          fmt::format("settle periods {} is not allowed (0 to 100)", opt.settle_periods));
    if (opt.settle_periods != opts[0].settle_periods)
      throw std::invalid_argument(fmt::format(
          "settle periods {} and {}: the axes of one trajectory settle alike (lockstep)",
          opts[0].settle_periods, opt.settle_periods));
  }
  if (m == 2 && axis_names[0] == axis_names[1])
    throw std::invalid_argument(fmt::format("--axis {},{}: a circle drives two different axes",
                                            axis_names[0], axis_names[1]));
  const PeriodicPlan plan = periodic_plan(spec, config.rate_hz);
  if (plan.trajectory.axis_count() != m)
    throw std::invalid_argument(
        plan.trajectory.axis_count() == 2
            ? fmt::format("--trajectory '{}': a circle drives two axes: give both (--axis x,y)",
                          spec)
            : fmt::format("--trajectory '{}': a {} drives one axis: give one --axis", spec,
                          to_string(plan.trajectory.kind())));

  LockstepLearnResult out;
  out.spec = spec;
  out.rate_hz = config.rate_hz;
  out.config_name = config.name;
  out.freq_hz_requested = plan.freq_hz_requested;
  out.period_samples = plan.period_samples;
  out.trajectory = plan.trajectory;
  const auto n = static_cast<std::size_t>(plan.period_samples);
  if (!plan.note.empty()) out.notes.push_back(plan.note);
  out.axes.resize(m);
  for (std::size_t i = 0; i < m; ++i) {
    LearnResult& r = out.axes[i];
    r.axis = axis_names[i];
    r.component = i;
    r.spec = spec;
    r.rate_hz = config.rate_hz;
    r.config_name = config.name;
    r.freq_hz_requested = plan.freq_hz_requested;
    r.period_samples = plan.period_samples;
    r.trajectory = plan.trajectory;
  }

  Config gated = config;
  std::vector<std::string> warnings;
  const std::unique_ptr<hal::Backend> backend = make_backend(gated, &warnings);
  for (const std::string& w : warnings) out.notes.push_back("warning: " + w);

  std::vector<LearningParams> params(m);
  for (std::size_t i = 0; i < m; ++i) {
    // Null: the core's axis_index() below names the axes.
    const AxisConfig* ac = gated.find_axis(axis_names[i]);
    if (ac != nullptr && opts[i].iterations > 0) {
      params[i] = learning_params(config, *ac, opts[i].cutoff_hz, opts[i].gain, "--cutoff-hz F");
      out.axes[i].cutoff_hz = params[i].cutoff_hz;
      out.axes[i].gain = params[i].gain;
    }
    if (opts[i].start)
      check_feedforward_file(*opts[i].start, opts[i].start_source, axis_names[i], config.rate_hz,
                             plan.trajectory, n, i);
  }

  backend->open();
  LoopCore::Options lo;
  lo.start_running = true;
  LoopCore core(loop_setup(gated), *backend, lo);
  std::vector<std::size_t> ax(m);
  std::vector<const AxisConfig*> acs(m);
  std::vector<AxisUnits> units(m);
  for (std::size_t i = 0; i < m; ++i) {
    ax[i] = core.axis_index(axis_names[i]);
    acs[i] = &gated.axes[ax[i]];
    units[i] = axis_units(*acs[i], *backend);
    out.axes[i].units = units[i];
  }

  // Every axis's law before any trial: a refusal on one runs nothing on either.
  std::vector<id::LearningRun> runs;
  runs.reserve(m);
  for (std::size_t i = 0; i < m; ++i) {
    const LearnOptions& opt = opts[i];
    LearnResult& r = out.axes[i];
    const AxisLearningLaw axis_law =
        opt.iterations > 0
            ? design_axis_learning(*acs[i], config.period_s(), r.period_samples, params[i],
                                   opt.model, opt.model_source)
            : AxisLearningLaw{playback_law(config.period_s(), r.period_samples), {}, {}, {}};
    if (opt.iterations > 0) {
      r.convergence = axis_law.convergence;
      r.model_source = axis_law.model_source;
      r.check_source = axis_law.check_source;
    }
    runs.emplace_back(
        axis_law.law, opt.iterations, acs[i]->output.min, acs[i]->output.max,
        opt.start ? opt.start->table : std::vector<double>{},
        opt.keep_learning ? id::LearningMode::kContinuous : id::LearningMode::kUntilConverged);
  }

  // The tables the loop may still use: owned here until the record shows neither id on any axis
  // (the ownership rule of feedforward.hpp).
  struct Owned {
    std::uint64_t id;
    std::vector<double> u;
  };
  std::list<Owned> owned;
  std::uint64_t next_id = 1;
  const auto hand_over = [&](std::size_t i, const std::vector<double>& u) {
    owned.push_back({next_id++, u});
    const Owned& o = owned.back();
    Command c;
    c.kind = Command::Kind::kSetFeedforward;
    c.axis = static_cast<std::uint8_t>(ax[i]);
    c.id = o.id;
    c.feedforward = {o.u.data(), static_cast<std::uint32_t>(o.u.size()), o.id};
    const std::uint64_t ignored = core.counters().commands_ignored;
    core.apply(c);
    if (core.counters().commands_ignored != ignored)
      throw std::logic_error("the loop refused a feedforward table of its own trajectory's period");
    return o.id;
  };
  const auto release = [&] {
    owned.remove_if([&](const Owned& o) {
      for (std::size_t i = 0; i < m; ++i) {
        const AxisRecord& a = core.last().axes[ax[i]];
        if (o.id == a.feedforward_active_id || o.id == a.feedforward_pending_id) return false;
      }
      return true;
    });
  };

  Command start;
  start.kind = Command::Kind::kTrajectory;
  start.axis = static_cast<std::uint8_t>(ax[0]);
  if (m == 2) start.axis2 = static_cast<std::uint8_t>(ax[1]);
  start.trajectory = plan.trajectory;
  core.apply(start);
  std::uint64_t trajectory_cycle = 0;
  // The table id each axis plays in the next trial (0: none).
  std::vector<std::uint64_t> playing(m, 0);
  using Errors = std::vector<std::vector<double>>;
  // Runs `periods` whole periods; every axis's error of the last one, or nothing after a trip.
  const auto trial = [&](int periods) -> std::optional<Errors> {
    Errors e(m, std::vector<double>(n));
    const auto total = static_cast<std::uint64_t>(periods) * n;
    for (std::uint64_t c = 0; c < total; ++c) {
      core.step();
      ++out.cycles;
      const std::size_t k = trajectory_cycle++ % n;
      bool tripped = false;
      for (std::size_t i = 0; i < m; ++i)
        if (core.state(ax[i]) == AxisState::kFault) {
          out.axes[i].trips.push_back(offline_trip(core, ax[i], out.cycles - 1, units[i]));
          tripped = true;
        }
      if (tripped) return std::nullopt;
      if (c + n >= total) {
        // The measured period: played whole by each axis's table, sample for sample.
        for (std::size_t i = 0; i < m; ++i) {
          const AxisRecord& a = core.last().axes[ax[i]];
          if (a.feedforward_active_id != playing[i] ||
              (playing[i] != 0 && a.feedforward_index != k))
            throw std::logic_error("the measured period was not played by its table");
          e[i][k] = a.sample.error;
        }
      }
    }
    release();
    return e;
  };
  // e_c[k] = |(e_x[k], e_y[k])|: the distance of the measured point from the reference point.
  const auto contour = [&](const Errors& e, int iteration) {
    ContourStats s;
    s.iteration = iteration;
    double sum = 0.0;
    for (std::size_t k = 0; k < n; ++k) {
      const double d = std::hypot(e[0][k], e[1][k]);
      sum += d * d;
      s.max_error = std::max(s.max_error, d);
    }
    s.rms_error = std::sqrt(sum / static_cast<double>(n));
    out.contour.push_back(s);
  };

  // A circle started from tables (--load) fades them in over its first period, u[k] k / N, and
  // swaps them in whole at its end, where the faded one has reached u[N - 1] ~ u[0]: a table
  // swapped in whole at once steps the output by u[0], and the circle's y starts where its table
  // is largest (the piezo: -1.07 V, 2.7 um through the static gain, near twice that as the first
  // mode rings: beyond the 5 um following-error limit).
  bool tripped = false;
  if (m == 2 && std::any_of(runs.begin(), runs.end(),
                            [](const id::LearningRun& run) { return !run.trial().empty(); })) {
    for (std::size_t i = 0; i < m; ++i) {
      const std::vector<double>& u = runs[i].trial();
      if (u.empty()) continue;
      std::vector<double> ramp(n);
      for (std::size_t k = 0; k < n; ++k)
        ramp[k] = u[k] * static_cast<double>(k) / static_cast<double>(n);
      playing[i] = hand_over(i, ramp);
    }
    if (!trial(1)) {
      tripped = true;
      for (id::LearningRun& run : runs) run.trip();
    }
  }
  // An axis whose last table was undone gets its kept table back for the trials that follow.
  std::vector<bool> hand_back(m, false);
  int iteration = 0;
  // Trial 0 also runs the start transient out; every later one settles after its swap.
  for (int periods = opts[0].settle_periods + 2; !tripped; periods = opts[0].settle_periods + 1) {
    for (std::size_t i = 0; i < m; ++i) {
      if (runs[i].running()) {
        playing[i] = runs[i].trial().empty() ? 0 : hand_over(i, runs[i].trial());
      } else if (hand_back[i]) {
        // Feedback alone as a table of zeros: swapped at the same boundary, no fade.
        playing[i] =
            hand_over(i, runs[i].kept().empty() ? std::vector<double>(n, 0.0) : runs[i].kept());
        hand_back[i] = false;
      }
    }
    const std::optional<Errors> e = trial(periods);
    if (!e) {
      tripped = true;
      for (id::LearningRun& run : runs) run.trip();
      break;
    }
    if (m == 2) contour(*e, iteration);
    bool any = false;
    for (std::size_t i = 0; i < m; ++i) {
      if (!runs[i].running()) continue;
      const int j = runs[i].trial_iteration();
      const bool more = runs[i].observe((*e)[i]);
      const LearnIteration& s = runs[i].history().back();
      if (j > 0 && s.clipped > 0)
        out.axes[i].notes.push_back(
            fmt::format("iteration {}: {} table samples clipped to the output limits [{}, {}]", j,
                        s.clipped, acs[i]->output.min, acs[i]->output.max));
      if (!more && runs[i].end() == id::LearningEnd::kRose) hand_back[i] = true;
      any = any || more;
    }
    const bool all_kept =
        std::none_of(hand_back.begin(), hand_back.end(), [](bool b) { return b; });
    if (m == 2 && all_kept) out.contour_kept = out.contour.size() - 1;
    ++iteration;
    if (any) continue;
    if (m == 2 && !all_kept) continue;  // one more trial: every axis's kept table, measured
    break;
  }
  if (tripped) out.contour_kept.reset();

  std::string tripped_axes;
  for (std::size_t i = 0; i < m; ++i)
    if (!out.axes[i].trips.empty())
      tripped_axes += (tripped_axes.empty() ? "" : ", ") + axis_names[i];
  for (std::size_t i = 0; i < m; ++i) {
    LearnResult& r = out.axes[i];
    r.iterations = runs[i].history();
    r.best = runs[i].kept_iteration();
    r.table = runs[i].kept();
    r.error_start = runs[i].error_start();
    r.error_kept = runs[i].error_kept();
    r.stopped = learning_end_text(runs[i]);
    if (m > 1 && runs[i].end() == id::LearningEnd::kTripped && r.trips.empty())
      r.stopped += fmt::format(" (axis {} tripped: the circle is broken)", tripped_axes);
    r.cycles = out.cycles;
    for (const TripReport& t : r.trips) out.trips.push_back(t);
  }
  if (m == 1) {
    out.stopped = out.axes[0].stopped;
  } else if (tripped) {
    out.stopped = fmt::format(
        "a trip on axis {} in iteration {}: learning frozen on every axis, their kept tables "
        "kept",
        tripped_axes, iteration);
  } else {
    std::vector<std::string> parts;
    for (std::size_t i = 0; i < m; ++i)
      parts.push_back(fmt::format("{}: {}", axis_names[i], out.axes[i].stopped));
    out.stopped = fmt::format("every axis ended ({})", fmt::join(parts, "; "));
  }
  backend->close();
  return out;
}

LearnResult learn_feedforward(const Config& config, const std::string& axis_name,
                              const std::string& spec, const LearnOptions& opt) {
  LockstepLearnResult l = learn_feedforward_lockstep(config, {axis_name}, spec, {opt});
  LearnResult r = std::move(l.axes[0]);
  // The run's own notes (frequency moved, backend warnings) first, as they happened.
  l.notes.insert(l.notes.end(), r.notes.begin(), r.notes.end());
  r.notes = std::move(l.notes);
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

json learn_json(const LockstepLearnResult& r) {
  json axes = json::object();
  for (const LearnResult& a : r.axes) {
    json j = learn_json(a);
    j["component"] = a.component;
    axes[a.axis] = j;
  }
  json its = json::array();
  for (const ContourStats& c : r.contour)
    its.push_back(
        {{"iteration", c.iteration}, {"rms_error", c.rms_error}, {"max_error", c.max_error}});
  const ContourStats* kept = r.contour_kept ? &r.contour[*r.contour_kept] : nullptr;
  json contour = {
      {"definition",
       "distance of the measured point from the reference point, |(e_x, e_y)| per sample"},
      {"iterations", its},
      {"start", r.contour.empty() ? json(nullptr)
                                  : json{{"rms_error", r.contour.front().rms_error},
                                         {"max_error", r.contour.front().max_error}}},
      {"kept_iteration", kept ? json(kept->iteration) : json(nullptr)},
      {"converged_error", kept ? json(kept->rms_error) : json(nullptr)},
      {"converged_max_error", kept ? json(kept->max_error) : json(nullptr)}};
  json trips = json::array();
  for (const TripReport& t : r.trips) trips.push_back(trip_json(t));
  return {{"trajectory", r.spec},
          {"freq_hz", r.trajectory.freq_hz()},
          {"freq_hz_requested", r.freq_hz_requested},
          {"rate_hz", r.rate_hz},
          {"period_samples", r.period_samples},
          {"axes", axes},
          {"contour", contour},
          {"stopped", r.stopped},
          {"notes", r.notes},
          {"trips", trips},
          {"cycles", r.cycles}};
}

std::vector<std::string> learn_text(const LockstepLearnResult& r) {
  std::vector<std::string> out;
  std::vector<std::string> names;
  for (const LearnResult& a : r.axes) names.push_back(a.axis);
  out.push_back(fmt::format("learning on axes {} in lockstep: {} ({} samples per period at {} Hz)",
                            fmt::join(names, ", "), r.spec, r.period_samples, r.rate_hz));
  for (const LearnResult& a : r.axes)
    for (const std::string& line : learn_text(a)) out.push_back("  " + line);
  out.push_back(
      "  contour error (the distance of the measured point from the reference point), per "
      "iteration:");
  for (const ContourStats& c : r.contour)
    out.push_back(fmt::format("    iteration {:3}: rms error {:.6g}, max error {:.6g}", c.iteration,
                              c.rms_error, c.max_error));
  if (r.contour_kept && !r.contour.empty()) {
    const ContourStats& k = r.contour[*r.contour_kept];
    out.push_back(fmt::format(
        "    converged contour error {:.6g}, max {:.6g} (iteration {}: every axis's kept table; "
        "iteration 0: {:.6g})",
        k.rms_error, k.max_error, k.iteration, r.contour.front().rms_error));
  }
  out.push_back(fmt::format("  stopped: {}", r.stopped));
  for (const std::string& n : r.notes) out.push_back("  note: " + n);
  return out;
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

namespace {

// The error over one period before learning (iteration 0) and with the kept table.
std::optional<Panel> period_panel(const LearnResult& r) {
  if (r.error_start.empty() || r.period_samples <= 0) return std::nullopt;
  Panel e;
  e.title = fmt::format("axis {}: error over one period, before and after learning", r.axis);
  e.x_label = "time in the period [ms]";
  e.y_label = label("error", r.units.unit);
  e.legend = LegendPlace::kRight;
  const double period_ms = 1e3 * static_cast<double>(r.period_samples) / r.rate_hz;
  const auto series = [&](const std::string& name, const std::vector<double>& v) {
    Series s{name, {}, v};
    for (std::size_t j = 0; j < v.size(); ++j)
      s.x.push_back(period_ms * static_cast<double>(j) / static_cast<double>(v.size()));
    return s;
  };
  const bool from_table = !r.iterations.empty() && r.iterations.front().feedforward_peak > 0.0;
  e.series.push_back(
      series(from_table ? "iteration 0 (the loaded table)" : "feedback alone (iteration 0)",
             r.error_start));
  e.series.push_back(series(fmt::format("learned (iteration {})", r.best), r.error_kept));
  return e;
}

Series rms_series(const std::string& name, const std::vector<LearnIteration>& its) {
  Series s{name, {}, {}};
  for (const LearnIteration& i : its) {
    s.x.push_back(i.iteration);
    s.y.push_back(i.rms_error);
  }
  return s;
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
  it.series.push_back(rms_series("RMS error", r.iterations));
  if (r.best < r.iterations.size()) {
    const LearnIteration& k = r.iterations[r.best];
    it.markers.push_back(
        {static_cast<double>(k.iteration), k.rms_error, fmt::format("kept: {:.3g}", k.rms_error)});
  }
  if (!r.iterations.empty() && r.iterations.front().rms_error > 0.0)
    it.hlines.push_back({r.iterations.front().rms_error,
                         fmt::format("iteration 0: {:.3g}", r.iterations.front().rms_error)});
  fig.panels.push_back(it);
  if (std::optional<Panel> e = period_panel(r)) fig.panels.push_back(*e);
  write_svg(fig, path);
}

void write_learning_plot(const LockstepLearnResult& r, const std::string& path,
                         const std::string& title) {
  Figure fig;
  fig.title = title;
  fig.panel_width = 900;
  fig.panel_height = 300;
  // The run's line and each axis's law; the iterations are plotted.
  const std::vector<std::string> text = learn_text(r);
  if (!text.empty()) fig.notes.push_back(text.front());
  for (const LearnResult& a : r.axes) fig.notes.push_back("  " + learn_text(a).front());
  std::vector<std::string> names;
  for (const LearnResult& a : r.axes) names.push_back(a.axis);
  const std::string unit = r.axes.empty() ? std::string() : r.axes.front().units.unit;
  Panel it;
  it.title = fmt::format("axes {} and the contour: RMS error of the measured period, per iteration",
                         fmt::join(names, ", "));
  it.x_label = "iteration";
  it.y_label = label("RMS error", unit);
  it.log_y = true;
  it.legend = LegendPlace::kRight;
  for (const LearnResult& a : r.axes) {
    it.series.push_back(rms_series(fmt::format("axis {}", a.axis), a.iterations));
    if (a.best < a.iterations.size()) {
      const LearnIteration& k = a.iterations[a.best];
      it.markers.push_back({static_cast<double>(k.iteration), k.rms_error,
                            fmt::format("{} kept: {:.3g}", a.axis, k.rms_error)});
    }
  }
  if (!r.contour.empty()) {
    Series c{"contour |(e_x, e_y)|", {}, {}};
    for (const ContourStats& s : r.contour) {
      c.x.push_back(s.iteration);
      c.y.push_back(s.rms_error);
    }
    c.dashed = true;
    it.series.push_back(c);
    if (r.contour_kept) {
      const ContourStats& k = r.contour[*r.contour_kept];
      it.markers.push_back({static_cast<double>(k.iteration), k.rms_error,
                            fmt::format("contour kept: {:.3g}", k.rms_error)});
    }
    if (r.contour.front().rms_error > 0.0)
      it.hlines.push_back({r.contour.front().rms_error, fmt::format("contour, iteration 0: {:.3g}",
                                                                    r.contour.front().rms_error)});
  }
  fig.panels.push_back(it);
  for (const LearnResult& a : r.axes)
    if (std::optional<Panel> e = period_panel(a)) fig.panels.push_back(*e);
  for (const TripReport& t : r.trips) fig.notes.push_back(trip_text(t));
  write_svg(fig, path);
}

}  // namespace nanoloop::daemon
