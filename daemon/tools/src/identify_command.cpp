#include "nanoloop/daemon/identify_command.hpp"

#include <fmt/format.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <iostream>
#include <memory>
#include <optional>

#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/loop_core.hpp"

namespace nanoloop::daemon {

IdentifyRun run_identification(const Config& config, const std::string& axis,
                               const ExcitationPlan& plan, ExcitationPoint point,
                               const IdentifyProgress& progress, std::uint64_t every_samples,
                               double fade_s) {
  if (std::abs(plan.rate_hz - config.rate_hz) > 1e-9 * config.rate_hz)
    throw std::invalid_argument(
        fmt::format("the excitation was designed for {} Hz, the loop runs at {} Hz", plan.rate_hz,
                    config.rate_hz));
  Config gated = config;  // the stability gate fills each axis's verdict
  IdentifyRun run;
  const std::unique_ptr<hal::Backend> backend = make_backend(gated, &run.warnings);
  backend->open();
  LoopCore::Options opt;
  opt.start_running = true;  // offline: no arming sequence
  LoopCore core(loop_setup(gated), *backend, opt);
  const std::size_t i = core.axis_index(axis);
  run.units = axis_units(config.axes[i], *backend);
  const auto fade = static_cast<std::uint32_t>(std::max(1L, std::lround(fade_s * config.rate_hz)));
  Command start;
  start.kind = Command::Kind::kStartExcitation;
  start.axis = static_cast<std::uint8_t>(i);
  start.excitation = plan.excitation(point, fade);
  core.apply(start);
  if (!core.excitation_engaged(i)) {
    const controllers::OutputLimits& lim = core.axis(i).controller().coefficients().limits;
    if (point == ExcitationPoint::kOpenLoop && !(std::isfinite(lim.min) && std::isfinite(lim.max)))
      throw std::invalid_argument(
          fmt::format("axis {}: an open-loop excitation needs finite output limits "
                      "(limits.output), which this axis does not have",
                      axis));
    throw std::invalid_argument(
        fmt::format("axis {}: the loop did not take the excitation (state {})", axis,
                    to_string(core.state(i))));
  }
  const std::uint64_t n = plan.cycles();
  IdentRecord& rec = run.record;
  rec.rate_hz = config.rate_hz;
  for (auto* v : {&rec.d, &rec.u, &rec.y}) v->reserve(n);
  rec.valid.reserve(n);
  while (core.excitation_engaged(i)) {
    core.step();
    ++run.cycles;
    const AxisRecord& a = core.last().axes[i];
    if (a.excitation_active) {
      rec.d.push_back(a.sample.excitation);
      rec.u.push_back(a.sample.output);
      rec.y.push_back(a.sample.measurement);
      rec.valid.push_back(a.sensor == hal::SampleStatus::kOk ? 1U : 0U);
      if (progress && every_samples > 0 && rec.d.size() % every_samples == 0)
        progress(rec.d.size());
    }
    if (core.state(i) == AxisState::kFault) {
      run.trips.push_back(offline_trip(core, i, rec.d.size(), run.units));
      break;
    }
  }
  if (progress && (every_samples == 0 || rec.d.size() % every_samples != 0)) progress(rec.d.size());
  backend->close();
  return run;
}

IdentifyProgress progress_printer(const std::string& verb, const std::string& axis,
                                  const ExcitationPlan& plan, bool force) {
  const bool tty = isatty(STDERR_FILENO) == 1;
  if (!force && !tty) return {};
  struct State {
    std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
    std::chrono::steady_clock::time_point last = t0 - std::chrono::seconds(1);
  };
  auto st = std::make_shared<State>();
  const std::uint64_t total = plan.cycles();
  return [st, tty, total, verb, axis, plan](std::uint64_t done) {
    const auto now = std::chrono::steady_clock::now();
    // A terminal: one line rewritten 5 times a second; a log: a line a second.
    if (done < total && now - st->last < std::chrono::milliseconds(tty ? 200 : 1000)) return;
    st->last = now;
    const double wall = std::chrono::duration<double>(now - st->t0).count();
    const double left = done > 0 ? wall * static_cast<double>(total - std::min(done, total)) /
                                       static_cast<double>(done)
                                 : 0.0;
    std::cerr << fmt::format("{}nanoloop {} {}: {}, {:.1f} s left{}", tty ? "\r" : "", verb, axis,
                             plan.progress(done), left,
                             tty ? (done >= total ? "   \n" : "   ") : "\n")
              << std::flush;
  };
}

void add_identify_command(CLI::App& app, std::shared_ptr<const DaemonRunner> daemon) {
  struct Args {
    std::string axis, config, excitation, point = "plant-input", model = "second-order", save, csv,
                                          plot;
    double fit_f_min = 0.0, fit_f_max = std::numeric_limits<double>::infinity();
    bool json_out = false, progress = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "identify", daemon ? "measure the plant of an axis with an excitation in the loop, fit its "
                           "model: on the running daemon "
                           "over DDS, or offline on the configured simulated backend with --config"
                         : "measure the plant of an axis with an excitation in the loop, fit its "
                           "model (offline on the "
                           "configured simulated backend with --config)");
  sub->add_option("axis", args->axis, "the axis to identify")->required();
  CLI::Option* config = sub->add_option(
      "--config", args->config,
      daemon ? "configuration file (YAML): run offline on its backend (without it: on the daemon)"
             : "configuration file (YAML): run offline on its backend");
  if (!daemon) config->required();
  sub->add_option("--excitation", args->excitation,
                  "the excitation, one of:\n" + excitation_grammar())
      ->required();
  sub->add_option(
      "--point", args->point,
      "where d is injected: plant-input (u = C(r - y) + d, the default), reference (r + d), or "
      "open-loop (controller off, u = held output + d, within the output limits)");
  sub->add_option("--model", args->model, "model to fit: second-order, modal:N (N modes) or mass");
  sub->add_option("--fit-f-min", args->fit_f_min, "fit only lines at or above this frequency [Hz]");
  sub->add_option("--fit-f-max", args->fit_f_max, "fit only lines at or below this frequency [Hz]");
  sub->add_flag("--json", args->json_out, "print the result as JSON");
  sub->add_option("--save", args->save,
                  "write the fitted model (MODEL.json, for design --from-model)");
  sub->add_option("--csv", args->csv,
                  "write the measured frequency response ('-': standard output)");
  sub->add_option("--plot", args->plot,
                  "write a Bode plot (SVG): measured with +-2 std, fitted, residual");
  sub->add_flag("--progress", args->progress,
                "print the progress line on stderr even when it is not a terminal");
  if (daemon && daemon->add_options) daemon->add_options(*sub);
  sub->callback([args, daemon] {
    try {
      const ExcitationPoint point = parse_excitation_point(args->point);
      const ModelChoice model = parse_model_choice(args->model);
      std::optional<ExcitationPlan> offline_plan;
      std::optional<DaemonIdentifyRun> remote;
      IdentifyRun offline_run;
      std::string source;
      if (!args->config.empty() || !daemon) {
        const Config cfg = load_config(args->config);
        offline_plan = parse_excitation(args->excitation, cfg.rate_hz);
        offline_run = run_identification(
            cfg, args->axis, *offline_plan, point,
            progress_printer("identify", args->axis, *offline_plan, args->progress),
            std::max<std::uint64_t>(1, static_cast<std::uint64_t>(cfg.rate_hz / 20)));
        source = cfg.file;
      } else {
        remote = daemon->identify(
            "identify", args->axis, args->excitation, point, [&](const ExcitationPlan& p) {
              return progress_printer("identify", args->axis, p, args->progress);
            });
        source = remote->source;
      }
      const ExcitationPlan& plan = remote ? remote->plan : *offline_plan;
      const IdentifyRun& run = remote ? remote->run : offline_run;
      for (const std::string& w : run.warnings)
        std::cerr << "nanoloop identify: warning: " << w << "\n";
      if (!run.trips.empty()) {
        for (const TripReport& t : run.trips)
          std::cerr
              << "nanoloop identify: the excitation tripped the axis to its safe output after "
              << fmt::format("{:.6g} s of {:.6g}: ",
                             static_cast<double>(run.record.d.size()) / plan.rate_hz,
                             plan.duration_s())
              << trip_text(t) << "\n";
        std::cerr << "nanoloop identify: no model; lower the excitation's amplitude ("
                  << plan.describe() << ")\n";
        throw CLI::RuntimeError(kExitTripped);
      }
      IdentifyOptions io;
      io.axis = args->axis;
      io.point = point;
      io.model = model;
      io.units = run.units;
      io.fit_f_min_hz = args->fit_f_min;
      io.fit_f_max_hz = args->fit_f_max;
      io.source = fmt::format("nanoloop identify ({})", source);
      const IdentifyResult r = analyse_identification(plan, run.record, io);
      std::ostream& report = args->csv == "-" ? std::cerr : std::cout;
      if (args->json_out) {
        report << identify_json(r).dump(2) << "\n";
      } else {
        for (const std::string& line : identify_text(r)) report << line << "\n";
      }
      if (!args->save.empty()) {
        const nlohmann::json frf = identify_json(r).at("frf");
        write_model_file(
            r.model, args->save,
            {{"frf",
              {{"freq_hz", frf.at("freq_hz")}, {"re", frf.at("re")}, {"im", frf.at("im")}}}});
      }
      if (!args->csv.empty()) write_frf_csv(r, args->csv);
      if (!args->plot.empty())
        write_bode_plot(
            r, args->plot,
            fmt::format("nanoloop identify {}: {} ({})", args->axis, args->excitation, source));
    } catch (const CLI::Error&) {
      throw;
    } catch (const std::exception& e) {
      std::cerr << "nanoloop identify: " << e.what() << "\n";
      throw CLI::RuntimeError(2);
    }
  });
}

}  // namespace nanoloop::daemon
