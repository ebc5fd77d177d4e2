#pragma once
// Where one value sits in a CAN payload, and the bit-exact conversion between payload bytes and
// the field's raw code. Pure functions, noexcept, no allocation: the frame decoder and encoder
// of the RT path, and the tests, use exactly these.
//
// A field is a *container* of whole bytes starting at `byte`, read as one unsigned integer in the
// field's byte order, of which the field takes `bits` bits starting at bit `bit` (0 = the
// container's least significant bit):
//
//   container bytes n = ceil((bit + bits) / 8)                   (at most 8)
//   little endian:  C = sum_i payload[byte + i] << 8 i           (Intel order, CANopen's order)
//   big endian:     C = sum_i payload[byte + i] << 8 (n - 1 - i) (Motorola / network order)
//   code = (C >> bit) & (2^bits - 1), sign-extended from bit `bits - 1` for a signed field
//
// Byte-aligned fields (bit = 0, bits = 8, 16, ..., 64) are the CANopen PDO case (CiA 301 maps
// objects of 8/16/24/32/40/48/56/64 bits, little endian). A sub-byte field (a status bit, a 12-bit
// ADC code) is the same rule with a shift: little endian it is the DBC "Intel" layout with start
// bit 8 byte + bit; big endian the field's least significant bit is bit `bit` of the container's
// last byte. A float field is IEEE 754 binary32 (bits = 32) or binary64 (bits = 64), bit = 0, in
// the field's byte order.
//
// The raw code is carried as the 64-bit pattern (std::uint64_t): two's complement,
// sign-extended, for a signed field; the float's bits for a float field.

#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>

namespace nanoloop::drivers::can {

enum class Endian : std::uint8_t { kLittle, kBig };
enum class FieldType : std::uint8_t { kUnsignedInteger, kSignedInteger, kIeeeFloat };

struct Field {
  std::uint8_t byte = 0;  ///< first payload byte of the container, 0..63
  std::uint8_t bit = 0;   ///< the field's least significant bit within the container, 0..7
  std::uint8_t bits = 8;  ///< width, 1..64 (float: 32 or 64)
  FieldType type = FieldType::kUnsignedInteger;
  Endian endian = Endian::kLittle;

  [[nodiscard]] constexpr std::size_t container_bytes() const noexcept {
    return (static_cast<std::size_t>(bit) + bits + 7u) / 8u;
  }
  /// One past the last payload byte the field touches: a frame needs at least this length.
  [[nodiscard]] constexpr std::size_t end() const noexcept { return byte + container_bytes(); }
  /// bits in 1..64, bit in 0..7, container at most 8 bytes, float only 32/64 bits at bit 0.
  [[nodiscard]] constexpr bool valid() const noexcept {
    if (bits < 1 || bits > 64 || bit > 7 || container_bytes() > 8) return false;
    if (type == FieldType::kIeeeFloat) return bit == 0 && (bits == 32 || bits == 64);
    return true;
  }
  [[nodiscard]] constexpr bool is_signed() const noexcept {
    return type == FieldType::kSignedInteger;
  }
};

/// All ones in the low `bits` bits (1..64).
[[nodiscard]] constexpr std::uint64_t low_mask(unsigned bits) noexcept {
  return bits >= 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << bits) - 1u;
}

/// The container as an unsigned integer. Precondition: f.valid(), f.end() <= payload.size().
[[nodiscard]] constexpr std::uint64_t read_container(std::span<const std::uint8_t> payload,
                                                     const Field& f) noexcept {
  const std::size_t n = f.container_bytes();
  std::uint64_t c = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t shift = f.endian == Endian::kLittle ? 8u * i : 8u * (n - 1u - i);
    c |= std::uint64_t{payload[f.byte + i]} << shift;
  }
  return c;
}

constexpr void write_container(std::span<std::uint8_t> payload, const Field& f,
                               std::uint64_t c) noexcept {
  const std::size_t n = f.container_bytes();
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t shift = f.endian == Endian::kLittle ? 8u * i : 8u * (n - 1u - i);
    payload[f.byte + i] = static_cast<std::uint8_t>(c >> shift);
  }
}

/// The field's raw code (see the header comment). Precondition: f.valid(), f.end() <= size.
[[nodiscard]] constexpr std::uint64_t extract_code(std::span<const std::uint8_t> payload,
                                                   const Field& f) noexcept {
  std::uint64_t code = (read_container(payload, f) >> f.bit) & low_mask(f.bits);
  if (f.is_signed() && f.bits < 64 && ((code >> (f.bits - 1u)) & 1u) != 0)
    code |= ~low_mask(f.bits);
  return code;
}

/// Writes the low `bits` bits of `code` into the field, leaving every other bit of the payload
/// as it was (fields may share a byte). Precondition: f.valid(), f.end() <= size.
constexpr void insert_code(std::span<std::uint8_t> payload, const Field& f,
                           std::uint64_t code) noexcept {
  const std::uint64_t mask = low_mask(f.bits) << f.bit;
  const std::uint64_t c = read_container(payload, f);
  write_container(payload, f, (c & ~mask) | ((code << f.bit) & mask));
}

/// The smallest and largest raw code a field can hold, as 64-bit patterns.
[[nodiscard]] constexpr std::uint64_t min_code(const Field& f) noexcept {
  return f.is_signed() ? ~low_mask(f.bits - 1u) : 0u;  // -2^(bits-1), sign-extended
}
[[nodiscard]] constexpr std::uint64_t max_code(const Field& f) noexcept {
  return f.is_signed() ? low_mask(f.bits - 1u) : low_mask(f.bits);
}

/// a < b in the field's integer order (signed: two's complement).
[[nodiscard]] constexpr bool code_less(std::uint64_t a, std::uint64_t b, bool is_signed) noexcept {
  return is_signed ? static_cast<std::int64_t>(a) < static_cast<std::int64_t>(b) : a < b;
}

/// The numeric value of a code (integers exactly up to 2^53, floats as they are, NaN included).
[[nodiscard]] inline double code_value(std::uint64_t code, const Field& f) noexcept {
  switch (f.type) {
    case FieldType::kUnsignedInteger:
      return static_cast<double>(code);
    case FieldType::kSignedInteger:
      return static_cast<double>(static_cast<std::int64_t>(code));
    case FieldType::kIeeeFloat:
      return f.bits == 32
                 ? static_cast<double>(std::bit_cast<float>(static_cast<std::uint32_t>(code)))
                 : std::bit_cast<double>(code);
  }
  return 0.0;
}

/// The integer code nearest to a finite value, clamped to [lo, hi] (codes of an integer field;
/// no undefined conversion at the ends of the 64-bit range). NaN gives lo.
[[nodiscard]] inline std::uint64_t nearest_code(double v, std::uint64_t lo, std::uint64_t hi,
                                                bool is_signed) noexcept {
  const double r = std::nearbyint(v);
  if (is_signed) {
    const auto slo = static_cast<std::int64_t>(lo);
    const auto shi = static_cast<std::int64_t>(hi);
    if (!(r > static_cast<double>(slo))) return lo;
    if (r >= static_cast<double>(shi)) return hi;
    return static_cast<std::uint64_t>(static_cast<std::int64_t>(r));
  }
  if (!(r > static_cast<double>(lo))) return lo;
  if (r >= static_cast<double>(hi)) return hi;
  return static_cast<std::uint64_t>(r);
}

/// The code of a float field holding v (binary32 rounds to nearest; overflow gives +-inf).
[[nodiscard]] inline std::uint64_t float_code(double v, const Field& f) noexcept {
  if (f.bits != 32) return std::bit_cast<std::uint64_t>(v);
  constexpr double kMax = std::numeric_limits<float>::max();
  constexpr float kInf = std::numeric_limits<float>::infinity();
  // A double beyond float's range does not convert (undefined); it is +-inf by IEEE rules.
  const float x = v > kMax ? kInf : (v < -kMax ? -kInf : static_cast<float>(v));
  return std::uint64_t{std::bit_cast<std::uint32_t>(x)};
}

}  // namespace nanoloop::drivers::can
