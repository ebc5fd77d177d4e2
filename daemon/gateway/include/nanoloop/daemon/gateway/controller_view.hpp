#pragma once
// The design view of the gateway's controller endpoint (README "HTTP API"): from what an axis
// runs (its AxisInfo: the discrete coefficients and the design plant), the sampled loop's
// analysis as the stability gate makes it (controllers::SampledLoop: the plant through the
// hold, its dead time exact), the Bode of L = P Cy and of the controller Cy, and the closed
// loop's step response on that plant. Pure maths on the controllers library; no design here.

#include <nlohmann/json.hpp>

#include "nanoloop/daemon/controller_info.hpp"

namespace nanoloop::daemon::gateway {

struct ControllerViewOptions {
  int points_per_decade = 40;
  int max_step_samples = 20000;  ///< the step is simulated this long at most
  int max_step_points = 1000;    ///< and returned decimated to this many points
};

/// {analysis: to_json(SampledLoopAnalysis) + margins text, bode: {f_hz[], loop_mag_db[],
/// loop_phase_deg[], controller_mag_db[], controller_phase_deg[], plant_mag_db[],
/// plant_phase_deg[]} (the plant through the hold; phases unwrapped from the lowest frequency),
/// step: {t_s[], y[], samples, dt_s}}. Throws std::invalid_argument when the loop cannot be
/// analysed (an improper plant).
[[nodiscard]] nlohmann::json controller_view(const ControllerInfo& info,
                                             const ControllerViewOptions& o = {});

}  // namespace nanoloop::daemon::gateway
