// DDS Security files as the daemon's config and the client check them, the lab CA tool's
// output, and the daemon's safe default (README "Securing the lab network"). No DDS traffic:
// nanoloopd --check stops before any participant exists.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/security/files.hpp"
#include "nanoloop/daemon/security/lab_ca.hpp"

namespace {

namespace fs = std::filesystem;
namespace sec = nanoloop::daemon::security;
const std::string kConfigDir = NANOLOOP_CONFIG_DIR;
const std::string kSourceDir = NANOLOOP_SOURCE_DIR;

std::string tmp(const std::string& name) {
  return ::testing::TempDir() + "nanoloop_secfiles_" + std::to_string(getpid()) + "_" + name;
}

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

struct Lab {
  std::string dir, alice, bob, other_lab_alice;
};
const Lab& lab() {
  static const Lab l = [] {
    Lab x;
    x.dir = tmp("lab");
    fs::remove_all(x.dir);
    sec::init_lab({x.dir});
    sec::AddOptions o;
    o.dir = x.dir;
    o.name = "alice";
    x.alice = sec::add_identity(o);
    o.name = "bob";
    o.role = sec::Role::kObserver;
    x.bob = sec::add_identity(o);
    const std::string other = tmp("other-lab");
    fs::remove_all(other);
    sec::init_lab({other});
    o.dir = other;
    o.name = "alice";
    x.other_lab_alice = sec::add_identity(o);
    return x;
  }();
  return l;
}

/// A copy of an identity directory, to break one file of it.
std::string copy_of(const std::string& dir, const std::string& name) {
  const std::string to = tmp(name);
  fs::remove_all(to);
  fs::copy(dir, to);
  return to;
}

TEST(SecurityFiles, AFreshIdentityPassesEveryCheck) {
  EXPECT_TRUE(sec::check_files(sec::files_in(lab().alice)).empty());
  // The grant is for the certificate's subject in RFC 2253 form, as DDS Security compares it.
  EXPECT_EQ(sec::certificate_subject(lab().alice + "/identity.pem"), "CN=alice,O=nanoloop lab");
  EXPECT_EQ(sec::permissions_subject(lab().alice + "/permissions.p7s"), "CN=alice,O=nanoloop lab");
}

TEST(SecurityFiles, EachBrokenFileIsNamedWithWhatIsWrong) {
  struct Case {
    const char* file;
    std::string content;  // "" : removed
    const char* key;
    const char* problem;
  };
  const Case cases[] = {
      {"identity.pem", "", "certificate", "missing"},
      {"identity.pem", "hello\n", "certificate", "is not a PEM certificate"},
      {"identity.key", "hello\n", "private-key", "is not a PEM private key"},
      {"identity_ca.pem", "", "identity-ca", "missing"},
      {"governance.p7s", "<dds/>\n", "governance", "is not a signed S/MIME document"},
      // bob's permissions next to alice's certificate
      {"permissions.p7s", slurp(lab().bob + "/permissions.p7s"), "permissions",
       "grants subject 'CN=bob,O=nanoloop lab', not the certificate's 'CN=alice,O=nanoloop lab'"},
      // the other lab's alice: same subject, another CA
      {"identity.pem", slurp(lab().other_lab_alice + "/identity.pem"), "certificate",
       "is not signed by the identity CA"},
      {"permissions.p7s", slurp(lab().other_lab_alice + "/permissions.p7s"), "permissions",
       "is not signed by the CA given with it"},
  };
  int n = 0;
  for (const Case& c : cases) {
    const std::string dir = copy_of(lab().alice, "broken" + std::to_string(++n));
    const std::string path = dir + "/" + c.file;
    if (c.content.empty())
      fs::remove(path);
    else
      std::ofstream(path, std::ios::trunc) << c.content;
    const std::vector<sec::FileProblem> ps = sec::check_files(sec::files_in(dir));
    ASSERT_FALSE(ps.empty()) << c.file;
    EXPECT_EQ(ps.front().key, c.key) << c.file;
    EXPECT_EQ(ps.front().path, path);
    EXPECT_NE(ps.front().problem.find(c.problem), std::string::npos)
        << c.file << ": " << ps.front().problem;
  }
}

TEST(SecurityFiles, ValidityIsJudgedAtTheGivenTime) {
  // add_identity: valid from a minute before it was made for --days (365 by default).
  const auto now = std::chrono::duration_cast<std::chrono::seconds>(
                       std::chrono::system_clock::now().time_since_epoch())
                       .count();
  const sec::SecurityFiles f = sec::files_in(lab().alice);
  EXPECT_TRUE(sec::check_files(f, now + 364 * 86400).empty());
  const auto late = sec::check_files(f, now + 366 * 86400);
  ASSERT_FALSE(late.empty());
  EXPECT_EQ(late.front().key, "certificate");
  EXPECT_NE(late.front().problem.find("expired on"), std::string::npos) << late.front().problem;
  const auto early = sec::check_files(f, now - 3600);
  ASSERT_FALSE(early.empty());
  EXPECT_NE(early.front().problem.find("is not valid before"), std::string::npos)
      << early.front().problem;
}

TEST(SecurityFiles, TheToolRefusesBadNamesAndASecondInit) {
  sec::AddOptions o;
  o.dir = lab().dir;
  o.name = "../evil";
  EXPECT_THROW((void)sec::add_identity(o), sec::SecurityError);
  o.name = "alice";  // exists
  EXPECT_THROW((void)sec::add_identity(o), sec::SecurityError);
  o.name = "eve";
  o.daemons = "lab;rm";
  EXPECT_THROW((void)sec::add_identity(o), sec::SecurityError);
  EXPECT_FALSE(fs::exists(lab().dir + "/identities/eve"));
  EXPECT_THROW(sec::init_lab({lab().dir}), sec::SecurityError);
}

TEST(SecurityFiles, LoopbackOnlyIsTheShippedLoopbackConfigAndNothingElse) {
  std::string why;
  EXPECT_TRUE(sec::loopback_only("file://" + kConfigDir + "/cyclonedds-loopback.xml", &why)) << why;
  EXPECT_FALSE(sec::loopback_only("", &why));
  EXPECT_FALSE(
      sec::loopback_only("file://" + kSourceDir + "/systemd/cyclonedds.xml.example", &why));
  EXPECT_NE(why.find("autodetermine"), std::string::npos) << why;
  EXPECT_FALSE(sec::loopback_only(
      R"(<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="enp3s0"/></Interfaces></General></Domain></CycloneDDS>)",
      &why));
  EXPECT_NE(why.find("enp3s0"), std::string::npos) << why;
  EXPECT_FALSE(sec::loopback_only(
      "file://" + kConfigDir + "/cyclonedds-loopback.xml," +
          R"(<CycloneDDS><Domain><Discovery><Peers><Peer Address="10.0.0.2"/></Peers></Discovery></Domain></CycloneDDS>)",
      &why));
  EXPECT_NE(why.find("10.0.0.2"), std::string::npos) << why;
}

std::string config_with(const std::string& dds) {
  std::string text = slurp(kConfigDir + "/fsm-pid-alpha.yaml");
  return text + "\ndds:\n" + dds;
}

TEST(SecurityConfig, TheDaemonsConfigNamesTheKeyAndTheFile) {
  using nanoloop::daemon::ConfigError;
  using nanoloop::daemon::load_config_text;
  const nanoloop::daemon::Config ok =
      load_config_text(config_with("  security:\n    dir: " + lab().alice + "\n"), "lab.yaml");
  EXPECT_TRUE(ok.dds.secure);
  EXPECT_EQ(ok.dds.security.certificate, lab().alice + "/identity.pem");
  const std::string broken = copy_of(lab().alice, "config-broken");
  fs::remove(broken + "/identity.key");
  try {
    (void)load_config_text(config_with("  security:\n    dir: " + broken + "\n"), "lab.yaml");
    FAIL() << "a missing key was accepted";
  } catch (const ConfigError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("dds.security.dir: private-key " + broken + "/identity.key: missing"),
              std::string::npos)
        << m;
  }
  // The six files by name: the one that is wrong is the key in the message.
  std::string six;
  for (const auto& [key, file] :
       {std::pair<const char*, const char*>{"identity-ca", "identity_ca.pem"},
        {"certificate", "identity.pem"},
        {"private-key", "identity.key"},
        {"permissions-ca", "permissions_ca.pem"},
        {"governance", "governance.p7s"},
        {"permissions", "permissions.p7s"}})
    six += std::string("    ") + key + ": " +
           (std::string(key) == "permissions" ? lab().bob : lab().alice) + "/" + file + "\n";
  try {
    (void)load_config_text(config_with("  security:\n" + six), "lab.yaml");
    FAIL() << "bob's permissions with alice's certificate were accepted";
  } catch (const ConfigError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("dds.security.permissions: " + lab().bob +
                     "/permissions.p7s: grants subject 'CN=bob"),
              std::string::npos)
        << m;
  }
  EXPECT_THROW((void)load_config_text(config_with("  security:\n    dir: " + lab().alice +
                                                  "\n    certificate: x.pem\n"),
                                      "lab.yaml"),
               ConfigError);
  EXPECT_THROW((void)load_config_text(config_with("  security:\n    dirs: " + lab().alice + "\n"),
                                      "lab.yaml"),
               ConfigError);
}

int check(const std::string& yaml, const char* cyclonedds_uri, std::string& out) {
  const std::string cfg = tmp("check.yaml");
  std::ofstream(cfg) << yaml;
  const std::string log = tmp("check.log");
  const std::string env = cyclonedds_uri == nullptr
                              ? "env -u CYCLONEDDS_URI "
                              : std::string("env CYCLONEDDS_URI=") + cyclonedds_uri + " ";
  const int st = std::system(
      (env + NANOLOOPD_BIN + " --check --config " + cfg + " >" + log + " 2>&1").c_str());
  out = slurp(log);
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

TEST(SecurityConfig, WithoutSecurityTheDaemonRunsOnlyOnLoopbackUnlessAllowedInsecure) {
  const std::string plain = slurp(kConfigDir + "/fsm-pid-alpha.yaml");
  const std::string loopback = "file://" + kConfigDir + "/cyclonedds-loopback.xml";
  const std::string lan = "file://" + kSourceDir + "/systemd/cyclonedds.xml.example";
  std::string out;
  EXPECT_EQ(check(plain, loopback.c_str(), out), 0) << out;
  EXPECT_EQ(check(plain, nullptr, out), 78) << out;
  EXPECT_NE(out.find("not loopback-only"), std::string::npos) << out;
  EXPECT_NE(out.find("dds.allow-insecure: true"), std::string::npos) << out;
  EXPECT_EQ(check(plain, lan.c_str(), out), 78) << out;
  EXPECT_EQ(check(config_with("  allow-insecure: true\n"), lan.c_str(), out), 0) << out;
  EXPECT_EQ(check(config_with("  security:\n    dir: " + lab().alice + "\n"), lan.c_str(), out), 0)
      << out;
}

}  // namespace
