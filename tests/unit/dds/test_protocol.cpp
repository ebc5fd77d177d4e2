// The protocol helpers both sides use (dds/protocol.hpp): command kinds, Command.args grammars,
// axis lists, numbers. The messages are the ones a Reply carries.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>

#include "nanoloop/daemon/dds/protocol.hpp"

namespace nanoloop::daemon::dds {
namespace {

template <class F>
std::pair<ReplyCode, std::string> rejection(F&& f) {
  try {
    f();
  } catch (const Rejection& r) {
    return {r.code(), r.what()};
  }
  return {ReplyCode::kOk, "(accepted)"};
}

TEST(Protocol, CommandKindNamesRoundTrip) {
  for (int k = nanoloop_msg_ARM; k <= kLastCommandKind; ++k) {
    const auto kind = static_cast<nanoloop_msg_CommandKind>(k);
    EXPECT_EQ(parse_command_kind(to_string(kind)), kind) << to_string(kind);
  }
  EXPECT_EQ(parse_command_kind("reset"), nanoloop_msg_RESET_FAULT);
  EXPECT_FALSE(parse_command_kind("launch").has_value());
  // Outside the enum (its last kind is kLastCommandKind), as a malformed sample carries it.
  const std::int32_t past = static_cast<std::int32_t>(kLastCommandKind) + 1;
  nanoloop_msg_CommandKind bad{};
  std::memcpy(&bad, &past, sizeof bad);
  EXPECT_EQ(to_string(bad), "kind " + std::to_string(past));
  EXPECT_TRUE(accepts_all_axes(nanoloop_msg_ARM));
  EXPECT_FALSE(accepts_all_axes(nanoloop_msg_TUNE));
  EXPECT_FALSE(accepts_all_axes(nanoloop_msg_SET_LIMITS));
}

TEST(Protocol, StateNamesMatchTheLoop) {
  EXPECT_EQ(state_name(nanoloop_msg_DISABLED), "DISABLED");
  EXPECT_EQ(state_name(nanoloop_msg_ARMED), "ARMED");
  EXPECT_EQ(state_name(nanoloop_msg_RUNNING), "RUNNING");
  EXPECT_EQ(state_name(nanoloop_msg_FAULT), "FAULT");
  // The state is an IDL enum now: a value outside it does not exist in C++ (the conversion is
  // unspecified), and Cyclone refuses a sample whose enum is out of range when it deserializes
  // it, so the old "state 7" case has no input left to test.
}

TEST(Protocol, NumbersAreFiniteDecimals) {
  EXPECT_EQ(parse_number("+2e-6", "v"), 2e-6);
  EXPECT_EQ(parse_number(" -1.5 ", "v"), -1.5);
  EXPECT_EQ(
      rejection([] { (void)parse_number("nan", "tune x: alpha"); }),
      std::pair(ReplyCode::kNotFinite, std::string("tune x: alpha: nan is not a finite number")));
  EXPECT_EQ(rejection([] { (void)parse_number("inf", "v"); }).first, ReplyCode::kNotFinite);
  EXPECT_EQ(rejection([] { (void)parse_number("1e999", "v"); }).first,
            ReplyCode::kMalformed);  // out of double range
  EXPECT_EQ(rejection([] { (void)parse_number("3 Hz", "v"); }),
            std::pair(ReplyCode::kMalformed, std::string("v: '3 Hz' is not a number")));
  EXPECT_EQ(rejection([] { (void)parse_number("", "v"); }).first, ReplyCode::kMalformed);
}

TEST(Protocol, KeyValuesAreSpaceSeparatedAndUnique) {
  const std::vector<KeyValue> kv = parse_key_values("  fc-hz=300\talpha=2.5 ", "tune x");
  ASSERT_EQ(kv.size(), 2U);
  EXPECT_EQ(kv[0].key, "fc-hz");
  EXPECT_EQ(kv[0].value, "300");
  EXPECT_EQ(kv[1].key, "alpha");
  EXPECT_TRUE(parse_key_values("", "tune x").empty());
  EXPECT_EQ(rejection([] { (void)parse_key_values("=3", "tune x"); }).second,
            "tune x: '=3' is not key=value");
  EXPECT_EQ(rejection([] { (void)parse_key_values("a=", "tune x"); }).second,
            "tune x: 'a=' is not key=value");
}

TEST(Protocol, LimitsArgsParseAndFormatBack) {
  const LimitsArgs l = parse_limits_args("reference=-0.01,0.02 slew=5");
  EXPECT_EQ(l.ref_min, -0.01);
  EXPECT_EQ(l.ref_max, 0.02);
  EXPECT_EQ(l.slew_per_s, 5.0);
  EXPECT_EQ(format_limits_args(l), "reference=-0.01,0.02 slew=5");
  const LimitsArgs only_slew = parse_limits_args("slew=2");
  EXPECT_FALSE(only_slew.ref_min.has_value());
  EXPECT_EQ(format_limits_args(only_slew), "slew=2");
  EXPECT_EQ(parse_limits_args(format_limits_args(l)).ref_max, l.ref_max);
}

TEST(Protocol, AxisListsAreOneOrTwoNames) {
  EXPECT_EQ(split_axes("x"), std::vector<std::string>{"x"});
  EXPECT_EQ(split_axes(" x , y "), (std::vector<std::string>{"x", "y"}));
  EXPECT_EQ(rejection([] { (void)split_axes("x,"); }).second, "axes 'x,': an axis name is empty");
}

// What a peer sends, made safe to log and echo: every C0 control (newline, ESC, ...), DEL and C1
// control escaped, malformed UTF-8 escaped byte by byte, well-formed UTF-8 kept; cut at max.
TEST(Protocol, SanitizeEscapesControlCharactersAndCuts) {
  EXPECT_EQ(sanitize("plain x-axis_1.0"), "plain x-axis_1.0");
  EXPECT_EQ(sanitize("a\nb\tc\rd"), "a\\nb\\tc\\rd");
  EXPECT_EQ(sanitize("\x1b[31mred"), "\\e[31mred");
  EXPECT_EQ(sanitize(std::string("\0\x07\x7f", 3)), "\\x00\\x07\\x7f");
  EXPECT_EQ(sanitize("\xc2\xb5m"), "\xc2\xb5m");  // U+00B5 MICRO SIGN: kept
  EXPECT_EQ(sanitize("\xc2\x9b"
                     "2J"),
            "\\xc2\\x9b2J");                      // U+009B, the 8-bit CSI: escaped
  EXPECT_EQ(sanitize("\xff\xfe"), "\\xff\\xfe");  // not UTF-8
  EXPECT_EQ(sanitize("\xc0\xaf"), "\\xc0\\xaf");  // overlong '/'
  EXPECT_EQ(sanitize("\xe2\x82"), "\\xe2\\x82");  // cut short
  EXPECT_EQ(sanitize(std::string(10, 'a'), 4), "aaaa... (10 bytes)");
  EXPECT_EQ(sanitize(std::string(4, 'a'), 4), "aaaa");
  // Its output is left as it is: safe to apply again to a whole reply or log line.
  const std::string once = sanitize("x\n\x1b[2J\xff");
  EXPECT_EQ(sanitize(once, 1000), once);
}

TEST(Protocol, BoundedFieldsTakeWhatFitsAndNameWhatDoesNot) {
  char field[kMaxName + 1];
  put(field, std::string(kMaxName, 'n'), "axis");
  EXPECT_EQ(std::string(field), std::string(kMaxName, 'n'));
  try {
    put(field, std::string(kMaxName + 1, 'n'), "axis");
    ADD_FAILURE() << "no error";
  } catch (const std::length_error& e) {
    EXPECT_STREQ(e.what(), "axis: 65 bytes is too long (at most 64)");
  }
  put_cut(field, std::string(100, 'c'));
  EXPECT_EQ(std::string(field), std::string(kMaxName, 'c'));
  // The IDL's bounds are the ones here.
  nanoloop_msg_Command c{};
  EXPECT_EQ(sizeof c.args, kMaxArgs + 1);
  EXPECT_EQ(sizeof c.axis, kMaxName + 1);
  nanoloop_msg_Reply r{};
  EXPECT_EQ(sizeof r.message, kMaxMessage + 1);
  nanoloop_msg_Trajectory t{};
  EXPECT_EQ(sizeof t.spec, kMaxSpec + 1);
  EXPECT_EQ(sizeof t.axes, kMaxAxesText + 1);
}

}  // namespace
}  // namespace nanoloop::daemon::dds
