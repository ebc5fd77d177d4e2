#include "nanoloop/daemon/model_file.hpp"

#include <fmt/format.h>

#include <cmath>
#include <fstream>
#include <stdexcept>

namespace nanoloop::daemon {

namespace ci = nanoloop::controllers::ident;
using nlohmann::json;

std::string_view model_kind_name(ci::ModelKind kind) {
  switch (kind) {
    case ci::ModelKind::kSecondOrder: return "second-order";
    case ci::ModelKind::kModal: return "modal";
    case ci::ModelKind::kMass: return "mass";
  }
  return "?";
}

namespace {

double finite(const json& model, const char* key, const std::string& source) {
  if (!model.contains(key)) throw std::invalid_argument(fmt::format("{}: model.{} is missing", source, key));
  const json& v = model[key];
  if (!v.is_number() || !std::isfinite(v.get<double>()))
    throw std::invalid_argument(
        fmt::format("{}: model.{} = {} is not a finite number", source, key, v.dump()));
  return v.get<double>();
}

}  // namespace

PlantModel model_from_json(const json& file, const std::string& source) {
  if (!file.is_object() || !file.contains("model") || !file["model"].is_object())
    throw std::invalid_argument(fmt::format("{}: no \"model\" object (a file written by nanoloop identify --save)", source));
  const json& m = file["model"];
  if (!m.contains("kind") || !m["kind"].is_string())
    throw std::invalid_argument(
        fmt::format("{}: model.kind is missing (one of second-order, modal, mass)", source));
  const std::string kind = m["kind"].get<std::string>();
  PlantModel p;
  if (kind == "second-order") {
    p.kind = ci::ModelKind::kSecondOrder;
    p.second_order.K = finite(m, "plant-gain", source);
    p.second_order.w0_rad_s = finite(m, "plant-w0", source);
    p.second_order.zeta = finite(m, "plant-zeta", source);
  } else if (kind == "modal") {
    p.kind = ci::ModelKind::kModal;
    if (!m.contains("modes")) throw std::invalid_argument(fmt::format("{}: model.modes is missing", source));
    const json& modes = m["modes"];
    if (!modes.is_array() || modes.empty())
      throw std::invalid_argument(fmt::format(
          "{}: model.modes = {} must be a non-empty list of [sigma2, a1, w2]", source, modes.dump()));
    for (std::size_t i = 0; i < modes.size(); ++i) {
      const json& row = modes[i];
      bool ok = row.is_array() && row.size() == 3;
      for (std::size_t k = 0; ok && k < 3; ++k) ok = row[k].is_number() && std::isfinite(row[k].get<double>());
      if (!ok)
        throw std::invalid_argument(fmt::format(
            "{}: model.modes[{}] = {} must be three finite numbers [sigma2, a1, w2]", source, i, row.dump()));
      p.modes.push_back({row[0].get<double>(), row[1].get<double>(), row[2].get<double>()});
    }
  } else if (kind == "mass") {
    p.kind = ci::ModelKind::kMass;
    p.mass_kg = finite(m, "mass", source);
  } else {
    throw std::invalid_argument(
        fmt::format("{}: model.kind '{}' is not one of second-order, modal, mass", source, kind));
  }
  p.delay_s = finite(m, "delay", source);
  p.second_order.delay_s = p.delay_s;
  if (m.contains("rate_hz")) p.rate_hz = finite(m, "rate_hz", source);
  if (m.contains("axis") && m["axis"].is_string()) p.axis = m["axis"].get<std::string>();
  return p;
}

PlantModel read_model_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(fmt::format("cannot read the model file '{}'", path));
  json j;
  try {
    j = json::parse(in);
  } catch (const json::exception& e) {
    throw std::invalid_argument(fmt::format("{}: not JSON: {}", path, e.what()));
  }
  return model_from_json(j, path);
}

json model_json(const ci::FitResult& fit, double rate_hz, const std::string& axis) {
  json m, se;
  m["kind"] = std::string(model_kind_name(fit.kind));
  const auto value = [&](std::size_t i) { return fit.parameters.at(i).value; };
  const auto err = [&](std::size_t i) { return fit.parameters.at(i).std_error; };
  switch (fit.kind) {
    case ci::ModelKind::kSecondOrder:
      m["plant-gain"] = value(0), se["plant-gain"] = err(0);
      m["plant-w0"] = value(1), se["plant-w0"] = err(1);
      m["plant-zeta"] = value(2), se["plant-zeta"] = err(2);
      break;
    case ci::ModelKind::kModal: {
      // parameters: sigma2_i, a1_i, w2_i per mode, in the order of fit.modes, then the delay.
      json modes = json::array(), modes_se = json::array();
      for (std::size_t i = 0; i < fit.modes.size(); ++i) {
        const controllers::Mode& mode = fit.modes[i];
        modes.push_back({mode.sigma2, mode.a1, mode.w2});
        modes_se.push_back({err(3 * i), err(3 * i + 1), err(3 * i + 2)});
      }
      m["modes"] = modes;
      se["modes"] = modes_se;
      break;
    }
    case ci::ModelKind::kMass:
      m["mass"] = value(0), se["mass"] = err(0);
      break;
  }
  m["delay"] = fit.delay_s;
  se["delay"] = fit.parameters.back().std_error;
  m["std_error"] = se;
  if (rate_hz > 0) m["rate_hz"] = rate_hz;
  if (!axis.empty()) m["axis"] = axis;
  return m;
}

}  // namespace nanoloop::daemon
