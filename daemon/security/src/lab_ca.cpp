#include "nanoloop/daemon/security/lab_ca.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

#include "nanoloop/daemon/security/files.hpp"
#include "nanoloop/daemon/security/xml_escape.hpp"

extern char** environ;

namespace nanoloop::daemon::security {

namespace fs = std::filesystem;

namespace {

constexpr const char* kOpenssl = "/usr/bin/openssl";
constexpr std::size_t kMaxNameLength = 64;
constexpr const char* kOrganization = "nanoloop lab";

// Runs openssl with argv (no shell), its stderr into a file; throws SecurityError naming `making`
// and openssl's message when it fails.
void openssl(const std::vector<std::string>& args, const std::string& making) {
  std::vector<char*> argv;
  std::string prog = kOpenssl;
  argv.push_back(prog.data());
  std::vector<std::string> copy = args;
  for (std::string& a : copy) argv.push_back(a.data());
  argv.push_back(nullptr);
  char err_template[] = "/tmp/nanoloop-openssl-XXXXXX";
  const int err_fd = mkstemp(err_template);
  if (err_fd < 0)
    throw SecurityError(
        fmt::format("{}: cannot make a temporary file: {}", making, std::strerror(errno)));
  (void)unlink(err_template);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, err_fd, STDERR_FILENO);
  posix_spawn_file_actions_adddup2(&fa, err_fd, STDOUT_FILENO);
  posix_spawn_file_actions_addopen(&fa, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  pid_t pid = 0;
  const int rc = posix_spawn(&pid, kOpenssl, &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) {
    (void)close(err_fd);
    throw SecurityError(fmt::format("{}: cannot run {}: {} (Debian package openssl)", making,
                                    kOpenssl, std::strerror(rc)));
  }
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  std::string out;
  (void)lseek(err_fd, 0, SEEK_SET);
  char buf[4096];
  for (ssize_t n; (n = read(err_fd, buf, sizeof buf)) > 0 && out.size() < 16384;)
    out.append(buf, static_cast<std::size_t>(n));
  (void)close(err_fd);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
    throw SecurityError(fmt::format(
        "{}: openssl {} failed ({}): {}", making, args.empty() ? "" : args.front(),
        WIFEXITED(status) ? fmt::format("exit {}", WEXITSTATUS(status)) : std::string("killed"),
        out.empty() ? "no message" : out));
  }
}

void write_file(const fs::path& p, const std::string& text, mode_t mode = 0644) {
  const int fd = ::open(p.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, mode);
  if (fd < 0)
    throw SecurityError(fmt::format("{}: cannot write: {}", p.string(), std::strerror(errno)));
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int e = errno;
      (void)::close(fd);
      throw SecurityError(fmt::format("{}: cannot write: {}", p.string(), std::strerror(e)));
    }
    done += static_cast<std::size_t>(n);
  }
  if (::close(fd) != 0)
    throw SecurityError(fmt::format("{}: cannot write: {}", p.string(), std::strerror(errno)));
}

void copy_into(const fs::path& from, const fs::path& to) {
  std::error_code ec;
  fs::copy_file(from, to, fs::copy_options::overwrite_existing, ec);
  if (ec)
    throw SecurityError(
        fmt::format("{}: cannot copy from {}: {}", to.string(), from.string(), ec.message()));
}

void make_key(const fs::path& key) {
  // EC P-256: with RSA, Cyclone 0.10 accepts 2048 bits only ("Certificate authentication
  // algorithm unknown" for 4096).
  const mode_t old = ::umask(077);
  try {
    openssl({"genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out",
             key.string()},
            key.string());
  } catch (...) {
    ::umask(old);
    throw;
  }
  ::umask(old);
  (void)::chmod(key.c_str(), 0600);
}

void sign(const fs::path& ca_dir, const fs::path& xml, const fs::path& p7s) {
  // -text: Cyclone reads the signed document as S/MIME text ("SMIME_text:mime no content type"
  // without it).
  openssl({"smime", "-sign", "-text", "-in", xml.string(), "-out", p7s.string(), "-signer",
           (ca_dir / "ca.pem").string(), "-inkey", (ca_dir / "ca.key").string()},
          p7s.string());
}

std::string utc(long long t, const char* format) {
  const std::time_t tt = static_cast<std::time_t>(t);
  std::tm tm{};
  gmtime_r(&tt, &tm);
  char buf[32];
  (void)std::strftime(buf, sizeof buf, format, &tm);
  return buf;
}

long long now_s() {
  return std::chrono::duration_cast<std::chrono::seconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string check_name(const std::string& s) {
  const bool plain = std::all_of(s.begin(), s.end(), [](char ch) {
    return (ch >= 'A' && ch <= 'Z') || (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') ||
           ch == '_' || ch == '-' || ch == '.';
  });
  if (s.empty() || s.size() > kMaxNameLength || !plain || s == "." || s == "..")
    throw SecurityError(
        fmt::format("name '{}' is not allowed (1 to {} characters of A-Z a-z 0-9 _ - .)",
                    s.substr(0, kMaxNameLength), kMaxNameLength));
  return s;
}

std::string check_pattern(const std::string& s) {
  const bool plain = std::all_of(s.begin(), s.end(), [](char ch) {
    return (ch >= 'A' && ch <= 'Z') || (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') ||
           ch == '_' || ch == '-' || ch == '.' || ch == '*' || ch == '?';
  });
  if (s.empty() || s.size() > kMaxNameLength || !plain)
    throw SecurityError(
        fmt::format("--daemons '{}' is not allowed (a daemon name, or a pattern of A-Z a-z 0-9 _ - "
                    ". with * and ?)",
                    s.substr(0, kMaxNameLength)));
  return s;
}

constexpr const char* kDomains =
    "<domains><id_range><min>0</min><max>230</max></id_range></domains>";

std::string governance_xml(const InitOptions& o) {
  const char* data = o.encrypt ? "ENCRYPT" : "NONE";
  const char* disc = o.protect_discovery ? "ENCRYPT" : "NONE";
  const char* disc_on = o.protect_discovery ? "true" : "false";
  // One rule for every topic: only authenticated participants join (join access control), and
  // each reader and writer is checked against its participant's signed permissions.
  return fmt::format(R"(<?xml version="1.0" encoding="UTF-8"?>
<!-- nanoloop lab governance (nanoloop security init): authenticated participants only; every
     reader and writer is checked against its signed permissions; data protection {data}. -->
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      {domains}
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>{disc}</discovery_protection_kind>
      <liveliness_protection_kind>{disc}</liveliness_protection_kind>
      <rtps_protection_kind>NONE</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>{disc_on}</enable_discovery_protection>
          <enable_liveliness_protection>{disc_on}</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>{data}</metadata_protection_kind>
          <data_protection_kind>{data}</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
)",
                     fmt::arg("data", data), fmt::arg("disc", disc), fmt::arg("disc_on", disc_on),
                     fmt::arg("domains", kDomains));
}

std::string topics(std::initializer_list<const char*> ts) {
  std::string s = "<topics>";
  for (const char* t : ts) s += fmt::format("<topic>{}</topic>", t);
  return s + "</topics>";
}

std::string partitions(std::initializer_list<std::string> ps) {
  std::string s = "<partitions>";
  for (const std::string& p : ps) s += fmt::format("<partition>{}</partition>", xml_escape(p));
  return s + "</partitions>";
}

// Topic names as daemon/dds/dds.hpp has them (topic::k...); the security library knows no DDS.
constexpr const char* kSetpoint = "nanoloop/setpoint";
constexpr const char* kTrajectory = "nanoloop/trajectory";
constexpr const char* kCommand = "nanoloop/command";
constexpr const char* kReply = "nanoloop/reply";
constexpr const char* kTelemetry = "nanoloop/telemetry";
constexpr const char* kStatus = "nanoloop/status";
constexpr const char* kTelemetryDecimated = "nanoloop/telemetry_decimated";
constexpr const char* kAxisInfo = "nanoloop/axis_info";

std::string permissions_xml(const AddOptions& o, const std::string& subject, long long from_s,
                            long long until_s) {
  std::string rule;
  const std::string any = partitions({"*"});
  switch (o.role) {
    case Role::kDaemon:
      rule = fmt::format("<publish>{}{}</publish><subscribe>{}{}</subscribe>",
                         topics({kStatus, kReply, kTelemetry, kTelemetryDecimated, kAxisInfo}), any,
                         topics({kSetpoint, kTrajectory, kCommand}), any);
      break;
    case Role::kOperator:
      rule = fmt::format(
          "<publish>{}{}</publish><subscribe>{}{}</subscribe>",
          topics({kSetpoint, kTrajectory, kCommand}), partitions({request_partition(o.daemons)}),
          topics({kStatus, kReply, kTelemetry, kTelemetryDecimated, kAxisInfo}), any);
      break;
    case Role::kObserver:
      rule =
          fmt::format("<subscribe>{}{}</subscribe>",
                      topics({kStatus, kReply, kTelemetry, kTelemetryDecimated, kAxisInfo}), any);
      break;
  }
  return fmt::format(
      R"(<?xml version="1.0" encoding="UTF-8"?>
<!-- nanoloop security add {name} --role {role}{daemons} -->
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{name}">
      <subject_name>{subject}</subject_name>
      <validity><not_before>{from}</not_before><not_after>{until}</not_after></validity>
      <allow_rule>
        {domains}
        {rule}
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
)",
      fmt::arg("name", o.name), fmt::arg("role", to_string(o.role)),
      fmt::arg("daemons", o.role == Role::kOperator ? " --daemons " + o.daemons : std::string()),
      fmt::arg("subject", xml_escape(subject)), fmt::arg("from", utc(from_s, "%Y-%m-%dT%H:%M:%S")),
      fmt::arg("until", utc(until_s, "%Y-%m-%dT%H:%M:%S")), fmt::arg("domains", kDomains),
      fmt::arg("rule", rule));
}

}  // namespace

const char* to_string(Role r) noexcept {
  switch (r) {
    case Role::kDaemon:
      return "daemon";
    case Role::kOperator:
      return "operator";
    case Role::kObserver:
      return "observer";
  }
  return "?";
}

std::string request_partition(const std::string& daemon_name_or_pattern) {
  return "nanoloop." + daemon_name_or_pattern;
}

void init_lab(const InitOptions& o) {
  if (o.dir.empty()) throw SecurityError("security init: a directory is needed");
  if (o.days < 1 || o.days > 36500)
    throw SecurityError(fmt::format("--days {} is not allowed (1 to 36500)", o.days));
  const fs::path dir(o.dir);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw SecurityError(fmt::format("{}: cannot create: {}", dir.string(), ec.message()));
  if (fs::exists(dir / "ca.key"))
    throw SecurityError(fmt::format(
        "{}: holds a lab CA already (ca.key); a second init would orphan every identity it signed",
        (dir / "ca.key").string()));
  fs::create_directories(dir / "identities", ec);
  fs::create_directories(dir / "issued", ec);
  make_key(dir / "ca.key");
  const std::string subj = fmt::format("/O={}/CN=nanoloop lab CA", kOrganization);
  openssl({"req", "-x509", "-new", "-key", (dir / "ca.key").string(), "-sha256", "-days",
           std::to_string(o.days), "-subj", subj, "-addext", "basicConstraints=critical,CA:TRUE",
           "-addext", "keyUsage=critical,keyCertSign,cRLSign,digitalSignature", "-out",
           (dir / "ca.pem").string()},
          (dir / "ca.pem").string());
  write_file(dir / "index.txt", "");
  write_file(dir / "serial", "1000\n");
  write_file(dir / "ca.cnf",
             fmt::format(R"(# openssl ca settings of the nanoloop lab CA (nanoloop security add)
[ ca ]
default_ca = lab
[ lab ]
database = {dir}/index.txt
new_certs_dir = {dir}/issued
serial = {dir}/serial
default_md = sha256
policy = names
unique_subject = no
copy_extensions = none
email_in_dn = no
[ names ]
organizationName = optional
commonName = supplied
)",
                         fmt::arg("dir", fs::absolute(dir).string())));
  write_file(dir / "governance.xml", governance_xml(o));
  sign(dir, dir / "governance.xml", dir / "governance.p7s");
}

std::string add_identity(const AddOptions& o) {
  const fs::path dir(o.dir);
  (void)check_name(o.name);
  if (o.role == Role::kOperator) (void)check_pattern(o.daemons);
  if (o.days < 1 || o.days > 36500)
    throw SecurityError(fmt::format("--days {} is not allowed (1 to 36500)", o.days));
  for (const char* f : {"ca.key", "ca.pem", "ca.cnf", "governance.p7s"})
    if (!fs::exists(dir / f))
      throw SecurityError(fmt::format(
          "{}: missing: {} is not a lab directory (run `nanoloop security init {}` first)",
          (dir / f).string(), dir.string(), dir.string()));
  const fs::path id = dir / "identities" / o.name;
  if (fs::exists(id))
    throw SecurityError(
        fmt::format("{}: exists already (remove it to issue {} again)", id.string(), o.name));
  std::error_code ec;
  fs::create_directories(id, ec);
  if (ec) throw SecurityError(fmt::format("{}: cannot create: {}", id.string(), ec.message()));
  try {
    make_key(id / file::kPrivateKey);
    const fs::path csr = id / "identity.csr";
    // O first, then CN: the subject reads "CN=NAME,O=..." in RFC 2253 (last RDN first).
    openssl({"req", "-new", "-key", (id / file::kPrivateKey).string(), "-subj",
             fmt::format("/O={}/CN={}", kOrganization, o.name), "-out", csr.string()},
            csr.string());
    const long long from =
        o.not_before_s != 0 ? o.not_before_s : now_s() - 60;  // a minute of clock skew
    const long long until = from + static_cast<long long>(o.days) * 86400;
    openssl({"ca", "-batch", "-notext", "-config", (dir / "ca.cnf").string(), "-cert",
             (dir / "ca.pem").string(), "-keyfile", (dir / "ca.key").string(), "-startdate",
             utc(from, "%Y%m%d%H%M%SZ"), "-enddate", utc(until, "%Y%m%d%H%M%SZ"), "-in",
             csr.string(), "-out", (id / file::kCertificate).string()},
            (id / file::kCertificate).string());
    fs::remove(csr, ec);
    const std::string subject = certificate_subject((id / file::kCertificate).string());
    write_file(id / "permissions.xml", permissions_xml(o, subject, from, until));
    sign(dir, id / "permissions.xml", id / file::kPermissions);
    copy_into(dir / "ca.pem", id / file::kIdentityCa);
    copy_into(dir / "ca.pem", id / file::kPermissionsCa);
    copy_into(dir / "governance.p7s", id / file::kGovernance);
  } catch (...) {
    fs::remove_all(id, ec);  // nothing half-made
    throw;
  }
  return id.string();
}

}  // namespace nanoloop::daemon::security
