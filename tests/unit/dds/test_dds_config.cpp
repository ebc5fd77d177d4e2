// The optional `dds:` section of the configuration (config.hpp DdsConfig): defaults, each key,
// and the strict reading every other section has (unknown keys, ranges, where and what).
#include <gtest/gtest.h>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/dds/bridge.hpp"
#include "support/fsm_test_config.hpp"

namespace nanoloop::daemon {
namespace {

// loop.realtime.priority is set for the thread-priority check; the `dds:` section under test is
// appended at line 26, so its first key is line 27.
const std::string kBase = test::fsm_test_config({.realtime = "    priority: 80\n"});

std::string error_of(const std::string& dds) {
  try {
    (void)load_config_text(kBase + dds, "test.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(DdsConfig, WithoutTheSectionDdsIsOnAtDomainZeroAndFullRate) {
  const Config c = load_config_text(kBase, "test.yaml");
  EXPECT_TRUE(c.dds.enabled);
  EXPECT_EQ(c.dds.domain, 0);
  EXPECT_EQ(c.dds.telemetry_decimation, 1);
  EXPECT_EQ(c.dds.telemetry_batch, 0);
  EXPECT_EQ(c.dds.thread_priority, 10);
  // 0: about 10 ms of samples per message.
  EXPECT_EQ(dds::default_telemetry_batch(c.rate_hz, c.dds.telemetry_decimation), 500);
  EXPECT_EQ(dds::default_telemetry_batch(c.rate_hz, 10), 50);
  EXPECT_EQ(dds::default_telemetry_batch(c.rate_hz, 100000), 1);
}

TEST(DdsConfig, EveryKeyIsRead) {
  const Config c = load_config_text(kBase + R"(dds:
  enabled: false
  domain: 42
  telemetry-decimation: 10
  telemetry-batch: 100
  thread-priority: 5
)",
                                    "test.yaml");
  EXPECT_FALSE(c.dds.enabled);
  EXPECT_EQ(c.dds.domain, 42);
  EXPECT_EQ(c.dds.telemetry_decimation, 10);
  EXPECT_EQ(c.dds.telemetry_batch, 100);
  EXPECT_EQ(c.dds.thread_priority, 5);
}

TEST(DdsConfig, TheDefaultThreadPriorityStaysBelowALowLoopPriority) {
  // The DDS threads never preempt the loop: under a loop at priority 5 the default 10 becomes 4.
  const Config low =
      load_config_text(test::fsm_test_config({.realtime = "    priority: 5\n"}), "test.yaml");
  EXPECT_EQ(low.realtime.priority, 5);
  EXPECT_EQ(low.dds.thread_priority, 4);
}

TEST(DdsConfig, MistakesNameTheLineTheKeyAndWhatIsAllowed) {
  EXPECT_EQ(error_of("dds:\n  domian: 3\n"),
            "test.yaml:28: dds.domian: unknown key 'domian' (allowed here: allow-insecure, domain, "
            "enabled, security, "
            "telemetry-batch, telemetry-decimated-every, telemetry-decimation, thread-priority)");
  EXPECT_EQ(error_of("dds:\n  domain: 231\n"),
            "test.yaml:28: dds.domain: '231' is not allowed (0 .. 230)");
  EXPECT_EQ(error_of("dds:\n  telemetry-decimation: 0\n"),
            "test.yaml:28: dds.telemetry-decimation: '0' is not allowed (1 .. 1000000)");
  EXPECT_EQ(
      error_of("dds:\n  thread-priority: 80\n"),
      "test.yaml:28: dds.thread-priority: 80 is not allowed (below loop.realtime.priority 80: "
      "the DDS threads never preempt the loop)");
}

}  // namespace
}  // namespace nanoloop::daemon
