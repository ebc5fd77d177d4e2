// nanoloop's own CANopen heartbeat (CiA 301 7.2.8.3.2.2: COB-ID 0x700 + node id, one byte, the
// NMT state) and the drives' heartbeat consumer time written at open() by SDO (object 1016h,
// CiA 301 7.5.2.20: producer node id in bits 16-23, time in ms in bits 0-15), over the socketpair
// seam. The last test is the point of it: the process running the loop is killed with SIGKILL,
// and a simulated drive in another process, watching the heartbeat with the consumer time the
// backend wrote, sees it stop and disables within that time.
#include <gtest/gtest.h>
#include <linux/can.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <functional>
#include <thread>

#include "can_seam.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/drivers/can/socketcan_backend.hpp"
#include "nanoloop/hal/registry.hpp"
#include "rig.hpp"

namespace nanoloop::drivers::can {
namespace {

constexpr std::uint8_t kOwnNode = 0x10;  // nanoloop's node id in these tests
constexpr std::uint8_t kDrive = 5;

hal::Options base() {
  return {{"heartbeat.node-id", "16"},
          {"heartbeat.period-s", "0.005"},
          {"sync.enabled", "true"},
          {"nodes[0].id", "5"},
          {"frames[0].pdo", "rpdo1"},
          {"frames[0].node", "5"},
          {"frames[0].channels[0].name", "u"},
          {"frames[0].channels[0].bits", "16"},
          {"frames[0].channels[0].signed", "true"}};
}

hal::Options with(hal::Options o, const std::string& key, const std::string& value) {
  o.set(key, value);
  return o;
}

std::string error_key(const hal::Options& o, std::string* message = nullptr) {
  try {
    (void)socketcan_config_from_options(o);
  } catch (const hal::OptionError& e) {
    if (message != nullptr) *message = e.what();
    return e.key();
  }
  return "";
}

std::int64_t mono_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

// ---- configuration -----------------------------------------------------------------------------

TEST(CanHeartbeat, KeysAreReadAndEveryBadValueNamesItsKey) {
  const SocketCanConfig c = socketcan_config_from_options(with(
      with(base(), "nodes[0].consumer-heartbeat-s", "0.1"), "nodes[0].consumer-subindex", "3"));
  EXPECT_EQ(c.heartbeat.node_id, kOwnNode);
  EXPECT_DOUBLE_EQ(c.heartbeat.period_s, 0.005);
  EXPECT_DOUBLE_EQ(c.nodes[0].consumer_heartbeat_s, 0.1);
  EXPECT_EQ(c.nodes[0].consumer_subindex, 3);
  EXPECT_DOUBLE_EQ(c.sdo_timeout_s, 0.5);
  // Off by default: no node id, nothing produced, nothing written.
  hal::Options plain = base();
  hal::Options off;
  for (const auto& [k, v] : plain.values())
    if (k.rfind("heartbeat.", 0) != 0) off.set(k, v);
  EXPECT_EQ(socketcan_config_from_options(off).heartbeat.node_id, 0);

  std::string m;
  EXPECT_EQ(error_key(with(base(), "heartbeat.node-id", "128")), "heartbeat.node-id");
  EXPECT_EQ(error_key(with(base(), "heartbeat.node-id", "5"), &m), "heartbeat.node-id");
  EXPECT_NE(m.find("node id of its own"), std::string::npos) << m;
  EXPECT_EQ(error_key(with(base(), "heartbeat.period-s", "0")), "heartbeat.period-s");
  EXPECT_EQ(error_key(with(off, "heartbeat.period-s", "0.01"), &m), "heartbeat.period-s");
  EXPECT_NE(m.find("node-id"), std::string::npos) << m;
  EXPECT_EQ(error_key(with(off, "nodes[0].consumer-heartbeat-s", "0.1"), &m),
            "nodes[0].consumer-heartbeat-s");
  EXPECT_NE(m.find("nobody sends"), std::string::npos) << m;
  // 1016h holds whole milliseconds, 1..65535.
  EXPECT_EQ(error_key(with(base(), "nodes[0].consumer-heartbeat-s", "0.0105"), &m),
            "nodes[0].consumer-heartbeat-s");
  EXPECT_NE(m.find("whole milliseconds"), std::string::npos) << m;
  EXPECT_EQ(error_key(with(base(), "nodes[0].consumer-heartbeat-s", "70")),
            "nodes[0].consumer-heartbeat-s");
  // At least twice the producer time: 0.009 s < 2 x 0.005 s.
  EXPECT_EQ(error_key(with(base(), "nodes[0].consumer-heartbeat-s", "0.009"), &m),
            "nodes[0].consumer-heartbeat-s");
  EXPECT_NE(m.find("twice"), std::string::npos) << m;
  EXPECT_EQ(error_key(with(base(), "nodes[0].consumer-heartbeat-s", "0.01")), "");
  EXPECT_EQ(error_key(with(base(), "nodes[0].consumer-subindex", "0")),
            "nodes[0].consumer-subindex");
  EXPECT_EQ(error_key(with(base(), "sdo-timeout-s", "0")), "sdo-timeout-s");
  // The heartbeat's COB-ID 0x710 is sent: no frame may use it.
  hal::Options clash = base();
  clash.set("frames[1].id", "0x710");
  clash.set("frames[1].direction", "input");
  clash.set("frames[1].deadline-s", "0.01");
  clash.set("frames[1].channels[0].name", "x");
  clash.set("frames[1].channels[0].bits", "8");
  EXPECT_EQ(error_key(clash, &m), "frames[1].id");
  EXPECT_NE(m.find("heartbeat.node-id"), std::string::npos) << m;
}

// ---- the producer ------------------------------------------------------------------------------

TEST(CanHeartbeat, ProducedEveryPeriodAfterTheSyncWithStateOperational) {
  // 5 ms at 1 kHz: every 5th cycle, from the first write on. 2.5 ms: floor -> every 2nd cycle
  // (never later than configured).
  for (const auto& [period, divisor] : {std::pair{"0.005", 5u}, std::pair{"0.0025", 2u}}) {
    SCOPED_TRACE(period);
    test::Rig r(with(base(), "heartbeat.period-s", period), 1e-3);
    EXPECT_EQ(r.backend.codec().heartbeat_divisor(), divisor);
    std::vector<std::vector<test::Received>> per_cycle;
    for (int k = 0; k < 20; ++k) {
      ASSERT_TRUE(r.write().ok());
      per_cycle.push_back(r.received());
    }
    std::uint64_t beats = 0;
    for (std::size_t k = 0; k < per_cycle.size(); ++k) {
      const auto& rec = per_cycle[k];
      const bool due = k % divisor == 0;
      ASSERT_EQ(rec.size(), due ? 3u : 2u) << "cycle " << k;
      EXPECT_EQ(rec[0].can_id, 0x205u);  // RPDO1 of node 5
      EXPECT_EQ(rec[1].can_id, 0x080u);  // SYNC
      if (!due) continue;
      ++beats;
      EXPECT_EQ(rec[2].can_id, 0x700u + kOwnNode);
      ASSERT_EQ(rec[2].data.size(), 1u);
      EXPECT_EQ(rec[2].data[0], 0x05);  // operational
    }
    EXPECT_EQ(r.backend.stats().heartbeats_sent, beats);
    EXPECT_EQ(beats, (20 + divisor - 1) / divisor);
  }
}

TEST(CanHeartbeat, NoneWithoutANodeId) {
  const hal::Options all = base();
  hal::Options off;
  for (const auto& [k, v] : all.values())
    if (k.rfind("heartbeat.", 0) != 0) off.set(k, v);
  test::Rig r(off, 1e-3);
  for (int k = 0; k < 10; ++k) {
    ASSERT_TRUE(r.write().ok());
    for (const auto& rec : r.received()) EXPECT_NE(rec.can_id & 0x780u, 0x700u);
  }
  EXPECT_EQ(r.backend.stats().heartbeats_sent, 0u);
}

// ---- the consumer time by SDO ------------------------------------------------------------------

/// Plays node 5's SDO server on the node end: answers the first request with `reply` (built from
/// the request), records the request.
struct SdoServer {
  SdoServer(int fd, std::function<can_frame(const can_frame&)> reply)
      : thread([this, fd, reply = std::move(reply)] {
          const std::int64_t until = mono_ns() + 2'000'000'000;
          while (mono_ns() < until && !stop) {
            pollfd p{fd, POLLIN, 0};
            if (::poll(&p, 1, 5) <= 0) continue;
            can_frame f{};
            if (::recv(fd, &f, sizeof f, MSG_DONTWAIT) != static_cast<ssize_t>(sizeof f)) continue;
            if (f.can_id != 0x600u + kDrive) continue;
            request = f;
            got = true;
            const can_frame a = reply(f);
            if (a.can_id != 0) (void)::send(fd, &a, sizeof a, MSG_DONTWAIT | MSG_NOSIGNAL);
            return;
          }
        }) {}
  ~SdoServer() {
    stop = true;
    thread.join();
  }
  can_frame request{};
  std::atomic<bool> got{false};
  std::atomic<bool> stop{false};
  std::thread thread;
};

can_frame answer(std::uint8_t command, const can_frame& req, std::uint32_t code = 0) {
  can_frame a = test::classic(
      0x580u + kDrive,
      {command, req.data[1], req.data[2], req.data[3], static_cast<std::uint8_t>(code & 0xFF),
       static_cast<std::uint8_t>((code >> 8) & 0xFF),
       static_cast<std::uint8_t>((code >> 16) & 0xFF), static_cast<std::uint8_t>(code >> 24)});
  return a;
}

TEST(CanHeartbeat, OpenWritesTheConsumerTimeTo1016BySdoAsCiA301Says) {
  test::SeamPair pair;
  test::ManualClock clock;
  const auto cfg = socketcan_config_from_options(with(
      with(base(), "nodes[0].consumer-heartbeat-s", "0.25"), "nodes[0].consumer-subindex", "2"));
  SocketCanBackend b(cfg, 1e-3, pair.seam(&clock, SocketSetup::kNonblocking));
  can_frame req{};
  {
    SdoServer server(pair.node(), [](const can_frame& r) { return answer(0x60, r); });
    ASSERT_NO_THROW(b.open());
    server.stop = true;
    server.thread.join();
    server.thread = std::thread([] {});
    ASSERT_TRUE(server.got);
    req = server.request;
  }
  EXPECT_TRUE(b.is_open());
  EXPECT_EQ(req.can_id, 0x605u);
  ASSERT_EQ(req.len, 8);
  // 250 ms = 0x00FA, producer 0x10: entry 0x001000FA, little endian.
  const std::array<std::uint8_t, 8> want{0x23, 0x16, 0x10, 0x02, 0xFA, 0x00, 0x10, 0x00};
  for (std::size_t i = 0; i < 8; ++i) EXPECT_EQ(req.data[i], want[i]) << "byte " << i;
}

TEST(CanHeartbeat, AnAbortOrNoAnswerFailsOpenNamingTheNodeAndTheObject) {
  {
    test::SeamPair pair;
    test::ManualClock clock;
    SocketCanBackend b(
        socketcan_config_from_options(with(base(), "nodes[0].consumer-heartbeat-s", "0.1")), 1e-3,
        pair.seam(&clock, SocketSetup::kNonblocking));
    SdoServer server(pair.node(), [](const can_frame& r) { return answer(0x80, r, 0x06020000); });
    try {
      b.open();
      FAIL() << "open() accepted an SDO abort";
    } catch (const std::runtime_error& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("node 5"), std::string::npos) << m;
      EXPECT_NE(m.find("0x1016"), std::string::npos) << m;
      EXPECT_NE(m.find("0x06020000"), std::string::npos) << m;
      EXPECT_NE(m.find("object does not exist"), std::string::npos) << m;
    }
    EXPECT_FALSE(b.is_open());
  }
  {
    test::SeamPair pair;
    test::ManualClock clock;
    SocketCanBackend b(
        socketcan_config_from_options(
            with(with(base(), "nodes[0].consumer-heartbeat-s", "0.1"), "sdo-timeout-s", "0.05")),
        1e-3, pair.seam(&clock, SocketSetup::kNonblocking));
    const std::int64_t t0 = mono_ns();
    try {
      b.open();
      FAIL() << "open() went on without an SDO answer";
    } catch (const std::runtime_error& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("no answer within sdo-timeout-s = 0.05 s"), std::string::npos) << m;
      EXPECT_NE(m.find("node 5"), std::string::npos) << m;
    }
    EXPECT_GE(mono_ns() - t0, 50'000'000);
    EXPECT_FALSE(b.is_open());
  }
}

// ---- kill -9 ------------------------------------------------------------------------------------

// The loop process: nanoloopd's loop (LoopCore, this backend) at 1 kHz, nanoloop node 16 producing
// its heartbeat every 10 ms; the drive (node 5) is told to watch it with 500 ms (generous:
// this machine is shared, and a loop process descheduled for longer would fail the healthy part).
const char* const kLoopConfig = R"(name: can-heartbeat
loop:
  rate-hz: 1000
backend:
  type: socketcan
  options:
    interface: can0
    sync: {enabled: true}
    heartbeat: {node-id: 16, period-s: 0.01}
    nodes:
      - {id: 5, consumer-heartbeat-s: 0.5}
    frames:
      - pdo: tpdo1
        node: 5
        deadline-s: 0.005
        channels:
          - {name: mass.position, bits: 32, signed: true, scale: 1.0e-7, unit: m}
      - pdo: rpdo1
        node: 5
        channels:
          - {name: mass.force, bits: 16, signed: true, scale: 0.05, unit: N, min: -100, max: 100}
axes:
  - name: x
    sensor: mass.position
    actuator: mass.force
    controller: {method: damping-injection, mass: 1.5, zeta: 1.0, A: 15, vmax: 2.0, emax: 0.1}
    limits:
      reference: [-1.0, 1.0]
      output: [-100.0, 100.0]
      following-error: 0.5
      stale-cycles: 20
    safe-output: 0
)";

[[noreturn]] void run_loop_process(test::SeamPair& pair) {
  ::prctl(PR_SET_PDEATHSIG, SIGKILL);  // never outlives the test
  ::close(pair.node());
  try {
    const daemon::Config config = daemon::load_config_text(kLoopConfig, "can-heartbeat.yaml");
    hal::BackendRegistry reg = hal::BackendRegistry::with_builtin_backends();
    add_can_backend(reg, pair.seam(nullptr, kUnixSeamSetup));  // system clocks
    auto backend = reg.create(config.backend_type, config.backend_options, {config.period_s()});
    backend->open();  // writes 1016h by SDO: the drive answers
    daemon::LoopCore core(daemon::loop_setup(config), *backend);
    core.apply(daemon::Command{.kind = daemon::Command::Kind::kArm});
    timespec next{};
    ::clock_gettime(CLOCK_MONOTONIC, &next);
    for (int k = 0; k < 5000; ++k) {  // 5 s at most; the test kills it long before
      core.step();
      next.tv_nsec += 1'000'000;
      if (next.tv_nsec >= 1'000'000'000) {
        next.tv_nsec -= 1'000'000'000;
        ++next.tv_sec;
      }
      ::clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "loop process: %s\n", e.what());
    ::_exit(3);
  }
  ::_exit(0);
}

/// Node 5 as a CiA 301 drive: an SDO server for 1016h, a synchronous TPDO1 per SYNC, and a
/// heartbeat consumer: once the first heartbeat of the configured producer came, a gap longer
/// than the consumer time disables the drive (its fault reaction), latched.
struct Drive {
  explicit Drive(int node_fd) : fd(node_fd) {}
  void serve_once() {
    pollfd p{fd, POLLIN, 0};
    (void)::poll(&p, 1, 1);
    for (;;) {
      can_frame f{};
      const ssize_t n = ::recv(fd, &f, sizeof f, MSG_DONTWAIT);
      if (n != static_cast<ssize_t>(sizeof f)) break;
      const std::int64_t now = mono_ns();
      if (f.can_id == 0x600u + kDrive && f.data[0] == 0x23 && f.data[1] == 0x16 &&
          f.data[2] == 0x10) {
        std::uint32_t entry = 0;
        std::memcpy(&entry, f.data + 4, 4);
        producer = static_cast<std::uint8_t>(entry >> 16);
        consumer_ns = std::int64_t{entry & 0xFFFFu} * 1'000'000;
        const can_frame a = answer(0x60, f);
        (void)::send(fd, &a, sizeof a, MSG_DONTWAIT | MSG_NOSIGNAL);
      } else if (f.can_id == 0x080u) {
        const can_frame t = test::classic(0x185, {0, 0, 0, 0});  // at rest at 0
        (void)::send(fd, &t, sizeof t, MSG_DONTWAIT | MSG_NOSIGNAL);
      } else if (producer != 0 && f.can_id == 0x700u + producer && f.len == 1 &&
                 f.data[0] == 0x05) {
        if (last_hb != 0) max_gap_ns = std::max(max_gap_ns, now - last_hb);
        last_hb = now;
        ++beats;
      }
    }
    const std::int64_t now = mono_ns();
    if (!disabled && consumer_ns > 0 && last_hb != 0 && now - last_hb > consumer_ns) {
      disabled = true;
      disabled_at = now;
    }
  }
  int fd;
  std::uint8_t producer = 0;
  std::int64_t consumer_ns = 0;
  std::int64_t last_hb = 0;
  std::int64_t max_gap_ns = 0;
  std::uint64_t beats = 0;
  bool disabled = false;
  std::int64_t disabled_at = 0;
};

TEST(CanHeartbeat, KilledLoopProcessStopsTheHeartbeatAndTheDriveDisablesWithinItsConsumerTime) {
  test::SeamPair pair;
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0) << std::strerror(errno);
  if (pid == 0) run_loop_process(pair);
  Drive drive(pair.node());
  // Healthy for 0.4 s of heartbeats: the drive must stay enabled all along.
  const std::int64_t start = mono_ns();
  while (mono_ns() - start < 3'000'000'000 && drive.beats < 40 && !drive.disabled)
    drive.serve_once();
  const bool healthy = drive.beats >= 40 && !drive.disabled;
  const std::int64_t kill_at = mono_ns();
  ::kill(pid, SIGKILL);
  while (!drive.disabled && mono_ns() - kill_at < 2'000'000'000) drive.serve_once();
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL)
      << "the loop process ended by itself (exit " << WEXITSTATUS(status) << ") before the kill";

  // What the backend wrote at open(): nanoloop's node id and 500 ms, as configured.
  EXPECT_EQ(drive.producer, kOwnNode);
  EXPECT_EQ(drive.consumer_ns, 500'000'000);
  ASSERT_TRUE(healthy) << drive.beats << " heartbeats, disabled " << drive.disabled
                       << ", longest gap " << static_cast<double>(drive.max_gap_ns) * 1e-6 << " ms";
  EXPECT_LT(drive.max_gap_ns, drive.consumer_ns);
  ASSERT_TRUE(drive.disabled) << "the drive never saw the heartbeat stop";
  // The last heartbeat came before the kill (queued ones are read up to one poll later) ...
  EXPECT_LT(drive.last_hb, kill_at + 5'000'000);
  // ... and the drive disabled one consumer time after it: within 500 ms (+ 50 ms for this
  // process's 1 ms poll and its scheduling on a loaded machine) of the kill.
  EXPECT_GE(drive.disabled_at - drive.last_hb, drive.consumer_ns);
  EXPECT_LE(drive.disabled_at - kill_at, drive.consumer_ns + 50'000'000);
}

}  // namespace
}  // namespace nanoloop::drivers::can
