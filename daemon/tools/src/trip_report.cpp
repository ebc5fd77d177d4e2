#include "nanoloop/daemon/trip_report.hpp"

#include <fmt/format.h>

#include <cmath>
#include <stdexcept>

#include "nanoloop/daemon/json_number.hpp"

namespace nanoloop::daemon {

using nlohmann::json;

namespace {

// A value with its unit, or bare when the unit is unknown.
std::string with_unit(double v, const std::string& unit) {
  return unit.empty() ? fmt::format("{:.6g}", v) : fmt::format("{:.6g} {}", v, unit);
}

// Times as people read them: ms below a second.
std::string time_text(double t_s) {
  return std::abs(t_s) < 1.0 ? fmt::format("{:.4g} ms", t_s * 1e3) : fmt::format("{:.6g} s", t_s);
}

}  // namespace

std::string channel_quantity(const std::string& channel) {
  const std::size_t dot = channel.rfind('.');
  return dot == std::string::npos ? channel : channel.substr(dot + 1);
}

AxisUnits axis_units(const AxisConfig& a, const hal::Backend& backend) {
  AxisUnits u;
  u.quantity = channel_quantity(a.sensor);
  u.output_quantity = channel_quantity(a.actuator);
  if (const auto i = hal::find_channel(backend.inputs(), a.sensor))
    u.unit = backend.inputs()[*i].unit;
  if (const auto o = hal::find_channel(backend.outputs(), a.actuator))
    u.output_unit = backend.outputs()[*o].unit;
  return u;
}

std::string detail_text(const TripDetail& d, const AxisUnits& u) {
  switch (d.cause) {
    case FaultCause::kSensor:
      return fmt::format(
          "sensor {} for {:.0f} samples in a row (limits.stale-cycles {:.0f}); its value {}",
          hal::to_string(d.sensor), d.value, d.limit, with_unit(d.measurement, u.unit));
    case FaultCause::kFollowingError:
      return fmt::format("following error {} over the limit {} (reference {}, measurement {})",
                         with_unit(d.value, u.unit), with_unit(d.limit, u.unit),
                         with_unit(d.reference, u.unit), with_unit(d.measurement, u.unit));
    case FaultCause::kSaturation:
      return fmt::format("output {} at its clamp for {} (limits.saturation-time {})",
                         with_unit(d.output, u.output_unit), time_text(d.value),
                         time_text(d.limit));
    case FaultCause::kOverrun:
      return fmt::format(
          "{:.0f} missed periods (or slow backend cycles) in a row "
          "(loop.realtime.max-consecutive-overruns {:.0f})",
          d.value, d.limit);
    case FaultCause::kBackend:
      return fmt::format("the backend's {} failed: {}", d.in_write ? "write" : "read",
                         hal::to_string(d.backend));
    case FaultCause::kPlausibility:
      return fmt::format(
          "measurement {} is {} off the plant model's prediction (innovation), beyond "
          "limits.plausibility.bound {} for limits.plausibility.cycles in a row (output {})",
          with_unit(d.measurement, u.unit), with_unit(d.value, u.unit), with_unit(d.limit, u.unit),
          with_unit(d.output, u.output_unit));
    case FaultCause::kNone:
      break;
  }
  return "no trip";
}

std::string trip_text(const TripReport& t) {
  std::string s = fmt::format("axis {} tripped: {} at cycle {} (loop time {}", t.axis,
                              to_string(t.cause), t.cycle, time_text(t.t_s));
  if (t.into_move_s) s += fmt::format(", {} into the move", time_text(*t.into_move_s));
  s += ")";
  if (t.detail) s += ": " + detail_text(*t.detail, t.units);
  return s;
}

json trip_json(const TripReport& t) {
  json j = {{"axis", t.axis},
            {"cause", std::string(to_string(t.cause))},
            {"cycle", t.cycle},
            {"t_s", t.t_s},
            {"into_move_s", t.into_move_s ? json_number(*t.into_move_s) : json(nullptr)},
            {"text", trip_text(t)}};
  if (t.detail) {
    const TripDetail& d = *t.detail;
    j["value"] = json_number(d.value);
    j["limit"] = json_number(d.limit);
    j["reference"] = json_number(d.reference);
    j["measurement"] = json_number(d.measurement);
    j["output"] = json_number(d.output);
    j["sensor"] = std::string(hal::to_string(d.sensor));
    if (d.cause == FaultCause::kBackend)
      j["backend_error"] = std::string(hal::to_string(d.backend));
  }
  return j;
}

FaultCause fault_cause_from(std::string_view name) noexcept {
  for (std::size_t c = 0; c < kFaultCauses; ++c)
    if (to_string(static_cast<FaultCause>(c)) == name) return static_cast<FaultCause>(c);
  return FaultCause::kNone;
}

std::optional<std::size_t> first_fault(std::span<const std::uint8_t> states) {
  for (std::size_t k = 0; k < states.size(); ++k)
    if (states[k] == static_cast<std::uint8_t>(AxisState::kFault)) return k;
  return std::nullopt;
}

TripReport offline_trip(const LoopCore& core, std::size_t axis, std::size_t sample,
                        AxisUnits units) {
  TripReport tr;
  tr.axis = core.axis_name(axis);
  tr.detail = core.trip_detail(axis);
  if (!tr.detail) throw std::logic_error("offline_trip: axis " + tr.axis + " has no trip record");
  tr.cause = tr.detail->cause;
  tr.cycle = tr.detail->cycle;
  tr.t_s = tr.detail->t_s;
  tr.into_move_s = tr.t_s;
  tr.sample = sample;
  tr.units = std::move(units);
  return tr;
}

}  // namespace nanoloop::daemon
