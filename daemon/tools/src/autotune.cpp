#include "nanoloop/daemon/autotune.hpp"

#include <fmt/format.h>

#include <stdexcept>

namespace nanoloop::daemon {

PlantModelKind autotune_model_kind(const std::string& method) {
  if (method == "pid-alpha") return PlantModelKind::kSecondOrder;
  if (method == "pi2d") return PlantModelKind::kModal;
  if (method == "damping-injection") return PlantModelKind::kMass;
  if (method == "ppf" || method == "pvpf")
    throw std::invalid_argument(fmt::format(
        "--method {}: its coefficients are given, not designed from targets; identify with --save "
        "MODEL.json and use `nanoloop design {} --from-model MODEL.json` with the coefficients",
        method, method));
  throw std::invalid_argument(
      fmt::format("--method '{}' is not one of pid-alpha, pi2d, damping-injection", method));
}

namespace {

double need(const std::optional<double>& v, const char* flag, const std::string& method) {
  if (!v) throw std::invalid_argument(fmt::format("--method {} needs {}", method, flag));
  return *v;
}

}  // namespace

std::string autotune_controller_yaml(const std::string& method, const ModelFile& m,
                                     const AutotuneTargets& t) {
  const PlantModelKind kind = autotune_model_kind(method);
  if (m.kind != kind)
    throw std::invalid_argument(
        fmt::format("the model is of kind '{}', but {} designs from a '{}' model",
                    to_string(m.kind), method, to_string(kind)));
  std::string y = fmt::format("method: {}\n", method);
  switch (kind) {
    case PlantModelKind::kSecondOrder:
      y += fmt::format("plant-gain: {}\nplant-w0: {}\nplant-zeta: {}\ndelay: {}\n", m.plant_gain,
                       m.plant_w0, m.plant_zeta, m.delay);
      y += fmt::format("fc-hz: {}\nalpha: {}\n", need(t.fc_hz, "--fc-hz", method),
                       need(t.alpha, "--alpha", method));
      if (t.i_taming_hz) y += fmt::format("i-taming-hz: {}\n", *t.i_taming_hz);
      break;
    case PlantModelKind::kModal: {
      y += "modes:\n";
      for (const auto& mode : m.modes)
        y += fmt::format("  - [{}, {}, {}]\n", mode[0], mode[1], mode[2]);
      y += fmt::format("delay: {}\n", m.delay);
      if (t.radius_ratio) y += fmt::format("radius-ratio: {}\n", *t.radius_ratio);
      break;
    }
    case PlantModelKind::kMass:
      y += fmt::format("mass: {}\nzeta: {}\nA: {}\nvmax: {}\nemax: {}\n", m.mass,
                       need(t.zeta, "--zeta", method), need(t.A, "--A", method),
                       need(t.vmax, "--vmax", method), need(t.emax, "--emax", method));
      break;
  }
  return y;
}

AutotuneCheck check_on_measurement(const std::string& yaml, double dt_s,
                                   controllers::OutputLimits output,
                                   const std::vector<double>& freq_hz,
                                   const std::vector<std::complex<double>>& plant,
                                   const GateFloors& floors,
                                   const std::vector<FilterEntry>& filters) {
  AutotuneCheck c;
  c.yaml = yaml;
  c.spec = read_controller_text(yaml, "the autotuned controller");
  const DesignedController designed = design_controller(c.spec);
  c.coefficients = discretize_controller(c.spec, designed, dt_s, output,
                                         resolve_filters(filters, designed, dt_s));
  c.loop_gain = measured_loop_gain(freq_hz, plant, c.coefficients);
  c.verdict = judge_measured(measured_margins(freq_hz, c.loop_gain), floors);
  return c;
}

}  // namespace nanoloop::daemon
