#pragma once
// The backend interface the RT loop talks to (ros2_control's read/write split, LinuxCNC's
// "everything visible"): once per cycle read_inputs(), then write_outputs(); open() and close()
// outside the loop.
//
// The cycle path is a contract:
//  - read_inputs and write_outputs are noexcept, never allocate, never block beyond the device's
//    own I/O, and report every problem in the returned CycleStatus or in the per-sample status;
//  - the spans are indexed like inputs() and outputs(): samples[i] belongs to inputs()[i];
//  - values are SI; a backend converts with each channel's Scaling.
// open() may throw std::runtime_error with a message a person can act on (device missing,
// permission, wrong channel count...). Construction validates the options and throws
// std::invalid_argument (or OptionError, see options.hpp) naming the option.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

#include "nanoloop/controllers/transfer_function.hpp"
#include "nanoloop/hal/channel.hpp"

namespace nanoloop::hal {

enum class BackendError : std::uint8_t {
  kNone,
  kNotOpen,       ///< called before open() or after close(); nothing was read or written
  kSizeMismatch,  ///< span size differs from the channel count; nothing was read or written
  kIoError,       ///< the device failed this cycle (real backends)
};

[[nodiscard]] std::string_view to_string(BackendError e) noexcept;

/// What one read or write call reports. Plain data, so the loop can copy it into telemetry.
struct CycleStatus {
  BackendError error = BackendError::kNone;
  /// The backend took longer than it should this cycle (a slow bus, a late DAQ, an injected
  /// slow_cycle fault); extra_latency_s says by how much. The loop decides what that means
  /// (count an overrun, trip after N). Nothing sleeps: the lateness is reported, not performed.
  bool slow_cycle = false;
  double extra_latency_s = 0.0;
  /// write_outputs: outputs outside their channel range, clamped to it before being applied.
  std::uint16_t outputs_clamped = 0;
  /// write_outputs: non-finite outputs; the channel kept its previous value instead.
  std::uint16_t outputs_rejected = 0;

  [[nodiscard]] bool ok() const noexcept { return error == BackendError::kNone; }
};

class Backend {
 public:
  virtual ~Backend() = default;
  Backend() = default;
  Backend(const Backend&) = delete;
  Backend& operator=(const Backend&) = delete;

  /// The registry name this backend was created under ("sim", "comedi", ...).
  [[nodiscard]] virtual std::string_view kind() const noexcept = 0;
  [[nodiscard]] virtual std::span<const ChannelInfo> inputs() const noexcept = 0;
  [[nodiscard]] virtual std::span<const ChannelInfo> outputs() const noexcept = 0;
  /// The loop period the backend was built for [s].
  [[nodiscard]] virtual double sample_period_s() const noexcept = 0;

  /// The linear model from outputs()[output] to inputs()[input], SI to SI, dead time included,
  /// when the backend knows the physics behind its channels: the simulator does (its plant's own
  /// model; quantisation, noise, nonlinearities and cross-coupling left out), real hardware
  /// does not (std::nullopt, the default). Design time; what the loop's stability gate judges a
  /// controller against.
  [[nodiscard]] virtual std::optional<controllers::TransferFunction> linear_model(
      std::size_t output, std::size_t input) const {
    (void)output;
    (void)input;
    return std::nullopt;
  }

  /// Outside the loop. Throws std::runtime_error naming the problem; also when already open.
  virtual void open() = 0;
  /// Outside the loop. Idempotent; afterwards read/write report not_open.
  virtual void close() noexcept = 0;
  [[nodiscard]] virtual bool is_open() const noexcept = 0;

  /// Fills samples[i] for inputs()[i]. RT path.
  [[nodiscard]] virtual CycleStatus read_inputs(std::span<Sample> samples) noexcept = 0;
  /// Applies values[i] (SI) to outputs()[i]. RT path. Out-of-range values are clamped to the
  /// channel range, non-finite ones rejected (previous value kept); both are counted.
  [[nodiscard]] virtual CycleStatus write_outputs(std::span<const double> values) noexcept = 0;
};

}  // namespace nanoloop::hal
