#include "nanoloop/daemon/controller_info.hpp"

#include <fmt/format.h>

#include <cmath>

#include "nanoloop/daemon/controller_params.hpp"

namespace nanoloop::daemon {

namespace c = nanoloop::controllers;
using nlohmann::json;

namespace {

void add_values(const ControllerParam& p, ControllerSpec& spec, std::vector<ParamValue>& out) {
  const std::string unit(p.unit);
  const std::string key(p.key);
  struct Visit {
    const std::string& key;
    const std::string& unit;
    std::vector<ParamValue>& out;
    void operator()(double* v) const { out.push_back({key, *v, unit}); }
    void operator()(bool* v) const { out.push_back({key, *v ? 1.0 : 0.0, unit}); }
    void operator()(std::vector<c::Mode>* modes) const {
      // paper 002 eq (2): sigma_i^2 / (s^2 + a1 s + w2); sigma2 in the plant's own units
      for (std::size_t i = 0; i < modes->size(); ++i) {
        const c::Mode& m = (*modes)[i];
        out.push_back({fmt::format("{}[{}].sigma2", key, i), m.sigma2, ""});
        out.push_back({fmt::format("{}[{}].a1", key, i), m.a1, "rad/s"});
        out.push_back({fmt::format("{}[{}].w2", key, i), m.w2, "rad^2/s^2"});
      }
    }
    void operator()(std::vector<std::complex<double>>* poles) const {
      for (std::size_t i = 0; i < poles->size(); ++i) {
        out.push_back({fmt::format("{}[{}].re", key, i), (*poles)[i].real(), unit});
        out.push_back({fmt::format("{}[{}].im", key, i), (*poles)[i].imag(), unit});
      }
    }
  };
  std::visit(Visit{key, unit, out}, p.ref(spec));
}

json finite_or_null(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

}  // namespace

std::vector<ParamValue> parameter_values(const ControllerSpec& spec) {
  ControllerSpec copy = spec;  // the tables address members of a mutable spec
  std::vector<ParamValue> out;
  if (const ControllerMethod* m = find_method(spec.method()))
    for (const ControllerParam& p : m->params) add_values(p, copy, out);
  for (const ControllerParam& p : common_params()) add_values(p, copy, out);
  return out;
}

std::string plant_kind(const std::string& method) {
  if (method == "pid-alpha") return "second-order";
  if (method == "damping-injection") return "mass";
  return "modes";
}

ControllerInfo make_controller_info(const ControllerSpec& spec, const DesignedController& designed,
                                    const c::RuntimeCoefficients& coefficients,
                                    std::vector<c::FilterSection> filters, double rate_hz,
                                    const AxisLimits& limits, double following_error_max,
                                    double saturation_max_s) {
  ControllerInfo i;
  i.method = spec.method();
  i.parameters = parameter_values(spec);
  i.coefficients = coefficients;
  i.filters = std::move(filters);
  i.rate_hz = rate_hz;
  i.limits = limits;
  i.output = coefficients.limits;
  i.following_error_max = following_error_max;
  i.saturation_max_s = saturation_max_s;
  i.plant_kind = plant_kind(i.method);
  i.plant = designed.plant;
  return i;
}

json to_json(const ControllerInfo& info) {
  json params = json::array();
  for (const ParamValue& p : info.parameters)
    params.push_back({{"key", p.key}, {"value", p.value}, {"unit", p.unit}});
  const c::RuntimeCoefficients& k = info.coefficients;
  const auto n = static_cast<std::size_t>(k.n);
  json A = json::array(), B = json::array(), C = json::array();
  for (std::size_t r = 0; r < n; ++r) {
    json row = json::array();
    for (std::size_t j = 0; j < n; ++j) row.push_back(k.A[r * n + j]);
    A.push_back(row);
    B.push_back({k.B[r * 2], k.B[r * 2 + 1]});
    C.push_back(k.C[r]);
  }
  json filters = json::array();
  for (const c::FilterSection& f : info.filters) {
    if (f.kind == c::FilterSection::Kind::kNotch)
      filters.push_back({{"kind", "notch"},
                         {"f_hz", f.f_hz},
                         {"depth_db", f.depth_db},
                         {"width_hz", f.width_hz},
                         {"text", f.describe()}});
    else
      filters.push_back(
          {{"kind", "low-pass"}, {"f_hz", f.f_hz}, {"zeta", f.zeta}, {"text", f.describe()}});
  }
  return {
      {"method", info.method},
      {"parameters", params},
      {"rate_hz", info.rate_hz},
      {"limits",
       {{"reference_min", finite_or_null(info.limits.ref_min)},
        {"reference_max", finite_or_null(info.limits.ref_max)},
        {"slew_per_s", finite_or_null(info.limits.slew_per_s)},
        {"output_min", finite_or_null(info.output.min)},
        {"output_max", finite_or_null(info.output.max)},
        {"following_error_max", info.following_error_max},
        {"saturation_max_s", info.saturation_max_s}}},
      {"coefficients",
       {{"order", k.n}, {"A", A}, {"B", B}, {"C", C}, {"D", {k.D[0], k.D[1]}}, {"dt_s", k.dt_s}}},
      {"filters", filters},
      {"plant",
       {{"kind", info.plant_kind},
        {"num", info.plant.num().ascending()},
        {"den", info.plant.den().ascending()},
        {"delay_s", info.plant.delay_s()}}}};
}

}  // namespace nanoloop::daemon
