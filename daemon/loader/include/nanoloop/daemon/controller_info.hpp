#pragma once
// What an axis runs, as one value: the method, its design parameters (read through the loader's
// parameter tables, so the keys and units are the config file's), the discrete block the RT loop
// steps, the filter chain in it, the limits and the loop rate, and the plant model the method
// designs on. nanoloopd publishes it on the AxisInfo topic (daemon/dds axis_info.hpp); `nanoloop
// info`, `nanoloop record --h5` and `nanoloop serve` read it back from there.

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/filters.hpp"
#include "nanoloop/controllers/transfer_function.hpp"
#include "nanoloop/daemon/axis_pipeline.hpp"
#include "nanoloop/daemon/controller_spec.hpp"

namespace nanoloop::daemon {

struct ParamValue {
  std::string key;   ///< "fc-hz"; a list by element: "modes[0].w2", "poles[1].im"
  double value = 0;  ///< a flag: 0 or 1
  std::string unit;  ///< "" when none
};

struct ControllerInfo {
  std::string method;
  std::vector<ParamValue> parameters;
  controllers::RuntimeCoefficients coefficients;  ///< as the RT loop steps them (filters in)
  std::vector<controllers::FilterSection> filters;
  double rate_hz = 0.0;
  AxisLimits limits;                 ///< reference range and slew, as set-limits left them
  controllers::OutputLimits output;  ///< == coefficients.limits
  double following_error_max = 0.0;
  double saturation_max_s = 0.0;
  std::string plant_kind;               ///< "second-order", "modes", "mass"
  controllers::TransferFunction plant;  ///< the design's plant model
};

/// The parameters of spec's method in the table's order (controller_params.hpp), then the common
/// ones (prewarp-hz, allow-low-margin); lists element by element.
[[nodiscard]] std::vector<ParamValue> parameter_values(const ControllerSpec& spec);

/// "second-order" (pid-alpha: paper 000 eq (1)), "modes" (pi2d, ppf, pvpf: paper 002 eq (2)),
/// "mass" (damping-injection).
[[nodiscard]] std::string plant_kind(const std::string& method);

/// The info of an axis running spec, designed as `designed`, discretized into c with `filters`.
[[nodiscard]] ControllerInfo make_controller_info(
    const ControllerSpec& spec, const DesignedController& designed,
    const controllers::RuntimeCoefficients& c, std::vector<controllers::FilterSection> filters,
    double rate_hz, const AxisLimits& limits, double following_error_max, double saturation_max_s);

/// As `nanoloop info --json` prints it, and the gateway's controller endpoint returns it:
/// {method, parameters: [{key, value, unit}], limits: {...}, rate_hz, coefficients: {order, A,
/// B, C, D, dt_s}, filters: [...], plant: {kind, num, den, delay_s}}. An infinite limit is null.
[[nodiscard]] nlohmann::json to_json(const ControllerInfo& info);

}  // namespace nanoloop::daemon
