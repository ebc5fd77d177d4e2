#include "nanoloop/daemon/autotune_command.hpp"

#include <fmt/format.h>

#include <cmath>
#include <iostream>
#include <memory>
#include <optional>

#include "nanoloop/daemon/autotune.hpp"
#include "nanoloop/daemon/identify.hpp"
#include "nanoloop/daemon/identify_command.hpp"

namespace nanoloop::daemon {

using nlohmann::json;

void add_autotune_command(CLI::App& app, std::shared_ptr<const DaemonRunner> daemon) {
  struct Args {
    std::string axis, config, method, excitation, point = "plant-input";
    int modes = 1;
    AutotuneTargets t;
    double fc_hz = 0, alpha = 0, i_taming_hz = 0, radius_ratio = 0, zeta = 0, A = 0, vmax = 0,
           emax = 0;
    bool json_out = false, apply = false, progress = false;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "autotune", std::string("identify an axis's plant, fit the model its method designs from, "
                              "design, check the margins on the "
                              "measured response, and print the controller's YAML ") +
                      (daemon ? "(on the running daemon over DDS, --apply: swap it in; offline on "
                                "the configured simulated "
                                "backend with --config)"
                              : "(offline on the configured simulated backend)"));
  sub->add_option("axis", a->axis, "the axis to tune")->required();
  CLI::Option* config = sub->add_option(
      "--config", a->config,
      daemon ? "configuration file (YAML): run offline on its backend (without it: on the daemon)"
             : "configuration file (YAML): run offline on its backend");
  if (!daemon) config->required();
  sub->add_option("--method", a->method,
                  "pid-alpha (second-order fit), pi2d (modal fit), damping-injection (mass fit)")
      ->required();
  sub->add_option("--excitation", a->excitation,
                  "the excitation, as for `nanoloop identify`:\n" + excitation_grammar())
      ->required();
  sub->add_option("--point", a->point,
                  "where d is injected: plant-input (default), reference, open-loop");
  sub->add_option("--modes", a->modes, "pi2d: modes of the modal fit (default 1)")
      ->check(CLI::Range(1, 8));
  CLI::Option* fc = sub->add_option("--fc-hz", a->fc_hz, "pid-alpha: target crossover [Hz]");
  CLI::Option* alpha = sub->add_option("--alpha", a->alpha, "pid-alpha: the tuning parameter, > 1");
  CLI::Option* it =
      sub->add_option("--i-taming-hz", a->i_taming_hz, "pid-alpha: I action tamed below [Hz]");
  CLI::Option* rr =
      sub->add_option("--radius-ratio", a->radius_ratio, "pi2d: Butterworth radius R / w1");
  CLI::Option* zeta = sub->add_option("--zeta", a->zeta, "damping-injection: damping ratio");
  CLI::Option* A = sub->add_option("--A", a->A, "damping-injection: scaling parameter A, > 1");
  CLI::Option* vmax =
      sub->add_option("--vmax", a->vmax, "damping-injection: maximum set-point velocity");
  CLI::Option* emax = sub->add_option("--emax", a->emax, "damping-injection: allowed motion error");
  sub->add_flag("--json", a->json_out,
                "print one JSON object: the identification, the controller, the measured margins");
  sub->add_flag("--apply", a->apply,
                "on the daemon: when the measured margins meet the floors, swap the controller in "
                "(select-controller; "
                "the daemon's stability gate judges it again and its reply is printed)");
  sub->add_flag("--progress", a->progress,
                "print the progress line on stderr even when it is not a terminal");
  if (daemon && daemon->add_options) daemon->add_options(*sub);
  sub->callback([a, fc, alpha, it, rr, zeta, A, vmax, emax, daemon] {
    const auto opt = [](const CLI::Option* o, double v) {
      return o->count() ? std::optional<double>(v) : std::nullopt;
    };
    a->t = {opt(fc, a->fc_hz),        opt(alpha, a->alpha), opt(it, a->i_taming_hz),
            opt(rr, a->radius_ratio), opt(zeta, a->zeta),   opt(A, a->A),
            opt(vmax, a->vmax),       opt(emax, a->emax)};
    try {
      const PlantModelKind kind = autotune_model_kind(a->method);
      const ExcitationPoint point = parse_excitation_point(a->point);
      const bool offline = !a->config.empty() || !daemon;
      if (offline && a->apply)
        throw std::invalid_argument(
            "--apply swaps the controller in on a running daemon: leave out --config");
      // Offline: the config's axis (its output limits, filters) and gate floors. On the daemon:
      // the gate's default floors, no output limits and no filters (the daemon's own gate judges
      // the design again, with its axis's, on --apply).
      std::optional<Config> cfg;
      const AxisConfig* axis = nullptr;
      std::optional<ExcitationPlan> offline_plan;
      std::optional<DaemonIdentifyRun> remote;
      IdentifyRun offline_run;
      std::string source;
      if (offline) {
        cfg = load_config(a->config);
        axis = cfg->find_axis(a->axis);
        if (axis == nullptr)
          throw std::invalid_argument(fmt::format("axis '{}' is not in {}", a->axis, cfg->file));
        offline_plan = parse_excitation(a->excitation, cfg->rate_hz);
        offline_run = run_identification(
            *cfg, a->axis, *offline_plan, point,
            progress_printer("autotune", a->axis, *offline_plan, a->progress),
            std::max<std::uint64_t>(1, static_cast<std::uint64_t>(cfg->rate_hz / 20)));
        source = cfg->file;
      } else {
        remote = daemon->identify("autotune", a->axis, a->excitation, point,
                                  [&](const ExcitationPlan& p) {
                                    return progress_printer("autotune", a->axis, p, a->progress);
                                  });
        source = remote->source;
      }
      const ExcitationPlan& plan = remote ? remote->plan : *offline_plan;
      const IdentifyRun& run = remote ? remote->run : offline_run;
      for (const std::string& w : run.warnings)
        std::cerr << "nanoloop autotune: warning: " << w << "\n";
      if (!run.trips.empty()) {
        for (const TripReport& t : run.trips)
          std::cerr << "nanoloop autotune: the excitation tripped the axis to its safe output: "
                    << trip_text(t) << "\n";
        std::cerr << "nanoloop autotune: no design; lower the excitation's amplitude ("
                  << plan.describe() << ")\n";
        throw CLI::RuntimeError(kExitTripped);
      }
      IdentifyOptions io;
      io.axis = a->axis;
      io.point = point;
      io.model.kind = kind;
      io.model.modes = a->modes;
      io.units = run.units;
      io.source = fmt::format("nanoloop autotune ({})", source);
      const IdentifyResult r = analyse_identification(plan, run.record, io);
      const std::string yaml = autotune_controller_yaml(a->method, r.model, a->t);
      std::vector<double> f;
      std::vector<std::complex<double>> p;
      for (const controllers::ident::FrfLine& l : r.plant.lines) {
        f.push_back(l.freq_hz);
        p.push_back(l.value);
      }
      const AutotuneCheck check =
          offline ? check_on_measurement(yaml, cfg->period_s(), axis->output, f, p, cfg->gate,
                                         axis->filters)
                  : check_on_measurement(yaml, 1.0 / plan.rate_hz, controllers::OutputLimits{}, f,
                                         p, GateFloors{});
      // --apply: only a design whose measured margins meet the floors is sent; the daemon's gate
      // judges it again, and its reply is printed (a refusal: its exit code, after the report).
      std::string applied;
      int apply_code = 0;
      if (a->apply && check.verdict.accepted) {
        try {
          applied = daemon->select("autotune", a->axis, yaml);
        } catch (const CLI::RuntimeError& e) {
          apply_code = e.get_exit_code();
        }
      }
      if (a->json_out) {
        json j = identify_json(r);
        j["controller_yaml"] = yaml;
        j["measured_loop"] = to_json(check.verdict.margins);
        j["measured_loop"]["accepted"] = check.verdict.accepted;
        j["measured_loop"]["verdict"] = check.verdict.text;
        if (!offline)
          j["measured_loop"]["floors"] =
              "the stability gate's defaults (judged again by the daemon)";
        if (a->apply)
          j["applied"] = {{"sent", check.verdict.accepted},
                          {"accepted", check.verdict.accepted && apply_code == 0},
                          {"reply", applied}};
        std::cout << j.dump(2) << "\n";
      } else {
        for (const std::string& line : identify_text(r)) std::cout << line << "\n";
        std::cout << check.verdict.text << "\n";
      }
      if (!check.verdict.accepted) {
        std::cerr << "nanoloop autotune: refused: " << check.verdict.text
                  << (a->apply ? " (nothing sent to the daemon)" : "") << "\n";
        throw CLI::RuntimeError(3);
      }
      if (apply_code != 0) throw CLI::RuntimeError(apply_code);
      if (!a->json_out) {
        if (a->apply) {
          std::cout << applied << "\n";
        } else {
          std::cout << "# controller for axis " << a->axis
                    << " (paste under the axis's `controller:`):\n";
          std::cout << yaml;
        }
      }
    } catch (const CLI::Error&) {
      throw;
    } catch (const std::exception& e) {
      std::cerr << "nanoloop autotune: " << e.what() << "\n";
      throw CLI::RuntimeError(2);
    }
  });
}

}  // namespace nanoloop::daemon
