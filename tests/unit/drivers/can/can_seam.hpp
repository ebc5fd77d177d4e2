#pragma once
// Test side of the socketcan seam: a socketpair(AF_UNIX, SOCK_SEQPACKET) standing in for the
// CAN_RAW socket, a clock the test sets, and real struct can_frame / canfd_frame records
// (linux/can.h) written and read on the far end, where a node of the bus would be.

#include <linux/can.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <initializer_list>
#include <stdexcept>
#include <string>
#include <vector>

#include "nanoloop/drivers/can/socket_seam.hpp"

namespace nanoloop::drivers::can::test {

/// Time the test controls: monotonic and realtime nanoseconds.
struct ManualClock {
  std::int64_t mono_ns = 1'000'000'000;
  std::int64_t real_ns = 1'700'000'000'000'000'000;
  void advance_s(double s) {
    const auto d = static_cast<std::int64_t>(s * 1e9 + (s >= 0 ? 0.5 : -0.5));
    mono_ns += d;
    real_ns += d;
  }
};

/// One socketpair: the backend's end goes through the opener (once), the test keeps the node's.
class SeamPair {
 public:
  SeamPair() {
    if (::socketpair(AF_UNIX, SOCK_SEQPACKET | SOCK_NONBLOCK | SOCK_CLOEXEC, 0, fds_.data()) != 0)
      throw std::runtime_error(std::string("socketpair: ") + std::strerror(errno));
  }
  ~SeamPair() {
    if (fds_[0] >= 0 && !handed_out_) ::close(fds_[0]);
    if (fds_[1] >= 0) ::close(fds_[1]);
  }
  SeamPair(const SeamPair&) = delete;
  SeamPair& operator=(const SeamPair&) = delete;

  /// The seam: this pair's backend end, kUnixSeamSetup, and `clock` (nullptr: system clocks).
  SocketSeam seam(ManualClock* clock = nullptr, SocketSetup setup = kUnixSeamSetup) {
    SocketSeam s;
    s.open_socket = [this](const std::string&) {
      if (handed_out_) throw std::runtime_error("test seam: the socket was handed out already");
      handed_out_ = true;
      return fds_[0];
    };
    s.setup = setup;
    if (clock != nullptr) {
      s.monotonic_ns = [clock] { return clock->mono_ns; };
      s.realtime_ns = [clock] { return clock->real_ns; };
    }
    return s;
  }
  [[nodiscard]] int node() const noexcept { return fds_[1]; }
  /// Closes the node's end: the bus is gone.
  void close_node() {
    ::close(fds_[1]);
    fds_[1] = -1;
  }

 private:
  std::array<int, 2> fds_{-1, -1};
  bool handed_out_ = false;
};

inline can_frame classic(canid_t id, std::initializer_list<std::uint8_t> data) {
  can_frame f{};
  f.can_id = id;
  f.len = static_cast<std::uint8_t>(data.size());
  std::size_t i = 0;
  for (std::uint8_t b : data) f.data[i++] = b;
  return f;
}

inline canfd_frame fd_frame(canid_t id, const std::vector<std::uint8_t>& data,
                            std::uint8_t flags = CANFD_FDF) {
  canfd_frame f{};
  f.can_id = id;
  f.len = static_cast<std::uint8_t>(data.size());
  f.flags = flags;
  for (std::size_t i = 0; i < data.size(); ++i) f.data[i] = data[i];
  return f;
}

/// Writes one record (any trivially copyable struct) as one SEQPACKET message.
template <class Frame>
void send_record(int fd, const Frame& f) {
  const ssize_t n = ::send(fd, &f, sizeof f, MSG_DONTWAIT | MSG_NOSIGNAL);
  if (n != static_cast<ssize_t>(sizeof f))
    throw std::runtime_error(std::string("test node: send: ") + std::strerror(errno));
}
inline void send_bytes(int fd, const std::vector<std::uint8_t>& bytes) {
  const ssize_t n = ::send(fd, bytes.data(), bytes.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
  if (n != static_cast<ssize_t>(bytes.size()))
    throw std::runtime_error(std::string("test node: send: ") + std::strerror(errno));
}

/// One record as the node received it.
struct Received {
  canid_t can_id = 0;
  std::size_t record_size = 0;  ///< 16 or 72
  std::uint8_t flags = 0;       ///< canfd_frame.flags
  std::vector<std::uint8_t> data;
};

/// Everything queued at the node's end, in order.
inline std::vector<Received> receive_all(int fd) {
  std::vector<Received> out;
  for (;;) {
    alignas(8) std::array<std::uint8_t, 128> b{};
    const ssize_t n = ::recv(fd, b.data(), b.size(), MSG_DONTWAIT);
    if (n <= 0) break;
    Received r;
    r.record_size = static_cast<std::size_t>(n);
    std::memcpy(&r.can_id, b.data(), sizeof r.can_id);
    r.flags = n == static_cast<ssize_t>(sizeof(canfd_frame)) ? b[5] : 0;
    r.data.assign(b.begin() + 8, b.begin() + 8 + b[4]);
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace nanoloop::drivers::can::test
