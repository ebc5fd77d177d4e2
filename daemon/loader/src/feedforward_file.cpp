// The learned table's file (feedforward_file.hpp).
#include "nanoloop/daemon/feedforward_file.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>

namespace nanoloop::daemon {

using nlohmann::json;

namespace {

constexpr const char* kFormat = "nanoloop-feedforward";
constexpr int kVersion = 1;

bool same(double a, double b, double rel) {
  return std::abs(a - b) <= rel * std::max(std::abs(a), std::abs(b));
}

std::optional<TrajectoryKind> kind_from(const std::string& s) {
  for (const TrajectoryKind k :
       {TrajectoryKind::kTriangle, TrajectoryKind::kSine, TrajectoryKind::kCircle})
    if (to_string(k) == s) return k;
  return std::nullopt;
}

}  // namespace

void write_feedforward_file(const FeedforwardFile& f, const std::string& path) {
  json j = {{"format", kFormat},
            {"version", kVersion},
            {"axis", f.axis},
            {"rate_hz", f.rate_hz},
            {"trajectory",
             {{"kind", std::string(to_string(f.kind))},
              {"amplitude", f.amplitude},
              {"freq_hz", f.freq_hz}}},
            {"spec", f.spec},
            {"config", f.config},
            {"period_samples", f.table.size()},
            {"table", f.table}};
  if (f.component != 0) j["component"] = f.component;  // a circle's second axis (y)
  std::ofstream out(path);
  out << j.dump(1) << "\n";
  if (!out)
    throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
}

FeedforwardFile read_feedforward_file(const std::string& path) {
  std::ifstream in(path);
  if (!in)
    throw std::invalid_argument(fmt::format("{}: cannot read: {}", path, std::strerror(errno)));
  json j;
  try {
    j = json::parse(in);
  } catch (const json::exception& e) {
    throw std::invalid_argument(fmt::format("{}: not JSON: {}", path, e.what()));
  }
  const auto bad = [&](const std::string& key, const std::string& allowed) {
    const std::string v =
        j.is_object() && j.contains(key) ? j[key].dump() : std::string("(missing)");
    return std::invalid_argument(
        fmt::format("{}: {}: {} is not allowed ({})", path, key, v, allowed));
  };
  if (!j.is_object() || !j.contains("format") || j["format"] != kFormat)
    throw bad("format", fmt::format("\"{}\": a table of `nanoloop simulate --save`", kFormat));
  if (!j.contains("version") || !j["version"].is_number_integer() ||
      j["version"].get<int>() != kVersion)
    throw bad("version", fmt::format("{}", kVersion));
  FeedforwardFile f;
  if (!j.contains("axis") || !j["axis"].is_string()) throw bad("axis", "the axis name, a string");
  f.axis = j["axis"].get<std::string>();
  if (!j.contains("rate_hz") || !j["rate_hz"].is_number() || !(j["rate_hz"].get<double>() > 0))
    throw bad("rate_hz", "the loop rate, > 0");
  f.rate_hz = j["rate_hz"].get<double>();
  const json t = j.value("trajectory", json());
  if (!t.is_object() || !t.contains("kind") || !t["kind"].is_string() ||
      !kind_from(t["kind"].get<std::string>()))
    throw bad("trajectory", "{kind: triangle|sine|circle, amplitude, freq_hz}");
  f.kind = *kind_from(t["kind"].get<std::string>());
  if (!t.contains("amplitude") || !t["amplitude"].is_number() || !t.contains("freq_hz") ||
      !t["freq_hz"].is_number())
    throw bad("trajectory", "{kind: triangle|sine|circle, amplitude, freq_hz}: numbers");
  f.amplitude = t["amplitude"].get<double>();
  f.freq_hz = t["freq_hz"].get<double>();
  if (j.contains("component")) {
    const std::size_t axes = f.kind == TrajectoryKind::kCircle ? 2 : 1;
    if (!j["component"].is_number_integer() || j["component"].get<long long>() < 0 ||
        j["component"].get<long long>() >= static_cast<long long>(axes))
      throw bad("component", axes == 2 ? "0 (x) or 1 (y) of the circle" : "0 (one axis)");
    f.component = j["component"].get<std::size_t>();
  }
  f.spec = j.value("spec", std::string());
  f.config = j.value("config", std::string());
  if (!j.contains("table") || !j["table"].is_array() || j["table"].empty())
    throw bad("table", "a non-empty array of numbers");
  for (const json& v : j["table"]) {
    if (!v.is_number() || !std::isfinite(v.get<double>())) throw bad("table", "finite numbers");
    f.table.push_back(v.get<double>());
  }
  if (!j.contains("period_samples") || !j["period_samples"].is_number_integer() ||
      j["period_samples"].get<std::size_t>() != f.table.size())
    throw bad("period_samples", fmt::format("{}, the length of table", f.table.size()));
  return f;
}

void check_feedforward_file(const FeedforwardFile& f, const std::string& src,
                            const std::string& axis, double rate_hz, const Trajectory& t,
                            std::size_t n, std::size_t component) {
  const auto part = [](std::size_t c) { return c == 0 ? "x (component 0)" : "y (component 1)"; };
  // A circle's table swapped between its axes: named by both, the axis and its part of the circle.
  if (f.axis != axis && f.kind == TrajectoryKind::kCircle && t.kind() == TrajectoryKind::kCircle)
    throw std::invalid_argument(fmt::format(
        "{}: the table is for axis '{}', the circle's {}; this run drives axis '{}' with the "
        "circle's {}",
        src, f.axis, part(f.component), axis, part(component)));
  if (f.axis != axis)
    throw std::invalid_argument(fmt::format(
        "{}: the table is for axis '{}'; this run drives axis '{}'", src, f.axis, axis));
  if (!same(f.rate_hz, rate_hz, 1e-12))
    throw std::invalid_argument(fmt::format(
        "{}: the table is for a loop at {} Hz; this one runs at {} Hz", src, f.rate_hz, rate_hz));
  if (f.kind != t.kind() || !same(f.amplitude, t.amplitude(), 1e-12) ||
      !same(f.freq_hz, t.freq_hz(), 1e-9))
    throw std::invalid_argument(
        fmt::format("{}: the table is for the trajectory {}:amplitude={},freq={} ({}); this run is "
                    "{}:amplitude={},freq={}",
                    src, to_string(f.kind), f.amplitude, f.freq_hz,
                    f.spec.empty() ? std::string("no spec") : f.spec, to_string(t.kind()),
                    t.amplitude(), t.freq_hz()));
  if (f.component != component)
    throw std::invalid_argument(fmt::format(
        "{}: the table is for the circle's {} on axis '{}'; this run gives the axis its {}", src,
        part(f.component), axis, part(component)));
  if (f.table.size() != n)
    throw std::invalid_argument(
        fmt::format("{}: the table has {} samples; the period has {}", src, f.table.size(), n));
}

}  // namespace nanoloop::daemon
