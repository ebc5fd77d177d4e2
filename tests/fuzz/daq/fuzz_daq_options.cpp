// libFuzzer target: the comedi backend's configuration, from text to a running cycle.
//
// The input is read as lines of `key = value` (the flat form a config loader hands a backend;
// '#' starts a comment line, a line without '=' is a key with an empty value) and goes through
//   comedi_config_from_options   -> only hal::OptionError may come out, naming a key
//   ComediBackend::open()        on the scripted PCI-6221 of fake_comedi.hpp (with or without a
//                                calibration file, chosen from the input) -> only a
//                                std::runtime_error "comedi: ..." may come out
//   4 cycles of read_inputs / write_outputs with codes and values taken from the input
// and every invariant the backend promises is checked on the way (abort() on a violation, which
// libFuzzer reports like a crash). Sanitizers (address, undefined) watch everything else.
//
// The same entry point replays the corpus in the normal test suite (replay_corpus.cpp).

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <set>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "fake_comedi.hpp"
#include "nanoloop/drivers/daq/comedi_backend.hpp"
#include "nanoloop/drivers/daq/comedi_config.hpp"
#include "nanoloop/hal/options.hpp"

namespace {

using namespace nanoloop;
using drivers::daq::ComediBackend;
using drivers::daq::ComediConfig;

[[noreturn]] void violated(const char* what, const std::string& detail = "") {
  std::fprintf(stderr, "fuzz_daq_options: invariant violated: %s %s\n", what, detail.c_str());
  std::abort();
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t' || s.front() == '\r'))
    s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r'))
    s.remove_suffix(1);
  return s;
}

hal::Options parse_text(std::string_view text) {
  hal::Options o;
  while (!text.empty()) {
    const std::size_t nl = text.find('\n');
    const std::string_view line = trim(text.substr(0, nl));
    text = nl == std::string_view::npos ? std::string_view() : text.substr(nl + 1);
    if (line.empty() || line.front() == '#') continue;
    const std::size_t eq = line.find('=');
    const std::string_view key = trim(line.substr(0, eq));
    const std::string_view value =
        eq == std::string_view::npos ? std::string_view() : trim(line.substr(eq + 1));
    o.set(std::string(key), std::string(value));
  }
  return o;
}

void check_config(const ComediConfig& c) {
  if (c.channels.empty()) violated("a config without channels was accepted");
  if (c.device.empty()) violated("an empty device was accepted");
  std::set<std::string> names;
  for (const auto& ch : c.channels) {
    if (ch.name.empty()) violated("an empty channel name was accepted");
    if (!names.insert(ch.name).second) violated("a duplicate name was accepted", ch.name);
    if (!(ch.min < ch.max)) violated("min < max does not hold", ch.name);
    if (!(ch.scale != 0.0) || !std::isfinite(ch.scale) || !std::isfinite(ch.offset))
      violated("an unusable scaling was accepted", ch.name);
    if (!drivers::daq::is_analog(ch.kind) && (ch.min != 0.0 || ch.max != 1.0))
      violated("a digital channel is not [0, 1]", ch.name);
    if (ch.channel > 0xffff || ch.range > 0xff) violated("chanspec overflow", ch.name);
  }
}

double value_from(std::uint8_t b) {
  static constexpr double values[] = {0.0,    0.5, 1.0,      -1.0,      2.5,  -5.0, 7.0,   1e300,
                                      -1e300, NAN, INFINITY, -INFINITY, 1e-6, 10.0, -10.0, 0.49};
  return values[b % (sizeof(values) / sizeof(values[0]))];
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size > 1 << 16) return 0;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const hal::Options options = parse_text(text);

  ComediConfig config;
  try {
    config = drivers::daq::comedi_config_from_options(options);
  } catch (const hal::OptionError& e) {
    // Every rejection names its key: what() is "<key>: <problem>" (as a C string, so a key with
    // a NUL in it ends what() there).
    const std::string_view what(e.what());
    const std::size_t nul = e.key().find('\0');
    const bool names_key = nul == std::string::npos
                               ? what.substr(0, e.key().size() + 2) == e.key() + ": "
                               : what == std::string_view(e.key()).substr(0, nul);
    if (!names_key) violated("an OptionError does not start with its key", e.what());
    return 0;
  }
  check_config(config);

  // The scripted board, with the extra 48-line DIO of the tests (blocks above line 31).
  drivers::daq::daqtest::FakeDevice dev = drivers::daq::daqtest::pci6221();
  dev.subdevices.push_back(
      {COMEDI_SUBD_DIO, SDF_READABLE | SDF_WRITABLE, 48, 1, {drivers::daq::daqtest::volts(0, 5)}});
  comedi_polynomial_t to{};
  to.order = 2;
  to.expansion_origin = 32767.5;
  to.coefficients[0] = 0.001;
  to.coefficients[1] = 20.0 / 65535.0;
  to.coefficients[2] = 1e-11;
  comedi_polynomial_t from{};
  from.order = 1;
  from.coefficients[0] = 32770.5;
  from.coefficients[1] = 65535.0 / 20.0;
  drivers::daq::daqtest::FakeCalibration cal;
  cal.add(0, {}, {0, 1}, &to, nullptr);
  cal.add(1, {0}, {}, nullptr, &from);
  if (size % 2 == 0) dev.calibration = cal.calibration();
  if (size % 3 == 0) dev.override_call(1, 0);  // one list fails to start
  const drivers::daq::daqtest::ScopedFakeDevice scope(dev);

  const std::size_t n_channels = config.channels.size();
  ComediBackend b(std::move(config), 1.0 / 30e3, drivers::daq::daqtest::fake_calls());
  if (b.inputs().size() + b.outputs().size() != n_channels) violated("channels lost");
  try {
    b.open();
  } catch (const std::runtime_error& e) {
    if (std::string_view(e.what()).substr(0, 8) != "comedi: ")
      violated("open() threw something that is not a comedi error", e.what());
    if (b.is_open()) violated("open() threw but the backend is open");
    if (dev.opens != dev.closes) violated("a failed open() left the device open");
    return 0;
  }

  std::vector<hal::Sample> in(b.inputs().size());
  std::vector<double> out(b.outputs().size());
  std::size_t pos = 0;
  auto next_byte = [&]() -> std::uint8_t { return size == 0 ? 0 : data[pos++ % size]; };
  unsigned expected_calls = 0;
  for (int k = 0; k < 4; ++k) {
    for (unsigned c = 0; c < 16; ++c)
      dev.code[0][c] = static_cast<lsampl_t>(next_byte()) * 257U;  // 0 and 65535 included
    dev.lines[2] = next_byte();
    dev.lines[6] = std::uint64_t{next_byte()} << 32 | next_byte();
    const hal::CycleStatus r = b.read_inputs(in);
    expected_calls += in.empty() ? 0U : 1U;
    if (r.error != hal::BackendError::kNone && r.error != hal::BackendError::kIoError)
      violated("read_inputs reported an impossible error");
    for (std::size_t i = 0; i < in.size(); ++i) {
      const hal::Sample& s = in[i];
      const hal::ChannelInfo& ch = b.inputs()[i];
      if (s.status == hal::SampleStatus::kOk &&
          (!std::isfinite(s.value) || !ch.range.contains(s.value)))
        violated("an ok sample that is not a finite value in its range", ch.name);
      if (s.status == hal::SampleStatus::kStale) violated("the comedi backend reported stale");
      if (r.ok() && s.status == hal::SampleStatus::kFault && std::isfinite(s.value) &&
          ch.range.contains(s.value))
        violated("a fault without a reason", ch.name);
    }
    for (double& v : out) v = value_from(next_byte());
    const hal::CycleStatus w = b.write_outputs(out);
    expected_calls += out.empty() ? 0U : 1U;
    if (w.error != hal::BackendError::kNone && w.error != hal::BackendError::kIoError)
      violated("write_outputs reported an impossible error");
    if (std::size_t{w.outputs_clamped} + w.outputs_rejected > out.size())
      violated("more outputs clamped or rejected than there are");
  }
  if (dev.refused != 0) violated("the backend issued an instruction the kernel would refuse");
  if (dev.insnlist_calls != expected_calls)
    violated("not one insnlist call per direction and cycle", std::to_string(dev.insnlist_calls));
  b.close();
  if (dev.opens != dev.closes) violated("close() left the device open");
  return 0;
}
