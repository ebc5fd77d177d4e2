#include "nanoloop/daemon/gateway/controller_view.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/controllers/sampled_loop.hpp"
#include "nanoloop/daemon/safety_gate.hpp"

namespace nanoloop::daemon::gateway {

namespace c = nanoloop::controllers;
using nlohmann::json;

namespace {

/// Phases in degrees, continuous along the grid (the first in (-180, 180]).
std::vector<double> unwrapped_deg(const std::vector<c::Complex>& h) {
  std::vector<double> out;
  double prev = 0.0;
  for (std::size_t i = 0; i < h.size(); ++i) {
    double p = std::arg(h[i]) * 180.0 / M_PI;
    if (i > 0) p += 360.0 * std::round((prev - p) / 360.0);
    out.push_back(p);
    prev = p;
  }
  return out;
}

}  // namespace

json controller_view(const ControllerInfo& info, const ControllerViewOptions& o) {
  const c::RuntimeCoefficients& k = info.coefficients;
  const c::SampledLoop loop(info.plant, k);
  const c::SampledLoopAnalysis a = loop.analyze();
  json analysis = to_json(a);
  analysis["margins"] = margins_text(a);
  analysis["plant"] = info.plant.to_string();

  // Grid: a decade below the lowest plant or controller corner (at least 0.1 Hz), to just below
  // the Nyquist frequency, log-spaced.
  const double nyquist_hz = 0.5 / k.dt_s;
  double lowest_hz = nyquist_hz;
  for (const c::Complex& p : info.plant.poles())
    if (std::abs(p) > 0) lowest_hz = std::min(lowest_hz, std::abs(p) / (2 * M_PI));
  for (const double f : a.gain_crossovers_hz) lowest_hz = std::min(lowest_hz, f);
  const double f0 = std::max(0.1, std::pow(10.0, std::floor(std::log10(lowest_hz)) - 1.0));
  const double f1 = 0.999 * nyquist_hz;
  const int n =
      std::max(2, static_cast<int>(std::ceil(std::log10(f1 / f0) * o.points_per_decade)) + 1);
  std::vector<double> f_hz;
  std::vector<c::Complex> L, C, P;
  for (int i = 0; i < n; ++i) {
    const double f = f0 * std::pow(f1 / f0, static_cast<double>(i) / (n - 1));
    const double w = 2 * M_PI * f;
    f_hz.push_back(f);
    L.push_back(loop.L(w));
    C.push_back(loop.Cy(w));
    P.push_back(loop.P(w));
  }
  const auto mag_db = [](const std::vector<c::Complex>& h) {
    std::vector<double> m;
    for (const c::Complex& x : h) m.push_back(c::db(std::abs(x)));
    return m;
  };
  json bode = {{"f_hz", f_hz},
               {"loop_mag_db", mag_db(L)},
               {"loop_phase_deg", unwrapped_deg(L)},
               {"controller_mag_db", mag_db(C)},
               {"controller_phase_deg", unwrapped_deg(C)},
               {"plant_mag_db", mag_db(P)},
               {"plant_phase_deg", unwrapped_deg(P)}};

  // Step of the reference by 1 on the closed loop (plant, delay line, controller), from rest.
  // Long enough for 20 periods of the crossover (or 1000 samples without one).
  const c::StateSpace cl = loop.closed_loop();
  const double span_s =
      std::isfinite(a.crossover_hz) && a.crossover_hz > 0 ? 20.0 / a.crossover_hz : 1000.0 * k.dt_s;
  const int samples =
      std::clamp(static_cast<int>(std::ceil(span_s / k.dt_s)), 10, o.max_step_samples);
  const int stride = std::max(1, samples / o.max_step_points);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(cl.order());
  std::vector<double> t_s, y;
  for (int i = 0; i < samples; ++i) {
    const double yk = (cl.C * x)(0) + cl.D(0, 0);
    if (i % stride == 0) {
      t_s.push_back(i * k.dt_s);
      y.push_back(yk);
    }
    x = cl.A * x + cl.B.col(0);
  }
  json step = {{"t_s", t_s}, {"y", y}, {"samples", samples}, {"dt_s", k.dt_s}, {"reference", 1.0}};
  return {{"analysis", analysis}, {"bode", bode}, {"step", step}};
}

}  // namespace nanoloop::daemon::gateway
