#pragma once
// The parts of the nanoloop DDS protocol that are not QoS: reply codes, command kinds and their
// names, the grammar of Command.args, axis lists. Shared by the daemon (which validates every
// sample with these) and the client (which can check what a user typed before sending it, and
// print replies). No Cyclone calls here.
//
//   Command.args
//     TUNE         "key=value key=value ..."   design parameters of the axis's method (the keys of
//                                               the config file's controller section, e.g.
//                                               "fc-hz=300 alpha=2.5"); see tune_keys() in
//                                               nanoloop/daemon/controller_params.hpp
//     SET_LIMITS   "reference=MIN,MAX slew=V"   either or both; inside the configured limits
//     START_LEARNING "SPEC [iterations=N] [cutoff-hz=F] [gain=A]"   parse_learning_args()
//     others       ""                           (anything else is rejected)
//   Setpoint.axis, Command.axis: an axis name; Command.axis "all" for ARM, DISARM, RESET_FAULT,
//   STOP_TRAJECTORY. Trajectory.axes: "x", or "x,y" for a circle.
//
// Reply.code: 0 accepted, otherwise a ReplyCode below; Reply.message names the field, the value
// and what is allowed.

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "nanoloop.h"

namespace nanoloop::daemon::dds {

enum class ReplyCode : std::int32_t {
  kOk = 0,
  kNotFinite = 1,   ///< NaN or Inf in a value
  kOutOfRange = 2,  ///< outside the axis's limits (or the configured envelope)
  kUnknownAxis = 3,
  kWrongState = 4,  ///< e.g. a setpoint to an axis that is not RUNNING, arming an axis in FAULT
  kMalformed = 5,   ///< a trajectory spec, args, kind or axis list that does not parse
  kBadTune = 6,     ///< design parameters the design rule refuses
  kBusy = 7,        ///< the command ring stayed full
  kStopping = 8,    ///< the daemon is shutting down
  kUnstable = 9,    ///< the stability gate: the sampled loop would be unstable
  kLowMargin = 10,  ///< the stability gate: margins below the floors (accepted with force)
  kLeased = 11,     ///< another client holds the control lease (or this one does not)
};
[[nodiscard]] const char* to_string(ReplyCode c) noexcept;

/// A sample that is not applied: the code and the message that the Reply carries.
class Rejection : public std::runtime_error {
 public:
  Rejection(ReplyCode code, const std::string& message)
      : std::runtime_error(message), code_(code) {}
  [[nodiscard]] ReplyCode code() const noexcept { return code_; }

 private:
  ReplyCode code_;
};

inline constexpr std::string_view kAllAxes = "all";

/// The control lease (README "One operator at a time"): held this long after the last acquire
/// or renew; the client renews it every kLeaseRenew while it works.
inline constexpr std::chrono::milliseconds kLeaseDuration{2000};
inline constexpr std::chrono::milliseconds kLeaseRenew{500};

// ---- bounds (the IDL's: a longer string or sequence is dropped by Cyclone on deserialization) --
inline constexpr std::size_t kMaxName = 64;       ///< daemon, axis, client, channel, unit
inline constexpr std::size_t kMaxAxesText = 129;  ///< Trajectory.axes ("x,y")
inline constexpr std::size_t kMaxSpec = 1024;     ///< Trajectory.spec
inline constexpr std::size_t kMaxArgs = 65536;    ///< Command.args (a controller's YAML)
inline constexpr std::size_t kMaxMessage = 4096;  ///< Reply.message
inline constexpr std::size_t kMaxBatch = 4096;    ///< Telemetry.samples per message
/// How much of a string from the network is echoed in a reply or a log line.
inline constexpr std::size_t kEchoMax = 200;

/// Text from the network made safe to log or echo: control characters (newline, ESC, ... C1
/// controls and DEL included) and bytes that are not UTF-8 escaped (\n, \t, \r, \e, \xNN),
/// and cut after max bytes of the input with "... (N bytes)" appended. Its own output passes
/// through it unchanged (it is applied again to whole replies and log lines). The one function
/// every log line and reply that repeats a peer's text goes through.
[[nodiscard]] std::string sanitize(std::string_view text, std::size_t max = kEchoMax);

/// Copies s into a bounded string field of a sample (char[N], N - 1 bytes at most). Throws
/// std::length_error naming what, the length and the bound when it does not fit.
void put(char* dst, std::size_t capacity, std::string_view s, std::string_view what);
template <std::size_t N>
void put(char (&dst)[N], std::string_view s, std::string_view what) {
  put(dst, N, s, what);
}
/// The same, cut to fit instead (the daemon's own text, already sanitized).
void put_cut(char* dst, std::size_t capacity, std::string_view s) noexcept;
template <std::size_t N>
void put_cut(char (&dst)[N], std::string_view s) noexcept {
  put_cut(dst, N, s);
}

/// "arm", "disarm", "reset-fault", "tune", "set-limits", "stop-trajectory", "select-controller";
/// "kind N" otherwise.
[[nodiscard]] std::string to_string(nanoloop_msg_CommandKind kind);
/// The names above (and "reset" for reset-fault); nullopt otherwise.
[[nodiscard]] std::optional<nanoloop_msg_CommandKind> parse_command_kind(
    std::string_view name) noexcept;
/// The last kind of the IDL's CommandKind (a sample's kind past it is malformed).
inline constexpr nanoloop_msg_CommandKind kLastCommandKind = nanoloop_msg_STOP_LEARNING;
/// Whether a kind accepts Command.axis "all".
[[nodiscard]] bool accepts_all_axes(nanoloop_msg_CommandKind kind) noexcept;

/// AxisValues.state / AxisStatus.state: "DISABLED", "ARMED", "RUNNING", "FAULT"; "state N" for a
/// value outside the enum (a peer's sample is not trusted to hold one of the four).
[[nodiscard]] std::string state_name(nanoloop_msg_AxisState state);

struct KeyValue {
  std::string key;
  std::string value;
};
/// "k=v k=v" (spaces or tabs between pairs). Throws Rejection kMalformed naming the token: a
/// token without '=', an empty key or value, a key given twice.
[[nodiscard]] std::vector<KeyValue> parse_key_values(std::string_view args, std::string_view what);

/// A decimal number as std::from_chars reads it (a leading '+' accepted). Throws Rejection:
/// kNotFinite for nan/inf, kMalformed for anything else that is not a number.
[[nodiscard]] double parse_number(std::string_view text, std::string_view what);

/// Throws Rejection kNotFinite "WHAT: nan is not a finite number".
void check_finite(double value, std::string_view what);

struct LimitsArgs {
  std::optional<double> ref_min, ref_max;  ///< both or neither
  std::optional<double> slew_per_s;
};
/// SET_LIMITS args (grammar above): MIN < MAX, finite; V finite and > 0; at least one key.
/// what prefixes the messages ("set-limits x").
[[nodiscard]] LimitsArgs parse_limits_args(std::string_view args,
                                           std::string_view what = "set-limits");
[[nodiscard]] std::string format_limits_args(const LimitsArgs& limits);

/// START_LEARNING args: "SPEC [iterations=N] [cutoff-hz=F] [gain=A]" (SPEC the trajectory
/// grammar, no spaces; the daemon parses it). Throws Rejection naming the key: kMalformed for no
/// spec, an unknown key or a bad number; kOutOfRange for iterations outside 0..200 or not whole,
/// cutoff-hz <= 0, gain outside (0, 1]. `what` prefixes the messages ("start-learning x").
inline constexpr int kMaxLearningIterations = 200;
inline constexpr int kDefaultLearningIterations = 30;
/// `model=num:B0,B1,...;den:A0,A1,...;delay:T`: the plant L is designed from instead of the
/// axis's controller's design plant (`move --learn --from-model MODEL.json`: the client turns the
/// model file into it). B(s) / A(s) e^{-sT}, coefficients in ascending powers of s, SI; at most
/// kMaxModelCoefficients each, every one finite, A's last one non-zero, deg B <= deg A, delay
/// 0..kMaxModelDelay s (without the hold's T/2: the daemon's loop adds its own).
inline constexpr std::size_t kMaxModelCoefficients = 33;  // 16 modes
inline constexpr double kMaxModelDelay = 0.1;
struct LearningModel {
  std::vector<double> num, den;
  double delay_s = 0.0;
  std::string source;  ///< `model-source=NAME`: for the reply and the status ("the model NAME")
};
struct LearningArgs {
  std::string spec;
  int iterations = kDefaultLearningIterations;
  std::optional<double> cutoff_hz;
  std::optional<double> gain;
  std::optional<LearningModel> model;
  /// `keep=1` (`move --learn --keep-learning`): repetitive control, the law applied for all
  /// `iterations` whatever the error does (LearningMode::kContinuous); `keep=0`: stop when the
  /// error stops falling (the default).
  bool keep = false;
  /// `with=AXIS`: a circle drives two axes; the command's axis runs its x (component 0), AXIS
  /// its y (component 1). Only for a circle, and required for one.
  std::string with;
  /// `model2=...` (`model2-source=NAME`): the second axis's plant, as model= is the first's.
  std::optional<LearningModel> model2;
};
[[nodiscard]] LearningArgs parse_learning_args(std::string_view args,
                                               std::string_view what = "start-learning");
[[nodiscard]] std::string format_learning_args(const LearningArgs& args);
/// STOP_LEARNING `fade-out`: the kept table is faded to nothing over this many periods of its
/// trajectory (one scaled copy per period boundary), then cleared.
inline constexpr int kFadePeriods = 8;

/// The model= value (LearningModel) from and to text; parse throws Rejection naming the part.
[[nodiscard]] LearningModel parse_learning_model(std::string_view text, std::string_view what);
[[nodiscard]] std::string format_learning_model(const LearningModel& m);

/// Trajectory.axes: "x" or "x,y" (spaces around names ignored). Throws Rejection kMalformed for an
/// empty name, more than two axes, or an axis given twice.
[[nodiscard]] std::vector<std::string> split_axes(std::string_view axes);

}  // namespace nanoloop::daemon::dds
