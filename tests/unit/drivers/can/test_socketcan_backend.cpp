// The socketcan backend through its seam: real struct can_frame / canfd_frame records over
// socketpair(AF_UNIX, SOCK_SEQPACKET), time from a manual clock (or the kernel's SO_TIMESTAMPNS
// stamps), the expected values from the frame layouts and CiA 301, not from the code.
#include <gtest/gtest.h>
#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>

#include <chrono>
#include <cmath>
#include <ctime>
#include <limits>

#include "field_cases.hpp"
#include "rig.hpp"

namespace nanoloop::drivers::can {
namespace {

using hal::BackendError;
using hal::SampleStatus;
using test::classic;
using test::fd_frame;
using test::Rig;

// ---- decoding -------------------------------------------------------------------------------

TEST(SocketCan, EveryWidthSignednessAndEndiannessDecodesWithScaleAndOffset) {
  // One input frame per case (id 0x100 + k), an unsigned and a signed channel on the same bytes,
  // SI = 0.5 raw + 3.
  hal::Options o;
  std::vector<test::Case> cases;
  std::vector<const std::array<std::uint8_t, 8>*> payloads;
  for (const auto& c : test::kNegativeCases) {
    cases.push_back(c);
    payloads.push_back(&test::kNegative);
  }
  for (const auto& c : test::kPositiveCases) {
    cases.push_back(c);
    payloads.push_back(&test::kPositive);
  }
  for (std::size_t k = 0; k < cases.size(); ++k) {
    const std::string f = "frames[" + std::to_string(k) + "]";
    o.set(f + ".id", std::to_string(0x100 + k));
    o.set(f + ".direction", "input");
    o.set(f + ".deadline-s", "0.01");
    for (int s = 0; s < 2; ++s) {
      const std::string c = f + ".channels[" + std::to_string(s) + "]";
      o.set(c + ".name", "c" + std::to_string(k) + (s == 1 ? ".signed" : ".unsigned"));
      o.set(c + ".bytes", std::to_string(cases[k].bytes));
      o.set(c + ".signed", s == 1 ? "true" : "false");
      o.set(c + ".endian", cases[k].endian == Endian::kBig ? "big" : "little");
      o.set(c + ".scale", "0.5");
      o.set(c + ".offset", "3");
    }
  }
  Rig r(o);
  for (std::size_t k = 0; k < cases.size(); ++k) {
    can_frame f{};
    f.can_id = static_cast<canid_t>(0x100 + k);
    f.len = static_cast<std::uint8_t>(cases[k].bytes);
    for (int i = 0; i < cases[k].bytes; ++i)
      f.data[i] = (*payloads[k])[static_cast<std::size_t>(i)];
    r.send(f);
  }
  ASSERT_TRUE(r.read().ok());
  for (std::size_t k = 0; k < cases.size(); ++k) {
    SCOPED_TRACE(::testing::Message() << "case " << k << ": " << cases[k].bytes << " bytes");
    const hal::Sample& u = r.sample("c" + std::to_string(k) + ".unsigned");
    const hal::Sample& s = r.sample("c" + std::to_string(k) + ".signed");
    EXPECT_EQ(u.status, SampleStatus::kOk);
    EXPECT_EQ(s.status, SampleStatus::kOk);
    EXPECT_DOUBLE_EQ(u.value, 0.5 * static_cast<double>(cases[k].unsigned_code) + 3.0);
    EXPECT_DOUBLE_EQ(s.value, 0.5 * static_cast<double>(cases[k].signed_value) + 3.0);
  }
  EXPECT_EQ(r.backend.stats().frames, cases.size());
}

hal::Options sensor_frame() {
  // TPDO1 of node 5 (0x185), 8 bytes: int16 little-endian position [um -> m] at bytes 0..1;
  // uint16 big-endian temperature, 0.01 per LSB - 40, at bytes 2..3; a status bit at byte 4
  // bit 0 and a 12-bit ADC code in bits 4..15 of the little-endian container at bytes 4..5;
  // an int16 big-endian force [mN -> N] at bytes 6..7 whose codes 0x7FFF and 0x8000 mean over-
  // and under-range, valid to +-10 N.
  return {
      {"frames[0].pdo", "tpdo1"},
      {"frames[0].node", "5"},
      {"frames[0].deadline-s", "0.002"},
      {"frames[0].channels[0].name", "pos"},
      {"frames[0].channels[0].bits", "16"},
      {"frames[0].channels[0].signed", "true"},
      {"frames[0].channels[0].scale", "1e-6"},
      {"frames[0].channels[0].unit", "m"},
      {"frames[0].channels[1].name", "temp"},
      {"frames[0].channels[1].byte", "2"},
      {"frames[0].channels[1].bits", "16"},
      {"frames[0].channels[1].endian", "big"},
      {"frames[0].channels[1].scale", "0.01"},
      {"frames[0].channels[1].offset", "-40"},
      {"frames[0].channels[2].name", "ready"},
      {"frames[0].channels[2].byte", "4"},
      {"frames[0].channels[2].bits", "1"},
      {"frames[0].channels[3].name", "adc"},
      {"frames[0].channels[3].byte", "4"},
      {"frames[0].channels[3].bit", "4"},
      {"frames[0].channels[3].bits", "12"},
      {"frames[0].channels[4].name", "force"},
      {"frames[0].channels[4].byte", "6"},
      {"frames[0].channels[4].bits", "16"},
      {"frames[0].channels[4].signed", "true"},
      {"frames[0].channels[4].endian", "big"},
      {"frames[0].channels[4].raw-min", "-0x7FFF"},  // 0x8000: under-range code
      {"frames[0].channels[4].raw-max", "0x7FFE"},   // 0x7FFF: over-range code
      {"frames[0].channels[4].scale", "0.001"},
      {"frames[0].channels[4].min", "-10"},
      {"frames[0].channels[4].max", "10"},
  };
}

TEST(SocketCan, FieldsOfOneFrameDecodeToSiWithTheirScaling) {
  Rig r(sensor_frame());
  // pos: 0xFB2E = -1234 um; temp: 0x1F40 = 8000 -> 40.00; bytes 4..5 = B1 A5, container 0xA5B1:
  // bit 0 = 1, bits 4..15 = 0xA5B; force 0x0BB8 = 3000 -> 3.000.
  r.send(classic(0x185, {0x2E, 0xFB, 0x1F, 0x40, 0xB1, 0xA5, 0x0B, 0xB8}));
  ASSERT_TRUE(r.read().ok());
  EXPECT_DOUBLE_EQ(r.sample("pos").value, -1234e-6);
  EXPECT_DOUBLE_EQ(r.sample("temp").value, 40.0);
  EXPECT_EQ(r.sample("ready").value, 1.0);
  EXPECT_EQ(r.sample("adc").value, 0xA5B);
  EXPECT_DOUBLE_EQ(r.sample("force").value, 3.0);
  for (const auto& s : r.in) EXPECT_EQ(s.status, SampleStatus::kOk);
}

TEST(SocketCan, OutOfRangeRawCodesAndSiValuesGiveStatusOutOfRange) {
  Rig r(sensor_frame());
  r.send(classic(0x185, {0, 0, 0, 0, 0, 0, 0x7F, 0xFF}));  // force: over-range code 0x7FFF
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("force").status, SampleStatus::kOutOfRange);
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kOk);
  r.send(classic(0x185, {0, 0, 0, 0, 0, 0, 0x80, 0x00}));  // under-range code 0x8000
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("force").status, SampleStatus::kOutOfRange);
  r.send(classic(0x185, {0, 0, 0, 0, 0, 0, 0x7F, 0xFE}));  // 32766 -> 32.766 > max 10
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("force").status, SampleStatus::kOutOfRange);
  r.send(classic(0x185, {0, 0, 0, 0, 0, 0, 0x27, 0x10}));  // 10000 -> 10.000 = max: valid
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("force").status, SampleStatus::kOk);
  EXPECT_DOUBLE_EQ(r.sample("force").value, 10.0);
}

TEST(SocketCan, FloatFieldHoldingNanIsAFault) {
  Rig r({{"frames[0].id", "0x300"},
         {"frames[0].direction", "input"},
         {"frames[0].deadline-s", "0.01"},
         {"frames[0].channels[0].name", "f"},
         {"frames[0].channels[0].bits", "32"},
         {"frames[0].channels[0].float", "true"}});
  r.send(classic(0x300, {0x00, 0x00, 0xC0, 0x7F}));  // 0x7FC00000: quiet NaN
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("f").status, SampleStatus::kFault);
  r.send(classic(0x300, {0x00, 0x00, 0xC0, 0x3F}));  // 1.5
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("f").status, SampleStatus::kOk);
  EXPECT_EQ(r.sample("f").value, 1.5);
}

// ---- time: deadlines, stamps, budget --------------------------------------------------------

TEST(SocketCan, ChannelIsStaleBeforeItsFirstFrameAndAfterItsDeadline) {
  Rig r(sensor_frame());  // deadline 2 ms
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kStale);  // nothing received yet
  r.send(classic(0x185, {0x10, 0x00, 0, 0, 0, 0, 0, 0}));
  ASSERT_TRUE(r.read().ok());  // received at t0
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kOk);
  r.clock.advance_s(0.002);  // age == deadline: still fresh
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kOk);
  r.clock.mono_ns += 1;  // one nanosecond past it
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kStale);
  EXPECT_DOUBLE_EQ(r.sample("pos").value, 16e-6) << "a stale sample keeps the last value";
  r.send(classic(0x185, {0x20, 0x00, 0, 0, 0, 0, 0, 0}));
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kOk);
  EXPECT_DOUBLE_EQ(r.sample("pos").value, 32e-6);
}

std::int64_t real_clock_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

TEST(SocketCan, KernelReceiveStampDecidesTheAgeNotTheTimeOfTheDrain) {
  // SO_TIMESTAMPNS on the socketpair: the kernel stamps each record with CLOCK_REALTIME when it
  // is queued. The test's realtime clock runs `ahead_ns` in front of the real one, as if the
  // record had waited that long in the queue; the monotonic clock stands still. A record queued
  // 30 ms "ago" is stale against a 20 ms deadline although it is drained now; 5 ms is fresh.
  test::SeamPair pair;
  std::int64_t ahead_ns = 0;
  SocketSeam seam = pair.seam(nullptr, kUnixSeamSetup);
  seam.monotonic_ns = [] { return std::int64_t{5'000'000'000}; };
  seam.realtime_ns = [&ahead_ns] { return real_clock_ns() + ahead_ns; };
  hal::Options o = sensor_frame();
  o.set("frames[0].deadline-s", "0.02");
  SocketCanBackend b(socketcan_config_from_options(o), 1e-3, seam);
  b.open();
  std::vector<hal::Sample> in(b.inputs().size());
  test::send_record(pair.node(), classic(0x185, {1, 0, 0, 0, 0, 0, 0, 0}));
  ahead_ns = 30'000'000;
  ASSERT_TRUE(b.read_inputs(in).ok());
  EXPECT_EQ(in[0].status, SampleStatus::kStale);
  EXPECT_EQ(b.stats().frames, 1u) << "the frame was decoded, only too old";
  test::send_record(pair.node(), classic(0x185, {2, 0, 0, 0, 0, 0, 0, 0}));
  ahead_ns = 5'000'000;
  ASSERT_TRUE(b.read_inputs(in).ok());
  EXPECT_EQ(in[0].status, SampleStatus::kOk);
  EXPECT_DOUBLE_EQ(in[0].value, 2e-6);
}

hal::Options two_inputs() {
  return {{"rx-max-frames", "4"},
          {"frames[0].id", "0x181"},
          {"frames[0].direction", "input"},
          {"frames[0].deadline-s", "0.01"},
          {"frames[0].channels[0].name", "a"},
          {"frames[0].channels[0].bits", "8"}};
}

TEST(SocketCan, DrainStopsAtRxMaxFramesAndReportsASlowCycle) {
  Rig r(two_inputs());
  for (std::uint8_t k = 1; k <= 6; ++k) r.send(classic(0x181, {k}));
  hal::CycleStatus st = r.read();
  EXPECT_TRUE(st.ok());
  EXPECT_TRUE(st.slow_cycle) << "records were left queued";
  EXPECT_EQ(r.sample("a").value, 4.0);  // the 4th of 6
  EXPECT_EQ(r.backend.stats().rx_budget_exhausted, 1u);
  st = r.read();  // the remaining two: drained
  EXPECT_FALSE(st.slow_cycle);
  EXPECT_EQ(r.sample("a").value, 6.0);
  for (std::uint8_t k = 1; k <= 4; ++k) r.send(classic(0x181, {k}));
  st = r.read();  // exactly rx_max_frames: the queue is empty afterwards, not a slow cycle
  EXPECT_FALSE(st.slow_cycle);
  EXPECT_EQ(r.backend.stats().rx_budget_exhausted, 1u);
}

TEST(SocketCan, DrainStopsAtItsTimeBudget) {
  // The clock jumps 100 us at every reading; the budget is 50 us: one batch of 16, then stop.
  test::SeamPair pair;
  std::int64_t t = 0;
  SocketSeam seam = pair.seam(nullptr, SocketSetup::kNonblocking);
  seam.monotonic_ns = [&t] { return t += 100'000; };
  hal::Options o = two_inputs();
  o.set("rx-max-frames", "1000");
  o.set("rx-budget-s", "50e-6");
  SocketCanBackend b(socketcan_config_from_options(o), 1e-3, seam);
  EXPECT_DOUBLE_EQ(b.rx_budget_s(), 50e-6);
  b.open();
  for (int k = 0; k < 40; ++k)
    test::send_record(pair.node(), classic(0x181, {static_cast<std::uint8_t>(k)}));
  std::vector<hal::Sample> in(1);
  const hal::CycleStatus st = b.read_inputs(in);
  EXPECT_TRUE(st.slow_cycle);
  EXPECT_NEAR(st.extra_latency_s, 50e-6, 1e-12);  // 100 us spent, 50 us allowed
  EXPECT_EQ(b.stats().records, 16u);
  EXPECT_EQ(in[0].value, 15.0);
}

TEST(SocketCan, EmptySocketIsNotAnErrorItsChannelsGoStale) {
  Rig r(sensor_frame());
  for (int k = 0; k < 3; ++k) {
    const hal::CycleStatus st = r.read();  // recvmmsg: EAGAIN at once
    EXPECT_TRUE(st.ok());
    EXPECT_FALSE(st.slow_cycle);
  }
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kStale);
  EXPECT_EQ(r.backend.stats().records, 0u);
}

// ---- sending: RPDOs, SYNC ------------------------------------------------------------------

hal::Options drive_frames() {
  // RPDO1 of node 5 (0x205): int16 current 0.1 mA/LSB at byte 0, uint8 enable at byte 2,
  // float32 big endian at bytes 4..7. RPDO2 (0x305) every 2nd cycle: uint16 at 0. SYNC on.
  return {{"sync.enabled", "true"},
          {"frames[0].pdo", "rpdo1"},
          {"frames[0].node", "5"},
          {"frames[0].length", "8"},
          {"frames[0].channels[0].name", "current"},
          {"frames[0].channels[0].bits", "16"},
          {"frames[0].channels[0].signed", "true"},
          {"frames[0].channels[0].scale", "1e-4"},
          {"frames[0].channels[0].min", "-2"},
          {"frames[0].channels[0].max", "2"},
          {"frames[0].channels[1].name", "enable"},
          {"frames[0].channels[1].byte", "2"},
          {"frames[0].channels[1].bits", "8"},
          {"frames[0].channels[2].name", "gain"},
          {"frames[0].channels[2].byte", "4"},
          {"frames[0].channels[2].bits", "32"},
          {"frames[0].channels[2].float", "true"},
          {"frames[0].channels[2].endian", "big"},
          {"frames[1].pdo", "rpdo2"},
          {"frames[1].node", "5"},
          {"frames[1].divisor", "2"},
          {"frames[1].channels[0].name", "slow"},
          {"frames[1].channels[0].bits", "16"}};
}

TEST(SocketCan, RpdoIsPackedAsConfiguredAndSentBeforeTheSync) {
  Rig r(drive_frames());
  r.set("current", 0.1234);  // 1234 = 0x04D2 -> D2 04
  r.set("enable", 1);
  r.set("gain", 1.5);  // 0x3FC00000 big endian
  r.set("slow", 0x1234);
  ASSERT_TRUE(r.write().ok());
  const auto rx = r.received();
  ASSERT_EQ(rx.size(), 3u);
  EXPECT_EQ(rx[0].can_id, 0x205u);
  EXPECT_EQ(rx[0].record_size, sizeof(can_frame));
  EXPECT_EQ(rx[0].data,
            (std::vector<std::uint8_t>{0xD2, 0x04, 0x01, 0x00, 0x3F, 0xC0, 0x00, 0x00}));
  EXPECT_EQ(rx[1].can_id, 0x305u);
  EXPECT_EQ(rx[1].data, (std::vector<std::uint8_t>{0x34, 0x12}));  // length: end of its field
  EXPECT_EQ(rx[2].can_id, 0x080u) << "SYNC last: the node applies the RPDOs at it";
  EXPECT_TRUE(rx[2].data.empty());
  r.set("current", -0.5);  // -5000 = 0xEC78 -> 78 EC
  ASSERT_TRUE(r.write().ok());
  const auto rx2 = r.received();
  ASSERT_EQ(rx2.size(), 2u) << "RPDO2 has divisor 2: not in cycle 1";
  EXPECT_EQ(rx2[0].data[0], 0x78);
  EXPECT_EQ(rx2[0].data[1], 0xEC);
  EXPECT_EQ(rx2[1].can_id, 0x080u);
  EXPECT_EQ(r.backend.stats().sync_sent, 2u);
  EXPECT_EQ(r.backend.stats().tx_frames, 5u);
}

TEST(SocketCan, OutputsOutsideTheRangeAreClampedAndNonFiniteOnesKeepTheLastValue) {
  Rig r(drive_frames());
  r.set("current", 0.25);
  ASSERT_TRUE(r.write().ok());
  r.set("current", 5.0);  // max 2 A -> 20000 = 0x4E20
  hal::CycleStatus st = r.write();
  EXPECT_EQ(st.outputs_clamped, 1);
  auto rx = r.received();
  EXPECT_EQ(rx.at(3).data[0], 0x20);
  EXPECT_EQ(rx.at(3).data[1], 0x4E);
  r.set("current", std::numeric_limits<double>::quiet_NaN());
  st = r.write();
  EXPECT_EQ(st.outputs_rejected, 1);
  rx = r.received();
  EXPECT_EQ(rx.at(0).data[0], 0x20) << "NaN rejected: the last value (2 A) is sent again";
  EXPECT_EQ(rx.at(0).data[1], 0x4E);
  r.set("current", 0.0);
  r.set("enable", 300);  // uint8: the image of 0..255 is the default range
  st = r.write();
  EXPECT_EQ(st.outputs_clamped, 1);
  rx = r.received();
  EXPECT_EQ(rx.at(0).data.at(2), 0xFF);
}

TEST(SocketCan, SyncDivisorAndCounterFollowCiA301) {
  // SYNC every 3rd cycle with a counter overflowing at 4: 1, 2, 3, 4, 1 (CiA 301 7.2.5.2).
  Rig r({{"sync.enabled", "true"},
         {"sync.divisor", "3"},
         {"sync.counter", "4"},
         {"frames[0].id", "0x210"},
         {"frames[0].direction", "output"},
         {"frames[0].channels[0].name", "u"},
         {"frames[0].channels[0].bits", "8"}});
  std::vector<int> sync_cycles;
  std::vector<int> counters;
  for (int k = 0; k < 13; ++k) {
    ASSERT_TRUE(r.write().ok());
    for (const auto& f : r.received()) {
      if (f.can_id != 0x080) continue;
      sync_cycles.push_back(k);
      ASSERT_EQ(f.data.size(), 1u);
      counters.push_back(f.data[0]);
    }
  }
  EXPECT_EQ(sync_cycles, (std::vector<int>{0, 3, 6, 9, 12}));
  EXPECT_EQ(counters, (std::vector<int>{1, 2, 3, 4, 1}));
}

TEST(SocketCan, FullSendQueueDropsFramesAndIsAnIoErrorAfterTxDropCycles) {
  // The node stops reading: the socketpair's queue fills, sendmmsg says EAGAIN. Up to
  // tx_drop_cycles (2) dropping cycles in a row are tolerated, the third is io_error.
  Rig r(drive_frames());
  int first_drop = -1;
  std::vector<bool> ok;
  for (int k = 0; k < 2000 && ok.size() < 4; ++k) {
    const hal::CycleStatus st = r.write();
    if (first_drop < 0 && r.backend.stats().tx_dropped > 0) first_drop = k;
    if (first_drop >= 0) ok.push_back(st.ok());
  }
  ASSERT_GE(first_drop, 0) << "the queue never filled";
  EXPECT_EQ(ok, (std::vector<bool>{true, true, false, false}));
  (void)r.received();  // the node reads again
  EXPECT_TRUE(r.write().ok());
}

// ---- CANopen node supervision --------------------------------------------------------------

hal::Options node_frames() {
  // Node 5: heartbeat every 50 ms expected within 100 ms, TPDO1 in, RPDO1 out. Node 6: TPDO1 only,
  // no heartbeat watched.
  return {{"nodes[0].id", "5"},
          {"nodes[0].heartbeat-s", "0.1"},
          {"frames[0].pdo", "tpdo1"},
          {"frames[0].node", "5"},
          {"frames[0].deadline-s", "1"},
          {"frames[0].channels[0].name", "x5"},
          {"frames[0].channels[0].bits", "16"},
          {"frames[1].pdo", "rpdo1"},
          {"frames[1].node", "5"},
          {"frames[1].channels[0].name", "u5"},
          {"frames[1].channels[0].bits", "16"},
          {"frames[2].pdo", "tpdo1"},
          {"frames[2].node", "6"},
          {"frames[2].deadline-s", "1"},
          {"frames[2].channels[0].name", "x6"},
          {"frames[2].channels[0].bits", "16"}};
}

constexpr std::uint8_t kOperational = 0x05;

TEST(SocketCan, NodeWithoutHeartbeatIsAFaultOnItsChannelsOnly) {
  Rig r(node_frames());
  r.send(classic(0x185, {1, 0}));
  r.send(classic(0x186, {2, 0}));
  EXPECT_EQ(r.read().error, BackendError::kIoError) << "node 5 owns an output frame";
  EXPECT_EQ(r.sample("x5").status, SampleStatus::kFault) << "no heartbeat seen yet";
  EXPECT_EQ(r.sample("x6").status, SampleStatus::kOk);
  EXPECT_TRUE(r.write().ok()) << "the frames still go out (with the loop's safe values)";
  r.send(classic(0x705, {kOperational}));
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("x5").status, SampleStatus::kOk);
  EXPECT_EQ(r.backend.node(5)->state, canopen::NmtState::kOperational);
}

TEST(SocketCan, HeartbeatMissingLongerThanItsTimeFaultsTheNode) {
  Rig r(node_frames());
  r.send(classic(0x705, {kOperational}));
  r.send(classic(0x185, {1, 0}));
  ASSERT_TRUE(r.read().ok());
  ASSERT_EQ(r.sample("x5").status, SampleStatus::kOk);
  r.clock.advance_s(0.1);  // exactly the heartbeat time: still alive
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("x5").status, SampleStatus::kOk);
  r.clock.mono_ns += 1;
  EXPECT_EQ(r.read().error, BackendError::kIoError);
  EXPECT_EQ(r.sample("x5").status, SampleStatus::kFault);
  EXPECT_FALSE(r.backend.node(5)->heartbeat_ok);
  r.send(classic(0x705, {kOperational}));  // back
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("x5").status, SampleStatus::kOk);
}

TEST(SocketCan, NodeOutsideOperationalIsAFault) {
  // NMT states in the heartbeat byte (CiA 301 7.2.8.3.2.2): 0x00 boot-up, 0x04 stopped, 0x7F
  // pre-operational; only 0x05 operational sends PDOs.
  for (const std::uint8_t state : std::array<std::uint8_t, 3>{0x00, 0x04, 0x7F}) {
    Rig r(node_frames());
    r.send(classic(0x705, {state}));
    r.send(classic(0x185, {1, 0}));
    EXPECT_EQ(r.read().error, BackendError::kIoError);
    EXPECT_EQ(r.sample("x5").status, SampleStatus::kFault) << "state " << int{state};
  }
}

TEST(SocketCan, EmcyIsANodeFaultWithItsCodeKeptUntilErrorReset) {
  Rig r(node_frames());
  r.send(classic(0x705, {kOperational}));
  r.send(classic(0x185, {1, 0}));
  ASSERT_TRUE(r.read().ok());
  ASSERT_EQ(r.sample("x5").status, SampleStatus::kOk);
  // EMCY of node 5 (0x085): code 0x2310 "continuous over-current" (CiA 301 table 21: 23xx
  // current at outputs), little endian; error register 0x03 (generic + current); manufacturer
  // bytes 11 22 33 44 55.
  r.clock.advance_s(0.01);
  r.send(classic(0x085, {0x10, 0x23, 0x03, 0x11, 0x22, 0x33, 0x44, 0x55}));
  EXPECT_EQ(r.read().error, BackendError::kIoError);
  EXPECT_EQ(r.sample("x5").status, SampleStatus::kFault);
  EXPECT_EQ(r.sample("x6").status, SampleStatus::kStale) << "node 6 is not affected (nothing sent)";
  const auto e = r.backend.last_emcy(5);
  ASSERT_TRUE(e.has_value());
  EXPECT_EQ(e->code, 0x2310);
  EXPECT_EQ(e->error_register, 0x03);
  EXPECT_EQ(e->manufacturer, (std::array<std::uint8_t, 5>{0x11, 0x22, 0x33, 0x44, 0x55}));
  EXPECT_EQ(e->time_ns, r.clock.mono_ns);
  EXPECT_FALSE(r.backend.last_emcy(6).has_value());
  // Error reset (code 0000, register 00) clears the fault; the record says so.
  r.send(classic(0x085, {0x00, 0x00, 0x00, 0, 0, 0, 0, 0}));
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("x5").status, SampleStatus::kOk);
  EXPECT_EQ(r.backend.last_emcy(5)->code, 0x0000);
  EXPECT_EQ(r.backend.node(5)->emcy_count, 2u);
}

TEST(SocketCan, EmcyResetWithErrorsStillInTheRegisterKeepsTheFault) {
  Rig r(node_frames());
  r.send(classic(0x705, {kOperational}));
  r.send(classic(0x085, {0x00, 0x00, 0x01, 0, 0, 0, 0, 0}));  // code 0, generic error still set
  r.send(classic(0x185, {1, 0}));
  EXPECT_EQ(r.read().error, BackendError::kIoError);
  EXPECT_EQ(r.sample("x5").status, SampleStatus::kFault);
}

TEST(SocketCan, FaultOfANodeWithoutOutputsFaultsOnlyItsChannels) {
  // Node 6 owns only an input: its EMCY faults x6, the cycle stays ok, node 5 keeps running.
  Rig r(node_frames());
  r.send(classic(0x705, {kOperational}));
  r.send(classic(0x185, {1, 0}));
  r.send(classic(0x186, {2, 0}));
  r.send(classic(0x086, {0x00, 0x50, 0x01, 0, 0, 0, 0, 0}));  // 0x5000: device hardware
  EXPECT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("x6").status, SampleStatus::kFault);
  EXPECT_EQ(r.sample("x5").status, SampleStatus::kOk);
  EXPECT_EQ(r.backend.last_emcy(6)->code, 0x5000);
}

// ---- error frames --------------------------------------------------------------------------

can_frame error_frame(canid_t cls, std::uint8_t d1 = 0) {
  can_frame f = classic(CAN_ERR_FLAG | cls, {0, d1, 0, 0, 0, 0, 0, 0});
  return f;
}

TEST(SocketCan, BusOffIsAnIoErrorUntilTheControllerRestarts) {
  Rig r(sensor_frame());
  r.send(error_frame(CAN_ERR_BUSOFF));
  EXPECT_EQ(r.read().error, BackendError::kIoError);
  EXPECT_TRUE(r.backend.stats().bus_off);
  EXPECT_EQ(r.read().error, BackendError::kIoError) << "bus-off lasts";
  r.send(error_frame(CAN_ERR_RESTARTED));
  EXPECT_TRUE(r.read().ok());
  EXPECT_FALSE(r.backend.stats().bus_off);
  EXPECT_EQ(r.backend.stats().error_frames, 2u);
}

TEST(SocketCan, ControllerProblemsAreIoErrorsWarningsAreCounted) {
  Rig r(sensor_frame());
  r.send(error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_OVERFLOW));
  EXPECT_EQ(r.read().error, BackendError::kIoError);
  EXPECT_TRUE(r.read().ok()) << "an overflow is one event, not a state";
  r.send(error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_TX_PASSIVE));
  EXPECT_EQ(r.read().error, BackendError::kIoError);
  EXPECT_TRUE(r.backend.stats().error_passive);
  r.send(error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE));
  EXPECT_TRUE(r.read().ok());
  EXPECT_FALSE(r.backend.stats().error_passive);
  r.send(error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_WARNING));
  r.send(error_frame(CAN_ERR_PROT));
  r.send(error_frame(CAN_ERR_LOSTARB));
  r.send(error_frame(CAN_ERR_BUSERROR));
  EXPECT_TRUE(r.read().ok());
  for (const canid_t cls : {CAN_ERR_ACK, CAN_ERR_TX_TIMEOUT, CAN_ERR_TRX}) {
    r.send(error_frame(cls));
    EXPECT_EQ(r.read().error, BackendError::kIoError) << "class " << cls;
  }
  EXPECT_EQ(r.backend.stats().error_frames, 10u);
  EXPECT_EQ(r.backend.stats().fault_error_frames, 5u);
  EXPECT_EQ(r.backend.stats().last_error_class, static_cast<std::uint32_t>(CAN_ERR_TRX));
}

// ---- records the decoder refuses or ignores -------------------------------------------------

TEST(SocketCan, UnmappedIdsRtrAndWrongFormatFramesAreIgnored) {
  // No kernel filter on the socketpair: the decoder is the filter.
  Rig r(sensor_frame());
  r.send(classic(0x186, {1, 2, 3, 4, 5, 6, 7, 8}));                 // another node's TPDO
  r.send(classic(0x185 | CAN_RTR_FLAG, {}));                        // remote request
  r.send(classic(0x185 | CAN_EFF_FLAG, {1, 2, 3, 4, 5, 6, 7, 8}));  // 29-bit 0x185 is another id
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.backend.stats().unmapped, 3u);
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kStale);
}

TEST(SocketCan, ExtendedIdsMatchOnlyAs29BitFrames) {
  Rig r({{"frames[0].id", "0x1ABCDE"},
         {"frames[0].extended", "true"},
         {"frames[0].direction", "input"},
         {"frames[0].deadline-s", "0.01"},
         {"frames[0].channels[0].name", "e"},
         {"frames[0].channels[0].bits", "8"}});
  r.send(classic(0x1ABCDE & CAN_SFF_MASK, {7}));
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("e").status, SampleStatus::kStale);
  r.send(classic(0x1ABCDE | CAN_EFF_FLAG, {9}));
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("e").status, SampleStatus::kOk);
  EXPECT_EQ(r.sample("e").value, 9.0);
}

TEST(SocketCan, FrameShorterThanItsFieldsFaultsItsChannels) {
  Rig r(sensor_frame());                          // fields end at byte 8
  r.send(classic(0x185, {1, 0, 0, 0, 0, 0, 0}));  // 7 bytes
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kFault);
  EXPECT_EQ(r.backend.stats().short_frames, 1u);
  r.send(classic(0x185, {1, 0, 0, 0, 0, 0, 0, 0}));
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kOk);
}

TEST(SocketCan, RecordsOfOtherSizesAndInvalidLengthsAreBad) {
  Rig r(sensor_frame());
  r.send(fd_frame(0x185, std::vector<std::uint8_t>(8, 0)));  // 72 bytes with fd off
  test::send_bytes(r.pair.node(), std::vector<std::uint8_t>(15, 0));
  test::send_bytes(r.pair.node(), std::vector<std::uint8_t>(200, 0));  // truncated at 128
  can_frame nine = classic(0x185, {1, 2, 3, 4, 5, 6, 7, 8});
  nine.len = 9;  // classic CAN carries at most 8
  r.send(nine);
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.backend.stats().bad_records, 4u);
  EXPECT_EQ(r.sample("pos").status, SampleStatus::kStale);
}

// ---- CAN FD ---------------------------------------------------------------------------------

TEST(SocketCan, CanFdRecordsCarry64BytePayloadsBothWays) {
  Rig r({{"fd", "true"},
         {"frames[0].id", "0x190"},
         {"frames[0].direction", "input"},
         {"frames[0].fd", "true"},
         {"frames[0].deadline-s", "0.01"},
         {"frames[0].channels[0].name", "far"},
         {"frames[0].channels[0].byte", "60"},
         {"frames[0].channels[0].bits", "32"},
         {"frames[0].channels[0].signed", "true"},
         {"frames[1].id", "0x210"},
         {"frames[1].direction", "output"},
         {"frames[1].fd", "true"},
         {"frames[1].brs", "true"},
         {"frames[1].channels[0].name", "u"},
         {"frames[1].channels[0].byte", "8"},
         {"frames[1].channels[0].bits", "16"}});
  std::vector<std::uint8_t> payload(64, 0);
  payload[60] = 0xFE;  // 0xFFFFFFFE = -2, little endian
  payload[61] = 0xFF;
  payload[62] = 0xFF;
  payload[63] = 0xFF;
  r.send(fd_frame(0x190, payload));
  r.send(classic(0x190, {1, 2, 3, 4, 5, 6, 7, 8}));  // a classic record of the id: too short
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("far").status, SampleStatus::kFault);
  r.send(fd_frame(0x190, payload));
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("far").status, SampleStatus::kOk);
  EXPECT_EQ(r.sample("far").value, -2.0);
  r.set("u", 0xBEEF);
  ASSERT_TRUE(r.write().ok());
  const auto rx = r.received();
  ASSERT_EQ(rx.size(), 1u);
  EXPECT_EQ(rx[0].record_size, sizeof(canfd_frame));
  EXPECT_EQ(rx[0].flags, CANFD_FDF | CANFD_BRS);
  ASSERT_EQ(rx[0].data.size(), 12u) << "10 bytes of fields round up to the FD length 12";
  EXPECT_EQ(rx[0].data[8], 0xEF);
  EXPECT_EQ(rx[0].data[9], 0xBE);
}

TEST(SocketCan, CanFdLengthsOutsideTheDlcTableAreBad) {
  Rig r({{"fd", "true"},
         {"frames[0].id", "0x190"},
         {"frames[0].direction", "input"},
         {"frames[0].deadline-s", "0.01"},
         {"frames[0].channels[0].name", "a"},
         {"frames[0].channels[0].bits", "8"}});
  r.send(fd_frame(0x190, std::vector<std::uint8_t>(13, 1)));  // 13 is no CAN FD length
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.backend.stats().bad_records, 1u);
  r.send(fd_frame(0x190, std::vector<std::uint8_t>(12, 1)));
  ASSERT_TRUE(r.read().ok());
  EXPECT_EQ(r.sample("a").status, SampleStatus::kOk);
}

// ---- lifecycle and contract ----------------------------------------------------------------

TEST(SocketCan, PeerGoneIsAnIoError) {
  Rig r(drive_frames());
  r.pair.close_node();
  EXPECT_EQ(r.read().error, BackendError::kIoError);
  EXPECT_EQ(r.write().error, BackendError::kIoError);  // EPIPE, without SIGPIPE
  EXPECT_EQ(r.backend.stats().rx_errors, 1u);
  EXPECT_EQ(r.backend.stats().tx_errors, 1u);
}

TEST(SocketCan, CallsBeforeOpenOrWithWrongSpansAreReportedNotPerformed) {
  test::SeamPair pair;
  SocketCanBackend b(socketcan_config_from_options(sensor_frame()), 1e-3, pair.seam());
  std::vector<hal::Sample> in(b.inputs().size());
  std::vector<double> out;
  EXPECT_EQ(b.read_inputs(in).error, BackendError::kNotOpen);
  EXPECT_EQ(b.write_outputs(out).error, BackendError::kNotOpen);
  b.open();
  EXPECT_TRUE(b.is_open());
  EXPECT_THROW(b.open(), std::runtime_error);
  std::vector<hal::Sample> wrong(1);
  EXPECT_EQ(b.read_inputs(wrong).error, BackendError::kSizeMismatch);
  std::vector<double> extra(1);
  EXPECT_EQ(b.write_outputs(extra).error, BackendError::kSizeMismatch);
  b.close();
  b.close();
  EXPECT_FALSE(b.is_open());
  EXPECT_EQ(b.read_inputs(in).error, BackendError::kNotOpen);
}

TEST(SocketCan, OpenDiscardsWhatWasQueuedBefore) {
  test::SeamPair pair;
  test::ManualClock clock;
  SocketCanBackend b(socketcan_config_from_options(sensor_frame()), 1e-3,
                     pair.seam(&clock, SocketSetup::kNonblocking));
  test::send_record(pair.node(), classic(0x185, {1, 0, 0, 0, 0, 0, 0, 0}));
  b.open();
  std::vector<hal::Sample> in(b.inputs().size());
  ASSERT_TRUE(b.read_inputs(in).ok());
  EXPECT_EQ(in[0].status, SampleStatus::kStale);
  EXPECT_EQ(b.stats().records, 0u);
}

TEST(SocketCan, RegistryBuildsSocketcanByName) {
  test::SeamPair pair;
  hal::BackendRegistry reg = hal::BackendRegistry::with_builtin_backends();
  add_can_backend(reg, pair.seam());
  EXPECT_TRUE(reg.contains("socketcan"));
  const auto b = reg.create("socketcan", sensor_frame(), {1e-3});
  EXPECT_EQ(b->kind(), "socketcan");
  EXPECT_DOUBLE_EQ(b->sample_period_s(), 1e-3);
  ASSERT_EQ(b->inputs().size(), 5u);
  EXPECT_EQ(b->inputs()[0].name, "pos");
  EXPECT_TRUE(b->outputs().empty());
  b->open();
  EXPECT_TRUE(b->is_open());
  hal::BackendRegistry kernel = hal::BackendRegistry::with_builtin_backends();
  add_can_backend(kernel);
  EXPECT_THROW(add_can_backend(kernel), std::invalid_argument);
  try {
    (void)reg.create("socketcan", {{"frames[0].idd", "1"}}, {1e-3});
    FAIL();
  } catch (const hal::OptionError& e) {
    EXPECT_EQ(e.key(), "frames[0].id");
  }
}

TEST(SocketCan, UnixSeamSupportsTimestampsButNotTheCanRawOptions) {
  // Why the seam applies kUnixSeamSetup: on AF_UNIX, SO_TIMESTAMPNS exists and the CAN_RAW
  // options do not, so a backend asking for the kernel filter over a socketpair fails to open,
  // naming the option.
  test::SeamPair probe;
  const int on = 1;
  EXPECT_EQ(::setsockopt(probe.node(), SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on), 0);
  can_filter f{0x185, CAN_SFF_MASK};
  EXPECT_NE(::setsockopt(probe.node(), SOL_CAN_RAW, CAN_RAW_FILTER, &f, sizeof f), 0);
  test::SeamPair pair;
  SocketCanBackend b(socketcan_config_from_options(sensor_frame()), 1e-3,
                     pair.seam(nullptr, kKernelCanSetup));
  try {
    b.open();
    FAIL() << "CAN_RAW_FILTER on a socketpair succeeded";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("CAN_RAW_FILTER"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(b.is_open());
}

}  // namespace
}  // namespace nanoloop::drivers::can
