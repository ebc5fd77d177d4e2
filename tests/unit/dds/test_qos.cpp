// The QoS of every reader and writer the RAII layer creates, read back from Cyclone with
// dds_get_qos (daemon/dds/README.md "Topics"), and the participant's configuration handling.
// Domain 202, Cyclone on loopback (config/cyclonedds-loopback.xml).
#include <gtest/gtest.h>
#include <stdlib.h>

#include <map>
#include <thread>

#include "nanoloop/daemon/dds/dds.hpp"

namespace nanoloop::daemon::dds {
namespace {

constexpr dds_domainid_t kDomain = 202;
const std::string kLoopback =
    std::string("file://") + NANOLOOP_CONFIG_DIR + "/cyclonedds-loopback.xml";

class Env : public ::testing::Environment {
 public:
  void SetUp() override { setenv("CYCLONEDDS_URI", kLoopback.c_str(), 1); }
};
[[maybe_unused]] const auto* const kEnv = ::testing::AddGlobalTestEnvironment(new Env);

struct Want {
  dds_reliability_kind_t reliability;
  dds_history_kind_t history;
  std::int32_t depth;  // keep-last only
  dds_durability_kind_t durability;
  dds_duration_t deadline;
};

void expect_qos(dds_entity_t e, const Want& w, const char* what) {
  SCOPED_TRACE(what);
  Qos q(dds_create_qos());
  ASSERT_EQ(dds_get_qos(e, q.get()), DDS_RETCODE_OK);
  dds_reliability_kind_t rk{};
  dds_duration_t blocking = 0;
  ASSERT_TRUE(dds_qget_reliability(q.get(), &rk, &blocking));
  EXPECT_EQ(rk, w.reliability);
  if (rk == DDS_RELIABILITY_RELIABLE) {
    EXPECT_EQ(blocking, DDS_MSECS(100));
  }
  dds_history_kind_t hk{};
  std::int32_t depth = 0;
  ASSERT_TRUE(dds_qget_history(q.get(), &hk, &depth));
  EXPECT_EQ(hk, w.history);
  if (hk == DDS_HISTORY_KEEP_LAST) {
    EXPECT_EQ(depth, w.depth);
  }
  dds_durability_kind_t dk{};
  ASSERT_TRUE(dds_qget_durability(q.get(), &dk));
  EXPECT_EQ(dk, w.durability);
  dds_duration_t deadline = 0;
  ASSERT_TRUE(dds_qget_deadline(q.get(), &deadline));
  EXPECT_EQ(deadline, w.deadline);
}

template <class T>
void expect_topic(const Participant& p, const char* name, const Want& w) {
  const Writer<T> wr = create_writer<T>(p);
  const Reader<T> rd = create_reader<T>(p);
  EXPECT_STREQ(wr.name(), name);
  char topic_name[64] = {};
  ASSERT_GT(dds_get_name(wr.topic(), topic_name, sizeof topic_name), 0);  // returns the length
  EXPECT_STREQ(topic_name, name);
  expect_qos(wr.get(), w, (std::string(name) + " writer").c_str());
  expect_qos(rd.get(), w, (std::string(name) + " reader").c_str());
  // Same QoS on both sides: they match (in-process, through the one domain).
  EXPECT_TRUE(wr.wait_for_readers(1, std::chrono::seconds(5))) << name;
  EXPECT_TRUE(rd.wait_for_writers(1, std::chrono::seconds(5))) << name;
}

TEST(DdsQos, EveryTopicHasTheDocumentedQosOnBothSides) {
  const Participant p = make_participant(kDomain);
  const dds_duration_t inf = DDS_INFINITY;
  expect_topic<nanoloop_msg_Setpoint>(
      p, "nanoloop/setpoint",
      {DDS_RELIABILITY_RELIABLE, DDS_HISTORY_KEEP_LAST, 1, DDS_DURABILITY_VOLATILE, inf});
  expect_topic<nanoloop_msg_Trajectory>(
      p, "nanoloop/trajectory",
      {DDS_RELIABILITY_RELIABLE, DDS_HISTORY_KEEP_ALL, 0, DDS_DURABILITY_VOLATILE, inf});
  expect_topic<nanoloop_msg_Command>(
      p, "nanoloop/command",
      {DDS_RELIABILITY_RELIABLE, DDS_HISTORY_KEEP_ALL, 0, DDS_DURABILITY_VOLATILE, inf});
  expect_topic<nanoloop_msg_Reply>(
      p, "nanoloop/reply",
      {DDS_RELIABILITY_RELIABLE, DDS_HISTORY_KEEP_ALL, 0, DDS_DURABILITY_VOLATILE, inf});
  expect_topic<nanoloop_msg_Telemetry>(p, "nanoloop/telemetry",
                                       {DDS_RELIABILITY_BEST_EFFORT, DDS_HISTORY_KEEP_LAST,
                                        kTelemetryDepth, DDS_DURABILITY_VOLATILE, inf});
  expect_topic<nanoloop_msg_Status>(p, "nanoloop/status",
                                    {DDS_RELIABILITY_RELIABLE, DDS_HISTORY_KEEP_LAST, 1,
                                     DDS_DURABILITY_TRANSIENT_LOCAL, DDS_MSECS(500)});
}

TEST(DdsQos, TheStatusDeadlineLeavesRoomForFourMissedPeriods) {
  EXPECT_GE(kStatusDeadline, 4 * kStatusPeriod);
}

TEST(DdsQos, ASetpointKeepsOnlyTheNewestValuePerAxis) {
  // keep-last 1 per key (daemon, axis): three values for x and one for y leave two samples.
  const Participant p = make_participant(kDomain);
  const Writer<nanoloop_msg_Setpoint> w =
      create_writer<nanoloop_msg_Setpoint>(p, "nanoloop/test_setpoint_keys");
  const Reader<nanoloop_msg_Setpoint> r =
      create_reader<nanoloop_msg_Setpoint>(p, "nanoloop/test_setpoint_keys");
  ASSERT_TRUE(w.wait_for_readers(1, std::chrono::seconds(5)));
  std::uint64_t id = 0;
  const auto send = [&](const char* axis, double v) {
    nanoloop_msg_Setpoint s{};
    put(s.daemon, "fsm", "daemon");
    put(s.axis, axis, "axis");
    put(s.client, "qos-test", "client");
    s.value = v;
    s.request_id = ++id;
    w.write(s);
  };
  for (double v : {1.0, 2.0, 3.0}) send("x", v);
  send("y", 9.0);
  std::map<std::string, double> got;
  for (int i = 0; i < 200 && got.size() < 2; ++i) {
    (void)r.take([&](const nanoloop_msg_Setpoint& s) { got[from(s.axis)] = s.value; });
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_EQ(got, (std::map<std::string, double>{{"x", 3.0}, {"y", 9.0}}));
}

TEST(DdsParticipant, ParticipantsOfOneProcessShareTheDomain) {
  Participant a = make_participant(kDomain);
  Participant b = make_participant(kDomain, "<CycloneDDS/>");  // ignored: the domain exists
  EXPECT_EQ(a.domain(), kDomain);
  EXPECT_NE(a.get(), b.get());
  a = Participant();  // b keeps the domain alive
  const Writer<nanoloop_msg_Reply> w = create_writer<nanoloop_msg_Reply>(b);
  EXPECT_GT(w.get(), 0);
}

TEST(DdsParticipant, ConfigComesFromTheArgumentThenCycloneddsUri) {
  EXPECT_EQ(resolve_config("<CycloneDDS/>"), "<CycloneDDS/>");
  const std::string xml = resolve_config(kLoopback);
  EXPECT_NE(xml.find("<NetworkInterface name=\"lo\"/>"), std::string::npos);
  EXPECT_EQ(resolve_config(""), xml);  // $CYCLONEDDS_URI, set by the test environment
  try {
    (void)resolve_config("file:///nonexistent/cyclone.xml");
    FAIL() << "no error for a missing file";
  } catch (const DdsError& e) {
    EXPECT_STREQ(
        e.what(),
        "Cyclone DDS config file:///nonexistent/cyclone.xml: cannot open /nonexistent/cyclone.xml");
  }
}

TEST(DdsParticipant, AListGoesToCycloneAsItIsOnceEveryFileInItOpens) {
  // The client's telemetry sessions prepend an inline buffer setting to $CYCLONEDDS_URI.
  const std::string list = std::string("<CycloneDDS/>,") + kLoopback;
  EXPECT_EQ(resolve_config(list), list);
  try {
    (void)resolve_config("<CycloneDDS/>, file:///nonexistent/cyclone.xml");
    FAIL() << "no error for a missing file in a list";
  } catch (const DdsError& e) {
    EXPECT_STREQ(
        e.what(),
        "Cyclone DDS config file:///nonexistent/cyclone.xml: cannot open /nonexistent/cyclone.xml");
  }
}

TEST(DdsParticipant, AnInvalidDomainIdIsRefusedWithItsRange) {
  try {
    (void)make_participant(231);
    FAIL() << "domain 231 accepted";
  } catch (const DdsError& e) {
    EXPECT_STREQ(e.what(), "DDS domain id 231 is not allowed (0..230)");
  }
}

TEST(DdsParticipant, AConfigCycloneRefusesIsAnError) {
  EXPECT_THROW(
      (void)make_participant(203, "<CycloneDDS><Domain><NoSuchElement/></Domain></CycloneDDS>"),
      DdsError);
}

}  // namespace
}  // namespace nanoloop::daemon::dds
