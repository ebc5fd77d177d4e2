// libFuzzer target: the CAN receive/send path of the socketcan backend (FrameCodec), i.e. every
// byte a bus can put in front of nanoloop. The input is a script of records:
//
//   selector byte: bits 0..1  0: a 16-byte can_frame record follows
//                             1: a 72-byte canfd_frame record follows
//                             2: one length byte n, then an n-byte record (any size, mostly bad)
//                             3: evaluate the channels now, then pack 8 bytes as an output value
//                  bits 2..7  clock advance before it, in units of 100 us
//   (a record cut short by the end of the input is zero-padded)
//
// The map covers every decoder path: classic and FD inputs, all field kinds, raw limits and SI
// ranges, heartbeats, EMCY of two nodes, an extended id, outputs with divisors and SYNC with a
// counter. Checked after every evaluate: each sample's status is a valid enum; an ok sample is
// finite and inside its channel's range; collect_due() never lists more than max_due(); the
// packed payloads stay within their frames. A violation aborts (libFuzzer reports it).
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "nanoloop/drivers/can/config.hpp"
#include "nanoloop/drivers/can/frame_codec.hpp"

namespace {

using namespace nanoloop;
using namespace nanoloop::drivers::can;

SocketCanConfig fuzz_config() {
  const hal::Options o{
      {"fd", "true"},
      {"sync.enabled", "true"},
      {"sync.counter", "9"},
      {"nodes[0].id", "5"},
      {"nodes[0].heartbeat-s", "0.01"},
      {"nodes[1].id", "6"},
      {"frames[0].pdo", "tpdo1"},
      {"frames[0].node", "5"},
      {"frames[0].deadline-s", "0.002"},
      {"frames[0].channels[0].name", "s16"},
      {"frames[0].channels[0].bits", "16"},
      {"frames[0].channels[0].signed", "true"},
      {"frames[0].channels[0].raw-min", "-0x7FFF"},
      {"frames[0].channels[0].raw-max", "0x7FFE"},
      {"frames[0].channels[0].scale", "1e-6"},
      {"frames[0].channels[1].name", "u12"},
      {"frames[0].channels[1].byte", "2"},
      {"frames[0].channels[1].bit", "3"},
      {"frames[0].channels[1].bits", "12"},
      {"frames[0].channels[1].endian", "big"},
      {"frames[0].channels[1].max", "3000"},
      {"frames[0].channels[2].name", "bit"},
      {"frames[0].channels[2].byte", "7"},
      {"frames[0].channels[2].bit", "7"},
      {"frames[0].channels[2].bits", "1"},
      {"frames[1].id", "0x190"},
      {"frames[1].direction", "input"},
      {"frames[1].fd", "true"},
      {"frames[1].length", "48"},
      {"frames[1].deadline-s", "0.005"},
      {"frames[1].node", "6"},
      {"frames[1].channels[0].name", "f32"},
      {"frames[1].channels[0].byte", "40"},
      {"frames[1].channels[0].bits", "32"},
      {"frames[1].channels[0].float", "true"},
      {"frames[1].channels[0].min", "-1e6"},
      {"frames[1].channels[0].max", "1e6"},
      {"frames[1].channels[1].name", "f64"},
      {"frames[1].channels[1].byte", "0"},
      {"frames[1].channels[1].bits", "64"},
      {"frames[1].channels[1].float", "true"},
      {"frames[1].channels[1].endian", "big"},
      {"frames[1].channels[2].name", "u64"},
      {"frames[1].channels[2].byte", "8"},
      {"frames[1].channels[2].bits", "64"},
      {"frames[1].channels[3].name", "s64"},
      {"frames[1].channels[3].byte", "16"},
      {"frames[1].channels[3].bits", "64"},
      {"frames[1].channels[3].signed", "true"},
      {"frames[1].channels[3].scale", "-3.5"},
      {"frames[2].id", "0x1ABCDE"},
      {"frames[2].extended", "true"},
      {"frames[2].direction", "input"},
      {"frames[2].deadline-s", "0.001"},
      {"frames[2].channels[0].name", "ext"},
      {"frames[2].channels[0].bits", "24"},
      {"frames[2].channels[0].signed", "true"},
      {"frames[3].pdo", "rpdo1"},
      {"frames[3].node", "5"},
      {"frames[3].channels[0].name", "out16"},
      {"frames[3].channels[0].bits", "16"},
      {"frames[3].channels[0].signed", "true"},
      {"frames[3].channels[0].scale", "1e-3"},
      {"frames[3].channels[1].name", "out5"},
      {"frames[3].channels[1].byte", "2"},
      {"frames[3].channels[1].bit", "2"},
      {"frames[3].channels[1].bits", "5"},
      {"frames[4].id", "0x300"},
      {"frames[4].direction", "output"},
      {"frames[4].fd", "true"},
      {"frames[4].divisor", "3"},
      {"frames[4].channels[0].name", "outf"},
      {"frames[4].channels[0].byte", "16"},
      {"frames[4].channels[0].bits", "32"},
      {"frames[4].channels[0].float", "true"},
      {"frames[4].channels[0].endian", "big"},
  };
  return socketcan_config_from_options(o);
}

[[noreturn]] void violated(const char* what) {
  (void)what;  // visible in the debugger / the crash's stack
  std::abort();
}

void check(FrameCodec& codec, std::vector<hal::Sample>& samples, std::int64_t now,
           std::uint64_t cycle, double out_value) {
  codec.evaluate(now, samples);
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const hal::Sample& s = samples[i];
    const auto st = static_cast<unsigned>(s.status);
    if (st > static_cast<unsigned>(hal::SampleStatus::kFault)) violated("status out of enum");
    if (s.status == hal::SampleStatus::kOk) {
      if (!std::isfinite(s.value)) violated("ok sample not finite");
      if (!codec.inputs()[i].range.contains(s.value)) violated("ok sample outside its range");
    }
  }
  std::vector<double> values(codec.outputs().size(), out_value);
  hal::CycleStatus status;
  codec.pack(values, status);
  std::vector<const TxRecord*> due(codec.max_due());
  const std::size_t n = codec.collect_due(cycle, due);
  if (n > codec.max_due()) violated("more records due than there are");
  for (std::size_t k = 0; k < n; ++k) {
    const std::span<const std::uint8_t> r = due[k]->record();
    if (r.size() != kClassicRecord && r.size() != kFdRecord) violated("odd record size");
    if (r[4] > (r.size() == kClassicRecord ? 8 : 64)) violated("payload longer than the frame");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const SocketCanConfig config = fuzz_config();
  FrameCodec codec(config);  // fresh state per input: runs are reproducible
  std::vector<hal::Sample> samples(codec.inputs().size());
  std::int64_t now = 1'000'000'000;
  std::uint64_t cycle = 0;
  std::size_t i = 0;
  while (i < size) {
    const std::uint8_t sel = data[i++];
    now += static_cast<std::int64_t>(sel >> 2) * 100'000;
    std::size_t len = 0;
    switch (sel & 3u) {
      case 0:
        len = kClassicRecord;
        break;
      case 1:
        len = kFdRecord;
        break;
      case 2:
        len = i < size ? data[i++] : 0;
        break;
      default: {
        double v = 0.0;
        std::uint8_t b[8] = {};
        for (std::size_t k = 0; k < 8 && i < size; ++k) b[k] = data[i++];
        std::memcpy(&v, b, sizeof v);  // any double: NaN, inf, huge
        check(codec, samples, now, cycle++, v);
        continue;
      }
    }
    alignas(8) std::uint8_t record[256] = {};
    const std::size_t take = std::min(len, size - i);
    std::memcpy(record, data + i, take);
    i += take;
    (void)codec.on_record({record, len}, now);
  }
  check(codec, samples, now, cycle, 0.0);
  return 0;
}
