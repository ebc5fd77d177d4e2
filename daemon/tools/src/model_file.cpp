#include "nanoloop/daemon/model_file.hpp"

#include <fmt/format.h>

#include <cmath>
#include <fstream>
#include <stdexcept>

namespace nanoloop::daemon {

using nlohmann::json;

std::string to_string(PlantModelKind k) {
  switch (k) {
    case PlantModelKind::kSecondOrder: return "second-order";
    case PlantModelKind::kModal: return "modal";
    case PlantModelKind::kMass: return "mass";
  }
  return "?";
}

namespace {

double finite(const json& m, const char* key, const std::string& source) {
  if (!m.contains(key)) throw std::invalid_argument(fmt::format("{}: model.{} is missing", source, key));
  const json& v = m[key];
  if (!v.is_number() || !std::isfinite(v.get<double>()))
    throw std::invalid_argument(fmt::format("{}: model.{} = {} is not a finite number", source, key, v.dump()));
  return v.get<double>();
}

double optional_finite(const json& m, const char* key) {
  return m.contains(key) && m[key].is_number() ? m[key].get<double>() : 0.0;
}

std::vector<std::array<double, 3>> rows(const json& m, const char* key, const std::string& source, bool required) {
  std::vector<std::array<double, 3>> out;
  if (!m.contains(key)) {
    if (required) throw std::invalid_argument(fmt::format("{}: model.{} is missing", source, key));
    return out;
  }
  const json& a = m[key];
  if (!a.is_array() || (required && a.empty()))
    throw std::invalid_argument(
        fmt::format("{}: model.{} = {} must be a non-empty list of [sigma2, a1, w2]", source, key, a.dump()));
  for (std::size_t i = 0; i < a.size(); ++i) {
    const json& row = a[i];
    bool ok = row.is_array() && row.size() == 3;
    for (std::size_t k = 0; ok && k < 3; ++k) ok = row[k].is_number() && std::isfinite(row[k].get<double>());
    if (!ok)
      throw std::invalid_argument(fmt::format("{}: model.{}[{}] = {} must be three finite numbers [sigma2, a1, w2]",
                                              source, key, i, row.dump()));
    out.push_back({row[0].get<double>(), row[1].get<double>(), row[2].get<double>()});
  }
  return out;
}

}  // namespace

json to_json(const ModelFile& m) {
  json j, se;
  j["kind"] = to_string(m.kind);
  switch (m.kind) {
    case PlantModelKind::kSecondOrder:
      j["plant-gain"] = m.plant_gain, j["plant-w0"] = m.plant_w0, j["plant-zeta"] = m.plant_zeta;
      se["plant-gain"] = m.plant_gain_std, se["plant-w0"] = m.plant_w0_std, se["plant-zeta"] = m.plant_zeta_std;
      break;
    case PlantModelKind::kModal:
      j["modes"] = m.modes;
      se["modes"] = m.modes_std;
      break;
    case PlantModelKind::kMass:
      j["mass"] = m.mass;
      se["mass"] = m.mass_std;
      break;
  }
  j["delay"] = m.delay;
  se["delay"] = m.delay_std;
  j["std_error"] = se;
  if (!m.axis.empty()) j["axis"] = m.axis;
  if (m.rate_hz > 0) j["rate_hz"] = m.rate_hz;
  if (!m.input_unit.empty() || !m.output_unit.empty()) j["units"] = {{"input", m.input_unit}, {"output", m.output_unit}};
  j["delay_includes_hold"] = m.delay_includes_hold;
  return j;
}

ModelFile model_from_json(const json& file, const std::string& source) {
  const json& m = file.is_object() && file.contains("model") && file["model"].is_object() ? file["model"] : file;
  if (!m.is_object()) throw std::invalid_argument(fmt::format("{}: not a model object", source));
  if (!m.contains("kind") || !m["kind"].is_string())
    throw std::invalid_argument(fmt::format("{}: model.kind is missing (one of second-order, modal, mass)", source));
  const std::string kind = m["kind"].get<std::string>();
  ModelFile p;
  const json se = m.contains("std_error") && m["std_error"].is_object() ? m["std_error"] : json::object();
  if (kind == "second-order") {
    p.kind = PlantModelKind::kSecondOrder;
    p.plant_gain = finite(m, "plant-gain", source);
    p.plant_w0 = finite(m, "plant-w0", source);
    p.plant_zeta = finite(m, "plant-zeta", source);
    p.plant_gain_std = optional_finite(se, "plant-gain");
    p.plant_w0_std = optional_finite(se, "plant-w0");
    p.plant_zeta_std = optional_finite(se, "plant-zeta");
  } else if (kind == "modal") {
    p.kind = PlantModelKind::kModal;
    p.modes = rows(m, "modes", source, true);
    p.modes_std = rows(se, "modes", source, false);
  } else if (kind == "mass") {
    p.kind = PlantModelKind::kMass;
    p.mass = finite(m, "mass", source);
    p.mass_std = optional_finite(se, "mass");
  } else {
    throw std::invalid_argument(fmt::format("{}: model.kind '{}' is not one of second-order, modal, mass", source, kind));
  }
  p.delay = finite(m, "delay", source);
  p.delay_std = optional_finite(se, "delay");
  if (m.contains("rate_hz")) p.rate_hz = finite(m, "rate_hz", source);
  if (m.contains("axis") && m["axis"].is_string()) p.axis = m["axis"].get<std::string>();
  if (m.contains("units") && m["units"].is_object()) {
    p.input_unit = m["units"].value("input", "");
    p.output_unit = m["units"].value("output", "");
  }
  if (m.contains("delay_includes_hold") && m["delay_includes_hold"].is_boolean())
    p.delay_includes_hold = m["delay_includes_hold"].get<bool>();
  return p;
}

void write_model_file(const ModelFile& m, const std::string& path) {
  std::ofstream out(path);
  if (!out) throw std::runtime_error(fmt::format("cannot write the model file '{}'", path));
  out << json{{"model", to_json(m)}}.dump(2) << "\n";
  if (!out) throw std::runtime_error(fmt::format("cannot write the model file '{}'", path));
}

ModelFile read_model_file(const std::string& path) {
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

}  // namespace nanoloop::daemon
