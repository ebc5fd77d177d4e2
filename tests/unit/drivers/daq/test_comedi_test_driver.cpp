// Opt-in: the backend on a real comedi device, the kernel's comedi_test driver (a simulated board:
// AI 0..7 and AO 0..1, 16 bit, +-10 V; an INSN_READ of AI channel c returns what AO channel c
// last wrote). Runs only where /dev/comedi0 exists and is comedi_test, since it writes an analog
// output; everywhere else it is skipped, and the skip says why, so the test output shows what
// was not tested. To run it:
//   sudo modprobe comedi comedi_num_legacy_minors=4
//   sudo modprobe comedi_test
//   sudo comedi_config /dev/comedi0 comedi_test 1000000,1000000
//   (and make /dev/comedi0 readable and writable for the user that runs the tests)

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "daq_test_support.hpp"
#include "nanoloop/drivers/daq/comedi_backend.hpp"

namespace nanoloop::drivers::daq {
namespace {

using daqtest::add_channel;

constexpr const char* kDevice = "/dev/comedi0";

/// Empty if the device is there and is comedi_test; else why the test cannot run.
std::string why_not_comedi_test() {
  struct stat st {};
  if (::stat(kDevice, &st) != 0)
    return std::string("no ") + kDevice + " (" + std::strerror(errno) +
           "): this machine has no comedi kernel driver loaded, so the comedi backend was not "
           "run against a real device (load comedi_test to run this test; see the file's "
           "header)";
  comedi_t* d = comedi_open(kDevice);
  if (d == nullptr)
    return std::string(kDevice) + " exists but cannot be opened (" +
           comedi_strerror(comedi_errno()) + ")";
  const char* driver = comedi_get_driver_name(d);
  const std::string name = driver != nullptr ? driver : "?";
  comedi_close(d);
  if (name != "comedi_test")
    return std::string(kDevice) + " is driven by " + name +
           ", not comedi_test: this test writes AO 0 and runs only on the simulated board";
  return "";
}

TEST(ComediTestDriver, AnalogOutputLoopsBackToTheAnalogInputOnTheRealDriver) {
  if (const std::string why = why_not_comedi_test(); !why.empty()) GTEST_SKIP() << why;

  hal::Options o{{"device", kDevice}};
  add_channel(o, 0,
              {{"name", "ai0"}, {"direction", "analog-in"}, {"subdevice", "0"}, {"channel", "0"}});
  add_channel(o, 1,
              {{"name", "ao0"}, {"direction", "analog-out"}, {"subdevice", "1"}, {"channel", "0"}});
  hal::BackendRegistry r;
  add_comedi_backend(r);  // the real comedilib
  const auto b = r.create("comedi", o, {daqtest::kDt30kHz});
  b->open();
  std::vector<hal::Sample> in(1);
  const double lsb_v = 20.0 / 65535.0;
  for (const double v : {2.5, -1.25, 0.3, 7.0}) {
    for (int k = 0; k < 5; ++k) {
      ASSERT_TRUE(b->write_outputs(std::vector<double>{v}).ok());
      ASSERT_TRUE(b->read_inputs(in).ok());
    }
    EXPECT_EQ(in[0].status, hal::SampleStatus::kOk);
    EXPECT_NEAR(in[0].value, v, lsb_v) << "AO 0 = " << v << " V";  // one code of the 16-bit map
  }
  b->close();
}

}  // namespace
}  // namespace nanoloop::drivers::daq
