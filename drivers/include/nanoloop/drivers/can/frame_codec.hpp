#pragma once
// The frame map compiled for the cycle: received records -> channel values with status, node
// health (heartbeat, EMCY) and bus errors; output values -> the payloads and SYNC to send. No
// syscalls here (the backend does the socket I/O), so tests and the fuzzer drive exactly the
// code the RT path runs.
//
// Receive side, per record (a 16-byte struct can_frame or, with fd, a 72-byte canfd_frame):
//  - CAN_ERR_FLAG: an error frame (linux/can/error.h). Faults, i.e. the cycle reports io_error:
//    bus-off (latched until an error frame says restarted), controller problems (CAN_ERR_CRTL
//    other than the warning levels and "back to error active": RX/TX overflow, error passive,
//    unspecified), TX timeout, no ACK, transceiver errors. Counted only: lost arbitration,
//    protocol violations, bus errors, the error counters.
//  - RTR frames and ids not in the map are counted and ignored (the user-space filter when the
//    socket has no kernel filter).
//  - a mapped input frame: every field is decoded at once; a frame shorter than its fields need
//    faults its channels until a long enough one arrives.
//  - heartbeat (0x700 + node): NMT state and receive time; EMCY (0x80 + node): kept in
//    last_emcy(); code != 0 sets the node's EMCY fault, an error reset (code 0) with an empty
//    error register clears it (a set register means errors remain, CiA 301 7.2.7.1).
// evaluate(now) then gives each input channel, in this order of precedence:
//   fault        its frame's node is faulted (heartbeat missing for longer than heartbeat-s,
//                never seen, or not operational; or an active EMCY), or the frame was short
//   stale        no frame yet, or the newest is older than the frame's deadline-s; the value is
//                the last one delivered
//   out_of_range raw code outside [raw-min, raw-max] or SI value outside [min, max]
//   fault        a float field holding NaN or infinity
//   ok           otherwise
// Times are nanoseconds on one monotonic clock (the backend converts kernel time stamps).
//
// Send side: pack() converts SI to codes (clamping to the channel's range and raw range,
// rejecting non-finite values: the previous value is kept; both counted like the sim backend)
// and collect_due() lists the records due this cycle: the output frames whose divisor divides
// the cycle number, then SYNC. Output frames go first: a node applies synchronous RPDOs at the
// next SYNC and samples its synchronous TPDOs at it, so they reach the next read_inputs.
//
// Construction validates and allocates; everything else is noexcept and allocation-free.

#include <algorithm>
#include <array>
#include <cstdint>
#include <limits>
#include <optional>
#include <span>
#include <vector>

#include "nanoloop/drivers/can/canopen.hpp"
#include "nanoloop/drivers/can/config.hpp"
#include "nanoloop/hal/backend.hpp"

namespace nanoloop::drivers::can {

inline constexpr std::int64_t kNever = std::numeric_limits<std::int64_t>::min();
inline constexpr std::size_t kClassicRecord = 16;  ///< sizeof(struct can_frame), CAN_MTU
inline constexpr std::size_t kFdRecord = 72;       ///< sizeof(struct canfd_frame), CANFD_MTU

/// Counters and bus state, LinuxCNC-style: everything the backend saw, readable between cycles
/// (on the thread that runs them; plain data, not synchronised).
struct BusStats {
  std::uint64_t records = 0;       ///< records handed to the decoder
  std::uint64_t frames = 0;        ///< mapped input frames decoded
  std::uint64_t unmapped = 0;      ///< ids not in the map, and RTR frames
  std::uint64_t bad_records = 0;   ///< wrong record size, invalid length, FD with fd off
  std::uint64_t short_frames = 0;  ///< mapped frames too short for their fields
  std::uint64_t heartbeats = 0;
  std::uint64_t emcy = 0;
  std::uint64_t error_frames = 0;        ///< CAN_ERR_FLAG records
  std::uint64_t fault_error_frames = 0;  ///< of those, the ones that made a cycle io_error
  std::uint32_t last_error_class = 0;    ///< can_id & CAN_ERR_MASK of the last error frame
  std::array<std::uint8_t, 8> last_error_data{};
  bool bus_off = false;          ///< since an error frame said bus-off, until one says restarted
  bool error_passive = false;    ///< since CAN_ERR_CRTL said passive, until active or restarted
  std::uint64_t rx_dropped = 0;  ///< frames the kernel dropped on this socket (SO_RXQ_OVFL)
  std::uint64_t rx_budget_exhausted = 0;  ///< cycles that left records queued (budget, max frames)
  std::uint64_t rx_errors = 0;            ///< failed receive calls other than EAGAIN
  std::uint64_t tx_frames = 0;            ///< records queued to the kernel, SYNC included
  std::uint64_t sync_sent = 0;
  std::uint64_t heartbeats_sent = 0;  ///< nanoloop's own heartbeats queued (heartbeat.node-id)
  std::uint64_t tx_dropped =
      0;                        ///< records not queued because the queue was full (EAGAIN, ENOBUFS)
  std::uint64_t tx_errors = 0;  ///< failed sends for any other reason
};

struct NodeStatus {
  std::uint8_t id = 0;
  double heartbeat_s = 0.0;       ///< 0: heartbeat not watched
  std::int64_t heartbeat_ns = 0;  ///< the same in ns, computed once (compared every cycle)
  bool emcy_watched = true;
  canopen::NmtState state = canopen::NmtState::kUnknown;  ///< from the last heartbeat
  std::int64_t last_heartbeat_ns = kNever;
  std::uint64_t heartbeats = 0;
  bool heartbeat_ok =
      false;  ///< at the last evaluate(): seen in time and operational (or not watched)
  bool emcy_active = false;  ///< an EMCY with code != 0 came after the last error reset
  std::optional<canopen::EmcyRecord> last_emcy;
  std::uint64_t emcy_count = 0;

  [[nodiscard]] bool fault() const noexcept { return !heartbeat_ok || emcy_active; }
};

/// One record to send: a struct can_frame (16 bytes) or canfd_frame (72 bytes), as bytes.
struct TxRecord {
  alignas(8) std::array<std::uint8_t, kFdRecord> bytes{};
  std::uint8_t size = kClassicRecord;
  [[nodiscard]] std::span<const std::uint8_t> record() const noexcept {
    return {bytes.data(), size};
  }
};

class FrameCodec {
 public:
  enum class Record : std::uint8_t { kFrame, kHeartbeat, kEmcy, kErrorFrame, kUnmapped, kBad };

  /// Validates (validate_config) and compiles; throws hal::OptionError naming the key.
  explicit FrameCodec(const SocketCanConfig& config);

  [[nodiscard]] const SocketCanConfig& config() const noexcept { return config_; }
  [[nodiscard]] std::span<const hal::ChannelInfo> inputs() const noexcept { return in_info_; }
  [[nodiscard]] std::span<const hal::ChannelInfo> outputs() const noexcept { return out_info_; }

  /// Every CAN id the receive side wants (input frames, heartbeats, EMCYs), with CAN_EFF_FLAG
  /// set on 29-bit ids: what the kernel filter is built from.
  [[nodiscard]] std::vector<std::uint32_t> receive_ids() const;

  // ---- receive side (RT path) ----------------------------------------------------------------
  /// Forgets everything received and every error; outputs back to their initial payloads.
  void reset() noexcept;
  Record on_record(std::span<const std::uint8_t> record, std::int64_t rx_ns) noexcept;
  /// True if a fault-class error frame came since the last call, or the bus is off; clears
  /// the former.
  [[nodiscard]] bool take_bus_fault() noexcept;
  /// Node health at `now`, then every input channel's sample (samples.size() == inputs().size()).
  void evaluate(std::int64_t now_ns, std::span<hal::Sample> samples) noexcept;
  /// A node that owns an output frame is faulted (as of the last evaluate()).
  [[nodiscard]] bool output_node_fault() const noexcept;

  // ---- send side (RT path) -------------------------------------------------------------------
  /// SI values (values.size() == outputs().size()) into the output payloads.
  void pack(std::span<const double> values, hal::CycleStatus& status) noexcept;
  /// Writes the records due in `cycle` into out (size >= max_due()); returns how many. The SYNC
  /// counter advances with each SYNC listed.
  /// After the SYNC comes nanoloop's heartbeat (0x700 + heartbeat.node-id, state operational)
  /// every heartbeat_divisor() cycles, when heartbeat.node-id is set.
  std::size_t collect_due(std::uint64_t cycle, std::span<const TxRecord*> out) noexcept;
  [[nodiscard]] std::size_t max_due() const noexcept { return out_frames_.size() + 2; }
  /// Is this record (from collect_due) the SYNC?
  [[nodiscard]] bool is_sync(const TxRecord* r) const noexcept { return r == &sync_; }
  /// Is this record (from collect_due) nanoloop's heartbeat?
  [[nodiscard]] bool is_heartbeat(const TxRecord* r) const noexcept { return r == &heartbeat_; }
  /// Cycles between two heartbeats (0: none produced). The backend sets it from the sample
  /// period: floor(heartbeat.period-s / T), at least 1.
  void set_heartbeat_divisor(std::uint32_t cycles) noexcept {
    heartbeat_divisor_ = config_.heartbeat.node_id != 0 ? std::max<std::uint32_t>(cycles, 1) : 0;
  }
  [[nodiscard]] std::uint32_t heartbeat_divisor() const noexcept { return heartbeat_divisor_; }

  // ---- inspection ----------------------------------------------------------------------------
  [[nodiscard]] BusStats& stats() noexcept { return stats_; }
  [[nodiscard]] const BusStats& stats() const noexcept { return stats_; }
  [[nodiscard]] std::span<const NodeStatus> nodes() const noexcept { return nodes_; }
  /// The node with this CANopen id, if configured (or implied by a frame's node).
  [[nodiscard]] const NodeStatus* node(std::uint8_t id) const noexcept;
  [[nodiscard]] std::optional<canopen::EmcyRecord> last_emcy(std::uint8_t id) const noexcept;
  /// The payload an output frame carries now (index into the output frames, config order).
  [[nodiscard]] std::span<const std::uint8_t> output_payload(std::size_t frame) const noexcept;

 private:
  struct Conversion {
    Field field;
    hal::Scaling scaling;  ///< SI = scaling.to_si(raw), as the channel's ChannelInfo says
    std::uint64_t raw_min = 0;
    std::uint64_t raw_max = 0;
    hal::Range range;
  };
  struct InChannel {
    Conversion conv;
    std::uint16_t frame = 0;
    double value = 0.0;
    hal::SampleStatus value_status = hal::SampleStatus::kStale;
  };
  struct InFrame {
    std::uint8_t need = 0;  ///< minimum payload length
    int node = -1;          ///< index into nodes_
    std::int64_t deadline_ns = 0;
    std::int64_t last_rx_ns = kNever;
    bool short_fault = false;
    std::uint16_t first = 0;
    std::uint16_t count = 0;
  };
  struct OutChannel {
    Conversion conv;
    std::uint16_t frame = 0;
    double applied = 0.0;  ///< last accepted SI value
  };
  struct OutFrame {
    TxRecord rec;
    std::uint8_t length = 0;
    std::uint32_t divisor = 1;
    int node = -1;
  };
  enum class Slot : std::uint8_t { kInput, kHeartbeat, kEmcy };
  struct RxEntry {
    std::uint32_t key = 0;  ///< id | CAN_EFF_FLAG for 29-bit ids
    Slot slot = Slot::kInput;
    std::uint16_t index = 0;
  };

  [[nodiscard]] const RxEntry* find(std::uint32_t key) const noexcept;
  void on_error_frame(std::uint32_t can_id, std::span<const std::uint8_t> data) noexcept;
  void on_input(InFrame& f, std::span<const std::uint8_t> data, std::int64_t rx_ns) noexcept;
  void on_heartbeat(NodeStatus& n, std::span<const std::uint8_t> data, std::int64_t rx_ns) noexcept;
  void on_emcy(NodeStatus& n, std::span<const std::uint8_t> data, std::int64_t rx_ns) noexcept;
  [[nodiscard]] std::span<std::uint8_t> payload(OutFrame& f) noexcept;
  void reset_outputs() noexcept;

  SocketCanConfig config_;
  std::vector<hal::ChannelInfo> in_info_;
  std::vector<hal::ChannelInfo> out_info_;
  std::vector<InChannel> in_;
  std::vector<InFrame> in_frames_;
  std::vector<OutChannel> out_;
  std::vector<OutFrame> out_frames_;
  std::vector<NodeStatus> nodes_;
  std::vector<RxEntry> index_;  ///< sorted by key
  TxRecord sync_;
  std::uint8_t sync_counter_ = 0;
  TxRecord heartbeat_;
  std::uint32_t heartbeat_divisor_ = 0;
  bool cycle_bus_fault_ = false;
  BusStats stats_;
};

}  // namespace nanoloop::drivers::can
