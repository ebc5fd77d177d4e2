#pragma once
// The SocketCAN backend (registry name "socketcan"): CAN_RAW frames mapped to channels, with a
// CANopen-style profile (SYNC producer, PDOs by COB-ID, heartbeat consumer, EMCY). Options and
// the frame map: config.hpp; decoding, status and fault rules: frame_codec.hpp; the kernel seam:
// socket_seam.hpp; the YAML form and what is tested how: drivers/can/README.md.
//
// One cycle:
//   read_inputs   drains the socket without blocking (recvmmsg, MSG_DONTWAIT) until EAGAIN,
//                 rx-max-frames records, or rx-budget-s on the monotonic clock, whichever comes
//                 first; stamps each record with its SO_TIMESTAMPNS time (converted to the
//                 monotonic clock; the drain time where the socket gives none); then every
//                 channel's sample as frame_codec.hpp says.
//                 io_error: a fault-class error frame this cycle, bus-off, a receive call failing
//                 (other than EAGAIN/EINTR), the peer closing the socket, and a faulted node
//                 that owns an output frame (heartbeat lost, not operational, EMCY): a drive
//                 that cannot be trusted to act on its commands trips every active axis, since
//                 the loop cannot tell which axes it serves, and it does so on the read, before
//                 the loop computes, so the safe values go out in the same cycle.
//                 slow_cycle: records were left queued (budget or rx-max-frames reached);
//                 extra_latency_s is the time spent beyond the budget.
//   write_outputs converts and packs every output, then queues the due output frames and the
//                 SYNC in one sendmmsg. io_error: a send failing for a reason other than a full
//                 queue; a full queue (EAGAIN/ENOBUFS: frames dropped, counted) more than
//                 tx-drop-cycles cycles in a row.
// A fault of a node that owns only inputs never makes a cycle an io_error: its input channels
// get status fault, so the axes reading them trip (after their stale-cycles allowance) and axes
// on other nodes keep running.
//
// RT path: read_inputs and write_outputs are noexcept and allocation-free (every buffer is sized
// in the constructor); open() and close() are not RT.
//
// A config (the keys: config.hpp), a CANopen drive at node 5 moving one axis:
//
//   backend:
//     type: socketcan
//     options:
//       interface: can0
//       bitrate: 1000000        # a note: `ip link set can0 type can bitrate 1000000` sets it
//       sync: {enabled: true}   # SYNC 0x080 every cycle
//       nodes:
//         - {id: 5, heartbeat-s: 0.05}
//       frames:
//         - pdo: tpdo1          # 0x185, input
//           node: 5
//           deadline-s: 0.00075
//           channels:
//             - {name: stage.x.position, bits: 32, signed: true, scale: 1.0e-7, unit: m}
//         - pdo: rpdo1          # 0x205, output, sent every cycle before the SYNC
//           node: 5
//           channels:
//             - {name: stage.x.force, bits: 16, signed: true, scale: 0.05, unit: N,
//                min: -1000, max: 1000}

#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string_view>
#include <vector>

#include "nanoloop/drivers/can/config.hpp"
#include "nanoloop/drivers/can/frame_codec.hpp"
#include "nanoloop/drivers/can/socket_seam.hpp"
#include "nanoloop/hal/backend.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nanoloop::drivers::can {

class SocketCanBackend final : public hal::Backend {
 public:
  /// Throws hal::OptionError for a bad config (also: the frames nanoloop sends exceed the stated
  /// bitrate at this period), std::invalid_argument for a bad period or an empty opener.
  SocketCanBackend(const SocketCanConfig& config, double sample_period_s,
                   SocketSeam seam = kernel_seam());
  ~SocketCanBackend() override;

  [[nodiscard]] std::string_view kind() const noexcept override { return "socketcan"; }
  [[nodiscard]] std::span<const hal::ChannelInfo> inputs() const noexcept override {
    return codec_.inputs();
  }
  [[nodiscard]] std::span<const hal::ChannelInfo> outputs() const noexcept override {
    return codec_.outputs();
  }
  [[nodiscard]] double sample_period_s() const noexcept override { return period_s_; }

  /// Opens the socket through the seam, applies the seam's socket options, discards whatever
  /// was queued before, writes the drives' heartbeat consumer times (write_consumer_times),
  /// forgets all received state. Throws std::runtime_error naming the
  /// interface and the option that failed.
  void open() override;
  void close() noexcept override;
  [[nodiscard]] bool is_open() const noexcept override { return fd_ >= 0; }

  [[nodiscard]] hal::CycleStatus read_inputs(std::span<hal::Sample> samples) noexcept override;
  [[nodiscard]] hal::CycleStatus write_outputs(std::span<const double> values) noexcept override;

  // ---- inspection (between cycles, on the loop's thread) -------------------------------------
  [[nodiscard]] const BusStats& stats() const noexcept { return codec_.stats(); }
  [[nodiscard]] std::span<const NodeStatus> nodes() const noexcept { return codec_.nodes(); }
  [[nodiscard]] const NodeStatus* node(std::uint8_t id) const noexcept { return codec_.node(id); }
  /// The last EMCY of a node (code, error register, manufacturer bytes, time), if any came.
  [[nodiscard]] std::optional<canopen::EmcyRecord> last_emcy(std::uint8_t node) const noexcept {
    return codec_.last_emcy(node);
  }
  [[nodiscard]] const FrameCodec& codec() const noexcept { return codec_; }
  [[nodiscard]] double rx_budget_s() const noexcept;
  [[nodiscard]] const SocketCanConfig& config() const noexcept { return codec_.config(); }

 private:
  struct Buffers;
  [[nodiscard]] std::int64_t monotonic_now() const noexcept;
  [[nodiscard]] std::int64_t realtime_now() const noexcept;
  void apply_socket_options();
  void discard_queued() noexcept;
  /// open(): each node with consumer-heartbeat-s gets it by an expedited SDO download to
  /// 0x1016, and must confirm within sdo-timeout-s; throws std::runtime_error naming the node,
  /// the object, the value and the abort code or the timeout.
  void write_consumer_times();

  FrameCodec codec_;
  double period_s_;
  SocketSeam seam_;
  std::int64_t rx_budget_ns_ = 0;
  std::unique_ptr<Buffers> buf_;
  int fd_ = -1;
  std::uint64_t tx_cycle_ = 0;
  std::uint32_t tx_drop_run_ = 0;
};

/// Builds the backend from hal::Options with the given seam (the registry factory uses
/// kernel_seam()).
[[nodiscard]] std::unique_ptr<hal::Backend> make_socketcan_backend(
    const hal::Options& options, const hal::BackendContext& context, const SocketSeam& seam);

/// Registers "socketcan" (kernel seam). Throws std::invalid_argument if the name is taken.
void add_can_backend(hal::BackendRegistry& registry);
/// The same with another seam: tests build the backend through the registry over a socketpair.
void add_can_backend(hal::BackendRegistry& registry, SocketSeam seam);

}  // namespace nanoloop::drivers::can
