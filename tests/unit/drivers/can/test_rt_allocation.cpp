// The RT promise of the socketcan backend: read_inputs and write_outputs never reach the heap,
// whatever the bus does. 20000 cycles with every path active: classic and FD input frames,
// heartbeats, EMCY and error reset, error frames (bus-off and restart), unmapped ids, bad
// records, short frames, stale and out-of-range channels, SYNC with counter, output divisors,
// clamped and NaN outputs, a full send queue (EAGAIN). Counted by nanoloop::alloc_counter
// (operator new/delete and the C allocator) on this thread, only inside the backend calls; the
// test's own bus side uses stack buffers.
#include <gtest/gtest.h>
#include <linux/can/error.h>

#include <cmath>
#include <limits>

#include "can_seam.hpp"
#include "nanoloop/daemon/rt/alloc_counter.hpp"
#include "nanoloop/drivers/can/socketcan_backend.hpp"

namespace nanoloop::drivers::can {
namespace {

hal::Options everything() {
  return {{"fd", "true"},
          {"sync.enabled", "true"},
          {"sync.counter", "7"},
          {"heartbeat.node-id", "16"},  // nanoloop's own heartbeat, every 3rd cycle at 1 kHz
          {"heartbeat.period-s", "0.003"},
          {"nodes[0].id", "5"},
          {"nodes[0].heartbeat-s", "0.005"},
          {"frames[0].pdo", "tpdo1"},
          {"frames[0].node", "5"},
          {"frames[0].deadline-s", "0.0015"},
          {"frames[0].channels[0].name", "pos"},
          {"frames[0].channels[0].bits", "32"},
          {"frames[0].channels[0].signed", "true"},
          {"frames[0].channels[0].raw-max", "1000000"},
          {"frames[0].channels[0].scale", "1e-7"},
          {"frames[0].channels[1].name", "flag"},
          {"frames[0].channels[1].byte", "4"},
          {"frames[0].channels[1].bit", "2"},
          {"frames[0].channels[1].bits", "3"},
          {"frames[1].id", "0x190"},
          {"frames[1].direction", "input"},
          {"frames[1].fd", "true"},
          {"frames[1].deadline-s", "0.01"},
          {"frames[1].channels[0].name", "fdv"},
          {"frames[1].channels[0].byte", "40"},
          {"frames[1].channels[0].bits", "64"},
          {"frames[1].channels[0].float", "true"},
          {"frames[1].channels[0].endian", "big"},
          {"frames[2].pdo", "rpdo1"},
          {"frames[2].node", "5"},
          {"frames[2].channels[0].name", "u"},
          {"frames[2].channels[0].bits", "16"},
          {"frames[2].channels[0].signed", "true"},
          {"frames[2].channels[0].scale", "1e-3"},
          {"frames[3].id", "0x220"},
          {"frames[3].direction", "output"},
          {"frames[3].fd", "true"},
          {"frames[3].brs", "true"},
          {"frames[3].divisor", "3"},
          {"frames[3].channels[0].name", "v"},
          {"frames[3].channels[0].byte", "20"},
          {"frames[3].channels[0].bits", "32"},
          {"frames[3].channels[0].float", "true"}};
}

void drain(int fd) {
  alignas(8) std::array<std::uint8_t, 128> b{};
  while (::recv(fd, b.data(), b.size(), MSG_DONTWAIT) > 0) {
  }
}

TEST(CanRtAllocation, TheCounterSeesAnAllocationOnThisThread) {
  // Without this, "0 allocations" below could mean a counter that is not linked in.
  daemon::rt::ScopedAllocCount c;
  volatile std::size_t n = 100;
  std::vector<char> v(n);
  v[0] = 1;
  EXPECT_GE(c.counts().allocations, 1u);
}

TEST(CanRtAllocation, ReadInputsAndWriteOutputsAllocateNothingOver20000Cycles) {
  test::SeamPair pair;
  test::ManualClock clock;
  SocketCanBackend b(socketcan_config_from_options(everything()), 1e-3,
                     pair.seam(&clock, kUnixSeamSetup));  // with kernel time stamps (cmsg path)
  b.open();
  std::vector<hal::Sample> in(b.inputs().size());
  std::vector<double> out(b.outputs().size(), 0.0);
  const int node = pair.node();
  daemon::rt::AllocCounts inside{};
  std::uint64_t not_ok_samples = 0;
  std::uint64_t io_errors = 0;
  const auto count = [&inside](auto&& call) {
    daemon::rt::ScopedAllocCount c;
    call();
    const daemon::rt::AllocCounts d = c.counts();
    inside.allocations += d.allocations;
    inside.frees += d.frees;
    inside.bytes += d.bytes;
  };
  canfd_frame fd = test::fd_frame(0x190, std::vector<std::uint8_t>(48, 0));  // built outside
  for (int k = 0; k < 20000; ++k) {
    clock.advance_s(1e-3);
    const auto ku = static_cast<std::uint32_t>(k);
    if (k % 10 == 0)
      test::send_record(
          node, test::classic(0x705, {k % 500 < 450 ? std::uint8_t{5} : std::uint8_t{0x7F}}));
    if (k % 7 != 3) {
      can_frame f = test::classic(0x185, {0, 0, 0, 0, static_cast<std::uint8_t>(k)});
      const auto raw = static_cast<std::int32_t>((ku * 7919u) % 1200000u) - 100000;
      std::memcpy(f.data, &raw, 4);
      test::send_record(node, f);
    }
    if (k % 13 == 0) {
      const double v = k % 26 == 0 ? std::numeric_limits<double>::quiet_NaN() : k * 0.5;
      std::uint64_t bits = 0;
      std::memcpy(&bits, &v, 8);
      for (int i = 0; i < 8; ++i) fd.data[40 + i] = static_cast<std::uint8_t>(bits >> (56 - 8 * i));
      test::send_record(node, fd);
    }
    if (k % 97 == 0) test::send_record(node, test::classic(0x085, {0x10, 0x23, 1, 0, 0, 0, 0, 0}));
    if (k % 97 == 5) test::send_record(node, test::classic(0x085, {0, 0, 0, 0, 0, 0, 0, 0}));
    if (k % 211 == 0)
      test::send_record(node,
                        test::classic(CAN_ERR_FLAG | CAN_ERR_BUSOFF, {0, 0, 0, 0, 0, 0, 0, 0}));
    if (k % 211 == 2)
      test::send_record(node,
                        test::classic(CAN_ERR_FLAG | CAN_ERR_RESTARTED, {0, 0, 0, 0, 0, 0, 0, 0}));
    if (k % 17 == 0) test::send_record(node, test::classic(0x123, {1}));        // unmapped
    if (k % 19 == 0) test::send_record(node, test::classic(0x185, {1, 2}));     // short
    if (k % 23 == 0) test::send_bytes(node, std::vector<std::uint8_t>(20, 0));  // bad size
    out[0] = k % 50 == 0 ? std::numeric_limits<double>::quiet_NaN() : std::sin(k * 1e-2) * 40.0;
    out[1] = k * 0.25;
    count([&] {
      const hal::CycleStatus st = b.read_inputs(in);
      if (!st.ok()) ++io_errors;
    });
    for (const hal::Sample& s : in) not_ok_samples += s.status == hal::SampleStatus::kOk ? 0 : 1;
    count([&] { (void)b.write_outputs(out); });
    // The node does not read for 300 cycles out of every 2000: the queue fills, EAGAIN.
    if (k % 2000 < 1700) drain(node);
  }
  EXPECT_EQ(inside.allocations, 0u);
  EXPECT_EQ(inside.frees, 0u);
  EXPECT_EQ(inside.bytes, 0u);
  // Every path was taken.
  const BusStats& s = b.stats();
  EXPECT_GT(s.frames, 10000u);
  EXPECT_GT(s.heartbeats, 1000u);
  EXPECT_GT(s.emcy, 100u);
  EXPECT_GT(s.error_frames, 100u);
  EXPECT_GT(s.unmapped, 100u);
  EXPECT_GT(s.bad_records, 100u);
  EXPECT_GT(s.short_frames, 100u);
  EXPECT_GT(s.tx_dropped, 0u);
  EXPECT_GT(s.sync_sent, 10000u);
  EXPECT_GT(s.heartbeats_sent, 3000u);
  EXPECT_GT(not_ok_samples, 1000u);
  EXPECT_GT(io_errors, 100u);
}

}  // namespace
}  // namespace nanoloop::drivers::can
