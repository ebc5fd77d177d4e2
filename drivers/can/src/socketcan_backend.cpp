#include "nanoloop/drivers/can/socketcan_backend.hpp"

#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <stdexcept>
#include <string>

namespace nanoloop::drivers::can {

namespace {

constexpr std::size_t kRxBatch = 16;           // records per recvmmsg
constexpr std::size_t kRxRecord = 128;         // > 72: a larger record shows as truncated, i.e. bad
constexpr int kMaxEintr = 3;                   // retries of an interrupted call, then give up
constexpr std::size_t kMaxDiscard = 1u << 16;  // open(): records thrown away at most

std::int64_t clock_ns(clockid_t id) noexcept {
  timespec ts{};
  ::clock_gettime(id, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

std::string errno_text(int e) { return std::strerror(e); }

}  // namespace

struct SocketCanBackend::Buffers {
  struct alignas(8) Record {
    std::array<std::uint8_t, kRxRecord> bytes;
  };
  struct alignas(alignof(cmsghdr)) Control {
    std::array<char, CMSG_SPACE(sizeof(timespec)) + CMSG_SPACE(sizeof(std::uint32_t)) + 64> bytes;
  };
  std::array<Record, kRxBatch> rx{};
  std::array<Control, kRxBatch> control{};
  std::array<iovec, kRxBatch> rx_iov{};
  std::array<mmsghdr, kRxBatch> rx_msg{};
  std::vector<const TxRecord*> due;
  std::vector<iovec> tx_iov;
  std::vector<mmsghdr> tx_msg;
};

SocketCanBackend::SocketCanBackend(const SocketCanConfig& config, double sample_period_s,
                                   SocketSeam seam)
    : codec_(config), period_s_(sample_period_s), seam_(std::move(seam)) {
  if (!(period_s_ > 0.0) || !std::isfinite(period_s_))
    throw std::invalid_argument("socketcan backend: sample period must be finite and > 0 (got " +
                                std::to_string(period_s_) + " s)");
  if (!seam_.open_socket) throw std::invalid_argument("socketcan backend: the seam has no opener");
  const SocketCanConfig& c = codec_.config();
  const double load = own_bus_load(c, period_s_);
  if (load > 1.0)
    throw hal::OptionError(
        "bitrate", "the frames nanoloop sends (outputs and SYNC) need " +
                       std::to_string(static_cast<int>(std::lround(load * 100.0))) + " % of " +
                       std::to_string(c.bitrate) + " bit/s at " + std::to_string(1.0 / period_s_) +
                       " Hz: lower the loop rate, raise the divisors, or pack the outputs tighter");
  // The heartbeat never comes later than heartbeat.period-s: floor, at least every cycle.
  codec_.set_heartbeat_divisor(static_cast<std::uint32_t>(
      std::clamp(std::floor(c.heartbeat.period_s / period_s_ + 1e-9), 1.0, 4.0e9)));
  const double budget_s = c.rx_budget_s > 0.0 ? c.rx_budget_s : 0.25 * period_s_;
  rx_budget_ns_ = static_cast<std::int64_t>(std::llround(budget_s * 1e9));
  buf_ = std::make_unique<Buffers>();
  buf_->due.assign(codec_.max_due(), nullptr);
  buf_->tx_iov.assign(codec_.max_due(), iovec{});
  buf_->tx_msg.assign(codec_.max_due(), mmsghdr{});
  for (std::size_t k = 0; k < kRxBatch; ++k) {
    buf_->rx_iov[k] = {buf_->rx[k].bytes.data(), kRxRecord};
    buf_->rx_msg[k].msg_hdr.msg_iov = &buf_->rx_iov[k];
    buf_->rx_msg[k].msg_hdr.msg_iovlen = 1;
  }
}

SocketCanBackend::~SocketCanBackend() { close(); }

double SocketCanBackend::rx_budget_s() const noexcept {
  return static_cast<double>(rx_budget_ns_) * 1e-9;
}

std::int64_t SocketCanBackend::monotonic_now() const noexcept {
  return seam_.monotonic_ns ? seam_.monotonic_ns() : clock_ns(CLOCK_MONOTONIC);
}

std::int64_t SocketCanBackend::realtime_now() const noexcept {
  return seam_.realtime_ns ? seam_.realtime_ns() : clock_ns(CLOCK_REALTIME);
}

void SocketCanBackend::apply_socket_options() {
  const SocketCanConfig& c = codec_.config();
  const SocketSetup setup = seam_.setup;
  const auto fail = [&](const std::string& what, int e) {
    throw std::runtime_error("socketcan backend on " + c.interface + ": " + what + ": " +
                             errno_text(e));
  };
  const auto set_int = [&](int level, int name, int value, const char* what) {
    if (::setsockopt(fd_, level, name, &value, sizeof value) != 0) fail(what, errno);
  };
  if (has(setup, SocketSetup::kNonblocking)) {
    const int flags = ::fcntl(fd_, F_GETFL);
    if (flags < 0 || ::fcntl(fd_, F_SETFL, flags | O_NONBLOCK) != 0)
      fail("fcntl(O_NONBLOCK)", errno);
  }
  if (has(setup, SocketSetup::kFilters)) {
    std::vector<can_filter> filters;
    for (const std::uint32_t key : codec_.receive_ids()) {
      const bool ext = (key & CAN_EFF_FLAG) != 0;
      // The EFF and RTR flags in the mask: only data frames of exactly this id and format.
      filters.push_back({key, (ext ? CAN_EFF_MASK : CAN_SFF_MASK) | CAN_EFF_FLAG | CAN_RTR_FLAG});
    }
    const auto size = static_cast<socklen_t>(filters.size() * sizeof(can_filter));
    if (::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_FILTER, filters.empty() ? nullptr : filters.data(),
                     size) != 0)
      fail("setsockopt(CAN_RAW_FILTER, " + std::to_string(filters.size()) + " ids)", errno);
  }
  if (has(setup, SocketSetup::kErrorFrames)) {
    const can_err_mask_t mask = CAN_ERR_MASK;
    if (::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &mask, sizeof mask) != 0)
      fail("setsockopt(CAN_RAW_ERR_FILTER)", errno);
  }
  if (has(setup, SocketSetup::kFdFrames) && c.fd) {
    set_int(SOL_CAN_RAW, CAN_RAW_FD_FRAMES, 1, "setsockopt(CAN_RAW_FD_FRAMES)");
    ifreq ifr{};
    std::strncpy(ifr.ifr_name, c.interface.c_str(), IFNAMSIZ - 1);
    if (::ioctl(fd_, SIOCGIFMTU, &ifr) != 0) fail("ioctl(SIOCGIFMTU)", errno);
    if (ifr.ifr_mtu != static_cast<int>(CANFD_MTU))
      throw std::runtime_error("socketcan backend on " + c.interface +
                               ": fd: true, but the "
                               "interface's MTU is " +
                               std::to_string(ifr.ifr_mtu) + ", not CAN FD's 72 (ip link set " +
                               c.interface + " type can bitrate ... dbitrate ... fd on)");
  }
  if (has(setup, SocketSetup::kTimestamps))
    set_int(SOL_SOCKET, SO_TIMESTAMPNS, 1, "setsockopt(SO_TIMESTAMPNS)");
  if (has(setup, SocketSetup::kRxOverflow))
    set_int(SOL_SOCKET, SO_RXQ_OVFL, 1, "setsockopt(SO_RXQ_OVFL)");
}

void SocketCanBackend::discard_queued() noexcept {
  std::array<std::uint8_t, kRxRecord> b{};
  for (std::size_t n = 0; n < kMaxDiscard; ++n) {
    if (::recv(fd_, b.data(), b.size(), MSG_DONTWAIT) <= 0) break;
  }
}

void SocketCanBackend::open() {
  const std::string& ifname = codec_.config().interface;
  if (fd_ >= 0) throw std::runtime_error("socketcan backend on " + ifname + ": already open");
  const int fd = seam_.open_socket(ifname);
  if (fd < 0)
    throw std::runtime_error("socketcan backend on " + ifname + ": the opener returned no socket");
  fd_ = fd;
  try {
    apply_socket_options();
  } catch (...) {
    close();
    throw;
  }
  // Records queued before the filter was set, or before this open, say nothing about now.
  discard_queued();
  try {
    write_consumer_times();
  } catch (...) {
    close();
    throw;
  }
  codec_.reset();
  tx_cycle_ = 0;
  tx_drop_run_ = 0;
}

void SocketCanBackend::write_consumer_times() {
  const SocketCanConfig& c = codec_.config();
  for (std::size_t i = 0; i < c.nodes.size(); ++i) {
    const NodeConfig& n = c.nodes[i];
    if (!(n.consumer_heartbeat_s > 0.0)) continue;
    const auto ms = static_cast<std::uint16_t>(std::lround(n.consumer_heartbeat_s * 1000.0));
    const std::array<std::uint8_t, 8> request =
        canopen::sdo_download_u32(canopen::kConsumerHeartbeatObject, n.consumer_subindex,
                                  canopen::consumer_heartbeat_entry(c.heartbeat.node_id, ms));
    const std::string what = "socketcan backend on " + c.interface + ": node " +
                             std::to_string(n.id) + ", writing its heartbeat consumer time " +
                             "(object 0x1016 sub " + std::to_string(n.consumer_subindex) + " = " +
                             std::to_string(ms) + " ms for node " +
                             std::to_string(c.heartbeat.node_id) + ", nodes[" + std::to_string(i) +
                             "].consumer-heartbeat-s) by SDO: ";
    can_frame f{};
    f.can_id = canopen::sdo_request_cob_id(n.id);
    f.len = 8;
    std::memcpy(f.data, request.data(), request.size());
    if (::send(fd_, &f, sizeof f, MSG_DONTWAIT | MSG_NOSIGNAL) != static_cast<ssize_t>(sizeof f))
      throw std::runtime_error(what + "send: " + errno_text(errno));
    // Not the seam's clock: open() waits in real time, whatever clock the cycle runs on.
    const std::int64_t deadline =
        clock_ns(CLOCK_MONOTONIC) + static_cast<std::int64_t>(std::llround(c.sdo_timeout_s * 1e9));
    for (;;) {
      const std::int64_t left = deadline - clock_ns(CLOCK_MONOTONIC);
      if (left <= 0) {
        char t[32];
        std::snprintf(t, sizeof t, "%g", c.sdo_timeout_s);
        throw std::runtime_error(what + "no answer within sdo-timeout-s = " + t +
                                 " s (is the node on the bus and powered? A drive without object "
                                 "0x1016: set consumer-heartbeat-s: 0 and configure its heartbeat "
                                 "watch by hand, see drivers/can/README.md)");
      }
      pollfd p{fd_, POLLIN, 0};
      const int r = ::poll(&p, 1, static_cast<int>(std::max<std::int64_t>(1, left / 1000000)));
      if (r < 0 && errno != EINTR) throw std::runtime_error(what + "poll: " + errno_text(errno));
      if (r <= 0) continue;
      alignas(8) std::array<std::uint8_t, kRxRecord> b{};
      const ssize_t got = ::recv(fd_, b.data(), b.size(), MSG_DONTWAIT);
      if (got == 0) throw std::runtime_error(what + "the bus closed (the peer is gone)");
      if (got < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) continue;
        throw std::runtime_error(what + "recv: " + errno_text(errno));
      }
      if (static_cast<std::size_t>(got) < kClassicRecord) continue;
      can_frame a{};
      std::memcpy(&a, b.data(), sizeof a);
      if ((a.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0 ||
          a.can_id != canopen::sdo_response_cob_id(n.id))
        continue;  // anything else on the bus meanwhile: not the answer
      const canopen::SdoAnswer ans = canopen::parse_sdo_answer(
          a.data, a.len, canopen::kConsumerHeartbeatObject, n.consumer_subindex);
      if (ans.kind == canopen::SdoAnswer::Kind::kDone) break;
      if (ans.kind == canopen::SdoAnswer::Kind::kAbort) {
        char code[16];
        std::snprintf(code, sizeof code, "0x%08X", ans.abort_code);
        const std::string_view text = canopen::sdo_abort_text(ans.abort_code);
        throw std::runtime_error(what + "refused, SDO abort " + code +
                                 (text.empty() ? std::string() : " (" + std::string(text) + ")") +
                                 "; a drive that cannot take it: consumer-heartbeat-s: 0, and "
                                 "configure its heartbeat watch by hand");
      }
    }
  }
}

void SocketCanBackend::close() noexcept {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

hal::CycleStatus SocketCanBackend::read_inputs(std::span<hal::Sample> samples) noexcept {
  hal::CycleStatus st;
  if (fd_ < 0) {
    st.error = hal::BackendError::kNotOpen;
    return st;
  }
  if (samples.size() != codec_.inputs().size()) {
    st.error = hal::BackendError::kSizeMismatch;
    return st;
  }
  BusStats& bs = codec_.stats();
  Buffers& b = *buf_;
  const bool stamped = has(seam_.setup, SocketSetup::kTimestamps);
  const std::int64_t t0 = monotonic_now();
  // Kernel stamps are CLOCK_REALTIME: moved onto the monotonic clock with this cycle's offset
  // (a step of the realtime clock mis-dates only the records queued across it).
  const std::int64_t real_minus_mono = stamped ? realtime_now() - t0 : 0;
  const std::size_t max_frames = codec_.config().rx_max_frames;
  std::size_t taken = 0;
  std::int64_t t = t0;
  bool drained = false;
  bool failed = false;
  int interrupted = 0;
  while (taken < max_frames) {
    const std::size_t want = std::min(kRxBatch, max_frames - taken);
    for (std::size_t k = 0; k < want; ++k) {
      msghdr& h = b.rx_msg[k].msg_hdr;
      h.msg_control = b.control[k].bytes.data();
      h.msg_controllen = b.control[k].bytes.size();
      h.msg_flags = 0;
      b.rx_msg[k].msg_len = 0;
    }
    const int n =
        ::recvmmsg(fd_, b.rx_msg.data(), static_cast<unsigned>(want), MSG_DONTWAIT, nullptr);
    if (n < 0) {
      const int e = errno;
      if (e == EINTR && ++interrupted <= kMaxEintr) continue;
      if (e == EAGAIN || e == EWOULDBLOCK) {
        drained = true;
      } else {
        ++bs.rx_errors;
        failed = true;
      }
      break;
    }
    t = monotonic_now();
    for (int k = 0; k < n; ++k) {
      const mmsghdr& m = b.rx_msg[static_cast<std::size_t>(k)];
      if (m.msg_len == 0) {
        // End of stream: the peer of a socketpair is gone (CAN_RAW never does this).
        ++bs.rx_errors;
        failed = true;
        break;
      }
      std::int64_t rx_ns = t;
      const msghdr& h = m.msg_hdr;
      for (cmsghdr* c = CMSG_FIRSTHDR(&h); c != nullptr;
           c = CMSG_NXTHDR(const_cast<msghdr*>(&h), c)) {
        if (c->cmsg_level != SOL_SOCKET) continue;
        if (c->cmsg_type == SCM_TIMESTAMPNS && c->cmsg_len >= CMSG_LEN(sizeof(timespec))) {
          timespec ts{};
          std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
          rx_ns = static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec - real_minus_mono;
        } else if (c->cmsg_type == SO_RXQ_OVFL && c->cmsg_len >= CMSG_LEN(sizeof(std::uint32_t))) {
          std::uint32_t dropped = 0;
          std::memcpy(&dropped, CMSG_DATA(c), sizeof dropped);
          bs.rx_dropped = dropped;
        }
      }
      const std::size_t len =
          (h.msg_flags & MSG_TRUNC) != 0 ? kRxRecord : std::min<std::size_t>(m.msg_len, kRxRecord);
      (void)codec_.on_record({b.rx[static_cast<std::size_t>(k)].bytes.data(), len}, rx_ns);
    }
    if (failed) break;
    taken += static_cast<std::size_t>(n);
    if (static_cast<std::size_t>(n) < want) {
      drained = true;  // MSG_DONTWAIT returned what was there: the queue is empty
      break;
    }
    if (t - t0 > rx_budget_ns_) break;
  }
  if (!drained && !failed) {
    // Stopped at a bound: is anything left? (Only here, so the usual cycle costs one call.)
    std::uint8_t probe = 0;
    if (::recv(fd_, &probe, 0, MSG_PEEK | MSG_DONTWAIT) < 0 &&
        (errno == EAGAIN || errno == EWOULDBLOCK))
      drained = true;
  }
  if (!drained && !failed) {
    ++bs.rx_budget_exhausted;
    st.slow_cycle = true;
    st.extra_latency_s =
        static_cast<double>(std::max<std::int64_t>(0, t - t0 - rx_budget_ns_)) * 1e-9;
  }
  const bool bus_fault = codec_.take_bus_fault();
  codec_.evaluate(t0, samples);
  // A faulted node that owns an output frame fails the read, not (only) the write: the loop then
  // trips before computing, and the safe value goes out in this very cycle.
  if (failed || bus_fault || codec_.output_node_fault()) st.error = hal::BackendError::kIoError;
  return st;
}

hal::CycleStatus SocketCanBackend::write_outputs(std::span<const double> values) noexcept {
  hal::CycleStatus st;
  if (fd_ < 0) {
    st.error = hal::BackendError::kNotOpen;
    return st;
  }
  if (values.size() != codec_.outputs().size()) {
    st.error = hal::BackendError::kSizeMismatch;
    return st;
  }
  BusStats& bs = codec_.stats();
  Buffers& b = *buf_;
  codec_.pack(values, st);
  const std::size_t n = codec_.collect_due(tx_cycle_++, b.due);
  for (std::size_t k = 0; k < n; ++k) {
    const std::span<const std::uint8_t> r = b.due[k]->record();
    b.tx_iov[k] = {const_cast<std::uint8_t*>(r.data()), r.size()};
    b.tx_msg[k] = mmsghdr{};
    b.tx_msg[k].msg_hdr.msg_iov = &b.tx_iov[k];
    b.tx_msg[k].msg_hdr.msg_iovlen = 1;
  }
  std::size_t sent = 0;
  bool dropped = false;
  bool failed = false;
  int interrupted = 0;
  while (sent < n) {
    // MSG_NOSIGNAL: a socketpair whose peer is gone would raise SIGPIPE.
    const int r = ::sendmmsg(fd_, b.tx_msg.data() + sent, static_cast<unsigned>(n - sent),
                             MSG_DONTWAIT | MSG_NOSIGNAL);
    if (r < 0) {
      const int e = errno;
      if (e == EINTR && ++interrupted <= kMaxEintr) continue;
      if (e == EAGAIN || e == EWOULDBLOCK || e == ENOBUFS) {
        dropped = true;  // the queue is full: these frames are lost for this cycle
        bs.tx_dropped += n - sent;
      } else {
        failed = true;
        ++bs.tx_errors;
      }
      break;
    }
    for (std::size_t k = sent; k < sent + static_cast<std::size_t>(r); ++k) {
      ++bs.tx_frames;
      if (codec_.is_sync(b.due[k])) ++bs.sync_sent;
      if (codec_.is_heartbeat(b.due[k])) ++bs.heartbeats_sent;
    }
    sent += static_cast<std::size_t>(r);
  }
  tx_drop_run_ = dropped ? tx_drop_run_ + 1 : 0;
  if (failed || tx_drop_run_ > codec_.config().tx_drop_cycles)
    st.error = hal::BackendError::kIoError;
  return st;
}

std::unique_ptr<hal::Backend> make_socketcan_backend(const hal::Options& options,
                                                     const hal::BackendContext& context,
                                                     const SocketSeam& seam) {
  return std::make_unique<SocketCanBackend>(socketcan_config_from_options(options),
                                            context.sample_period_s, seam);
}

void add_can_backend(hal::BackendRegistry& registry) { add_can_backend(registry, kernel_seam()); }

void add_can_backend(hal::BackendRegistry& registry, SocketSeam seam) {
  registry.add("socketcan",
               [seam = std::move(seam)](const hal::Options& o, const hal::BackendContext& ctx) {
                 return make_socketcan_backend(o, ctx, seam);
               });
}

}  // namespace nanoloop::drivers::can
