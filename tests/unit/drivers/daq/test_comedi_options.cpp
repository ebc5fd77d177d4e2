// The comedi backend's options: what each key means, the defaults, and that every bad option is
// rejected with an OptionError that names its key (so the config loader can point at the line).
// Nothing here touches a device.

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "daq_test_support.hpp"
#include "nanoloop/drivers/daq/comedi_backend.hpp"
#include "nanoloop/drivers/daq/comedi_config.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nanoloop::drivers::daq {
namespace {

using daqtest::add_channel;
using daqtest::stage_options;

hal::Options one_input() {
  hal::Options o;
  add_channel(o, 0,
              {{"name", "s"}, {"direction", "analog-in"}, {"subdevice", "0"}, {"channel", "3"}});
  return o;
}

TEST(ComediOptions, MinimalAnalogInputGetsTheDocumentedDefaults) {
  const ComediConfig c = comedi_config_from_options(one_input());
  EXPECT_EQ(c.device, "/dev/comedi0");
  EXPECT_EQ(c.calibration, CalibrationMode::kAutomatic);
  EXPECT_EQ(c.calibration_file, "");
  ASSERT_EQ(c.channels.size(), 1U);
  const ComediChannelSpec& s = c.channels[0];
  EXPECT_EQ(s.name, "s");
  EXPECT_EQ(s.kind, ChannelKind::kAnalogIn);
  EXPECT_EQ(s.subdevice, 0U);
  EXPECT_EQ(s.channel, 3U);
  EXPECT_EQ(s.range, 0U);
  EXPECT_EQ(s.aref, Aref::kGround);
  EXPECT_EQ(s.unit, "V");
  EXPECT_EQ(s.scale, 1.0);
  EXPECT_EQ(s.offset, 0.0);
  EXPECT_TRUE(std::isinf(s.min) && s.min < 0);
  EXPECT_TRUE(std::isinf(s.max) && s.max > 0);
}

TEST(ComediOptions, Paper002StageBlockGivesTheSensorScalingAndTheAmplifierLimits) {
  hal::Options o = stage_options();
  o.set("calibration", "soft");
  o.set("calibration-file", "/etc/nanoloop/pci-6221.cal");
  const ComediConfig c = comedi_config_from_options(o);
  EXPECT_EQ(c.calibration, CalibrationMode::kSoft);
  EXPECT_EQ(c.calibration_file, "/etc/nanoloop/pci-6221.cal");
  ASSERT_EQ(c.channels.size(), 4U);
  EXPECT_EQ(c.channels[0].aref, Aref::kDiff);
  EXPECT_EQ(c.channels[0].unit, "m");
  EXPECT_DOUBLE_EQ(c.channels[0].scale, 5e-6);  // 10 V per 50 um (paper 002, eq 15 units)
  EXPECT_DOUBLE_EQ(c.channels[0].max, 50e-6);
  EXPECT_EQ(c.channels[2].kind, ChannelKind::kAnalogOut);
  EXPECT_EQ(c.channels[2].subdevice, 1U);
  EXPECT_DOUBLE_EQ(c.channels[2].min, -5.0);
  EXPECT_DOUBLE_EQ(c.channels[2].max, 5.0);
}

TEST(ComediOptions, DigitalChannelsAreZeroOrOneWithUnitOne) {
  hal::Options o;
  add_channel(
      o, 0,
      {{"name", "enable"}, {"direction", "digital-out"}, {"subdevice", "2"}, {"channel", "0"}});
  add_channel(
      o, 1,
      {{"name", "interlock"}, {"direction", "digital-in"}, {"subdevice", "2"}, {"channel", "1"}});
  const ComediConfig c = comedi_config_from_options(o);
  ASSERT_EQ(c.channels.size(), 2U);
  for (const ComediChannelSpec& s : c.channels) {
    EXPECT_EQ(s.unit, "1");
    EXPECT_EQ(s.min, 0.0);
    EXPECT_EQ(s.max, 1.0);
  }
  EXPECT_EQ(c.channels[0].kind, ChannelKind::kDigitalOut);
  EXPECT_EQ(c.channels[1].kind, ChannelKind::kDigitalIn);
}

TEST(ComediOptions, ChannelsAreSplitIntoInputsAndOutputsInConfigOrder) {
  hal::Options o = stage_options();
  add_channel(
      o, 4,
      {{"name", "interlock"}, {"direction", "digital-in"}, {"subdevice", "2"}, {"channel", "0"}});
  const ComediBackend b(comedi_config_from_options(o), daqtest::kDt30kHz);
  ASSERT_EQ(b.inputs().size(), 3U);
  ASSERT_EQ(b.outputs().size(), 2U);
  EXPECT_EQ(b.inputs()[0].name, "stage.x.position");
  EXPECT_EQ(b.inputs()[1].name, "stage.y.position");
  EXPECT_EQ(b.inputs()[2].name, "interlock");
  EXPECT_EQ(b.outputs()[0].name, "stage.x.u");
  EXPECT_EQ(b.outputs()[1].name, "stage.y.u");
  // The SI view: si = 5e-6 m/V * volts.
  EXPECT_DOUBLE_EQ(b.inputs()[0].scaling.to_si(10.0), 50e-6);
  EXPECT_EQ(b.inputs()[0].unit, "m");
  EXPECT_EQ(b.inputs()[0].direction, hal::Direction::kInput);
  EXPECT_EQ(b.outputs()[0].direction, hal::Direction::kOutput);
  EXPECT_FALSE(b.is_open());  // construction does not touch the device
}

struct BadCase {
  const char* what;
  std::vector<std::pair<std::string, std::string>> set;  // on top of one_input()
  std::vector<std::string> erase;                        // keys removed from one_input()
  std::string key;                                       // OptionError::key()
  std::string fragment;                                  // in what()
};

TEST(ComediOptions, EveryBadOptionIsRejectedNamingItsKey) {
  // clang-format off
  const std::vector<BadCase> cases = {
      {"unknown top-level key", {{"devise", "/dev/comedi0"}}, {}, "devise", "unknown option"},
      {"unknown channel key", {{"channels[0].gain", "2"}}, {}, "channels[0].gain", "unknown option"},
      {"old snake-case key", {{"calibration_file", "/x"}}, {}, "calibration_file", "it was renamed \"calibration-file\""},
      {"old snake-case value", {{"channels[0].direction", "analog_in"}}, {}, "channels[0].direction", "it was renamed \"analog-in\""},
      {"empty device", {{"device", ""}}, {}, "device", "must not be empty"},
      {"calibration mode", {{"calibration", "factory"}}, {}, "calibration", "auto, soft, hard, none"},
      {"missing name", {}, {"channels[0].name"}, "channels[0].name", "missing"},
      {"missing direction", {}, {"channels[0].direction"}, "channels[0].direction", "missing"},
      {"missing subdevice", {}, {"channels[0].subdevice"}, "channels[0].subdevice", "missing"},
      {"missing channel", {}, {"channels[0].channel"}, "channels[0].channel", "missing"},
      {"empty name", {{"channels[0].name", ""}}, {}, "channels[0].name", "must not be empty"},
      {"direction", {{"channels[0].direction", "input"}}, {}, "channels[0].direction", "analog-in"},
      {"negative channel", {{"channels[0].channel", "-1"}}, {}, "channels[0].channel", "(0 .. 65535)"},
      {"channel beyond chanspec", {{"channels[0].channel", "65536"}}, {}, "channels[0].channel", "(0 .. 65535)"},
      {"range beyond chanspec", {{"channels[0].range", "256"}}, {}, "channels[0].range", "(0 .. 255)"},
      {"subdevice not a number", {{"channels[0].subdevice", "ai"}}, {}, "channels[0].subdevice", "not an integer"},
      {"aref", {{"channels[0].aref", "rse"}}, {}, "channels[0].aref", "ground, common, diff, other"},
      {"zero scale", {{"channels[0].scale", "0"}}, {}, "channels[0].scale", "must not be 0"},
      {"scale not finite", {{"channels[0].scale", "inf"}}, {}, "channels[0].scale", "finite"},
      {"min above max", {{"channels[0].min", "1"}, {"channels[0].max", "-1"}}, {}, "channels[0].max", "min < max"},
      {"min equals max", {{"channels[0].min", "1"}, {"channels[0].max", "1"}}, {}, "channels[0].max", "min < max"},
      {"duplicate name",
       {{"channels[1].name", "s"}, {"channels[1].direction", "analog-in"}, {"channels[1].subdevice", "0"}, {"channels[1].channel", "4"}},
       {}, "channels[1].name", "already channels[0]"},
      {"two writers on one line",
       {{"channels[1].name", "a"}, {"channels[1].direction", "analog-out"}, {"channels[1].subdevice", "1"}, {"channels[1].channel", "0"},
        {"channels[2].name", "b"}, {"channels[2].direction", "analog-out"}, {"channels[2].subdevice", "1"}, {"channels[2].channel", "0"}},
       {}, "channels[2].channel", "already written by channels[1] (\"a\")"},
      {"digital line read and written",
       {{"channels[0].direction", "digital-out"}, {"channels[0].subdevice", "2"}, {"channels[0].channel", "1"},
        {"channels[1].name", "b"}, {"channels[1].direction", "digital-in"}, {"channels[1].subdevice", "2"}, {"channels[1].channel", "1"}},
       {}, "channels[1].channel", "already the digital output channels[0] (\"s\")"},
      {"digital line written and read",
       {{"channels[0].direction", "digital-in"}, {"channels[0].subdevice", "2"}, {"channels[0].channel", "1"},
        {"channels[1].name", "b"}, {"channels[1].direction", "digital-out"}, {"channels[1].subdevice", "2"}, {"channels[1].channel", "1"}},
       {}, "channels[1].channel", "already the digital input channels[0] (\"s\")"},
      {"range on a digital line", {{"channels[0].direction", "digital-in"}, {"channels[0].range", "0"}}, {}, "channels[0].range", "only analog"},
      {"scale on a digital line", {{"channels[0].direction", "digital-out"}, {"channels[0].scale", "2"}}, {}, "channels[0].scale", "only analog"},
      {"no channels", {}, {"channels[0].name", "channels[0].direction", "channels[0].subdevice", "channels[0].channel"}, "channels", "at least one channel"},
  };
  // clang-format on
  for (const BadCase& c : cases) {
    SCOPED_TRACE(c.what);
    const hal::Options base = one_input();
    hal::Options o;
    for (const auto& [k, v] : base.values()) {
      bool erased = false;
      for (const std::string& e : c.erase) erased = erased || e == k;
      if (!erased) o.set(k, v);
    }
    for (const auto& [k, v] : c.set) o.set(k, v);
    try {
      (void)comedi_config_from_options(o);
      ADD_FAILURE() << "accepted";
    } catch (const hal::OptionError& e) {
      EXPECT_EQ(e.key(), c.key) << e.what();
      EXPECT_NE(std::string(e.what()).find(c.fragment), std::string::npos) << e.what();
    }
  }
}

TEST(ComediOptions, RegistryBuildsTheComediBackendFromOptionsWithoutOpeningIt) {
  hal::BackendRegistry r = hal::BackendRegistry::with_builtin_backends();
  add_comedi_backend(r);
  EXPECT_TRUE(r.contains("comedi"));
  EXPECT_TRUE(r.contains("sim"));
  const auto b = r.create("comedi", stage_options(), {daqtest::kDt30kHz});
  EXPECT_EQ(b->kind(), "comedi");
  EXPECT_FALSE(b->is_open());
  EXPECT_DOUBLE_EQ(b->sample_period_s(), daqtest::kDt30kHz);
  EXPECT_EQ(b->inputs().size(), 2U);
  EXPECT_EQ(b->outputs().size(), 2U);
  EXPECT_THROW(add_comedi_backend(r), std::invalid_argument);  // the name is taken
  // Bad options surface from create() as the OptionError naming the key.
  hal::Options bad = stage_options();
  bad.set("channels[0].aref", "floating");
  try {
    (void)r.create("comedi", bad, {daqtest::kDt30kHz});
    ADD_FAILURE() << "accepted";
  } catch (const hal::OptionError& e) {
    EXPECT_EQ(e.key(), "channels[0].aref");
  }
}

TEST(ComediOptions, NonPositiveSamplePeriodIsRejected) {
  EXPECT_THROW(ComediBackend(comedi_config_from_options(one_input()), 0.0), std::invalid_argument);
}

TEST(ComediOptions, ACallTableWithAnEmptyEntryIsRejected) {
  ComediCalls calls;
  calls.do_insnlist = nullptr;
  EXPECT_THROW(ComediBackend(comedi_config_from_options(one_input()), daqtest::kDt30kHz, calls),
               std::invalid_argument);
}

}  // namespace
}  // namespace nanoloop::drivers::daq
