#pragma once
// The design parameters of each controller method, written once. One row per parameter: its key,
// the spec member it sets, unit, constraint, help and the paper's equation. The config file's
// `controller:` keys (config.cpp), `nanoloop tune`'s keys and the tune-keys list (the request
// handler) and `nanoloop design`'s flags (design_command.cpp) all read this table, so a key, a
// constraint or a grammar cannot differ between them.
//
// Grammar, the same in the config file, in tune and on the design command line:
//   number  a finite decimal (parse.hpp: "+1e-4", "-3", "2.5"; no nan, inf, units)
//   flag    true or false (tune: ignore-delay=true; design: --ignore-delay without a value)
//   modes   a list of [sigma2, a1, w2] (paper 002 eq 2); design: --mode SIGMA2,A1,W2, repeated
//   poles   a list of [re, im] in rad/s; design: --pole RE,IM, repeated
// Lists are not tunable (tune changes numbers and flags; select replaces a whole controller).

#include <complex>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "nanoloop/daemon/controller_spec.hpp"

namespace nanoloop::daemon {

enum class ParamKind { kNumber, kFlag, kModes, kPoles };
enum class Constraint { kAny, kPositive, kNonNegative };

/// What a constraint allows, for messages: "> 0", ">= 0", "any finite number".
[[nodiscard]] std::string_view allowed_text(Constraint c) noexcept;
/// Whether v satisfies c (v finite is checked by the parser).
[[nodiscard]] bool satisfies(Constraint c, double v) noexcept;

/// Where a value of a parameter lives in a spec of its method.
using ParamRef = std::variant<double*, bool*, std::vector<controllers::Mode>*,
                              std::vector<std::complex<double>>*>;

struct ControllerParam {
  std::string_view key;   ///< the config key and the tune key
  std::string_view flag;  ///< the design flag, "--" + flag ("" when design has none)
  ParamKind kind;
  Constraint constraint;  ///< numbers only
  bool required;          ///< in the config file and on the design command line
  bool tunable;           ///< accepted by tune
  std::string_view unit;  ///< SI unit ("" when none)
  std::string_view help;
  std::string_view equation;         ///< where the paper defines it ("" when no paper does)
  ParamRef (*ref)(ControllerSpec&);  ///< the member it sets in a spec of its method
};

struct ControllerMethod {
  std::string_view name;     ///< "pid-alpha", "pi2d", "damping-injection", "ppf", "pvpf"
  std::string_view summary;  ///< one line, with the paper
  ControllerSpec (*make)();  ///< a spec of this method with the library's defaults
  std::span<const ControllerParam> params;
};

/// The five methods, in the order README lists them.
[[nodiscard]] std::span<const ControllerMethod> controller_methods() noexcept;
/// nullptr for an unknown name.
[[nodiscard]] const ControllerMethod* find_method(std::string_view name) noexcept;
/// The method names, for "one of: ..." messages.
[[nodiscard]] std::vector<std::string> method_names();
/// The parameters every method has (prewarp-hz, allow-low-margin), on ControllerSpec itself.
[[nodiscard]] std::span<const ControllerParam> common_params() noexcept;

/// The tune keys of a method: its tunable parameters, then the common tunable ones; empty for an
/// unknown method.
[[nodiscard]] std::vector<std::string> tune_keys(std::string_view method);
/// The tunable parameter `key` of `method`; nullptr when it is not one.
[[nodiscard]] const ControllerParam* find_tune_param(std::string_view method,
                                                     std::string_view key) noexcept;

/// The help text of a parameter with its unit and equation: "w0 of eq (1) [rad/s]".
[[nodiscard]] std::string help_text(const ControllerParam& p);

}  // namespace nanoloop::daemon
