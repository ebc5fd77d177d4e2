#include "nanoloop/daemon/measured_loop.hpp"

#include <fmt/format.h>

#include <cmath>
#include <limits>
#include <stdexcept>

#include "nanoloop/daemon/json_number.hpp"

namespace nanoloop::daemon {

namespace c = nanoloop::controllers;
using Complex = std::complex<double>;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double wrap180(double deg) {
  double m = std::fmod(deg + 180.0, 360.0);
  if (m <= 0) m += 360.0;
  return m - 180.0;  // (-180, 180]
}

nlohmann::json margin_json(const std::optional<c::Margin>& m) {
  if (!m) return nullptr;
  return {{"db", m->db}, {"frequency_hz", m->frequency_hz}};
}

}  // namespace

MeasuredMargins measured_margins(std::span<const double> f, std::span<const Complex> L) {
  if (f.size() != L.size())
    throw std::invalid_argument(
        fmt::format("measured loop: {} frequencies but {} values", f.size(), L.size()));
  if (f.size() < 2)
    throw std::invalid_argument(
        fmt::format("measured loop: {} line(s), at least 2 needed", f.size()));
  for (std::size_t k = 0; k < f.size(); ++k) {
    if (!(f[k] > 0) || !std::isfinite(f[k]) || (k > 0 && !(f[k] > f[k - 1])))
      throw std::invalid_argument(fmt::format(
          "measured loop: line {} at {} Hz (frequencies must be > 0 and ascending)", k, f[k]));
    if (!std::isfinite(L[k].real()) || !std::isfinite(L[k].imag()) || std::abs(L[k]) == 0.0)
      throw std::invalid_argument(
          fmt::format("measured loop: L at {} Hz is {}{:+}j", f[k], L[k].real(), L[k].imag()));
  }
  MeasuredMargins m;
  m.lines = static_cast<int>(f.size());
  m.f_min_hz = f.front();
  m.f_max_hz = f.back();
  m.crossover_hz = kNaN;
  m.phase_margin_deg = kNaN;
  // Unwrapped phase [deg] and log-magnitude per line.
  std::vector<double> ph(f.size()), g(f.size()), lf(f.size());
  for (std::size_t k = 0; k < f.size(); ++k) {
    ph[k] = std::arg(L[k]) * 180.0 / M_PI;
    if (k > 0) ph[k] = ph[k - 1] + wrap180(ph[k] - ph[k - 1]);
    g[k] = c::db(std::abs(L[k]));
    lf[k] = std::log(f[k]);
    const double s = c::db(1.0 / std::abs(1.0 + L[k]));
    if (k == 0 || s > m.peak_S_db) {
      m.peak_S_db = s;
      m.peak_S_hz = f[k];
    }
  }
  const auto at = [&](std::size_t k, double t) {
    return std::exp(lf[k] + t * (lf[k + 1] - lf[k]));
  };
  for (std::size_t k = 0; k + 1 < f.size(); ++k) {
    // Gain crossover inside [k, k+1) (an exact 0 dB line counts once, at its own frequency).
    if ((g[k] > 0) != (g[k + 1] > 0)) {
      const double t = g[k] / (g[k] - g[k + 1]);
      const double fx = at(k, t);
      const double pm = wrap180(180.0 + ph[k] + t * (ph[k + 1] - ph[k]));
      m.gain_crossovers_hz.push_back(fx);
      if (!std::isfinite(m.phase_margin_deg) || std::abs(pm) < std::abs(m.phase_margin_deg)) {
        m.phase_margin_deg = pm;
        m.crossover_hz = fx;
      }
    }
    // Phase crossovers: each -180 + 360 j between the two unwrapped phases.
    const double lo = std::min(ph[k], ph[k + 1]), hi = std::max(ph[k], ph[k + 1]);
    for (double p = -180.0 + 360.0 * std::ceil((lo + 180.0) / 360.0); p <= hi; p += 360.0) {
      if (p == ph[k + 1] && k + 2 < f.size()) continue;  // counted in the next interval
      const double t = ph[k + 1] == ph[k] ? 0.0 : (p - ph[k]) / (ph[k + 1] - ph[k]);
      const double fx = at(k, t);
      const double gx = g[k] + t * (g[k + 1] - g[k]);
      m.phase_crossovers_hz.push_back(fx);
      const c::Margin mg{std::abs(gx), fx};
      auto& slot = gx > 0 ? m.lower_gain_margin : m.upper_gain_margin;
      if (!slot || mg.db < slot->db) slot = mg;
    }
  }
  return m;
}

std::vector<Complex> measured_loop_gain(std::span<const double> freq_hz,
                                        std::span<const Complex> plant,
                                        const c::RuntimeCoefficients& rc) {
  if (freq_hz.size() != plant.size())
    throw std::invalid_argument(fmt::format("measured loop: {} frequencies but {} plant values",
                                            freq_hz.size(), plant.size()));
  std::vector<Complex> L(plant.size());
  for (std::size_t k = 0; k < plant.size(); ++k)
    L[k] = plant[k] *
           -c::frequency_response(rc, 2.0 * M_PI * freq_hz[k], 1);  // Cy = -(response from meas)
  return L;
}

MeasuredVerdict judge_measured(const MeasuredMargins& m, const GateFloors& floors) {
  MeasuredVerdict v;
  v.margins = m;
  std::vector<std::string> parts, low;
  if (std::isnan(m.phase_margin_deg)) {
    parts.push_back("no gain crossover in the measured band");
    low.push_back("no gain crossover in the measured band (the margins cannot be judged)");
  } else {
    // Signed: a negative margin is arg L past -180 deg at the crossover (with one crossover, an
    // unstable loop). Without the closed-loop poles a measurement cannot tell more, so it is
    // judged as it reads: below any floor.
    parts.push_back(fmt::format("phase margin {:.1f} deg at {:.1f} Hz{}", m.phase_margin_deg,
                                m.crossover_hz,
                                m.phase_margin_deg < 0 ? " (arg L is past -180 deg there)" : ""));
    if (m.phase_margin_deg < floors.phase_margin_deg)
      low.push_back(fmt::format("phase margin {:.1f} deg < {:.1f}", m.phase_margin_deg,
                                floors.phase_margin_deg));
  }
  parts.push_back(m.lower_gain_margin
                      ? fmt::format("lower gain margin {:.1f} dB at {:.1f} Hz",
                                    m.lower_gain_margin->db, m.lower_gain_margin->frequency_hz)
                      : std::string("lower gain margin: none in the band"));
  parts.push_back(m.upper_gain_margin
                      ? fmt::format("upper gain margin {:.1f} dB at {:.1f} Hz",
                                    m.upper_gain_margin->db, m.upper_gain_margin->frequency_hz)
                      : std::string("upper gain margin: none in the band"));
  parts.push_back(fmt::format("peak |S| {:.1f} dB at {:.1f} Hz", m.peak_S_db, m.peak_S_hz));
  if (m.lower_gain_margin && m.lower_gain_margin->db < floors.lower_gain_margin_db)
    low.push_back(fmt::format("lower gain margin {:.1f} dB < {:.1f}", m.lower_gain_margin->db,
                              floors.lower_gain_margin_db));
  if (m.upper_gain_margin && m.upper_gain_margin->db < floors.upper_gain_margin_db)
    low.push_back(fmt::format("upper gain margin {:.1f} dB < {:.1f}", m.upper_gain_margin->db,
                              floors.upper_gain_margin_db));
  const std::string where =
      fmt::format("measured loop on {} lines {:.4g} .. {:.4g} Hz", m.lines, m.f_min_hz, m.f_max_hz);
  v.accepted = low.empty();
  v.text = v.accepted ? fmt::format("measured margins above the floors: {}; {}", where,
                                    fmt::join(parts, ", "))
                      : fmt::format("measured margins below the floors: {}; {}; {}",
                                    fmt::join(low, ", "), where, fmt::join(parts, ", "));
  return v;
}

nlohmann::json to_json(const MeasuredMargins& m) {
  return {{"lines", m.lines},
          {"band_hz", {m.f_min_hz, m.f_max_hz}},
          {"crossover_hz", json_number(m.crossover_hz)},
          {"phase_margin_deg", json_number(m.phase_margin_deg)},
          {"gain_crossovers_hz", m.gain_crossovers_hz},
          {"phase_crossovers_hz", m.phase_crossovers_hz},
          {"lower_gain_margin", margin_json(m.lower_gain_margin)},
          {"upper_gain_margin", margin_json(m.upper_gain_margin)},
          {"peak_S_db", m.peak_S_db},
          {"peak_S_hz", m.peak_S_hz}};
}

}  // namespace nanoloop::daemon
