// nanoloopd as a process: the demo script, the stats file, the RT thread's promises (no
// allocation, no page fault), SIGTERM (also during start-up), refusing to run without real-time
// privileges or on a CPU it does not have, the systemd watchdog stopping when the loop stalls,
// --version, and trips: logged with what caused them, in the stats, exit 4 after a --run.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/hal/fsm.hpp"
#include "support/loop_prediction.hpp"
#include "support/run_command.hpp"
#include "support/version_check.hpp"

namespace {

// Every nanoloopd here joins DDS on loopback only, on a domain of its own (no other test uses 198).
const std::string kBin = std::string(NANOLOOPD_BIN) + "";
struct LoopbackDds : ::testing::Environment {
  void SetUp() override {
    setenv("CYCLONEDDS_URI",
           ("file://" + std::string(NANOLOOP_CONFIG_DIR) + "/cyclonedds-loopback.xml").c_str(), 1);
  }
};
const auto* const kLoopback = ::testing::AddGlobalTestEnvironment(new LoopbackDds);
const std::string kConfig = std::string(NANOLOOP_CONFIG_DIR) + "/fsm-pid-alpha.yaml";

using Result = nanoloop::test::CommandResult;

Result run(const std::string& cmd) {
  return nanoloop::test::run_command(cmd, nanoloop::test::Stderr::kMerged);
}

nlohmann::json read_json(const std::string& path) {
  std::ifstream f(path);
  return nlohmann::json::parse(f);
}

std::string tmp(const std::string& name) { return ::testing::TempDir() + "nanoloopd_" + name; }

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// kConfig with its text edited (each `from` must be there).
std::string config_with(const std::string& name,
                        const std::vector<std::pair<std::string, std::string>>& edits,
                        const std::string& dir = ::testing::TempDir()) {
  std::string cfg = slurp(kConfig);
  for (const auto& [from, to] : edits) {
    const std::size_t at = cfg.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    if (at != std::string::npos) cfg.replace(at, from.size(), to);
  }
  const std::string path = dir + "/nanoloopd_" + name;
  std::ofstream(path) << cfg;
  chmod(path.c_str(), 0644);
  return path;
}

// "0-1", "0,2-5": the kernel's list format, as the daemon's messages print CPU sets.
std::string cpu_list(const cpu_set_t& set) {
  std::string out;
  constexpr std::size_t kMax = CPU_SETSIZE;
  for (std::size_t c = 0; c < kMax; ++c) {
    if (!CPU_ISSET(c, &set)) continue;
    std::size_t last = c;
    while (last + 1 < kMax && CPU_ISSET(last + 1, &set)) ++last;
    out +=
        (out.empty() ? "" : ",") + std::to_string(c) + (last > c ? "-" + std::to_string(last) : "");
    c = last;
  }
  return out;
}

// The trip tests are about one trip: none on overruns of a loaded machine (20 s of missed
// periods in a row would be needed).
const std::pair<std::string, std::string> kNoOverrunTrip{"max-consecutive-overruns: 25000\n",
                                                         "max-consecutive-overruns: 1000000\n"};
// The shipped config (its overrun trip rides out 0.5 s of missed periods on the simulator), for the
// runs that must not trip (a --run with a trip exits 4): a loaded CI VM stalls the RT thread for
// 10 ms now and then. The overrun trip itself: tests/unit/daemon/test_safety.cpp.
std::string calm_config() {
  return config_with("calm.yaml", {});  // the shipped config rides out 0.5 s of missed periods
}

TEST(Nanoloopd, DemoScriptRunsAStepAndWritesTheStatsContract) {
  const std::string stats = tmp("demo.json");
  const double step = 1e-4;  // rad
  const Result r = run(kBin + " --domain 198 --config " + calm_config() + " --stats-json " + stats +
                       " --run 'arm all; wait 0.3; move x step:amplitude=" + std::to_string(step) +
                       " for 0.05; stop'");
  ASSERT_EQ(r.code, 0) << r.out;
  const nlohmann::json j = read_json(stats);
  EXPECT_EQ(j["rate_hz"].get<double>(), 50000.0);
  EXPECT_GT(j["cycles"].get<std::uint64_t>(), 15000u);
  for (const char* h : {"wake_latency_ns", "exec_time_ns", "period_ns"})
    for (const char* k : {"min", "p50", "p99", "p999", "max"})
      EXPECT_TRUE(j[h][k].is_number()) << h << "." << k;
  EXPECT_TRUE(j["overruns"].is_number());
  // 0.3 s of waiting and a 0.05 s move at least; the DDS threads' CPU time is within it.
  EXPECT_GT(j["run_time_s"].get<double>(), 0.35);
  for (const char* k : {"publisher_cpu_s", "reader_cpu_s"}) {
    EXPECT_GE(j["dds"][k].get<double>(), 0.0) << k;
    EXPECT_LT(j["dds"][k].get<double>(), j["run_time_s"].get<double>()) << k;
  }
  // The loop is cycle-driven on the simulated plant: skipped periods do not advance it, so
  // timing jitter cannot change the step, and it is the sampled loop's. Predicted from the
  // config's own design (its plant model is the simulated FSM's): the continuous loop with the
  // hold's T/2 added to the dead time, within the hold's and the sensor's quantum
  // (support/loop_prediction.hpp).
  const nanoloop::daemon::test::OvershootPrediction want =
      nanoloop::daemon::test::fsm_step_overshoot(nanoloop::daemon::load_config(kConfig), "x", step);
  const nlohmann::json& m = j["moves"][0]["x"];
  EXPECT_NEAR(m["overshoot_pct"].get<double>(), want.pct, want.tolerance_pct) << j["moves"].dump();
  EXPECT_EQ(j["stop_reason"], "stop in --run");
  EXPECT_EQ(j["axes"]["x"]["state"], "DISABLED");  // ramped to safe, then disabled
}

TEST(Nanoloopd, RtThreadAllocatesNothingAndTakesNoPageFault) {
  // Counted on the RT thread itself over the whole loop (rt_loop.cpp): the allocation
  // counter replaces malloc/new for the whole program; page faults come from
  // getrusage(RUSAGE_THREAD). 0.5 s of running, commands and a move included: ~25000 cycles.
  const std::string stats = tmp("alloc.json");
  const Result r = run(kBin + " --domain 198 --config " + calm_config() + " --stats-json " + stats +
                       " --run 'arm all; wait 0.1; move x smooth-step:amplitude=1e-4,time=0.01; "
                       "setpoint y 1e-4; wait 0.3; stop'");
  ASSERT_EQ(r.code, 0) << r.out;
  const nlohmann::json j = read_json(stats);
  ASSERT_GT(j["cycles"].get<std::uint64_t>(), 20000u);
  EXPECT_EQ(j["rt_thread"]["allocations"].get<std::uint64_t>(), 0u);
  EXPECT_EQ(j["rt_thread"]["major_page_faults"].get<std::uint64_t>(), 0u);
  EXPECT_EQ(j["rt_thread"]["minor_page_faults"].get<std::uint64_t>(), 0u);
  EXPECT_GE(j["commands_applied"].get<std::uint64_t>(), 4u);
}

TEST(Nanoloopd, RtThreadMakesNoSystemCallButClockNanosleepInItsLoop) {
  // strace every thread; the RT thread is the one that sleeps on the clock. Between its setup
  // (SCHED_FIFO, then the pin) and its first call after the loop (getrusage, reading its page
  // faults) it may only call clock_nanosleep: clock_gettime is the vDSO, the simulated backend
  // is memory, the rings are atomics. strace slows every system call, so the loop runs late and
  // trips on overruns: that changes nothing here.
  if (run("command -v strace").code != 0) GTEST_SKIP() << "strace is not installed";
  const std::string trace = tmp("strace.txt");
  // strace makes the loop late: without the overrun trip (which would, rightly, exit 4).
  const std::string cfg = config_with("strace.yaml", {kNoOverrunTrip});
  const Result r =
      run("strace -f -qq -o " + trace + " " + kBin + " --domain 198 --config " + cfg +
          " --duration 0.5 --run 'arm all; setpoint x 1e-4; move y sine:amplitude=1e-4,freq=50 for "
          "0.2'");
  ASSERT_EQ(r.code, 0) << r.out;
  std::ifstream in(trace);
  std::map<std::string, std::vector<std::string>> calls;  // tid -> syscall names in order
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    std::string tid, rest;
    ls >> tid >> rest;
    if (rest.empty() || rest[0] == '<') continue;  // "<... resumed>"
    calls[tid].push_back(rest.substr(0, rest.find('(')));
  }
  std::string rt;
  std::size_t most = 0;
  for (const auto& [tid, v] : calls) {
    const auto n = static_cast<std::size_t>(std::count(v.begin(), v.end(), "clock_nanosleep"));
    if (n > most) {
      most = n;
      rt = tid;
    }
  }
  ASSERT_GT(most, 1000u) << "no thread sleeping on the clock found in " << trace;
  const std::vector<std::string>& v = calls[rt];
  const auto setup_end = std::find(v.begin(), v.end(), "sched_setscheduler");
  const auto loop_end = std::find(v.begin(), v.end(), "getrusage");
  ASSERT_NE(setup_end, v.end());
  ASSERT_NE(loop_end, v.end());
  // The first getrusage (page-fault baseline) comes before the loop, the second after it.
  const auto loop_start = std::find(loop_end, v.end(), "clock_nanosleep");
  const auto after = std::find(loop_start, v.end(), "getrusage");
  ASSERT_NE(after, v.end());
  std::map<std::string, int> in_loop;
  for (auto it = loop_start; it != after; ++it) ++in_loop[*it];
  ASSERT_EQ(in_loop.size(), 1u) << [&] {
    std::string s;
    for (const auto& [name, n] : in_loop) s += name + " x" + std::to_string(n) + " ";
    return s;
  }();
  EXPECT_GT(in_loop["clock_nanosleep"], 1000);
}

TEST(Nanoloopd, SigtermRampsToSafeValuesAndExitsZero) {
  const std::string stats = tmp("term.json");
  const std::string cfg = calm_config();
  const pid_t pid = fork();
  if (pid == 0) {
    execl(kBin.c_str(), kBin.c_str(), "--domain", "198", "--config", cfg.c_str(), "--stats-json",
          stats.c_str(), "--run",
          "arm all; setpoint y 1e-4; move x triangle:amplitude=1e-4,freq=20 for 0.2",
          static_cast<char*>(nullptr));
    _exit(127);
  }
  // SIGTERM while x is still following its triangle: the ramp takes the controller out of the
  // loop, so the axes end DISABLED, not tripped by the ramp.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  ASSERT_EQ(kill(pid, SIGTERM), 0);
  int st = 0;
  ASSERT_EQ(waitpid(pid, &st, 0), pid);
  ASSERT_TRUE(WIFEXITED(st));
  EXPECT_EQ(WEXITSTATUS(st), 0);
  const nlohmann::json j = read_json(stats);
  EXPECT_EQ(j["stop_reason"], "SIGTERM");
  EXPECT_EQ(j["axes"]["x"]["state"], "DISABLED");
  EXPECT_EQ(j["axes"]["y"]["state"], "DISABLED");
}

// SIGHUP (the SSH session that started it closed), SIGQUIT (Ctrl-\) and SIGINT (Ctrl-C) stop
// the daemon exactly as SIGTERM does: the safe ramp, exit 0, the stats file naming the signal.
TEST(Nanoloopd, EveryTerminatingSignalRampsToSafeValuesAndWritesTheStats) {
  const std::string cfg = calm_config();
  for (const auto& [sig, name] : std::vector<std::pair<int, std::string>>{
           {SIGHUP, "SIGHUP"}, {SIGQUIT, "SIGQUIT"}, {SIGINT, "SIGINT"}}) {
    const std::string stats = tmp("signal-" + name + ".json");
    std::remove(stats.c_str());
    const pid_t pid = fork();
    if (pid == 0) {
      execl(kBin.c_str(), kBin.c_str(), "--domain", "198", "--config", cfg.c_str(), "--stats-json",
            stats.c_str(), "--run", "arm all; setpoint y 1e-4", static_cast<char*>(nullptr));
      _exit(127);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    ASSERT_EQ(kill(pid, sig), 0);
    int st = 0;
    ASSERT_EQ(waitpid(pid, &st, 0), pid);
    ASSERT_TRUE(WIFEXITED(st)) << name << " killed the daemon (signal " << WTERMSIG(st) << ")";
    EXPECT_EQ(WEXITSTATUS(st), 0) << name;
    const nlohmann::json j = read_json(stats);
    EXPECT_EQ(j["stop_reason"], name);
    EXPECT_EQ(j["axes"]["x"]["state"], "DISABLED") << name;
    EXPECT_EQ(j["axes"]["y"]["state"], "DISABLED") << name;
  }
}

// "0,2-5" -> is `cpu` in it?
bool in_cpu_list(const std::string& list, int cpu) {
  std::stringstream ss(list);
  std::string part;
  while (std::getline(ss, part, ',')) {
    const std::size_t dash = part.find('-');
    const int lo = std::stoi(part.substr(0, dash));
    const int hi = dash == std::string::npos ? lo : std::stoi(part.substr(dash + 1));
    if (cpu >= lo && cpu <= hi) return true;
  }
  return false;
}

// The config pins the loop to CPU 1 (loop.realtime.cpu); every other thread of the process
// (DDS bridge, Cyclone's own, supervisor) must stay off it, or the scheduler may queue one
// behind the spinning loop.
TEST(Nanoloopd, OnlyTheRtThreadRunsOnTheLoopsCpu) {
  if (std::thread::hardware_concurrency() < 2) GTEST_SKIP() << "one CPU: nothing to keep off";
  const pid_t pid = fork();
  if (pid == 0) {
    execl(kBin.c_str(), kBin.c_str(), "--domain", "198", "--config", kConfig.c_str(), "--duration",
          "1.5", static_cast<char*>(nullptr));
    _exit(127);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(800));
  std::map<std::string, std::string> cpus;  // "tid comm" -> Cpus_allowed_list
  for (const auto& t :
       std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/task")) {
    std::ifstream comm(t.path() / "comm"), status(t.path() / "status");
    std::string name, line;
    std::getline(comm, name);
    while (std::getline(status, line))
      if (line.rfind("Cpus_allowed_list:", 0) == 0)
        cpus[t.path().filename().string() + " " + name] =
            line.substr(line.find_first_not_of(" \t", 18));
  }
  int st = 0;
  ASSERT_EQ(waitpid(pid, &st, 0), pid);
  EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0);
  ASSERT_GT(cpus.size(), 3U) << "threads not read";
  int rt_threads = 0;
  for (const auto& [thread, list] : cpus) {
    if (thread.ends_with(" nanoloop-rt")) {
      ++rt_threads;
      EXPECT_EQ(list, "1") << thread;
    } else {
      EXPECT_FALSE(in_cpu_list(list, 1)) << thread << " may run on the loop's CPU: " << list;
    }
  }
  EXPECT_EQ(rt_threads, 1);
}

// Everything the unprivileged nanoloopd reads, copied where that user may read it: the checkout
// may be in a private folder (a mktemp -d clone, root's home) that user cannot enter.
class WorldReadableCopy {
 public:
  WorldReadableCopy() {
    std::string dir = "/tmp/nanoloopd-unprivileged-XXXXXX";
    if (mkdtemp(dir.data()) == nullptr) {
      problem_ = "mkdtemp in /tmp failed: " + std::string(std::strerror(errno));
      return;
    }
    dir_ = dir;
    chmod(dir_.c_str(), 0755);
    // Each folder above it must let others through (/tmp is 1777 on Debian).
    for (std::filesystem::path p = dir_; p != p.root_path(); p = p.parent_path()) {
      struct stat st {};
      if (stat(p.c_str(), &st) != 0 || (st.st_mode & S_IXOTH) == 0) {
        problem_ = p.string() + " is not searchable by other users";
        return;
      }
    }
    const auto copy = [&](const std::string& from, const std::string& name, mode_t mode) {
      const std::string to = dir_ + "/" + name;
      std::error_code ec;
      std::filesystem::copy_file(from, to, std::filesystem::copy_options::overwrite_existing, ec);
      if (ec) problem_ = "cannot copy " + from + ": " + ec.message();
      chmod(to.c_str(), mode);
      return to;
    };
    bin_ = copy(kBin, "nanoloopd", 0755);
    config_ = copy(kConfig, "fsm-pid-alpha.yaml", 0644);
    dds_ = copy(std::string(NANOLOOP_CONFIG_DIR) + "/cyclonedds-loopback.xml",
                "cyclonedds-loopback.xml", 0644);
  }
  ~WorldReadableCopy() {
    std::error_code ec;
    if (!dir_.empty()) std::filesystem::remove_all(dir_, ec);
  }
  WorldReadableCopy(const WorldReadableCopy&) = delete;
  WorldReadableCopy& operator=(const WorldReadableCopy&) = delete;

  [[nodiscard]] const std::string& problem() const { return problem_; }  ///< "" when usable
  [[nodiscard]] const std::string& dir() const { return dir_; }
  [[nodiscard]] const std::string& config() const { return config_; }
  /// Environment for the command (the copied DDS config) and the copied binary.
  [[nodiscard]] std::string env() const { return "CYCLONEDDS_URI=file://" + dds_ + " "; }
  [[nodiscard]] const std::string& bin() const { return bin_; }

 private:
  std::string dir_, bin_, config_, dds_, problem_;
};

TEST(Nanoloopd, RefusesToRunWithoutRealtimePrivilegeUnlessBestEffort) {
  if (run("command -v setpriv").code != 0) GTEST_SKIP() << "setpriv (util-linux) is not installed";
  const WorldReadableCopy copy;
  if (!copy.problem().empty())
    GTEST_SKIP() << "no folder the unprivileged user can read: " << copy.problem();
  // An unprivileged user has RLIMIT_RTPRIO 0 and no CAP_SYS_NICE: SCHED_FIFO is refused.
  const std::string drop =
      "setpriv --reuid=65534 --regid=65534 --clear-groups --inh-caps=-all --bounding-set=-all ";
  const Result r = run(copy.env() + drop + copy.bin() + " --domain 198 --config " + copy.config() +
                       " --duration 0.2");
  EXPECT_EQ(r.code, 77) << r.out;
  EXPECT_NE(r.out.find("without-privilege: refuse"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("SCHED_FIFO"), std::string::npos) << r.out;
  // The same with best-effort runs, and says so.
  const std::string path =
      config_with("best-effort.yaml",
                  {{"without-privilege: refuse", "without-privilege: best-effort"}}, copy.dir());
  const Result b =
      run(copy.env() + drop + copy.bin() + " --domain 198 --config " + path + " --duration 0.2");
  EXPECT_EQ(b.code, 0) << b.out;
  EXPECT_NE(b.out.find("WITHOUT real-time guarantees"), std::string::npos) << b.out;
}

TEST(Nanoloopd, ALoopCpuItDoesNotHaveIsRefusedUnlessBestEffortThenItRunsUnpinned) {
  // The config pins the loop to CPU 1; here to the first CPU from 7 up this process may not use
  // (7 on a 2-CPU machine). Like SCHED_FIFO, a real-time resource: refused with exit 77, naming
  // the CPU and the CPUs there are.
  cpu_set_t mine;
  CPU_ZERO(&mine);
  ASSERT_EQ(sched_getaffinity(0, sizeof mine, &mine), 0);
  std::size_t cpu = 7;
  while (cpu < CPU_SETSIZE && CPU_ISSET(cpu, &mine)) ++cpu;
  ASSERT_LT(cpu, std::size_t{CPU_SETSIZE});
  const std::string refuse =
      config_with("absent-cpu.yaml", {{"cpu: 1\n", "cpu: " + std::to_string(cpu) + "\n"}});
  const Result r = run(kBin + " --domain 198 --config " + refuse + " --duration 0.2");
  EXPECT_EQ(r.code, 77) << r.out;
  EXPECT_NE(
      r.out.find("CPU " + std::to_string(cpu) +
                 " is not available to this process (CPUs available: " + cpu_list(mine) + ")"),
      std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("without-privilege: refuse"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find(" running"), std::string::npos) << "the loop must not have run:\n" << r.out;
  // best-effort: runs, unpinned, and says so.
  const std::string stats = tmp("absent-cpu.json");
  const std::string lenient =
      config_with("absent-cpu-best-effort.yaml",
                  {{"cpu: 1\n", "cpu: " + std::to_string(cpu) + "\n"},
                   {"without-privilege: refuse", "without-privilege: best-effort"}});
  const Result b = run(kBin + " --domain 198 --config " + lenient + " --stats-json " + stats +
                       " --duration 0.2");
  EXPECT_EQ(b.code, 0) << b.out;
  EXPECT_NE(b.out.find("the RT thread runs unpinned"), std::string::npos) << b.out;
  EXPECT_NE(b.out.find("WITHOUT real-time guarantees"), std::string::npos) << b.out;
  EXPECT_FALSE(read_json(stats)["realtime"].get<bool>());
}

// A SCHED_FIFO thread of this process busy on one CPU, at a priority above the loop's: the RT
// thread cannot get that CPU while it runs. Bounded: it stops by itself after `limit`.
class CpuHog {
 public:
  CpuHog(int cpu, int priority, std::chrono::seconds limit) {
    thread_ = std::thread([this, cpu, priority, limit] {
      pthread_setname_np(pthread_self(), "test-cpu-hog");
      cpu_set_t one;
      CPU_ZERO(&one);
      CPU_SET(static_cast<std::size_t>(cpu), &one);
      sched_param sp{};
      sp.sched_priority = priority;
      if (pthread_setaffinity_np(pthread_self(), sizeof one, &one) != 0 ||
          pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) != 0) {
        state_ = -1;
        return;
      }
      state_ = 1;
      const auto until = std::chrono::steady_clock::now() + limit;
      while (!stop_.load(std::memory_order_relaxed) && std::chrono::steady_clock::now() < until) {
      }
    });
    while (state_.load() == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ~CpuHog() { stop(); }
  CpuHog(const CpuHog&) = delete;
  CpuHog& operator=(const CpuHog&) = delete;
  [[nodiscard]] bool running() const { return state_.load() == 1; }
  void stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }

 private:
  std::atomic<int> state_{0};
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

TEST(Nanoloopd, SigtermWhileTheRtThreadWaitsForItsCpuStopsAtOnceWithTheOutputsNeverWritten) {
  // Another real-time task, above the loop's priority 80, keeps CPU 1 (loop.realtime.cpu)
  // busy: the RT thread's last setup step, the pin, cannot complete. nanoloopd says every
  // second which step it waits for and who holds the CPU; SIGTERM then stops it within about a
  // second (the RT thread is taken off that CPU to end), exit 0, the loop never run.
  if (geteuid() != 0) GTEST_SKIP() << "needs root for the competing SCHED_FIFO thread";
  cpu_set_t all;
  CPU_ZERO(&all);
  ASSERT_EQ(sched_getaffinity(0, sizeof all, &all), 0);
  if (!CPU_ISSET(0, &all) || !CPU_ISSET(1, &all))
    GTEST_SKIP() << "needs CPUs 0 and 1, has " << cpu_list(all);
  if (std::stol(slurp("/proc/sys/kernel/sched_rt_runtime_us")) < 0)
    GTEST_SKIP()
        << "RT throttling is off: a busy SCHED_FIFO thread would freeze CPU 1 for the test";
  // This thread stays off CPU 1 while the hog runs there; the daemon gets the whole set back.
  cpu_set_t cpu0;
  CPU_ZERO(&cpu0);
  CPU_SET(0, &cpu0);
  ASSERT_EQ(sched_setaffinity(0, sizeof cpu0, &cpu0), 0);
  struct Restore {
    cpu_set_t set;
    ~Restore() { sched_setaffinity(0, sizeof set, &set); }
  } restore{all};
  CpuHog hog(1, 99, std::chrono::seconds(10));
  ASSERT_TRUE(hog.running());
  const std::string log = tmp("startup.log");
  unlink(log.c_str());  // not a previous run's: the child creates it
  const pid_t pid = fork();
  if (pid == 0) {
    sched_setaffinity(0, sizeof all, &all);
    const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fd, 1);
    dup2(fd, 2);
    execl(kBin.c_str(), kBin.c_str(), "--domain", "198", "--config", kConfig.c_str(), "--run",
          "arm all", static_cast<char*>(nullptr));
    _exit(127);
  }
  using Clock = std::chrono::steady_clock;
  // The first report comes a second into the start-up.
  std::string text;
  for (const auto until = Clock::now() + std::chrono::seconds(5); Clock::now() < until;) {
    text = slurp(log);
    if (text.find("start-up: after") != std::string::npos) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_NE(
      text.find(
          "still in its setup step 'pin to the loop's CPU': CPU 1 is held by test-cpu-hog (pid " +
          std::to_string(getpid())),
      std::string::npos)
      << text;
  const auto t0 = Clock::now();
  ASSERT_EQ(kill(pid, SIGTERM), 0);
  int st = 0;
  pid_t done = 0;
  while (done == 0 && Clock::now() - t0 < std::chrono::seconds(3)) {
    done = waitpid(pid, &st, WNOHANG);
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  const double took = std::chrono::duration<double>(Clock::now() - t0).count();
  hog.stop();  // whatever happened: the daemon can have its CPU now
  if (done == 0) {
    kill(pid, SIGKILL);
    waitpid(pid, &st, 0);
  }
  text = slurp(log);
  std::printf("[ measured ] SIGTERM during start-up to exit: %.3f s\n", took);
  ASSERT_EQ(done, pid) << "still running " << took << " s after SIGTERM:\n" << text;
  EXPECT_LT(took, 2.0) << text;
  ASSERT_TRUE(WIFEXITED(st)) << text;
  EXPECT_EQ(WEXITSTATUS(st), 0) << text;
  EXPECT_NE(text.find("SIGTERM during start-up (RT thread setup step 'pin to the loop's CPU')"),
            std::string::npos)
      << text;
  EXPECT_EQ(text.find(" running"), std::string::npos) << "the loop must never have run:\n" << text;
  EXPECT_EQ(text.find("'arm all'"), std::string::npos) << text;
}

TEST(Nanoloopd, BadConfigExitsWithExConfigAndTheMessage) {
  const std::string path = tmp("bad.yaml");
  std::ofstream(path) << "name: bad\nloop:\n  rate-hz: fast\n";
  const Result r = run(kBin + " --domain 198 --config " + path);
  EXPECT_EQ(r.code, 78);
  EXPECT_NE(r.out.find("loop.rate-hz: 'fast' is not a number"), std::string::npos) << r.out;
  const Result s =
      run(kBin + " --domain 198 --config " + kConfig + " --run 'move z step:amplitude=1'");
  EXPECT_EQ(s.code, 78);
  EXPECT_NE(s.out.find("--run action 1 'move z step:amplitude=1': no axis 'z' (axes: x, y)"),
            std::string::npos)
      << s.out;
}

// The stability gate at start-up: an unstable controller never reaches the loop (exit 78 before
// any hardware opens); --check judges without running, and prints the margins of a good config.
TEST(Nanoloopd, UnstableControllerInTheConfigExitsBeforeTheLoopAndCheckSaysWhy) {
  std::ifstream in(kConfig);
  std::string cfg((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto at = cfg.find("fc-hz: 400");
  ASSERT_NE(at, std::string::npos);
  cfg.replace(at, 10, "fc-hz: 3000");
  const std::string path = tmp("unstable.yaml");
  std::ofstream(path) << cfg;
  const Result r = run(kBin + " --domain 198 --config " + path + " --duration 1");
  EXPECT_EQ(r.code, 78);
  EXPECT_NE(r.out.find("axes.x.controller (pid-alpha): refused by the stability gate: unstable"),
            std::string::npos)
      << r.out;
  EXPECT_EQ(r.out.find("RT thread"), std::string::npos) << r.out;  // the loop never started
  const Result c = run(kBin + " --check --config " + path);
  EXPECT_EQ(c.code, 78);
  const Result good = run(kBin + " --check --config " + kConfig);
  EXPECT_EQ(good.code, 0) << good.out;
  EXPECT_NE(good.out.find("would run"), std::string::npos) << good.out;
  EXPECT_NE(good.out.find(
                "x (fsm.x.current -> fsm.x.angle): pid-alpha: stable: sampled loop at 50000 Hz"),
            std::string::npos)
      << good.out;
}

TEST(Nanoloopd, EveryShippedConfigArmsAndHoldsOnThisMachine) {
  // What a user does first: start the daemon on a shipped config, arm everything, and expect it
  // to stay armed. On this 2-core VM without PREEMPT_RT the loop misses periods and stalls for
  // milliseconds now and then; the shipped configs must ride that out on the simulated plants
  // (their realtime blocks). Each run has a DDS domain of its own (180..184, no other test's).
  const std::vector<std::string> shipped = {"fsm-pid-alpha.yaml", "piezo-pi2d.yaml",
                                            "piezo-ppf.yaml", "piezo-pvpf.yaml",
                                            "mass-damping-injection.yaml"};
  for (std::size_t i = 0; i < shipped.size(); ++i) {
    SCOPED_TRACE(shipped[i]);
    const std::string stats = tmp("shipped-" + std::to_string(i) + ".json");
    const Result r = run(kBin + " --domain " + std::to_string(180 + i) + " --config " +
                         std::string(NANOLOOP_CONFIG_DIR) + "/" + shipped[i] + " --stats-json " +
                         stats + " --run 'arm all' --duration 4");
    ASSERT_EQ(r.code, 0) << r.out;
    const nlohmann::json j = read_json(stats);
    for (const auto& [cause, trips] : j["faults"].items())
      EXPECT_EQ(trips.get<std::uint64_t>(), 0u) << cause << "\n" << r.out;
    for (const auto& [axis, a] : j["axes"].items()) {
      EXPECT_NE(a["state"], "FAULT") << axis;
      EXPECT_EQ(a["cause"], "none") << axis;
    }
    const std::size_t axes = j["axes"].size();
    EXPECT_GE(j["commands_applied"].get<std::uint64_t>(), axes);  // every arm was applied
    EXPECT_GT(j["run_time_s"].get<double>(), 3.5);
  }
}

TEST(Nanoloopd, AChannelTheBackendLacksIsAConfigErrorNotARefusedStart) {
  // Exit 78 (EX_CONFIG) for every wrong config; 77 is kept for a start the system refuses.
  std::ifstream in(kConfig);
  std::stringstream text;
  text << in.rdbuf();
  std::string cfg = text.str();
  cfg.replace(cfg.find("sensor: fsm.x.angle"), 19, "sensor: fsm.x.angel");
  const std::string path = tmp("angel.yaml");
  std::ofstream(path) << cfg;
  const Result r = run(kBin + " --domain 198 --config " + path + " --duration 0.2");
  EXPECT_EQ(r.code, 78) << r.out;
  EXPECT_NE(r.out.find("axes[0].sensor: 'fsm.x.angel' is not allowed (an input channel of the sim "
                       "backend: fsm.x.angle, fsm.y.angle)"),
            std::string::npos)
      << r.out;
}

TEST(Nanoloopd, AFifoAsConfigIsRefusedAtOnce) {
  // It used to block in open() for a writer that never comes; `timeout` ends such a run with 124.
  const std::string fifo = tmp("config.fifo");
  unlink(fifo.c_str());
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  const Result r = run("timeout 10 " + kBin + " --domain 198 --config " + fifo);
  unlink(fifo.c_str());
  EXPECT_EQ(r.code, 78) << r.out;
  EXPECT_NE(r.out.find(fifo +
                       ": is a FIFO (named pipe), not allowed (a configuration is a regular file)"),
            std::string::npos)
      << r.out;
}

// Listens like systemd on NOTIFY_SOCKET and timestamps every datagram.
TEST(Nanoloopd, WatchdogPingsStopWhenTheRtLoopStalls) {
  const std::string sock = tmp("notify.sock");
  unlink(sock.c_str());
  const int fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::snprintf(addr.sun_path, sizeof addr.sun_path, "%s", sock.c_str());
  ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  timeval tv{0, 50000};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  const pid_t pid = fork();
  if (pid == 0) {
    setenv("NOTIFY_SOCKET", sock.c_str(), 1);
    setenv("WATCHDOG_USEC", "200000", 1);
    unsetenv("WATCHDOG_PID");
    execl(kBin.c_str(), kBin.c_str(), "--domain", "198", "--config", kConfig.c_str(), "--run",
          "arm all; wait 0.8; debug-stall; wait 1.2; stop", static_cast<char*>(nullptr));
    _exit(127);
  }
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  std::vector<std::pair<double, std::string>> msgs;
  while (Clock::now() - t0 < std::chrono::seconds(5)) {
    std::array<char, 512> buf{};
    const ssize_t n = recv(fd, buf.data(), buf.size() - 1, 0);
    if (n > 0)
      msgs.emplace_back(std::chrono::duration<double>(Clock::now() - t0).count(),
                        std::string(buf.data(), static_cast<std::size_t>(n)));
    int st = 0;
    if (waitpid(pid, &st, WNOHANG) == pid) break;
  }
  close(fd);
  ASSERT_FALSE(msgs.empty());
  EXPECT_EQ(msgs.front().second, "READY=1");
  double last_ping = -1, ready = -1;
  int early = 0, late = 0;
  bool status = false;
  for (const auto& [t, m] : msgs) {
    if (m == "READY=1") ready = t;
    if (m.rfind("STATUS=", 0) == 0) status = true;
    if (m == "WATCHDOG=1") {
      last_ping = t;
      // The stall starts ~0.8 s after READY (plus arming); the supervisor calls the loop stalled
      // after 200 ms without a heartbeat.
      if (t < ready + 0.7) ++early;
      if (t > ready + 1.4 && t < ready + 1.9) ++late;
    }
  }
  EXPECT_TRUE(status);
  EXPECT_GE(early, 5) << "pings every WATCHDOG_USEC/4 = 50 ms while the loop runs";
  EXPECT_EQ(late, 0) << "no ping while the RT heartbeat stands still (last ping at " << last_ping
                     << " s)";
}

TEST(Nanoloopd, VersionIsTheProjectVersionAndTheGitRevisionItWasBuiltFrom) {
  nanoloop::test::expect_version_names_the_checkout(run, kBin, "nanoloopd",
                                                    NANOLOOP_PROJECT_VERSION, NANOLOOP_SOURCE_DIR);
}

// A sensor dropout from t = 0.5 s on axis x: the sample is stale from cycle 25000 (0.5 s at
// 50 kHz, the simulated backend's own cycle count), limits.stale-cycles 5 allows five, the sixth
// trips in cycle 25005. The supervisor logs it with the cause and what caused it, the state
// changes and the script's requests are logged, the stats list the trip, and a --run with a trip
// exits 4.
TEST(Nanoloopd, ATripIsLoggedWithItsCauseAndWhatCausedItAndTheRunExitsFour) {
  const std::string cfg =
      config_with("dropout.yaml", {kNoOverrunTrip,
                                   {"          noise-density: 0      # noise off: the reference "
                                    "runs are deterministic anyway\n",
                                    "          noise-density: 0\n    faults:\n      - channel: "
                                    "fsm.x.angle\n        kind: dropout\n"
                                    "        t-start-s: 0.5\n        t-end-s: 0.6\n"}});
  const std::string stats = tmp("dropout.json");
  const Result r = run(kBin + " --domain 198 --config " + cfg + " --stats-json " + stats +
                       " --run 'arm all; wait 1.5; stop'");
  EXPECT_EQ(r.code, 4) << r.out;
  EXPECT_NE(r.out.find("axis x tripped: sensor at cycle 25005 (loop time 500.1 ms): sensor stale "
                       "for 6 samples in a "
                       "row (limits.stale-cycles 5)"),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("--run action 'arm all' (requests 1..2)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("axis x: DISABLED -> ARMED at cycle"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("axis x: ARMED -> RUNNING at cycle"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("1 trip(s) during the --run: exit 4"), std::string::npos) << r.out;
  const nlohmann::json j = read_json(stats);
  ASSERT_EQ(j["trips"].size(), 1u) << j.dump();
  EXPECT_EQ(j["trips"][0]["axis"], "x");
  EXPECT_EQ(j["trips"][0]["cause"], "sensor");
  EXPECT_EQ(j["trips"][0]["cycle"].get<std::uint64_t>(), 25005u);
  EXPECT_EQ(j["trips"][0]["value"].get<double>(), 6.0);
  EXPECT_EQ(j["trips"][0]["limit"].get<double>(), 5.0);
  EXPECT_EQ(j["trips"][0]["sensor"], "stale");
  EXPECT_EQ(j["faults"]["sensor"].get<std::uint64_t>(), 1u);
  EXPECT_EQ(j["axes"]["x"]["state"], "FAULT");
  EXPECT_EQ(j["axes"]["y"]["state"], "DISABLED");
}

// A 20 mrad step: the reference slews at limits.slew (2 mrad per cycle) while the dead time (5
// cycles) holds the mirror, so the error is 2, 4, 6 mrad: the following-error limit (5 mrad)
// trips two cycles into the move. The move's metrics say they were cut short.
TEST(Nanoloopd, ATripDuringARunMoveCutsItsMetricsShort) {
  const std::string cfg = config_with("slew-trip.yaml", {kNoOverrunTrip});
  const std::string stats = tmp("slew-trip.json");
  const Result r = run(kBin + " --domain 198 --config " + cfg + " --stats-json " + stats +
                       " --run 'arm all; wait 0.3; move x step:amplitude=0.02 for 0.05; stop'");
  EXPECT_EQ(r.code, 4) << r.out;
  EXPECT_NE(
      r.out.find("'move x step:amplitude=0.02 for 0.05': axis x tripped: following_error at cycle"),
      std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("following error 0.006 rad over the limit 0.005 rad"), std::string::npos)
      << r.out;
  const nlohmann::json j = read_json(stats);
  const nlohmann::json& m = j["moves"][0];
  EXPECT_EQ(m["source"], "run");
  EXPECT_TRUE(m["x"]["cut_short"].get<bool>()) << m.dump();
  EXPECT_EQ(m["x"]["trip"]["cause"], "following_error");
  EXPECT_NEAR(m["x"]["trip"]["into_move_s"].get<double>(), 2 / 50000.0, 1e-9);
  EXPECT_EQ(m["x"]["samples_measured"].get<std::size_t>(), 3u);
}

}  // namespace
