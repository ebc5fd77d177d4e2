#pragma once
// The socketcan backend's configuration: the interface, the frame map (which CAN id carries which
// channel, where and how), the CANopen nodes to watch and the SYNC to produce. Read from the flat
// hal::Options the config loader hands over (drivers/can/README.md "Configuration" has the YAML
// form):
//
//   interface            can0       kernel interface name (<= 15 characters)
//   bitrate              1000000    [bit/s] a note: the interface is configured with `ip link`
//                                   (see below), not by nanoloop; when given, the frames nanoloop
//                                   itself sends must fit in it (design-time bus load check)
//   data-bitrate         5000000    [bit/s] CAN FD data phase, a note like bitrate
//   fd                   false      CAN FD: 72-byte canfd_frame records, payloads up to 64 bytes
//   rx-budget-s          0          time read_inputs may spend draining the socket per cycle;
//                                   0: a quarter of the sample period
//   rx-max-frames        256        records read_inputs takes per cycle at most
//   tx-drop-cycles       2          cycles in a row an output frame may fail to be queued (the
//                                   kernel's queue is full) before write_outputs reports io_error
//   sync.enabled         false      produce SYNC
//   sync.id              0x80       its COB-ID (CiA 301 default)
//   sync.divisor         1          one SYNC every N cycles
//   sync.counter         0          0: no counter byte; 2..240: CiA 301 SYNC counter overflow
//   heartbeat.node-id    0          nanoloop's own node id (1..127): it then produces a CiA 301
//                                   heartbeat, COB-ID 0x700 + node-id, state operational (0x05),
//                                   from write_outputs, so it stops when the loop stops; 0: none
//   heartbeat.period-s   0.01       its producer time: sent every floor(period-s / T) cycles
//                                   (at least every cycle); needs node-id
//   sdo-timeout-s        0.5        open(): how long to wait for a node's SDO answer
//   nodes[i].id          1..127     a CANopen node
//   nodes[i].heartbeat-s 0          consumer heartbeat time [s]; 0: heartbeat not watched
//   nodes[i].emcy        true       watch its EMCY (0x80 + id)
//   nodes[i].consumer-heartbeat-s 0 the node's heartbeat consumer time for nanoloop's heartbeat,
//                                   written by SDO to object 0x1016 at open() (whole ms, 1..65535
//                                   ms, at least twice heartbeat.period-s; needs
//                                   heartbeat.node-id); 0: not written (a drive without 0x1016, or
//                                   configured by hand)
//   nodes[i].consumer-subindex 1    the 0x1016 sub-index written (1..127)
//   frames[i].id         0x181      CAN id (decimal or 0x hex) ...
//   frames[i].pdo        tpdo1      ... or a PDO with its CiA 301 default COB-ID: tpdo1..tpdo4
//                                   (0x180/0x280/0x380/0x480 + node, an input) or rpdo1..rpdo4
//                                   (0x200/0x300/0x400/0x500 + node, an output); needs node
//   frames[i].node       5          the node the frame belongs to (its heartbeat and EMCY fault
//                                   the frame's channels); optional with id
//   frames[i].extended   false      29-bit id
//   frames[i].direction  input      input | output (implied by pdo)
//   frames[i].length                payload bytes: outputs send this many (default: the end of
//                                   the last field, rounded up to a CAN FD length for FD frames);
//                                   inputs need at least this many (default: the same end)
//   frames[i].fd         false      send/expect this frame as CAN FD (needs fd)
//   frames[i].brs        false      CAN FD bit rate switch on send
//   frames[i].deadline-s            inputs, required: a channel whose frame is older is stale
//   frames[i].divisor    1          outputs: sent every N cycles
//   frames[i].channels[j].name      the channel, unique in the backend
//   frames[i].channels[j].unit      SI unit, informational ("m", "A", ...)
//   frames[i].channels[j].byte  0   first byte of the field (field.hpp)
//   frames[i].channels[j].bit   0   shift of the field inside its container, 0..7
//   frames[i].channels[j].bits      width in bits, 1..64 ...
//   frames[i].channels[j].bytes     ... or in bytes, 1..8 (one of the two is required)
//   frames[i].channels[j].signed false   two's complement
//   frames[i].channels[j].float false    IEEE 754 (bits 32 or 64)
//   frames[i].channels[j].endian little  little | big
//   frames[i].channels[j].scale 1   SI = scale * raw + offset
//   frames[i].channels[j].offset 0
//   frames[i].channels[j].raw-min / raw-max   valid raw codes (integers, 0x hex allowed); an
//                                   input code outside is out_of_range (a sensor's over-range
//                                   code), an output is clamped into it. Default: the full width
//   frames[i].channels[j].min / max valid SI range (hal::ChannelInfo::range); default: the SI
//                                   image of [raw-min, raw-max]
//
// The kernel side is not configured here: `ip link set can0 type can bitrate 1000000
// [dbitrate 5000000 fd on] restart-ms 100 && ip link set can0 up` (restart-ms makes the kernel
// leave bus-off by itself). Design-time only: allocates, throws hal::OptionError naming the key.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "nanoloop/drivers/can/field.hpp"
#include "nanoloop/hal/channel.hpp"
#include "nanoloop/hal/options.hpp"

namespace nanoloop::drivers::can {

struct SignalConfig {
  std::string name;
  std::string unit;
  Field field;
  hal::Scaling scaling;                  ///< SI = scale * raw + offset (keys scale, offset)
  std::optional<std::uint64_t> raw_min;  ///< code patterns (field.hpp); integer fields only
  std::optional<std::uint64_t> raw_max;
  std::optional<double> min;  ///< SI range
  std::optional<double> max;
};

struct FrameConfig {
  std::uint32_t id = 0;  ///< 11 or 29 bits, no flags
  bool extended = false;
  hal::Direction direction = hal::Direction::kInput;
  std::uint8_t node = 0;  ///< 0: belongs to no node
  std::optional<std::uint8_t> length;
  bool fd = false;
  bool brs = false;
  double deadline_s = 0.0;    ///< inputs, > 0
  std::uint32_t divisor = 1;  ///< outputs, >= 1
  std::vector<SignalConfig> signals;
};

struct NodeConfig {
  std::uint8_t id = 0;
  double heartbeat_s = 0.0;  ///< 0: not watched
  bool emcy = true;
  double consumer_heartbeat_s = 0.0;  ///< written to the node's 0x1016 at open (0: not written)
  std::uint8_t consumer_subindex = 1;
};

/// nanoloop's own heartbeat (CiA 301 heartbeat producer), consumed by the drives.
struct HeartbeatConfig {
  std::uint8_t node_id = 0;  ///< 0: no heartbeat produced
  double period_s = 0.01;
};

struct SyncConfig {
  bool enabled = false;
  std::uint32_t id = 0x080;
  std::uint32_t divisor = 1;
  std::uint8_t counter_overflow = 0;  ///< 0: no counter byte
};

struct SocketCanConfig {
  std::string interface = "can0";
  std::uint64_t bitrate = 0;       ///< note; 0: not stated
  std::uint64_t data_bitrate = 0;  ///< note; 0: not stated
  bool fd = false;
  double rx_budget_s = 0.0;  ///< 0: a quarter of the sample period
  std::uint32_t rx_max_frames = 256;
  std::uint32_t tx_drop_cycles = 2;
  SyncConfig sync;
  HeartbeatConfig heartbeat;
  double sdo_timeout_s = 0.5;
  std::vector<NodeConfig> nodes;
  std::vector<FrameConfig> frames;
};

/// Reads and validates (validate_config); rejects unknown keys.
[[nodiscard]] SocketCanConfig socketcan_config_from_options(const hal::Options& options);

/// Everything that can be checked without the sample period or a socket: ranges, widths, fields
/// inside their frames, output fields not overlapping, unique channel names and CAN ids (also
/// against SYNC, EMCY and heartbeat ids), at most 512 kernel filters. Throws hal::OptionError
/// with the key as socketcan_config_from_options reads it ("frames[1].channels[0].bits").
void validate_config(const SocketCanConfig& config);

/// The valid CAN FD payload lengths are 0..8, 12, 16, 20, 24, 32, 48, 64.
[[nodiscard]] bool is_fd_length(std::size_t n) noexcept;
/// The smallest valid CAN FD length >= n (n <= 64).
[[nodiscard]] std::size_t round_up_fd_length(std::size_t n) noexcept;

/// Worst-case bits on the wire of one frame (classic: ISO 11898-1 with the maximum of stuff
/// bits; FD: the arbitration phase at the nominal rate, the data phase converted to nominal bit
/// times with data-bitrate). Used for the design-time bus load check.
[[nodiscard]] double frame_bit_times(std::size_t payload, bool extended, bool fd, bool brs,
                                     std::uint64_t bitrate, std::uint64_t data_bitrate) noexcept;

/// Fraction of `bitrate` the frames nanoloop sends (outputs at rate / divisor, SYNC) take at this
/// sample period; 0 when no bitrate is stated.
[[nodiscard]] double own_bus_load(const SocketCanConfig& config, double sample_period_s) noexcept;

}  // namespace nanoloop::drivers::can
