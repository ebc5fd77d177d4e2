#include "attack_writer.hpp"

#include <stdexcept>
#include <string>
#include <thread>

#include "nanoloop_unbounded.h"

namespace nanoloop::test {

namespace {

dds_entity_t ok(dds_entity_t e, const char* what) {
  if (e < 0) throw std::runtime_error(std::string(what) + ": " + dds_strretcode(e));
  return e;
}

// The QoS of the project's request topics (dds.hpp, kRequest / kSetpoint): reliable, so the
// writer matches the daemon's readers.
dds_entity_t writer(dds_entity_t p, const dds_topic_descriptor_t* desc, const char* name,
                    bool keep_all) {
  const dds_entity_t topic = ok(dds_create_topic(p, desc, name, nullptr, nullptr), name);
  dds_qos_t* q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(10));
  if (keep_all)
    dds_qset_history(q, DDS_HISTORY_KEEP_ALL, 0);
  else
    dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 1);
  const dds_entity_t w = dds_create_writer(p, topic, q, nullptr);
  dds_delete_qos(q);
  return ok(w, name);
}

char* s(const std::string& v) { return const_cast<char*>(v.c_str()); }

}  // namespace

AttackWriter::AttackWriter(dds_domainid_t domain)
    : participant_(ok(dds_create_participant(domain, nullptr, nullptr), "participant")),
      command_writer_(writer(participant_, &unbounded_msg_Command_desc, "nanoloop/command", true)),
      setpoint_writer_(
          writer(participant_, &unbounded_msg_Setpoint_desc, "nanoloop/setpoint", false)) {}

AttackWriter::~AttackWriter() { (void)dds_delete(participant_); }

bool AttackWriter::wait_matched(std::chrono::milliseconds timeout) const {
  const auto until = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    dds_publication_matched_status_t a{}, b{};
    (void)dds_get_publication_matched_status(command_writer_, &a);
    (void)dds_get_publication_matched_status(setpoint_writer_, &b);
    if (a.current_count > 0 && b.current_count > 0) return true;
    if (std::chrono::steady_clock::now() >= until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

dds_return_t AttackWriter::command(const std::string& daemon, const std::string& client,
                                   std::uint64_t id, int kind, const std::string& axis,
                                   const std::string& args) const {
  unbounded_msg_Command c{};
  c.daemon = s(daemon);
  c.client = s(client);
  c.request_id = id;
  c.kind = static_cast<unbounded_msg_CommandKind>(kind);
  c.axis = s(axis);
  c.args = s(args);
  return dds_write(command_writer_, &c);
}

dds_return_t AttackWriter::setpoint(const std::string& daemon, const std::string& axis,
                                    const std::string& client, std::uint64_t id,
                                    double value) const {
  unbounded_msg_Setpoint sp{};
  sp.daemon = s(daemon);
  sp.axis = s(axis);
  sp.client = s(client);
  sp.request_id = id;
  sp.value = value;
  return dds_write(setpoint_writer_, &sp);
}

}  // namespace nanoloop::test
