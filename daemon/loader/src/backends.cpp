#include "nanoloop/daemon/backends.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <stdexcept>
#include <string>
#include <vector>

#include "nanoloop/drivers/can/socketcan_backend.hpp"
#include "nanoloop/drivers/daq/comedi_backend.hpp"

namespace nanoloop::daemon {

hal::BackendRegistry backend_registry() {
  hal::BackendRegistry r = hal::BackendRegistry::with_builtin_backends();
  drivers::can::add_can_backend(r);
  drivers::daq::add_comedi_backend(r);
  return r;
}

namespace {}  // namespace

GatePlant design_gate_plant(const AxisConfig& a, const std::string& why) {
  GatePlant plant;
  plant.model = a.design.plant;
  plant.source = fmt::format(
      "the controller's design plant ({}; its dead time is taken to include the I/O and "
      "computation "
      "delay)",
      why);
  return plant;
}

void gate_axes(Config& cfg, const hal::Backend& backend) {
  for (AxisConfig& a : cfg.axes) {
    // check_backend has found both channels.
    const std::size_t in = hal::find_channel(backend.inputs(), a.sensor).value();
    const std::size_t out = hal::find_channel(backend.outputs(), a.actuator).value();
    GatePlant plant;
    if (auto m = backend.linear_model(out, in)) {
      plant.model = *m;
      plant.from_backend = true;
      plant.source = fmt::format("the {} backend's plant model ({} -> {})", cfg.backend_type,
                                 a.actuator, a.sensor);
    } else {
      plant = design_gate_plant(a, fmt::format("the {} backend has no model of {} -> {}",
                                               cfg.backend_type, a.actuator, a.sensor));
    }
    GateVerdict v;
    try {
      v = judge_controller(plant, a.coefficients, cfg.gate, a.controller.allow_low_margin);
    } catch (const std::invalid_argument& e) {
      throw ConfigError(
          fmt::format("{}:{}: axes.{}.controller: the stability gate cannot analyse it: {}",
                      cfg.file, a.line, a.name, e.what()));
    }
    if (!v.accepted)
      throw ConfigError(
          fmt::format("{}:{}: axes.{}.controller ({}): refused by the stability gate: {}", cfg.file,
                      a.line, a.name, a.controller.method(), v.text));
    a.gate_plant = std::move(plant);
    a.gate_text = std::move(v.text);
    if (!a.filters.empty()) {
      std::vector<std::string> d;
      for (const controllers::FilterSection& f : a.filter_sections) d.push_back(f.describe());
      const bool has_auto = std::any_of(a.filters.begin(), a.filters.end(),
                                        [](const FilterEntry& f) { return f.auto_notch; });
      a.gate_text +=
          fmt::format("; filters: {}{}", d.empty() ? "none" : fmt::format("{}", fmt::join(d, "; ")),
                      has_auto ? " (notch: auto places one per lightly damped plant mode above "
                                 "the first gain crossover)"
                               : "");
    }
  }
}

std::unique_ptr<hal::Backend> make_backend(Config& cfg, std::vector<std::string>* warnings) {
  std::unique_ptr<hal::Backend> backend;
  try {
    backend = backend_registry().create(cfg.backend_type, cfg.backend_options, {cfg.period_s()});
  } catch (const hal::OptionError& e) {
    rethrow_option_error(cfg, e);
  } catch (const std::invalid_argument& e) {
    throw ConfigError(fmt::format("{}: backend: {}", cfg.file, e.what()));
  }
  std::vector<std::string> w = check_backend(cfg, *backend);
  if (warnings != nullptr) *warnings = std::move(w);
  gate_axes(cfg, *backend);
  return backend;
}

}  // namespace nanoloop::daemon
