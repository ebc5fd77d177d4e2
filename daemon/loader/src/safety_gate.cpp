#include "nanoloop/daemon/safety_gate.hpp"

#include <fmt/format.h>

#include <cmath>
#include <vector>

#include "nanoloop/daemon/json_number.hpp"

namespace nanoloop::daemon {

namespace c = nanoloop::controllers;

namespace {

std::string pole_text(const c::SampledPole& p) {
  return fmt::format("z = {:.6g}{:+.6g}j (|z| = {:.6f}: {:.4g} Hz, damping {:.3g})", p.z.real(),
                     p.z.imag(), p.magnitude, p.frequency_hz, p.damping);
}

nlohmann::json margin_json(const std::optional<c::Margin>& m) {
  if (!m) return nullptr;
  return {{"db", m->db}, {"frequency_hz", m->frequency_hz}};
}

}  // namespace

nlohmann::json to_json(const GateVerdict& v) {
  nlohmann::json j = to_json(v.analysis);
  j["accepted"] = v.accepted;
  j["low_margin"] = v.low_margin;
  j["verdict"] = v.text;
  return j;
}

nlohmann::json to_json(const c::SampledLoopAnalysis& a) {
  nlohmann::json poles = nlohmann::json::array();
  for (const c::SampledPole& p : a.poles)
    poles.push_back({{"re", p.z.real()},
                     {"im", p.z.imag()},
                     {"abs", p.magnitude},
                     {"frequency_hz", json_number(p.frequency_hz)},
                     {"damping", p.damping}});
  return {{"rate_hz", 1.0 / a.dt_s},
          {"delay_s", a.delay_s},
          {"stable", a.stable},
          {"spectral_radius", a.spectral_radius},
          {"crossover_hz", json_number(a.crossover_hz)},
          {"phase_margin_deg", json_number(a.phase_margin_deg)},
          {"gain_crossovers_hz", a.gain_crossovers_hz},
          {"phase_crossovers_hz", a.phase_crossovers_hz},
          {"lower_gain_margin", margin_json(a.lower_gain_margin)},
          {"upper_gain_margin", margin_json(a.upper_gain_margin)},
          {"peak_S_db", a.peak_S_db},
          {"peak_S_hz", a.peak_S_hz},
          {"peak_T_db", a.peak_T_db},
          {"poles", poles}};
}

std::string margins_text(const c::SampledLoopAnalysis& a) {
  std::vector<std::string> parts;
  if (std::isnan(a.phase_margin_deg)) {
    parts.push_back("no gain crossover (|L| < 1 or > 1 everywhere)");
  } else {
    std::string pm = fmt::format("phase margin {:.1f} deg at {:.1f} Hz",
                                 std::abs(a.phase_margin_deg), a.crossover_hz);
    std::vector<std::string> notes;
    if (a.gain_crossovers_hz.size() > 1)
      notes.push_back(fmt::format("the smallest of {} crossovers", a.gain_crossovers_hz.size()));
    if (a.phase_margin_deg < 0)
      notes.push_back("on the lead side: a phase lead of that much would reach -1");
    if (!notes.empty()) pm += fmt::format(" ({})", fmt::join(notes, "; "));
    parts.push_back(pm);
  }
  parts.push_back(a.lower_gain_margin
                      ? fmt::format("lower gain margin {:.1f} dB at {:.1f} Hz",
                                    a.lower_gain_margin->db, a.lower_gain_margin->frequency_hz)
                      : std::string("lower gain margin: none (gain may drop freely)"));
  parts.push_back(a.upper_gain_margin
                      ? fmt::format("upper gain margin {:.1f} dB at {:.1f} Hz",
                                    a.upper_gain_margin->db, a.upper_gain_margin->frequency_hz)
                      : std::string("upper gain margin: none below the Nyquist frequency"));
  parts.push_back(fmt::format("peak |S| {:.1f} dB at {:.1f} Hz", a.peak_S_db, a.peak_S_hz));
  return fmt::format("{}", fmt::join(parts, ", "));
}

GateVerdict judge_controller(const GatePlant& plant, const c::RuntimeCoefficients& coeffs,
                             const GateFloors& floors, bool allow_low_margin) {
  const c::SampledLoop loop(plant.model, coeffs, plant.computation_delay_s);
  GateVerdict v;
  v.analysis = loop.analyze();
  const c::SampledLoopAnalysis& a = v.analysis;
  v.stable = a.stable;
  const std::string where =
      fmt::format("sampled loop at {:.6g} Hz (hold and {:.3g} us dead time included) on {}",
                  1.0 / a.dt_s, a.delay_s * 1e6, plant.source);
  if (!a.stable) {
    std::vector<std::string> out;
    for (const c::SampledPole& p : a.poles)
      if (p.magnitude >= 1.0) out.push_back(pole_text(p));
    v.text =
        fmt::format("unstable: the {} has {} closed-loop pole(s) on or outside the unit circle: {}",
                    where, out.size(), fmt::join(out, "; "));
    return v;
  }
  std::vector<std::string> low;
  if (!std::isnan(a.phase_margin_deg) && std::abs(a.phase_margin_deg) < floors.phase_margin_deg)
    low.push_back(fmt::format("phase margin {:.1f} deg < {:.1f}", std::abs(a.phase_margin_deg),
                              floors.phase_margin_deg));
  if (a.lower_gain_margin && a.lower_gain_margin->db < floors.lower_gain_margin_db)
    low.push_back(fmt::format("lower gain margin {:.1f} dB < {:.1f}", a.lower_gain_margin->db,
                              floors.lower_gain_margin_db));
  if (a.upper_gain_margin && a.upper_gain_margin->db < floors.upper_gain_margin_db)
    low.push_back(fmt::format("upper gain margin {:.1f} dB < {:.1f}", a.upper_gain_margin->db,
                              floors.upper_gain_margin_db));
  v.low_margin = !low.empty();
  v.accepted = !v.low_margin || allow_low_margin;
  if (!v.low_margin) {
    v.text = fmt::format("stable: {}; {}", where, margins_text(a));
  } else if (allow_low_margin) {
    v.text = fmt::format(
        "stable, LOW MARGIN accepted on request (allow-low-margin / --force): {}: {}; {}",
        fmt::join(low, ", "), where, margins_text(a));
  } else {
    v.text = fmt::format(
        "margins below the floors: {}; {}; {} (say allow-low-margin: true under the controller, or "
        "--force on the command, to accept it anyway)",
        fmt::join(low, ", "), where, margins_text(a));
  }
  return v;
}

}  // namespace nanoloop::daemon
