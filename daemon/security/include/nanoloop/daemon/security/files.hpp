#pragma once
// DDS Security files of one participant (README "Securing the lab network"): what the daemon's
// config names (`dds: security:`) and what `nanoloop --security DIR` reads. Checked here, before
// Cyclone sees them, so that a problem is named with its file: missing, unreadable, not PEM,
// expired or not yet valid, not signed by the CA next to it, the permissions' subject not the
// certificate's. Cyclone's own messages for these ("Subject name is invalid (code 146)") do not
// say which file.
//
// An identity directory (made by `nanoloop security add`) holds the six files under fixed names:
//   identity_ca.pem  identity.pem  identity.key  permissions_ca.pem  governance.p7s permissions.p7s
//
// Also: the Cyclone <Security> XML for the files, and whether a Cyclone network config keeps a
// participant on loopback (the daemon's safe default, README).

#include <stdexcept>
#include <string>
#include <vector>

namespace nanoloop::daemon::security {

class SecurityError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The six files, as paths (absolute or relative to the working directory).
struct SecurityFiles {
  std::string identity_ca;
  std::string certificate;
  std::string private_key;
  std::string permissions_ca;
  std::string governance;
  std::string permissions;
};

/// The file names inside an identity directory.
namespace file {
inline constexpr const char* kIdentityCa = "identity_ca.pem";
inline constexpr const char* kCertificate = "identity.pem";
inline constexpr const char* kPrivateKey = "identity.key";
inline constexpr const char* kPermissionsCa = "permissions_ca.pem";
inline constexpr const char* kGovernance = "governance.p7s";
inline constexpr const char* kPermissions = "permissions.p7s";
}  // namespace file

/// The files of an identity directory (not checked).
[[nodiscard]] SecurityFiles files_in(const std::string& dir);

/// One problem with one file: which of the six (`key`: identity-ca, certificate, ...), the path,
/// and what is wrong.
struct FileProblem {
  std::string key;
  std::string path;
  std::string problem;
};

/// Checks the files as Cyclone will use them; empty when they are fine. `now_s`: Unix time the
/// validity is judged at (0: now).
[[nodiscard]] std::vector<FileProblem> check_files(const SecurityFiles& f, long long now_s = 0);
/// The same, throwing SecurityError "key path: problem" for the first problem.
void require_files(const SecurityFiles& f);

/// The subject of a PEM certificate as DDS Security compares it (RFC 2253, no spaces), and the
/// subject_name a signed permissions file grants (the first grant). Throw SecurityError.
[[nodiscard]] std::string certificate_subject(const std::string& pem_path);
[[nodiscard]] std::string permissions_subject(const std::string& p7s_path);

/// `<CycloneDDS><Domain Id="any"><Security>...</Security></Domain></CycloneDDS>` for the files
/// (absolute file: URIs), to append to the network config's CYCLONEDDS_URI list.
[[nodiscard]] std::string cyclone_security_xml(const SecurityFiles& f);

/// The network config (a CYCLONEDDS_URI value: a list of file:// URIs, paths or inline XML) keeps
/// the participant on loopback: every <NetworkInterface> (or the old NetworkInterfaceAddress) is
/// `lo`, 127.x or ::1, at least one is named, and every discovery peer is a loopback address.
/// Cyclone's defaults (an empty config) pick a LAN interface: false. `why` says what is not.
[[nodiscard]] bool loopback_only(const std::string& cyclonedds_uri, std::string* why = nullptr);

}  // namespace nanoloop::daemon::security
