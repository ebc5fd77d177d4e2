// The watchdog output (charge pump) through the scripted comedi device: a digital line, not a
// channel the loop sees, that every write_outputs() drives to the opposite level of the last one,
// in the same INSN_BITS as the other lines of its 32 (so no extra comedi call). What a safety
// relay behind a charge-pump detector needs: an edge every cycle while the loop runs, a steady
// level once it stops.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "daq_test_support.hpp"
#include "fake_comedi.hpp"
#include "nanoloop/drivers/daq/comedi_backend.hpp"

namespace nanoloop::drivers::daq {
namespace {

using daqtest::add_channel;
using daqtest::fake_backend;
using daqtest::FakeDevice;
using daqtest::ScopedFakeDevice;

constexpr unsigned kDio = 2;   // the PCI-6221's DIO port (8 lines)
constexpr unsigned kLine = 7;  // P0.7 drives the relay's charge-pump input

hal::Options with_watchdog(hal::Options o, unsigned subdevice = kDio, unsigned channel = kLine) {
  o.set("watchdog.subdevice", std::to_string(subdevice));
  o.set("watchdog.channel", std::to_string(channel));
  return o;
}

std::string option_error(const hal::Options& o, std::string* key = nullptr) {
  try {
    (void)comedi_config_from_options(o);
  } catch (const hal::OptionError& e) {
    if (key != nullptr) *key = e.key();
    return e.what();
  }
  return "";
}

TEST(ComediWatchdog, KeysAreReadAndCheckedNamingTheKey) {
  const ComediConfig c = comedi_config_from_options(with_watchdog(daqtest::stage_options()));
  EXPECT_TRUE(c.watchdog.enabled);
  EXPECT_EQ(c.watchdog.subdevice, kDio);
  EXPECT_EQ(c.watchdog.channel, kLine);
  EXPECT_FALSE(comedi_config_from_options(daqtest::stage_options()).watchdog.enabled);

  std::string key;
  hal::Options half = daqtest::stage_options();
  half.set("watchdog.channel", "7");
  EXPECT_NE(option_error(half, &key).find("needs subdevice and channel"), std::string::npos);
  EXPECT_EQ(key, "watchdog.subdevice");
  hal::Options unknown = with_watchdog(daqtest::stage_options());
  unknown.set("watchdog.rate", "1000");
  EXPECT_NE(option_error(unknown, &key), "");
  EXPECT_EQ(key, "watchdog.rate");
  EXPECT_NE(option_error(with_watchdog(daqtest::stage_options(), kDio, 70000), &key), "");
  EXPECT_EQ(key, "watchdog.channel");
  // A line of its own: not a channel's, input or output.
  hal::Options taken = daqtest::stage_options();
  add_channel(
      taken, 4,
      {{"name", "amp.enable"}, {"direction", "digital-out"}, {"subdevice", "2"}, {"channel", "7"}});
  const std::string m = option_error(with_watchdog(taken), &key);
  EXPECT_EQ(key, "watchdog.channel");
  EXPECT_NE(m.find("amp.enable"), std::string::npos) << m;
  hal::Options read = daqtest::stage_options();
  add_channel(
      read, 4,
      {{"name", "door"}, {"direction", "digital-in"}, {"subdevice", "2"}, {"channel", "7"}});
  EXPECT_NE(option_error(with_watchdog(read), &key).find("door"), std::string::npos);
  EXPECT_EQ(key, "watchdog.channel");
}

class ComediWatchdogCycle : public ::testing::Test {
 protected:
  FakeDevice dev = daqtest::pci6221();
  ScopedFakeDevice scope{dev};
};

TEST_F(ComediWatchdogCycle, TheLineTogglesEveryWriteInTheSameInsnBits) {
  hal::Options o = daqtest::stage_options();
  add_channel(
      o, 4,
      {{"name", "amp.enable"}, {"direction", "digital-out"}, {"subdevice", "2"}, {"channel", "4"}});
  auto b = fake_backend(with_watchdog(o));
  b->open();
  // Not a channel: the loop's outputs are the stage's two and the enable.
  ASSERT_EQ(b->outputs().size(), 3U);
  // A DIO line is made an output at open.
  bool configured = false;
  for (const auto& d : dev.dio_configs)
    configured =
        configured || (d.subdevice == kDio && d.channel == kLine && d.direction == COMEDI_OUTPUT);
  EXPECT_TRUE(configured);
  const std::uint64_t bit = std::uint64_t{1} << kLine;
  std::vector<double> out{0.0, 0.0, 1.0};
  for (int k = 0; k < 10; ++k) {
    ASSERT_TRUE(b->write_outputs(out).ok());
    // First write high, then low, high, ...: an edge every cycle.
    EXPECT_EQ((dev.lines[kDio] & bit) != 0, k % 2 == 0) << "write " << k;
    EXPECT_NE(dev.lines[kDio] & (std::uint64_t{1} << 4), 0U) << "the enable keeps its value";
  }
  // One INSN_BITS for the enable and the watchdog: still 2 AO writes + 1 bits instruction.
  ASSERT_NE(dev.last_list, nullptr);
  EXPECT_EQ(dev.last_list->n_insns, 3U);
  EXPECT_EQ(dev.last_list->insns[2].data[0], (1U << 4) | (1U << kLine));  // the mask
  // Reads never touch it.
  std::vector<hal::Sample> in(b->inputs().size());
  const std::uint64_t before = dev.lines[kDio];
  ASSERT_TRUE(b->read_inputs(in).ok());
  EXPECT_EQ(dev.lines[kDio], before);
}

TEST_F(ComediWatchdogCycle, WithNoOtherDigitalOutputItHasItsOwnInstruction) {
  auto b = fake_backend(with_watchdog(daqtest::stage_options()));
  b->open();
  std::vector<double> out(b->outputs().size(), 0.0);
  ASSERT_TRUE(b->write_outputs(out).ok());
  ASSERT_EQ(dev.last_list->n_insns, 3U);  // 2 AO + the watchdog's INSN_BITS
  EXPECT_EQ(dev.last_list->insns[2].insn, static_cast<unsigned>(INSN_BITS));
  EXPECT_EQ(dev.last_list->insns[2].data[0], 1U << kLine);
  EXPECT_NE(dev.lines[kDio] & (1U << kLine), 0U);
  ASSERT_TRUE(b->write_outputs(out).ok());
  EXPECT_EQ(dev.lines[kDio] & (1U << kLine), 0U);
  // After close (the loop stopped) nothing writes: the line stays where it is, the relay drops.
  b->close();
  const std::uint64_t steady = dev.lines[kDio];
  EXPECT_EQ(b->write_outputs(out).error, hal::BackendError::kNotOpen);
  EXPECT_EQ(dev.lines[kDio], steady);
}

TEST_F(ComediWatchdogCycle, OpenChecksTheLineLikeADigitalOutput) {
  // Subdevice 0 is the analog input.
  auto ai = fake_backend(with_watchdog(daqtest::stage_options(), 0, 0));
  std::string m = daqtest::open_error(*ai);
  EXPECT_NE(m.find("watchdog"), std::string::npos) << m;
  EXPECT_NE(m.find("expected"), std::string::npos) << m;
  // The DIO port has 8 lines.
  auto far = fake_backend(with_watchdog(daqtest::stage_options(), kDio, 8));
  m = daqtest::open_error(*far);
  EXPECT_NE(m.find("watchdog"), std::string::npos) << m;
  EXPECT_NE(m.find("has 8 channels"), std::string::npos) << m;
  EXPECT_FALSE(far->is_open());
}

}  // namespace
}  // namespace nanoloop::drivers::daq
