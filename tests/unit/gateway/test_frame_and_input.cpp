// The gateway's frame encoder and input handling, without a server (daemon/gateway/frame.hpp,
// http_util.hpp): the byte layout README "Dashboard and HTTP API" documents, and the bounds.
#include <gtest/gtest.h>

#include <cstring>

#include "nanoloop/daemon/gateway/frame.hpp"
#include "nanoloop/daemon/gateway/http_util.hpp"

namespace gw = nanoloop::daemon::gateway;

namespace {

template <class T>
T at(const std::string& b, std::size_t off) {
  T v{};
  std::memcpy(&v, b.data() + off, sizeof(T));
  return v;
}

}  // namespace

TEST(GatewayFrame, HeaderAndRecordsHaveTheDocumentedLittleEndianLayout) {
  std::string body;
  const gw::FrameAxis axes[2] = {{1.5, 2.5, -1.0, 0.25, 0.0, 2, false},
                                 {3.0, 4.0, -1.0, -0.5, 1e-3, 3, true}};
  gw::append_record(body, 40, 0.0008, 123456789, axes, 2);
  gw::append_record(body, 50, 0.0010, 123456999, axes, 2);
  ASSERT_EQ(body.size(), 2 * gw::record_bytes(2));
  EXPECT_EQ(gw::record_bytes(2), 24u + 2u * 48u);
  const std::string f = gw::make_frame({2, 2, 10, 7, 3}, body);
  ASSERT_EQ(f.size(), 32 + body.size());
  // "NLTF" as a little-endian u32: the bytes F, T, L, N.
  EXPECT_EQ(f.substr(0, 4), std::string("FTLN"));
  EXPECT_EQ(at<std::uint32_t>(f, 0), 0x4E4C5446u);
  EXPECT_EQ(at<std::uint16_t>(f, 4), 1);
  EXPECT_EQ(at<std::uint16_t>(f, 6), 2);
  EXPECT_EQ(at<std::uint32_t>(f, 8), 2u);
  EXPECT_EQ(at<std::uint32_t>(f, 12), 10u);
  EXPECT_EQ(at<std::uint64_t>(f, 16), 7u);
  EXPECT_EQ(at<std::uint64_t>(f, 24), 3u);
  const std::size_t r1 = 32 + gw::record_bytes(2);
  EXPECT_EQ(at<std::uint64_t>(f, r1), 50u);
  EXPECT_EQ(at<double>(f, r1 + 8), 0.0010);
  EXPECT_EQ(at<std::uint64_t>(f, r1 + 16), 123456999u);
  const std::size_t y = r1 + 24 + 48;  // the second axis of the second record
  EXPECT_EQ(at<double>(f, y), 3.0);
  EXPECT_EQ(at<double>(f, y + 8), 4.0);
  EXPECT_EQ(at<double>(f, y + 16), -1.0);
  EXPECT_EQ(at<double>(f, y + 24), -0.5);
  EXPECT_EQ(at<double>(f, y + 32), 1e-3);
  EXPECT_EQ(at<std::uint8_t>(f, y + 40), 3);
  EXPECT_EQ(at<std::uint8_t>(f, y + 41), 1);
  for (std::size_t k = 42; k < 48; ++k) EXPECT_EQ(f[y + k], '\0');
}

TEST(GatewayInput, BodiesAreBoundedObjectsWithKnownFields) {
  EXPECT_TRUE(gw::parse_body("", {}).empty());
  EXPECT_EQ(gw::parse_body(R"({"value": 1e-4})", {"value"})["value"], 1e-4);
  const auto status = [](const std::string& body, const std::vector<std::string>& allowed) {
    try {
      (void)gw::parse_body(body, allowed);
    } catch (const gw::HttpError& e) {
      return std::pair<unsigned, std::string>(e.status(), e.what());
    }
    return std::pair<unsigned, std::string>(0, "");
  };
  EXPECT_EQ(status("{nope", {}).first, 400u);
  EXPECT_NE(status("{nope", {}).second.find("body"), std::string::npos);
  EXPECT_EQ(status("3", {}).first, 400u);
  const auto unknown = status(R"({"valeu": 1})", {"value", "velocity"});
  EXPECT_EQ(unknown.first, 400u);
  EXPECT_NE(unknown.second.find("'valeu'"), std::string::npos);
  EXPECT_NE(unknown.second.find("value, velocity"), std::string::npos);
  // kMaxJsonDepth levels pass, one more is refused.
  std::string ok = "{\"value\":", deep = "{\"value\":";
  for (int i = 1; i < gw::kMaxJsonDepth; ++i) ok += "[";
  for (int i = 1; i < gw::kMaxJsonDepth; ++i) ok += "]";
  for (int i = 0; i < gw::kMaxJsonDepth; ++i) deep += "[";
  for (int i = 0; i < gw::kMaxJsonDepth; ++i) deep += "]";
  EXPECT_EQ(status(ok + "}", {"value"}).first, 0u);
  EXPECT_EQ(status(deep + "}", {"value"}).first, 400u);
  EXPECT_EQ(status(std::string(gw::kMaxBodyBytes + 1, ' '), {}).first, 413u);
}

TEST(GatewayInput, EchoedTextIsPrintableAndShort) {
  EXPECT_EQ(gw::shown("x\n<\x01>"), "x?<?>");
  EXPECT_EQ(gw::shown(std::string(100, 'a')), std::string(64, 'a') + "...");
}

TEST(GatewayInput, TargetsAndStaticNames) {
  const gw::Target t =
      gw::parse_target("/api/setups/fsm%20a/status?daemon=x&decimate=10&token=a%2Bb");
  ASSERT_EQ(t.segments.size(), 4u);
  EXPECT_EQ(t.segments[2], "fsm a");
  EXPECT_EQ(t.query.at("decimate"), "10");
  EXPECT_EQ(t.query.at("token"), "a+b");
  EXPECT_TRUE(gw::safe_file_name("app.js"));
  EXPECT_FALSE(gw::safe_file_name(".."));
  EXPECT_FALSE(gw::safe_file_name("../etc"));
  EXPECT_FALSE(gw::safe_file_name("a/b"));
  EXPECT_FALSE(gw::safe_file_name(".hidden"));
  EXPECT_TRUE(gw::same_secret("abc", "abc"));
  EXPECT_FALSE(gw::same_secret("abc", "abd"));
  EXPECT_FALSE(gw::same_secret("abc", "abcd"));
  EXPECT_EQ(gw::parse_listen("127.0.0.1:8080").port, 8080);
  EXPECT_EQ(gw::parse_listen("[::1]:0").host, "::1");
  EXPECT_THROW((void)gw::parse_listen("localhost"), std::invalid_argument);
  EXPECT_THROW((void)gw::parse_listen("1.2.3.4:99999"), std::invalid_argument);
}
