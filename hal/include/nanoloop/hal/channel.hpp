#pragma once
// The channel model: what one I/O signal of a backend is (name, direction, unit, scaling between
// the raw value the hardware speaks and the SI value nanoloop computes with, valid range), and
// one sample of it with its status. Everything inside nanoloop is SI; raw values exist only in
// backends.

#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <string_view>

namespace nanoloop::hal {

enum class Direction : std::uint8_t {
  kInput,   ///< read by the loop: sensors, monitors
  kOutput,  ///< written by the loop: actuators
};

/// Status of one input sample. Only `ok` samples may be used for control.
enum class SampleStatus : std::uint8_t {
  kOk,
  kStale,       ///< no new value this cycle (dropout); `value` is the last one delivered
  kOutOfRange,  ///< outside the channel's valid range, or the converter is at its rail
  kFault,       ///< not a number, or the device reports an error
};

[[nodiscard]] std::string_view to_string(Direction d) noexcept;
[[nodiscard]] std::string_view to_string(SampleStatus s) noexcept;

/// Linear map between a raw value and its SI value: si = si_per_raw * raw + si_offset.
struct Scaling {
  double si_per_raw = 1.0;
  double si_offset = 0.0;

  [[nodiscard]] constexpr double to_si(double raw) const noexcept {
    return si_per_raw * raw + si_offset;
  }
  [[nodiscard]] constexpr double to_raw(double si) const noexcept {
    return (si - si_offset) / si_per_raw;
  }
};

/// Closed interval [min, max] in SI units.
struct Range {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();

  [[nodiscard]] constexpr bool contains(double v) const noexcept { return v >= min && v <= max; }
  [[nodiscard]] constexpr double clamp(double v) const noexcept {
    return v < min ? min : (v > max ? max : v);
  }
};

struct ChannelInfo {
  std::string name;  ///< unique within a backend, e.g. "stage.x.position"
  Direction direction = Direction::kInput;
  std::string unit;  ///< SI unit of the value nanoloop sees: "m", "rad", "V", "A", "N", "N m"
  Scaling scaling;   ///< raw <-> SI
  Range range;       ///< valid SI range: inputs outside it are out_of_range, outputs are clamped
};

/// One input value, SI, with its status. Plain data: copied by value on the RT path.
struct Sample {
  double value = 0.0;
  SampleStatus status = SampleStatus::kOk;
};

/// The status the channel's own checks give an SI value: fault if not finite, out_of_range if
/// outside the range, ok otherwise.
[[nodiscard]] inline SampleStatus classify(const Range& range, double si) noexcept {
  if (!std::isfinite(si)) return SampleStatus::kFault;
  if (!range.contains(si)) return SampleStatus::kOutOfRange;
  return SampleStatus::kOk;
}
[[nodiscard]] inline SampleStatus classify(const ChannelInfo& ch, double si) noexcept {
  return classify(ch.range, si);
}

/// Index of the channel called `name`, if any.
[[nodiscard]] std::optional<std::size_t> find_channel(std::span<const ChannelInfo> channels,
                                                      std::string_view name) noexcept;

}  // namespace nanoloop::hal
