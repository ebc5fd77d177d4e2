// The `nanoloop` client driving nanoloopd over DDS, both as built, on loopback: what a lab checks.
// Every process uses config/cyclonedds-loopback.xml (CYCLONEDDS_URI, set once for the test
// program and inherited); each test has its own domain id, so a daemon left over by one test
// cannot answer another.
//
// Domain ids:
// - 211: step on the FSM at 50 kHz, the overshoot and settling time `nanoloop simulate` predicts
// - 212: 35 Hz triangle on the piezo stage with 2DOF-PI2D, the RMS error simulate predicts
// - 213: telemetry at full rate, no sequence gap on loopback
// - 214: bad commands, table-driven, each rejected with its message, nothing changed
// - 215: two daemons on one domain, each obeys only its own setpoints
// - 216: a client killed mid-trajectory does not disturb the loop
// - 217: a killed daemon is seen LOST by `nanoloop status` through the Status deadline
// - 218: a stalled client (SIGSTOP) costs the daemon nothing and counts what it lost
// - 219: `select` replaces the piezo's 2DOF-PI2D by PVPF in the running daemon
// - 227: --daemon, --domain, --timeout before the verb as after it, and from the environment
// - 220: a move that trips: reported by the client, logged by the daemon, in its stats
// - 224: the control lease: refused while another works, expiry of a killed holder, --steal
// - 226: `identify` over DDS recovers the simulated FSM's plant, as offline does
// - 228: `identify` refusals, and Ctrl-C stops the run bumplessly
// - 180: a move on an axis with model-inversion feedforward: the error simulate predicts
// - 195: a circle on two axes with model-inversion feedforward: both tables on, 5x below feedback
// - 196: a one-axis triangle with model-inversion feedforward: on a whole period, 5x below feedback
// - 230: `autotune --apply` swaps the measured design in; refused below the floors, nothing sent
// (229: tests/integration/dds/test_client_telemetry.cpp, a domain with no daemon.)
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <complex>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "support/dds_daemon.hpp"
#include "support/ident_fsm.hpp"
#include "support/loop_prediction.hpp"
#include "support/run_command.hpp"
#include "support/version_check.hpp"
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

using nanoloop::test::config_copy;
using nanoloop::test::Daemon;
using nanoloop::test::kClientBin;
using nanoloop::test::kConfigDir;
using nanoloop::test::kDaemonBin;
using nanoloop::test::parse;
using nanoloop::test::slurp;
using Result = nanoloop::test::CommandResult;

std::string tmp(const std::string& name) { return nanoloop::test::dds_tmp(name); }

Result run(const std::string& cmd) { return nanoloop::test::run_command(cmd); }

/// A client process in the background (to kill it), stdout to a file.
pid_t spawn(const std::vector<std::string>& args, const std::string& out) {
  unlink(out.c_str());  // not a previous run's: the child creates it when it gets to it
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fd, 1);
    const int efd = open((out + ".err").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(efd, 2);
    std::vector<char*> argv;
    argv.push_back(const_cast<char*>(kClientBin.c_str()));
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(kClientBin.c_str(), argv.data());
    _exit(127);
  }
  return pid;
}

std::string fmt(double v) {
  std::array<char, 32> b{};
  std::snprintf(b.data(), b.size(), "%.6g", v);
  return b.data();
}

/// Printed (and in the XML report): the numbers a reader of the test log wants to see.
void measured(const std::string& what, const std::string& value) {
  ::testing::Test::RecordProperty(what, value);
  std::printf("[ measured ] %s: %s\n", what.c_str(), value.c_str());
}

const json& axis_of(const json& status, const std::string& axis) {
  for (const json& a : status["axes"])
    if (a["name"] == axis) return a;
  static const json none = json::object();
  ADD_FAILURE() << "no axis " << axis << " in " << status.dump();
  return none;
}

// ---------------------------------------------------------------------------------------------

TEST(ClientDds, FsmStepOverDdsGivesTheOvershootAndSettlingTimeSimulatePredicts) {
  const std::string cfg = config_copy("fsm-pid-alpha.yaml", "fsm-step");
  Daemon d(cfg, 211, "fsm-step");
  ASSERT_TRUE(d.ready()) << d.log();
  const Result arm = d.client("arm");
  ASSERT_EQ(arm.code, 0) << arm.all();
  const Result mv = d.client("move x step:amplitude=1e-4 --settle 0.1 --json");
  ASSERT_EQ(mv.code, 0) << mv.all() << d.log();
  const json m = parse(mv);
  const Result sim = run(kClientBin + " simulate --config " + cfg +
                         " --trajectory step:amplitude=1e-4 --duration 0.1 --json");
  ASSERT_EQ(sim.code, 0) << sim.all();
  const json s = parse(sim);
  const json& mx = m["axes"]["x"];
  const json& sx = s["axes"]["x"];
  // The loop is cycle-driven on the simulated plant (a skipped period does not advance it), so
  // the daemon's step is the simulator's, sample for sample. What differs is where each starts:
  // simulate from a plant at rest, the daemon from a loop that has held 0 for a while (quantised by
  // the 16-bit sensor). Allowed: 0.2 % of the step in overshoot (the 16-bit sensor's quantum is 0.3
  // urad, 0.3 % of the step), one sample (20 us) in settling time.
  measured("overshoot_pct daemon / simulate",
           mx["overshoot_pct"].dump() + " / " + sx["overshoot_pct"].dump());
  measured("settling_time_ms daemon / simulate",
           mx["settling_time_ms"].dump() + " / " + sx["settling_time_ms"].dump());
  EXPECT_EQ(m["samples"], 5000) << mv.out;
  EXPECT_EQ(m["lost_samples"], 0) << mv.out;
  EXPECT_NEAR(mx["overshoot_pct"].get<double>(), sx["overshoot_pct"].get<double>(), 0.2)
      << mv.out << sim.out;
  EXPECT_NEAR(mx["settling_time_ms"].get<double>(), sx["settling_time_ms"].get<double>(), 0.02)
      << mv.out << sim.out;
  // And both are the step analysis predicts for the config (support/loop_prediction.hpp).
  const nanoloop::daemon::test::OvershootPrediction want =
      nanoloop::daemon::test::fsm_step_overshoot(nanoloop::daemon::load_config(cfg), "x", 1e-4);
  EXPECT_NEAR(mx["overshoot_pct"].get<double>(), want.pct, want.tolerance_pct);
  // The same keys as `nanoloop simulate --json`.
  for (const char* k :
       {"overshoot_pct", "settling_time_ms", "rms_error", "max_error", "final_error"})
    EXPECT_TRUE(mx.contains(k)) << k;
  EXPECT_NEAR(mx["rms_error"].get<double>(), sx["rms_error"].get<double>(),
              0.02 * sx["rms_error"].get<double>());
}

TEST(ClientDds, PiezoPi2dTriangleAt35HzHasTheRmsErrorSimulatePredicts) {
  // The config as the lab runs it (its realtime block is made for this VM).
  const std::string cfg = config_copy("piezo-pi2d.yaml", "piezo-tri");
  Daemon d(cfg, 212, "piezo-tri");
  ASSERT_TRUE(d.ready()) << d.log();
  {
    const Result r = d.client("arm x");
    ASSERT_EQ(r.code, 0) << r.all() << d.log();
  }
  // 7 periods: the first is the transient both leave out, then 6 whole periods.
  const std::string spec = "triangle:amplitude=5e-6,freq=35";
  const double duration = 0.2;
  const std::string csv = tmp("triangle_inversion.csv");
  const Result mv = d.client("move x " + spec + " --for 0.2 --csv " + csv + " --json");
  ASSERT_EQ(mv.code, 0) << mv.all() << d.log();
  const Result sim = run(kClientBin + " simulate --config " + cfg + " --trajectory " + spec +
                         " --duration 0.2 --json");
  ASSERT_EQ(sim.code, 0) << sim.all();
  const json m = parse(mv);
  const json s = parse(sim);
  EXPECT_EQ(m["samples"], static_cast<int>(duration * 30000)) << mv.out;
  EXPECT_EQ(m["lost_samples"], 0);
  const double rms = m["axes"]["x"]["rms_error"].get<double>();
  const double rms_sim = s["axes"]["x"]["rms_error"].get<double>();
  // Cycle-driven too; the start state differs (a loop holding 0 vs a plant at rest), but the
  // first period, where that shows, is left out of both: 1 % covers it.
  measured("triangle 35 Hz rms_error daemon / simulate [m]", fmt(rms) + " / " + fmt(rms_sim));
  EXPECT_NEAR(rms, rms_sim, 0.01 * rms_sim) << mv.out << sim.out;
  EXPECT_GT(rms, 0.0);
  // `move` stopped the periodic trajectory after --for: the axis holds still.
  const json st = d.status();
  EXPECT_EQ(axis_of(st, "x")["state"], "RUNNING");
}

// Paper 002's comparison, live: the daemon runs 2DOF-PI2D, `select` swaps PVPF in from its
// config, and the same 35 Hz triangle then tracks as simulate predicts for the PVPF config
// (both configs drive the same simulated stage), worse than PI2D as the paper measured.
TEST(ClientDds, SelectSwapsInAnotherMethodAndTheLoopTracksAsThatConfigPredicts) {
  const std::string cfg = config_copy("piezo-pi2d.yaml", "piezo-select");
  const std::string pvpf = config_copy("piezo-pvpf.yaml", "piezo-select-pvpf");
  Daemon d(cfg, 219, "piezo-select");
  ASSERT_TRUE(d.ready()) << d.log();
  {
    const Result r = d.client("arm x");
    ASSERT_EQ(r.code, 0) << r.all() << d.log();
  }
  EXPECT_EQ(axis_of(d.status(), "x")["controller"], "pi2d");
  const Result sel = d.client("select x --from-config " + pvpf);
  ASSERT_EQ(sel.code, 0) << sel.all() << d.log();
  EXPECT_NE(sel.out.find("ok: x pi2d -> pvpf: new controller swapped in"), std::string::npos)
      << sel.all();
  {
    const json st = d.status();
    EXPECT_EQ(axis_of(st, "x")["controller"], "pvpf");
    EXPECT_EQ(axis_of(st, "y")["controller"], "pi2d");
    EXPECT_EQ(axis_of(st, "x")["state"], "RUNNING");  // bumpless: no trip on the swap
  }
  const std::string spec = "triangle:amplitude=5e-6,freq=35";
  const std::string csv = tmp("triangle_inversion.csv");
  const Result mv = d.client("move x " + spec + " --for 0.2 --csv " + csv + " --json");
  ASSERT_EQ(mv.code, 0) << mv.all() << d.log();
  const auto sim_rms = [&](const std::string& config) {
    const Result r = run(kClientBin + " simulate --config " + config + " --trajectory " + spec +
                         " --duration 0.2 --json");
    EXPECT_EQ(r.code, 0) << r.all();
    return parse(r)["axes"]["x"]["rms_error"].get<double>();
  };
  const double rms = parse(mv)["axes"]["x"]["rms_error"].get<double>();
  const double rms_pvpf = sim_rms(pvpf);
  const double rms_pi2d = sim_rms(cfg);
  measured("triangle 35 Hz rms_error after select: daemon / simulate pvpf / simulate pi2d [m]",
           fmt(rms) + " / " + fmt(rms_pvpf) + " / " + fmt(rms_pi2d));
  EXPECT_NEAR(rms, rms_pvpf, 0.01 * rms_pvpf) << mv.out;
  EXPECT_GT(rms, 2.0 * rms_pi2d);  // paper 002 Table 1 at 35 Hz: 0.73 vs 0.27 um
  // A controller the config reader refuses changes nothing, and says why.
  const std::string bad = tmp("bad-controller.yaml");
  std::ofstream(bad) << "method: pvpf\ndelay: 1e-4\n";
  const Result r = d.client("select x " + bad);
  EXPECT_EQ(r.code, 1) << r.all();
  EXPECT_NE(r.err.find("missing required key 'modes'"), std::string::npos) << r.all();
  EXPECT_EQ(axis_of(d.status(), "x")["controller"], "pvpf");
}

TEST(ClientDds, TelemetryAtFullRateHasNoSequenceGapOnLoopback) {
  const std::string cfg = config_copy("fsm-pid-alpha.yaml", "fsm-rec");
  Daemon d(cfg, 213, "fsm-rec");
  ASSERT_TRUE(d.ready()) << d.log();
  {
    const Result r = d.client("arm");
    ASSERT_EQ(r.code, 0) << r.all() << d.log();
  }
  const std::string csv = tmp("record.csv");
  const double seconds = 10.0;  // 500 000 samples
  const Result r = d.client("record --duration 10 --timeout 5 --csv " + csv + " --json");
  ASSERT_EQ(r.code, 0) << r.all() << d.log();
  const json j = parse(r);
  measured("record 10 s at 50 kHz: samples, lost, gaps, lost in the daemon's ring",
           j["samples"].dump() + ", " + j["lost_samples"].dump() + ", " + j["gaps"].dump() + ", " +
               j["daemon_telemetry_dropped"].dump());
  EXPECT_EQ(j["samples"], static_cast<int>(seconds * 50000)) << r.out;
  // A loss here is either on the wire or in the daemon's telemetry ring (a publisher thread
  // starved of CPU); daemon_telemetry_dropped tells which.
  EXPECT_EQ(j["lost_samples"], 0) << r.out;
  EXPECT_EQ(j["gaps"], 0) << r.out;
  EXPECT_EQ(j["seq_backwards"], 0) << r.out;
  EXPECT_NEAR(j["rate_hz"].get<double>(), 50000.0, 1.0) << r.out;
  EXPECT_EQ(j["last_seq"].get<std::uint64_t>() - j["first_seq"].get<std::uint64_t>() + 1,
            j["samples"].get<std::uint64_t>());
  std::ifstream f(csv);
  std::string header, line, comments;
  std::getline(f, header);
  EXPECT_EQ(header,
            "seq,t_s,x_reference,x_measurement,x_error,x_output,x_state,y_reference,y_measurement,"
            "y_error,y_output,y_state");
  std::size_t lines = 0;
  while (std::getline(f, line)) {
    if (line.rfind('#', 0) == 0) {
      EXPECT_EQ(lines, 0u) << "the '#' block comes before the samples";
      comments += line + "\n";
    } else {
      ++lines;
    }
  }
  EXPECT_EQ(lines, j["samples"].get<std::size_t>());
  // The block names the daemon, the units from its channels (the FSM's angle in rad, coil
  // current in A) and what the state numbers mean.
  EXPECT_NE(comments.find("# nanoloop record: daemon 'fsm-rec'"), std::string::npos) << comments;
  EXPECT_NE(comments.find(
                "# x: x_reference, x_measurement, x_error [rad] (angle); x_output [A] (current)"),
            std::string::npos)
      << comments;
  EXPECT_NE(comments.find("# *_state: axis state, 0 DISABLED, 1 ARMED, 2 RUNNING, 3 FAULT"),
            std::string::npos)
      << comments;
  // --csv -: the CSV on standard output (0.1 s: 5000 samples), the summary on standard error.
  const Result out = d.client("record --duration 0.1 --csv -");
  ASSERT_EQ(out.code, 0) << out.all();
  EXPECT_EQ(out.out.rfind("seq,t_s,x_reference,", 0), 0u) << out.out.substr(0, 200);
  std::size_t data = 0;
  std::stringstream ss(out.out);
  while (std::getline(ss, line))
    if (!line.empty() && line[0] != '#') ++data;
  EXPECT_EQ(data, 5000u + 1u) << "the names line and 5000 samples";
  EXPECT_NE(out.err.find("samples over 0.1 s (50000 Hz) to standard output"), std::string::npos)
      << out.err;
}

TEST(ClientDds, EveryKindOfBadCommandIsRejectedWithItsMessageAndChangesNothing) {
  const std::string cfg = config_copy("fsm-pid-alpha.yaml", "fsm-bad");
  Daemon d(cfg, 214, "fsm-bad");
  ASSERT_TRUE(d.ready()) << d.log();
  {
    const Result r = d.client("arm x");
    ASSERT_EQ(r.code, 0) << r.all() << d.log();
  }  // y stays DISABLED: the wrong-state cases use it
  const json before = d.status();
  ASSERT_EQ(axis_of(before, "x")["state"], "RUNNING");
  ASSERT_EQ(axis_of(before, "y")["state"], "DISABLED");

  struct Case {
    const char* what;
    std::string args;
    int exit_code;
    std::string message;
    bool judged_by_daemon;    ///< counted in Status.commands_rejected
    std::string daemon = {};  ///< --daemon; empty: the one under test
  };
  const std::vector<Case> cases = {
      // The daemon is the one judge of a setpoint and answers it (nanoloop.idl, Setpoint).
      {"NaN setpoint", "setpoint x nan", 1, "setpoint x value: nan is not a finite number", true},
      {"Inf setpoint", "setpoint x inf", 1, "setpoint x value: inf is not a finite number", true},
      {"out-of-range setpoint", "setpoint x 0.5", 1,
       "setpoint x value: 0.5 is outside the reference limits", true},
      {"setpoint on an unknown axis", "setpoint z 0", 1, "axis 'z' is not one of x, y", true},
      {"setpoint on a DISABLED axis", "setpoint y 1e-5", 1,
       "setpoint y: the axis is DISABLED, RUNNING is needed (arm it first)", true},
      {"setpoint value not a number", "setpoint x 1e-4m", 2,
       "setpoint x value: '1e-4m' is not a number", false},
      {"trajectory on an unknown axis", "move z step:amplitude=1e-4", 1,
       "axis 'z' is not one of x, y", true},
      {"trajectory on a DISABLED axis", "move y step:amplitude=1e-4", 1,
       "the axis is DISABLED, RUNNING is needed", true},
      {"out-of-range trajectory", "move x step:amplitude=0.1", 1, "outside the reference limits",
       true},
      {"malformed trajectory kind", "move x wobble:amplitude=1e-4", 1, "wobble", true},
      {"trajectory with a NaN", "move x sine:amplitude=1e-4,freq=nan", 1, "freq", true},
      {"circle on one axis", "move x circle:radius=1e-4,freq=10", 1, "a circle moves two axes",
       true},
      {"unknown tune key", "tune x bogus=1", 1, "'bogus' is not a pid-alpha parameter", true},
      {"tune value not allowed", "tune x fc-hz=-400", 1, "fc-hz -400 is not allowed", true},
      {"tune value not a number", "tune x alpha=three", 1, "'three' is not a number", true},
      // The stability gate: 3 kHz against 100 us of dead time is unstable; --force does not help.
      {"tune to an unstable loop", "tune x fc-hz=3000", 1,
       "refused by the stability gate, the running controller is unchanged: unstable", true},
      {"tune to an unstable loop, forced", "tune x fc-hz=3000 --force", 1, "(unstable)", true},
      {"tune to a low margin", "tune x fc-hz=1000", 1, "margins below the floors: phase margin",
       true},
      {"empty reference limits", "limits x reference=1e-3,-1e-3", 1, "is empty", true},
      {"limits wider than the config", "limits x reference=-1,1", 1, "out-of-range", true},
      {"arm an unknown axis", "arm q", 1, "axis 'q' is not one of x, y", true},
      {"unknown daemon", "arm --timeout 0.5", 3,
       "no reply from daemon 'nosuch' on domain 214 within 0.5 s — is nanoloopd running? (status "
       "shows the daemons it can see)",
       false, "nosuch"},
  };
  std::uint64_t judged = 0;
  for (const Case& c : cases) {
    const Result r = run(kClientBin + " " + c.args + " --domain 214 --daemon " +
                         (c.daemon.empty() ? d.name() : c.daemon));
    EXPECT_EQ(r.code, c.exit_code) << c.what << ": " << r.all();
    EXPECT_NE(r.err.find(c.message), std::string::npos)
        << c.what << ": expected '" << c.message << "' in " << r.all();
    if (c.judged_by_daemon) ++judged;
  }
  const json after = d.status();
  for (const char* axis : {"x", "y"}) {
    const json& a = axis_of(before, axis);
    const json& b = axis_of(after, axis);
    EXPECT_EQ(b["state"], a["state"]) << axis;
    EXPECT_EQ(b["fault"], a["fault"]) << axis;
    EXPECT_EQ(b["reference"].get<double>(), a["reference"].get<double>()) << axis;
  }
  EXPECT_EQ(after["trips"], before["trips"]);
  EXPECT_EQ(after["commands_rejected"].get<std::uint64_t>() -
                before["commands_rejected"].get<std::uint64_t>(),
            judged);
  EXPECT_TRUE(after["alive"].get<bool>());
}

TEST(ClientDds, TwoDaemonsOnOneDomainEachObeyOnlyTheirOwnSetpoints) {
  // Two loops on one PC: 10 kHz, sleeping waits, so that they share the RT CPU without overruns.
  const std::vector<std::pair<std::string, std::string>> edits = {
      {"rate-hz: 50000", "rate-hz: 10000"}, {"wait: hybrid", "wait: sleep"}};
  Daemon a(config_copy("fsm-pid-alpha.yaml", "alpha", edits), 215, "alpha");
  Daemon b(config_copy("fsm-pid-alpha.yaml", "beta", edits), 215, "beta");
  ASSERT_TRUE(a.ready()) << a.log();
  ASSERT_TRUE(b.ready()) << b.log();
  // Without --daemon the client will not guess between two.
  const Result guess = run(kClientBin + " arm --domain 215");
  EXPECT_EQ(guess.code, 2) << guess.all();
  EXPECT_NE(guess.err.find("2 daemons on domain 215 (alpha, beta): say which with --daemon NAME"),
            std::string::npos)
      << guess.all();
  {
    const Result r = a.client("arm");
    ASSERT_EQ(r.code, 0) << r.all() << a.log();
  }
  {
    const Result r = b.client("arm");
    ASSERT_EQ(r.code, 0) << r.all() << b.log();
  }
  const Result sa = a.client("setpoint x 1e-4");
  ASSERT_EQ(sa.code, 0) << sa.all();
  const Result sb = b.client("setpoint x -2e-4");
  ASSERT_EQ(sb.code, 0) << sb.all();
  const Result sy = b.client("setpoint y 3e-4");
  ASSERT_EQ(sy.code, 0) << sy.all();
  const json ja = a.status();
  const json jb = b.status();
  EXPECT_EQ(axis_of(ja, "x")["reference"].get<double>(), 1e-4);
  EXPECT_EQ(axis_of(ja, "y")["reference"].get<double>(), 0.0);
  EXPECT_EQ(axis_of(jb, "x")["reference"].get<double>(), -2e-4);
  EXPECT_EQ(axis_of(jb, "y")["reference"].get<double>(), 3e-4);
  // The loops follow them (within a few settling times: a skipped period does not advance the
  // loop, so on a busy machine its time runs behind the wall clock).
  const auto settles = [](const Daemon& d, double target) {
    double y = NAN;
    for (const auto until = Clock::now() + std::chrono::seconds(3); Clock::now() < until;) {
      y = axis_of(d.status(), "x")["measurement"].get<double>();
      if (std::abs(y - target) < 5e-6) break;
    }
    return y;
  };
  EXPECT_NEAR(settles(a, 1e-4), 1e-4, 5e-6);
  EXPECT_NEAR(settles(b, -2e-4), -2e-4, 5e-6);
  // Both seen by one status.
  const Result all = run(kClientBin + " status --json --domain 215");
  ASSERT_EQ(all.code, 0) << all.all();
  EXPECT_EQ(parse(all)["daemons"].size(), 2u) << all.out;
}

TEST(ClientDds, AClientKilledMidTrajectoryDoesNotDisturbTheLoop) {
  const std::string cfg = config_copy("fsm-pid-alpha.yaml", "fsm-kill-client");
  Daemon d(cfg, 216, "fsm-kill-client");
  ASSERT_TRUE(d.ready()) << d.log();
  {
    const Result r = d.client("arm");
    ASSERT_EQ(r.code, 0) << r.all() << d.log();
  }
  const json before = d.status();
  const pid_t c = spawn({"move", "x", "triangle:amplitude=1e-4,freq=20", "--for", "5", "--domain",
                         "216", "--daemon", d.name()},
                        tmp("killed_client.out"));
  // Killed mid-move: after the daemon accepted the trajectory (the client prints the reply).
  for (const auto until = Clock::now() + std::chrono::seconds(10);
       Clock::now() < until &&
       slurp(tmp("killed_client.out")).find(": ok: x triangle") == std::string::npos;)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_NE(slurp(tmp("killed_client.out")).find(": ok: x triangle"), std::string::npos)
      << slurp(tmp("killed_client.out")) << slurp(tmp("killed_client.out.err")) << d.log();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  ASSERT_EQ(waitpid(c, nullptr, WNOHANG), 0)
      << "the client ended early: " << slurp(tmp("killed_client.out"));
  kill(c, SIGKILL);
  waitpid(c, nullptr, 0);
  // The trajectory is the loop's, not the client's: it goes on, and the loop keeps its period.
  const std::string csv = tmp("after_kill.csv");
  const Result r = d.client("record --duration 0.5 --axis x --csv " + csv + " --json");
  ASSERT_EQ(r.code, 0) << r.all();
  EXPECT_EQ(parse(r)["lost_samples"], 0) << r.out;
  std::ifstream f(csv);
  std::string line;
  std::getline(f, line);
  double lo = 1, hi = -1, emax = 0;
  while (std::getline(f, line)) {
    if (line.rfind('#', 0) == 0) continue;  // the header block
    std::stringstream ss(line);
    std::string cell;
    std::vector<double> v;
    while (std::getline(ss, cell, ',')) v.push_back(std::strtod(cell.c_str(), nullptr));
    lo = std::min(lo, v[2]);
    hi = std::max(hi, v[2]);
    emax = std::max(emax, std::abs(v[4]));
  }
  EXPECT_NEAR(hi - lo, 2e-4, 1e-5) << "the triangle's full swing in 0.5 s (10 periods)";
  EXPECT_LT(emax, 0.1e-4) << "and the loop still tracks it";
  const json after = d.status();
  measured("overruns before / after the killed client",
           before["overruns"].dump() + " / " + after["overruns"].dump());
  measured("triangle swing / max |error| after the kill [rad]", fmt(hi - lo) + " / " + fmt(emax));
  EXPECT_EQ(axis_of(after, "x")["state"], "RUNNING");
  EXPECT_EQ(axis_of(after, "x")["fault"], "none");
  EXPECT_EQ(after["trips"], before["trips"]);
  EXPECT_TRUE(after["alive"].get<bool>());
  // Another client takes over: the killed one's lease has not expired yet (2 s), so it steals
  // it, with the reason, and stops the trajectory.
  const Result stop = d.client("stop x --steal 'the client that moved x was killed'");
  EXPECT_EQ(stop.code, 0) << stop.all();
}

// One operator at a time: while a client works (a move holds the control lease and renews it),
// another is refused with who holds it; a holder killed with -9 loses it after 2 s, logged, with
// the loop unchanged; --steal takes a held lease over, logged with the reason.
TEST(ClientDds, TheControlLeaseLetsOneOperatorWorkAndStealAndExpiryAreLogged) {
  const std::string cfg = config_copy("fsm-pid-alpha.yaml", "fsm-lease");
  Daemon d(cfg, 224, "fsm-lease");
  ASSERT_TRUE(d.ready()) << d.log();
  ASSERT_EQ(d.client("arm").code, 0) << d.log();  // acquired, released when it ended
  std::array<char, 256> host{};
  ASSERT_EQ(gethostname(host.data(), host.size() - 1), 0);
  const auto holder = [&](const std::string& out) {
    const pid_t c = spawn({"move", "x", "triangle:amplitude=1e-4,freq=20", "--for", "5", "--domain",
                           "224", "--daemon", d.name()},
                          out);
    for (const auto until = Clock::now() + std::chrono::seconds(10);
         Clock::now() < until && slurp(out).find(": ok: x triangle") == std::string::npos;)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    EXPECT_NE(slurp(out).find(": ok: x triangle"), std::string::npos) << slurp(out + ".err");
    return c;
  };
  const pid_t first = holder(tmp("lease_holder.out"));
  const Result refused = d.client("stop x");
  EXPECT_EQ(refused.code, 1) << refused.all();
  EXPECT_NE(refused.all().find(std::string("controlled by ") + host.data()), std::string::npos)
      << refused.all();
  EXPECT_NE(refused.all().find(std::string(" on host ") + host.data() + " since "),
            std::string::npos)
      << refused.all();
  // Killed: nobody renews its lease; 2 s later it expires and nothing in the loop changes.
  kill(first, SIGKILL);
  waitpid(first, nullptr, 0);
  for (const auto until = Clock::now() + std::chrono::seconds(5);
       Clock::now() < until &&
       d.log().find(" expired: not renewed for 2000 ms") == std::string::npos;)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_NE(d.log().find(" expired: not renewed for 2000 ms"), std::string::npos) << d.log();
  const json after = d.status();
  EXPECT_EQ(axis_of(after, "x")["state"], "RUNNING");
  EXPECT_EQ(after["trips"], 0);
  // A held lease taken over: refused without a reason-carrying --steal, then logged with it.
  const pid_t second = holder(tmp("lease_holder2.out"));
  const Result stolen = d.client("stop x --steal 'holder left the lab'");
  EXPECT_EQ(stolen.code, 0) << stolen.all();
  EXPECT_NE(d.log().find("control lease taken over by "), std::string::npos) << d.log();
  EXPECT_NE(d.log().find(": reason: holder left the lab"), std::string::npos) << d.log();
  kill(second, SIGKILL);
  waitpid(second, nullptr, 0);
}

// Telemetry is best-effort: a consumer that stops reading (here SIGSTOP for 1.5 s: a laptop
// that sleeps, a debugger, a swapping analysis script) loses samples in its own socket and
// history, never holds up the daemon's publisher, and the sequence numbers say exactly how many
// it lost.
TEST(ClientDds, AStalledClientCostsTheDaemonNothingAndCountsWhatItLost) {
  const std::string cfg = config_copy("fsm-pid-alpha.yaml", "fsm-stall");
  Daemon d(cfg, 218, "fsm-stall");
  ASSERT_TRUE(d.ready()) << d.log();
  {
    const Result r = d.client("arm");
    ASSERT_EQ(r.code, 0) << r.all() << d.log();
  }
  const json before = d.status();
  const std::string out = tmp("stalled_record.out");
  const pid_t c = spawn({"record", "--duration", "3", "--csv", tmp("stalled.csv"), "--json",
                         "--domain", "218", "--daemon", d.name(), "--timeout", "5"},
                        out);
  std::this_thread::sleep_for(std::chrono::milliseconds(700));
  ASSERT_EQ(kill(c, SIGSTOP), 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  const json during = d.status();  // another client, while this one is stopped
  ASSERT_EQ(kill(c, SIGCONT), 0);
  int st = 0;
  pid_t done = 0;
  for (const auto until = Clock::now() + std::chrono::seconds(20);
       Clock::now() < until && (done = waitpid(c, &st, WNOHANG)) == 0;)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  if (done == 0) {
    kill(c, SIGKILL);
    waitpid(c, nullptr, 0);
    FAIL() << "record did not finish after SIGCONT: " << slurp(out) << slurp(out + ".err");
  }
  ASSERT_TRUE(WIFEXITED(st)) << slurp(out + ".err");
  EXPECT_EQ(WEXITSTATUS(st), 0) << slurp(out) << slurp(out + ".err");  // 4 only with --fail-on-loss
  const json j = json::parse(slurp(out));
  measured("stalled client: samples, lost, gaps; daemon ring drops",
           j["samples"].dump() + ", " + j["lost_samples"].dump() + ", " + j["gaps"].dump() + "; " +
               j["daemon_telemetry_dropped"].dump());
  // What it got and what it lost add up to every sample the daemon sent in the span.
  EXPECT_EQ(j["samples"].get<std::uint64_t>() + j["lost_samples"].get<std::uint64_t>(),
            j["last_seq"].get<std::uint64_t>() - j["first_seq"].get<std::uint64_t>() + 1)
      << slurp(out);
  // The daemon never waited: its ring never filled, no trip, its Status kept coming meanwhile.
  EXPECT_EQ(j["daemon_telemetry_dropped"], 0) << slurp(out);
  EXPECT_EQ(during["telemetry_dropped"], before["telemetry_dropped"]);
  EXPECT_TRUE(during["alive"].get<bool>());
  EXPECT_GT(during["cycles"].get<std::uint64_t>(), before["cycles"].get<std::uint64_t>() + 50000);
  const json after = d.status();
  EXPECT_EQ(after["trips"], before["trips"]);
  EXPECT_EQ(axis_of(after, "x")["state"], "RUNNING");
  EXPECT_EQ(axis_of(after, "y")["state"], "RUNNING");
}

TEST(ClientDds, AKilledDaemonIsSeenLostByStatusThroughTheDeadline) {
  const std::string cfg = config_copy("fsm-pid-alpha.yaml", "fsm-dies");
  Daemon d(cfg, 217, "fsm-dies");
  ASSERT_TRUE(d.ready()) << d.log();
  const std::string out = tmp("watch.jsonl");
  const pid_t w = spawn(
      {"status", "--watch", "--json", "--interval", "0.1", "--domain", "217", "--daemon", d.name()},
      out);
  // One JSON line per refresh; this daemon's `lost` in each.
  const auto states = [&] {
    std::vector<std::pair<bool, double>> v;  // lost, status_age_s
    std::ifstream f(out);
    std::string line;
    while (std::getline(f, line)) {
      json j;
      try {
        j = json::parse(line);
      } catch (const std::exception&) {
        break;  // a line being written
      }
      for (const json& x : j["daemons"])
        if (x["name"] == d.name())
          v.emplace_back(x["lost"].get<bool>(), x["status_age_s"].get<double>());
    }
    return v;
  };
  const auto wait_for =
      [&](const std::function<bool(const std::vector<std::pair<bool, double>>&)>& f) {
        for (const auto until = Clock::now() + std::chrono::seconds(10); Clock::now() < until;) {
          if (f(states())) return true;
          std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        return false;
      };
  // Seen alive for a few refreshes (the last one before the kill alive: a machine busy enough
  // to hold the watcher off the CPU for the deadline makes it flicker LOST, which is right)...
  ASSERT_TRUE(wait_for([](const auto& v) {
    std::size_t alive = 0;
    for (const auto& [lost, age] : v) alive += lost ? 0 : 1;
    return alive >= 5 && !v.back().first;
  })) << slurp(out);
  d.kill_hard();
  const auto killed = Clock::now();
  const std::size_t before_kill = states().size();
  // ...then LOST once the 500 ms Status deadline has passed without a sample, and LOST after.
  EXPECT_TRUE(wait_for([&](const auto& v) { return v.size() > before_kill && v.back().first; }))
      << slurp(out);
  const double detected_s = std::chrono::duration<double>(Clock::now() - killed).count();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  kill(w, SIGINT);
  int st = 0;
  ASSERT_EQ(waitpid(w, &st, 0), w);
  EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << "Ctrl-C ends --watch cleanly: " << st;
  const auto v = states();
  ASSERT_GT(v.size(), before_kill + 3) << slurp(out);
  EXPECT_FALSE(v[before_kill - 1].first) << "the last line before the kill";
  std::size_t first_lost = before_kill;
  while (first_lost < v.size() && !v[first_lost].first) ++first_lost;
  ASSERT_LT(first_lost, v.size()) << slurp(out);
  for (std::size_t k = first_lost; k < v.size(); ++k)
    EXPECT_TRUE(v[k].first) << "line " << k << " (after the first LOST since the kill)";
  measured("kill to LOST seen by status --watch [s]", fmt(detected_s));
  measured("status age when first shown LOST [s]", fmt(v[first_lost].second));
  EXPECT_GE(v[first_lost].second, 0.4);  // not before the 500 ms deadline (less a refresh's slack)
  EXPECT_LT(detected_s, 1.5);            // the deadline, a refresh, and the test's polling
  // A later one-shot status cannot find it.
  const Result r = d.client("status --timeout 0.5");
  EXPECT_EQ(r.code, 3) << r.all();
  EXPECT_NE(r.err.find("no reply from daemon 'fsm-dies' on domain 217 within 0.5 s"),
            std::string::npos)
      << r.all();
}

TEST(ClientDds, GlobalOptionsWorkBeforeTheVerbAsAfterItAndFromTheEnvironment) {
  Daemon d(config_copy("fsm-pid-alpha.yaml", "globals"), 227, "globals");
  ASSERT_TRUE(d.ready()) << d.log();
  const auto daemons = [](const Result& r) {
    std::vector<std::string> names;
    for (const json& x : parse(r).value("daemons", json::array()))
      names.push_back(x["name"].get<std::string>());
    return names;
  };
  const std::vector<std::string> globals{"globals"};
  // Before the verb.
  const Result before =
      run(kClientBin + " --domain 227 --daemon globals --timeout 5 status --json");
  ASSERT_EQ(before.code, 0) << before.all();
  EXPECT_EQ(daemons(before), globals);
  // Some before, some after.
  const Result mixed = run(kClientBin + " --domain 227 arm all --daemon globals --timeout 5");
  EXPECT_EQ(mixed.code, 0) << mixed.all();
  EXPECT_EQ(axis_of(d.status(), "x")["state"], "RUNNING");
  // From the environment; a flag given wins over it, before the verb or after.
  const Result env = run("NANOLOOP_DOMAIN=227 NANOLOOP_DAEMON=globals " + kClientBin +
                         " status --json --timeout 5");
  ASSERT_EQ(env.code, 0) << env.all();
  EXPECT_EQ(daemons(env), globals);
  for (const std::string args :
       {" --domain 227 status --json --timeout 5", " status --json --domain 227 --timeout 5"}) {
    const Result over = run("NANOLOOP_DOMAIN=3 NANOLOOP_DAEMON=globals " + kClientBin + args);
    ASSERT_EQ(over.code, 0) << args << "\n" << over.all();
    EXPECT_EQ(daemons(over), globals) << args;
  }
  // The domain id is range-checked wherever it comes from, before any DDS call.
  for (const std::string& cmd :
       {"NANOLOOP_DOMAIN=231 " + kClientBin + " status",
        "NANOLOOP_DOMAIN=two " + kClientBin + " status", kClientBin + " --domain 231 status",
        kClientBin + " status --domain -1"}) {
    const Result r = run(cmd + " --timeout 0.3");
    EXPECT_GE(r.code, 100) << cmd << ": a malformed command line (CLI11's codes)\n" << r.all();
    EXPECT_NE(r.err.find("is not a DDS domain id 0..230 (from --domain or $NANOLOOP_DOMAIN)"),
              std::string::npos)
        << cmd << "\n"
        << r.all();
  }
}

TEST(Client, VersionIsTheProjectVersionAndTheGitRevisionItWasBuiltFrom) {
  nanoloop::test::expect_version_names_the_checkout(run, kClientBin, "nanoloop",
                                                    NANOLOOP_PROJECT_VERSION, NANOLOOP_SOURCE_DIR);
}

// A 20 mrad step on the FSM: the reference slews at limits.slew (2 mrad per 20 us cycle) while
// the plant's dead time (100 us, five cycles) holds the mirror, so the error is 2, 4, 6 mrad:
// limits.following-error (5 mrad) trips two cycles into the move. The client says so and exits
// 4, its metrics are marked cut short; the daemon logs the requests with the client that sent
// them and the trip with what caused it, and its stats list the move.
TEST(ClientDds, AMoveThatTripsIsReportedLoggedAndInTheStats) {
  const std::string cfg = config_copy("fsm-pid-alpha.yaml", "fsm-trip");
  const std::string stats = tmp("fsm-trip.json");
  Daemon d(cfg, 220, "fsm-trip", {"--stats-json", stats});
  ASSERT_TRUE(d.ready()) << d.log();
  const Result arm = d.client("arm all");
  ASSERT_EQ(arm.code, 0) << arm.all();
  const Result mv = d.client("move x step:amplitude=0.02 --json");
  EXPECT_EQ(mv.code, 4) << mv.all();
  EXPECT_NE(mv.err.find("nanoloop move: axis x tripped: following_error at cycle "),
            std::string::npos)
      << mv.all();
  EXPECT_NE(mv.err.find(", 0.04 ms into the move)"), std::string::npos) << mv.all();
  const json m = parse(mv);
  EXPECT_TRUE(m["axes"]["x"]["cut_short"].get<bool>()) << mv.out;
  EXPECT_EQ(m["axes"]["x"]["trip"]["cause"], "following_error");
  EXPECT_NEAR(m["axes"]["x"]["trip"]["into_move_s"].get<double>(), 2 / 50000.0, 1e-9);
  EXPECT_EQ(m["axes"]["x"]["samples_measured"].get<std::size_t>(), 3u);
  d.stop();
  const std::string log = d.log();
  EXPECT_NE(log.find("from client '"), std::string::npos) << log;
  EXPECT_NE(log.find("': arm all -> ok: x arming, y arming"), std::string::npos) << log;
  EXPECT_NE(log.find("': trajectory x step:amplitude=0.02 -> ok: x step:amplitude=0.02"),
            std::string::npos)
      << log;
  EXPECT_NE(log.find("axis x tripped: following_error at cycle "), std::string::npos) << log;
  EXPECT_NE(log.find("following error 0.006 rad over the limit 0.005 rad"), std::string::npos)
      << log;
  EXPECT_NE(log.find("axis x: ARMED -> RUNNING"), std::string::npos) << log;
  const json st = json::parse(slurp(stats));
  ASSERT_EQ(st["moves"].size(), 1u) << st.dump();
  EXPECT_EQ(st["moves"][0]["source"], "dds");
  EXPECT_EQ(st["moves"][0]["spec"], "step:amplitude=0.02");
  EXPECT_EQ(st["moves"][0]["axes"], "x");
  EXPECT_FALSE(st["moves"][0]["client"].get<std::string>().empty());
  EXPECT_EQ(st["trips"][0]["cause"], "following_error");
}

// ---- identify and autotune on the daemon ----------------------------------------------------

// The identify tests' FSM (tests/unit/daemon/test_identify.cpp), unlike paper 000's: K = 15,
// w0 = 200 rad/s, zeta = 0.04, 50 us dead time, 1 urad rms sensor noise, at 20 kHz under
// PID-alpha, with the shipped config's real-time block.
constexpr double kIdK = nanoloop::daemon::test::kIdentK, kIdW0 = nanoloop::daemon::test::kIdentW0,
                 kIdZeta = nanoloop::daemon::test::kIdentZeta,
                 kIdDead = nanoloop::daemon::test::kIdentDead,
                 kIdRate = nanoloop::daemon::test::kIdentRate;

std::string ident_config(const std::string& daemon, const std::string& plant_extra = "",
                         const std::string& controller = "") {
  const std::string path = tmp(daemon + ".yaml");
  std::ofstream(path) << nanoloop::daemon::test::ident_fsm_config(daemon, R"(  realtime:
    priority: 80
    cpu: 1
    wait: hybrid
    spin-us: 12
    without-privilege: refuse
    overrun-policy: skip
    max-consecutive-overruns: 10000
)",
                                                                  plant_extra, controller);
  return path;
}

// 100 lines 2 Hz..2 kHz, 20 mA rms, 3 periods of 0.5 s (the first discarded): 1.5 s of run.
const std::string kIdSpec =
    "multisine:f-min=2,f-max=2000,lines=100,rms=0.02,periods=3,period-s=0.5";

// The issue's tolerances, on the simulator's configured plant (the fitted delay is that of the
// sampled loop: the dead time plus the hold's T/2).
void expect_fsm_plant(const json& m, const std::string& where) {
  EXPECT_EQ(m["kind"], "second-order") << where;
  EXPECT_NEAR(m["plant-w0"].get<double>(), kIdW0, 0.01 * kIdW0) << where;
  EXPECT_NEAR(m["plant-zeta"].get<double>(), kIdZeta, 0.10 * kIdZeta) << where;
  EXPECT_NEAR(m["plant-gain"].get<double>(), kIdK, 0.02 * kIdK) << where;
  EXPECT_NEAR(m["delay"].get<double>(), kIdDead + 0.5 / kIdRate, 5e-6) << where;
}

TEST(ClientDds, IdentifyOnTheDaemonRecoversTheSimulatedPlantAsOfflineDoes) {
  const std::string cfg = ident_config("fsm-ident");
  Daemon d(cfg, 226, "fsm-ident");
  ASSERT_TRUE(d.ready()) << d.log();
  ASSERT_EQ(d.client("arm").code, 0);
  const std::string model = tmp("fsm-ident-model.json");
  unlink(model.c_str());
  const Result id = d.client("identify x --excitation " + kIdSpec + " --json --save " + model);
  ASSERT_EQ(id.code, 0) << id.all() << d.log();
  const json j = parse(id);
  expect_fsm_plant(j["model"], "over DDS");
  EXPECT_EQ(j["excitation"]["periods_used"], 2) << j["excitation"];
  EXPECT_DOUBLE_EQ(j["excitation"]["seconds"].get<double>(), 1.5);
  EXPECT_NE(id.err.find(
                "fsm-ident: ok: x excitation at the plant-input: multisine, 100 lines 2..2000 Hz"),
            std::string::npos)
      << id.err;
  EXPECT_EQ(json::parse(slurp(model))["plant-w0"], j["model"]["plant-w0"]);
  // The same config offline: the two agree within the same tolerances.
  const Result off =
      run(kClientBin + " identify x --config " + cfg + " --excitation " + kIdSpec + " --json");
  ASSERT_EQ(off.code, 0) << off.all();
  const json o = parse(off)["model"];
  expect_fsm_plant(o, "offline");
  const json& m = j["model"];
  EXPECT_NEAR(m["plant-w0"].get<double>(), o["plant-w0"].get<double>(), 0.01 * kIdW0);
  EXPECT_NEAR(m["plant-zeta"].get<double>(), o["plant-zeta"].get<double>(), 0.10 * kIdZeta);
  EXPECT_NEAR(m["plant-gain"].get<double>(), o["plant-gain"].get<double>(), 0.02 * kIdK);
  EXPECT_NEAR(m["delay"].get<double>(), o["delay"].get<double>(), 5e-6);
  measured("identify over DDS w0 [rad/s]", fmt(m["plant-w0"].get<double>()));
  measured("identify offline w0 [rad/s]", fmt(o["plant-w0"].get<double>()));
  // Logged like every accepted change; the axis is RUNNING after the run.
  d.stop();
  EXPECT_NE(d.log().find("': start-excitation x " + kIdSpec +
                         " point=plant-input -> ok: x excitation at the "
                         "plant-input: multisine"),
            std::string::npos)
      << d.log();
}

TEST(ClientDds, IdentifyRefusalsNameTheFieldAndCtrlCStopsTheRunBumplessly) {
  const std::string cfg = ident_config("fsm-ident-stop");
  Daemon d(cfg, 228, "fsm-ident-stop");
  ASSERT_TRUE(d.ready()) << d.log();
  Result r = d.client("identify x --excitation " + kIdSpec);
  EXPECT_EQ(r.code, 1) << r.all();
  EXPECT_NE(
      r.err.find(
          "rejected start-excitation x (wrong-state): start-excitation x: the axis is DISABLED, "
          "RUNNING is needed (arm it first)"),
      std::string::npos)
      << r.err;
  ASSERT_EQ(d.client("arm").code, 0);
  r = d.client(
      "identify x --excitation multisine:f-min=2,lines=10,rms=0.02,periods=3,period-s=0.5");
  EXPECT_EQ(r.code, 1) << r.all();
  EXPECT_NE(r.err.find("(malformed): start-excitation x: excitation "
                       "\"multisine:f-min=2,lines=10,rms=0.02,periods=3,"
                       "period-s=0.5\": missing key \"f-max\""),
            std::string::npos)
      << r.err;
  r = d.client("identify x --excitation " + kIdSpec + " --point sideways");
  EXPECT_EQ(r.code, 2) << r.all();
  EXPECT_NE(r.err.find("sideways"), std::string::npos) << r.err;
  const json before = d.status();
  const double reference = axis_of(before, "x")["reference"].get<double>();
  // 20 periods of 0.5 s: stopped after about a second by Ctrl-C.
  const std::string model = tmp("fsm-ident-stop-model.json");
  unlink(model.c_str());
  const std::string out = tmp("fsm-ident-stop.out");
  unlink((out + ".err").c_str());  // spawn() removes out only: no earlier run's progress lines
  const pid_t c = spawn(
      {"identify", "x", "--excitation",
       "multisine:f-min=2,f-max=2000,lines=100,rms=0.02,periods=20,period-s=0.5", "--save", model,
       "--progress", "--domain", "228", "--daemon", "fsm-ident-stop", "--timeout", "5"},
      out);
  const auto until = Clock::now() + std::chrono::seconds(8);
  while (Clock::now() < until && slurp(out + ".err").find(" of 20, ") == std::string::npos)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ASSERT_NE(slurp(out + ".err").find(" of 20, "), std::string::npos) << slurp(out + ".err");
  kill(c, SIGINT);
  int st = 0;
  ASSERT_EQ(waitpid(c, &st, 0), c);
  EXPECT_TRUE(WIFEXITED(st)) << "status " << st << ": " << slurp(out + ".err");
  EXPECT_EQ(WEXITSTATUS(st), 130) << slurp(out + ".err");
  EXPECT_NE(slurp(out + ".err").find("interrupted: the excitation on x was stopped"),
            std::string::npos)
      << slurp(out + ".err");
  EXPECT_NE(access(model.c_str(), F_OK), 0) << "nothing saved";
  // The axis RUNNING at the reference it had before the run (the excitation never moves it),
  // the output back near the controller's own (the fade is 10 ms): a new run is accepted.
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  const json status = d.status();
  const json& x = axis_of(status, "x");
  EXPECT_EQ(x["state"], "RUNNING") << x;
  EXPECT_EQ(x["reference"].get<double>(), reference) << x;
  EXPECT_LT(std::abs(x["output"].get<double>()), 0.01) << x;
  r = d.client(
      "identify x --excitation "
      "multisine:f-min=10,f-max=2000,lines=20,rms=0.02,periods=2,period-s=0.1");
  EXPECT_EQ(r.code, 0) << r.all();
}

// The phase margin paper 000's rule aims at (support/ident_fsm.hpp) on the simulated plant with
// mass factor mu: K w0 / (mu s^2 + 2 zeta w0 s + w0^2) e^{-s (T + Ts/2)}.
double ident_target_phase_margin_deg(double fc_hz, double alpha, double mu) {
  const auto G = [mu](double w) {
    const std::complex<double> s(0, w);
    return kIdK * kIdW0 / (mu * s * s + 2 * kIdZeta * kIdW0 * s + kIdW0 * kIdW0) *
           std::exp(-s * (kIdDead + 0.5 / kIdRate));
  };
  return nanoloop::daemon::test::pid_alpha_target_phase_margin_deg(G, fc_hz, alpha);
}

// The mirror 50 % heavier than its controller was designed for (mass x 1.5, as in
// tests/unit/daemon/test_autotune.cpp): autotune --apply swaps in the PID-alpha designed on the
// measurement (the daemon's reply and its log show the new controller's keys).
TEST(ClientDds, AutotuneApplySwapsTheMeasuredDesignInAndRefusesBelowTheFloors) {
  const std::string controller =
      "      method: pid-alpha\n      plant-gain: 15\n      plant-w0: 200\n"
      "      plant-zeta: 0.04\n      delay: 75.0e-6\n      fc-hz: 150\n      alpha: 3\n";
  const std::string cfg = ident_config("fsm-autotune", "        mass-factor: 1.5\n", controller);
  Daemon d(cfg, 230, "fsm-autotune");
  ASSERT_TRUE(d.ready()) << d.log();
  ASSERT_EQ(d.client("arm").code, 0);
  // A target the rule cannot meet (alpha just above 1 against 75 us of delay at 1.5 kHz):
  // refused on the measurement, exit 3, no select sent.
  Result r = d.client(
      "autotune x --method pid-alpha --fc-hz 1500 --alpha 1.2 --apply --excitation " + kIdSpec);
  EXPECT_EQ(r.code, 3) << r.all();
  // The measured loop either crosses over with too little phase margin or, with the noise of this
  // run, shows no crossover inside the measured band at all: refused either way, never applied.
  EXPECT_NE(r.err.find("refused: measured margins below the floors: "), std::string::npos) << r.err;
  EXPECT_TRUE(r.err.find("below the floors: phase margin") != std::string::npos ||
              r.err.find("below the floors: no gain crossover in the measured band") !=
                  std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("(nothing sent to the daemon)"), std::string::npos) << r.err;
  r = d.client("autotune x --method pid-alpha --fc-hz 250 --alpha 3 --apply --excitation " +
               kIdSpec + " --json");
  ASSERT_EQ(r.code, 0) << r.all() << d.log();
  const json j = parse(r);
  EXPECT_TRUE(j["measured_loop"]["accepted"].get<bool>()) << j["measured_loop"];
  EXPECT_TRUE(j["applied"]["accepted"].get<bool>()) << j["applied"];
  // As offline (test_autotune.cpp): the measured loop's phase margin within 2 deg of the rule's
  // target on the true heavier plant.
  EXPECT_NEAR(j["measured_loop"]["phase_margin_deg"].get<double>(),
              ident_target_phase_margin_deg(250, 3, 1.5), 2.0)
      << j["measured_loop"];
  EXPECT_NE(j["applied"]["reply"].get<std::string>().find(
                "fsm-autotune: ok: x pid-alpha -> pid-alpha: new "
                "controller swapped in"),
            std::string::npos)
      << j["applied"];
  // +50 % mass: w0 / sqrt(1.5) in the fit the applied design carries.
  EXPECT_NEAR(j["model"]["plant-w0"].get<double>(), kIdW0 / std::sqrt(1.5),
              0.01 * kIdW0 / std::sqrt(1.5));
  d.stop();
  const std::string log = d.log();
  const std::size_t sel = log.find("': select-controller x method: pid-alpha");
  EXPECT_NE(log.find("-> ok: x pid-alpha -> pid-alpha: new controller swapped in", sel),
            std::string::npos)
      << log;
  ASSERT_NE(sel, std::string::npos) << log;
  EXPECT_NE(log.find("fc-hz: 250", sel), std::string::npos) << log.substr(sel, 400);
  EXPECT_EQ(log.find("': select-controller x", sel + 1), std::string::npos)
      << "one select only: " << log;
  EXPECT_EQ(log.find("fc-hz: 1500"), std::string::npos) << log;
}

// Model-inversion feedforward over DDS (README "Model-inversion feedforward"): the piezo stage's
// x axis with `feedforward: {kind: inversion, cutoff-hz: 1000}` and 1 nm rms of sensor noise. The
// daemon designs the table on its worker and starts it with the move; its smooth step's error is
// what `simulate` gives with the table, at least 5x below what simulate gives for feedback alone.
TEST(ClientDds, AMoveWithInversionFeedforwardCutsTheErrorAsSimulatePredicts) {
  const std::string cfg = config_copy(
      "piezo-pi2d.yaml", "piezo-inv",
      {{"        name: stage\n",
        "        name: stage\n        sensor:\n          noise-density: 1.63e-6\n"},
       {"    safe-output: 0.0                   # 100 V bias: the middle of the stroke\n",
        "    safe-output: 0.0\n    feedforward: {kind: inversion, cutoff-hz: 1000}\n"}});
  Daemon d(cfg, 180, "piezo-inv");
  ASSERT_TRUE(d.ready()) << d.log();
  {
    const Result r = d.client("arm x");
    ASSERT_EQ(r.code, 0) << r.all() << d.log();
  }
  const std::string spec = "smooth-step:amplitude=5e-6,time=0.01";
  const Result mv = d.client("move x " + spec + " --settle 0.01 --json");
  ASSERT_EQ(mv.code, 0) << mv.all() << d.log();
  const json m = parse(mv);
  EXPECT_NE(m["reply"].get<std::string>().find("inversion feedforward on (peak "),
            std::string::npos)
      << mv.out;
  // The same window offline: the move's 10 ms and the 10 ms of --settle.
  const Result with = run(kClientBin + " simulate --config " + cfg + " --trajectory " + spec +
                          " --duration 0.02 --json");
  const Result alone = run(kClientBin + " simulate --config " + cfg + " --trajectory " + spec +
                           " --duration 0.02 --feedforward none --json");
  ASSERT_EQ(with.code, 0) << with.all();
  ASSERT_EQ(alone.code, 0) << alone.all();
  const double rms = m["axes"]["x"]["rms_error"].get<double>();
  const double rms_with = parse(with)["axes"]["x"]["rms_error"].get<double>();
  const double rms_alone = parse(alone)["axes"]["x"]["rms_error"].get<double>();
  measured("smooth step rms_error daemon / simulate with / simulate alone [m]",
           fmt(rms) + " / " + fmt(rms_with) + " / " + fmt(rms_alone));
  EXPECT_GE(rms_alone / rms, 5.0) << mv.out;
  // Noise-dominated with the table (1 nm rms), so the daemon's run matches to 25 %.
  EXPECT_NEAR(rms, rms_with, 0.25 * rms_with) << mv.out << with.out;
  EXPECT_EQ(axis_of(d.status(), "x")["state"], "RUNNING");
}

// Model-inversion feedforward for periodic trajectories over DDS: the piezo stage with
// `feedforward: {kind: inversion, cutoff-hz: 1000}` on both axes and 1 nm rms of sensor noise.
std::string piezo_inversion_xy(const std::string& daemon) {
  const std::string key = "    feedforward: {kind: inversion, cutoff-hz: 1000}\n";
  return config_copy(
      "piezo-pi2d.yaml", daemon,
      {{"        name: stage\n",
        "        name: stage\n        sensor:\n          noise-density: 1.63e-6\n"},
       {"    safe-output: 0.0                   # 100 V bias: the middle of the stroke\n",
        "    safe-output: 0.0\n" + key},
       {"    safe-output: 0.0\n# The stability gate",
        "    safe-output: 0.0\n" + key + "# The stability gate"}});
}

// The RMS of the column `name` of a `move --csv` file over its last `n` samples.
double csv_tail_rms(const std::string& path, const std::string& name, std::size_t n) {
  std::ifstream f(path);
  std::string line;
  std::getline(f, line);
  std::vector<std::string> cols;
  for (std::stringstream h(line); std::getline(h, line, ',');) cols.push_back(line);
  const auto col =
      static_cast<std::size_t>(std::find(cols.begin(), cols.end(), name) - cols.begin());
  EXPECT_LT(col, cols.size()) << name;
  std::vector<double> v;
  while (std::getline(f, line)) {
    if (line.rfind('#', 0) == 0) continue;
    std::stringstream l(line);
    std::string cell;
    for (std::size_t k = 0; std::getline(l, cell, ','); ++k)
      if (k == col) v.push_back(std::stod(cell));
  }
  EXPECT_GE(v.size(), n) << path;
  double s2 = 0.0;
  for (std::size_t k = v.size() - std::min(n, v.size()); k < v.size(); ++k) s2 += v[k] * v[k];
  return std::sqrt(s2 / static_cast<double>(std::min(n, v.size())));
}

// A 100 Hz circle of 4 um (y from the middle of the stroke up to 8 um, clear of the end stops):
// the daemon designs a table of one period per axis on its worker and pushes them right after
// the trajectory; the reply says so for both, and the steady-state error the client records per
// axis (the last 10 periods of 0.2 s, as simulate's inversion report measures: should the loop
// have taken a table a period after the trajectory, that period is not in it) is at least 5x
// below what simulate gives for feedback alone.
TEST(ClientDds, ACircleWithInversionFeedforwardOnBothAxesCutsTheErrorFivefold) {
  const std::string cfg = piezo_inversion_xy("piezo-circle");
  Daemon d(cfg, 195, "piezo-circle");
  ASSERT_TRUE(d.ready()) << d.log();
  for (const char* axis : {"x", "y"}) {
    const Result r = d.client(std::string("arm ") + axis);
    ASSERT_EQ(r.code, 0) << r.all() << d.log();
  }
  const std::string spec = "circle:radius=4e-6,freq=100";
  const std::string csv = tmp("circle_inversion.csv");
  const Result mv = d.client("move x,y " + spec + " --for 0.2 --csv " + csv + " --json");
  ASSERT_EQ(mv.code, 0) << mv.all() << d.log();
  const json m = parse(mv);
  const std::string reply = m["reply"].get<std::string>();
  EXPECT_NE(reply.find("x: inversion feedforward on (peak "), std::string::npos) << reply;
  EXPECT_NE(reply.find("y: inversion feedforward on (peak "), std::string::npos) << reply;
  const Result alone = run(kClientBin + " simulate --config " + cfg + " --trajectory " + spec +
                           " --axis x,y --duration 0.2 --feedforward none --json");
  ASSERT_EQ(alone.code, 0) << alone.all();
  for (const char* axis : {"x", "y"}) {
    const double rms = csv_tail_rms(csv, std::string(axis) + "_error", 3000);
    const double rms_alone = parse(alone)["axes"][axis]["rms_error"].get<double>();
    measured(std::string("circle rms_error daemon with tables / simulate alone [m], axis ") + axis,
             fmt(rms) + " / " + fmt(rms_alone));
    EXPECT_GE(rms_alone / rms, 5.0) << axis << ": " << mv.out;
  }
  EXPECT_EQ(axis_of(d.status(), "x")["state"], "RUNNING");
  EXPECT_EQ(axis_of(d.status(), "y")["state"], "RUNNING");
}

// One axis, a 35 Hz triangle: 857.14 cycles, so the daemon runs it at 30000 / 857 Hz and says
// so; the table cuts the steady-state error (the last 3 periods of 0.2 s) at least fivefold
// against simulate's feedback alone.
TEST(ClientDds, AOneAxisTriangleWithInversionFeedforwardRunsOnAWholePeriod) {
  const std::string cfg = piezo_inversion_xy("piezo-tri");
  Daemon d(cfg, 196, "piezo-tri");
  ASSERT_TRUE(d.ready()) << d.log();
  {
    const Result r = d.client("arm x");
    ASSERT_EQ(r.code, 0) << r.all() << d.log();
  }
  const std::string spec = "triangle:amplitude=5e-6,freq=35";
  const std::string csv = tmp("triangle_inversion.csv");
  const Result mv = d.client("move x " + spec + " --for 0.2 --csv " + csv + " --json");
  ASSERT_EQ(mv.code, 0) << mv.all() << d.log();
  const json m = parse(mv);
  const std::string reply = m["reply"].get<std::string>();
  EXPECT_NE(reply.find("x: inversion feedforward on (peak "), std::string::npos) << reply;
  EXPECT_NE(reply.find("857 samples per period"), std::string::npos) << reply;
  EXPECT_NE(reply.find("frequency 35 Hz moved to 35.00583431 Hz"), std::string::npos) << reply;
  const Result alone = run(kClientBin + " simulate --config " + cfg + " --trajectory " + spec +
                           " --axis x --duration 0.2 --feedforward none --json");
  ASSERT_EQ(alone.code, 0) << alone.all();
  const double rms = csv_tail_rms(csv, "x_error", 3 * 857);
  const double rms_alone = parse(alone)["axes"]["x"]["rms_error"].get<double>();
  measured("triangle rms_error daemon with the table / simulate alone [m]",
           fmt(rms) + " / " + fmt(rms_alone));
  EXPECT_GE(rms_alone / rms, 5.0) << mv.out;
}

}  // namespace
