#pragma once
// A trip as people read it: which axis, why (the fault cause by name), when (loop cycle, loop
// time, time into the move) and, where the loop's own record of it is at hand (simulate,
// nanoloopd), what it saw: the value over its limit, the sensor status, the output. One text and
// one JSON form, used by `nanoloop simulate`, `nanoloop move`, nanoloopd's log and its --run
// moves. Offline code: allocates, never called from the RT thread.

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>
#include <string_view>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/loop_core.hpp"

namespace nanoloop::daemon {

/// Units of an axis, from its channels (hal::ChannelInfo::unit), for the text.
struct AxisUnits {
  std::string quantity;  ///< what the sensor measures: the channel name's last part ("angle")
  std::string unit;      ///< its SI unit ("rad"); empty if unknown
  std::string output_quantity;  ///< what the actuator takes ("current")
  std::string output_unit;      ///< ("A")
};

/// The quantity a channel carries, from its name: "fsm.x.angle" -> "angle".
[[nodiscard]] std::string channel_quantity(const std::string& channel);
/// The axis's quantities and units from its sensor and actuator channels in the backend.
[[nodiscard]] AxisUnits axis_units(const AxisConfig& axis, const hal::Backend& backend);

struct TripReport {
  std::string axis;
  FaultCause cause = FaultCause::kNone;
  std::uint64_t cycle = 0;            ///< the loop cycle the trip acted in
  double t_s = 0.0;                   ///< its loop time
  std::optional<double> into_move_s;  ///< time since the move started, in a move
  std::size_t sample = 0;             ///< index of that cycle in the run's record (AxisTrace)
  std::optional<TripDetail> detail;   ///< the loop's record (not in telemetry: none for `move`)
  AxisUnits units;
};

/// The trip an offline run (simulate, identify, learning) saw on `axis` of `core`, from the
/// loop's own record (core.trip_detail(axis), which must be there: the axis is in FAULT). The run
/// starts its move at loop time 0, so into_move_s is the trip's loop time; `sample` is the
/// cycle's index in the run's record.
[[nodiscard]] TripReport offline_trip(const LoopCore& core, std::size_t axis, std::size_t sample,
                                      AxisUnits units);

/// What the detail says, by cause: "following error 0.00512 rad over the limit 0.005 rad
/// (reference 0.006 rad, measurement 0.00088 rad)".
[[nodiscard]] std::string detail_text(const TripDetail& d, const AxisUnits& units);
/// "axis x tripped: following_error at cycle 3 (loop time 0.06 ms, 0.06 ms into the move):
/// following error ..." .
[[nodiscard]] std::string trip_text(const TripReport& t);
/// {"axis", "cause", "cycle", "t_s", "into_move_s", "value", "limit", "detail" ...}.
[[nodiscard]] nlohmann::json trip_json(const TripReport& t);

/// The cause named as to_string(FaultCause) names it ("following_error"); kNone otherwise.
[[nodiscard]] FaultCause fault_cause_from(std::string_view name) noexcept;

/// The first sample whose axis state (AxisState as its number) is FAULT, if any.
[[nodiscard]] std::optional<std::size_t> first_fault(std::span<const std::uint8_t> states);

/// Exit code of simulate, move and nanoloopd --run when an axis tripped (README).
inline constexpr int kExitTripped = 4;

}  // namespace nanoloop::daemon
