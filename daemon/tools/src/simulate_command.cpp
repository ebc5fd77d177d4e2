#include "nanoloop/daemon/simulate_command.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <memory>
#include <optional>
#include <ranges>

#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/feedforward_learning.hpp"
#include "nanoloop/daemon/inversion_simulation.hpp"
#include "nanoloop/daemon/json_number.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/daemon/svg_plot.hpp"
#include "nanoloop/daemon/tracking_metrics.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nanoloop::daemon {

using nlohmann::json;

namespace {

const TripReport* trip_of(const SimulationResult& r, const std::string& axis) {
  for (const TripReport& t : r.trips)
    if (t.axis == axis) return &t;
  return nullptr;
}

// The metrics of one axis over its first n samples.
json axis_metrics(const SimulationResult& r, const AxisTrace& t, std::size_t n) {
  const std::span<const double> ts(t.t_s.data(), n), ref(t.reference.data(), n),
      y(t.measurement.data(), n);
  if (!r.trajectory.periodic()) {
    const StepMetrics s = step_metrics(ts, ref, y, t.start_reference);
    return {{"overshoot_pct", json_number(s.overshoot_pct)},
            {"settling_time_ms", json_number(s.settling_time_ms)},
            {"rms_error", s.rms_error},
            {"max_error", s.max_error},
            {"final_error", s.final_error}};
  }
  // Periodic: statistics over whole periods after the first one (the start transient).
  const double period = 1.0 / r.trajectory.freq_hz();
  // Cut short by a trip: the transient is judged on what is left.
  const double span = n < t.t_s.size() && n > 0 ? ts.back() - ts.front() : r.duration_s;
  const double transient = std::min(period, 0.5 * span);
  PeriodicMetrics p{};
  try {
    p = periodic_metrics(ts, ref, y, transient, period);
  } catch (const std::invalid_argument&) {
    p = periodic_metrics(ts, ref, y, transient);  // shorter than a period
  }
  return {{"overshoot_pct", nullptr},           {"settling_time_ms", nullptr},
          {"rms_error", p.rms_error},           {"max_error", p.max_error},
          {"final_error", final_error(ref, y)}, {"window_s", {p.window_start_s, p.window_end_s}}};
}
}  // namespace

SimulationResult simulate(const Config& config, const std::vector<std::string>& axis_names,
                          const Trajectory& trajectory, double duration_s,
                          const std::vector<double>* one_shot,
                          const std::vector<std::vector<double>>* periodic) {
  if (!(duration_s > 0.0) || !std::isfinite(duration_s))
    throw std::invalid_argument(
        fmt::format("--duration {} is not allowed (finite, > 0 s)", duration_s));
  if (axis_names.size() != trajectory.axis_count())
    throw std::invalid_argument(
        fmt::format("the {} trajectory drives {} axis(es); {} given with --axis",
                    to_string(trajectory.kind()), trajectory.axis_count(), axis_names.size()));
  Config gated = config;  // the stability gate fills each axis's verdict
  std::vector<std::string> warnings;
  const std::unique_ptr<hal::Backend> backend = make_backend(gated, &warnings);
  backend->open();
  LoopCore::Options opt;
  opt.start_running = true;  // offline: no arming sequence
  LoopCore core(loop_setup(gated), *backend, opt);
  std::vector<std::size_t> idx;
  for (const std::string& n : axis_names) idx.push_back(core.axis_index(n));

  SimulationResult r;
  r.config_name = config.name;
  r.config_file = config.file;
  r.trajectory = trajectory;
  r.duration_s = duration_s;
  r.rate_hz = config.rate_hz;
  r.warnings = std::move(warnings);
  const auto n = static_cast<std::size_t>(std::llround(duration_s * config.rate_hz));
  r.cycles = n;
  std::array<double, Trajectory::kMaxAxes> start{};
  for (std::size_t k = 0; k < idx.size(); ++k) start[k] = core.axis(idx[k]).reference();
  for (std::size_t k = 0; k < idx.size(); ++k) {
    core.axis(idx[k]).start_trajectory(trajectory, k, start);
    AxisTrace t;
    t.name = axis_names[k];
    t.start_reference = start[k];
    t.units = axis_units(config.axes[idx[k]], *backend);
    for (auto* v : {&t.t_s, &t.reference, &t.measurement, &t.error, &t.output}) v->reserve(n);
    t.sensor_status.reserve(n);
    r.axes.push_back(std::move(t));
  }
  if (one_shot != nullptr && !one_shot->empty()) {
    // Before the first cycle: the table plays from the trajectory's sample 0 (feedforward.hpp).
    Command c;
    c.kind = Command::Kind::kSetFeedforward;
    c.axis = static_cast<std::uint8_t>(idx[0]);
    c.feedforward = {one_shot->data(), static_cast<std::uint32_t>(one_shot->size()), 1, true};
    const std::uint64_t ignored = core.counters().commands_ignored;
    core.apply(c);
    if (core.counters().commands_ignored != ignored)
      throw std::invalid_argument(
          fmt::format("the loop refused the one-shot feedforward table for the {} trajectory",
                      to_string(trajectory.kind())));
  }
  for (std::size_t k = 0; periodic != nullptr && k < periodic->size() && k < idx.size(); ++k) {
    const std::vector<double>& table = (*periodic)[k];
    if (table.empty()) continue;
    Command c;  // before the first cycle: sample 0 is a period boundary (feedforward.hpp)
    c.kind = Command::Kind::kSetFeedforward;
    c.axis = static_cast<std::uint8_t>(idx[k]);
    c.feedforward = {table.data(), static_cast<std::uint32_t>(table.size()), k + 1};
    const std::uint64_t ignored = core.counters().commands_ignored;
    core.apply(c);
    if (core.counters().commands_ignored != ignored)
      throw std::invalid_argument(fmt::format(
          "the loop refused the periodic feedforward table of {} samples for axis {} (the {} "
          "trajectory's period must be that many cycles)",
          table.size(), axis_names[k], to_string(trajectory.kind())));
  }
  std::vector<bool> tripped(core.axis_count(), false);
  for (std::size_t c = 0; c < n; ++c) {
    core.step();
    const CycleRecord& rec = core.last();
    r.outputs_clamped += rec.write.outputs_clamped;
    for (std::size_t i = 0; i < core.axis_count(); ++i) {
      if (tripped[i] || core.state(i) != AxisState::kFault) continue;
      tripped[i] = true;  // latched: simulate never resets
      r.trips.push_back(offline_trip(core, i, c, axis_units(config.axes[i], *backend)));
    }
    for (std::size_t k = 0; k < idx.size(); ++k) {
      const AxisRecord& a = rec.axes[idx[k]];
      AxisTrace& t = r.axes[k];
      t.t_s.push_back(rec.t_s);
      t.reference.push_back(a.sample.reference);
      t.measurement.push_back(a.sample.measurement);
      t.error.push_back(a.sample.error);
      t.output.push_back(a.sample.output);
      t.sensor_status.push_back(static_cast<std::uint8_t>(a.sensor));
    }
  }
  backend->close();
  return r;
}

json metrics_json(const SimulationResult& r) {
  json axes = json::object();
  for (const AxisTrace& t : r.axes) {
    const TripReport* trip = trip_of(r, t.name);
    // A tripped axis is measured up to its trip: after it the loop no longer controls it.
    const std::size_t n = trip ? std::min(trip->sample + 1, t.t_s.size()) : t.t_s.size();
    json m;
    try {
      m = axis_metrics(r, t, n);
    } catch (const std::invalid_argument& e) {
      // e.g. tripped before the reference moved: nothing to measure
      m = {{"overshoot_pct", nullptr}, {"settling_time_ms", nullptr}, {"rms_error", nullptr},
           {"max_error", nullptr},     {"final_error", nullptr},      {"not_measured", e.what()}};
    }
    m["cut_short"] = trip != nullptr;
    m["trip"] = trip ? trip_json(*trip) : json(nullptr);
    if (trip) m["samples_measured"] = n;
    axes[t.name] = m;
  }
  json trips = json::array();
  for (const TripReport& t : r.trips) trips.push_back(trip_json(t));
  return {{"trajectory", std::string(to_string(r.trajectory.kind()))},
          {"duration_s", r.duration_s},
          {"rate_hz", r.rate_hz},
          {"cycles", r.cycles},
          {"outputs_clamped", r.outputs_clamped},
          {"trips", trips},
          {"axes", axes}};
}

std::string axis_metrics_text(const std::string& axis, const json& a) {
  const auto value = [&](const char* key) {
    return a.contains(key) && a[key].is_number() ? fmt::format("{:.6g}", a[key].get<double>())
                                                 : std::string("n/a");
  };
  std::string s = fmt::format("axis {}: ", axis);
  if (a.value("cut_short", false)) {
    const json& t = a["trip"];
    s += fmt::format("CUT SHORT by a trip ({} at cycle {}), measured up to it: ",
                     t["cause"].get<std::string>(), t["cycle"].get<std::uint64_t>());
  }
  s += fmt::format("rms error {}, max error {}, final error {}", value("rms_error"),
                   value("max_error"), value("final_error"));
  if (a.contains("overshoot_pct") && a["overshoot_pct"].is_number())
    s += fmt::format(", overshoot {:.2f} %, settling (2 %) {}", a["overshoot_pct"].get<double>(),
                     a["settling_time_ms"].is_null()
                         ? std::string("never")
                         : fmt::format("{:.3f} ms", a["settling_time_ms"].get<double>()));
  return s;
}

void mark_trips_from_states(SimulationResult& r,
                            const std::function<FaultCause(std::size_t axis)>& cause_of) {
  for (std::size_t i = 0; i < r.axes.size(); ++i) {
    const AxisTrace& t = r.axes[i];
    const std::optional<std::size_t> k = first_fault(t.sensor_status);
    if (!k || trip_of(r, t.name) != nullptr) continue;
    TripReport tr;
    tr.axis = t.name;
    tr.cause = cause_of(i);
    tr.t_s = t.t_s[*k];
    tr.cycle = r.rate_hz > 0 ? static_cast<std::uint64_t>(std::llround(tr.t_s * r.rate_hz)) : 0;
    tr.into_move_s = tr.t_s - t.t_s.front();
    tr.sample = *k;
    tr.units = t.units;
    r.trips.push_back(std::move(tr));
  }
}

std::vector<std::string> trip_lines(const SimulationResult& r) {
  std::vector<std::string> out;
  for (const TripReport& t : r.trips) out.push_back(trip_text(t));
  return out;
}

std::vector<std::string> csv_legend(const std::string& status_column) {
  std::vector<std::string> out = {
      "*_error = *_reference - the measurement the loop used (the last good sample while the "
      "sensor is not ok)"};
  if (status_column == "state")
    out.push_back(fmt::format("*_state: axis state, 0 {}, 1 {}, 2 {}, 3 {}",
                              to_string(AxisState::kDisabled), to_string(AxisState::kArmed),
                              to_string(AxisState::kRunning), to_string(AxisState::kFault)));
  else
    out.push_back(fmt::format(
        "*_sensor: sensor status, 0 {}, 1 {}, 2 {}, 3 {}", hal::to_string(hal::SampleStatus::kOk),
        hal::to_string(hal::SampleStatus::kStale), hal::to_string(hal::SampleStatus::kOutOfRange),
        hal::to_string(hal::SampleStatus::kFault)));
  return out;
}

void write_csv(const SimulationResult& r, const std::string& path) {
  const bool to_stdout = path == "-";
  std::FILE* f = to_stdout ? stdout : std::fopen(path.c_str(), "w");
  if (f == nullptr)
    throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
  // Names first: numpy's genfromtxt(names=True) takes them from the first line (a '#' before them
  // would make it read the comment as names), pandas' read_csv(comment='#') too; '_' rather than
  // '.' because genfromtxt drops '.' from names.
  std::string header = "t_s";
  for (const AxisTrace& t : r.axes)
    header += fmt::format(",{0}_reference,{0}_measurement,{0}_error,{0}_output,{0}_{1}", t.name,
                          r.status_column);
  std::fprintf(f, "%s\n", header.c_str());
  std::fprintf(f, "# %s: config '%s'%s, %s trajectory, %.17g Hz, %llu cycles\n", r.source.c_str(),
               r.config_name.c_str(),
               r.config_file.empty() ? "" : fmt::format(" ({})", r.config_file).c_str(),
               std::string(to_string(r.trajectory.kind())).c_str(), r.rate_hz,
               static_cast<unsigned long long>(r.cycles));
  const double t0 = r.axes.empty() || r.axes[0].t_s.empty() ? 0.0 : r.axes[0].t_s.front();
  std::fprintf(f, "# t_s: loop time [s]; the move starts at t_s = %.17g\n", t0);
  for (const AxisTrace& t : r.axes) {
    const auto unit = [](const std::string& u) { return u.empty() ? std::string("SI unit") : u; };
    std::fprintf(f, "# %s: %s_reference, %s_measurement, %s_error [%s] (%s); %s_output [%s] (%s)\n",
                 t.name.c_str(), t.name.c_str(), t.name.c_str(), t.name.c_str(),
                 unit(t.units.unit).c_str(),
                 t.units.quantity.empty() ? "position" : t.units.quantity.c_str(), t.name.c_str(),
                 unit(t.units.output_unit).c_str(),
                 t.units.output_quantity.empty() ? "actuator" : t.units.output_quantity.c_str());
  }
  for (const std::string& line : csv_legend(r.status_column))
    std::fprintf(f, "# %s\n", line.c_str());
  for (const TripReport& t : r.trips) std::fprintf(f, "# trip: %s\n", trip_text(t).c_str());
  const std::size_t n = r.axes.empty() ? 0 : r.axes[0].t_s.size();
  for (std::size_t k = 0; k < n; ++k) {
    // %.17g: the CSV holds the doubles exactly, so two runs compare bit for bit.
    std::fprintf(f, "%.17g", r.axes[0].t_s[k]);
    for (const AxisTrace& t : r.axes)
      std::fprintf(f, ",%.17g,%.17g,%.17g,%.17g,%u", t.reference[k], t.measurement[k], t.error[k],
                   t.output[k], static_cast<unsigned>(t.sensor_status[k]));
    std::fprintf(f, "\n");
  }
  if (to_stdout ? std::fflush(f) != 0 || std::ferror(f) != 0 : std::fclose(f) != 0)
    throw std::runtime_error(fmt::format(
        "cannot write {}: {}", to_stdout ? "standard output" : path, std::strerror(errno)));
}

namespace {
// "angle [rad]"; the bare quantity when the unit is unknown.
std::string quantity_label(const std::string& quantity, const std::string& unit) {
  return unit.empty() ? quantity : fmt::format("{} [{}]", quantity, unit);
}
}  // namespace

void write_simulation_plot(const SimulationResult& r, const std::string& path,
                           const std::string& title) {
  write_svg(simulation_figure(r, title), path);
}

Figure simulation_figure(const SimulationResult& r, const std::string& title) {
  Figure fig;
  fig.title = title;
  fig.panel_width = 900;
  fig.panel_height = 280;
  const json m = metrics_json(r);
  for (const AxisTrace& t : r.axes) {
    fig.notes.push_back(axis_metrics_text(t.name, m["axes"][t.name]));
    // Time since the move started: its first sample (loop time in a daemon is arbitrary).
    const double t0 = t.t_s.empty() ? 0.0 : t.t_s.front();
    std::vector<double> tms;
    for (double x : t.t_s) tms.push_back((x - t0) * 1e3);
    const std::string x_label = "time since the move started [ms]";
    const std::string q = t.units.quantity.empty() ? std::string("position") : t.units.quantity;
    Panel p;
    p.title = "axis " + t.name + ": reference and measurement";
    p.x_label = x_label;
    p.y_label = quantity_label(q, t.units.unit);
    p.series = {{"reference", tms, t.reference, "", true}, {"measurement", tms, t.measurement}};
    Panel e;
    e.title = "axis " + t.name + ": error (reference - measurement)";
    e.x_label = x_label;
    e.y_label = quantity_label("error", t.units.unit);
    e.series = {{"error", tms, t.error}};
    Panel o;
    o.title =
        "axis " + t.name + ": controller output" +
        (t.units.output_quantity.empty() ? std::string() : " (" + t.units.output_quantity + ")");
    o.x_label = x_label;
    o.y_label = quantity_label("output", t.units.output_unit);
    o.series = {{"output", tms, t.output}};
    for (const TripReport& trip : r.trips) {
      if (trip.axis != t.name || trip.sample >= tms.size()) continue;
      const VLine mark{tms[trip.sample], fmt::format("TRIP: {}", to_string(trip.cause)), false,
                       "#d62728"};
      for (Panel* panel : {&p, &e, &o}) panel->vlines.push_back(mark);
    }
    fig.panels.push_back(p);
    fig.panels.push_back(e);
    fig.panels.push_back(o);
  }
  for (const TripReport& trip : r.trips) fig.notes.push_back(trip_text(trip));
  for (Panel& panel : fig.panels) panel.legend = LegendPlace::kAuto;  // never on the data
  return fig;
}

namespace {
// simulate --learn: the learning run (feedforward_learning.hpp), its report, --save.
// The options both axes of a circle share (--learn, --keep-learning, --cutoff-hz, --learn-gain).
template <class Args>
LearnOptions shared_learn_options(const Config& cfg, const Args& a) {
  LearnOptions opt;
  opt.iterations = a.learn;
  if (a.keep_learning) {
    // Repetitive control: each period's error makes the table of the next period.
    opt.keep_learning = true;
    opt.settle_periods = 0;
  }
  if (a.cutoff_hz != 0.0) opt.cutoff_hz = a.cutoff_hz;
  if (a.learn_gain != 0.0) {
    if (!(a.learn_gain > 0.0 && a.learn_gain <= 1.0))
      throw std::invalid_argument(
          fmt::format("--learn-gain {} is not allowed (0 < gain <= 1)", a.learn_gain));
    opt.gain = a.learn_gain;
  }
  if (a.cutoff_hz != 0.0 && !(a.cutoff_hz > 0.0 && a.cutoff_hz <= 0.5 * cfg.rate_hz))
    throw std::invalid_argument(
        fmt::format("--cutoff-hz {} is not allowed (0 < cutoff-hz <= {:g}, half the loop rate)",
                    a.cutoff_hz, 0.5 * cfg.rate_hz));
  return opt;
}

// A circle learns a table per axis: --save, --load and --from-model take one file per axis,
// comma-separated in --axis order (empty: none given).
std::vector<std::string> per_axis_files(const std::string& option, const std::string& value,
                                        const std::vector<std::string>& axes) {
  if (value.empty()) return std::vector<std::string>(axes.size());
  std::vector<std::string> files;
  std::size_t from = 0;
  for (std::size_t at = value.find(','); at != std::string::npos; at = value.find(',', from)) {
    files.push_back(value.substr(from, at - from));
    from = at + 1;
  }
  files.push_back(value.substr(from));
  const bool empty_part =
      std::any_of(files.begin(), files.end(), [](const std::string& f) { return f.empty(); });
  if (files.size() != axes.size() || empty_part)
    throw std::invalid_argument(
        fmt::format("{} '{}': a circle has a table and a law per axis: give one file per axis, "
                    "comma-separated in --axis order ({} {})",
                    option, value, option,
                    fmt::join(axes | std::views::transform([](const std::string& n) {
                                return fmt::format("{}.json", n);
                              }),
                              ",")));
  return files;
}

// What a learning run prints, saves (with --save), plots and exits with: one axis or a circle
// (learn_json, learn_text and write_learning_plot take both results).
template <class Args, class Result, class Save>
void report_learning(const Config& cfg, const Args& a, const Result& r, const Save& save) {
  if (a.json_out) {
    std::cout << learn_json(r).dump(2) << "\n";
  } else {
    std::cout << cfg.file << ": ";
    for (const std::string& line : learn_text(r)) std::cout << line << "\n";
  }
  if (!a.save.empty()) save();
  if (!a.plot.empty())
    write_learning_plot(r, a.plot,
                        fmt::format("nanoloop simulate --learn: {} ({})", a.trajectory, cfg.file));
  if (!r.trips.empty()) {
    for (const TripReport& t : r.trips) std::cerr << "nanoloop simulate: " << trip_text(t) << "\n";
    throw CLI::RuntimeError(kExitTripped);
  }
}

template <class Args>
void run_circle_learning(const Config& cfg, const Args& a, const std::vector<std::string>& axes) {
  const LearnOptions shared = shared_learn_options(cfg, a);
  const std::vector<std::string> models = per_axis_files("--from-model", a.from_model, axes);
  const std::vector<std::string> loads = per_axis_files("--load", a.load, axes);
  const std::vector<std::string> saves = per_axis_files("--save", a.save, axes);
  std::vector<LearnOptions> opts(axes.size(), shared);
  for (std::size_t i = 0; i < axes.size(); ++i) {
    if (!models[i].empty()) {
      opts[i].model = model_plant(read_model_file(models[i]), cfg.period_s());
      opts[i].model_source = models[i];
    }
    if (!loads[i].empty()) {
      opts[i].start = read_feedforward_file(loads[i]);
      opts[i].start_source = loads[i];
    }
  }
  const LockstepLearnResult r = learn_feedforward_lockstep(cfg, axes, a.trajectory, opts);
  report_learning(cfg, a, r, [&] {
    for (const LearnResult& x : r.axes)  // both or neither
      if (x.table.empty())
        throw std::invalid_argument(fmt::format(
            "--save {}: nothing learned to save on axis {} ({})", a.save, x.axis, x.stopped));
    for (std::size_t i = 0; i < axes.size(); ++i)
      write_feedforward_file(to_file(r.axes[i]), saves[i]);
  });
}

template <class Args>
void run_learning(const Config& cfg, const Args& a) {
  // A circle (two axes, given or the config's first two) learns both in lockstep.
  if (a.axes.size() == 2 || (a.axes.empty() && parse_trajectory(a.trajectory).axis_count() == 2)) {
    std::vector<std::string> axes = a.axes;
    for (std::size_t i = 0; i < cfg.axes.size() && axes.size() < 2; ++i)
      axes.push_back(cfg.axes[i].name);
    run_circle_learning(cfg, a, axes);
    return;
  }
  LearnOptions opt = shared_learn_options(cfg, a);
  if (!a.from_model.empty()) {
    opt.model = model_plant(read_model_file(a.from_model), cfg.period_s());
    opt.model_source = a.from_model;
  }
  if (!a.load.empty()) {
    opt.start = read_feedforward_file(a.load);
    opt.start_source = a.load;
  }
  if (a.axes.size() > 1)
    throw std::invalid_argument("--learn drives one axis, or two on a circle: give one --axis");
  const std::string axis =
      a.axes.empty() ? (cfg.axes.empty() ? std::string() : cfg.axes[0].name) : a.axes[0];
  const LearnResult r = learn_feedforward(cfg, axis, a.trajectory, opt);
  report_learning(cfg, a, r, [&] {
    if (r.table.empty())
      throw std::invalid_argument(
          fmt::format("--save {}: nothing learned to save ({})", a.save, r.stopped));
    write_feedforward_file(to_file(r), a.save);
  });
}
}  // namespace

void add_simulate_command(CLI::App& app) {
  struct Args {
    std::string config, trajectory, csv, plot;
    std::vector<std::string> axes;
    double duration = 0.0;
    bool json_out = false;
    int learn = -1;  // --learn N; -1: not learning
    std::string save, load, from_model;
    double cutoff_hz = 0.0, learn_gain = 0.0;
    bool keep_learning = false;          // --keep-learning: repetitive control, every period
    std::string feedforward = "config";  // --feedforward config|none|inversion
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "simulate", "run the configured loop offline, cycle by cycle, on its backend");
  sub->add_option("--config", args->config, "configuration file (YAML)")->required();
  sub->add_option(
         "--axis", args->axes,
         "axis to drive (two, comma-separated or repeated, for circle); default: the first")
      ->delimiter(',');
  sub->add_option("--trajectory", args->trajectory, trajectory_grammar())->required();
  sub->add_option("--duration", args->duration, "simulated time [s] (required without --learn)");
  sub->add_option("--learn", args->learn,
                  "learning feedforward: at most N iterations of the learning law on the periodic "
                  "trajectory (README "
                  "\"Learning feedforward\"); 0 plays a --load table");
  sub->add_option(
      "--save", args->save,
      "with --learn: write the learned table (JSON) with its trajectory, rate and axis (a circle: "
      "one file per axis, X.json,Y.json in --axis order)");
  sub->add_option(
      "--load", args->load,
      "with --learn: start from this table (refused for another trajectory, rate or axis; a "
      "circle: X.json,Y.json)");
  sub->add_option("--from-model", args->from_model,
                  "with --learn: L from this MODEL.json of `nanoloop identify --save` (default: "
                  "the controller's design plant; a circle: one per axis, X.json,Y.json)");
  sub->add_option("--cutoff-hz", args->cutoff_hz,
                  "with --learn: Q's cut-off (overrides the axis's feedforward.cutoff-hz)");
  sub->add_option(
      "--learn-gain", args->learn_gain,
      "with --learn: the law's gain alpha, 0 < alpha <= 1 (overrides feedforward.gain)");
  sub->add_flag("--keep-learning", args->keep_learning,
                "with --learn N: apply the law every period for N periods, never stopping when the "
                "error stops falling (repetitive control; the last table is kept)");
  sub->add_option("--feedforward", args->feedforward,
                  "config (default): as the axis's feedforward key says; none: feedback alone; "
                  "inversion: model-inversion feedforward for a smooth-step or ramp, or a table of "
                  "one period per axis for a triangle, sine or circle (README "
                  "\"Model-inversion feedforward\"), reported against feedback alone")
      ->check(CLI::IsMember({"config", "none", "inversion"}));
  sub->add_option("--csv", args->csv,
                  "write time, reference, measurement, error, output and sensor status per axis "
                  "('-': standard output)");
  sub->add_flag("--json", args->json_out, "print the metrics as JSON");
  sub->add_option("--plot", args->plot,
                  "write an SVG of reference, measurement, error and output (with --learn: the "
                  "RMS error per iteration and the error of the last period against iteration "
                  "0's)");
  sub->callback([args] {
    try {
      const Config cfg = load_config(args->config);
      if (args->learn >= 0) {
        run_learning(cfg, *args);
        return;
      }
      if (args->duration == 0.0)
        throw std::invalid_argument("--duration is required (simulated time [s])");
      const Trajectory traj = parse_trajectory(args->trajectory);
      std::vector<std::string> axes = args->axes;
      if (axes.empty()) {
        for (std::size_t i = 0; i < cfg.axes.size() && axes.size() < traj.axis_count(); ++i)
          axes.push_back(cfg.axes[i].name);
      }
      // Model-inversion feedforward (inversion_simulation.hpp): asked for, or the axis's key;
      // a periodic trajectory gets a table of one period per axis.
      const AxisConfig* first = axes.empty() ? nullptr : cfg.find_axis(axes[0]);
      const bool inversion = args->feedforward == "inversion" ||
                             (args->feedforward == "config" && first != nullptr &&
                              first->feedforward.kind == FeedforwardConfig::Kind::kInversion);
      if (!args->save.empty() || !args->load.empty() || args->learn_gain != 0.0 ||
          args->keep_learning ||
          (!inversion && (!args->from_model.empty() || args->cutoff_hz != 0.0)))
        throw std::invalid_argument(
            "--save, --load, --from-model, --cutoff-hz, --learn-gain and --keep-learning go with "
            "--learn N "
            "(--from-model and --cutoff-hz also with inversion feedforward)");
      std::optional<InversionRun> inv;
      std::optional<PeriodicInversionRun> pinv;
      if (inversion && traj.periodic()) {
        InversionOptions o;
        if (args->cutoff_hz != 0.0) o.cutoff_hz = args->cutoff_hz;
        if (!args->from_model.empty()) {
          o.model = model_plant(read_model_file(args->from_model), cfg.period_s());
          o.model_source = args->from_model;
        }
        pinv = simulate_periodic_inversion(cfg, axes, traj, args->duration, o);
      } else if (inversion) {
        if (axes.size() != 1)
          throw std::invalid_argument("inversion feedforward drives one axis: give one --axis");
        InversionOptions o;
        if (args->cutoff_hz != 0.0) o.cutoff_hz = args->cutoff_hz;
        if (!args->from_model.empty()) {
          o.model = model_plant(read_model_file(args->from_model), cfg.period_s());
          o.model_source = args->from_model;
        }
        inv = simulate_inversion(cfg, axes[0], traj, args->duration, o);
      }
      const SimulationResult r = inv    ? inv->with_feedforward
                                 : pinv ? pinv->with_feedforward
                                        : simulate(cfg, axes, traj, args->duration);
      for (const std::string& w : r.warnings)
        std::cerr << "nanoloop simulate: warning: " << w << "\n";
      json m = metrics_json(r);
      if (inv) m["feedforward"] = inversion_json(*inv);
      if (pinv) m["feedforward"] = periodic_inversion_json(*pinv);
      // --csv -: the CSV is standard output, the report goes to standard error.
      std::ostream& report = args->csv == "-" ? std::cerr : std::cout;
      if (args->json_out) {
        report << m.dump(2) << "\n";
      } else {
        report << fmt::format("{}: {} on {} for {} s ({} cycles at {} Hz)\n", cfg.file,
                              args->trajectory, fmt::join(axes, ","), r.duration_s, r.cycles,
                              r.rate_hz);
        for (const auto& [name, a] : m["axes"].items())
          report << "  " << axis_metrics_text(name, a) << "\n";
        if (inv) report << "  " << inversion_text(*inv) << "\n";
        if (pinv)
          for (const std::string& line : periodic_inversion_text(*pinv))
            report << "  " << line << "\n";
      }
      if (!args->csv.empty()) write_csv(r, args->csv);
      if (!args->plot.empty())
        write_simulation_plot(
            r, args->plot, fmt::format("nanoloop simulate: {} ({})", args->trajectory, cfg.file));
      if (!r.trips.empty()) {
        for (const std::string& line : trip_lines(r))
          std::cerr << "nanoloop simulate: " << line << "\n";
        throw CLI::RuntimeError(kExitTripped);
      }
    } catch (const CLI::Error&) {
      throw;
    } catch (const std::exception& e) {
      std::cerr << "nanoloop simulate: " << e.what() << "\n";
      throw CLI::RuntimeError(2);
    }
  });
}

}  // namespace nanoloop::daemon
