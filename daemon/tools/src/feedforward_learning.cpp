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
#include "nanoloop/daemon/loop_core.hpp"

namespace nanoloop::daemon {

using nlohmann::json;
namespace id = controllers::ident;

namespace {

constexpr const char* kFormat = "nanoloop-feedforward";
constexpr int kVersion = 1;

bool same(double a, double b, double rel) {
  return std::abs(a - b) <= rel * std::max(std::abs(a), std::abs(b));
}

Trajectory periodic_with(TrajectoryKind kind, double amplitude, double freq_hz) {
  switch (kind) {
    case TrajectoryKind::kTriangle:
      return Trajectory::triangle(amplitude, freq_hz);
    case TrajectoryKind::kSine:
      return Trajectory::sine(amplitude, freq_hz);
    default:
      break;
  }
  throw std::invalid_argument("not a one-axis periodic trajectory");
}

std::optional<TrajectoryKind> kind_from(const std::string& s) {
  for (const TrajectoryKind k : {TrajectoryKind::kTriangle, TrajectoryKind::kSine})
    if (to_string(k) == s) return k;
  return std::nullopt;
}

struct PeriodStats {
  double rms = 0.0, max = 0.0;
};
PeriodStats stats(const std::vector<double>& e) {
  PeriodStats s;
  double sum = 0.0;
  for (double v : e) {
    sum += v * v;
    s.max = std::max(s.max, std::abs(v));
  }
  s.rms = e.empty() ? 0.0 : std::sqrt(sum / static_cast<double>(e.size()));
  return s;
}
double peak(const std::vector<double>& u) {
  double p = 0.0;
  for (double v : u) p = std::max(p, std::abs(v));
  return p;
}

}  // namespace

// --- the table file ------------------------------------------------------------------------

void write_feedforward_file(const FeedforwardFile& f, const std::string& path) {
  const json j = {{"format", kFormat},
                  {"version", kVersion},
                  {"axis", f.axis},
                  {"rate_hz", f.rate_hz},
                  {"trajectory",
                   {{"kind", std::string(to_string(f.kind))},
                    {"amplitude", f.amplitude},
                    {"freq_hz", f.freq_hz}}},
                  {"spec", f.spec},
                  {"config", f.config},
                  {"period_samples", f.table.size()},
                  {"table", f.table}};
  std::ofstream out(path);
  out << j.dump(1) << "\n";
  if (!out)
    throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
}

FeedforwardFile read_feedforward_file(const std::string& path) {
  std::ifstream in(path);
  if (!in)
    throw std::invalid_argument(fmt::format("{}: cannot read: {}", path, std::strerror(errno)));
  json j;
  try {
    j = json::parse(in);
  } catch (const json::exception& e) {
    throw std::invalid_argument(fmt::format("{}: not JSON: {}", path, e.what()));
  }
  const auto bad = [&](const std::string& key, const std::string& allowed) {
    const std::string v =
        j.is_object() && j.contains(key) ? j[key].dump() : std::string("(missing)");
    return std::invalid_argument(
        fmt::format("{}: {}: {} is not allowed ({})", path, key, v, allowed));
  };
  if (!j.is_object() || !j.contains("format") || j["format"] != kFormat)
    throw bad("format", fmt::format("\"{}\": a table of `nanoloop simulate --save`", kFormat));
  if (!j.contains("version") || !j["version"].is_number_integer() ||
      j["version"].get<int>() != kVersion)
    throw bad("version", fmt::format("{}", kVersion));
  FeedforwardFile f;
  if (!j.contains("axis") || !j["axis"].is_string()) throw bad("axis", "the axis name, a string");
  f.axis = j["axis"].get<std::string>();
  if (!j.contains("rate_hz") || !j["rate_hz"].is_number() || !(j["rate_hz"].get<double>() > 0))
    throw bad("rate_hz", "the loop rate, > 0");
  f.rate_hz = j["rate_hz"].get<double>();
  const json t = j.value("trajectory", json());
  if (!t.is_object() || !t.contains("kind") || !t["kind"].is_string() ||
      !kind_from(t["kind"].get<std::string>()))
    throw bad("trajectory", "{kind: triangle|sine, amplitude, freq_hz}");
  f.kind = *kind_from(t["kind"].get<std::string>());
  if (!t.contains("amplitude") || !t["amplitude"].is_number() || !t.contains("freq_hz") ||
      !t["freq_hz"].is_number())
    throw bad("trajectory", "{kind: triangle|sine, amplitude, freq_hz}: numbers");
  f.amplitude = t["amplitude"].get<double>();
  f.freq_hz = t["freq_hz"].get<double>();
  f.spec = j.value("spec", std::string());
  f.config = j.value("config", std::string());
  if (!j.contains("table") || !j["table"].is_array() || j["table"].empty())
    throw bad("table", "a non-empty array of numbers");
  for (const json& v : j["table"]) {
    if (!v.is_number() || !std::isfinite(v.get<double>())) throw bad("table", "finite numbers");
    f.table.push_back(v.get<double>());
  }
  if (!j.contains("period_samples") || !j["period_samples"].is_number_integer() ||
      j["period_samples"].get<std::size_t>() != f.table.size())
    throw bad("period_samples", fmt::format("{}, the length of table", f.table.size()));
  return f;
}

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
  const Trajectory given = parse_trajectory(spec);
  if (!given.periodic() || given.axis_count() != 1)
    throw std::invalid_argument(fmt::format(
        "--trajectory '{}': learning needs a one-axis periodic trajectory (triangle or sine)",
        spec));

  LearnResult r;
  r.axis = axis_name;
  r.spec = spec;
  r.rate_hz = config.rate_hz;
  r.config_name = config.name;
  r.freq_hz_requested = given.freq_hz();
  const double samples = config.rate_hz / given.freq_hz();
  const long n = std::lround(samples);
  if (n < 4 || n > (1L << 22))
    throw std::invalid_argument(fmt::format(
        "--trajectory '{}': {:.6g} samples per period at {} Hz is not allowed (4 to {})", spec,
        samples, config.rate_hz, 1L << 22));
  r.period_samples = static_cast<int>(n);
  r.trajectory =
      periodic_with(given.kind(), given.amplitude(), config.rate_hz / static_cast<double>(n));
  if (!same(r.trajectory.freq_hz(), given.freq_hz(), 1e-12))
    r.notes.push_back(
        fmt::format("frequency {:.10g} Hz moved to {:.10g} Hz: {} loop cycles per period (a table "
                    "follows whole cycles)",
                    given.freq_hz(), r.trajectory.freq_hz(), n));

  Config gated = config;
  std::vector<std::string> warnings;
  const std::unique_ptr<hal::Backend> backend = make_backend(gated, &warnings);
  const AxisConfig* ac =
      gated.find_axis(axis_name);  // null: the core's axis_index() below names the axes
  for (const std::string& w : warnings) r.notes.push_back("warning: " + w);

  if (ac != nullptr && opt.iterations > 0) {
    const FeedforwardConfig& ff = ac->feedforward;
    const bool learning = ff.kind == FeedforwardConfig::Kind::kLearning;
    if (opt.cutoff_hz)
      r.cutoff_hz = *opt.cutoff_hz;
    else if (learning)
      r.cutoff_hz = ff.cutoff_hz;
    else
      throw std::invalid_argument(
          fmt::format("{}: axes.{} has no feedforward.cutoff-hz (what the learning may learn): say "
                      "feedforward: {{kind: learning, "
                      "cutoff-hz: F}} under the axis, or give --cutoff-hz F",
                      config.file, axis_name));
    r.gain = opt.gain ? *opt.gain : ff.gain;
  }
  if (opt.start) {
    const FeedforwardFile& f = *opt.start;
    const std::string& src = opt.start_source;
    if (f.axis != axis_name)
      throw std::invalid_argument(fmt::format(
          "{}: the table is for axis '{}'; this run drives axis '{}'", src, f.axis, axis_name));
    if (!same(f.rate_hz, config.rate_hz, 1e-12))
      throw std::invalid_argument(
          fmt::format("{}: the table is for a loop at {} Hz; this one runs at {} Hz", src,
                      f.rate_hz, config.rate_hz));
    if (f.kind != r.trajectory.kind() || !same(f.amplitude, r.trajectory.amplitude(), 1e-12) ||
        !same(f.freq_hz, r.trajectory.freq_hz(), 1e-9))
      throw std::invalid_argument(fmt::format(
          "{}: the table is for the trajectory {}:amplitude={},freq={} ({}); this run is "
          "{}:amplitude={},freq={}",
          src, to_string(f.kind), f.amplitude, f.freq_hz,
          f.spec.empty() ? std::string("no spec") : f.spec, to_string(r.trajectory.kind()),
          r.trajectory.amplitude(), r.trajectory.freq_hz()));
    if (f.table.size() != static_cast<std::size_t>(n))
      throw std::invalid_argument(
          fmt::format("{}: the table has {} samples; the period has {}", src, f.table.size(), n));
  }

  backend->open();
  LoopCore::Options lo;
  lo.start_running = true;
  LoopCore core(loop_setup(gated), *backend, lo);
  const std::size_t ax = core.axis_index(axis_name);
  ac = &gated.axes[ax];
  const controllers::OutputLimits lim = ac->output;

  std::optional<id::LearningLaw> law;
  if (opt.iterations > 0) {
    const controllers::TransferFunction model = opt.model ? *opt.model : ac->design.plant;
    r.model_source = opt.model ? opt.model_source
                               : fmt::format("the {} controller's design plant", ac->design.method);
    r.check_source = ac->gate_plant.source;
    const controllers::SampledLoop model_loop(model, ac->coefficients,
                                              ac->gate_plant.computation_delay_s);
    const controllers::SampledLoop check_loop(ac->gate_plant.model, ac->coefficients,
                                              ac->gate_plant.computation_delay_s);
    const id::LearningSpec ls{r.period_samples, config.period_s(), r.cutoff_hz, r.gain};
    law = id::design_learning(ls, [&](double w) { return model_loop.P(w) * model_loop.S(w); });
    r.convergence =
        id::check_convergence(*law, [&](double w) { return check_loop.P(w) * check_loop.S(w); });
    if (!r.convergence.monotonic())
      throw std::invalid_argument(
          fmt::format("learning refused on axis {}: the law does not converge monotonically: rho = "
                      "max |Q (1 - L G)| = {:.4g} >= 1 at "
                      "{:.1f} Hz (L from {}, G of {}): the model's phase there is off by more than "
                      "acos(gain / 2); lower cutoff-hz "
                      "below {:.0f} Hz or the gain",
                      axis_name, r.convergence.rho, r.convergence.worst_hz, r.model_source,
                      r.check_source, r.convergence.worst_hz));
  }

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
  const auto N = static_cast<std::size_t>(n);
  std::uint64_t trajectory_cycle = 0;
  // Runs `periods` whole periods; the error of the last one, or nothing after a trip.
  const auto trial = [&](int periods,
                         std::uint64_t table_id) -> std::optional<std::vector<double>> {
    std::vector<double> e(N);
    const auto total = static_cast<std::uint64_t>(periods) * N;
    for (std::uint64_t c = 0; c < total; ++c) {
      core.step();
      ++r.cycles;
      const AxisRecord& a = core.last().axes[ax];
      const std::size_t k = trajectory_cycle++ % N;
      if (core.state(ax) == AxisState::kFault) {
        r.trips.push_back(offline_trip(core, ax, r.cycles - 1, axis_units(*ac, *backend)));
        return std::nullopt;
      }
      if (c + N >= total) {
        // The measured period: played whole by this table, sample for sample.
        if (a.feedforward_active_id != table_id || (table_id != 0 && a.feedforward_index != k))
          throw std::logic_error("the measured period was not played by its table");
        e[k] = a.sample.error;
      }
    }
    release();
    return e;
  };

  std::vector<double> u = opt.start ? opt.start->table : std::vector<double>{};
  std::uint64_t u_id = u.empty() ? 0 : hand_over(u);
  std::optional<std::vector<double>> e =
      trial(opt.settle_periods + 2, u_id);  // the start transient too
  if (!e) {
    r.stopped = "a trip before learning started";
    backend->close();
    return r;
  }
  const PeriodStats s0 = stats(*e);
  r.iterations.push_back({0, s0.rms, s0.max, peak(u), 0});
  r.table = u;
  r.stopped = fmt::format("{} iterations done", opt.iterations);
  double last_rms = s0.rms;
  for (int j = 1; j <= opt.iterations; ++j) {
    std::vector<double> next = id::learn(*law, u, *e);
    std::size_t clipped = 0;
    for (double& v : next) {
      const double c = std::clamp(v, lim.min, lim.max);
      clipped += c != v ? 1U : 0U;
      v = c;
    }
    const std::uint64_t next_id_used = hand_over(next);
    const std::optional<std::vector<double>> ne = trial(opt.settle_periods + 1, next_id_used);
    if (!ne) {
      r.stopped = fmt::format(
          "a trip in iteration {}: learning frozen, the table of iteration {} kept", j, r.best);
      break;
    }
    const PeriodStats s = stats(*ne);
    r.iterations.push_back({j, s.rms, s.max, peak(next), clipped});
    if (clipped > 0)
      r.notes.push_back(
          fmt::format("iteration {}: {} table samples clipped to the output limits [{}, {}]", j,
                      clipped, lim.min, lim.max));
    if (s.rms > last_rms) {
      r.stopped = fmt::format(
          "the error rose in iteration {} ({:.4g} > {:.4g}): its table undone, iteration {} kept",
          j, s.rms, last_rms, r.best);
      break;
    }
    u = std::move(next);
    e = *ne;
    r.best = static_cast<std::size_t>(j);
    r.table = u;
    if (s.rms > 0.99 * last_rms) {
      r.stopped = fmt::format("the error stopped falling in iteration {} (by less than 1 %)", j);
      break;
    }
    last_rms = s.rms;
  }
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

}  // namespace nanoloop::daemon
