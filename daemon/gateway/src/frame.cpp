#include "nanoloop/daemon/gateway/frame.hpp"

#include <bit>
#include <cstring>

namespace nanoloop::daemon::gateway {

namespace {

static_assert(std::endian::native == std::endian::little,
              "the frame is little-endian, written with memcpy on a little-endian host");

template <class T>
void put(std::string& out, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out.append(b, sizeof(T));
}

}  // namespace

void append_record(std::string& body, std::uint64_t seq, double t_s, std::uint64_t due_ns,
                   const FrameAxis* axes, std::size_t n_axes) {
  put(body, seq);
  put(body, t_s);
  put(body, due_ns);
  for (std::size_t a = 0; a < n_axes; ++a) {
    const FrameAxis& v = axes[a];
    put(body, v.reference);
    put(body, v.measurement);
    put(body, v.error);
    put(body, v.output);
    put(body, v.excitation);
    put(body, v.state);
    put(body, static_cast<std::uint8_t>(v.excitation_active ? 1 : 0));
    body.append(6, '\0');
  }
}

void append_envelopes(std::string& body, const FrameEnvelope* env, std::size_t n_axes) {
  for (std::size_t a = 0; a < n_axes; ++a) {
    for (const double v : env[a].lo) put(body, v);
    for (const double v : env[a].hi) put(body, v);
  }
}

std::string make_frame(const FrameHeader& h, const std::string& body) {
  std::string out;
  out.reserve(kFrameHeaderBytes + body.size());
  put(out, kFrameMagic);
  put(out, h.version);
  put(out, h.n_axes);
  put(out, h.n_samples);
  put(out, h.decimate);
  put(out, h.frames_dropped);
  put(out, h.samples_lost);
  out += body;
  return out;
}

}  // namespace nanoloop::daemon::gateway
