#include "nanoloop/daemon/controller_spec.hpp"

#include <algorithm>
#include <cmath>

#include "nanoloop/controllers/analysis.hpp"

namespace nanoloop::daemon {

namespace c = nanoloop::controllers;

std::string ControllerSpec::method() const {
  struct Name {
    std::string operator()(const c::PidAlphaSpec&) const { return "pid-alpha"; }
    std::string operator()(const c::Pi2dSpec&) const { return "pi2d"; }
    std::string operator()(const c::DampingInjectionSpec&) const { return "damping-injection"; }
    std::string operator()(const c::PositiveFeedbackSpec& s) const {
      return s.kind == c::PositiveFeedbackKind::kPpf ? "ppf" : "pvpf";
    }
  };
  return std::visit(Name{}, spec);
}

DesignedController design_controller(const ControllerSpec& spec) {
  struct Design {
    DesignedController operator()(const c::PidAlphaSpec& s) const {
      const c::PidAlphaDesign d = c::design_pid_alpha(s);
      return {"pid-alpha", d.two_dof(), d.plant};
    }
    DesignedController operator()(const c::Pi2dSpec& s) const {
      const c::Pi2dDesign d = c::design_pi2d(s);
      return {"pi2d", d.two_dof(), d.plant};
    }
    DesignedController operator()(const c::DampingInjectionSpec& s) const {
      const c::DampingInjectionDesign d = c::design_damping_injection(s);
      return {"damping-injection", d.two_dof(), d.plant};
    }
    DesignedController operator()(const c::PositiveFeedbackSpec& s) const {
      const c::PositiveFeedbackDesign d = c::design_positive_feedback(s);
      return {s.kind == c::PositiveFeedbackKind::kPpf ? "ppf" : "pvpf", d.two_dof(), d.plant};
    }
  };
  return std::visit(Design{}, spec.spec);
}

std::vector<c::FilterSection> resolve_filters(const std::vector<FilterEntry>& filters,
                                              const DesignedController& designed, double dt_s) {
  std::vector<c::FilterSection> out;
  for (const FilterEntry& f : filters) {
    if (!f.auto_notch) {
      out.push_back(f.section);
      continue;
    }
    // Modes above the first gain crossover are the ones the design does not shape.
    const c::LoopAnalysis la = c::Loop(designed.plant, designed.two_dof).analyze();
    const double first_crossover_hz =
        la.gain_crossovers_hz.empty()
            ? 0.0
            : *std::min_element(la.gain_crossovers_hz.begin(), la.gain_crossovers_hz.end());
    for (const c::FilterSection& n : c::auto_notches(designed.plant, first_crossover_hz, dt_s))
      out.push_back(n);
  }
  return out;
}

c::RuntimeCoefficients discretize_controller(const ControllerSpec& spec,
                                             const DesignedController& designed, double dt_s,
                                             c::OutputLimits limits,
                                             const std::vector<c::FilterSection>& filters) {
  return c::with_filters(
      c::discretize(designed.two_dof, dt_s, limits, 2.0 * M_PI * spec.prewarp_hz), filters);
}

}  // namespace nanoloop::daemon
