#include "nanoloop/drivers/can/socket_seam.hpp"

#include <linux/can.h>
#include <net/if.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace nanoloop::drivers::can {

int open_can_raw_socket(const std::string& interface) {
  const int fd = ::socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
  if (fd < 0) {
    const int e = errno;
    throw std::runtime_error("socketcan backend on " + interface +
                             ": socket(PF_CAN, SOCK_RAW, CAN_RAW): " + std::strerror(e) +
                             (e == EAFNOSUPPORT
                                  ? " (this kernel has no SocketCAN: modprobe can-raw, or a kernel "
                                    "built with CONFIG_CAN_RAW)"
                                  : ""));
  }
  const unsigned index = ::if_nametoindex(interface.c_str());
  if (index == 0) {
    const int e = errno;
    ::close(fd);
    throw std::runtime_error("socketcan backend: no interface \"" + interface + "\" (" +
                             std::strerror(e) +
                             "; `ip -details link show` lists them; a virtual one for tests: "
                             "ip link add dev vcan0 type vcan && ip link set up vcan0)");
  }
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = static_cast<int>(index);
  if (::bind(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0) {
    const int e = errno;
    ::close(fd);
    throw std::runtime_error(
        "socketcan backend on " + interface + ": bind: " + std::strerror(e) +
        (e == ENETDOWN ? " (the interface is down: ip link set " + interface + " up)" : ""));
  }
  return fd;
}

SocketSeam kernel_seam() {
  SocketSeam s;
  s.open_socket = open_can_raw_socket;
  s.setup = kKernelCanSetup;
  return s;
}

}  // namespace nanoloop::drivers::can
