// DDS Security end to end on loopback (README "Securing the lab network"): nanoloopd and the
// `nanoloop` client as built, a lab CA and its identities made in a temporary directory by the
// project's own tool, attackers as child processes with raw DDS participants. The parent never
// creates a DDS entity, so every child forks with no Cyclone thread to inherit.
//
// Domain ids (each test its own): 191 operator and observer; 192 unauthenticated peer;
// 193 forged Status and Reply; 194 expired and foreign-CA identities.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "nanoloop/daemon/dds/dds.hpp"
#include "nanoloop/daemon/dds/protocol.hpp"
#include "nanoloop/daemon/security/files.hpp"
#include "nanoloop/daemon/security/lab_ca.hpp"
#include "support/dds_daemon.hpp"
#include "support/run_command.hpp"

namespace {

namespace fs = std::filesystem;
namespace sec = nanoloop::daemon::security;
namespace dds = nanoloop::daemon::dds;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

using nanoloop::test::kClientBin;
using nanoloop::test::kConfigDir;
using nanoloop::test::slurp;
const std::string kLoopbackUri = "file://" + kConfigDir + "/cyclonedds-loopback.xml";

using Result = nanoloop::test::CommandResult;

std::string tmp(const std::string& name) {
  return ::testing::TempDir() + "nanoloop_sec_" + std::to_string(getpid()) + "_" + name;
}

Result run(const std::string& cmd) { return nanoloop::test::run_command(cmd); }

// The lab of every test: one CA, a daemon identity, operators, an observer; a second, foreign lab.
struct Labs {
  std::string dir, foreign;
  std::string daemon, op, op_elsewhere, observer, expired, mallory, mallory_daemon, forged;
};

const Labs& labs() {
  static const Labs l = [] {
    Labs x;
    x.dir = tmp("lab");
    x.foreign = tmp("foreign-lab");
    fs::remove_all(x.dir);
    fs::remove_all(x.foreign);
    sec::init_lab({x.dir});
    auto add = [&](const std::string& lab, const std::string& name, sec::Role role,
                   const std::string& daemons = "*", long long not_before = 0, int days = 1) {
      sec::AddOptions o;
      o.dir = lab;
      o.name = name;
      o.role = role;
      o.daemons = daemons;
      o.days = days;
      o.not_before_s = not_before;
      return sec::add_identity(o);
    };
    x.daemon = add(x.dir, "sec-daemon", sec::Role::kDaemon);
    x.op = add(x.dir, "alice", sec::Role::kOperator, "sec-*");
    x.op_elsewhere = add(x.dir, "carol", sec::Role::kOperator, "other-*");
    x.observer = add(x.dir, "bob", sec::Role::kObserver);
    // Valid from three days ago for one day: expired two days ago.
    const long long now = std::chrono::duration_cast<std::chrono::seconds>(
                              std::chrono::system_clock::now().time_since_epoch())
                              .count();
    x.expired = add(x.dir, "dave", sec::Role::kOperator, "*", now - 3 * 86400, 1);
    sec::init_lab({x.foreign});
    x.mallory = add(x.foreign, "mallory", sec::Role::kOperator);
    x.mallory_daemon = add(x.foreign, "mallory-daemon", sec::Role::kDaemon);
    // alice's own certificate and key (our CA) with permissions that make her a daemon, signed by
    // the foreign CA: the permissions a thief of alice's key would sign for herself.
    const std::string self_signed = add(x.foreign, "alice", sec::Role::kDaemon);
    x.forged = tmp("forged-alice");
    fs::remove_all(x.forged);
    fs::copy(x.op, x.forged);
    for (const char* f :
         {sec::file::kPermissionsCa, sec::file::kGovernance, sec::file::kPermissions})
      fs::copy_file(fs::path(self_signed) / f, fs::path(x.forged) / f,
                    fs::copy_options::overwrite_existing);
    return x;
  }();
  return l;
}

/// A copy of the FSM config named `name`, its dds: section set to `dds_yaml`.
std::string config_with(const std::string& name, const std::string& dds_yaml) {
  std::string text = slurp(kConfigDir + "/fsm-pid-alpha.yaml");
  const auto line = text.find("\nname: ");
  text.replace(line + 1, text.find('\n', line + 1) - line - 1, "name: " + name);
  EXPECT_EQ(text.find("\ndds:"), std::string::npos)
      << "the FSM config has a dds: section now: merge";
  text += "\ndds:\n" + dds_yaml;
  const std::string path = tmp(name + ".yaml");
  std::ofstream(path) << text;
  return path;
}

/// nanoloopd with security (its identity: labs().daemon) in the background; SIGTERM at the end.
class Daemon {
 public:
  Daemon(const std::string& name, int domain)
      : process_(config_with(name, "  security:\n    dir: " + labs().daemon + "\n"), domain, name) {
  }

  /// `nanoloop --security ID ARGS` against this daemon.
  [[nodiscard]] Result client(const std::string& identity, const std::string& args,
                              double timeout_s = 5) const {
    return process_.client((identity.empty() ? "" : "--security " + identity + " ") + args +
                           " --timeout " + std::to_string(timeout_s));
  }
  [[nodiscard]] bool ready() const {
    const auto until = Clock::now() + std::chrono::seconds(15);
    while (Clock::now() < until) {
      if (!process_.alive()) return false;
      if (client(labs().observer, "status --json", 1).code == 0) return true;
    }
    return false;
  }
  /// The axis's state as the observer sees it.
  [[nodiscard]] std::string state(const std::string& axis) const {
    const Result r = client(labs().observer, "status --json");
    EXPECT_EQ(r.code, 0) << r.all();
    try {
      const json j = json::parse(r.out);
      for (const json& d : j["daemons"])
        for (const json& a : d["axes"])
          if (a["name"] == axis) return a["state"].get<std::string>();
    } catch (const std::exception& e) {
      ADD_FAILURE() << e.what() << ": " << r.all();
    }
    ADD_FAILURE() << "no axis " << axis << " in " << r.all();
    return "?";
  }
  [[nodiscard]] std::string log() const { return process_.log(); }
  [[nodiscard]] const std::string& name() const { return process_.name(); }

 private:
  nanoloop::test::Daemon process_;
};

/// The Cyclone config of a participant: loopback, plus an identity's security files (none: "").
std::string participant_config(const std::string& identity) {
  if (identity.empty()) return kLoopbackUri;
  return kLoopbackUri + "," + sec::cyclone_security_xml(sec::files_in(identity));
}

/// Runs f in a child process (exit code: f's result; 100 for an exception, printed).
pid_t child(const std::function<int()>& f) {
  fflush(stdout);
  const pid_t pid = fork();
  if (pid == 0) {
    int code = 100;
    try {
      code = f();
    } catch (const std::exception& e) {
      std::fprintf(stderr, "child: %s\n", e.what());
    }
    std::fflush(stdout);
    std::fflush(stderr);
    _exit(code);
  }
  return pid;
}
int wait_child(pid_t pid) {
  int st = 0;
  waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

/// A writer of T, or none when the participant's own permissions refuse it (locally).
template <class T, class Make>
std::optional<dds::Writer<T>> writer_or_none(Make make) {
  try {
    return make();
  } catch (const dds::DdsError& e) {
    if (e.code() != DDS_RETCODE_NOT_ALLOWED_BY_SECURITY) throw;
    return std::nullopt;
  }
}

/// Writes ARM commands for `daemon` (in the default partition and in its request partition),
/// Status of a daemon "ghost" and Replies "forged", every 20 ms, with every writer this
/// participant's permissions allow (a plain participant: all).
void write_for(const dds::Participant& p, const std::string& daemon,
               std::chrono::milliseconds how_long) {
  auto cmd = writer_or_none<nanoloop_msg_Command>(
      [&] { return dds::create_writer<nanoloop_msg_Command>(p); });
  auto cmd_part = writer_or_none<nanoloop_msg_Command>(
      [&] { return dds::create_request_writer<nanoloop_msg_Command>(p, daemon); });
  auto status = writer_or_none<nanoloop_msg_Status>(
      [&] { return dds::create_writer<nanoloop_msg_Status>(p); });
  auto reply =
      writer_or_none<nanoloop_msg_Reply>([&] { return dds::create_writer<nanoloop_msg_Reply>(p); });
  const auto c = std::make_unique<nanoloop_msg_Command>();  // 64 KiB of args
  dds::put(c->daemon, daemon, "daemon");
  dds::put(c->client, "attacker", "client");
  c->kind = nanoloop_msg_ARM;
  dds::put(c->axis, "all", "axis");
  const auto s = std::make_unique<nanoloop_msg_Status>();
  dds::put(s->daemon, "ghost", "daemon");
  s->rate_hz = 50000;
  const auto r = std::make_unique<nanoloop_msg_Reply>();
  dds::put(r->daemon, daemon, "daemon");
  dds::put(r->client, "victim", "client");
  dds::put(r->message, "forged", "message");
  const auto until = Clock::now() + how_long;
  for (std::uint64_t id = 1; Clock::now() < until; ++id) {
    c->request_id = id;
    r->request_id = id;
    if (cmd) cmd->write(*c);
    if (cmd_part) cmd_part->write(*c);
    if (status) status->write(*s);
    if (reply) reply->write(*r);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

// ---------------------------------------------------------------------------------------------

TEST(Security, AnOperatorArmsAndMovesAsWithoutSecurityAnObserverOnlyWatches) {
  Daemon d("sec-op", 191);
  ASSERT_TRUE(d.ready()) << d.log();
  EXPECT_NE(d.log().find("DDS Security: identity"), std::string::npos) << d.log();
  // The observer sees the daemon but its arm is refused by access control: no writer is allowed.
  const Result refused = d.client(labs().observer, "arm");
  EXPECT_EQ(refused.code, 1) << refused.all();
  EXPECT_NE(refused.err.find("refused by access control"), std::string::npos) << refused.all();
  // So is an operator of other daemons (--daemons other-*).
  const Result elsewhere = d.client(labs().op_elsewhere, "arm");
  EXPECT_EQ(elsewhere.code, 1) << elsewhere.all();
  EXPECT_NE(elsewhere.err.find("refused by access control"), std::string::npos) << elsewhere.all();
  EXPECT_EQ(d.state("x"), "DISABLED");
  // The operator of sec-* arms, moves (the step's metrics as today) and sees it running.
  const Result arm = d.client(labs().op, "arm");
  ASSERT_EQ(arm.code, 0) << arm.all() << d.log();
  const Result mv = d.client(labs().op, "move x step:amplitude=1e-4 --settle 0.1 --json");
  ASSERT_EQ(mv.code, 0) << mv.all() << d.log();
  const json m = json::parse(mv.out);
  EXPECT_TRUE(m["axes"].contains("x")) << mv.out;
  EXPECT_EQ(d.state("x"), "RUNNING");
}

TEST(Security, AnUnauthenticatedPeerSeesNothingAndChangesNothing) {
  Daemon d("sec-plain", 192);
  ASSERT_TRUE(d.ready()) << d.log();
  // The plain client: no daemon on the domain.
  const Result st = d.client("", "status --json", 1.5);
  EXPECT_EQ(st.code, 3) << st.all();
  // A raw plain participant: sees no Status, and its ARM commands (both partitions) for 1 s
  // change nothing.
  const pid_t attacker = child([&] {
    const dds::Participant p = dds::make_participant(192, participant_config(""));
    auto status = dds::create_reader<nanoloop_msg_Status>(p);
    write_for(p, d.name(), std::chrono::milliseconds(1000));
    std::size_t seen = 0;
    // Its own "ghost" Status comes back to it locally; the daemon's must not.
    (void)status.take([&](const nanoloop_msg_Status& sample) {
      if (dds::from(sample.daemon) != "ghost") {
        ++seen;
        std::printf("[ measured ] the unauthenticated participant received the Status of %s\n",
                    sample.daemon);
      }
    });
    return seen == 0 ? 0 : 1;
  });
  EXPECT_EQ(wait_child(attacker), 0) << "the unauthenticated participant received Status";
  EXPECT_EQ(d.state("x"), "DISABLED");
  EXPECT_EQ(d.log().find("attacker"), std::string::npos) << d.log();
}

TEST(Security, ForgedStatusAndRepliesNeverReachAClient) {
  Daemon d("sec-forge", 193);
  ASSERT_TRUE(d.ready()) << d.log();
  // An operator's identity may not even create a Status or Reply writer.
  const pid_t local = child([&] {
    const dds::Participant p = dds::make_participant(193, participant_config(labs().op));
    for (int k = 0; k < 2; ++k) {
      try {
        if (k == 0)
          (void)dds::create_writer<nanoloop_msg_Status>(p);
        else
          (void)dds::create_writer<nanoloop_msg_Reply>(p);
        return 1;
      } catch (const dds::DdsError& e) {
        if (e.code() != DDS_RETCODE_NOT_ALLOWED_BY_SECURITY) return 2;
      }
    }
    return 0;
  });
  EXPECT_EQ(wait_child(local), 0) << "an operator created a Status or Reply writer";
  // An observer listens while three forgers write Status "ghost" and Replies: a plain
  // participant, a daemon identity of another lab, and alice's real identity with permissions
  // of a daemon signed by the other lab's CA.
  const pid_t observer = child([&] {
    const dds::Participant p = dds::make_participant(193, participant_config(labs().observer));
    auto status = dds::create_reader<nanoloop_msg_Status>(p);
    auto replies = dds::create_reader<nanoloop_msg_Reply>(p);
    std::size_t real = 0, ghost = 0, forged = 0;
    const auto until = Clock::now() + std::chrono::milliseconds(2500);
    while (Clock::now() < until) {
      (void)status.take(
          [&](const nanoloop_msg_Status& s) { (dds::from(s.daemon) == "ghost" ? ghost : real)++; });
      (void)replies.take(
          [&](const nanoloop_msg_Reply& r) { forged += dds::from(r.message) == "forged"; });
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    std::printf("[ measured ] observer: %zu real Status, %zu ghost Status, %zu forged Replies\n",
                real, ghost, forged);
    return real > 0 && ghost == 0 && forged == 0 ? 0 : 1;
  });
  std::vector<pid_t> forgers;
  for (const std::string& id : {std::string(), labs().mallory_daemon, labs().forged})
    forgers.push_back(child([&, id] {
      const dds::Participant p = dds::make_participant(193, participant_config(id));
      write_for(p, d.name(), std::chrono::milliseconds(2000));
      return 0;
    }));
  for (pid_t f : forgers) EXPECT_EQ(wait_child(f), 0) << "a forger failed";
  EXPECT_EQ(wait_child(observer), 0) << "the observer saw a forged sample, or no real Status";
  // The client as built: only the real daemon, no ghost.
  const Result ghost = run(kClientBin + " --security " + labs().observer +
                           " status --daemon ghost --timeout 1 --domain 193");
  EXPECT_EQ(ghost.code, 3) << ghost.all();
  EXPECT_EQ(d.state("x"), "DISABLED");
}

TEST(Security, AnExpiredOrForeignCertificateIsRefused) {
  // Our check names the file and the date.
  const std::vector<sec::FileProblem> ps = sec::check_files(sec::files_in(labs().expired));
  ASSERT_FALSE(ps.empty());
  EXPECT_EQ(ps.front().key, "certificate");
  EXPECT_NE(ps.front().problem.find("expired on"), std::string::npos) << ps.front().problem;
  Daemon d("sec-expired", 194);
  ASSERT_TRUE(d.ready()) << d.log();
  const Result expired = d.client(labs().expired, "arm");
  EXPECT_EQ(expired.code, 2) << expired.all();
  EXPECT_NE(expired.err.find("identity.pem: expired on"), std::string::npos) << expired.all();
  // Cyclone itself, given the expired identity without our check, refuses the participant.
  const pid_t raw = child([&] {
    try {
      const dds::Participant p = dds::make_participant(194, participant_config(labs().expired));
      return 1;
    } catch (const dds::DdsError&) {
      return 0;
    }
  });
  EXPECT_EQ(wait_child(raw), 0) << "Cyclone accepted an expired identity";
  // An identity of another lab, consistent in itself: the daemon never lets it in.
  const Result foreign = d.client(labs().mallory, "status --json", 1.5);
  EXPECT_EQ(foreign.code, 3) << foreign.all();
  const pid_t intruder = child([&] {
    const dds::Participant p = dds::make_participant(194, participant_config(labs().mallory));
    write_for(p, d.name(), std::chrono::milliseconds(800));
    return 0;
  });
  EXPECT_EQ(wait_child(intruder), 0);
  EXPECT_EQ(d.state("x"), "DISABLED");
}

}  // namespace
