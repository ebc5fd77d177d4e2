#pragma once
// One cycle of the loop, as the RT thread of nanoloopd and `nanoloop simulate` both run it:
//   backend.read_inputs() -> per axis pipeline -> backend.write_outputs() -> cycle record.
// Built outside the RT thread (channel lookups, buffers sized once); step() is noexcept and
// allocates nothing.

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "nanoloop/daemon/axis_pipeline.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/hal/backend.hpp"

namespace nanoloop::daemon {

inline constexpr std::size_t kMaxAxes = 8;

struct AxisRecord {
  AxisSample sample;
  hal::SampleStatus sensor = hal::SampleStatus::ok;
};

/// What one cycle produced: the telemetry record.
struct CycleRecord {
  std::uint64_t cycle = 0;
  double t_s = 0.0;
  std::array<AxisRecord, kMaxAxes> axes{};
  hal::CycleStatus read{};
  hal::CycleStatus write{};
};

class LoopCore {
 public:
  /// Resolves every axis's sensor and actuator channel in the backend. Throws ConfigError
  /// naming the axis, the channel and the channels the backend has.
  LoopCore(const Config& config, hal::Backend& backend);

  void step() noexcept;

  [[nodiscard]] std::size_t axis_count() const noexcept { return axes_.size(); }
  [[nodiscard]] AxisPipeline& axis(std::size_t i) noexcept { return axes_[i].pipeline; }
  [[nodiscard]] const AxisPipeline& axis(std::size_t i) const noexcept { return axes_[i].pipeline; }
  /// Index of the axis called name; throws std::invalid_argument listing the axes otherwise.
  [[nodiscard]] std::size_t axis_index(const std::string& name) const;
  [[nodiscard]] const std::string& axis_name(std::size_t i) const noexcept { return axes_[i].name; }
  [[nodiscard]] const CycleRecord& last() const noexcept { return record_; }
  [[nodiscard]] double period_s() const noexcept { return period_s_; }
  /// The last value read from each axis's sensor.
  [[nodiscard]] double measurement(std::size_t i) const noexcept;

 private:
  struct Axis {
    std::string name;
    std::size_t sensor = 0;
    std::size_t actuator = 0;
    AxisPipeline pipeline;
  };
  hal::Backend* backend_;
  std::vector<Axis> axes_;
  std::vector<hal::Sample> inputs_;
  std::vector<double> outputs_;
  CycleRecord record_{};
  double period_s_ = 0.0;
};

}  // namespace nanoloop::daemon
