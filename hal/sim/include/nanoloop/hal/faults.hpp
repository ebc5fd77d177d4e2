#pragma once
// Fault injection, scriptable per channel and time. A schedule is a list of
// {channel, kind, t-start-s, t-end-s, parameter}; a fault is active in the cycles k with
// t_start <= k T < t_end (times snapped to the sample grid within 1e-9 of a sample, so 10 ms at
// 10 kHz starts exactly at cycle 100). Faults on the same channel apply in schedule order.
//
// On an input channel (what read_inputs delivers):
//   dropout      status stale, value = the last value delivered before the dropout began
//   stuck        value = parameter [SI], status as the channel's checks say (usually ok: a stuck
//                sensor is not visible in the status, only in the loop's behaviour)
//   nan          value NaN, status fault
//   noise-burst  value += N(0, parameter^2) [SI sigma]; status as the channel's checks say
//   saturation   |value| clipped to parameter [SI]; status out_of_range while the clip acts
// On an output channel (what reaches the plant; write_outputs reports nothing, like hardware):
//   dropout      the plant keeps the previous value (the write is lost)
//   stuck        the plant receives parameter
//   noise-burst  the plant receives value + N(0, parameter^2)
//   saturation   the plant receives value clipped to +-parameter
//   (nan is not allowed on outputs.)
// Backend-wide (channel ignored, may be empty):
//   slow-cycle   read_inputs reports slow_cycle = true and extra_latency_s = parameter (the sum
//                over overlapping slow-cycle faults). Nothing sleeps.

#include <cstdint>
#include <limits>
#include <optional>
#include <random>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "nanoloop/hal/channel.hpp"

namespace nanoloop::hal {

enum class FaultKind : std::uint8_t {
  kDropout,
  kStuck,
  kNan,
  kNoiseBurst,
  kSaturation,
  kSlowCycle
};

[[nodiscard]] std::string_view to_string(FaultKind k) noexcept;
[[nodiscard]] std::optional<FaultKind> fault_kind_from_string(std::string_view s) noexcept;

struct FaultSpec {
  std::string channel;
  FaultKind kind = FaultKind::kDropout;
  double t_start_s = 0.0;
  double t_end_s = std::numeric_limits<double>::infinity();
  double parameter = 0.0;
};

/// Runtime of a schedule. Built at design time against the backend's channel lists; the apply_*
/// functions are noexcept and allocation-free.
class FaultInjector {
 public:
  /// Throws OptionError (key "faults[i].<field>") for an unknown channel (the message lists the
  /// channels), a bad window or parameter, or nan on an output.
  FaultInjector(const std::vector<FaultSpec>& schedule, std::span<const ChannelInfo> inputs,
                std::span<const ChannelInfo> outputs, double dt_s, std::uint64_t seed);

  void reset() noexcept;
  /// Applies the input faults of cycle k to the samples the plants produced (statuses already
  /// set by the channel checks).
  void apply_inputs(std::uint64_t k, std::span<Sample> samples) noexcept;
  /// Applies the output faults of cycle k to the SI values about to reach the plants (already
  /// clamped to the channel range);
  /// `previous` is what each output applied last cycle.
  void apply_outputs(std::uint64_t k, std::span<double> values,
                     std::span<const double> previous) noexcept;
  /// Extra latency [s] reported for cycle k (0: none).
  [[nodiscard]] double extra_latency_s(std::uint64_t k) const noexcept;

  [[nodiscard]] std::size_t size() const noexcept { return faults_.size(); }

 private:
  struct Active {
    FaultKind kind;
    bool on_output;
    std::size_t channel;
    std::uint64_t k_start;
    std::uint64_t k_end;  ///< exclusive; UINT64_MAX for an open end
    double parameter;
    std::uint64_t seed;
    std::mt19937_64 rng;
    std::normal_distribution<double> normal{0.0, 1.0};

    [[nodiscard]] bool active(std::uint64_t k) const noexcept { return k >= k_start && k < k_end; }
  };

  std::vector<Active> faults_;
  std::vector<Range> input_ranges_;
  std::vector<double> delivered_;  ///< per input: the value delivered last cycle
  std::vector<std::uint8_t> in_dropout_;
};

}  // namespace nanoloop::hal
