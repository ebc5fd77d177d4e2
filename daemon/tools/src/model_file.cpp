#include "nanoloop/daemon/model_file.hpp"

#include <fmt/format.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <stdexcept>

#include "nanoloop/daemon/json_number.hpp"

namespace nanoloop::daemon {

using nlohmann::json;

namespace {
constexpr const char* kDelayNote =
    "the delay is the fitted one of the sampled loop: the plant's own dead time plus the hold's "
    "half "
    "sample T/2; give it to the design rules as it is";

[[noreturn]] void bad(const std::string& source, const std::string& key, const std::string& what) {
  throw std::invalid_argument(fmt::format("{}: {}: {}", source, key, what));
}

double number(const json& o, const std::string& source, const std::string& key, bool positive,
              bool required = true) {
  if (!o.contains(key)) {
    if (!required) return 0.0;
    bad(source, key, "missing");
  }
  const json& v = o.at(key);
  if (v.is_null() && !required) return 0.0;
  if (!v.is_number()) bad(source, key, fmt::format("{} is not a number", v.dump()));
  const double x = v.get<double>();
  if (!std::isfinite(x)) bad(source, key, fmt::format("{} is not finite", v.dump()));
  if (positive && !(x > 0.0))
    bad(source, key, fmt::format("{} is not allowed (must be > 0)", v.dump()));
  if (!positive && x < 0.0)
    bad(source, key, fmt::format("{} is not allowed (must be >= 0)", v.dump()));
  return x;
}

std::vector<std::array<double, 3>> modes(const json& o, const std::string& source,
                                         const std::string& key, bool required) {
  std::vector<std::array<double, 3>> out;
  if (!o.contains(key) || o.at(key).is_null()) {
    if (required) bad(source, key, "missing (a list of [sigma2, a1, w2])");
    return out;
  }
  const json& v = o.at(key);
  if (!v.is_array() || (required && v.empty()))
    bad(source, key, fmt::format("{} is not a non-empty list of [sigma2, a1, w2]", v.dump()));
  for (std::size_t i = 0; i < v.size(); ++i) {
    const json& m = v[i];
    const std::string where = fmt::format("{}[{}]", key, i);
    if (!m.is_array() || m.size() != 3)
      bad(source, where, fmt::format("{} is not [sigma2, a1, w2]", m.dump()));
    std::array<double, 3> a{};
    for (std::size_t k = 0; k < 3; ++k) {
      if (!m[k].is_number() || !std::isfinite(m[k].get<double>()))
        bad(source, where, fmt::format("{} holds a value that is not a finite number", m.dump()));
      a[k] = m[k].get<double>();
    }
    if (required && (a[0] == 0.0 || a[1] < 0.0 || !(a[2] > 0.0)))
      bad(source, where, fmt::format("{}: need sigma2 != 0, a1 >= 0, w2 > 0", m.dump()));
    out.push_back(a);
  }
  return out;
}
}  // namespace

std::string to_string(PlantModelKind k) {
  switch (k) {
    case PlantModelKind::kSecondOrder:
      return "second-order";
    case PlantModelKind::kModal:
      return "modal";
    case PlantModelKind::kMass:
      return "mass";
  }
  return "?";
}

json to_json(const ModelFile& m) {
  json j;
  json e;
  j["kind"] = to_string(m.kind);
  switch (m.kind) {
    case PlantModelKind::kSecondOrder:
      j["plant-gain"] = m.plant_gain;
      j["plant-w0"] = m.plant_w0;
      j["plant-zeta"] = m.plant_zeta;
      e["plant-gain"] = json_number(m.plant_gain_std);
      e["plant-w0"] = json_number(m.plant_w0_std);
      e["plant-zeta"] = json_number(m.plant_zeta_std);
      break;
    case PlantModelKind::kModal: {
      json list = json::array(), list_std = json::array();
      for (const auto& a : m.modes) list.push_back({a[0], a[1], a[2]});
      for (const auto& a : m.modes_std)
        list_std.push_back({json_number(a[0]), json_number(a[1]), json_number(a[2])});
      j["modes"] = list;
      e["modes"] = list_std;
      break;
    }
    case PlantModelKind::kMass:
      j["mass"] = m.mass;
      e["mass"] = json_number(m.mass_std);
      break;
  }
  j["delay"] = m.delay;
  e["delay"] = json_number(m.delay_std);
  j["std_error"] = e;
  j["axis"] = m.axis;
  j["rate_hz"] = m.rate_hz;
  j["units"] = {{"input", m.input_unit}, {"output", m.output_unit}};
  j["delay_includes_hold"] = m.delay_includes_hold;
  if (m.delay_includes_hold) j["note"] = kDelayNote;
  return j;
}

ModelFile model_from_json(const json& whole, const std::string& source) {
  if (!whole.is_object()) bad(source, "(top level)", "not a JSON object");
  // The output of `nanoloop identify --json`: the model is its "model" member.
  const json& j =
      whole.contains("model") && whole.at("model").is_object() ? whole.at("model") : whole;
  ModelFile m;
  if (!j.contains("kind") || !j.at("kind").is_string())
    bad(source, "kind", "missing; expected \"second-order\", \"modal\" or \"mass\"");
  const std::string kind = j.at("kind").get<std::string>();
  if (kind == "second-order")
    m.kind = PlantModelKind::kSecondOrder;
  else if (kind == "modal")
    m.kind = PlantModelKind::kModal;
  else if (kind == "mass")
    m.kind = PlantModelKind::kMass;
  else
    bad(source, "kind",
        fmt::format("\"{}\" is not one of \"second-order\", \"modal\", \"mass\"", kind));
  const json empty = json::object();
  const json& e =
      j.contains("std_error") && j.at("std_error").is_object() ? j.at("std_error") : empty;
  const std::string es = source + ": std_error";
  switch (m.kind) {
    case PlantModelKind::kSecondOrder:
      m.plant_gain = number(j, source, "plant-gain", true);
      m.plant_w0 = number(j, source, "plant-w0", true);
      m.plant_zeta = number(j, source, "plant-zeta", false);
      m.plant_gain_std = number(e, es, "plant-gain", false, false);
      m.plant_w0_std = number(e, es, "plant-w0", false, false);
      m.plant_zeta_std = number(e, es, "plant-zeta", false, false);
      break;
    case PlantModelKind::kModal:
      m.modes = modes(j, source, "modes", true);
      m.modes_std = modes(e, es, "modes", false);
      break;
    case PlantModelKind::kMass:
      m.mass = number(j, source, "mass", true);
      m.mass_std = number(e, es, "mass", false, false);
      break;
  }
  m.delay = number(j, source, "delay", false);
  m.delay_std = number(e, es, "delay", false, false);
  if (j.contains("axis") && j.at("axis").is_string()) m.axis = j.at("axis").get<std::string>();
  if (j.contains("rate_hz")) m.rate_hz = number(j, source, "rate_hz", false);
  if (j.contains("units") && j.at("units").is_object()) {
    const json& u = j.at("units");
    if (u.contains("input") && u.at("input").is_string())
      m.input_unit = u.at("input").get<std::string>();
    if (u.contains("output") && u.at("output").is_string())
      m.output_unit = u.at("output").get<std::string>();
  }
  if (j.contains("delay_includes_hold")) {
    if (!j.at("delay_includes_hold").is_boolean())
      bad(source, "delay_includes_hold",
          fmt::format("{} is not true or false", j.at("delay_includes_hold").dump()));
    m.delay_includes_hold = j.at("delay_includes_hold").get<bool>();
  }
  return m;
}

void write_model_file(const ModelFile& m, const std::string& path, const nlohmann::json& extra) {
  std::ofstream f(path);
  if (!f) throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
  json j = to_json(m);
  if (extra.is_object()) j.update(extra);
  f << j.dump(2) << "\n";
  if (!f) throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
}

ModelFile read_model_file(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error(fmt::format("cannot read {}: {}", path, std::strerror(errno)));
  json j;
  try {
    j = json::parse(f);
  } catch (const json::parse_error& e) {
    throw std::invalid_argument(fmt::format("{}: not valid JSON: {}", path, e.what()));
  }
  return model_from_json(j, path);
}

}  // namespace nanoloop::daemon
