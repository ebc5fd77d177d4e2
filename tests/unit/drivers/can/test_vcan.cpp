// Opt-in: the backend on the kernel's own CAN_RAW socket, over a virtual CAN interface (default
// vcan0, or $NANOLOOP_VCAN). This is what the socketpair seam cannot show: the kernel filter
// (CAN_RAW_FILTER) dropping unmapped ids before they reach us, the real bind/ifindex path, the
// error-frame mask and FD switch being accepted, and kernel time stamps on a CAN socket. Where the
// kernel has no CAN or the interface is missing, the tests skip and say so (CI output then shows
// what was not tested). To run them:
//   modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0
// Not testable even here: error frames (vcan never produces them), bus-off, real bit timing.
#include <gtest/gtest.h>
#include <linux/can.h>
#include <net/if.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>

#include "can_seam.hpp"
#include "nanoloop/drivers/can/socketcan_backend.hpp"

namespace nanoloop::drivers::can {
namespace {

std::string vcan_name() {
  const char* e = std::getenv("NANOLOOP_VCAN");
  return e != nullptr && *e != '\0' ? e : "vcan0";
}

/// Empty if PF_CAN sockets work here; else why not.
std::string can_family_missing() {
  const int fd = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  if (fd < 0)
    return std::string("socket(PF_CAN, SOCK_RAW, CAN_RAW) failed: ") + std::strerror(errno);
  ::close(fd);
  return "";
}

TEST(CanVcan, KernelOpenerSaysWhenTheKernelHasNoCan) {
  if (can_family_missing().empty())
    GTEST_SKIP() << "this kernel has SocketCAN, so the EAFNOSUPPORT message cannot be checked";
  try {
    (void)open_can_raw_socket("can0");
    FAIL() << "socket(PF_CAN) failed a moment ago but the opener succeeded";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("socket(PF_CAN, SOCK_RAW, CAN_RAW)"), std::string::npos) << what;
    EXPECT_NE(what.find("can0"), std::string::npos) << what;
  }
}

TEST(CanVcan, BackendOnVcanFiltersInTheKernelDecodesAndSends) {
  if (const std::string why = can_family_missing(); !why.empty())
    GTEST_SKIP() << why << ": the kernel CAN_RAW path (filter, bind, options) is NOT tested here; "
                 << "only the socketpair seam is";
  const std::string ifname = vcan_name();
  if (::if_nametoindex(ifname.c_str()) == 0)
    GTEST_SKIP() << "no interface " << ifname << " (ip link add dev " << ifname
                 << " type vcan && ip link set up " << ifname << "; or set NANOLOOP_VCAN): the "
                 << "kernel CAN_RAW path is NOT tested here";
  const hal::Options o{{"interface", ifname},
                       {"sync.enabled", "true"},
                       {"nodes[0].id", "5"},
                       {"nodes[0].heartbeat-s", "1"},
                       {"frames[0].pdo", "tpdo1"},
                       {"frames[0].node", "5"},
                       {"frames[0].deadline-s", "1"},
                       {"frames[0].channels[0].name", "pos"},
                       {"frames[0].channels[0].bits", "16"},
                       {"frames[0].channels[0].signed", "true"},
                       {"frames[1].pdo", "rpdo1"},
                       {"frames[1].node", "5"},
                       {"frames[1].channels[0].name", "u"},
                       {"frames[1].channels[0].bits", "16"}};
  SocketCanBackend b(socketcan_config_from_options(o), 1e-3);  // the kernel seam
  ASSERT_NO_THROW(b.open());
  const int node = open_can_raw_socket(ifname);           // the node: no filter, sees everything
  test::send_record(node, test::classic(0x186, {9, 9}));  // not ours: the kernel drops it
  test::send_record(node, test::classic(0x185 | CAN_RTR_FLAG, {}));  // RTR: filtered too
  test::send_record(node, test::classic(0x705, {0x05}));
  test::send_record(node, test::classic(0x185, {0x2E, 0xFB}));  // -1234
  std::vector<hal::Sample> in(b.inputs().size());
  hal::CycleStatus st;
  for (int tries = 0; tries < 100 && b.stats().frames == 0; ++tries) {
    st = b.read_inputs(in);
    ::usleep(1000);
  }
  EXPECT_TRUE(st.ok());
  EXPECT_EQ(b.stats().frames, 1u);
  EXPECT_EQ(b.stats().heartbeats, 1u);
  EXPECT_EQ(b.stats().unmapped, 0u) << "the kernel filter should have dropped 0x186 and the RTR";
  EXPECT_EQ(in[0].status, hal::SampleStatus::kOk);
  EXPECT_EQ(in[0].value, -1234.0);
  std::vector<double> out{0x1234};
  ASSERT_TRUE(b.write_outputs(out).ok());
  std::vector<test::Received> rx;
  for (int tries = 0; tries < 100 && rx.size() < 2; ++tries) {
    for (auto& r : test::receive_all(node)) rx.push_back(std::move(r));
    ::usleep(1000);
  }
  ASSERT_EQ(rx.size(), 2u);
  EXPECT_EQ(rx[0].can_id, 0x205u);
  EXPECT_EQ(rx[0].data, (std::vector<std::uint8_t>{0x34, 0x12}));
  EXPECT_EQ(rx[1].can_id, 0x080u);
  ::close(node);
}

TEST(CanVcan, HeartbeatAndConsumerTimeGoOutOnTheKernelSocket) {
  if (const std::string why = can_family_missing(); !why.empty())
    GTEST_SKIP() << why << ": nanoloop's heartbeat and the 0x1016 SDO on a real CAN_RAW socket are "
                 << "NOT tested here; only the socketpair seam is";
  const std::string ifname = vcan_name();
  if (::if_nametoindex(ifname.c_str()) == 0)
    GTEST_SKIP() << "no interface " << ifname << " (ip link add dev " << ifname
                 << " type vcan && ip link set up " << ifname << "; or set NANOLOOP_VCAN): the "
                 << "heartbeat on the kernel path is NOT tested here";
  const hal::Options o{{"interface", ifname},
                       {"heartbeat.node-id", "16"},
                       {"heartbeat.period-s", "0.001"},
                       {"nodes[0].id", "5"},
                       {"nodes[0].consumer-heartbeat-s", "0.1"},
                       {"sdo-timeout-s", "1"},
                       {"frames[0].pdo", "rpdo1"},
                       {"frames[0].node", "5"},
                       {"frames[0].channels[0].name", "u"},
                       {"frames[0].channels[0].bits", "16"}};
  SocketCanBackend b(socketcan_config_from_options(o), 1e-3);  // the kernel seam
  const int node = open_can_raw_socket(ifname);  // node 5: answers the SDO, watches 0x710
  std::thread drive([node] {
    for (int tries = 0; tries < 1000; ++tries) {
      for (const auto& r : test::receive_all(node)) {
        if (r.can_id != 0x605u || r.data.size() != 8) continue;
        test::send_record(
            node, test::classic(0x585, {0x60, r.data[1], r.data[2], r.data[3], 0, 0, 0, 0}));
        return;
      }
      ::usleep(1000);
    }
  });
  ASSERT_NO_THROW(b.open());  // the kernel filter lets the 0x585 answer through
  drive.join();
  std::vector<double> out{0.0};
  ASSERT_TRUE(b.write_outputs(out).ok());
  std::vector<test::Received> rx;
  for (int tries = 0; tries < 100 && rx.size() < 2; ++tries) {
    for (auto& r : test::receive_all(node)) rx.push_back(std::move(r));
    ::usleep(1000);
  }
  ASSERT_EQ(rx.size(), 2u);
  EXPECT_EQ(rx[1].can_id, 0x710u);
  EXPECT_EQ(rx[1].data, (std::vector<std::uint8_t>{0x05}));
  ::close(node);
}

}  // namespace
}  // namespace nanoloop::drivers::can
