// The socketcan options as the config loader hands them over (flat keys): the frame map, the
// CiA 301 default COB-IDs behind pdo names, and errors that name the key a person must fix.
#include <gtest/gtest.h>

#include <string>

#include "nanoloop/drivers/can/config.hpp"
#include "nanoloop/drivers/can/frame_codec.hpp"
#include "nanoloop/drivers/can/socketcan_backend.hpp"

namespace nanoloop::drivers::can {
namespace {

hal::Options minimal() {
  return {
      {"frames[0].id", "0x181"},
      {"frames[0].direction", "input"},
      {"frames[0].deadline-s", "0.002"},
      {"frames[0].channels[0].name", "x"},
      {"frames[0].channels[0].bits", "16"},
  };
}

// The key of the OptionError the options raise ("" if none), and its message.
std::string error_key(const hal::Options& o, std::string* message = nullptr) {
  try {
    (void)socketcan_config_from_options(o);
  } catch (const hal::OptionError& e) {
    if (message != nullptr) *message = e.what();
    return e.key();
  }
  return "";
}

hal::Options with(hal::Options o, const std::string& key, const std::string& value) {
  o.set(key, value);
  return o;
}

hal::Options without(const hal::Options& o, const std::string& key) {
  hal::Options r;
  for (const auto& [k, v] : o.values())
    if (k != key) r.set(k, v);
  return r;
}

TEST(CanConfig, DefaultsAreCan0ClassicNoSyncAndAQuarterPeriodBudget) {
  const SocketCanConfig c = socketcan_config_from_options(minimal());
  EXPECT_EQ(c.interface, "can0");
  EXPECT_FALSE(c.fd);
  EXPECT_FALSE(c.sync.enabled);
  EXPECT_EQ(c.sync.id, 0x80u);
  EXPECT_EQ(c.rx_max_frames, 256u);
  ASSERT_EQ(c.frames.size(), 1u);
  EXPECT_EQ(c.frames[0].id, 0x181u);
  const Field& f = c.frames[0].signals[0].field;
  EXPECT_EQ(f.bits, 16);
  EXPECT_EQ(f.endian, Endian::kLittle);
  EXPECT_EQ(f.type, FieldType::kUnsignedInteger);
}

TEST(CanConfig, PdoNamesGiveTheCiA301DefaultCobIds) {
  // CiA 301 predefined connection set: TPDOn = 0x080 + n * 0x100 + node, RPDOn = 0x100 + ...
  const struct {
    const char* pdo;
    std::uint32_t id;
    hal::Direction dir;
  } cases[] = {
      {"tpdo1", 0x180 + 5, hal::Direction::kInput},  {"tpdo2", 0x280 + 5, hal::Direction::kInput},
      {"tpdo3", 0x380 + 5, hal::Direction::kInput},  {"tpdo4", 0x480 + 5, hal::Direction::kInput},
      {"rpdo1", 0x200 + 5, hal::Direction::kOutput}, {"rpdo2", 0x300 + 5, hal::Direction::kOutput},
      {"rpdo3", 0x400 + 5, hal::Direction::kOutput}, {"rpdo4", 0x500 + 5, hal::Direction::kOutput},
  };
  for (const auto& c : cases) {
    hal::Options o{{"frames[0].pdo", c.pdo},
                   {"frames[0].node", "5"},
                   {"frames[0].channels[0].name", "v"},
                   {"frames[0].channels[0].bytes", "2"}};
    if (c.dir == hal::Direction::kInput) o.set("frames[0].deadline-s", "0.01");
    const SocketCanConfig cfg = socketcan_config_from_options(o);
    EXPECT_EQ(cfg.frames[0].id, c.id) << c.pdo;
    EXPECT_EQ(cfg.frames[0].direction, c.dir) << c.pdo;
    EXPECT_EQ(cfg.frames[0].node, 5) << c.pdo;
  }
}

TEST(CanConfig, EveryFieldKeyIsRead) {
  hal::Options o = minimal();
  o.set("interface", "vcan3");
  o.set("bitrate", "500000");
  o.set("fd", "true");
  o.set("data-bitrate", "2000000");
  o.set("rx-budget-s", "5e-5");
  o.set("rx-max-frames", "32");
  o.set("tx-drop-cycles", "4");
  o.set("sync.enabled", "true");
  o.set("sync.id", "0x81");
  o.set("sync.divisor", "4");
  o.set("sync.counter", "16");
  o.set("nodes[0].id", "3");
  o.set("nodes[0].heartbeat-s", "0.1");
  o.set("nodes[0].emcy", "false");
  o.set("frames[0].channels[0].byte", "2");
  o.set("frames[0].channels[0].bit", "3");
  o.set("frames[0].channels[0].signed", "true");
  o.set("frames[0].channels[0].endian", "big");
  o.set("frames[0].channels[0].scale", "-0.5");
  o.set("frames[0].channels[0].offset", "7");
  o.set("frames[0].channels[0].raw-min", "-0x7FFF");
  o.set("frames[0].channels[0].raw-max", "32000");
  o.set("frames[0].channels[0].min", "-100");
  o.set("frames[0].channels[0].max", "100");
  o.set("frames[0].channels[0].unit", "m");
  o.set("frames[0].length", "12");
  o.set("frames[0].node", "3");
  o.set("frames[1].id", "0x1ABCDE");
  o.set("frames[1].extended", "true");
  o.set("frames[1].direction", "output");
  o.set("frames[1].fd", "true");
  o.set("frames[1].brs", "true");
  o.set("frames[1].divisor", "2");
  o.set("frames[1].channels[0].name", "u");
  o.set("frames[1].channels[0].bits", "32");
  o.set("frames[1].channels[0].float", "true");
  const SocketCanConfig c = socketcan_config_from_options(o);
  EXPECT_EQ(c.interface, "vcan3");
  EXPECT_EQ(c.bitrate, 500000u);
  EXPECT_EQ(c.data_bitrate, 2000000u);
  EXPECT_TRUE(c.fd);
  EXPECT_DOUBLE_EQ(c.rx_budget_s, 5e-5);
  EXPECT_EQ(c.rx_max_frames, 32u);
  EXPECT_EQ(c.tx_drop_cycles, 4u);
  EXPECT_TRUE(c.sync.enabled);
  EXPECT_EQ(c.sync.id, 0x81u);
  EXPECT_EQ(c.sync.divisor, 4u);
  EXPECT_EQ(c.sync.counter_overflow, 16);
  ASSERT_EQ(c.nodes.size(), 1u);
  EXPECT_EQ(c.nodes[0].id, 3);
  EXPECT_DOUBLE_EQ(c.nodes[0].heartbeat_s, 0.1);
  EXPECT_FALSE(c.nodes[0].emcy);
  const SignalConfig& s = c.frames[0].signals[0];
  EXPECT_EQ(s.field.byte, 2);
  EXPECT_EQ(s.field.bit, 3);
  EXPECT_EQ(s.field.type, FieldType::kSignedInteger);
  EXPECT_EQ(s.field.endian, Endian::kBig);
  EXPECT_DOUBLE_EQ(s.scaling.si_per_raw, -0.5);
  EXPECT_DOUBLE_EQ(s.scaling.si_offset, 7.0);
  EXPECT_EQ(static_cast<std::int64_t>(*s.raw_min), -0x7FFF);
  EXPECT_EQ(static_cast<std::int64_t>(*s.raw_max), 32000);
  EXPECT_EQ(*s.min, -100.0);
  EXPECT_EQ(*s.max, 100.0);
  EXPECT_EQ(s.unit, "m");
  EXPECT_EQ(*c.frames[0].length, 12);
  EXPECT_EQ(c.frames[0].node, 3);
  EXPECT_EQ(c.frames[1].id, 0x1ABCDEu);
  EXPECT_TRUE(c.frames[1].extended);
  EXPECT_TRUE(c.frames[1].fd);
  EXPECT_TRUE(c.frames[1].brs);
  EXPECT_EQ(c.frames[1].divisor, 2u);
  EXPECT_EQ(c.frames[1].signals[0].field.type, FieldType::kIeeeFloat);
}

TEST(CanConfig, ErrorsNameTheKeyToFix) {
  const hal::Options m = minimal();
  EXPECT_EQ(error_key(with(m, "frames[0].channels[0].bitz", "3")), "frames[0].channels[0].bitz");
  EXPECT_EQ(error_key(with(m, "frames[0].id", "0x800")), "frames[0].id");  // not 11-bit
  EXPECT_EQ(error_key(with(m, "frames[0].id", "twelve")), "frames[0].id");
  EXPECT_EQ(error_key(with(m, "frames[0].channels[0].bits", "65")), "frames[0].channels[0].bits");
  EXPECT_EQ(error_key(with(m, "frames[0].channels[0].bytes", "2")), "frames[0].channels[0].bytes");
  EXPECT_EQ(error_key(with(m, "frames[0].channels[0].byte", "7")), "frames[0].channels[0].byte");
  EXPECT_EQ(error_key(with(m, "frames[0].channels[0].endian", "middle")),
            "frames[0].channels[0].endian");
  EXPECT_EQ(error_key(with(m, "frames[0].channels[0].scale", "0")), "frames[0].channels[0].scale");
  EXPECT_EQ(error_key(with(m, "frames[0].channels[0].raw-max", "0x10000")),
            "frames[0].channels[0].raw-max");  // wider than 16 bits
  EXPECT_EQ(error_key(with(m, "frames[0].channels[0].raw-min", "-1")),
            "frames[0].channels[0].raw-min");                                    // unsigned
  EXPECT_EQ(error_key(with(m, "frames[0].length", "9")), "frames[0].length");    // classic CAN
  EXPECT_EQ(error_key(with(m, "frames[0].fd", "true")), "frames[0].fd");         // fd off
  EXPECT_EQ(error_key(with(m, "frames[0].divisor", "2")), "frames[0].divisor");  // input
  EXPECT_EQ(error_key(with(m, "sync.counter", "1")), "sync.counter");            // 2..240
  EXPECT_EQ(error_key(with(m, "nodes[0].id", "128")), "nodes[0].id");
  EXPECT_EQ(error_key(with(m, "data-bitrate", "2000000")), "data-bitrate");  // fd off
  std::string msg;
  EXPECT_EQ(error_key(without(m, "frames[0].deadline-s"), &msg), "frames[0].deadline-s");
  EXPECT_NE(msg.find("stale"), std::string::npos) << msg;
  EXPECT_EQ(error_key(without(m, "frames[0].channels[0].bits")), "frames[0].channels[0].bits");
}

TEST(CanConfig, OldSnakeCaseKeysAreRefusedWithTheirNewNames) {
  // Keys are kebab-case like the rest of a configuration file (hal/options.hpp).
  std::string msg;
  EXPECT_EQ(error_key(with(minimal(), "frames[0].channels[0].raw_max", "0x7FFE"), &msg),
            "frames[0].channels[0].raw_max");
  EXPECT_EQ(msg,
            "frames[0].channels[0].raw_max: \"raw_max\" is not allowed (it was renamed "
            "\"raw-max\": keys are "
            "kebab-case like the rest of the configuration)");
  EXPECT_EQ(error_key(with(minimal(), "rx_max_frames", "64"), &msg), "rx_max_frames");
  EXPECT_NE(msg.find("it was renamed \"rx-max-frames\""), std::string::npos) << msg;
}

TEST(CanConfig, IdsMustNotCollideWithSyncEmcyHeartbeatOrEachOther) {
  hal::Options o = minimal();
  o.set("nodes[0].id", "1");
  o.set("nodes[0].heartbeat-s", "0.1");
  std::string msg;
  EXPECT_EQ(error_key(with(o, "frames[0].id", "0x701"), &msg), "frames[0].id") << msg;  // heartbeat
  EXPECT_EQ(error_key(with(o, "frames[0].id", "0x81"), &msg), "frames[0].id") << msg;   // EMCY
  o.set("sync.enabled", "true");
  const hal::Options out =
      without(with(o, "frames[0].direction", "output"), "frames[0].deadline-s");
  EXPECT_EQ(error_key(with(out, "frames[0].id", "0x80"), &msg), "frames[0].id") << msg;  // SYNC
  hal::Options two = minimal();
  two.set("frames[1].id", "0x181");
  two.set("frames[1].direction", "input");
  two.set("frames[1].deadline-s", "0.1");
  two.set("frames[1].channels[0].name", "y");
  two.set("frames[1].channels[0].bits", "8");
  EXPECT_EQ(error_key(two, &msg), "frames[1].id") << msg;
  two.set("frames[1].id", "0x182");
  two.set("frames[1].channels[0].name", "x");
  EXPECT_EQ(error_key(two, &msg), "frames[1].channels[0].name") << msg;  // duplicate channel
}

// A frame's node not listed under nodes is still watched for EMCY (0x80 + node, CiA 301): that
// id is received, so no frame may use it and SYNC may not be sent on it.
TEST(CanConfig, TheEmcyIdOfAFramesUnlistedNodeConflictsLikeAListedOne) {
  hal::Options o = minimal();
  o.set("frames[0].id", "0x185");  // TPDO1 of node 5
  o.set("frames[0].node", "5");
  o.set("frames[1].id", "0x85");  // node 5's EMCY
  o.set("frames[1].direction", "input");
  o.set("frames[1].deadline-s", "0.1");
  o.set("frames[1].channels[0].name", "y");
  o.set("frames[1].channels[0].bits", "8");
  std::string msg;
  EXPECT_EQ(error_key(o, &msg), "frames[1].id") << msg;
  EXPECT_NE(msg.find("frames[0].node EMCY"), std::string::npos) << msg;
  const hal::Options out =
      without(with(o, "frames[1].direction", "output"), "frames[1].deadline-s");
  EXPECT_EQ(error_key(out, &msg), "frames[1].id") << msg;
  EXPECT_NE(msg.find("either received or sent"), std::string::npos) << msg;
  hal::Options sync =
      without(without(without(without(without(o, "frames[1].id"), "frames[1].direction"),
                              "frames[1].deadline-s"),
                      "frames[1].channels[0].name"),
              "frames[1].channels[0].bits");
  sync.set("sync.enabled", "true");
  sync.set("sync.id", "0x85");
  EXPECT_EQ(error_key(sync, &msg), "sync.id") << msg;
  EXPECT_EQ(error_key(with(sync, "sync.id", "0x80")), "");  // the default SYNC id is free
}

TEST(CanConfig, OutputFieldsMustNotOverlapButInputFieldsMay) {
  hal::Options o{{"frames[0].id", "0x201"},           {"frames[0].direction", "output"},
                 {"frames[0].channels[0].name", "a"}, {"frames[0].channels[0].bits", "16"},
                 {"frames[0].channels[1].name", "b"}, {"frames[0].channels[1].byte", "1"},
                 {"frames[0].channels[1].bits", "8"}};
  EXPECT_EQ(error_key(o), "frames[0].channels[1].byte");
  o.set("frames[0].channels[1].byte", "2");
  EXPECT_EQ(error_key(o), "");
  // Two sub-byte fields sharing a byte without sharing a bit are fine.
  hal::Options bits{{"frames[0].id", "0x201"},
                    {"frames[0].direction", "output"},
                    {"frames[0].channels[0].name", "lo"},
                    {"frames[0].channels[0].bits", "4"},
                    {"frames[0].channels[1].name", "hi"},
                    {"frames[0].channels[1].bit", "4"},
                    {"frames[0].channels[1].bits", "4"}};
  EXPECT_EQ(error_key(bits), "");
  hal::Options in = o;
  in.set("frames[0].direction", "input");
  in.set("frames[0].deadline-s", "0.01");
  in.set("frames[0].channels[1].byte", "1");
  EXPECT_EQ(error_key(in), "");
}

TEST(CanConfig, FdFramesTakeOnlyCanFdLengths) {
  hal::Options o{{"fd", "true"},
                 {"frames[0].id", "0x201"},
                 {"frames[0].direction", "output"},
                 {"frames[0].fd", "true"},
                 {"frames[0].length", "10"},
                 {"frames[0].channels[0].name", "a"},
                 {"frames[0].channels[0].byte", "9"},
                 {"frames[0].channels[0].bits", "8"}};
  EXPECT_EQ(error_key(o), "frames[0].length");
  o.set("frames[0].length", "12");
  EXPECT_EQ(error_key(o), "");
  EXPECT_TRUE(is_fd_length(12));
  EXPECT_FALSE(is_fd_length(13));
  EXPECT_EQ(round_up_fd_length(9), 12u);
  EXPECT_EQ(round_up_fd_length(33), 48u);
  EXPECT_EQ(round_up_fd_length(64), 64u);
}

TEST(CanConfig, ClassicFrameBitTimesAreTheWorstCaseOfDavisEtAl) {
  // Davis et al. 2007 eq (3): 8 bytes, 11-bit id: 34 + 64 + 13 + floor(97 / 4) = 135 bits;
  // 29-bit: 54 + 64 + 13 + floor(117 / 4) = 160; empty SYNC: 34 + 13 + floor(33 / 4) = 55.
  EXPECT_EQ(frame_bit_times(8, false, false, false, 1000000, 0), 135.0);
  EXPECT_EQ(frame_bit_times(8, true, false, false, 1000000, 0), 160.0);
  EXPECT_EQ(frame_bit_times(0, false, false, false, 1000000, 0), 55.0);
}

TEST(CanConfig, OwnTrafficBeyondTheBitrateIsRejectedAtConstruction) {
  // One 8-byte RPDO (135 bits) and SYNC (55 bits) per cycle at 10 kHz = 1.9 Mbit/s > 1 Mbit/s.
  hal::Options o{{"bitrate", "1000000"},
                 {"sync.enabled", "true"},
                 {"frames[0].pdo", "rpdo1"},
                 {"frames[0].node", "1"},
                 {"frames[0].channels[0].name", "u"},
                 {"frames[0].channels[0].bytes", "8"}};
  const SocketCanConfig c = socketcan_config_from_options(o);
  EXPECT_NEAR(own_bus_load(c, 1e-4), 1.9, 1e-12);
  SocketSeam seam;
  seam.open_socket = [](const std::string&) { return -1; };
  try {
    SocketCanBackend b(c, 1e-4, seam);
    FAIL() << "10 kHz over 1 Mbit/s was accepted";
  } catch (const hal::OptionError& e) {
    EXPECT_EQ(e.key(), "bitrate");
    EXPECT_NE(std::string(e.what()).find("190 %"), std::string::npos) << e.what();
  }
  // At 4 kHz it is 0.76 of the bus: accepted.
  EXPECT_NEAR(own_bus_load(c, 2.5e-4), 0.76, 1e-12);
  EXPECT_NO_THROW(SocketCanBackend(c, 2.5e-4, seam));
}

TEST(CanConfig, ChannelsCarryNameUnitScalingAndTheImageOfTheRawRangeAsTheirRange) {
  hal::Options o = minimal();
  o.set("frames[0].channels[0].signed", "true");
  o.set("frames[0].channels[0].scale", "1e-6");
  o.set("frames[0].channels[0].offset", "0.5");
  o.set("frames[0].channels[0].unit", "m");
  const FrameCodec codec(socketcan_config_from_options(o));
  ASSERT_EQ(codec.inputs().size(), 1u);
  const hal::ChannelInfo& ch = codec.inputs()[0];
  EXPECT_EQ(ch.name, "x");
  EXPECT_EQ(ch.unit, "m");
  EXPECT_EQ(ch.direction, hal::Direction::kInput);
  EXPECT_DOUBLE_EQ(ch.scaling.si_per_raw, 1e-6);
  EXPECT_DOUBLE_EQ(ch.scaling.si_offset, 0.5);
  // int16: -32768 .. 32767 -> 0.5 - 0.032768 .. 0.5 + 0.032767
  EXPECT_DOUBLE_EQ(ch.range.min, 0.5 - 0.032768);
  EXPECT_DOUBLE_EQ(ch.range.max, 0.5 + 0.032767);
}

}  // namespace
}  // namespace nanoloop::drivers::can
