// The client subcommands that consume telemetry: move (trajectory + metrics), record (CSV,
// HDF5), scope (live terminal view).
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <sstream>
#include <thread>

#include "nanoloop/daemon/client/axis_info.hpp"
#include "nanoloop/daemon/client/commands.hpp"
#include "nanoloop/daemon/client/detail.hpp"
#include "nanoloop/daemon/client/h5_writer.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/dds/protocol.hpp"
#include "nanoloop/daemon/excitation.hpp"
#include "nanoloop/daemon/identify_command.hpp"
#include "nanoloop/daemon/json_number.hpp"
#include "nanoloop/daemon/tracking_metrics.hpp"
#include "nanoloop/daemon/trajectory.hpp"
#include "nanoloop/daemon/version.hpp"

namespace nanoloop::daemon::client {

using nlohmann::json;

std::optional<std::size_t> find_move_start(const TelemetryRecord& r,
                                           const std::vector<std::size_t>& axes,
                                           const std::vector<double>& start, std::size_t from,
                                           bool starts_at_start) {
  return move_start(
      r.size(), [&](std::size_t k, std::size_t i) { return r.reference(k, axes[i]); }, start, from,
      starts_at_start);
}

SimulationResult to_simulation_result(const TelemetryRecord& r,
                                      const std::vector<std::size_t>& axes,
                                      const std::vector<double>& start, std::size_t k0,
                                      double window_s, double sample_period_s,
                                      const Trajectory& trajectory, double rate_hz) {
  SimulationResult res;
  res.trajectory = trajectory;
  res.duration_s = window_s;
  res.rate_hz = rate_hz;
  res.status_column = "state";
  std::size_t end = k0;
  // The same number of samples as `nanoloop simulate --duration window_s` (without losses).
  while (end < r.size() && r.t_s(end) - r.t_s(k0) < window_s - 0.5 * sample_period_s) ++end;
  res.cycles = end - k0;
  for (std::size_t i = 0; i < axes.size(); ++i) {
    AxisTrace t;
    t.name = r.axis_names()[axes[i]];
    t.start_reference = start[i];
    for (std::size_t k = k0; k < end; ++k) {
      t.t_s.push_back(r.t_s(k));
      t.reference.push_back(r.reference(k, axes[i]));
      t.measurement.push_back(r.measurement(k, axes[i]));
      t.error.push_back(r.error(k, axes[i]));
      t.output.push_back(r.output(k, axes[i]));
      t.sensor_status.push_back(r.state(k, axes[i]));  // the CSV's last column: the axis state here
    }
    res.axes.push_back(std::move(t));
  }
  return res;
}

namespace detail {

namespace {

Clock::duration seconds(double s) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

// Telemetry's sample period: seq counts published samples, t the loop's time.
double sample_period(const TelemetryRecord& r, double rate_hz) {
  if (r.size() >= 2 && r.seq(r.size() - 1) > r.seq(0))
    return (r.t_s(r.size() - 1) - r.t_s(0)) / static_cast<double>(r.seq(r.size() - 1) - r.seq(0));
  return rate_hz > 0 ? 1.0 / rate_hz : 0.0;
}

std::string no_telemetry(const Session& s, const TelemetryRecorder& rec) {
  return fmt::format(
      "no telemetry from daemon '{}' on domain {} within {:g} s{}", s.daemon(), s.endpoint().domain,
      s.endpoint().timeout_s,
      rec.mismatched_batches() > 0 ? " (batches with an unexpected axis layout)" : "");
}

std::size_t axis_in(const TelemetryRecord& r, const Session& s, const std::string& name) {
  const auto i = r.axis_index(name);
  if (!i)
    throw ClientError(kExitUsage,
                      fmt::format("daemon '{}' has no axis '{}' in its telemetry (axes: {})",
                                  s.daemon(), name, fmt::join(r.axis_names(), ", ")));
  return *i;
}

Endpoint telemetry_endpoint(const Common& c) {
  Endpoint e = endpoint(c);
  e.telemetry = true;
  return e;
}

// The telemetry side of move, record and scope: one Session opened for telemetry, the daemon
// found (its Status as it was then), Ctrl-C caught, and the recorder running with a first sample
// in (ClientError kExitNoReply otherwise), all within --timeout.
class TelemetrySession {
 public:
  explicit TelemetrySession(const Common& c) : session_(telemetry_endpoint(c)) {
    const Clock::time_point until = session_.deadline();
    status_ = session_.wait_for_daemon(until);
    dt_ = status_.rate_hz > 0 ? 1.0 / status_.rate_hz : 0.0;
    install_interrupt_handler();
    recorder_ = std::make_unique<TelemetryRecorder>(session_, session_.daemon());
    if (!recorder_->wait_first(until)) throw ClientError(kExitNoReply, no_telemetry());
  }

  [[nodiscard]] Session& session() noexcept { return session_; }
  [[nodiscard]] TelemetryRecorder& recorder() noexcept { return *recorder_; }
  /// The daemon's Status when the session opened.
  [[nodiscard]] const DaemonStatus& status() const noexcept { return status_; }
  [[nodiscard]] double rate_hz() const noexcept { return status_.rate_hz; }
  /// The telemetry's sample period, from what collect() gathered (1/rate before).
  [[nodiscard]] double sample_period_s() const noexcept { return dt_; }
  [[nodiscard]] std::string no_telemetry() const {
    return detail::no_telemetry(session_, *recorder_);
  }

  enum class End { kDone, kInterrupted, kStalled };
  /// Appends what arrives to `all`, every `poll`, until done(all) (kDone), Ctrl-C
  /// (kInterrupted) or no telemetry for --timeout (kStalled). done may throw.
  template <class Done>
  End collect(TelemetryRecord& all, Done&& done, Clock::duration poll) {
    const auto stall = seconds(session_.endpoint().timeout_s);
    Clock::time_point last_data = Clock::now();
    for (;;) {
      TelemetryRecord more = recorder_->drain();
      if (!more.empty()) last_data = Clock::now();
      all.append(std::move(more));
      dt_ = sample_period(all, status_.rate_hz);
      if (done(all)) return End::kDone;
      if (interrupted()) return End::kInterrupted;
      if (Clock::now() - last_data > stall) return End::kStalled;
      std::this_thread::sleep_for(poll);
    }
  }

 private:
  Session session_;
  DaemonStatus status_;
  double dt_ = 0.0;
  std::unique_ptr<TelemetryRecorder> recorder_;
};

// The axis's quantities and units as its daemon's Status names them.
AxisUnits units_of(const DaemonStatus& d, const std::string& axis) {
  AxisUnits u;
  if (const AxisStatus* a = d.find_axis(axis)) {
    u.quantity = a->sensor.empty() ? std::string() : channel_quantity(a->sensor);
    u.unit = a->sensor_unit;
    u.output_quantity = a->actuator.empty() ? std::string() : channel_quantity(a->actuator);
    u.output_unit = a->actuator_unit;
  }
  return u;
}

void print_metrics_text(std::ostream& out, const json& m, const std::string& daemon,
                        const std::string& axes, const std::string& spec) {
  out << fmt::format("{}: {} on {} measured over {} s ({} samples at {} Hz, {} lost)\n", daemon,
                     spec, axes, m["duration_s"].get<double>(), m["samples"].get<std::uint64_t>(),
                     m["rate_hz"].get<double>(), m["lost_samples"].get<std::uint64_t>());
  for (const auto& [name, a] : m["axes"].items()) out << "  " << axis_metrics_text(name, a) << "\n";
}

void add_move_command(CLI::App& app) {
  struct Args {
    Common c;
    std::string axes, spec, trajectory, csv, plot;
    double settle_s = 0.1;
    double for_s = 0.0;
    bool keep_running = false;
    bool learn = false;
    int iterations = dds::kDefaultLearningIterations;
    double cutoff_hz = 0.0, learn_gain = 0.0;
    std::string from_model;
    bool keep_learning = false;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "move",
      "run a trajectory in the daemon's loop and print its metrics, as `nanoloop simulate` does");
  sub->add_option("axis", a->axes, "the axis, or x,y for a circle")->required();
  sub->add_option("spec", a->spec, trajectory_grammar());
  sub->add_option("--trajectory", a->trajectory, "the trajectory (instead of SPEC)");
  sub->add_flag("--learn", a->learn,
                "learn a feedforward table for this periodic trajectory on the daemon and follow "
                "it (README \"Learning feedforward\"); Ctrl-C stops learning and the move");
  sub->add_option("--iterations", a->iterations,
                  "with --learn: at most this many iterations (0 plays a table the daemon kept)")
      ->capture_default_str()
      ->check(CLI::Range(0, dds::kMaxLearningIterations));
  sub->add_option("--cutoff-hz", a->cutoff_hz,
                  "with --learn: Q's cut-off (overrides the axis's feedforward.cutoff-hz)");
  sub->add_option(
      "--learn-gain", a->learn_gain,
      "with --learn: the law's gain alpha, 0 < alpha <= 1 (overrides feedforward.gain)");
  sub->add_flag("--keep-learning", a->keep_learning,
                "with --learn: repetitive control, the law applied for all the iterations "
                "whatever the error does (not stopping when it stops falling)");
  sub->add_option("--from-model", a->from_model,
                  "with --learn: L from this model (MODEL.json of `nanoloop identify --save`) "
                  "instead of the axis's controller's design plant; a circle: X.json,Y.json, one "
                  "per axis in the order of AXIS");
  sub->add_option("--settle", a->settle_s,
                  "step-like moves: measure this long after the reference stops moving [s]")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  sub->add_option(
         "--for", a->for_s,
         "periodic moves: measure this long [s] (default: 6 periods), then stop the trajectory")
      ->check(CLI::PositiveNumber);
  sub->add_flag("--keep-running", a->keep_running,
                "periodic moves: leave the trajectory running after --for");
  sub->add_option(
      "--csv", a->csv,
      "write the move's samples (as `nanoloop simulate --csv`; last column: axis state; '-': "
      "standard output)");
  sub->add_option("--plot", a->plot, "write an SVG of reference, measurement, error and output");
  add_common(sub, a->c);
  sub->callback([a] {
    run("move", [&] {
      if (!a->trajectory.empty() && !a->spec.empty())
        throw ClientError(kExitUsage, "move: give the trajectory once (SPEC or --trajectory)");
      if (!a->trajectory.empty()) a->spec = a->trajectory;
      if (a->spec.empty())
        throw ClientError(kExitUsage, "move: no trajectory given (SPEC or --trajectory SPEC)");
      if (a->learn) {
        if (!a->csv.empty())
          throw ClientError(kExitUsage, "move --learn: --csv is not for learning (--plot is)");
        LearnMove m{a->axes, a->spec,         a->iterations, std::nullopt,    std::nullopt,
                    a->plot, a->keep_running, a->from_model, a->keep_learning};
        if (a->cutoff_hz != 0.0) m.cutoff_hz = a->cutoff_hz;
        if (a->learn_gain != 0.0) m.gain = a->learn_gain;
        run_learning_move(a->c, m);
        return;
      }
      if (a->iterations != dds::kDefaultLearningIterations || a->cutoff_hz != 0.0 ||
          a->learn_gain != 0.0 || !a->from_model.empty() || a->keep_learning)
        throw ClientError(kExitUsage,
                          "move: --iterations, --cutoff-hz, --learn-gain, --from-model and "
                          "--keep-learning go with --learn");
      TelemetrySession ts(a->c);
      Session& s = ts.session();
      std::mutex session_mu;  // this command's one thread: nothing to share
      const MoveOutcome o = run_move(
          s, session_mu, ts.recorder(), ts.rate_hz(),
          {a->axes, a->spec, a->settle_s, a->for_s, a->keep_running},
          [&](const Reply& r) {
            if (!a->c.json)
              std::cout << fmt::format("{}: {}\n", s.daemon(), r.message.empty() ? "ok" : r.message)
                        << std::flush;  // a script (or a test) waits for this line
          },
          [] { return interrupted(); });
      if (o.reply.code != 0)
        throw ClientError(kExitRejected,
                          fmt::format("daemon '{}' rejected move {} {} ({}): {}", s.daemon(),
                                      a->axes, a->spec, code_name(o.reply.code), o.reply.message));
      const SimulationResult& res = o.result;
      std::ostream& report = a->csv == "-" ? std::cerr : std::cout;  // --csv -: the CSV is stdout
      if (a->c.json)
        report << o.metrics.dump(2) << "\n";
      else
        print_metrics_text(report, o.metrics, s.daemon(), a->axes, a->spec);
      if (!a->csv.empty()) write_csv(res, a->csv);
      if (!a->plot.empty())
        write_simulation_plot(res, a->plot,
                              fmt::format("nanoloop move: {} on daemon {}", a->spec, s.daemon()));
      if (o.lost > 0)
        std::cerr << fmt::format("nanoloop move: {} telemetry samples lost in the window\n",
                                 o.lost);
      if (!res.trips.empty())
        throw ClientError(kExitTripped, fmt::format("{}", fmt::join(trip_lines(res), "; ")));
      if (o.short_record)
        throw ClientError(kExitIncomplete,
                          fmt::format("telemetry covered {:.4g} s of the {:.4g} s window",
                                      o.covered_s, o.window_s));
    });
  });
}

void add_record_command(CLI::App& app) {
  struct Args {
    Common c;
    double duration_s = 0.0;
    std::string csv, h5, config;
    std::vector<std::string> axes;
    bool fail_on_loss = false;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "record", "write the daemon's telemetry to CSV and/or HDF5 and count lost samples");
  sub->add_option("--duration", a->duration_s, "loop time to record [s]")
      ->required()
      ->check(CLI::PositiveNumber);
  sub->add_option(
      "--csv", a->csv,
      "output file: seq, t_s, then per axis reference, measurement, error, output, state "
      "('-': standard output, the summary then goes to standard error)");
  sub->add_option("--h5", a->h5,
                  "HDF5 file: a group per axis (t, due_ns, reference, measurement, error, output, "
                  "state) with units, the daemon, its rate and nanoloop's version as attributes; "
                  "with --csv both get the same samples");
  sub->add_option("--config", a->config,
                  "the daemon's config file, stored in the HDF5 file (the daemon does not publish "
                  "it); its name and rate must be the daemon's")
      ->check(CLI::ExistingFile);
  sub->add_option("--axis", a->axes, "axes to write (comma-separated or repeated); default all")
      ->delimiter(',');
  sub->add_flag("--fail-on-loss", a->fail_on_loss, "exit 4 if any sample was lost");
  add_common(sub, a->c);
  sub->callback([a] {
    run("record", [&] {
      if (a->csv.empty() && a->h5.empty())
        throw ClientError(kExitUsage, "record: say where to write: --csv FILE and/or --h5 FILE");
      if (a->h5 == "-")
        throw ClientError(kExitUsage, "record: --h5 '-' is not allowed (HDF5 needs a file)");
      if (!a->config.empty() && a->h5.empty())
        throw ClientError(kExitUsage,
                          "record: --config is stored in the HDF5 file: give --h5 FILE");
      // --config is checked before anything is recorded: a wrong file stops here.
      std::string config_yaml;
      std::optional<Config> cfg;
      if (!a->config.empty()) {
        cfg = load_config(a->config);
        std::ifstream f(a->config);
        std::stringstream text;
        text << f.rdbuf();
        config_yaml = text.str();
      }
      TelemetrySession ts(a->c);
      Session& s = ts.session();
      TelemetryRecorder& rec = ts.recorder();
      const DaemonStatus& d0 = ts.status();
      AxisInfoCache infos(s.participant());  // transient-local: each axis's current one arrives
      if (cfg && (cfg->name != s.daemon() || cfg->rate_hz != d0.rate_hz))
        throw ClientError(
            kExitUsage,
            fmt::format("record: --config {} is daemon '{}' at {:g} Hz, but the daemon recorded is "
                        "'{}' at {:g} Hz: give the file the daemon was started with",
                        a->config, cfg->name, cfg->rate_hz, s.daemon(), d0.rate_hz));
      const std::uint64_t dropped_before = d0.telemetry_dropped;
      // --duration of loop time (a loop that skips missed periods runs slower than the wall
      // clock); cut short on Ctrl-C or when the telemetry stops for --timeout.
      TelemetryRecord all;
      const bool cut_short =
          ts.collect(
              all,
              [&](const TelemetryRecord& got) {
                return !got.empty() && got.t_s(got.size() - 1) - got.t_s(0) >=
                                           a->duration_s - 1.5 * ts.sample_period_s();
              },
              std::chrono::milliseconds(20)) != TelemetrySession::End::kDone;
      const double dt = ts.sample_period_s();
      rec.stop();
      std::size_t n = 0;
      while (n < all.size() && all.t_s(n) - all.t_s(0) < a->duration_s - 0.5 * dt) ++n;
      all.truncate(n);
      for (const std::string& ax : a->axes) (void)axis_in(all, s, ax);
      s.poll_status();
      const std::uint64_t dropped_after = s.daemons().at(s.daemon()).telemetry_dropped;
      const SequenceTracker seq = all.sequence();
      const double span = all.empty() ? 0.0 : all.t_s(all.size() - 1) - all.t_s(0) + dt;
      std::vector<std::string> comments = {
          fmt::format("nanoloop record: daemon '{}' (its config's name) on domain {}, {} samples "
                      "over {:.6g} s at {:.6g} Hz, {} lost in {} gap(s)",
                      s.daemon(), s.endpoint().domain, all.size(), span, dt > 0 ? 1.0 / dt : 0.0,
                      seq.lost(), seq.gaps()),
          "seq: sample number (consecutive per daemon: a gap is a lost sample); t_s: the "
          "daemon's loop time [s]"};
      for (const std::string& ax : a->axes.empty() ? all.axis_names() : a->axes) {
        const AxisUnits u = units_of(d0, ax);
        const auto unit = [](const std::string& x) {
          return x.empty() ? std::string("SI unit") : x;
        };
        comments.push_back(fmt::format(
            "{0}: {0}_reference, {0}_measurement, {0}_error [{1}] ({2}); "
            "{0}_output [{3}] ({4})",
            ax, unit(u.unit), u.quantity.empty() ? "position" : u.quantity, unit(u.output_unit),
            u.output_quantity.empty() ? "actuator" : u.output_quantity));
      }
      for (const std::string& l : csv_legend("state")) comments.push_back(l);
      if (!a->csv.empty()) write_csv(all, a->csv, a->axes, comments);
      if (!a->h5.empty()) {
        H5Metadata meta;
        meta.daemon = s.daemon();
        meta.domain = s.endpoint().domain;
        meta.rate_hz = d0.rate_hz;
        // The controller as it ran at the end (a tune or select during the record shows here).
        const std::vector<std::string> names = a->axes.empty() ? all.axis_names() : a->axes;
        if (!names.empty())
          (void)infos.wait(s.daemon(), names.front(),
                           std::min(s.deadline(), Clock::now() + std::chrono::milliseconds(500)));
        meta.axes = h5_axes(names, s.daemon(), d0, s.daemons().at(s.daemon()), &infos);
        meta.config_yaml = config_yaml;
        meta.config_file = a->config;
        meta.lost_samples = seq.lost();
        meta.gaps = seq.gaps();
        meta.daemon_telemetry_dropped = dropped_after - dropped_before;
        meta.complete = !cut_short;
        meta.version = kVersion;
        meta.revision = kGitRevision;
        write_h5(all, a->h5, meta);
      }
      std::ostream& report = a->csv == "-" ? std::cerr : std::cout;  // --csv -: the CSV is stdout
      if (a->c.json) {
        report << json{{"daemon", s.daemon()},
                       {"csv", a->csv},
                       {"h5", a->h5},
                       {"samples", all.size()},
                       {"duration_s", span},
                       {"rate_hz", dt > 0 ? 1.0 / dt : 0.0},
                       {"lost_samples", seq.lost()},
                       {"gaps", seq.gaps()},
                       {"seq_backwards", seq.backwards()},
                       {"first_seq", seq.first().value_or(0)},
                       {"last_seq", seq.last().value_or(0)},
                       {"daemon_telemetry_dropped", dropped_after - dropped_before},
                       {"max_batch_interval_s", rec.max_batch_interval_s()},
                       {"complete", !cut_short}}
                      .dump(2)
               << "\n";
      } else {
        report << fmt::format(
            "{}: {} samples over {:.6g} s ({:.6g} Hz) to {}; lost {} in {} gap(s){}; daemon "
            "dropped {} in its ring\n",
            s.daemon(), all.size(), span, dt > 0 ? 1.0 / dt : 0.0,
            fmt::format("{}", fmt::join(
                                  [&] {
                                    std::vector<std::string> to;
                                    if (!a->csv.empty())
                                      to.push_back(a->csv == "-" ? std::string("standard output")
                                                                 : a->csv);
                                    if (!a->h5.empty()) to.push_back(a->h5);
                                    return to;
                                  }(),
                                  " and ")),
            seq.lost(), seq.gaps(),
            seq.backwards() > 0 ? fmt::format(", {} out of order", seq.backwards()) : "",
            dropped_after - dropped_before);
      }
      if (cut_short)
        throw ClientError(kExitIncomplete,
                          fmt::format("recorded {:.4g} s of {:.4g} s ({})", span, a->duration_s,
                                      interrupted() ? "interrupted" : "the telemetry stopped"));
      if (a->fail_on_loss && seq.lost() > 0)
        throw ClientError(kExitIncomplete, fmt::format("{} samples lost", seq.lost()));
    });
  });
}

// A row per refresh: loop time, reference, measurement, error (means over the refresh), the
// largest |error| in it, the state, and a strip where 'r' is the reference, 'm' the measurement
// ('*' both), scaled to the range seen so far (a new scale line when it grows).
void add_scope_command(CLI::App& app) {
  struct Args {
    Common c;
    std::string axis;
    double duration_s = 0.0;
    double rows_hz = 10.0;
    int width = 50;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "scope", "live terminal view of an axis: reference, measurement, error (Ctrl-C ends)");
  sub->add_option("axis", a->axis, "axis name")->required();
  sub->add_option("--duration", a->duration_s, "stop after this many seconds (0: until Ctrl-C)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  sub->add_option("--rate", a->rows_hz, "rows per second")
      ->capture_default_str()
      ->check(CLI::Range(0.5, 100.0));
  sub->add_option("--width", a->width, "width of the strip in characters")
      ->capture_default_str()
      ->check(CLI::Range(10, 400));
  add_common(sub, a->c);
  sub->callback([a] {
    run("scope", [&] {
      TelemetrySession ts(a->c);
      Session& s = ts.session();
      TelemetryRecorder& rec = ts.recorder();
      const Clock::time_point end =
          a->duration_s > 0 ? Clock::now() + seconds(a->duration_s) : Clock::time_point::max();
      const auto row_period = seconds(1.0 / a->rows_hz);
      std::optional<std::size_t> ax;
      double lo = 0.0, hi = 0.0;
      bool scaled = false;
      std::uint64_t rows = 0;
      Clock::time_point last_data = Clock::now();
      const auto w = static_cast<std::size_t>(a->width);
      for (Clock::time_point next = Clock::now() + row_period; !interrupted() && Clock::now() < end;
           next += row_period) {
        std::this_thread::sleep_until(std::min(next, end));
        TelemetryRecord r = rec.drain();
        if (r.empty()) {
          if (Clock::now() - last_data > std::chrono::seconds(1)) {
            std::cout << fmt::format(
                             "{:>9}  (no telemetry from {} for {:.1f} s)\n", "", s.daemon(),
                             std::chrono::duration<double>(Clock::now() - last_data).count())
                      << std::flush;
          }
          continue;
        }
        last_data = Clock::now();
        if (!ax) {
          ax = axis_in(r, s, a->axis);
        }
        double ref = 0, meas = 0, err = 0, emax = 0, vmin = INFINITY, vmax = -INFINITY;
        for (std::size_t k = 0; k < r.size(); ++k) {
          ref += r.reference(k, *ax);
          meas += r.measurement(k, *ax);
          err += r.error(k, *ax);
          emax = std::max(emax, std::abs(r.error(k, *ax)));
          vmin = std::min({vmin, r.reference(k, *ax), r.measurement(k, *ax)});
          vmax = std::max({vmax, r.reference(k, *ax), r.measurement(k, *ax)});
        }
        const auto n = static_cast<double>(r.size());
        ref /= n;
        meas /= n;
        err /= n;
        if (!scaled || vmin < lo || vmax > hi) {
          const double span = std::max(
              {vmax - vmin, hi - lo, 1e-3 * std::max(std::abs(vmin), std::abs(vmax)), 1e-12});
          lo = scaled ? std::min(lo, vmin - 0.1 * span) : vmin - 0.1 * span;
          hi = scaled ? std::max(hi, vmax + 0.1 * span) : vmax + 0.1 * span;
          scaled = true;
          std::cout << fmt::format("{:>9}  {:>13}  {:>13}  {:>11}  {:>10}  {:<8} |{:<{}}{:>{}}|\n",
                                   "t [s]", "reference", "measurement", "error", "max|error|",
                                   "state", fmt::format("{:.3e}", lo), w / 2,
                                   fmt::format("{:.3e}", hi), w - w / 2);
        }
        std::string strip(w, ' ');
        const auto col = [&](double v) {
          const double f = (v - lo) / (hi - lo);
          return static_cast<std::size_t>(std::clamp(std::lround(f * static_cast<double>(w - 1)),
                                                     0L, static_cast<long>(w - 1)));
        };
        strip[col(ref)] = 'r';
        strip[col(meas)] = strip[col(meas)] == 'r' ? '*' : 'm';
        std::cout << fmt::format(
                         "{:>9.3f}  {:>+13.6e}  {:>+13.6e}  {:>+11.3e}  {:>10.3e}  {:<8} |{}|\n",
                         r.t_s(r.size() - 1), ref, meas, err, emax,
                         dds::state_name(
                             static_cast<nanoloop_msg_AxisState>(r.state(r.size() - 1, *ax))),
                         strip)
                  << std::flush;
        ++rows;
      }
      const SequenceTracker seq = rec.sequence();
      std::cout << fmt::format("scope {} on {}: {} samples, {} lost in {} gap(s)\n", a->axis,
                               s.daemon(), seq.received(), seq.lost(), seq.gaps());
    });
  });
}

// ---- identify / autotune on the daemon (the tools' DaemonRunner) ----------------------------

// The run's d as the loop plays it: the plan through an ExcitationPlayer, sample for sample.
std::vector<double> played(const ExcitationPlan& plan, ExcitationPoint point) {
  ExcitationPlayer p;
  std::vector<double> d;
  if (!p.start(plan.excitation(point, 1))) return d;
  const std::uint64_t n = plan.cycles();
  d.reserve(n);
  for (std::uint64_t k = 0; k < n; ++k) d.push_back(p.next());
  return d;
}

DaemonIdentifyRun identify_on_daemon(
    const Common& c, const std::string& verb, const std::string& axis, const std::string& spec,
    ExcitationPoint point, const std::function<IdentifyProgress(const ExcitationPlan&)>& progress) {
  TelemetrySession ts(c);
  Session& s = ts.session();
  TelemetryRecord first = ts.recorder().drain();
  const std::size_t a = axis_in(first, s, axis);
  const double rate_hz = ts.rate_hz();
  if (first.size() >= 2 && first.seq(first.size() - 1) > first.seq(0) && rate_hz > 0) {
    const double dt = sample_period(first, rate_hz);
    if (dt > 1.5 / rate_hz)
      throw ClientError(
          kExitUsage,
          fmt::format("daemon '{}' publishes every {:.0f}th cycle (dds.telemetry-decimation); "
                      "identification needs every cycle's sample (decimation 1)",
                      s.daemon(), dt * rate_hz));
  }
  // The daemon designs the run from the same spec at its rate; the client designs it too, for
  // its analysis and to place the samples (a spec it cannot parse is the daemon's to refuse).
  const std::string what = fmt::format("start-excitation {}", axis);
  const Reply r = s.command(nanoloop_msg_START_EXCITATION, axis,
                            fmt::format("{} point={}", spec, to_string(point)));
  if (r.code != 0)
    throw ClientError(kExitRejected, fmt::format("daemon '{}' rejected {} ({}): {}", s.daemon(),
                                                 what, code_name(r.code), r.message));
  std::cerr << fmt::format("nanoloop {}: {}: {}\n", verb, s.daemon(), r.message) << std::flush;
  DaemonIdentifyRun out{
      parse_excitation(spec, rate_hz), {}, fmt::format("daemon '{}'", s.daemon())};
  const ExcitationPlan& plan = out.plan;
  ExcitationCapture capture(a, played(plan, point));
  const IdentifyProgress show = progress ? progress(plan) : IdentifyProgress{};
  capture.add(first);
  const auto stall = seconds(s.endpoint().timeout_s);
  const Clock::time_point accepted = Clock::now();
  Clock::time_point last_data = accepted;
  std::uint64_t shown = 0;
  while (!capture.done()) {
    TelemetryRecord more = ts.recorder().drain();
    if (!more.empty()) last_data = Clock::now();
    capture.add(more);
    if (show && capture.samples() != shown) show(shown = capture.samples());
    if (capture.done()) break;
    if (interrupted()) {
      // Ctrl-C: the run fades out (bumpless); the axis stays RUNNING at its reference.
      const Reply stop = s.command(nanoloop_msg_STOP_EXCITATION, axis);
      if (stop.code != 0)
        std::cerr << fmt::format("nanoloop {}: stop-excitation {}: {}\n", verb, axis, stop.message);
      std::cerr << fmt::format(
          "\nnanoloop {}: interrupted: the excitation on {} was stopped ({}: {}) after {} of {} "
          "samples; nothing saved\n",
          verb, axis, s.daemon(), stop.message, capture.samples(), plan.cycles());
      throw CLI::RuntimeError(kExitInterrupted);
    }
    if (Clock::now() - last_data > stall)
      throw ClientError(kExitIncomplete, ts.no_telemetry() + " (it stopped)");
    if (!capture.started() && Clock::now() - accepted > stall + seconds(1.0))
      throw ClientError(kExitIncomplete,
                        fmt::format("daemon '{}' accepted {}, but no sample of the run arrived",
                                    s.daemon(), what));
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (show && capture.samples() != shown) show(capture.samples());
  if (capture.ambiguous())
    throw ClientError(
        kExitIncomplete,
        fmt::format("the telemetry lost the first samples of the run on {}, and which of the run's "
                    "samples came first cannot be told from the rest: run it again",
                    axis));
  s.poll_status();
  const DaemonStatus& status = s.daemons().at(s.daemon());
  IdentifyRun& run = out.run;
  run.units = units_of(status, axis);
  run.record = capture.record(rate_hz);
  run.cycles = capture.samples();
  if (capture.tripped()) {
    TripReport tr;
    tr.axis = axis;
    const AxisStatus* st = status.find_axis(axis);
    tr.cause = st != nullptr ? fault_cause_from(st->fault) : FaultCause::kNone;
    tr.t_s = capture.end_t_s();
    tr.cycle = static_cast<std::uint64_t>(std::llround(tr.t_s * rate_hz));
    tr.into_move_s = static_cast<double>(capture.samples()) / rate_hz;
    tr.sample = capture.samples();
    tr.units = run.units;
    run.trips.push_back(std::move(tr));
  } else if (capture.ended_early()) {
    throw ClientError(
        kExitIncomplete,
        fmt::format(
            "the excitation on {} ended after {} of {} samples (stopped by another client?)", axis,
            capture.samples(), plan.cycles()));
  }
  if (capture.lost() > 0)
    run.warnings.push_back(
        fmt::format("{} telemetry samples of the run were lost: the periods holding them are "
                    "left out",
                    capture.lost()));
  return out;
}

std::string select_on_daemon(const Common& c, const std::string& axis, const std::string& yaml) {
  Session s(endpoint(c));
  (void)s.wait_for_daemon(s.deadline());
  const Reply r = s.command(nanoloop_msg_SELECT_CONTROLLER, axis, yaml);
  if (r.code != 0)
    throw ClientError(kExitRejected,
                      fmt::format("daemon '{}' rejected select-controller {} ({}): {}", s.daemon(),
                                  axis, code_name(r.code), r.message));
  return fmt::format("{}: {}", s.daemon(), r.message);
}

}  // namespace

void add_daemon_options(CLI::App& sub, Common& c) {
  registered_common(c);
  sub.fallthrough();
  sub.footer(
      "Without --config: on the running daemon; before or after the verb: --daemon NAME "
      "($NANOLOOP_DAEMON), "
      "--domain N ($NANOLOOP_DOMAIN), --timeout S, --steal REASON, --security DIR "
      "($NANOLOOP_SECURITY). "
      "Ctrl-C stops the excitation (bumpless) and saves nothing (exit 130).\n");
}

void add_telemetry_commands(CLI::App& app) {
  add_move_command(app);
  add_record_command(app);
  add_scope_command(app);
}

}  // namespace detail

std::shared_ptr<const DaemonRunner> daemon_runner() {
  auto c = std::make_shared<detail::Common>();
  auto r = std::make_shared<DaemonRunner>();
  r->add_options = [c](CLI::App& sub) { detail::add_daemon_options(sub, *c); };
  r->identify = [c](const std::string& verb, const std::string& axis, const std::string& spec,
                    ExcitationPoint point,
                    const std::function<IdentifyProgress(const ExcitationPlan&)>& progress) {
    std::optional<DaemonIdentifyRun> out;
    detail::run(verb.c_str(),
                [&] { out = detail::identify_on_daemon(*c, verb, axis, spec, point, progress); });
    return std::move(*out);
  };
  r->select = [c](const std::string& verb, const std::string& axis, const std::string& yaml) {
    std::string reply;
    detail::run(verb.c_str(), [&] { reply = detail::select_on_daemon(*c, axis, yaml); });
    return reply;
  };
  return r;
}

MoveOutcome run_move(Session& s, std::mutex& session_mu, TelemetryRecorder& rec, double rate_hz,
                     const MoveRequest& m, const std::function<void(const Reply&)>& on_accepted,
                     const std::function<bool()>& stop_requested) {
  using detail::seconds;
  MoveOutcome o;
  // The daemon judges the spec (the same parser, the same message); the client needs it only to
  // know how long to measure. A spec it cannot parse is still sent, to be rejected there.
  std::optional<Trajectory> traj;
  std::string parse_error;
  try {
    traj = parse_trajectory(m.spec);
  } catch (const std::exception& e) {
    parse_error = e.what();
  }
  TelemetryRecord all = rec.drain();
  if (all.empty()) {
    if (!rec.wait_first(s.deadline()))
      throw ClientError(kExitNoReply, detail::no_telemetry(s, rec));
    all = rec.drain();
  }
  const std::size_t n_before = all.size();
  const std::string what = fmt::format("move {} {}", m.axes, m.spec);
  std::vector<std::size_t> idx;
  std::vector<double> start;
  for (const std::string& n : dds::split_axes(m.axes)) {
    const auto i = all.axis_index(n);
    if (!i) break;  // the daemon names the unknown axis in its refusal
    idx.push_back(*i);
    start.push_back(all.reference(n_before - 1, *i));
  }
  {
    std::lock_guard lock(session_mu);
    o.reply = s.trajectory(m.axes, m.spec);
  }
  if (o.reply.code != 0) return o;
  if (!traj)
    throw ClientError(kExitIncomplete,
                      fmt::format("daemon '{}' accepted {}, which this client cannot measure: {}",
                                  s.daemon(), what, parse_error));
  for (const std::string& n : dds::split_axes(m.axes)) (void)detail::axis_in(all, s, n);
  if (on_accepted) on_accepted(o.reply);
  const double window_s = traj->periodic() ? (m.for_s > 0 ? m.for_s : 6.0 / traj->freq_hz())
                                           : traj->duration_s() + m.settle_s;
  o.window_s = window_s;
  const auto stop_all = [&] {
    std::lock_guard lock(session_mu);
    for (const std::string& n : dds::split_axes(m.axes)) {
      const Reply stop = s.command(nanoloop_msg_STOP_TRAJECTORY, n);
      if (stop.code != 0)
        std::cerr << fmt::format("nanoloop move: stop-trajectory {}: {}\n", n, stop.message);
    }
  };
  // Collect until the window after the move's first cycle is covered, in loop time (a loop
  // that skips missed periods runs slower than the wall clock). Give up when the telemetry
  // stops for --timeout, or the move does not begin within that after the reply.
  const auto stall = seconds(s.endpoint().timeout_s);
  const Clock::time_point accepted = Clock::now();
  Clock::time_point last_data = accepted;
  std::optional<std::size_t> k0;
  double dt = detail::sample_period(all, rate_hz);
  bool stalled = false;
  for (;;) {
    TelemetryRecord more = rec.drain();
    if (!more.empty()) last_data = Clock::now();
    all.append(std::move(more));
    dt = detail::sample_period(all, rate_hz);
    if (!k0) k0 = find_move_start(all, idx, start, n_before, traj->kind() != TrajectoryKind::kStep);
    if (k0 && all.t_s(all.size() - 1) - all.t_s(*k0) >= window_s - 1.5 * dt) break;
    if (!k0 && Clock::now() - accepted > stall + seconds(std::min(window_s, 1.0)))
      throw ClientError(kExitIncomplete,
                        fmt::format("daemon '{}' accepted {}, but the reference of {} did not move",
                                    s.daemon(), what, m.axes));
    if (stop_requested && stop_requested()) {
      // A person's "stop": the move stops where it is (a killed client, by contrast, leaves
      // the loop's trajectory running).
      stop_all();
      throw ClientError(kExitIncomplete,
                        fmt::format("interrupted: {} stopped on daemon '{}'", what, s.daemon()));
    }
    if (Clock::now() - last_data > stall) {
      stalled = true;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  // The telemetry stopped short of the window: measured on what came, reported below.
  if (stalled && !k0)
    throw ClientError(kExitIncomplete, detail::no_telemetry(s, rec) + " (it stopped)");
  if (traj->periodic() && !m.keep_running) stop_all();
  o.result = to_simulation_result(all, idx, start, *k0, window_s, dt, *traj, rate_hz);
  SimulationResult& res = o.result;
  // A trip shows in the telemetry as the axis state FAULT; its cause is in the Status.
  DaemonStatus status;
  {
    std::lock_guard lock(session_mu);
    s.poll_status();
    status = s.daemons().at(s.daemon());
  }
  res.source = "nanoloop move";
  res.config_name = s.daemon();
  for (AxisTrace& t : res.axes) t.units = detail::units_of(status, t.name);
  mark_trips_from_states(res, [&](std::size_t i) {
    const AxisStatus* ax = status.find_axis(res.axes[i].name);
    return ax != nullptr ? fault_cause_from(ax->fault) : FaultCause::kNone;
  });
  SequenceTracker seq;
  for (std::size_t k = *k0; k < *k0 + res.cycles; ++k) seq.observe(all.seq(k));
  o.lost = seq.lost();
  json& mj = o.metrics;
  mj = metrics_json(res);
  mj.erase("outputs_clamped");
  mj["daemon"] = s.daemon();
  mj["reply"] = o.reply.message;  // e.g. that inversion feedforward is on, and its peak
  mj["samples"] = res.cycles;
  mj["lost_samples"] = seq.lost();
  mj["sample_period_s"] = json_number(dt);
  o.covered_s = res.cycles > 0 ? res.axes[0].t_s.back() - res.axes[0].t_s.front() + dt : 0.0;
  o.short_record = o.covered_s < window_s - 1.5 * dt;
  if (o.short_record) mj["covered_s"] = o.covered_s;
  return o;
}

}  // namespace nanoloop::daemon::client
