// The bridge in-process, end to end over Cyclone on loopback (domain 201): nanoloopd's RT loop on
// the simulated FSM (config/fsm-pid-alpha.yaml, 50 kHz), its DDS bridge, and a raw test client
// made of the same RAII readers and writers. Each test is its own process (gtest_discover_tests),
// so each builds its own daemon.
#include <gtest/gtest.h>
#include <stdlib.h>
#include <time.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "attack_writer.hpp"
#include "nanoloop/daemon/dds/bridge.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nanoloop::daemon::dds {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

constexpr dds_domainid_t kDomain = 201;

// The daemon side: what nanoloopd_main wires together.
class Daemon {
 public:
  explicit Daemon(int decimation = 1, const std::function<void(BridgeOptions&)>& tweak = {},
                  dds_domainid_t domain = kDomain)
      : config_(make_config()) {
    backend_ = hal::BackendRegistry::with_builtin_backends().create(
        config_.backend_type, config_.backend_options, {config_.period_s()});
    loop_ = std::make_unique<RtLoop>(RtSetup{loop_setup(config_), config_.realtime}, *backend_);
    producer_ = std::make_unique<CommandProducer>(*loop_);
    BridgeOptions o;
    o.domain = domain;
    o.thread_priority = 10;  // as nanoloopd's default: not starved by a parallel build
    o.telemetry_decimation = decimation;
    o.warn = [this](std::string_view w) {
      std::printf("bridge: %.*s\n", static_cast<int>(w.size()), w.data());
      const std::lock_guard lock(log_mu_);
      log_.emplace_back(w);
    };
    o.lease_log = [this](std::string_view w) {
      std::printf("lease: %.*s\n", static_cast<int>(w.size()), w.data());
      const std::lock_guard lock(log_mu_);
      log_.emplace_back(w);
    };
    if (tweak) tweak(o);
    bridge_ = std::make_unique<Bridge>(config_, *loop_, *producer_, o, [this](const CycleRecord&) {
      ++records_;
      // The record sink runs on the publisher thread: a slow one (a CSV on a slow disk) stalls
      // the telemetry ring's one consumer.
      if (const int ms = stall_ms_.exchange(0); ms > 0)
        std::this_thread::sleep_for(std::chrono::milliseconds(ms));
    });
    loop_->start();
    bridge_->start();
  }
  ~Daemon() { stop(); }
  void stop() {
    if (stopped_) return;
    stopped_ = true;
    bridge_->stop_accepting();
    loop_->request_stop();
    loop_->join();
    bridge_->stop();
  }
  static Config make_config() {
    Config c = load_config(NANOLOOP_CONFIG_DIR "/fsm-pid-alpha.yaml");
    // A test, not a lab: run without privileges too, sleep instead of spinning, no pinning.
    c.realtime.best_effort = true;
    c.realtime.wait = rt::WaitMode::kSleep;
    c.realtime.cpu = -1;
    return c;
  }
  RtLoop& loop() { return *loop_; }
  Bridge& bridge() { return *bridge_; }
  std::uint64_t records() const { return records_.load(); }
  /// Every line the bridge logged (warnings, lease changes).
  std::vector<std::string> log() const {
    const std::lock_guard lock(log_mu_);
    return log_;
  }
  /// The publisher thread stops for `d` at its next record.
  void stall_publisher(std::chrono::milliseconds d) { stall_ms_ = static_cast<int>(d.count()); }

 private:
  Config config_;
  std::unique_ptr<hal::Backend> backend_;
  std::unique_ptr<RtLoop> loop_;
  std::unique_ptr<CommandProducer> producer_;
  std::unique_ptr<Bridge> bridge_;
  std::atomic<std::uint64_t> records_{0};
  std::atomic<int> stall_ms_{0};
  bool stopped_ = false;
  mutable std::mutex log_mu_;
  std::vector<std::string> log_;
};

// A raw client: the same readers and writers the `nanoloop` client uses.
class Client {
 public:
  explicit Client(dds_domainid_t domain = kDomain)
      : p_(make_participant(domain)),
        status_(create_reader<nanoloop_msg_Status>(p_)),
        replies_(create_reader<nanoloop_msg_Reply>(p_)),
        telemetry_(create_reader<nanoloop_msg_Telemetry>(p_)),
        commands_(create_writer<nanoloop_msg_Command>(p_)),
        trajectories_(create_writer<nanoloop_msg_Trajectory>(p_)),
        setpoints_(create_writer<nanoloop_msg_Setpoint>(p_)) {
    EXPECT_TRUE(commands_.wait_for_readers(1, 5s));
    EXPECT_TRUE(trajectories_.wait_for_readers(1, 5s));
    EXPECT_TRUE(setpoints_.wait_for_readers(1, 5s));
  }

  struct Status {
    std::string daemon;
    std::vector<std::string> axes;
    std::vector<nanoloop_msg_AxisState> states;
    std::uint64_t cycles = 0, commands_rejected = 0;
  };
  std::optional<Status> status(std::chrono::milliseconds timeout) {
    std::optional<Status> out;
    const auto until = Clock::now() + timeout;
    while (!out && Clock::now() < until) {
      (void)status_.take([&](const nanoloop_msg_Status& s) {
        Status st{from(s.daemon), {}, {}, s.cycles, s.commands_rejected};
        for (std::uint32_t i = 0; i < s.axes._length; ++i) {
          st.axes.push_back(from(s.axes._buffer[i].name));
          st.states.push_back(s.axes._buffer[i].state);
        }
        out = st;
      });
      if (!out) std::this_thread::sleep_for(5ms);
    }
    return out;
  }
  std::uint64_t command(nanoloop_msg_CommandKind kind, const std::string& axis,
                        const std::string& args = "", const std::string& daemon = "fsm-demo",
                        bool force = false) {
    const auto c = std::make_unique<nanoloop_msg_Command>();
    put(c->daemon, daemon, "daemon");
    put(c->client, client_, "client");
    c->request_id = ++id_;
    c->kind = kind;
    put(c->axis, axis, "axis");
    put(c->args, args, "args");
    c->force = force;
    commands_.write(*c);
    return id_;
  }
  std::uint64_t trajectory(const std::string& axes, const std::string& spec) {
    nanoloop_msg_Trajectory t{};
    put(t.daemon, "fsm-demo", "daemon");
    put(t.client, client_, "client");
    t.request_id = ++id_;
    put(t.axes, axes, "axes");
    put(t.spec, spec, "spec");
    trajectories_.write(t);
    return id_;
  }
  /// A setpoint as a streaming program sends it: no client id, so no reply.
  void setpoint(const std::string& axis, double value, const std::string& daemon = "fsm-demo") {
    nanoloop_msg_Setpoint sp{};
    put(sp.daemon, daemon, "daemon");
    put(sp.axis, axis, "axis");
    sp.value = value;
    setpoints_.write(sp);
  }
  /// A setpoint that asks for a reply (as `nanoloop setpoint`): returns its request id.
  std::uint64_t setpoint_with_reply(const std::string& axis, double value) {
    nanoloop_msg_Setpoint sp{};
    put(sp.daemon, "fsm-demo", "daemon");
    put(sp.axis, axis, "axis");
    sp.value = value;
    put(sp.client, client_, "client");
    sp.request_id = ++id_;
    setpoints_.write(sp);
    return id_;
  }
  /// This client as another one: a different client id from now on.
  void set_client(std::string id) { client_ = std::move(id); }
  [[nodiscard]] const std::string& client_id() const { return client_; }
  [[nodiscard]] const Participant& participant() const { return p_; }
  struct Reply {
    std::int32_t code = -1;
    std::string message;
  };
  std::optional<Reply> reply(std::uint64_t id, std::chrono::milliseconds timeout) {
    const auto until = Clock::now() + timeout;
    for (;;) {
      (void)replies_.take([&](const nanoloop_msg_Reply& r) {
        if (from(r.client) == client_) replies_seen_[r.request_id] = {r.code, from(r.message)};
      });
      if (auto it = replies_seen_.find(id); it != replies_seen_.end()) return it->second;
      if (Clock::now() >= until) return std::nullopt;
      std::this_thread::sleep_for(2ms);
    }
  }
  std::size_t replies_seen() const { return replies_seen_.size(); }
  Reader<nanoloop_msg_Telemetry>& telemetry() { return telemetry_; }
  Reader<nanoloop_msg_Status>& status_reader() { return status_; }

 private:
  Participant p_;
  Reader<nanoloop_msg_Status> status_;
  Reader<nanoloop_msg_Reply> replies_;
  Reader<nanoloop_msg_Telemetry> telemetry_;
  Writer<nanoloop_msg_Command> commands_;
  Writer<nanoloop_msg_Trajectory> trajectories_;
  Writer<nanoloop_msg_Setpoint> setpoints_;
  std::string client_ = "loopback-test";
  std::uint64_t id_ = 100;
  std::map<std::uint64_t, Reply> replies_seen_;
};

class BridgeLoopback : public ::testing::Test {
 public:
  static void SetUpTestSuite() {
    const std::string uri =
        std::string("file://") + NANOLOOP_CONFIG_DIR + "/cyclonedds-loopback.xml";
    setenv("CYCLONEDDS_URI", uri.c_str(), 1);
  }

 protected:
  void arm_all(Client& c) {
    const std::uint64_t id = c.command(nanoloop_msg_ARM, "all");
    const std::optional<Client::Reply> r = c.reply(id, 2s);
    ASSERT_TRUE(r.has_value()) << "no reply to arm";
    ASSERT_EQ(r->code, 0) << r->message;
    const auto until = Clock::now() + 2s;
    while (Clock::now() < until && (daemon_.loop().latest().axes[0].state != AxisState::kRunning ||
                                    daemon_.loop().latest().axes[1].state != AxisState::kRunning))
      std::this_thread::sleep_for(2ms);
  }
  Daemon daemon_;
};

TEST_F(BridgeLoopback, StatusArrivesNamingTheDaemonAndItsAxes) {
  Client c;
  const std::optional<Client::Status> s = c.status(2s);
  ASSERT_TRUE(s.has_value()) << "no Status within 2 s";
  EXPECT_EQ(s->daemon, "fsm-demo");
  EXPECT_EQ(s->axes, (std::vector<std::string>{"x", "y"}));
  EXPECT_EQ(s->states, (std::vector<nanoloop_msg_AxisState>{
                           nanoloop_msg_DISABLED, nanoloop_msg_DISABLED}));  // until armed
  // ...and keeps arriving, every 100 ms: the cycle count grows.
  const std::optional<Client::Status> later = c.status(500ms);
  ASSERT_TRUE(later.has_value()) << "Status stopped within the 500 ms deadline";
  EXPECT_GT(later->cycles, s->cycles);
}

TEST_F(BridgeLoopback, ArmIsAnsweredWithCodeZeroAndTheAxesRun) {
  Client c;
  arm_all(c);
  EXPECT_EQ(daemon_.loop().latest().axes[0].state, AxisState::kRunning);
  EXPECT_EQ(daemon_.loop().latest().axes[1].state, AxisState::kRunning);
  // A valid setpoint is answered, then moves x's reference (slew 100 rad/s: 1 mrad in 10 us).
  const std::optional<Client::Reply> r = c.reply(c.setpoint_with_reply("x", 1e-3), 2s);
  ASSERT_TRUE(r.has_value()) << "no reply to a setpoint with a client id";
  EXPECT_EQ(r->code, 0) << r->message;
  EXPECT_EQ(r->message, "ok: x -> 0.001");
  const auto until = Clock::now() + 2s;
  while (Clock::now() < until && daemon_.loop().latest().axes[0].sample.reference != 1e-3)
    std::this_thread::sleep_for(2ms);
  EXPECT_EQ(daemon_.loop().latest().axes[0].sample.reference, 1e-3);
  EXPECT_EQ(daemon_.bridge().handler().rejected(), 0U);
}

TEST_F(BridgeLoopback, ASetpointToAnUnknownAxisIsCountedAndChangesNothing) {
  Client c;
  arm_all(c);
  const double x0 = daemon_.loop().latest().axes[0].sample.reference;
  c.setpoint("z", 1e-3);
  c.setpoint("x", 2e-3, "another-daemon");  // not ours: ignored, not rejected
  const auto until = Clock::now() + 2s;
  while (Clock::now() < until && (daemon_.bridge().handler().rejected() < 1 ||
                                  daemon_.bridge().handler().other_daemon() < 1))
    std::this_thread::sleep_for(2ms);
  EXPECT_EQ(daemon_.bridge().handler().rejected(), 1U);
  EXPECT_EQ(daemon_.bridge().handler().other_daemon(), 1U);
  // The same mistake with a client id is answered with the problem.
  const std::optional<Client::Reply> r = c.reply(c.setpoint_with_reply("z", 1e-3), 2s);
  ASSERT_TRUE(r.has_value()) << "no reply to a rejected setpoint with a client id";
  EXPECT_EQ(r->code, static_cast<std::int32_t>(ReplyCode::kUnknownAxis));
  EXPECT_EQ(r->message, "setpoint: axis 'z' is not one of x, y");
  std::this_thread::sleep_for(50ms);
  EXPECT_EQ(daemon_.loop().latest().axes[0].sample.reference, x0);
  // Both counted; they reach the lab through Status. The streamed one got no reply.
  std::optional<Client::Status> s;
  const auto until2 = Clock::now() + 2s;
  while (Clock::now() < until2 && (!s || s->commands_rejected < 2)) s = c.status(200ms);
  ASSERT_TRUE(s.has_value());
  EXPECT_EQ(s->commands_rejected, 2U);
  EXPECT_EQ(c.replies_seen(), 2U);  // the arm's and the answered setpoint's
}

TEST_F(BridgeLoopback, ABadTrajectoryIsAnsweredWithTheProblem) {
  Client c;
  arm_all(c);
  const std::uint64_t id = c.trajectory("x", "circle:radius=1e-3,freq=10");
  const std::optional<Client::Reply> r = c.reply(id, 2s);
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->code, static_cast<std::int32_t>(ReplyCode::kMalformed));
  EXPECT_EQ(
      r->message,
      "trajectory 'circle:radius=1e-3,freq=10': a circle moves two axes (axes \"x,y\"), got 'x'");
  const std::uint64_t ok = c.trajectory("x", "step:amplitude=1e-3");
  const std::optional<Client::Reply> r2 = c.reply(ok, 2s);
  ASSERT_TRUE(r2.has_value());
  EXPECT_EQ(r2->code, 0) << r2->message;
}

TEST_F(BridgeLoopback, TelemetrySequenceHasNoGapsOverOneSecond) {
  Client c;
  arm_all(c);
  const std::uint64_t dropped0 = daemon_.loop().stats().telemetry_dropped;
  const std::uint64_t cycle0 = daemon_.loop().latest().cycle;
  const double cpu0 = daemon_.bridge().counters().publisher_cpu_s;
  std::uint64_t first = 0, last = 0, received = 0, gaps = 0, batches = 0;
  bool any = false;
  std::size_t axes = 0;
  const auto until = Clock::now() + 1s;
  while (Clock::now() < until) {
    (void)c.telemetry().take([&](const nanoloop_msg_Telemetry& t) {
      ++batches;
      axes = t.axis_names._length;
      for (std::uint32_t k = 0; k < t.samples._length; ++k) {
        const std::uint64_t seq = t.samples._buffer[k].seq;
        if (any && seq != last + 1) ++gaps;
        if (!any) first = seq;
        any = true;
        last = seq;
        ++received;
      }
    });
    std::this_thread::sleep_for(5ms);
  }
  const std::uint64_t dropped_in_ring = daemon_.loop().stats().telemetry_dropped - dropped0;
  const std::uint64_t cycles = daemon_.loop().latest().cycle - cycle0;
  std::printf("loop: %llu cycles in 1 s; publisher thread: %.1f %% of a CPU\n",
              static_cast<unsigned long long>(cycles),
              100.0 * (daemon_.bridge().counters().publisher_cpu_s - cpu0));
  const std::uint64_t missing = any ? last - first + 1 - received : 0;
  std::printf(
      "telemetry: %llu samples in %llu batches (batch %d), seq %llu..%llu, %llu gaps, %llu "
      "missing, "
      "%llu dropped in the ring\n",
      static_cast<unsigned long long>(received), static_cast<unsigned long long>(batches),
      daemon_.bridge().batch_size(), static_cast<unsigned long long>(first),
      static_cast<unsigned long long>(last), static_cast<unsigned long long>(gaps),
      static_cast<unsigned long long>(missing), static_cast<unsigned long long>(dropped_in_ring));
  EXPECT_EQ(axes, 2U);
  // The whole second arrived (the loop's cycle rate is what the VM's timer allows: 50 kHz or less).
  EXPECT_GE(static_cast<double>(last - first + 1), 0.9 * static_cast<double>(cycles));
  // Nothing lost between the publisher and the reader; a sample the RT loop could not hand to a
  // starved publisher (the ring full) is counted in Status.telemetry_dropped.
  EXPECT_LE(missing, dropped_in_ring);
  if (dropped_in_ring == 0) {
    EXPECT_EQ(gaps, 0U);
  }
}

std::int64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

TEST_F(BridgeLoopback, EverySampleCarriesWhenItsCycleWasDueOnTheHostsMonotonicClock) {
  Client c;
  // Causality: a sample arrives after its cycle was due, and not much later (a batch is at most
  // 50 ms old when written; 1 s leaves room for a loaded machine). Consecutive cycles were due
  // whole periods apart, one or more (a skipped period makes it more), while loop time t moves
  // on by exactly one period.
  std::size_t checked = 0;
  std::uint64_t prev_seq = 0, prev_due = 0;
  double prev_t = 0.0;
  const auto until = Clock::now() + 300ms;
  while (Clock::now() < until) {
    (void)c.telemetry().take([&](const nanoloop_msg_Telemetry& t) {
      const std::int64_t now = monotonic_ns();
      for (std::uint32_t k = 0; k < t.samples._length; ++k) {
        const nanoloop_msg_Sample& x = t.samples._buffer[k];
        const auto due = static_cast<std::int64_t>(x.due_ns);
        EXPECT_LE(due, now) << "seq " << x.seq;
        EXPECT_LT(now - due, 1'000'000'000) << "seq " << x.seq;
        if (checked > 0 && x.seq == prev_seq + 1) {
          const std::uint64_t d = x.due_ns - prev_due;
          EXPECT_GE(d, 20'000U) << "seq " << x.seq;
          EXPECT_EQ(d % 20'000U, 0U) << "seq " << x.seq << ": off the 20 us grid";
          EXPECT_NEAR(x.t - prev_t, 20e-6, 1e-12) << "seq " << x.seq;
        }
        prev_seq = x.seq;
        prev_due = x.due_ns;
        prev_t = x.t;
        ++checked;
      }
    });
    std::this_thread::sleep_for(5ms);
  }
  EXPECT_GT(checked, 1000U);
}

// The publisher thread is the telemetry ring's one consumer. Stalled, the ring (8192 records,
// 164 ms at 50 kHz) fills; the RT loop then drops each record it cannot push, counts it, and runs
// on at its period: it never waits for a consumer.
TEST_F(BridgeLoopback, AStalledPublisherLeavesTheLoopItsPeriodAndEveryDroppedSampleIsCounted) {
  Client c;
  std::atomic<bool> quit{false};
  std::vector<std::uint64_t> seqs;
  seqs.reserve(200000);
  std::thread reader([&] {
    while (!quit.load()) {
      (void)c.telemetry().take([&](const nanoloop_msg_Telemetry& t) {
        for (std::uint32_t k = 0; k < t.samples._length; ++k)
          seqs.push_back(t.samples._buffer[k].seq);
      });
      std::this_thread::sleep_for(2ms);
    }
  });
  // Executed cycles per second over a window of the loop.
  const auto cycle_rate = [&](std::chrono::milliseconds window) {
    const std::uint64_t n0 = daemon_.loop().latest().cycle;
    const auto t0 = Clock::now();
    std::this_thread::sleep_for(window);
    const std::uint64_t n1 = daemon_.loop().latest().cycle;
    return static_cast<double>(n1 - n0) / std::chrono::duration<double>(Clock::now() - t0).count();
  };
  std::this_thread::sleep_for(200ms);
  const double before = cycle_rate(400ms);
  const std::uint64_t dropped0 = daemon_.loop().stats().telemetry_dropped;
  daemon_.stall_publisher(700ms);
  std::this_thread::sleep_for(50ms);
  const double during = cycle_rate(500ms);  // the publisher is asleep the whole window
  std::this_thread::sleep_for(500ms);       // it wakes, drains the ring, catches up
  daemon_.stop();                           // drains and flushes what is left
  std::this_thread::sleep_for(200ms);
  quit = true;
  reader.join();
  const RtStats s = daemon_.loop().stats();
  const std::uint64_t dropped = s.telemetry_dropped - dropped0;
  std::uint64_t missing = 0, longest_gap = 0;
  for (std::size_t k = 1; k < seqs.size(); ++k) {
    const std::uint64_t gap = seqs[k] > seqs[k - 1] ? seqs[k] - seqs[k - 1] - 1 : 0;
    missing += gap;
    longest_gap = std::max(longest_gap, gap);
  }
  std::printf(
      "loop: %.0f cycles/s before, %.0f during the stall; %llu dropped in the ring, %llu "
      "missing at the reader (longest gap %llu)\n",
      before, during, static_cast<unsigned long long>(dropped),
      static_cast<unsigned long long>(missing), static_cast<unsigned long long>(longest_gap));
  // 700 ms at the loop's rate is more than the ring holds.
  EXPECT_GT(static_cast<double>(dropped), 0.8 * 0.7 * before - 8192.0);
  // The loop kept its pace while nobody consumed (10 %: what scheduling noise on a VM explains).
  EXPECT_GE(during, 0.9 * before);
  // Every record went to the publisher or was counted as dropped: none vanished unseen.
  EXPECT_EQ(daemon_.records() + s.telemetry_dropped, daemon_.loop().latest().cycle);
  // The drop is one run of consecutive sequence numbers, exactly as long as the count, so the
  // lab sees each lost sample (a wire loss elsewhere would be a separate, shorter gap).
  ASSERT_FALSE(seqs.empty());
  if (dropped0 == 0) {
    EXPECT_EQ(longest_gap, dropped);
  }
  EXPECT_GE(missing, dropped);
}

TEST_F(BridgeLoopback, TheRtThreadStaysFreeOfDdsAndTheRecorderSeesEveryRecord) {
  Client c;
  arm_all(c);
  for (int i = 0; i < 100; ++i) c.setpoint("x", (i % 2 ? 1e-3 : -1e-3));
  std::this_thread::sleep_for(200ms);
  daemon_.stop();
  const RtStats s = daemon_.loop().stats();
  // With DDS traffic in both directions, the loop allocated nothing and faulted in no page.
  EXPECT_EQ(s.rt_allocations.allocations, 0U);
  EXPECT_EQ(s.rt_page_faults.major, 0U);
  // The sink (nanoloopd's --run recorder) gets every record the ring delivered.
  const Bridge::Counters k = daemon_.bridge().counters();
  EXPECT_EQ(daemon_.records() + s.telemetry_dropped,
            daemon_.loop().latest().cycle);  // cycles count from 1
  EXPECT_EQ(k.telemetry_samples, daemon_.records());
  EXPECT_EQ(k.write_errors, 0U);
}

TEST_F(BridgeLoopback, ADaemonThatStopsPublishingIsSeenThroughTheStatusDeadline) {
  Client c;
  ASSERT_TRUE(c.status(2s).has_value());
  EXPECT_EQ(c.status_reader().deadline_missed_total(), 0U);
  // The bridge's threads stop, its writers stay: to a client this is a daemon that hangs.
  daemon_.stop();
  const auto until = Clock::now() + 2s;
  while (Clock::now() < until && c.status_reader().deadline_missed_total() == 0)
    std::this_thread::sleep_for(10ms);
  EXPECT_GE(c.status_reader().deadline_missed_total(), 1U)
      << "no deadline missed 2 s after the last Status";
}

// ---- hostile peers: what an attacker on the network sends, with the IDL's bounds removed ------

// A 2 MiB SELECT_CONTROLLER (the IDL bounds Command.args at 64 KiB) is dropped where Cyclone
// deserializes it: the daemon never sees it, answers nothing to it, and answers the attacker's
// next, small command (same writer, reliable: delivered in order) at once. (Larger than 4 MiB,
// Cyclone drops it even earlier, before reassembly: the loopback config's MaxSampleSize, which
// the attacker here shares, refuses to send it at all;
// dds.MaxSampleSizeDropsOversizeSamplesFromAPeer tests the receiving side with a peer that has no
// bound.)
TEST_F(BridgeLoopback, ATwoMegabyteControllerIsDroppedBeforeTheDaemonSeesIt) {
  Client c;
  test::AttackWriter attacker(kDomain);
  ASSERT_TRUE(attacker.wait_matched(5s));
  const std::string huge(2u << 20, '#');  // a YAML comment of 2 MiB
  ASSERT_EQ(attacker.command("fsm-demo", c.client_id(), 900, nanoloop_msg_SELECT_CONTROLLER, "x",
                             "method: pid-alpha\n" + huge),
            DDS_RETCODE_OK);
  ASSERT_EQ(attacker.command("fsm-demo", c.client_id(), 901, nanoloop_msg_DISARM, "all", ""),
            DDS_RETCODE_OK);
  const std::optional<Client::Reply> r = c.reply(901, 5s);
  ASSERT_TRUE(r.has_value()) << "the command after the 2 MiB one was not answered";
  EXPECT_EQ(r->code, 0) << r->message;
  EXPECT_FALSE(c.reply(900, 100ms).has_value()) << "the 2 MiB controller reached the daemon";
  EXPECT_EQ(daemon_.bridge().handler().accepted(), 1U);  // the disarm only
  EXPECT_EQ(daemon_.bridge().handler().rejected(), 0U);
}

// A 2 MiB axis name (the IDL bounds it at 64 bytes) never comes back as a 2 MiB Reply: it never
// arrives. An axis name that fits but carries a newline and an ANSI escape is repeated escaped:
// no forged log line, no terminal colours, in the Reply or in the daemon's log.
TEST_F(BridgeLoopback, AnOversizeAxisNameIsDroppedAndControlCharactersAreEscaped) {
  Client c;
  arm_all(c);
  test::AttackWriter attacker(kDomain);
  ASSERT_TRUE(attacker.wait_matched(5s));
  ASSERT_EQ(attacker.setpoint("fsm-demo", std::string(2u << 20, 'x'), c.client_id(), 910, 0.0),
            DDS_RETCODE_OK);
  const std::string forged = "x\nnanoloopd error: RT loop stalled\x1b[31m";
  ASSERT_EQ(attacker.setpoint("fsm-demo", forged, c.client_id(), 911, 0.0), DDS_RETCODE_OK);
  const std::optional<Client::Reply> r = c.reply(911, 5s);
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->code, static_cast<std::int32_t>(ReplyCode::kUnknownAxis));
  EXPECT_EQ(r->message,
            "setpoint: axis 'x\\nnanoloopd error: RT loop stalled\\e[31m' is not one of x, y");
  EXPECT_FALSE(c.reply(910, 100ms).has_value()) << "the 2 MiB axis name reached the daemon";
  // The rejected setpoint is logged once a second: wait for that line, then look at all of them.
  const auto until = Clock::now() + 3s;
  const auto logged = [&] {
    for (const std::string& l : daemon_.log())
      if (l.find("RT loop stalled") != std::string::npos) return true;
    return false;
  };
  while (Clock::now() < until && !logged()) std::this_thread::sleep_for(10ms);
  EXPECT_TRUE(logged());
  for (const std::string& l : daemon_.log()) {
    EXPECT_EQ(l.find('\n'), std::string::npos) << l;
    EXPECT_EQ(l.find('\x1b'), std::string::npos) << l;
  }
}

// Every client id the daemon answers is a Reply instance its writer keeps registered (and every
// reader of it with it): 100 unique ids leave the newest 64 (kMaxRememberedClients), the 36
// oldest unregistered; each was answered, and a forgotten one that asks again is answered again.
TEST_F(BridgeLoopback, ManyUniqueClientIdsAreForgottenOldestFirst) {
  Client c;
  for (int k = 0; k < 100; ++k) {
    c.set_client("flood-" + std::to_string(k));
    const std::uint64_t id = c.command(nanoloop_msg_DISARM, "all");
    ASSERT_TRUE(c.reply(id, 2s).has_value()) << "client " << k;
  }
  Bridge::Counters k = daemon_.bridge().counters();
  EXPECT_EQ(k.clients_remembered, kMaxRememberedClients);
  EXPECT_EQ(k.clients_evicted, 100U - kMaxRememberedClients);
  c.set_client("flood-0");
  const std::uint64_t again = c.command(nanoloop_msg_DISARM, "all");
  ASSERT_TRUE(c.reply(again, 2s).has_value());
  k = daemon_.bridge().counters();
  EXPECT_EQ(k.clients_remembered, kMaxRememberedClients);
  EXPECT_EQ(k.clients_evicted, 101U - kMaxRememberedClients);
}

// ---- the design worker: tune/select never hold the reader (and disarm) up -------------------

// The worker is held inside its first design (before_deferred) for as long as the test likes:
// what a slow design, or a flood of 64 KiB controllers, looks like to the reader.
class BridgeWorker : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { BridgeLoopback::SetUpTestSuite(); }
  void TearDown() override { release(); }
  void release() {
    {
      const std::lock_guard lock(mu_);
      open_ = true;
    }
    cv_.notify_all();
  }
  bool wait_entered(std::chrono::milliseconds timeout) {
    std::unique_lock lock(mu_);
    return cv_.wait_for(lock, timeout, [&] { return entered_ > 0; });
  }
  std::mutex mu_;
  std::condition_variable cv_;
  bool open_ = false;
  int entered_ = 0;
  Daemon daemon_{1, [this](BridgeOptions& o) {
                   o.worker_queue = 4;
                   o.before_deferred = [this] {
                     std::unique_lock lock(mu_);
                     ++entered_;
                     cv_.notify_all();
                     cv_.wait(lock, [&] { return open_; });
                   };
                 }};
};

// The config's own controller for x, padded with a YAML comment to 64 KiB (the IDL's bound).
std::string padded_controller() {
  std::string yaml =
      "method: pid-alpha\nplant-gain: 12.45\nplant-w0: 130.1\nplant-zeta: 0.06\ndelay: 1.0e-4\n"
      "fc-hz: 400\nalpha: 3\ni-taming-hz: 1\n# ";
  yaml.resize(kMaxArgs - 1, 'p');
  return yaml;
}

TEST_F(BridgeWorker, AFloodOfControllersIsQueuedOrRefusedAndDisarmIsAnsweredMeanwhile) {
  Client c;
  const std::uint64_t arm = c.command(nanoloop_msg_ARM, "all");
  ASSERT_TRUE(c.reply(arm, 2s).has_value());
  const std::string yaml = padded_controller();
  // The first goes to the worker, which holds it.
  const std::uint64_t first = c.command(nanoloop_msg_SELECT_CONTROLLER, "x", yaml);
  ASSERT_TRUE(wait_entered(5s)) << "the select was not handed to the worker";
  // 19 more: 4 wait in the worker's queue, 15 are refused at once. Then a disarm.
  std::vector<std::uint64_t> flood;
  for (int k = 0; k < 19; ++k)
    flood.push_back(c.command(nanoloop_msg_SELECT_CONTROLLER, "x", yaml));
  const std::uint64_t disarm = c.command(nanoloop_msg_DISARM, "all");
  // Answered while the worker is still held: the reader never waited for a design.
  const std::optional<Client::Reply> d = c.reply(disarm, 5s);
  ASSERT_TRUE(d.has_value()) << "disarm waited for the worker";
  EXPECT_EQ(d->code, 0) << d->message;
  // The reader handles one writer's samples in order: every refusal was written before the
  // disarm's reply, so all 15 are here now, and nothing of the queued ones.
  int busy = 0;
  for (std::size_t k = 0; k < flood.size(); ++k) {
    const std::optional<Client::Reply> r = c.reply(flood[k], 0ms);
    if (k < 4) {
      EXPECT_FALSE(r.has_value()) << "queued select " << k << " answered while the worker is held";
      continue;
    }
    ASSERT_TRUE(r.has_value()) << "select " << k << " beyond the queue was not refused at once";
    EXPECT_EQ(r->code, static_cast<std::int32_t>(ReplyCode::kBusy));
    EXPECT_EQ(r->message,
              "select-controller x: busy, 4 tune/select requests are waiting for the design "
              "worker: try again");
    ++busy;
  }
  EXPECT_EQ(busy, 15);
  EXPECT_EQ(entered_, 1);
  // Released, the worker designs the held one and the 4 queued: each answered (the axis is
  // disarmed now; a swap into a DISABLED axis is accepted like one into a running one).
  release();
  for (const std::uint64_t id : {first, flood[0], flood[1], flood[2], flood[3]}) {
    const std::optional<Client::Reply> r = c.reply(id, 10s);
    ASSERT_TRUE(r.has_value()) << "queued select " << id << " never answered";
    EXPECT_EQ(r->code, 0) << r->message;
  }
}

class BridgeLoopbackDecimated : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { BridgeLoopback::SetUpTestSuite(); }
  Daemon daemon_{50};  // 1 kHz of telemetry from the 50 kHz loop
};

TEST_F(BridgeLoopbackDecimated, EveryFiftiethCycleIsPublishedWithConsecutiveSequenceNumbers) {
  Client c;
  EXPECT_EQ(daemon_.bridge().batch_size(), 10);       // 10 ms at 1 kHz
  std::vector<std::pair<std::uint64_t, double>> got;  // (seq, t)
  const auto until = Clock::now() + 500ms;
  while (Clock::now() < until) {
    (void)c.telemetry().take([&](const nanoloop_msg_Telemetry& t) {
      for (std::uint32_t k = 0; k < t.samples._length; ++k)
        got.emplace_back(t.samples._buffer[k].seq, t.samples._buffer[k].t);
    });
    std::this_thread::sleep_for(5ms);
  }
  ASSERT_GT(got.size(), 100U);
  for (std::size_t k = 1; k < got.size(); ++k) {
    ASSERT_EQ(got[k].first, got[k - 1].first + 1) << "at " << k;
    // seq = cycle / 50 and t = (cycle - 1) / 50 kHz: one published sample per ms of loop time.
    EXPECT_NEAR(got[k].second - got[k - 1].second, 1e-3, 1e-12);
    EXPECT_NEAR(got[k].second, (static_cast<double>(got[k].first) * 50 - 1) / 50000.0, 1e-9);
  }
}

// ---- the viewers' topic and the loop-health histograms (domain 192) --------------------------

constexpr dds_domainid_t kViewerDomain = 192;

class BridgeViewers : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { BridgeLoopback::SetUpTestSuite(); }
  Daemon daemon_{1, {}, kViewerDomain};
};

struct FullSample {
  double v[2][4];  // axis, channel (reference, measurement, error, output)
};

TEST_F(BridgeViewers, TheDecimatedTopicCarriesEveryDthSeqAndTheEnvelopeOfTheSamplesItStandsFor) {
  // D for the viewers' 2000 samples/s goal at the config's 50 kHz: ceil(50000 / 2000) = 25.
  ASSERT_EQ(daemon_.bridge().decimated_every(), 25);
  constexpr std::uint64_t kD = 25;
  Client c(kViewerDomain);
  auto dec = create_reader<nanoloop_msg_TelemetryDecimated>(c.participant());
  // A triangle on x (the reference moves every cycle) and the plant's noise on both: every
  // channel varies within a decimation interval, so min/max differ from the sample itself.
  const std::uint64_t arm = c.command(nanoloop_msg_ARM, "all");
  ASSERT_TRUE(c.reply(arm, 2s).has_value());
  std::this_thread::sleep_for(50ms);
  const std::uint64_t tri = c.trajectory("x", "triangle:amplitude=1e-4,freq=50");
  const auto r = c.reply(tri, 2s);
  ASSERT_TRUE(r.has_value());
  ASSERT_EQ(r->code, 0) << r->message;
  std::map<std::uint64_t, FullSample> full;
  struct Dec {
    std::uint64_t seq;
    FullSample v, lo, hi;
  };
  std::vector<Dec> got;
  std::vector<std::uint32_t> per_message;
  const auto until = Clock::now() + 600ms;
  while (Clock::now() < until) {
    (void)c.telemetry().take([&](const nanoloop_msg_Telemetry& t) {
      for (std::uint32_t k = 0; k < t.samples._length; ++k) {
        const auto& s = t.samples._buffer[k];
        FullSample f{};
        for (std::uint32_t a = 0; a < 2 && a < s.axes._length; ++a) {
          const auto& x = s.axes._buffer[a];
          const double v[4] = {x.reference, x.measurement, x.error, x.output};
          std::copy(v, v + 4, f.v[a]);
        }
        full[s.seq] = f;
      }
    });
    (void)dec.take([&](const nanoloop_msg_TelemetryDecimated& t) {
      EXPECT_EQ(t.decimation, kD);
      EXPECT_EQ(t.axis_names._length, 2U);
      per_message.push_back(t.samples._length);
      for (std::uint32_t k = 0; k < t.samples._length; ++k) {
        const auto& s = t.samples._buffer[k];
        Dec d{s.seq, {}, {}, {}};
        EXPECT_EQ(s.axes._length, 2U);
        EXPECT_EQ(s.envelope._length, 2U);
        for (std::uint32_t a = 0; a < 2 && a < s.axes._length && a < s.envelope._length; ++a) {
          const auto& x = s.axes._buffer[a];
          const double v[4] = {x.reference, x.measurement, x.error, x.output};
          std::copy(v, v + 4, d.v.v[a]);
          std::copy(s.envelope._buffer[a].lo, s.envelope._buffer[a].lo + 4, d.lo.v[a]);
          std::copy(s.envelope._buffer[a].hi, s.envelope._buffer[a].hi + 4, d.hi.v[a]);
        }
        got.push_back(d);
      }
    });
    std::this_thread::sleep_for(2ms);
  }
  const std::uint64_t dropped = daemon_.loop().stats().telemetry_dropped;
  ASSERT_GT(got.size(), 200U);  // 600 ms at 2000/s, less what the VM's timer skips
  std::size_t compared = 0, spread = 0;
  for (std::size_t i = 0; i < got.size(); ++i) {
    const Dec& d = got[i];
    EXPECT_EQ(d.seq % kD, 0U) << "seq " << d.seq;
    if (i > 0 && dropped == 0) {
      EXPECT_EQ(d.seq, got[i - 1].seq + kD) << "a gap before " << d.seq;
    }
    // The D full-rate samples it stands for: seq - D + 1 .. seq, all received on the full topic.
    bool all = d.seq >= kD;
    for (std::uint64_t q = d.seq + 1 - kD; all && q <= d.seq; ++q) all = full.contains(q);
    if (!all || i == 0) continue;  // the first may stand for fewer (published from the start)
    ++compared;
    for (int a = 0; a < 2; ++a)
      for (int ch = 0; ch < 4; ++ch) {
        double lo = full[d.seq].v[a][ch], hi = lo;
        for (std::uint64_t q = d.seq + 1 - kD; q <= d.seq; ++q) {
          lo = std::min(lo, full[q].v[a][ch]);
          hi = std::max(hi, full[q].v[a][ch]);
        }
        EXPECT_EQ(d.v.v[a][ch], full[d.seq].v[a][ch]) << "seq " << d.seq;
        EXPECT_EQ(d.lo.v[a][ch], lo) << "seq " << d.seq << " axis " << a << " channel " << ch;
        EXPECT_EQ(d.hi.v[a][ch], hi) << "seq " << d.seq << " axis " << a << " channel " << ch;
        if (hi > lo) ++spread;
      }
  }
  EXPECT_GT(compared, 100U);
  EXPECT_GT(spread, compared);  // the envelopes are not the samples themselves
  // Small batches: written at the publisher's first look after decimated_max_age (4 ms), and it
  // looks every 1 ms: at most 5 ms of 2000 samples/s, 10, and one for the edge, in the median
  // message (a publisher held off the CPU writes a longer one after).
  std::sort(per_message.begin(), per_message.end());
  ASSERT_FALSE(per_message.empty());
  EXPECT_LE(per_message[per_message.size() / 2], 11U);
}

// The bin of a coarse histogram that holds the nearest-rank p-th percentile (histogram.hpp).
const nanoloop_msg_HistogramBin* bin_of_percentile(const nanoloop_msg_LatencyHistogram& h,
                                                   double p) {
  const auto rank =
      static_cast<std::uint64_t>(std::ceil(p * static_cast<double>(h.count) / 100.0 - 1e-7));
  std::uint64_t seen = 0;
  for (std::uint32_t i = 0; i < h.bins._length; ++i) {
    seen += h.bins._buffer[i].count;
    if (seen >= std::max<std::uint64_t>(rank, 1)) return &h.bins._buffer[i];
  }
  return nullptr;
}

TEST_F(BridgeViewers, StatusHistogramBinsSumToTheCyclesAndHoldItsPercentiles) {
  Client c(kViewerDomain);
  std::this_thread::sleep_for(300ms);
  daemon_.stop();  // the loop first, then a last Status: counts that no longer move
  const std::uint64_t executed = daemon_.loop().latest().cycle;
  ASSERT_GT(executed, 1000U);
  std::this_thread::sleep_for(200ms);  // keep-last 1: what is taken now is the final Status
  bool seen = false;
  (void)c.status_reader().take([&](const nanoloop_msg_Status& s) {
    seen = true;
    for (const auto* h : {&s.wake_latency_histogram, &s.exec_time_histogram}) {
      // one wake-up and one execution per executed cycle, each in exactly one bin
      EXPECT_EQ(h->count, executed);
      std::uint64_t sum = 0, end = 0;
      for (std::uint32_t i = 0; i < h->bins._length; ++i) {
        const nanoloop_msg_HistogramBin& b = h->bins._buffer[i];
        EXPECT_GT(b.count, 0U);   // non-empty bins only
        EXPECT_GE(b.lo_ns, end);  // ascending, not overlapping
        end = b.lo_ns + b.width_ns;
        sum += b.count;
      }
      EXPECT_EQ(sum, h->count);
    }
    // The nearest-rank percentile falls in the coarse bin that holds the fine one: Status's
    // p50 and p99 lie inside the bin of the bars that holds that rank.
    const auto holds = [](const nanoloop_msg_LatencyHistogram& h, double p, std::uint64_t v) {
      const nanoloop_msg_HistogramBin* b = bin_of_percentile(h, p);
      ASSERT_NE(b, nullptr);
      EXPECT_GE(v, b->lo_ns) << "p" << p;
      if (b->width_ns > 0) {
        EXPECT_LT(v, b->lo_ns + b->width_ns) << "p" << p;
      }
    };
    holds(s.wake_latency_histogram, 50, s.wake_latency.p50_ns);
    holds(s.wake_latency_histogram, 99, s.wake_latency.p99_ns);
    holds(s.exec_time_histogram, 50, s.exec_time.p50_ns);
    holds(s.exec_time_histogram, 99, s.exec_time.p99_ns);
    EXPECT_EQ(s.telemetry_decimated_every, 25U);
  });
  EXPECT_TRUE(seen) << "no final Status";
}

}  // namespace
}  // namespace nanoloop::daemon::dds
