// The bit-exact field rules of field.hpp against values derived from the byte layouts
// themselves: little endian reads the payload bytes in reverse as one hex number (CiA 301 and
// Intel order), big endian as written (Motorola order); two's complement for signed fields; IEEE
// 754 for floats. The signed decimals were computed independently (Python int.from_bytes).
#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <limits>

#include "field_cases.hpp"
#include "nanoloop/drivers/can/field.hpp"

namespace nanoloop::drivers::can {
namespace {

using test::Case;
using test::kNegative;
using test::kNegativeCases;
using test::kPositive;
using test::kPositiveCases;

Field field(int bytes, Endian e, FieldType t, std::uint8_t at = 0) {
  Field f;
  f.byte = at;
  f.bits = static_cast<std::uint8_t>(8 * bytes);
  f.type = t;
  f.endian = e;
  return f;
}

void check_every_width(const std::array<std::uint8_t, 8>& bytes, std::span<const Case> cases) {
  for (const Case& c : cases) {
    SCOPED_TRACE(::testing::Message()
                 << c.bytes << " bytes, " << (c.endian == Endian::kLittle ? "little" : "big")
                 << " endian");
    // At byte offset 2 of a 64-byte FD payload, so the offset is exercised too.
    std::array<std::uint8_t, 64> payload{};
    for (int i = 0; i < c.bytes; ++i)
      payload[2 + static_cast<std::size_t>(i)] = bytes[static_cast<std::size_t>(i)];
    const Field u = field(c.bytes, c.endian, FieldType::kUnsignedInteger, 2);
    const Field s = field(c.bytes, c.endian, FieldType::kSignedInteger, 2);
    EXPECT_EQ(extract_code(payload, u), c.unsigned_code);
    EXPECT_EQ(static_cast<std::int64_t>(extract_code(payload, s)), c.signed_value);
    EXPECT_EQ(code_value(extract_code(payload, s), s), static_cast<double>(c.signed_value));
    // Encoding is the inverse, byte for byte, and leaves the neighbours alone.
    for (const Field& f : {u, s}) {
      std::array<std::uint8_t, 64> out{};
      out.fill(0x5A);
      insert_code(out, f, extract_code(payload, f));
      for (std::size_t i = 0; i < out.size(); ++i) {
        const bool inside = i >= 2 && i < 2 + static_cast<std::size_t>(c.bytes);
        EXPECT_EQ(out[i], inside ? payload[i] : 0x5A) << "byte " << i;
      }
    }
  }
}

TEST(CanField, EveryByteWidthDecodesAsTheByteLayoutSaysSignedNegative) {
  check_every_width(kNegative, kNegativeCases);
}

TEST(CanField, EveryByteWidthDecodesAsTheByteLayoutSaysPositive) {
  check_every_width(kPositive, kPositiveCases);
}

TEST(CanField, CodeLimitsAreTheTwosComplementRangeOfTheWidth) {
  for (int bytes = 1; bytes <= 8; ++bytes) {
    const Field u = field(bytes, Endian::kLittle, FieldType::kUnsignedInteger);
    const Field s = field(bytes, Endian::kLittle, FieldType::kSignedInteger);
    const int bits = 8 * bytes;
    EXPECT_EQ(min_code(u), 0u);
    EXPECT_EQ(max_code(u), bits == 64 ? ~0ULL : (1ULL << bits) - 1);
    EXPECT_EQ(static_cast<std::int64_t>(max_code(s)),
              bits == 64 ? std::numeric_limits<std::int64_t>::max() : (1LL << (bits - 1)) - 1);
    EXPECT_EQ(static_cast<std::int64_t>(min_code(s)),
              bits == 64 ? std::numeric_limits<std::int64_t>::min() : -(1LL << (bits - 1)));
  }
}

TEST(CanField, SubByteFieldsTakeTheirBitsOfTheContainer) {
  // 0xB8 = 1011 1000: bits 3..7 are 10111 = 23, as a 5-bit signed number -9.
  const std::array<std::uint8_t, 2> p{0x00, 0xB8};
  Field f;
  f.byte = 1;
  f.bit = 3;
  f.bits = 5;
  EXPECT_EQ(extract_code(p, f), 23u);
  f.type = FieldType::kSignedInteger;
  EXPECT_EQ(static_cast<std::int64_t>(extract_code(p, f)), -9);
  // A single status bit: bit 3 of 0xB8 is 1, bit 2 is 0.
  Field b;
  b.byte = 1;
  b.bit = 3;
  b.bits = 1;
  EXPECT_EQ(extract_code(p, b), 1u);
  b.bit = 2;
  EXPECT_EQ(extract_code(p, b), 0u);
}

TEST(CanField, TwelveBitFieldsFollowTheirByteOrder) {
  const std::array<std::uint8_t, 2> p{0xAB, 0xCD};
  Field le;  // container 0xCDAB, bits 4..15: 0xCDA
  le.bit = 4;
  le.bits = 12;
  EXPECT_EQ(extract_code(p, le), 0xCDAu);
  Field be;  // container 0xABCD, bits 0..11: 0xBCD
  be.bits = 12;
  be.endian = Endian::kBig;
  EXPECT_EQ(extract_code(p, be), 0xBCDu);
  // Writing a sub-byte field keeps the other bits of its bytes.
  std::array<std::uint8_t, 2> q{0xAB, 0xCD};
  insert_code(q, le, 0x123);  // container becomes 0x123B
  EXPECT_EQ(q[0], 0x3B);
  EXPECT_EQ(q[1], 0x12);
  std::array<std::uint8_t, 2> r{0xAB, 0xCD};
  insert_code(r, be, 0x123);  // container 0xA123
  EXPECT_EQ(r[0], 0xA1);
  EXPECT_EQ(r[1], 0x23);
}

TEST(CanField, FloatFieldsAreIeee754InTheirByteOrder) {
  // 1.5f = 0x3FC00000; -2.25 = 0xC002000000000000.
  const std::array<std::uint8_t, 4> le32{0x00, 0x00, 0xC0, 0x3F};
  const std::array<std::uint8_t, 4> be32{0x3F, 0xC0, 0x00, 0x00};
  const std::array<std::uint8_t, 8> le64{0, 0, 0, 0, 0, 0, 0x02, 0xC0};
  Field f32;
  f32.bits = 32;
  f32.type = FieldType::kIeeeFloat;
  EXPECT_EQ(code_value(extract_code(le32, f32), f32), 1.5);
  f32.endian = Endian::kBig;
  EXPECT_EQ(code_value(extract_code(be32, f32), f32), 1.5);
  Field f64;
  f64.bits = 64;
  f64.type = FieldType::kIeeeFloat;
  EXPECT_EQ(code_value(extract_code(le64, f64), f64), -2.25);
  EXPECT_EQ(float_code(-2.25, f64), 0xC002000000000000ULL);
  f32.endian = Endian::kLittle;
  EXPECT_EQ(float_code(1.5, f32), 0x3FC00000ULL);
  // Beyond binary32's range: infinity, not an undefined conversion.
  EXPECT_EQ(float_code(1e300, f32), 0x7F800000ULL);
  EXPECT_EQ(float_code(-1e300, f32), 0xFF800000ULL);
}

TEST(CanField, NearestCodeRoundsAndClampsWithoutOverflow) {
  const Field s16 = field(2, Endian::kLittle, FieldType::kSignedInteger);
  EXPECT_EQ(static_cast<std::int64_t>(nearest_code(-2.6, min_code(s16), max_code(s16), true)), -3);
  EXPECT_EQ(static_cast<std::int64_t>(nearest_code(1e9, min_code(s16), max_code(s16), true)),
            32767);
  EXPECT_EQ(static_cast<std::int64_t>(nearest_code(-1e9, min_code(s16), max_code(s16), true)),
            -32768);
  const Field u64 = field(8, Endian::kLittle, FieldType::kUnsignedInteger);
  EXPECT_EQ(nearest_code(1e30, min_code(u64), max_code(u64), false), ~0ULL);
  EXPECT_EQ(nearest_code(-5.0, min_code(u64), max_code(u64), false), 0u);
  const Field s64 = field(8, Endian::kLittle, FieldType::kSignedInteger);
  EXPECT_EQ(nearest_code(1e30, min_code(s64), max_code(s64), true), max_code(s64));
  EXPECT_EQ(nearest_code(-1e30, min_code(s64), max_code(s64), true), min_code(s64));
}

TEST(CanField, ValidityRejectsContainersOverEightBytesAndOddFloats) {
  Field f;
  f.bit = 1;
  f.bits = 64;  // 65 bits of container
  EXPECT_FALSE(f.valid());
  f.bit = 0;
  EXPECT_TRUE(f.valid());
  f.type = FieldType::kIeeeFloat;
  f.bits = 16;
  EXPECT_FALSE(f.valid());
  f.bits = 32;
  EXPECT_TRUE(f.valid());
}

}  // namespace
}  // namespace nanoloop::drivers::can
