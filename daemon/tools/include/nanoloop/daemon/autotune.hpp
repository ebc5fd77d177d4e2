#pragma once
// `nanoloop autotune AXIS --method M [targets]`: identify the axis's plant, fit the model the
// method designs from, design from the fit, check the margins on the *measured* response
// (measured_loop.hpp) against the stability gate's floors, then print the controller's YAML for
// the config, or with --apply swap it in through the daemon's select path (its gate judges it
// again). Offline with --config (the simulated backend through the same LoopCore as simulate),
// or against a running nanoloopd over DDS.

#include <CLI/CLI.hpp>
#include <complex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "nanoloop/controllers/ident/fit.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/measured_loop.hpp"
#include "nanoloop/daemon/model_file.hpp"

namespace nanoloop::daemon {

/// The design targets autotune takes, each the `nanoloop design` flag of the same name.
struct AutotuneTargets {
  std::optional<double> fc_hz, alpha, i_taming_hz;  ///< pid-alpha
  std::optional<double> radius_ratio;               ///< pi2d
  std::optional<double> zeta, A, vmax, emax;        ///< damping-injection
};

/// The model kind `method` designs from; throws std::invalid_argument for a method autotune
/// cannot design (ppf/pvpf take their coefficients, not targets).
[[nodiscard]] PlantModelKind autotune_model_kind(const std::string& method);

/// The controller mapping, as YAML text for an axis's `controller:` (the keys of the config and
/// of `nanoloop design`), from the fitted model and the targets. Throws std::invalid_argument
/// naming a missing target or a model of the wrong kind.
[[nodiscard]] std::string autotune_controller_yaml(const std::string& method,
                                                   const ModelFile& model,
                                                   const AutotuneTargets& targets);

/// The design checked on the measured plant response.
struct AutotuneCheck {
  std::string yaml;  ///< the controller mapping
  ControllerSpec spec;
  controllers::RuntimeCoefficients
      coefficients;  ///< at the loop rate, within the axis's output limits
  std::vector<std::complex<double>> loop_gain;  ///< measured L per line
  MeasuredVerdict verdict;
};

/// Designs `yaml` (read_controller_text), discretizes it at 1/dt_s within `output` followed by
/// the axis's `filters` (as the daemon will run it after a select), and judges the margins of
/// L = P_measured Cy on the measured lines against `floors`.
[[nodiscard]] AutotuneCheck check_on_measurement(const std::string& yaml, double dt_s,
                                                 controllers::OutputLimits output,
                                                 const std::vector<double>& freq_hz,
                                                 const std::vector<std::complex<double>>& plant,
                                                 const GateFloors& floors,
                                                 const std::vector<FilterEntry>& filters = {});

}  // namespace nanoloop::daemon
