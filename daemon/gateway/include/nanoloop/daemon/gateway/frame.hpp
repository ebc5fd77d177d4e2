#pragma once
// The binary telemetry frame of /ws/telemetry (README "Dashboard and HTTP API"), little-endian:
//   header (32 bytes): u32 magic "NLTF" (0x4E4C5446), u16 version 1, u16 n_axes, u32 n_samples,
//                      u32 decimate, u64 frames_dropped (this connection, total),
//                      u64 samples_lost (sequence gaps the gateway saw, total)
//   n_samples records: u64 seq, f64 t, u64 due_ns, then per axis 48 bytes: f64 reference,
//                      measurement, error, output, excitation; u8 state, u8 excitation_active,
//                      6 bytes of padding.
// Version 2 (?envelope=1): each record is followed by, per axis, 8 f64: the minimum of reference,
//   measurement, error, output, then their maximum, over the samples the record stands for (the
//   decimate full-rate samples up to and including it), so a spike shorter than the
//   decimation still shows. Same header (version 2).
// No Boost, no DDS here: the encoder is tested alone (tests/unit/gateway).

#include <cstddef>
#include <cstdint>
#include <string>

namespace nanoloop::daemon::gateway {

inline constexpr std::uint32_t kFrameMagic = 0x4E4C5446;  // "NLTF"
inline constexpr std::uint16_t kFrameVersion = 1;
inline constexpr std::size_t kFrameHeaderBytes = 32;
inline constexpr std::size_t kRecordHeadBytes = 24;
inline constexpr std::size_t kAxisBytes = 48;
inline constexpr std::uint16_t kFrameVersionEnvelope = 2;
inline constexpr std::size_t kEnvelopeBytes = 64;  ///< per axis in version 2

struct FrameAxis {
  double reference = 0.0, measurement = 0.0, error = 0.0, output = 0.0, excitation = 0.0;
  std::uint8_t state = 0;
  bool excitation_active = false;
};

/// Appends one record (seq, t, due_ns, n_axes axes) to body.
void append_record(std::string& body, std::uint64_t seq, double t_s, std::uint64_t due_ns,
                   const FrameAxis* axes, std::size_t n_axes);

/// min (lo) and max (hi) of reference, measurement, error, output, in that order.
struct FrameEnvelope {
  double lo[4] = {0, 0, 0, 0};
  double hi[4] = {0, 0, 0, 0};
};

/// Appends the version-2 envelopes of one record (n_axes of them) after append_record().
void append_envelopes(std::string& body, const FrameEnvelope* env, std::size_t n_axes);

struct FrameHeader {
  std::uint16_t n_axes = 0;
  std::uint32_t n_samples = 0;
  std::uint32_t decimate = 1;
  std::uint64_t frames_dropped = 0;
  std::uint64_t samples_lost = 0;
  std::uint16_t version = kFrameVersion;  ///< kFrameVersionEnvelope: records carry envelopes
};

/// The header followed by body (n_samples records of n_axes axes).
[[nodiscard]] std::string make_frame(const FrameHeader& h, const std::string& body);

/// Record size for n_axes.
[[nodiscard]] constexpr std::size_t record_bytes(std::size_t n_axes) noexcept {
  return kRecordHeadBytes + kAxisBytes * n_axes;
}
/// Record size for n_axes in version 2.
[[nodiscard]] constexpr std::size_t record_bytes_envelope(std::size_t n_axes) noexcept {
  return kRecordHeadBytes + (kAxisBytes + kEnvelopeBytes) * n_axes;
}

}  // namespace nanoloop::daemon::gateway
