#pragma once
// The thin seam between the socketcan backend and the kernel: where the socket comes from, which
// socket options are applied to it, and which clock the deadlines are measured on.
//
// In production (kernel_seam()) the socket is socket(PF_CAN, SOCK_RAW, CAN_RAW) bound to the
// interface, with every option. Tests pass one end of socketpair(AF_UNIX, SOCK_SEQPACKET), which
// keeps what matters of a CAN_RAW socket: one record per message (16-byte struct can_frame,
// 72-byte struct canfd_frame), EAGAIN when empty (or when the peer's queue is full on send), and
// SO_TIMESTAMPNS receive time stamps. What it lacks are the CAN_RAW options: no kernel filter
// (the decoder ignores unmapped ids anyway, so the filter is applied in user space), no error
// frame mask (the test writes error frames itself), no FD switch (records are told apart by
// size), no SO_RXQ_OVFL. kUnixSeamSetup names exactly that subset.

#include <cstdint>
#include <functional>
#include <string>

namespace nanoloop::drivers::can {

/// Socket options the backend applies in open(), as bit flags.
enum class SocketSetup : std::uint8_t {
  kNone = 0,
  kNonblocking = 1u << 0,  ///< O_NONBLOCK (every call also passes MSG_DONTWAIT)
  kFilters = 1u << 1,      ///< CAN_RAW_FILTER for exactly the mapped ids
  kErrorFrames = 1u << 2,  ///< CAN_RAW_ERR_FILTER = CAN_ERR_MASK (every error class)
  kFdFrames = 1u << 3,     ///< CAN_RAW_FD_FRAMES (only when the config has fd), interface MTU check
  kTimestamps = 1u << 4,   ///< SO_TIMESTAMPNS
  kRxOverflow = 1u << 5,   ///< SO_RXQ_OVFL: the kernel's drop counter with each record
};

[[nodiscard]] constexpr SocketSetup operator|(SocketSetup a, SocketSetup b) noexcept {
  return static_cast<SocketSetup>(static_cast<std::uint8_t>(a) | static_cast<std::uint8_t>(b));
}
[[nodiscard]] constexpr bool has(SocketSetup set, SocketSetup flag) noexcept {
  return (static_cast<std::uint8_t>(set) & static_cast<std::uint8_t>(flag)) != 0;
}

inline constexpr SocketSetup kKernelCanSetup = SocketSetup::kNonblocking | SocketSetup::kFilters |
                                               SocketSetup::kErrorFrames | SocketSetup::kFdFrames |
                                               SocketSetup::kTimestamps | SocketSetup::kRxOverflow;
/// What an AF_UNIX socketpair supports (checked by the tests).
inline constexpr SocketSetup kUnixSeamSetup = SocketSetup::kNonblocking | SocketSetup::kTimestamps;

struct SocketSeam {
  /// Returns a socket for the interface, ready to receive (bound); the backend owns it from then
  /// on and closes it in close(). Throws std::runtime_error with a message naming the problem.
  std::function<int(const std::string& interface)> open_socket;
  SocketSetup setup = kKernelCanSetup;
  /// Monotonic time [ns] for deadlines, heartbeat times and the receive budget. Empty:
  /// CLOCK_MONOTONIC. Called on the RT path: must not allocate or throw.
  std::function<std::int64_t()> monotonic_ns;
  /// CLOCK_REALTIME [ns], the clock of SO_TIMESTAMPNS stamps; converts them to monotonic time
  /// once per cycle. Empty: CLOCK_REALTIME.
  std::function<std::int64_t()> realtime_ns;
};

/// socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW) bound to the interface.
/// Throws std::runtime_error naming the interface and the errno text (EAFNOSUPPORT: the kernel
/// has no CAN; ENODEV: no such interface).
[[nodiscard]] int open_can_raw_socket(const std::string& interface);

/// The production seam: open_can_raw_socket, every option, the system clocks.
[[nodiscard]] SocketSeam kernel_seam();

}  // namespace nanoloop::drivers::can
