#include "nanoloop/daemon/controller_params.hpp"

#include <fmt/format.h>

#include <array>

namespace nanoloop::daemon {

namespace c = nanoloop::controllers;

namespace {

using K = ParamKind;
using C = Constraint;

template <class Spec>
Spec& as(ControllerSpec& s) {
  return std::get<Spec>(s.spec);
}

// ---- pid-alpha (paper 000) ----------------------------------------------------------------------
constexpr std::array kPidAlpha{
    ControllerParam{"plant-gain", "plant-gain", K::kNumber, C::kPositive, true, true, "", "K of",
                    "eq (1)",
                    [](ControllerSpec& s) -> ParamRef { return &as<c::PidAlphaSpec>(s).plant.K; }},
    ControllerParam{
        "plant-w0", "plant-w0", K::kNumber, C::kPositive, true, true, "rad/s", "w0 of", "eq (1)",
        [](ControllerSpec& s) -> ParamRef { return &as<c::PidAlphaSpec>(s).plant.w0_rad_s; }},
    ControllerParam{
        "plant-zeta", "plant-zeta", K::kNumber, C::kNonNegative, true, true, "", "zeta of",
        "eq (1)", [](ControllerSpec& s) -> ParamRef { return &as<c::PidAlphaSpec>(s).plant.zeta; }},
    ControllerParam{
        "delay", "delay", K::kNumber, C::kNonNegative, false, true, "s", "dead time T of", "eq (8)",
        [](ControllerSpec& s) -> ParamRef { return &as<c::PidAlphaSpec>(s).plant.delay_s; }},
    ControllerParam{
        "mass-factor", "mass-factor", K::kNumber, C::kPositive, false, true, "",
        "analyse with the moving mass scaled (1.5 = +50 %)", "",
        [](ControllerSpec& s) -> ParamRef { return &as<c::PidAlphaSpec>(s).plant.mass_factor; }},
    ControllerParam{"fc-hz", "fc-hz", K::kNumber, C::kPositive, true, true, "Hz",
                    "target crossover", "",
                    [](ControllerSpec& s) -> ParamRef { return &as<c::PidAlphaSpec>(s).fc_hz; }},
    ControllerParam{"alpha", "alpha", K::kNumber, C::kAny, true, true, "",
                    "the tuning parameter, > 1, of", "eq (3)",
                    [](ControllerSpec& s) -> ParamRef { return &as<c::PidAlphaSpec>(s).alpha; }},
    ControllerParam{
        "i-taming-hz", "i-taming-hz", K::kNumber, C::kNonNegative, false, true, "Hz",
        "replace the integrator by a pole at this frequency (0: pure integrator)", "",
        [](ControllerSpec& s) -> ParamRef { return &as<c::PidAlphaSpec>(s).i_taming_hz; }},
};

// ---- pi2d (paper 002) ---------------------------------------------------------------------------
constexpr std::array kPi2d{
    ControllerParam{"modes", "mode", K::kModes, C::kAny, true, false, "",
                    "SIGMA2,A1,W2 of a mode; repeat; the first is the design mode, all are the "
                    "analysis plant, of",
                    "eq (2)",
                    [](ControllerSpec& s) -> ParamRef { return &as<c::Pi2dSpec>(s).modes; }},
    ControllerParam{"delay", "delay", K::kNumber, C::kNonNegative, false, true, "s",
                    "dead time tau of", "eq (3)",
                    [](ControllerSpec& s) -> ParamRef { return &as<c::Pi2dSpec>(s).delay_s; }},
    ControllerParam{"radius-ratio", "radius-ratio", K::kNumber, C::kPositive, false, true, "",
                    "Butterworth radius R / w1 (default 1)", "",
                    [](ControllerSpec& s) -> ParamRef { return &as<c::Pi2dSpec>(s).radius_ratio; }},
    ControllerParam{"ignore-delay", "ignore-delay", K::kFlag, C::kAny, false, true, "",
                    "design as if tau = 0 (the analysis keeps tau), with", "eqs (8)-(9)",
                    [](ControllerSpec& s) -> ParamRef { return &as<c::Pi2dSpec>(s).ignore_delay; }},
    ControllerParam{"poles", "pole", K::kPoles, C::kAny, false, false, "rad/s",
                    "RE,IM of a closed-loop pole; give all 6 instead of the Butterworth set", "",
                    [](ControllerSpec& s) -> ParamRef { return &as<c::Pi2dSpec>(s).poles; }},
};

// ---- damping-injection (paper 001) --------------------------------------------------------------
constexpr std::array kDampingInjection{
    ControllerParam{
        "mass", "mass", K::kNumber, C::kPositive, true, true, "kg",
        "plant mass m (or an inertia J in kg m^2)", "",
        [](ControllerSpec& s) -> ParamRef { return &as<c::DampingInjectionSpec>(s).mass_kg; }},
    ControllerParam{
        "zeta", "zeta", K::kNumber, C::kPositive, true, true, "",
        "damping ratio (0.7..1 recommended) of", "eq (16)",
        [](ControllerSpec& s) -> ParamRef { return &as<c::DampingInjectionSpec>(s).zeta; }},
    ControllerParam{
        "A", "A", K::kNumber, C::kPositive, true, true, "", "scaling parameter A, > 1, of",
        "eq (16)", [](ControllerSpec& s) -> ParamRef { return &as<c::DampingInjectionSpec>(s).A; }},
    ControllerParam{
        "vmax", "vmax", K::kNumber, C::kPositive, true, true, "m/s", "maximum set-point velocity",
        "", [](ControllerSpec& s) -> ParamRef { return &as<c::DampingInjectionSpec>(s).vmax; }},
    ControllerParam{
        "emax", "emax", K::kNumber, C::kPositive, true, true, "m", "allowed motion error", "",
        [](ControllerSpec& s) -> ParamRef { return &as<c::DampingInjectionSpec>(s).emax; }},
};

// ---- ppf / pvpf (paper 002 eqs 24-25) -----------------------------------------------------------
constexpr ControllerParam kPfModes{
    "modes",   "mode",
    K::kModes, C::kAny,
    true,      false,
    "",        "SIGMA2,A1,W2 of a plant mode; repeat, of",
    "eq (2)",  [](ControllerSpec& s) -> ParamRef { return &as<c::PositiveFeedbackSpec>(s).modes; }};
constexpr ControllerParam kPfDelay{"delay",
                                   "delay",
                                   K::kNumber,
                                   C::kNonNegative,
                                   false,
                                   true,
                                   "s",
                                   "plant dead time",
                                   "",
                                   [](ControllerSpec& s) -> ParamRef { return &as<c::PositiveFeedbackSpec>(s).delay_s; }};
constexpr ControllerParam kPfKt{
    "ct-gain",  "ct-gain",
    K::kNumber, C::kPositive,
    true,       true,
    "",         "kt of Ct(s) = kt/s,",
    "eq (24)",  [](ControllerSpec& s) -> ParamRef { return &as<c::PositiveFeedbackSpec>(s).kt; }};
constexpr ControllerParam kPfN1{
    "cd-n1",    "cd-n1",
    K::kNumber, C::kAny,
    true,       true,
    "",         "Cd numerator s coefficient,",
    "eq (25)",  [](ControllerSpec& s) -> ParamRef { return &as<c::PositiveFeedbackSpec>(s).n1; }};
constexpr ControllerParam kPfN0{
    "cd-n0",
    "cd-n0",
    K::kNumber,
    C::kAny,
    true,
    true,
    "",
    "Cd numerator constant,",
    "eqs (24)-(25)",
    [](ControllerSpec& s) -> ParamRef { return &as<c::PositiveFeedbackSpec>(s).n0; }};
constexpr ControllerParam kPfD1{
    "cd-d1",
    "cd-d1",
    K::kNumber,
    C::kPositive,
    true,
    true,
    "",
    "Cd denominator s coefficient,",
    "eqs (24)-(25)",
    [](ControllerSpec& s) -> ParamRef { return &as<c::PositiveFeedbackSpec>(s).d1; }};
constexpr ControllerParam kPfD0{
    "cd-d0",
    "cd-d0",
    K::kNumber,
    C::kPositive,
    true,
    true,
    "",
    "Cd denominator constant,",
    "eqs (24)-(25)",
    [](ControllerSpec& s) -> ParamRef { return &as<c::PositiveFeedbackSpec>(s).d0; }};
constexpr std::array kPpf{kPfModes, kPfDelay, kPfKt, kPfN0, kPfD1, kPfD0};
constexpr std::array kPvpf{kPfModes, kPfDelay, kPfKt, kPfN1, kPfN0, kPfD1, kPfD0};

// ---- every method -------------------------------------------------------------------------------
constexpr std::array kCommon{
    ControllerParam{"prewarp-hz", "", K::kNumber, C::kNonNegative, false, true, "Hz",
                    "Tustin prewarp frequency (0: plain Tustin)", "",
                    [](ControllerSpec& s) -> ParamRef { return &s.prewarp_hz; }},
    ControllerParam{"allow-low-margin", "", K::kFlag, C::kAny, false, false, "",
                    "the stability gate accepts margins below its floors (never an unstable loop)",
                    "", [](ControllerSpec& s) -> ParamRef { return &s.allow_low_margin; }},
};

ControllerSpec make_pid_alpha() { return {c::PidAlphaSpec{}}; }
ControllerSpec make_pi2d() { return {c::Pi2dSpec{}}; }
ControllerSpec make_damping_injection() { return {c::DampingInjectionSpec{}}; }
ControllerSpec make_ppf() {
  c::PositiveFeedbackSpec s;
  s.kind = c::PositiveFeedbackKind::kPpf;
  return {s};
}
ControllerSpec make_pvpf() {
  c::PositiveFeedbackSpec s;
  s.kind = c::PositiveFeedbackKind::kPvpf;
  return {s};
}

const std::array kMethods{
    ControllerMethod{"pid-alpha",
                     "PID-alpha loop shaping (paper 000) for a mass-spring-damper plant",
                     make_pid_alpha, kPidAlpha},
    ControllerMethod{"pi2d", "2DOF-PI2D pole placement with delay compensation (paper 002)",
                     make_pi2d, kPi2d},
    ControllerMethod{"damping-injection",
                     "damping-injection impedance control tuned by PID rules (paper 001)",
                     make_damping_injection, kDampingInjection},
    ControllerMethod{"ppf", "positive position feedback with integral tracking (paper 002 eq 24)",
                     make_ppf, kPpf},
    ControllerMethod{
        "pvpf", "positive velocity and position feedback with integral tracking (paper 002 eq 25)",
        make_pvpf, kPvpf},
};

}  // namespace

std::string_view allowed_text(Constraint k) noexcept {
  switch (k) {
    case Constraint::kPositive:
      return "> 0";
    case Constraint::kNonNegative:
      return ">= 0";
    case Constraint::kAny:
      break;
  }
  return "any finite number";
}

bool satisfies(Constraint k, double v) noexcept {
  switch (k) {
    case Constraint::kPositive:
      return v > 0.0;
    case Constraint::kNonNegative:
      return v >= 0.0;
    case Constraint::kAny:
      break;
  }
  return true;
}

std::span<const ControllerMethod> controller_methods() noexcept { return kMethods; }

const ControllerMethod* find_method(std::string_view name) noexcept {
  for (const ControllerMethod& m : kMethods)
    if (m.name == name) return &m;
  return nullptr;
}

std::vector<std::string> method_names() {
  std::vector<std::string> out;
  for (const ControllerMethod& m : kMethods) out.emplace_back(m.name);
  return out;
}

std::span<const ControllerParam> common_params() noexcept { return kCommon; }

std::vector<std::string> tune_keys(std::string_view method) {
  std::vector<std::string> out;
  const ControllerMethod* m = find_method(method);
  if (m == nullptr) return out;
  for (const ControllerParam& p : m->params)
    if (p.tunable) out.emplace_back(p.key);
  for (const ControllerParam& p : kCommon)
    if (p.tunable) out.emplace_back(p.key);
  return out;
}

const ControllerParam* find_tune_param(std::string_view method, std::string_view key) noexcept {
  const ControllerMethod* m = find_method(method);
  if (m == nullptr) return nullptr;
  for (const ControllerParam& p : m->params)
    if (p.tunable && p.key == key) return &p;
  for (const ControllerParam& p : kCommon)
    if (p.tunable && p.key == key) return &p;
  return nullptr;
}

std::string help_text(const ControllerParam& p) {
  std::string h(p.help);
  if (!p.equation.empty()) h += fmt::format(" {}", p.equation);
  if (!p.unit.empty()) h += fmt::format(" [{}]", p.unit);
  return h;
}

}  // namespace nanoloop::daemon
