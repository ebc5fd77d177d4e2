// libFuzzer target: the socketcan configuration, from the flat options a YAML config flattens
// to. Input: text, one "key=value" per line. Every input must either be rejected with
// std::invalid_argument (hal::OptionError is one, naming the key) or give a backend whose frame
// map works: a constructed backend (never opened) runs its decoder on a record for each id it
// listens to and packs its outputs. Any other exception, a crash or a sanitizer report is a bug.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "nanoloop/drivers/can/frame_codec.hpp"
#include "nanoloop/drivers/can/socketcan_backend.hpp"

namespace {

using namespace nanoloop;
using namespace nanoloop::drivers::can;

hal::Options parse(const std::uint8_t* data, std::size_t size) {
  hal::Options o;
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::size_t pos = 0;
  while (pos <= text.size()) {
    std::size_t end = text.find('\n', pos);
    if (end == std::string::npos) end = text.size();
    const std::string line = text.substr(pos, end - pos);
    const std::size_t eq = line.find('=');
    if (eq != std::string::npos) o.set(line.substr(0, eq), line.substr(eq + 1));
    pos = end + 1;
  }
  return o;
}

void exercise(SocketCanBackend& b) {
  FrameCodec codec(b.config());  // the same map, driven directly (the backend is not opened)
  std::vector<hal::Sample> samples(codec.inputs().size());
  std::int64_t t = 0;
  for (const std::uint32_t key : codec.receive_ids()) {
    alignas(8) std::uint8_t rec[kFdRecord] = {};
    std::memcpy(rec, &key, 4);
    rec[4] = b.config().fd ? 64 : 8;
    for (std::size_t k = 8; k < sizeof rec; ++k) rec[k] = static_cast<std::uint8_t>(k * 37 + key);
    (void)codec.on_record({rec, b.config().fd ? kFdRecord : kClassicRecord}, t += 1000);
  }
  codec.evaluate(t, samples);
  std::vector<double> values(codec.outputs().size(), 1.0);
  hal::CycleStatus st;
  codec.pack(values, st);
  std::vector<const TxRecord*> due(codec.max_due());
  (void)codec.collect_due(0, due);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const hal::Options options = parse(data, size);
  SocketSeam seam;
  seam.open_socket = [](const std::string&) -> int { return -1; };
  try {
    SocketCanBackend b(socketcan_config_from_options(options), 1e-3, seam);
    exercise(b);
  } catch (const std::invalid_argument&) {
    // rejected with a message: fine
  }
  return 0;
}
