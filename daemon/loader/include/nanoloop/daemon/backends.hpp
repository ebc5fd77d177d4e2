#pragma once
// Every backend nanoloop can run on, by the name a configuration's backend.type uses:
// "sim" (hal/), "socketcan" and "comedi" (drivers/). The daemon wires them; hal and drivers do
// not know of each other.

#include <memory>
#include <string>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/hal/backend.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nanoloop::daemon {

[[nodiscard]] hal::BackendRegistry backend_registry();

/// The configured backend (not opened), and every axis's controller through the stability gate
/// (safety_gate.hpp) against the backend's plant model, or the controller's design plant where the
/// backend has none: fills each axis's gate_plant and gate_text. Everything that runs a config
/// (nanoloopd, `nanoloopd --check`, `nanoloop simulate`) builds its backend here, so no
/// controller reaches a loop unjudged. First check_backend (config.hpp: channels, writers, reach;
/// its warnings go to *warnings), then the gate. Throws ConfigError naming the file, the axis and
/// the verdict (an unknown channel, bad backend options, an unstable or low-margin loop).
[[nodiscard]] std::unique_ptr<hal::Backend> make_backend(
    Config& config, std::vector<std::string>* warnings = nullptr);

/// The plant the gate uses where the backend has none: the controller's design plant.
[[nodiscard]] GatePlant design_gate_plant(const AxisConfig& axis, const std::string& why);

/// The gate alone, on a backend check_backend has accepted (make_backend calls both).
void gate_axes(Config& config, const hal::Backend& backend);

}  // namespace nanoloop::daemon
