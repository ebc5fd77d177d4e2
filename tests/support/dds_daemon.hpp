#pragma once
// nanoloopd as a child process, driven over DDS with the `nanoloop` client, for the tests of
// tests/integration/dds: every participant of the test program and its children on loopback
// only (config/cyclonedds-loopback.xml), one domain id per daemon, a copy of a shipped config
// under the daemon's own name. The test target defines NANOLOOPD_BIN, NANOLOOP_BIN and
// NANOLOOP_CONFIG_DIR.

#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "support/run_command.hpp"

namespace nanoloop::test {

inline const std::string kDaemonBin = NANOLOOPD_BIN;
inline const std::string kClientBin = NANOLOOP_BIN;
inline const std::string kConfigDir = NANOLOOP_CONFIG_DIR;

/// Set before main(): the loopback Cyclone config for this process and every child, and no
/// NANOLOOP_DAEMON / NANOLOOP_DOMAIN / NANOLOOP_SECURITY from the environment the tests run in.
inline const bool kDdsLoopback = [] {
  const std::string uri = "file://" + kConfigDir + "/cyclonedds-loopback.xml";
  setenv("CYCLONEDDS_URI", uri.c_str(), 1);
  unsetenv("NANOLOOP_DAEMON");
  unsetenv("NANOLOOP_DOMAIN");
  unsetenv("NANOLOOP_SECURITY");
  return true;
}();

/// A file in the test's temporary directory, named for this kind of test.
inline std::string dds_tmp(const std::string& name) {
  return ::testing::TempDir() + "nanoloop_dds_" + name;
}

inline std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

/// The command's standard output as JSON; a failure (and an empty object) when it is not.
inline nlohmann::json parse(const CommandResult& r) {
  try {
    return nlohmann::json::parse(r.out);
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not JSON (" << e.what() << "): " << r.all();
    return nlohmann::json::object();
  }
}

/// A copy of config/NAME with its daemon name (and any other text) replaced. The shipped
/// configs' realtime blocks already ride out the stalls of a loaded CI VM (0.5 s of missed
/// periods; the trip itself is tested in tests/integration/daemon).
inline std::string config_copy(const std::string& name, const std::string& daemon,
                               const std::vector<std::pair<std::string, std::string>>& edits = {}) {
  std::string text = slurp(kConfigDir + "/" + name);
  const auto line = text.find("\nname: ");
  EXPECT_NE(line, std::string::npos) << name << " has no name:";
  text.replace(line + 1, text.find('\n', line + 1) - line - 1, "name: " + daemon);
  for (const auto& [from, to] : edits) {
    const auto at = text.find(from);
    EXPECT_NE(at, std::string::npos) << name << ": '" << from << "'";
    if (at != std::string::npos) text.replace(at, from.size(), to);
  }
  const std::string path = dds_tmp(daemon + ".yaml");
  std::ofstream(path) << text;
  return path;
}

/// nanoloopd in the background; stopped with SIGTERM (SIGKILL if it hangs) when destroyed. Its
/// standard output and error go to a log file (log()).
class Daemon {
 public:
  Daemon(const std::string& config, int domain, std::string name,
         const std::vector<std::string>& extra_args = {})
      : name_(std::move(name)), domain_(domain), log_(dds_tmp(name_ + ".log")) {
    std::vector<std::string> args = {kDaemonBin, "--config", config, "--domain",
                                     std::to_string(domain)};
    args.insert(args.end(), extra_args.begin(), extra_args.end());
    pid_ = fork();
    if (pid_ == 0) {
      const int fd = open(log_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      dup2(fd, 1);
      dup2(fd, 2);
      std::vector<char*> argv;
      for (std::string& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv(kDaemonBin.c_str(), argv.data());
      _exit(127);
    }
  }
  ~Daemon() { stop(); }
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  /// Until `nanoloop status` sees it (the loop runs and its Status is published).
  [[nodiscard]] bool ready() const {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(15);
    while (std::chrono::steady_clock::now() < until) {
      if (!alive()) return false;
      if (client("status --json --timeout 1").code == 0) return true;
    }
    return false;
  }
  /// ready(), then every axis armed and axis x RUNNING.
  [[nodiscard]] bool ready_and_armed() const {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(15);
    if (!ready() || client("arm all").code != 0) return false;
    while (std::chrono::steady_clock::now() < until) {
      if (axis("x").value("state", "") == "RUNNING") return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }
  [[nodiscard]] bool alive() const { return pid_ > 0 && waitpid(pid_, nullptr, WNOHANG) == 0; }
  void stop() {
    if (pid_ <= 0) return;
    kill(pid_, SIGTERM);
    for (int i = 0; i < 100 && waitpid(pid_, nullptr, WNOHANG) == 0; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    if (waitpid(pid_, nullptr, WNOHANG) == 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    pid_ = -1;
  }
  void kill_hard() {
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }
  [[nodiscard]] std::string log() const { return slurp(log_); }
  [[nodiscard]] const std::string& name() const { return name_; }

  /// `nanoloop ARGS --domain N --daemon NAME`, with a timeout of 5 s unless ARGS has one: the
  /// default 2 s is plenty on an idle machine, and CI machines are not always idle.
  [[nodiscard]] CommandResult client(const std::string& args) const {
    const std::string timeout = args.find("--timeout") == std::string::npos ? " --timeout 5" : "";
    return run_command(kClientBin + " " + args + timeout + " --domain " + std::to_string(domain_) +
                       " --daemon " + name_);
  }
  /// This daemon's entry of `nanoloop status --json`.
  [[nodiscard]] nlohmann::json status() const {
    const CommandResult r = client("status --json");
    EXPECT_EQ(r.code, 0) << r.all();
    const nlohmann::json j = parse(r);
    for (const nlohmann::json& d : j.value("daemons", nlohmann::json::array()))
      if (d["name"] == name_) return d;
    ADD_FAILURE() << "daemon " << name_ << " not in " << r.out;
    return nlohmann::json::object();
  }
  /// Axis `axis` of this daemon's status (an empty object when it is not there).
  [[nodiscard]] nlohmann::json axis(const std::string& axis_name) const {
    const nlohmann::json j = parse(client("status --json"));
    for (const nlohmann::json& d : j.value("daemons", nlohmann::json::array()))
      if (d["name"] == name_)
        for (const nlohmann::json& a : d["axes"])
          if (a["name"] == axis_name) return a;
    return nlohmann::json::object();
  }

 private:
  std::string name_;
  int domain_;
  std::string log_;
  pid_t pid_ = -1;
};

}  // namespace nanoloop::test
