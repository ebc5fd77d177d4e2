// The RT promise of the comedi backend: read_inputs and write_outputs never reach the heap, over
// 100000 cycles that go through every branch of the cycle: analog inputs on softcal, hardcal
// and the range map, rail codes, SI range violations, digital lines in two blocks, short and
// failed instruction lists, clamped and rejected outputs. The counter is nanoloop::alloc_counter,
// which replaces operator new/delete and the C allocator for this whole program; the scripted
// device (fake_comedi.hpp) allocates nothing on its insnlist path either.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <vector>

#include "daq_test_support.hpp"
#include "fake_comedi.hpp"
#include "nanoloop/daemon/rt/alloc_counter.hpp"
#include "nanoloop/drivers/daq/comedi_backend.hpp"

namespace nanoloop::drivers::daq {
namespace {

using daqtest::add_channel;

// Moves the analog codes along every call, through both rails.
void sweep(daqtest::FakeDevice& d) {
  for (unsigned c = 0; c < 4; ++c)
    d.code[0][c] = static_cast<lsampl_t>((d.insnlist_calls * 37U + c * 9000U) % 65536U);
  d.lines[2] ^= 0b1;
}

TEST(ComediAllocation, ReadInputsAndWriteOutputsAllocateNothingOver100000Cycles) {
  daqtest::FakeDevice dev = daqtest::pci6221();
  const daqtest::ScopedFakeDevice scope(dev);
  comedi_polynomial_t to{};  // softcal for AI range 0 only: AI 2 (range 1) falls back to hardcal
  to.order = 2;
  to.expansion_origin = 32767.5;
  to.coefficients[0] = 0.001;
  to.coefficients[1] = 20.0 / 65535.0;
  to.coefficients[2] = 1e-11;
  daqtest::FakeCalibration cal;
  cal.add(0, {}, {0}, &to, nullptr);
  dev.calibration = cal.calibration();
  dev.subdevices.push_back(
      {COMEDI_SUBD_DIO, SDF_READABLE | SDF_WRITABLE, 48, 1, {daqtest::volts(0, 5)}});
  dev.before_insnlist = &sweep;
  dev.fail_every = 997;        // now and then a failed list...
  dev.override_call(5001, 1);  // ...and a short one

  hal::Options o;
  add_channel(o, 0,
              {{"name", "stage.x.position"},
               {"direction", "analog-in"},
               {"subdevice", "0"},
               {"channel", "0"},
               {"aref", "diff"},
               {"unit", "m"},
               {"scale", "5e-6"},
               {"min", "-40e-6"},
               {"max", "50e-6"}});
  add_channel(o, 1,
              {{"name", "stage.y.position"},
               {"direction", "analog-in"},
               {"subdevice", "0"},
               {"channel", "1"}});
  add_channel(o, 2,
              {{"name", "ai2"},
               {"direction", "analog-in"},
               {"subdevice", "0"},
               {"channel", "2"},
               {"range", "1"}});
  add_channel(o, 3,
              {{"name", "ai3"},
               {"direction", "analog-in"},
               {"subdevice", "0"},
               {"channel", "3"},
               {"range", "1"}});
  add_channel(
      o, 4, {{"name", "door"}, {"direction", "digital-in"}, {"subdevice", "2"}, {"channel", "0"}});
  add_channel(
      o, 5,
      {{"name", "pfi40"}, {"direction", "digital-in"}, {"subdevice", "6"}, {"channel", "40"}});
  add_channel(o, 6,
              {{"name", "stage.x.u"},
               {"direction", "analog-out"},
               {"subdevice", "1"},
               {"channel", "0"},
               {"min", "-5"},
               {"max", "5"}});
  add_channel(
      o, 7,
      {{"name", "enable"}, {"direction", "digital-out"}, {"subdevice", "2"}, {"channel", "4"}});
  add_channel(
      o, 8,
      {{"name", "unlimited"}, {"direction", "analog-out"}, {"subdevice", "1"}, {"channel", "1"}});
  o.set("watchdog.subdevice", "2");  // the charge pump toggles on the write path too
  o.set("watchdog.channel", "7");

  ComediBackend b(comedi_config_from_options(o), daqtest::kDt30kHz, daqtest::fake_calls());
  b.open();  // design time: allocates freely
  ASSERT_EQ(b.channel_reports()[0].conversion, Conversion::kSoftcal);
  ASSERT_EQ(b.channel_reports()[2].conversion, Conversion::kHardcal);
  std::vector<hal::Sample> in(b.inputs().size());
  std::vector<double> out(b.outputs().size(), 0.0);
  ASSERT_EQ(in.size(), 6U);
  ASSERT_EQ(out.size(), 3U);

  std::uint64_t not_ok = 0;
  std::uint64_t io_errors = 0;
  std::uint64_t clamped = 0;
  std::uint64_t rejected = 0;
  daemon::rt::AllocCounts here{};
  std::uint64_t process = 0;
  {
    const std::uint64_t process_before = daemon::rt::process_allocations();
    const daemon::rt::ScopedAllocCount count;
    for (int k = 0; k < 100000; ++k) {
      const hal::CycleStatus r = b.read_inputs(in);
      io_errors += r.ok() ? 0U : 1U;
      for (const hal::Sample& s : in) not_ok += s.status != hal::SampleStatus::kOk ? 1U : 0U;
      const double t = k / 30e3;
      out[0] = (k % 1000 == 0) ? NAN : 7.0 * std::sin(2.0 * 3.14159 * 50.0 * t);  // > 5 V at peaks
      out[1] = k % 2;
      out[2] = 12.0 * std::cos(2.0 * 3.14159 * 20.0 * t);  // beyond the DAC's +-10 V
      const hal::CycleStatus w = b.write_outputs(out);
      io_errors += w.ok() ? 0U : 1U;
      clamped += w.outputs_clamped;
      rejected += w.outputs_rejected;
    }
    here = count.counts();
    process = daemon::rt::process_allocations() - process_before;
  }
  EXPECT_EQ(here.allocations, 0U);  // operator new and malloc/calloc/realloc/aligned forms
  EXPECT_EQ(process, 0U);
  // The branches were live while counting.
  EXPECT_EQ(dev.insnlist_calls, 200000U);
  EXPECT_GT(not_ok, 1000U);
  EXPECT_GT(io_errors, 100U);
  EXPECT_GT(clamped, 1000U);
  EXPECT_EQ(rejected, 100U);
}

}  // namespace
}  // namespace nanoloop::drivers::daq
