// Closed loop over the seam: the daemon's LoopCore runs the socketcan backend, built by the
// registry from a YAML config; on the other end of the socketpair a simulated CANopen drive
// (node 5) moves the 1.5 kg point mass of paper 001 section V. Per SYNC the drive does what a
// synchronous CiA 301 node does: it sends TPDO1 with the position it measures at the SYNC, then
// applies the force of the RPDO1 received before it for the next period. Everything runs in one
// thread, cycle by cycle (loop, then drive), on a manual clock: deterministic to the cycle.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <memory>
#include <sstream>

#include "can_seam.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/drivers/can/socketcan_backend.hpp"
#include "nanoloop/hal/point_mass.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nanoloop::drivers::can {
namespace {

using daemon::AxisState;
using daemon::Command;
using daemon::FaultCause;

constexpr double kRate = 2000.0;  // a CANopen drive's SYNC rate
constexpr double kPeriod = 1.0 / kRate;
constexpr double kPositionPerLsb = 1e-7;  // TPDO1: int32, 0.1 um
constexpr double kForcePerLsb = 0.05;     // RPDO1: int16, 50 mN
constexpr double kSafe = 0.25;            // N: 5 LSB, exact, and not 0 so "safe" is visible
constexpr double kSetpoint = 0.05;        // m

const char* const kConfig = R"(name: can-mass
loop:
  rate-hz: 2000
backend:
  type: socketcan
  options:
    interface: can0
    bitrate: 1000000
    sync:
      enabled: true
    nodes:
      - id: 5
        heartbeat-s: 0.05
    frames:
      - pdo: tpdo1
        node: 5
        deadline-s: 0.00075
        channels:
          - name: mass.position
            bits: 32
            signed: true
            scale: 1.0e-7
            unit: m
      - pdo: rpdo1
        node: 5
        channels:
          - name: mass.force
            bits: 16
            signed: true
            scale: 0.05
            unit: N
            min: -1000
            max: 1000
axes:
  - name: x
    sensor: mass.position
    actuator: mass.force
    controller:
      method: damping-injection
      mass: 1.5
      zeta: 1.0
      A: 15
      vmax: 2.0
      emax: 0.1
    limits:
      reference: [-2.0, 2.0]
      output: [-1000.0, 1000.0]
      following-error: 0.5
      stale-cycles: 3
    safe-output: 0.25
)";

/// CANopen node 5 on the far end of the socketpair: RPDO1 0x205 in, SYNC 0x080 in, TPDO1 0x185
/// out, heartbeat 0x705 (operational) every 20th SYNC = 10 ms, EMCY 0x085 on request.
class DriveNode {
 public:
  explicit DriveNode(int fd) : fd_(fd), mass_(hal::PointMassSpec{}, kPeriod) {}

  void service(std::uint64_t cycle) {
    for (;;) {
      alignas(8) std::array<std::uint8_t, 128> b{};
      const ssize_t n = ::recv(fd_, b.data(), b.size(), MSG_DONTWAIT);
      if (n <= 0) break;
      can_frame f{};
      std::memcpy(&f, b.data(), sizeof f);
      if (f.can_id == 0x205 && f.len == 2) {
        std::int16_t code = 0;
        std::memcpy(&code, f.data, 2);  // little endian on this host, as CiA 301 sends it
        force_n_ = code * kForcePerLsb;
        last_force_on_bus_n = force_n_;
      } else if (f.can_id == 0x080) {
        on_sync(cycle);
      }
    }
  }

  [[nodiscard]] double position() const noexcept { return mass_.position(); }

  bool sends_pdo = true;
  bool sends_heartbeat = true;
  std::uint64_t last_heartbeat_cycle = 0;
  double last_force_on_bus_n = 0.0;
  std::uint16_t emcy_code = 0;  ///< sent with the next SYNC, once

 private:
  void on_sync(std::uint64_t cycle) {
    if (sends_heartbeat && syncs_ % 20 == 0) {
      test::send_record(fd_, test::classic(0x705, {0x05}));
      last_heartbeat_cycle = cycle;
    }
    if (emcy_code != 0) {
      test::send_record(fd_, test::classic(0x085, {static_cast<std::uint8_t>(emcy_code & 0xFF),
                                                   static_cast<std::uint8_t>(emcy_code >> 8), 0x01,
                                                   0, 0, 0, 0, 0}));
      emcy_code = 0;
    }
    if (sends_pdo) {
      const auto code = static_cast<std::int32_t>(std::lround(mass_.position() / kPositionPerLsb));
      can_frame f = test::classic(0x185, {0, 0, 0, 0});
      std::memcpy(f.data, &code, 4);
      test::send_record(fd_, f);
    }
    mass_.step(force_n_);
    ++syncs_;
  }

  int fd_;
  hal::PointMass mass_;
  double force_n_ = 0.0;
  std::uint64_t syncs_ = 0;
};

struct Loop {
  Loop()
      : config(daemon::load_config_text(kConfig, "can-mass.yaml")),
        registry(make_registry(pair, clock)),
        backend(registry.create(config.backend_type, config.backend_options, {config.period_s()})),
        node(pair.node()) {
    backend->open();
    daemon::LoopCore::Options opt;
    opt.arm_cycles = 10;
    core = std::make_unique<daemon::LoopCore>(daemon::loop_setup(config), *backend, opt);
  }
  static hal::BackendRegistry make_registry(test::SeamPair& p, test::ManualClock& c) {
    hal::BackendRegistry r = hal::BackendRegistry::with_builtin_backends();
    add_can_backend(r, p.seam(&c, SocketSetup::kNonblocking));
    return r;
  }
  /// One cycle: time advances one period, the loop steps, the drive answers.
  void cycle() {
    clock.advance_s(kPeriod);
    core->step();
    node.service(k);
    ++k;
  }
  /// Arms at cycle 1, sets the set-point at cycle 20, runs until cycle `until`.
  void run_to_setpoint(std::uint64_t until) {
    while (k < until) {
      if (k == 1) core->apply(Command{.kind = Command::Kind::kArm});
      if (k == 20) core->apply(Command{.kind = Command::Kind::kSetpoint, .value = kSetpoint});
      cycle();
    }
  }
  [[nodiscard]] SocketCanBackend& can() { return dynamic_cast<SocketCanBackend&>(*backend); }

  test::SeamPair pair;
  test::ManualClock clock;
  daemon::Config config;
  hal::BackendRegistry registry;
  std::unique_ptr<hal::Backend> backend;
  DriveNode node;
  std::unique_ptr<daemon::LoopCore> core;
  std::uint64_t k = 0;
};

TEST(CanEndToEnd, ClosedLoopOverCanReachesTheSetPoint) {
  Loop l;
  ASSERT_EQ(l.backend->kind(), "socketcan");
  double max_error = 0.0;
  while (l.k < 4000) {  // 2 s
    l.run_to_setpoint(l.k + 1);
    if (l.k > 30) max_error = std::max(max_error, std::abs(l.core->last().axes[0].sample.error));
  }
  EXPECT_EQ(l.core->state(0), AxisState::kRunning);
  EXPECT_EQ(l.core->counters().trips[static_cast<std::size_t>(FaultCause::kBackend)], 0u);
  // A free mass under a spring-like controller is a type-2 loop: no steady-state error; what is
  // left after 2 s (> 10 time constants of the kc = 2400 N/m, 1.5 kg mode) is the 0.1 um
  // quantisation of TPDO1 and the residue of the transient.
  EXPECT_NEAR(l.node.position(), kSetpoint, 1e-5);
  EXPECT_NEAR(l.core->measurement(0), kSetpoint, 1e-5);
  // Paper 001 tunes for an error under emax = 0.1 m at vmax; a 5 cm step stays well inside.
  EXPECT_LT(max_error, kSetpoint + 1e-3);
  EXPECT_EQ(l.can().stats().sync_sent, 4000u);
  EXPECT_EQ(l.can().stats().tx_dropped, 0u);
  EXPECT_EQ(l.can().stats().unmapped, 0u);
  EXPECT_TRUE(l.can().node(5)->heartbeat_ok);
}

TEST(CanEndToEnd, DroppedNodeTripsTheAxisToItsSafeOutput) {
  Loop l;
  constexpr std::uint64_t kDrop = 2000;
  l.run_to_setpoint(kDrop);
  ASSERT_EQ(l.core->state(0), AxisState::kRunning);
  ASSERT_NEAR(l.node.position(), kSetpoint, 1e-3);
  l.node.sends_pdo = false;  // the node falls silent: no TPDO, no heartbeat
  l.node.sends_heartbeat = false;
  // Cycle kDrop still reads the TPDO sent at the previous SYNC. Its age exceeds the 0.75 ms
  // deadline (1.5 periods) from kDrop + 2 on; stale-cycles 3 allows three stale cycles, the
  // fourth, kDrop + 5, trips.
  std::vector<AxisState> state;
  while (l.k < kDrop + 200) {
    l.cycle();
    state.push_back(l.core->state(0));
  }
  for (std::uint64_t k = kDrop; k < kDrop + 5; ++k)
    EXPECT_EQ(state[k - kDrop], AxisState::kRunning) << "cycle " << k;
  for (std::uint64_t k = kDrop + 5; k < kDrop + 200; ++k) {
    ASSERT_EQ(state[k - kDrop], AxisState::kFault) << "cycle " << k;
  }
  EXPECT_EQ(l.core->fault_cause(0), FaultCause::kSensor);
  EXPECT_EQ(l.core->last().axes[0].sensor, hal::SampleStatus::kFault)
      << "100 ms later the heartbeat is missing too: stale became fault";
  EXPECT_EQ(l.node.last_force_on_bus_n, kSafe) << "the safe output is what goes on the bus";
  EXPECT_FALSE(l.can().node(5)->heartbeat_ok);
}

TEST(CanEndToEnd, LostHeartbeatTripsThroughTheBackendErrorOfTheDrivesRpdo) {
  Loop l;
  l.run_to_setpoint(1000);
  ASSERT_EQ(l.core->state(0), AxisState::kRunning);
  l.node.sends_heartbeat = false;  // the drive keeps sending TPDOs but no heartbeat
  const std::uint64_t last_hb = l.node.last_heartbeat_cycle;
  // That heartbeat is read one cycle later; 50 ms = 100 periods after that it is still in time,
  // one period more and node 5 is missing: its TPDO channel faults, and read_inputs reports
  // io_error because the node owns the RPDO: the axis trips in that cycle, before computing.
  const std::uint64_t trip = last_hb + 1 + 100 + 1;
  while (l.k <= trip + 10) {
    const std::uint64_t ran = l.k;
    l.cycle();
    if (ran < trip) {
      ASSERT_EQ(l.core->state(0), AxisState::kRunning) << "cycle " << ran;
    }
    if (ran == trip) {
      EXPECT_EQ(l.core->state(0), AxisState::kFault);
      EXPECT_EQ(l.core->last().read.error, hal::BackendError::kIoError);
      EXPECT_EQ(l.core->last().axes[0].sensor, hal::SampleStatus::kFault);
      EXPECT_EQ(l.node.last_force_on_bus_n, kSafe) << "the safe value goes out in the trip cycle";
    }
  }
  EXPECT_EQ(l.core->state(0), AxisState::kFault);
  EXPECT_EQ(l.core->fault_cause(0), FaultCause::kBackend);
  EXPECT_EQ(l.node.last_force_on_bus_n, kSafe);
}

TEST(CanEndToEnd, DriveEmcyTripsTheAxisInTheCycleItArrives) {
  Loop l;
  l.run_to_setpoint(1000);
  ASSERT_EQ(l.core->state(0), AxisState::kRunning);
  l.node.emcy_code = 0x2310;  // CiA 301: continuous over-current; sent at the next SYNC
  l.cycle();                  // cycle 1000: the drive sends the EMCY at its SYNC
  EXPECT_EQ(l.core->state(0), AxisState::kRunning);
  l.cycle();  // cycle 1001 reads it, trips, and sends the safe value
  EXPECT_EQ(l.core->state(0), AxisState::kFault);
  EXPECT_EQ(l.core->last().read.error, hal::BackendError::kIoError);
  EXPECT_EQ(l.core->fault_cause(0), FaultCause::kBackend);
  ASSERT_TRUE(l.can().last_emcy(5).has_value());
  EXPECT_EQ(l.can().last_emcy(5)->code, 0x2310);
  EXPECT_EQ(l.node.last_force_on_bus_n, kSafe);
}

TEST(CanEndToEnd, TheReadmeExampleConfigLoadsAndBuildsTheBackend) {
  // drivers/can/README.md's YAML block, as a person would paste it, plus one axis.
  std::ifstream f(NANOLOOP_CAN_README);
  ASSERT_TRUE(f) << NANOLOOP_CAN_README;
  std::stringstream all;
  all << f.rdbuf();
  const std::string text = all.str();
  const std::size_t begin = text.find("```yaml\n");
  ASSERT_NE(begin, std::string::npos);
  const std::size_t end = text.find("```", begin + 8);
  const std::string yaml = "name: can-readme\nloop:\n  rate-hz: 1000\n" +
                           text.substr(begin + 8, end - begin - 8) +
                           R"(axes:
  - name: x
    sensor: stage.x.position
    actuator: stage.x.force
    controller: {method: damping-injection, mass: 1.5, zeta: 1.0, A: 15, vmax: 2.0, emax: 0.1}
    limits: {reference: [-1, 1], output: [-1000, 1000], following-error: 0.5}
    safe-output: 0
)";
  const daemon::Config c = daemon::load_config_text(yaml, "README.md");
  test::SeamPair pair;
  hal::BackendRegistry r = hal::BackendRegistry::with_builtin_backends();
  add_can_backend(r, pair.seam());
  std::unique_ptr<hal::Backend> b;
  try {
    b = r.create(c.backend_type, c.backend_options, {c.period_s()});
  } catch (const hal::OptionError& e) {
    FAIL() << e.what();
  }
  ASSERT_EQ(b->inputs().size(), 1u);
  ASSERT_EQ(b->outputs().size(), 2u);
  EXPECT_EQ(b->outputs()[1].name, "stage.x.enable");
  const auto& can = dynamic_cast<SocketCanBackend&>(*b);
  EXPECT_EQ(can.config().frames[0].id, 0x185u);
  EXPECT_EQ(can.config().frames[1].id, 0x205u);
  EXPECT_EQ(*can.config().frames[0].signals[0].raw_max, 0x7FFFFFFEu);
  EXPECT_NO_THROW(daemon::LoopCore(daemon::loop_setup(c), *b));
}

}  // namespace
}  // namespace nanoloop::drivers::can
