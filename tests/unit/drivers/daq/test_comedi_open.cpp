// open(): every configured channel is checked against what the device reports, and every failure
// is a std::runtime_error whose message names the channel (or the device path and the errno
// text) and what the device has instead. Then the calibration order: softcal where the file has
// it, else hardcal, else the range map. All through the scripted device (fake_comedi.hpp) that
// describes itself like comedi's ni_pcimio driver describes a PCI-6221.

#include <gtest/gtest.h>

#include <cerrno>
#include <cstring>
#include <string>

#include "daq_test_support.hpp"
#include "fake_comedi.hpp"
#include "nanoloop/drivers/daq/comedi_backend.hpp"

namespace nanoloop::drivers::daq {
namespace {

using daqtest::add_channel;
using daqtest::fake_backend;
using daqtest::FakeDevice;
using daqtest::open_error;
using daqtest::ScopedFakeDevice;

class ComediOpen : public ::testing::Test {
 protected:
  FakeDevice dev = daqtest::pci6221();
  ScopedFakeDevice scope{dev};
};

hal::Options single(std::initializer_list<std::pair<const char*, const char*>> kv) {
  hal::Options o;
  add_channel(o, 0, kv);
  return o;
}

TEST_F(ComediOpen, MissingDeviceFailsWithThePathAndTheErrnoText) {
  dev.open_fails = true;
  dev.error = ENOENT;
  hal::Options o = daqtest::stage_options();
  o.set("device", "/dev/comedi3");
  auto b = fake_backend(o);
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "/dev/comedi3");
  EXPECT_CONTAINS(m, std::strerror(ENOENT));  // "No such file or directory"
  EXPECT_CONTAINS(m, "driver loaded");        // what to do about it
  EXPECT_EQ(dev.opened_path, "/dev/comedi3");
  EXPECT_FALSE(b->is_open());
}

TEST_F(ComediOpen, PermissionDeniedSaysSo) {
  dev.open_fails = true;
  dev.error = EACCES;
  auto b = fake_backend(daqtest::stage_options());
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "/dev/comedi0");
  EXPECT_CONTAINS(m, std::strerror(EACCES));
  EXPECT_CONTAINS(m, "permission");
}

TEST_F(ComediOpen, WrongSubdeviceTypeNamesTheChannelAndBothTypes) {
  auto b = fake_backend(single({{"name", "stage.x.position"},
                                {"direction", "analog-in"},
                                {"subdevice", "1"},
                                {"channel", "0"}}));
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "\"stage.x.position\"");
  EXPECT_CONTAINS(m, "channels[0]");
  EXPECT_CONTAINS(m, "subdevice 1 is analog output, expected analog input");
  EXPECT_FALSE(b->is_open());
  EXPECT_EQ(dev.closes, 1);  // the device opened for the check is closed again
}

TEST_F(ComediOpen, DigitalLineOnAnAnalogSubdeviceIsRejected) {
  auto b = fake_backend(single(
      {{"name", "interlock"}, {"direction", "digital-in"}, {"subdevice", "0"}, {"channel", "0"}}));
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "\"interlock\"");
  EXPECT_CONTAINS(m, "expected digital input or digital I/O");
}

TEST_F(ComediOpen, ChannelBeyondTheSubdeviceNamesTheChannelAndTheCount) {
  auto b = fake_backend(single({{"name", "stage.z.position"},
                                {"direction", "analog-in"},
                                {"subdevice", "0"},
                                {"channel", "16"}}));
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "\"stage.z.position\"");
  EXPECT_CONTAINS(m, "channel 16 out of range: subdevice 0 has 16 channels (0..15)");
}

TEST_F(ComediOpen, RangeIndexBeyondTheTableNamesTheChannelAndListsTheRanges) {
  auto b = fake_backend(single({{"name", "stage.x.position"},
                                {"direction", "analog-in"},
                                {"subdevice", "0"},
                                {"channel", "0"},
                                {"range", "4"}}));
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "\"stage.x.position\"");
  EXPECT_CONTAINS(m, "range index 4 out of range: the channel has 4 ranges");
  EXPECT_CONTAINS(m, "0: [-10, 10] V");
  EXPECT_CONTAINS(m, "3: [-0.2, 0.2] V");
}

TEST_F(ComediOpen, SubdeviceBeyondTheDeviceNamesTheChannel) {
  auto b = fake_backend(
      single({{"name", "x"}, {"direction", "analog-in"}, {"subdevice", "9"}, {"channel", "0"}}));
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "\"x\"");
  EXPECT_CONTAINS(m, "the device has 6 subdevices (0..5)");
}

TEST_F(ComediOpen, UnsupportedArefNamesTheChannelAndWhatTheSubdeviceSupports) {
  auto b = fake_backend(single({{"name", "stage.x.u"},
                                {"direction", "analog-out"},
                                {"subdevice", "1"},
                                {"channel", "0"},
                                {"aref", "diff"}}));
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "\"stage.x.u\"");
  EXPECT_CONTAINS(m, "aref diff is not supported by subdevice 1 (it supports: ground)");
}

TEST_F(ComediOpen, MaxdataThatDoesNotFitTheDirectionIsRejected) {
  dev.subdevices[0].maxdata = 1;  // an "analog" input with one bit
  auto a = fake_backend(
      single({{"name", "adc"}, {"direction", "analog-in"}, {"subdevice", "0"}, {"channel", "0"}}));
  EXPECT_CONTAINS(open_error(*a),
                  "\"adc\" (channels[0], analog-in, subdevice 0 channel 0): maxdata 1");
  dev.subdevices[2].maxdata = 255;  // a "digital" line with 8 bits
  auto d = fake_backend(single(
      {{"name", "enable"}, {"direction", "digital-out"}, {"subdevice", "2"}, {"channel", "0"}}));
  EXPECT_CONTAINS(open_error(*d), "\"enable\"");
  EXPECT_CONTAINS(open_error(*d), "maxdata 255");
}

TEST_F(ComediOpen, TheFirstBadChannelIsNamedEvenAfterGoodOnes) {
  hal::Options o = daqtest::stage_options();
  o.set("channels[3].channel", "2");  // the PCI-6221 has AO 0 and 1 only
  auto b = fake_backend(o);
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "\"stage.y.u\" (channels[3], analog-out, subdevice 1 channel 2)");
  EXPECT_CONTAINS(m, "subdevice 1 has 2 channels (0..1)");
}

TEST_F(ComediOpen, DioLinesAreConfiguredInTheirDirection) {
  hal::Options o;
  add_channel(
      o, 0,
      {{"name", "interlock"}, {"direction", "digital-in"}, {"subdevice", "2"}, {"channel", "4"}});
  add_channel(
      o, 1,
      {{"name", "enable"}, {"direction", "digital-out"}, {"subdevice", "2"}, {"channel", "5"}});
  auto b = fake_backend(o);
  b->open();
  ASSERT_EQ(dev.dio_configs.size(), 2U);
  EXPECT_EQ(dev.dio_configs[0].subdevice, 2U);
  EXPECT_EQ(dev.dio_configs[0].channel, 4U);
  EXPECT_EQ(dev.dio_configs[0].direction, static_cast<unsigned>(COMEDI_INPUT));
  EXPECT_EQ(dev.dio_configs[1].channel, 5U);
  EXPECT_EQ(dev.dio_configs[1].direction, static_cast<unsigned>(COMEDI_OUTPUT));
}

TEST_F(ComediOpen, FailingDioConfigurationNamesTheLine) {
  dev.dio_config_fails = true;
  auto b = fake_backend(single(
      {{"name", "enable"}, {"direction", "digital-out"}, {"subdevice", "2"}, {"channel", "0"}}));
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "\"enable\"");
  EXPECT_CONTAINS(m, "cannot configure the line as output");
  EXPECT_CONTAINS(m, std::strerror(EIO));
}

TEST_F(ComediOpen, OpenTwiceThrowsAndCloseIsIdempotent) {
  auto b = fake_backend(daqtest::stage_options());
  b->open();
  EXPECT_TRUE(b->is_open());
  EXPECT_CONTAINS(open_error(*b), "already open");
  b->close();
  b->close();
  EXPECT_FALSE(b->is_open());
  EXPECT_EQ(dev.opens, 1);
  EXPECT_EQ(dev.closes, 1);
  std::vector<hal::Sample> in(b->inputs().size());
  std::vector<double> out(b->outputs().size(), 0.0);
  EXPECT_EQ(b->read_inputs(in).error, hal::BackendError::kNotOpen);
  EXPECT_EQ(b->write_outputs(out).error, hal::BackendError::kNotOpen);
  b->open();  // and it opens again
  EXPECT_TRUE(b->read_inputs(in).ok());
}

TEST_F(ComediOpen, NotesNameTheBoardAndEachChannelsConversion) {
  auto b = fake_backend(daqtest::stage_options());
  b->open();
  ASSERT_FALSE(b->notes().empty());
  EXPECT_CONTAINS(b->notes()[0], "driver ni_pcimio, board pci-6221");
  bool x_noted = false;
  for (const std::string& n : b->notes())
    x_noted = x_noted || n.find("\"stage.x.position\"") != std::string::npos;
  EXPECT_TRUE(x_noted);
}

// --- calibration order ---------------------------------------------------------------------

class ComediCalibration : public ComediOpen {
 protected:
  // A to-physical polynomial for AI (subdevice 0, all channels, range 0) and a from-physical one
  // for AO 0: what comedi_soft_calibrate would write for a PCI-6221.
  void SetUp() override {
    comedi_polynomial_t to{};
    to.order = 1;
    to.expansion_origin = 32767.5;
    to.coefficients[0] = 0.001;
    to.coefficients[1] = 20.0 / 65535.0;
    comedi_polynomial_t from{};
    from.order = 1;
    from.expansion_origin = 0.0;
    from.coefficients[0] = 32767.5;
    from.coefficients[1] = 65535.0 / 20.0;
    cal.add(0, {}, {0}, &to, nullptr);
    cal.add(1, {0}, {0}, nullptr, &from);
  }
  daqtest::FakeCalibration cal;
};

TEST_F(ComediCalibration, SoftcalIsUsedWhereTheCalibrationFileHasIt) {
  dev.calibration = cal.calibration();
  auto b = fake_backend(daqtest::stage_options());
  b->open();
  EXPECT_EQ(dev.parsed_path, dev.default_calibration_path);  // comedilib's default path
  const auto& r = b->channel_reports();
  ASSERT_EQ(r.size(), 4U);
  EXPECT_EQ(r[0].conversion, Conversion::kSoftcal);  // AI 0, range 0
  EXPECT_EQ(r[1].conversion, Conversion::kSoftcal);  // AI 1: the setting covers all channels
  EXPECT_EQ(r[2].conversion, Conversion::kSoftcal);  // AO 0
  EXPECT_EQ(r[3].conversion, Conversion::kHardcal);  // AO 1: the file has nothing for it
  EXPECT_EQ(dev.cleanups, 1);                        // the parsed file is released after open()
  bool fallback_noted = false;
  for (const std::string& n : b->notes())
    fallback_noted = fallback_noted || (n.find("\"stage.y.u\"") != std::string::npos &&
                                        n.find("uncalibrated") != std::string::npos);
  EXPECT_TRUE(fallback_noted);
}

TEST_F(ComediCalibration, ExplicitCalibrationFileIsTheOneParsed) {
  dev.calibration = cal.calibration();
  hal::Options o = daqtest::stage_options();
  o.set("calibration-file", "/etc/nanoloop/stage.cal");
  auto b = fake_backend(o);
  b->open();
  EXPECT_EQ(dev.parsed_path, "/etc/nanoloop/stage.cal");
}

TEST_F(ComediCalibration, ExplicitCalibrationFileThatDoesNotParseFailsOpen) {
  dev.calibration = nullptr;
  hal::Options o = daqtest::stage_options();
  o.set("calibration-file", "/etc/nanoloop/missing.cal");
  auto b = fake_backend(o);
  EXPECT_CONTAINS(open_error(*b), "calibration-file /etc/nanoloop/missing.cal");
}

TEST_F(ComediCalibration, WithoutACalibrationFileHardcalIsUsedAndTheFallbackNoted) {
  dev.calibration = nullptr;  // comedi_soft_calibrate never ran
  auto b = fake_backend(daqtest::stage_options());
  b->open();
  for (const ChannelReport& r : b->channel_reports()) EXPECT_EQ(r.conversion, Conversion::kHardcal);
  bool noted = false;
  for (const std::string& n : b->notes())
    noted = noted ||
            n.find("no calibration file at " + dev.default_calibration_path) != std::string::npos;
  EXPECT_TRUE(noted);
}

TEST_F(ComediCalibration, SoftModeFailsWhenASoftCalibratedChannelHasNoSoftcal) {
  dev.calibration = cal.calibration();
  hal::Options o = daqtest::stage_options();
  o.set("calibration", "soft");
  auto b = fake_backend(o);
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "\"stage.y.u\"");  // AO 1 has no from-physical polynomial
  EXPECT_CONTAINS(m, "calibrates in software");
  EXPECT_CONTAINS(m, "comedi_soft_calibrate");
}

TEST_F(ComediCalibration, HardModeIgnoresTheCalibrationFile) {
  dev.calibration = cal.calibration();
  hal::Options o = daqtest::stage_options();
  o.set("calibration", "hard");
  auto b = fake_backend(o);
  b->open();
  EXPECT_EQ(dev.parsed_path, "");
  for (const ChannelReport& r : b->channel_reports()) EXPECT_EQ(r.conversion, Conversion::kHardcal);
}

TEST_F(ComediCalibration, RangeMapWhenHardcalIsUnavailableOrCalibrationIsNone) {
  dev.hardcal_fails = true;
  auto a = fake_backend(daqtest::stage_options());
  a->open();
  for (const ChannelReport& r : a->channel_reports()) EXPECT_EQ(r.conversion, Conversion::kRange);
  dev.hardcal_fails = false;
  hal::Options o = daqtest::stage_options();
  o.set("calibration", "none");
  auto b = fake_backend(o);
  b->open();
  for (const ChannelReport& r : b->channel_reports()) EXPECT_EQ(r.conversion, Conversion::kRange);
}

TEST_F(ComediCalibration, UnusableSoftcalPolynomialFailsOpenNamingTheChannel) {
  comedi_polynomial_t bad{};
  bad.order = 4;  // comedilib asserts order < 4 when it applies one
  daqtest::FakeCalibration c;
  c.add(0, {}, {}, &bad, nullptr);
  dev.calibration = c.calibration();
  auto b = fake_backend(daqtest::stage_options());
  const std::string m = open_error(*b);
  EXPECT_CONTAINS(m, "\"stage.x.position\"");
  EXPECT_CONTAINS(m, "softcal polynomial");
  EXPECT_EQ(dev.cleanups, 1);
}

}  // namespace
}  // namespace nanoloop::drivers::daq
