#pragma once
// The lab's certificate authority for DDS Security (`nanoloop security init` and `add`, README
// "Securing the lab network"). Everything is made by Debian's `openssl` program, run with an
// argument vector (posix_spawn, no shell); a failure is a SecurityError naming the file being
// made and openssl's own message.
//
// A lab directory (init):
//   ca.key, ca.pem                 the lab CA (EC P-256): signs identities and permissions
//   governance.xml, governance.p7s which topics need authenticated, permitted writers and
//                                  readers; data encryption on or off; signed by the CA
//   identities/NAME/               one per `add`: identity.pem, identity.key, permissions.xml,
//                                  permissions.p7s and copies of ca.pem (as identity_ca.pem and
//                                  permissions_ca.pem) and governance.p7s: the directory a daemon
//                                  or a client is given, without the CA's key.
//
// Roles (the permissions' grant, default DENY):
//   daemon    publishes Status, Reply, Telemetry; subscribes to Setpoint, Trajectory, Command
//   operator  publishes Setpoint, Trajectory, Command in the partitions of the daemons it may
//             drive (--daemons PATTERN); subscribes to Status, Reply, Telemetry
//   observer  subscribes to Status, Reply, Telemetry; publishes nothing

#include <string>

namespace nanoloop::daemon::security {

struct InitOptions {
  std::string dir;
  bool encrypt = false;            ///< data_protection_kind ENCRYPT (else authenticated, in clear)
  bool protect_discovery = false;  ///< discovery and liveliness protection ENCRYPT
  int days = 3650;                 ///< the CA's validity
};

/// Makes the lab directory (which must not hold a CA yet). Throws SecurityError.
void init_lab(const InitOptions& o);

enum class Role { kDaemon, kOperator, kObserver };
[[nodiscard]] const char* to_string(Role r) noexcept;

struct AddOptions {
  std::string dir;   ///< the lab directory of init_lab
  std::string name;  ///< 1..64 of A-Z a-z 0-9 _ - .
  Role role = Role::kOperator;
  std::string daemons = "*";  ///< operator: the daemon names it may drive (fnmatch pattern)
  int days = 365;
  long long not_before_s = 0;  ///< Unix time the identity starts being valid (0: now); tests
};

/// Makes dir/identities/NAME (which must not exist). Returns its path. Throws SecurityError.
std::string add_identity(const AddOptions& o);

/// The DDS partition the requests to daemon `name` are written in, and the one pattern that
/// covers the daemons `pattern` names ("nanoloop.lab-*").
[[nodiscard]] std::string request_partition(const std::string& daemon_name_or_pattern);

}  // namespace nanoloop::daemon::security
