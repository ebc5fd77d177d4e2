#pragma once
// The configuration file (YAML), shared by nanoloopd and `nanoloop simulate`. The one place
// where things are wired together: loop rate, backend and its options, and per axis the sensor
// and actuator channels, the controller (a design method with its parameters, as in
// `nanoloop design`), limits and safe value. See README "Configuration" and config/*.yaml.
//
// load_config() validates everything it can without opening hardware: syntax, unknown keys,
// types, ranges, and that each controller designs and discretizes at the loop rate. Errors are
// ConfigError "file:line: key.path: problem". Nothing is half-applied: a Config exists only
// whole and valid.

#include <map>
#include <string>
#include <vector>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/daemon/axis_pipeline.hpp"
#include "nanoloop/daemon/controller_spec.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/daemon/rt/realtime_config.hpp"
#include "nanoloop/daemon/safety_gate.hpp"
#include "nanoloop/daemon/security/files.hpp"
#include "nanoloop/daemon/yaml_reader.hpp"
#include "nanoloop/hal/backend.hpp"
#include "nanoloop/hal/options.hpp"

namespace nanoloop::daemon {

using RealtimeConfig = rt::RealtimeConfig;

/// The optional `dds:` section: how nanoloopd appears on DDS (daemon/dds/README.md "Topics").
struct DdsConfig {
  bool enabled = true;           ///< false: no DDS at all (--run scripts only)
  int domain = 0;                ///< DDS domain id, 0..230 (nanoloopd --domain overrides)
  int telemetry_decimation = 1;  ///< publish every Nth cycle (1: full loop rate)
  int telemetry_batch = 0;       ///< samples per Telemetry message; 0: about 10 ms of samples
  /// D of nanoloop/telemetry_decimated (viewers): -1 about 2000 samples/s, 0 off.
  int telemetry_decimated_every = -1;
  int thread_priority = 10;  ///< SCHED_FIFO priority of the DDS threads (0: normal), < the loop's
                             ///< (the default is lowered to loop priority - 1 when needed)
  /// `security:` (README "Securing the lab network"): the DDS Security files, checked at load
  /// time (missing, unreadable, not PEM, expired, wrong CA, permissions of another subject).
  bool secure = false;
  security::SecurityFiles security;
  /// `allow-insecure: true`: run without security on a network that is not loopback-only.
  bool allow_insecure = false;
};

/// An axis's `feedforward:` (README "Learning feedforward"): what is added to the controller's
/// output along a trajectory. kind learning: a table of one period of a periodic trajectory,
/// learned from the error of the previous period (`simulate --learn`); its law's Q cut-off
/// `cutoff-hz` (0 < f <= rate/2, required) and gain `gain` (alpha, 0 < alpha <= 1, default 0.5).
/// kind inversion: the model-inversion feedforward of non-periodic moves (smooth-step, ramp;
/// README "Model-inversion feedforward"): a one-shot table P^-1 r computed before each move,
/// bounded by a zero-phase low-pass Q of cut-off `cutoff-hz` (0 < f <= rate/2, required; no
/// gain). kind none, or no key: no feedforward.
struct FeedforwardConfig {
  enum class Kind : std::uint8_t { kNone, kLearning, kInversion };
  Kind kind = Kind::kNone;
  double cutoff_hz = 0.0;
  double gain = 0.5;
  /// fade-time [s]: a table dropped by the end of its trajectory fades out over this long
  /// (feedforward.hpp), 0 .. kMaxFeedforwardFade_s.
  double fade_s = kDefaultFeedforwardFade_s;
  int line = 0;
};

struct AxisConfig {
  std::string name;
  std::string sensor;    ///< input channel name of the backend
  std::string actuator;  ///< output channel name of the backend
  ControllerSpec controller;
  AxisLimits limits;
  controllers::OutputLimits output;
  double following_error_max = 0.0;  ///< |ref - meas| above this trips (required, > 0)
  double saturation_max_s = 0.0;     ///< output saturated longer than this trips (0: off)
  int stale_max_cycles = 3;          ///< sensor not ok for more cycles than this trips
  double safe_output = 0.0;          ///< actuator value in DISABLED/ARMED/FAULT
  std::vector<FilterEntry> filters;  ///< `filters:`, in series with the controller's output
  FeedforwardConfig feedforward;     ///< `feedforward:` (kind none without the key)
  /// limits.plausibility: |measurement - model prediction| above bound [sensor unit] for
  /// cycles in a row trips (config/README.md "Sensor plausibility"); cycles 0: off (the default).
  double plausibility_bound = 0.0;
  int plausibility_cycles = 0;
  int plausibility_line = 0;
  // Derived at load time:
  std::vector<controllers::FilterSection> filter_sections;  ///< filters as resolved for the design
  controllers::RuntimeCoefficients coefficients;            ///< Tustin at the loop rate
  DesignedController design;
  int line = 0;  ///< where the axis is defined, for messages
  // Set when the backend exists (make_backend, backends.hpp): what the stability gate judged
  // the controller against, and its verdict. tune and select are judged against the same plant.
  GatePlant gate_plant;
  std::string gate_text;
  int sensor_line = 0;    ///< where `sensor:`, `actuator:` and `limits.reference`
  int actuator_line = 0;  ///< are, for check_backend's messages
  int reference_line = 0;
};

struct Config {
  std::string file;
  std::string name;  ///< daemon name on DDS (required)
  double rate_hz = 0.0;
  RealtimeConfig realtime;
  std::string backend_type;
  hal::Options backend_options;
  std::map<std::string, std::string> backend_option_lines;  ///< option key -> "file:line"
  std::vector<AxisConfig> axes;
  DdsConfig dds;
  GateFloors gate;  ///< `safety-gate:` floors for every controller

  [[nodiscard]] double period_s() const noexcept { return 1.0 / rate_hz; }
  [[nodiscard]] const AxisConfig* find_axis(const std::string& name) const noexcept;
};

[[nodiscard]] Config load_config(const std::string& file);
[[nodiscard]] Config load_config_text(const std::string& text, const std::string& name);
/// A controller alone, as YAML text of the mapping under an axis's `controller:` (the same keys
/// and checks as in a config file; `name` stands for the file in messages). Validated and
/// designed; not discretized. Throws ConfigError.
[[nodiscard]] ControllerSpec read_controller_text(const std::string& text, const std::string& name);

/// What only the created backend can tell: every axis's sensor is an input channel and its
/// actuator an output channel of it (else ConfigError "file:line: axes[i].sensor: ..."). Call it
/// once the backend exists, before anything runs: a config that fails here is a wrong config
/// (nanoloopd exit 78) like one that fails load_config. Returns warnings, "file:line: ..." each,
/// for the caller to log (nanoloopd) or print (simulate).
[[nodiscard]] std::vector<std::string> check_backend(const Config& config,
                                                     const hal::Backend& backend);
/// What the loop core runs: the axes as plain data (no YAML, no design specs). An axis with
/// limits.plausibility gets its model from the plant the stability gate used (the backend's model
/// after make_backend, else the controller's design plant); ConfigError if that plant cannot be
/// monitored (plausibility_model).
[[nodiscard]] LoopSetup loop_setup(const Config& config);

/// The innovation monitor's model (plausibility.hpp) of `plant` at period dt_s: exact ZOH with
/// dead time, deadbeat observer gain, noise gain. Throws std::invalid_argument for a plant of
/// more than kMaxPlausibilityOrder states, a dead time of more than kMaxPlausibilityDelay
/// samples, a plant that is not strictly proper or whose discretization is not observable.
[[nodiscard]] PlausibilityModel plausibility_model(const controllers::TransferFunction& plant,
                                                   double dt_s, double bound, std::uint32_t cycles);

/// Re-throws a backend OptionError as a ConfigError located at the option's line.
[[noreturn]] void rethrow_option_error(const Config& c, const hal::OptionError& e);

}  // namespace nanoloop::daemon
