#pragma once
// The stability gate: the one function every controller passes before it can reach the loop
// (config load, `tune`, `select`, and `nanoloop design --rate-hz` shows the same verdict).
//
// It analyses the *sampled* loop at the loop's rate (controllers::SampledLoop: the runtime
// coefficients exactly as the RT thread steps them, the plant through the hold, dead time and
// computation delay included) against the axis's plant model:
//  - the simulator's own plant between the axis's actuator and sensor channels, when the
//    backend knows it (hal::Backend::linear_model);
//  - otherwise (real hardware) the plant the controller was designed for (its plant-gain,
//    plant-w0, ... or modes, or mass), and the verdict says so.
// Unstable is refused, always, with the poles named. Margins below the floors (phase margin,
// lower and upper gain margin) are refused unless allow_low_margin (the config's
// `allow-low-margin: true` under the controller, or the client's --force); the margins are in the
// message either way.

#include <nlohmann/json.hpp>
#include <string>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/sampled_loop.hpp"
#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::daemon {

struct GateFloors {
  double phase_margin_deg = 20.0;
  double lower_gain_margin_db = 3.0;
  double upper_gain_margin_db = 3.0;
};

/// The plant a controller is judged against, and where it came from (for the message).
struct GatePlant {
  controllers::TransferFunction model;
  std::string source;         ///< e.g. "the simulator's plant (fsm.x.current -> fsm.x.angle)"
  bool from_backend = false;  ///< false: the controller's own design plant
  double computation_delay_s = 0.0;
};

struct GateVerdict {
  bool accepted = false;
  bool stable = false;
  bool low_margin = false;  ///< some margin below its floor (accepted only when allowed)
  std::string text;         ///< one paragraph: verdict, margins, plant used, poles if unstable
  controllers::SampledLoopAnalysis analysis;
};

/// Judges `c` (the runtime coefficients at the loop period c.dt_s) on `plant`. Never throws for
/// an unstable or low-margin loop (that is the verdict); throws std::invalid_argument if the loop
/// cannot be analysed (an improper plant, a dead time of more than 10000 samples).
[[nodiscard]] GateVerdict judge_controller(const GatePlant& plant,
                                           const controllers::RuntimeCoefficients& c,
                                           const GateFloors& floors, bool allow_low_margin);

/// The verdict as `nanoloop design --json` prints it under "sampled".
[[nodiscard]] nlohmann::json to_json(const GateVerdict& v);
/// Its analysis part alone (rate, delay, stability, margins, peaks, poles): the gateway's
/// controller endpoint.
[[nodiscard]] nlohmann::json to_json(const controllers::SampledLoopAnalysis& a);

/// The margins in one line: "phase margin 45.2 deg at 412.3 Hz, gain margin -8.1/+6.3 dB, ..."
[[nodiscard]] std::string margins_text(const controllers::SampledLoopAnalysis& a);

}  // namespace nanoloop::daemon
