#pragma once
// A controller as the configuration names it: a method of the design library with its design
// parameters (the same as `nanoloop design METHOD`), designed outside the RT thread into a
// continuous TwoDof, then discretized at the loop rate.

#include <string>
#include <variant>

#include "nanoloop/controllers/damping_injection.hpp"
#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/filters.hpp"
#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/pid_alpha.hpp"
#include "nanoloop/controllers/positive_feedback.hpp"

namespace nanoloop::daemon {

struct ControllerSpec {
  std::variant<controllers::PidAlphaSpec, controllers::Pi2dSpec, controllers::DampingInjectionSpec,
               controllers::PositiveFeedbackSpec>
      spec;
  double prewarp_hz = 0.0;  ///< Tustin prewarp frequency; 0: plain Tustin
  /// The stability gate accepts margins below its floors (never an unstable loop).
  bool allow_low_margin = false;

  [[nodiscard]] std::string method() const;
};

struct DesignedController {
  std::string method;
  controllers::TwoDof two_dof;          ///< continuous controller
  controllers::TransferFunction plant;  ///< the design's plant model (for analysis)
};

/// Runs the design rule. Throws std::invalid_argument with the design library's message.
[[nodiscard]] DesignedController design_controller(const ControllerSpec& spec);

/// One entry of an axis's `filters:` list (README "Notch and low-pass filters"): a section as
/// written, or `notch: auto`.
struct FilterEntry {
  bool auto_notch = false;
  controllers::FilterSection section;  ///< when !auto_notch
};

/// The sections in series with this design's output: the written ones as they are, and for
/// `notch: auto` the notches controllers::auto_notches() places on the lightly damped modes of
/// the design's plant model above the loop's first gain crossover (none if it has no such mode).
/// Throws std::invalid_argument.
[[nodiscard]] std::vector<controllers::FilterSection> resolve_filters(
    const std::vector<FilterEntry>& filters, const DesignedController& designed, double dt_s);

/// The designed controller as the RT loop runs it: Tustin at dt_s (prewarped at the spec's
/// prewarp_hz), followed by the filter sections (resolve_filters() of the axis's entries for this
/// design), within the output limits. Throws std::invalid_argument.
[[nodiscard]] controllers::RuntimeCoefficients discretize_controller(
    const ControllerSpec& spec, const DesignedController& designed, double dt_s,
    controllers::OutputLimits limits, const std::vector<controllers::FilterSection>& filters = {});

}  // namespace nanoloop::daemon
