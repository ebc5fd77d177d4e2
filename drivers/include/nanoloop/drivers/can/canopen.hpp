#pragma once
// The CANopen (CiA 301) pieces the socketcan backend speaks: the predefined connection set's
// default COB-IDs, NMT states as the heartbeat reports them, and the EMCY record.
//
//   NMT                 0x000          (not produced: nanoloop is no NMT master)
//   SYNC                0x080          produced by the backend, once per cycle or per divisor
//   EMCY                0x080 + node   consumed: error code != 0 is a node fault
//   TPDO1..4            0x180/0x280/0x380/0x480 + node   node -> nanoloop: inputs
//   RPDO1..4            0x200/0x300/0x400/0x500 + node   nanoloop -> node: outputs
//   heartbeat           0x700 + node   consumed: missing longer than its time is a node fault;
//                       0x700 + own    produced (heartbeat.node-id), consumed by the drives
//   SDO                 0x600 + node   request (open() only: the drive's heartbeat consumer time)
//                       0x580 + node   response
//
// Node ids are 1..127 (CiA 301 7.2.2.1); 0 is the broadcast address and not a node.

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string_view>

namespace nanoloop::drivers::can::canopen {

inline constexpr std::uint32_t kSyncCobId = 0x080;
inline constexpr std::uint32_t kEmcyBase = 0x080;
inline constexpr std::uint32_t kHeartbeatBase = 0x700;
inline constexpr std::uint8_t kMinNode = 1;
inline constexpr std::uint8_t kMaxNode = 127;
/// SYNC counter (CiA 301 7.2.5.2): overflow value 2..240, counter runs 1..overflow.
inline constexpr std::uint8_t kMinSyncOverflow = 2;
inline constexpr std::uint8_t kMaxSyncOverflow = 240;

/// Default COB-ID of TPDO n (1..4) of a node: 0x180, 0x280, 0x380, 0x480 + node.
[[nodiscard]] constexpr std::uint32_t tpdo_cob_id(int n, std::uint8_t node) noexcept {
  return 0x080u + 0x100u * static_cast<std::uint32_t>(n) + node;
}
/// Default COB-ID of RPDO n (1..4) of a node: 0x200, 0x300, 0x400, 0x500 + node.
[[nodiscard]] constexpr std::uint32_t rpdo_cob_id(int n, std::uint8_t node) noexcept {
  return 0x100u + 0x100u * static_cast<std::uint32_t>(n) + node;
}
[[nodiscard]] constexpr std::uint32_t emcy_cob_id(std::uint8_t node) noexcept {
  return kEmcyBase + node;
}
[[nodiscard]] constexpr std::uint32_t heartbeat_cob_id(std::uint8_t node) noexcept {
  return kHeartbeatBase + node;
}

inline constexpr std::uint32_t kSdoRequestBase = 0x600;   ///< client -> server (the node)
inline constexpr std::uint32_t kSdoResponseBase = 0x580;  ///< server (the node) -> client
[[nodiscard]] constexpr std::uint32_t sdo_request_cob_id(std::uint8_t node) noexcept {
  return kSdoRequestBase + node;
}
[[nodiscard]] constexpr std::uint32_t sdo_response_cob_id(std::uint8_t node) noexcept {
  return kSdoResponseBase + node;
}

/// Object 1016h, consumer heartbeat time (CiA 301 7.5.2.20): sub-index n is an UNSIGNED32 with
/// the producer's node id in bits 16-23 and the time [ms] in bits 0-15 (0: not watched).
inline constexpr std::uint16_t kConsumerHeartbeatObject = 0x1016;
[[nodiscard]] constexpr std::uint32_t consumer_heartbeat_entry(std::uint8_t producer,
                                                               std::uint16_t ms) noexcept {
  return (std::uint32_t{producer} << 16) | ms;
}

/// An expedited SDO download of 4 bytes (CiA 301 7.2.4.3.3, initiate download request:
/// ccs = 1, n = 0, e = 1, s = 1, i.e. command byte 0x23), index little endian, then the value.
[[nodiscard]] constexpr std::array<std::uint8_t, 8> sdo_download_u32(std::uint16_t index,
                                                                     std::uint8_t sub,
                                                                     std::uint32_t value) noexcept {
  return {0x23,
          static_cast<std::uint8_t>(index & 0xFFu),
          static_cast<std::uint8_t>(index >> 8),
          sub,
          static_cast<std::uint8_t>(value & 0xFFu),
          static_cast<std::uint8_t>((value >> 8) & 0xFFu),
          static_cast<std::uint8_t>((value >> 16) & 0xFFu),
          static_cast<std::uint8_t>(value >> 24)};
}

/// A node's answer to that download: 0x60 (initiate download response) or 0x80 (abort, with
/// its UNSIGNED32 abort code in bytes 4-7), for the same index and sub-index.
struct SdoAnswer {
  enum class Kind : std::uint8_t { kUnrelated, kDone, kAbort } kind = Kind::kUnrelated;
  std::uint32_t abort_code = 0;
};
[[nodiscard]] constexpr SdoAnswer parse_sdo_answer(const std::uint8_t* d, std::size_t len,
                                                   std::uint16_t index, std::uint8_t sub) noexcept {
  if (len < 8 || d[1] != (index & 0xFFu) || d[2] != (index >> 8) || d[3] != sub) return {};
  if (d[0] == 0x60) return {SdoAnswer::Kind::kDone, 0};
  if (d[0] == 0x80)
    return {SdoAnswer::Kind::kAbort, std::uint32_t{d[4]} | (std::uint32_t{d[5]} << 8) |
                                         (std::uint32_t{d[6]} << 16) | (std::uint32_t{d[7]} << 24)};
  return {};
}
/// The CiA 301 text of the abort codes a write of 1016h can get, "" for others.
[[nodiscard]] std::string_view sdo_abort_text(std::uint32_t code) noexcept;

/// The NMT state byte of a heartbeat (CiA 301 7.2.8.3.2.2); bit 7 is reserved and ignored.
enum class NmtState : std::uint8_t {
  kBootUp = 0x00,
  kStopped = 0x04,
  kOperational = 0x05,
  kPreOperational = 0x7F,
  kUnknown = 0xFF,  ///< no heartbeat seen yet, or a state byte CiA 301 does not define
};

[[nodiscard]] constexpr NmtState nmt_state_from_byte(std::uint8_t b) noexcept {
  switch (b & 0x7Fu) {
    case 0x00:
      return NmtState::kBootUp;
    case 0x04:
      return NmtState::kStopped;
    case 0x05:
      return NmtState::kOperational;
    case 0x7F:
      return NmtState::kPreOperational;
    default:
      return NmtState::kUnknown;
  }
}

[[nodiscard]] std::string_view to_string(NmtState s) noexcept;

/// One EMCY message (CiA 301 7.2.7.3.1): error code (little endian, bytes 0-1), error register
/// (object 1001h, byte 2), manufacturer-specific bytes 3-7. Code 0x0000 is "error reset or no
/// error": with an empty error register it clears the node's EMCY fault.
struct EmcyRecord {
  std::uint16_t code = 0;
  std::uint8_t error_register = 0;
  std::array<std::uint8_t, 5> manufacturer{};
  std::int64_t time_ns = 0;  ///< receive time, the backend's monotonic clock
};

}  // namespace nanoloop::drivers::can::canopen
