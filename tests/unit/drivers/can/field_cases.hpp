#pragma once
// Byte-layout cases shared by the field and backend tests: every byte width 1..8 in both byte
// orders, unsigned code and signed value. Little endian reads the bytes in reverse as one hex
// number, big endian as written; the signed decimals were computed independently (Python
// int.from_bytes(..., signed=True)).

#include <array>
#include <cstdint>

#include "nanoloop/drivers/can/field.hpp"

namespace nanoloop::drivers::can::test {

struct Case {
  int bytes;
  Endian endian;
  std::uint64_t unsigned_code;
  std::int64_t signed_value;
};

// Payload with the top bit set in every byte, so every width is negative when signed, in both
// byte orders: F1 E2 D3 C4 B5 A6 97 88.
inline constexpr std::array<std::uint8_t, 8> kNegative{0xF1, 0xE2, 0xD3, 0xC4,
                                                       0xB5, 0xA6, 0x97, 0x88};
inline constexpr Case kNegativeCases[] = {
    {1, Endian::kLittle, 0xF1, -15},
    {1, Endian::kBig, 0xF1, -15},
    {2, Endian::kLittle, 0xE2F1, -7439},
    {2, Endian::kBig, 0xF1E2, -3614},
    {3, Endian::kLittle, 0xD3E2F1, -2891023},
    {3, Endian::kBig, 0xF1E2D3, -924973},
    {4, Endian::kLittle, 0xC4D3E2F1, -992746767},
    {4, Endian::kBig, 0xF1E2D3C4, -236792892},
    {5, Endian::kLittle, 0xB5C4D3E2F1, -318820326671},
    {5, Endian::kBig, 0xF1E2D3C4B5, -60618980171},
    {6, Endian::kLittle, 0xA6B5C4D3E2F1, -98175355198735},
    {6, Endian::kBig, 0xF1E2D3C4B5A6, -15518458923610},
    {7, Endian::kLittle, 0x97A6B5C4D3E2F1, -29371572933106959},
    {7, Endian::kBig, 0xF1E2D3C4B5A697, -3972725484444009},
    {8, Endian::kLittle, 0x8897A6B5C4D3E2F1, -8604225263446531343},
    {8, Endian::kBig, 0xF1E2D3C4B5A69788, -1017017724017666168},
};
// Top bit clear everywhere: signed and unsigned agree. 71 62 53 44 35 26 17 08.
inline constexpr std::array<std::uint8_t, 8> kPositive{0x71, 0x62, 0x53, 0x44,
                                                       0x35, 0x26, 0x17, 0x08};
inline constexpr Case kPositiveCases[] = {
    {1, Endian::kLittle, 0x71, 113},
    {1, Endian::kBig, 0x71, 113},
    {2, Endian::kLittle, 0x6271, 25201},
    {2, Endian::kBig, 0x7162, 29026},
    {3, Endian::kLittle, 0x536271, 5464689},
    {3, Endian::kBig, 0x716253, 7430739},
    {4, Endian::kLittle, 0x44536271, 1146315377},
    {4, Endian::kBig, 0x71625344, 1902269252},
    {5, Endian::kLittle, 0x3544536271, 228779582065},
    {5, Endian::kBig, 0x7162534435, 486980928565},
    {6, Endian::kLittle, 0x263544536271, 42010221437553},
    {6, Endian::kBig, 0x716253443526, 124667117712678},
    {7, Endian::kLittle, 0x17263544536271, 6515934685782641},
    {7, Endian::kBig, 0x71625344352617, 31914782134445591},
    {8, Endian::kLittle, 0x0817263544536271, 582976686989206129},
    {8, Endian::kBig, 0x7162534435261708, 8170184226418071304},
};

}  // namespace nanoloop::drivers::can::test
