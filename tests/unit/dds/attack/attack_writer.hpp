#pragma once
// An attacker's writer: the project's topics with the types of attack/nanoloop_unbounded.idl
// (the same type names, every bound removed), on a raw Cyclone participant. What it sends that
// the real types bound (a 2 MiB controller or axis name) must be dropped where Cyclone
// deserializes it, before the daemon sees it. No nanoloop.h here: its types would clash.
#include <dds/dds.h>

#include <chrono>
#include <cstdint>
#include <string>

namespace nanoloop::test {

class AttackWriter {
 public:
  /// A participant of its own on domain (CYCLONEDDS_URI configures it, as every test's).
  explicit AttackWriter(dds_domainid_t domain);
  ~AttackWriter();
  AttackWriter(const AttackWriter&) = delete;
  AttackWriter& operator=(const AttackWriter&) = delete;

  /// Until the daemon's command and setpoint readers are matched; false on timeout.
  [[nodiscard]] bool wait_matched(std::chrono::milliseconds timeout) const;
  /// kind as the IDL's CommandKind (0 ARM, 1 DISARM, ... 6 SELECT_CONTROLLER). Returns
  /// dds_write's code.
  dds_return_t command(const std::string& daemon, const std::string& client, std::uint64_t id,
                       int kind, const std::string& axis, const std::string& args) const;
  dds_return_t setpoint(const std::string& daemon, const std::string& axis,
                        const std::string& client, std::uint64_t id, double value) const;

 private:
  dds_entity_t participant_ = 0;
  dds_entity_t command_writer_ = 0;
  dds_entity_t setpoint_writer_ = 0;
};

}  // namespace nanoloop::test
