// One cycle of the comedi backend on the scripted device: how many comedi_do_insnlist calls, what
// the instructions say, how codes become SI values (comedi's documented conversions), what the
// rails, short reads and failed lists do, and the digital lines.
//
// The expected numbers are comedi's conversion formulas, written out here:
//   comedi_to_phys(3):   phys = min + (max - min) * code / maxdata
//                        (16-bit +-10 V: phys = -10 + 20 * code / 65535)
//   comedi_from_phys(3): code = floor((phys - min) / (max - min) * maxdata + 0.5), in [0, maxdata]
//   comedi_to_physical(3) / comedi_from_physical(3) with a polynomial p (softcal, hardcal):
//                        sum_i p.coefficients[i] * (x - p.expansion_origin)^i, rounded to the
//                        nearest code for from_physical
//   hardcal (comedi_get_hardcal_converter(3)): the nominal linear map, the same numbers as the
//   range map.

#include <gtest/gtest.h>

#include <cmath>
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
using hal::BackendError;
using hal::SampleStatus;

constexpr double kM_per_V = 5e-6;  // the paper 002 capacitive sensor: 10 V per 50 um

double to_phys_16bit_10v(double code) { return -10.0 + 20.0 * code / 65535.0; }

class ComediCycle : public ::testing::Test {
 protected:
  FakeDevice dev = daqtest::pci6221();
  ScopedFakeDevice scope{dev};

  /// The stage plus two interlock inputs and two enable outputs on the DIO port.
  static hal::Options rig() {
    hal::Options o = daqtest::stage_options();
    add_channel(o, 4,
                {{"name", "interlock.door"},
                 {"direction", "digital-in"},
                 {"subdevice", "2"},
                 {"channel", "0"}});
    add_channel(o, 5,
                {{"name", "interlock.estop"},
                 {"direction", "digital-in"},
                 {"subdevice", "2"},
                 {"channel", "2"}});
    add_channel(o, 6,
                {{"name", "amp.x.enable"},
                 {"direction", "digital-out"},
                 {"subdevice", "2"},
                 {"channel", "4"}});
    add_channel(o, 7,
                {{"name", "amp.y.enable"},
                 {"direction", "digital-out"},
                 {"subdevice", "2"},
                 {"channel", "5"}});
    return o;
  }
};

TEST_F(ComediCycle, EachReadIsOneInsnlistCallAndEachWriteIsOneMore) {
  auto b = fake_backend(rig());
  b->open();
  std::vector<hal::Sample> in(b->inputs().size());
  std::vector<double> out(b->outputs().size(), 0.0);
  ASSERT_EQ(in.size(), 4U);
  ASSERT_EQ(out.size(), 4U);
  dev.code[0][0] = dev.code[0][1] = 30000;
  for (int k = 0; k < 10; ++k) {
    const unsigned before = dev.insnlist_calls;
    EXPECT_TRUE(b->read_inputs(in).ok());
    EXPECT_EQ(dev.insnlist_calls, before + 1);
    ASSERT_NE(dev.last_list, nullptr);
    EXPECT_EQ(dev.last_list->n_insns, 3U);  // INSN_READ AI 0, INSN_READ AI 1, INSN_BITS DIO
    EXPECT_TRUE(b->write_outputs(out).ok());
    EXPECT_EQ(dev.insnlist_calls, before + 2);
    EXPECT_EQ(dev.last_list->n_insns, 3U);  // INSN_WRITE AO 0, INSN_WRITE AO 1, INSN_BITS DIO
  }
  EXPECT_EQ(dev.insnlist_calls, 20U);
  const ComediCounters c = b->counters();
  EXPECT_EQ(c.reads, 10U);
  EXPECT_EQ(c.writes, 10U);
  EXPECT_EQ(c.read_errors, 0U);
  EXPECT_EQ(c.last_read_result, 3);
}

TEST_F(ComediCycle, ReadListHasOneInsnReadPerAnalogInputWithItsChanspec) {
  hal::Options o = rig();
  o.set("channels[1].range", "2");      // AI 1 on +-1 V
  o.set("channels[1].aref", "common");  // NRSE
  auto b = fake_backend(o);
  b->open();
  std::vector<hal::Sample> in(b->inputs().size());
  (void)b->read_inputs(in);
  const comedi_insnlist& l = *dev.last_list;
  ASSERT_EQ(l.n_insns, 3U);
  const comedi_insn& ai0 = l.insns[0];
  EXPECT_EQ(ai0.insn, static_cast<unsigned>(INSN_READ));
  EXPECT_EQ(ai0.n, 1U);
  EXPECT_EQ(ai0.subdev, 0U);
  EXPECT_EQ(CR_CHAN(ai0.chanspec), 0U);
  EXPECT_EQ(CR_RANGE(ai0.chanspec), 0U);
  EXPECT_EQ(CR_AREF(ai0.chanspec), static_cast<unsigned>(AREF_DIFF));
  const comedi_insn& ai1 = l.insns[1];
  EXPECT_EQ(ai1.insn, static_cast<unsigned>(INSN_READ));
  EXPECT_EQ(CR_CHAN(ai1.chanspec), 1U);
  EXPECT_EQ(CR_RANGE(ai1.chanspec), 2U);
  EXPECT_EQ(CR_AREF(ai1.chanspec), static_cast<unsigned>(AREF_COMMON));
  const comedi_insn& bits = l.insns[2];  // both interlocks in one INSN_BITS
  EXPECT_EQ(bits.insn, static_cast<unsigned>(INSN_BITS));
  EXPECT_EQ(bits.n, 2U);
  EXPECT_EQ(bits.subdev, 2U);
  EXPECT_EQ(CR_CHAN(bits.chanspec), 0U);
  EXPECT_EQ(bits.data[0], 0U);  // a read writes no line
}

TEST_F(ComediCycle, WriteListHasOneInsnWritePerAnalogOutputAndOneMaskedInsnBits) {
  auto b = fake_backend(rig());
  b->open();
  const std::vector<double> out = {1.0, -1.0, 1.0, 0.0};
  ASSERT_TRUE(b->write_outputs(out).ok());
  const comedi_insnlist& l = *dev.last_list;
  ASSERT_EQ(l.n_insns, 3U);
  for (unsigned i = 0; i < 2; ++i) {
    EXPECT_EQ(l.insns[i].insn, static_cast<unsigned>(INSN_WRITE));
    EXPECT_EQ(l.insns[i].n, 1U);
    EXPECT_EQ(l.insns[i].subdev, 1U);
    EXPECT_EQ(CR_CHAN(l.insns[i].chanspec), i);
    EXPECT_EQ(CR_RANGE(l.insns[i].chanspec), 0U);
    EXPECT_EQ(CR_AREF(l.insns[i].chanspec), static_cast<unsigned>(AREF_GROUND));
  }
  EXPECT_EQ(l.insns[2].insn, static_cast<unsigned>(INSN_BITS));
  EXPECT_EQ(l.insns[2].subdev, 2U);
  EXPECT_EQ(l.insns[2].data[0], (1U << 4) | (1U << 5));  // only the enable lines are written
}

TEST_F(ComediCycle, KnownCodesConvertByComedisLinearMapWithEveryConverter) {
  // No calibration file: auto and hard take hardcal, none the range map. Both are linear for
  // these codes, so the conversion chosen is checked too: a silent fallback would pass otherwise.
  const std::vector<std::pair<const char*, Conversion>> modes = {
      {"auto", Conversion::kHardcal}, {"hard", Conversion::kHardcal}, {"none", Conversion::kRange}};
  for (const auto& [mode, conversion] : modes) {
    SCOPED_TRACE(mode);
    hal::Options o = daqtest::stage_options();
    o.set("calibration", mode);
    auto b = fake_backend(o);
    b->open();
    ASSERT_EQ(b->channel_reports()[0].conversion, conversion);
    ASSERT_EQ(b->channel_reports()[1].conversion, conversion);
    std::vector<hal::Sample> in(2);
    for (const lsampl_t code : {1U, 16384U, 32768U, 49151U, 65534U}) {
      dev.code[0][0] = code;
      dev.code[0][1] = 65535 - code;
      ASSERT_TRUE(b->read_inputs(in).ok());
      EXPECT_EQ(in[0].status, SampleStatus::kOk);
      EXPECT_NEAR(in[0].value, kM_per_V * to_phys_16bit_10v(code), 1e-15);  // 1e-10 V
      EXPECT_NEAR(in[1].value, kM_per_V * to_phys_16bit_10v(65535 - code), 1e-15);
    }
    dev.code[0][0] = 49151;  // 3/4 of full scale: +4.99992 V = 24.9996 um
    ASSERT_TRUE(b->read_inputs(in).ok());
    EXPECT_NEAR(in[0].value, 24.9996e-6, 0.0001e-6);
  }
}

TEST_F(ComediCycle, TheRangeIndexSelectsTheRange) {
  hal::Options o;
  add_channel(o, 0,
              {{"name", "v"},
               {"direction", "analog-in"},
               {"subdevice", "0"},
               {"channel", "3"},
               {"range", "1"}});
  auto b = fake_backend(o);
  b->open();
  dev.code[0][3] = 16384;
  std::vector<hal::Sample> in(1);
  ASSERT_TRUE(b->read_inputs(in).ok());
  EXPECT_NEAR(in[0].value, -5.0 + 10.0 * 16384.0 / 65535.0, 1e-12);  // +-5 V range
  EXPECT_EQ(b->channel_reports()[0].range.max, 5.0);
}

TEST_F(ComediCycle, RailCodesAreOutOfRangeAndNeverANumber) {
  auto b = fake_backend(daqtest::stage_options());
  b->open();
  std::vector<hal::Sample> in(2);
  dev.code[0][0] = 0;                    // below -10 V, or at it: the ADC cannot tell
  dev.code[0][1] = 65535;                // maxdata
  EXPECT_TRUE(b->read_inputs(in).ok());  // the device worked; the signal is off scale
  EXPECT_EQ(in[0].status, SampleStatus::kOutOfRange);
  EXPECT_EQ(in[1].status, SampleStatus::kOutOfRange);
  EXPECT_TRUE(std::isnan(in[0].value));
  EXPECT_TRUE(std::isnan(in[1].value));
  dev.code[0][0] = 1;  // one code inside: a measurement
  dev.code[0][1] = 65534;
  ASSERT_TRUE(b->read_inputs(in).ok());
  EXPECT_EQ(in[0].status, SampleStatus::kOk);
  EXPECT_EQ(in[1].status, SampleStatus::kOk);
}

TEST_F(ComediCycle, ValuesOutsideTheValidSiRangeAreOutOfRangeWithTheirValue) {
  hal::Options o = daqtest::stage_options();
  o.set("channels[0].min", "-25e-6");
  o.set("channels[0].max", "25e-6");
  auto b = fake_backend(o);
  b->open();
  std::vector<hal::Sample> in(2);
  dev.code[0][0] = 60000;  // 8.31 V = 41.6 um
  dev.code[0][1] = 32768;
  ASSERT_TRUE(b->read_inputs(in).ok());
  EXPECT_EQ(in[0].status, SampleStatus::kOutOfRange);
  EXPECT_NEAR(in[0].value, kM_per_V * to_phys_16bit_10v(60000), 1e-15);
  EXPECT_EQ(in[1].status, SampleStatus::kOk);
}

TEST_F(ComediCycle, AShortReadFaultsTheChannelsNotReadAndTheNextCycleRecovers) {
  auto b = fake_backend(rig());
  b->open();
  std::vector<hal::Sample> in(b->inputs().size());
  dev.code[0][0] = dev.code[0][1] = 40000;
  dev.lines[2] = 0b1;
  dev.override_call(0, 1);  // only AI 0 completes
  const hal::CycleStatus st = b->read_inputs(in);
  EXPECT_EQ(st.error, BackendError::kIoError);  // the loop trips on it
  EXPECT_EQ(in[0].status, SampleStatus::kOk);
  EXPECT_NEAR(in[0].value, kM_per_V * to_phys_16bit_10v(40000), 1e-15);
  EXPECT_EQ(in[1].status, SampleStatus::kFault);
  EXPECT_TRUE(std::isnan(in[1].value));
  EXPECT_EQ(in[2].status, SampleStatus::kFault);  // the digital block was not read either
  EXPECT_EQ(in[3].status, SampleStatus::kFault);
  EXPECT_EQ(b->counters().read_errors, 1U);
  EXPECT_EQ(b->counters().last_read_result, 1);

  const hal::CycleStatus next = b->read_inputs(in);
  EXPECT_TRUE(next.ok());
  for (const hal::Sample& s : in) EXPECT_EQ(s.status, SampleStatus::kOk);
  EXPECT_EQ(in[2].value, 1.0);
  EXPECT_EQ(b->counters().read_errors, 1U);
}

TEST_F(ComediCycle, AFailedInsnlistFaultsEveryInput) {
  auto b = fake_backend(rig());
  b->open();
  std::vector<hal::Sample> in(b->inputs().size());
  dev.override_call(0, -1);
  EXPECT_EQ(b->read_inputs(in).error, BackendError::kIoError);
  for (const hal::Sample& s : in) {
    EXPECT_EQ(s.status, SampleStatus::kFault);
    EXPECT_TRUE(std::isnan(s.value));
  }
  EXPECT_EQ(b->counters().last_read_result, -1);
}

TEST_F(ComediCycle, AShortWriteIsAnIoError) {
  auto b = fake_backend(rig());
  b->open();
  const std::vector<double> out = {2.5, 2.5, 1.0, 1.0};
  dev.override_call(0, 2);  // the INSN_BITS did not complete
  EXPECT_EQ(b->write_outputs(out).error, BackendError::kIoError);
  EXPECT_EQ(dev.code[1][0], 40959U);  // the analog writes before it did
  EXPECT_EQ(dev.lines[2], 0U);
  EXPECT_EQ(b->counters().write_errors, 1U);
  EXPECT_TRUE(b->write_outputs(out).ok());
  EXPECT_EQ(dev.lines[2], (1U << 4) | (1U << 5));
}

TEST_F(ComediCycle, OutputsConvertByComedisLinearMap) {
  auto b = fake_backend(daqtest::stage_options());
  b->open();
  for (const double v : {-5.0, -2.5, 0.0, 1.0, 2.5, 5.0}) {
    ASSERT_TRUE(b->write_outputs(std::vector<double>{v, -v}).ok());
    EXPECT_EQ(dev.code[1][0], static_cast<lsampl_t>(std::floor((v + 10.0) / 20.0 * 65535.0 + 0.5)))
        << v;
    EXPECT_EQ(dev.code[1][1], static_cast<lsampl_t>(std::floor((-v + 10.0) / 20.0 * 65535.0 + 0.5)))
        << v;
  }
  ASSERT_TRUE(b->write_outputs(std::vector<double>{2.5, 0.0}).ok());
  EXPECT_EQ(dev.code[1][0], 40959U);  // 12.5 / 20 * 65535 = 40959.375
}

TEST_F(ComediCycle, OutputsGoThroughTheChannelsSiScaling) {
  hal::Options o;
  add_channel(o, 0,
              {{"name", "coil.current"},
               {"direction", "analog-out"},
               {"subdevice", "1"},
               {"channel", "0"},
               {"unit", "A"},
               {"scale", "0.1"},
               {"min", "-0.5"},
               {"max", "0.5"}});
  auto b = fake_backend(o);  // a 0.1 A/V transconductance amplifier
  b->open();
  ASSERT_TRUE(b->write_outputs(std::vector<double>{0.25}).ok());  // 2.5 V
  EXPECT_EQ(dev.code[1][0], 40959U);
}

TEST_F(ComediCycle, OutputsAreClampedToTheChannelRangeAndCounted) {
  auto b = fake_backend(daqtest::stage_options());  // AO limited to +-5 V
  b->open();
  const hal::CycleStatus st = b->write_outputs(std::vector<double>{7.0, -9.0});
  EXPECT_TRUE(st.ok());
  EXPECT_EQ(st.outputs_clamped, 2U);
  EXPECT_EQ(dev.code[1][0], 49151U);  // +5 V: 15 / 20 * 65535 = 49151.25
  EXPECT_EQ(dev.code[1][1], 16384U);  // -5 V: 5 / 20 * 65535 = 16383.75
}

TEST_F(ComediCycle, OutputsBeyondTheDeviceRangeAreClampedToItsRail) {
  hal::Options o;
  add_channel(o, 0,
              {{"name", "u"}, {"direction", "analog-out"}, {"subdevice", "1"}, {"channel", "0"}});
  const std::vector<std::pair<const char*, Conversion>> modes = {{"auto", Conversion::kHardcal},
                                                                 {"none", Conversion::kRange}};
  for (const auto& [mode, conversion] : modes) {
    SCOPED_TRACE(mode);
    o.set("calibration", mode);
    auto b = fake_backend(o);  // no SI limits: the +-10 V of the DAC are the limit
    b->open();
    ASSERT_EQ(b->channel_reports()[0].conversion, conversion);
    hal::CycleStatus st = b->write_outputs(std::vector<double>{12.0});
    EXPECT_EQ(st.outputs_clamped, 1U);
    EXPECT_EQ(dev.code[1][0], 65535U);
    st = b->write_outputs(std::vector<double>{-1e9});
    EXPECT_EQ(st.outputs_clamped, 1U);
    EXPECT_EQ(dev.code[1][0], 0U);
  }
}

TEST_F(ComediCycle, NonFiniteOutputsAreRejectedAndTheLineKeepsItsCode) {
  auto b = fake_backend(daqtest::stage_options());
  b->open();
  // Before any accepted value the line holds 0 V: 10 / 20 * 65535 = 32767.5, rounded to even.
  hal::CycleStatus st = b->write_outputs(std::vector<double>{NAN, 0.0});
  EXPECT_EQ(st.outputs_rejected, 1U);
  EXPECT_EQ(dev.code[1][0], 32768U);
  ASSERT_TRUE(b->write_outputs(std::vector<double>{2.5, 0.0}).ok());
  st = b->write_outputs(std::vector<double>{INFINITY, 0.0});
  EXPECT_EQ(st.outputs_rejected, 1U);
  EXPECT_EQ(st.outputs_clamped, 0U);
  EXPECT_EQ(dev.code[1][0], 40959U);  // still 2.5 V
}

TEST_F(ComediCycle, SoftcalPolynomialsConvertBothWays) {
  // What comedi_soft_calibrate might write for this board: a small gain and offset error and a
  // bow on AI, an offset on AO 0.
  comedi_polynomial_t to{};
  to.order = 2;
  to.expansion_origin = 32767.5;
  to.coefficients[0] = 0.001;
  to.coefficients[1] = 20.02 / 65535.0;
  to.coefficients[2] = 1e-11;
  comedi_polynomial_t from{};
  from.order = 1;
  from.expansion_origin = 0.0;
  from.coefficients[0] = 32770.5;
  from.coefficients[1] = 65535.0 / 20.0;
  daqtest::FakeCalibration cal;
  cal.add(0, {}, {0}, &to, nullptr);
  cal.add(1, {}, {0}, nullptr, &from);
  dev.calibration = cal.calibration();
  auto b = fake_backend(daqtest::stage_options());
  b->open();
  ASSERT_EQ(b->channel_reports()[0].conversion, Conversion::kSoftcal);
  ASSERT_EQ(b->channel_reports()[2].conversion, Conversion::kSoftcal);
  std::vector<hal::Sample> in(2);
  dev.code[0][0] = 49151;
  dev.code[0][1] = 0;  // a rail is a rail whatever the polynomial says
  ASSERT_TRUE(b->read_inputs(in).ok());
  const double d = 49151.0 - 32767.5;
  EXPECT_NEAR(in[0].value, kM_per_V * (0.001 + 20.02 / 65535.0 * d + 1e-11 * d * d), 1e-15);
  EXPECT_EQ(in[1].status, SampleStatus::kOutOfRange);
  ASSERT_TRUE(b->write_outputs(std::vector<double>{2.5, 0.0}).ok());
  EXPECT_EQ(dev.code[1][0], 40962U);  // nearbyint(32770.5 + 3276.75 * 2.5) = nearbyint(40962.375)
}

TEST_F(ComediCycle, SoftcalOutputBeyondTheCalibratedDacsReachIsClampedToMaxdata) {
  comedi_polynomial_t from{};  // +3 codes of offset: +10 V would need code 65538
  from.order = 1;
  from.coefficients[0] = 32770.5;
  from.coefficients[1] = 65535.0 / 20.0;
  daqtest::FakeCalibration cal;
  cal.add(1, {}, {}, nullptr, &from);
  dev.calibration = cal.calibration();
  hal::Options o;
  add_channel(o, 0,
              {{"name", "u"}, {"direction", "analog-out"}, {"subdevice", "1"}, {"channel", "0"}});
  auto b = fake_backend(o);
  b->open();
  ASSERT_EQ(b->channel_reports()[0].conversion, Conversion::kSoftcal);
  hal::CycleStatus st = b->write_outputs(std::vector<double>{10.0});
  EXPECT_EQ(st.outputs_clamped, 1U);
  EXPECT_EQ(dev.code[1][0], 65535U);
  st = b->write_outputs(std::vector<double>{-10.0});
  EXPECT_EQ(st.outputs_clamped, 0U);
  EXPECT_EQ(dev.code[1][0], 3U);  // 32770.5 - 32767.5
}

TEST_F(ComediCycle, DigitalInputsReadTheirLines) {
  auto b = fake_backend(rig());
  b->open();
  std::vector<hal::Sample> in(b->inputs().size());
  dev.lines[2] = 0b101;  // line 0 (door) and line 2 (estop) high
  ASSERT_TRUE(b->read_inputs(in).ok());
  EXPECT_EQ(in[2].value, 1.0);
  EXPECT_EQ(in[3].value, 1.0);
  EXPECT_EQ(in[2].status, SampleStatus::kOk);
  dev.lines[2] = 0b001;
  ASSERT_TRUE(b->read_inputs(in).ok());
  EXPECT_EQ(in[2].value, 1.0);
  EXPECT_EQ(in[3].value, 0.0);
}

TEST_F(ComediCycle, DigitalOutputsWriteTheirLinesAndLeaveTheOthers) {
  auto b = fake_backend(rig());
  b->open();
  dev.lines[2] = 0b101;  // the inputs' lines, driven from outside
  ASSERT_TRUE(b->write_outputs(std::vector<double>{0.0, 0.0, 1.0, 0.0}).ok());
  EXPECT_EQ(dev.lines[2], 0b101U | (1U << 4));
  ASSERT_TRUE(b->write_outputs(std::vector<double>{0.0, 0.0, 0.2, 0.7}).ok());  // >= 0.5 is 1
  EXPECT_EQ(dev.lines[2], 0b101U | (1U << 5));
  hal::CycleStatus st = b->write_outputs(std::vector<double>{0.0, 0.0, NAN, 3.0});
  EXPECT_EQ(st.outputs_rejected, 1U);  // line 4 keeps 0
  EXPECT_EQ(st.outputs_clamped, 1U);   // 3 is not a bit: 1
  EXPECT_EQ(dev.lines[2], 0b101U | (1U << 5));
}

TEST_F(ComediCycle, DigitalLinesAbove31AreReadThroughTheirOwnBlock) {
  dev.subdevices.push_back(
      {COMEDI_SUBD_DIO, SDF_READABLE | SDF_WRITABLE, 48, 1, {daqtest::volts(0, 5)}});
  hal::Options o;
  add_channel(o, 0,
              {{"name", "low"}, {"direction", "digital-in"}, {"subdevice", "6"}, {"channel", "3"}});
  add_channel(
      o, 1, {{"name", "high"}, {"direction", "digital-in"}, {"subdevice", "6"}, {"channel", "40"}});
  auto b = fake_backend(o);
  b->open();
  std::vector<hal::Sample> in(2);
  dev.lines[6] = std::uint64_t{1} << 40;
  ASSERT_TRUE(b->read_inputs(in).ok());
  ASSERT_EQ(dev.last_list->n_insns, 2U);
  EXPECT_EQ(CR_CHAN(dev.last_list->insns[0].chanspec), 0U);
  EXPECT_EQ(CR_CHAN(dev.last_list->insns[1].chanspec), 32U);  // base channel of lines 32..63
  EXPECT_EQ(in[0].value, 0.0);
  EXPECT_EQ(in[1].value, 1.0);
}

TEST_F(ComediCycle, ADirectionWithoutChannelsMakesNoCall) {
  hal::Options o;
  add_channel(o, 0,
              {{"name", "v"}, {"direction", "analog-in"}, {"subdevice", "0"}, {"channel", "0"}});
  auto b = fake_backend(o);
  b->open();
  EXPECT_TRUE(b->write_outputs({}).ok());
  EXPECT_EQ(dev.insnlist_calls, 0U);
}

TEST_F(ComediCycle, SpansOfTheWrongSizeAreRejectedWithoutACall) {
  auto b = fake_backend(daqtest::stage_options());
  b->open();
  std::vector<hal::Sample> in(3);
  EXPECT_EQ(b->read_inputs(in).error, BackendError::kSizeMismatch);
  EXPECT_EQ(b->write_outputs(std::vector<double>{0.0}).error, BackendError::kSizeMismatch);
  EXPECT_EQ(dev.insnlist_calls, 0U);
}

}  // namespace
}  // namespace nanoloop::drivers::daq
