// The daemon's judgement of DDS samples (dds/request_handler.hpp), without DDS: one row per kind
// of bad Setpoint, Trajectory and Command, each with the exact message the Reply carries, the
// code, and the proof that nothing reached the command ring. Then what is accepted, and what it
// pushes. The config is config/fsm-pid-alpha.yaml: daemon "fsm-demo", axes x and y, reference
// [-0.0262, 0.0262] rad, slew 100 rad/s, PID-alpha.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <regex>

#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/dds/request_handler.hpp"
#include "nanoloop/daemon/excitation_spec.hpp"

namespace nanoloop::daemon::dds {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// A kind outside the enum, as a malformed sample carries it (the enum's range ends at 7).
nanoloop_msg_CommandKind raw_kind(std::int32_t k) {
  nanoloop_msg_CommandKind kind{};
  static_assert(sizeof kind == sizeof k);
  std::memcpy(&kind, &k, sizeof kind);
  return kind;
}

struct Fake {
  CycleRecord latest{};
  std::vector<Command> pushed;
  bool full = false;
};

class RequestHandlerTest : public ::testing::Test {
 public:  // the table's lambdas call these through a RequestHandlerTest&
  RequestHandlerTest()
      : config_(load_config(NANOLOOP_CONFIG_DIR "/fsm-pid-alpha.yaml")),
        producer_([this](const Command& c) {
          if (fake_.full) return false;
          fake_.pushed.push_back(c);
          return true;
        }),
        handler_(
            config_, [this] { return fake_.latest; }, producer_, std::chrono::milliseconds(1)) {
    fake_.latest.axis_count = 2;
    set_state(AxisState::kRunning, AxisState::kRunning);
  }
  void set_state(AxisState x, AxisState y, FaultCause cause = FaultCause::kNone) {
    fake_.latest.axes[0].state = x;
    fake_.latest.axes[1].state = y;
    fake_.latest.axes[0].cause = x == AxisState::kFault ? cause : FaultCause::kNone;
    fake_.latest.axes[1].cause = y == AxisState::kFault ? cause : FaultCause::kNone;
  }

  std::optional<Outcome> setpoint(const std::string& axis, double value,
                                  std::string daemon = "fsm-demo", bool has_velocity = false,
                                  double velocity = 0.0) {
    nanoloop_msg_Setpoint s{};
    put(s.daemon, daemon, "daemon");
    put(s.axis, axis, "axis");
    put(s.client, setpoint_client_, "client");
    s.value = value;
    s.has_velocity = has_velocity;
    s.velocity = velocity;
    return handler_.on_setpoint(s);
  }
  std::optional<Outcome> trajectory(const std::string& axes, const std::string& spec,
                                    std::string daemon = "fsm-demo") {
    nanoloop_msg_Trajectory t{};
    put(t.daemon, daemon, "daemon");
    put(t.client, client_, "client");
    t.request_id = 17;
    put(t.axes, axes, "axes");
    put(t.spec, spec, "spec");
    return handler_.on_trajectory(t);
  }
  std::optional<Outcome> command(nanoloop_msg_CommandKind kind, const std::string& axis,
                                 const std::string& args = "", std::string daemon = "fsm-demo") {
    const auto c = std::make_unique<nanoloop_msg_Command>();  // 64 KiB of args
    put(c->daemon, daemon, "daemon");
    put(c->client, client_, "client");
    c->request_id = 42;
    c->kind = kind;
    put(c->axis, axis, "axis");
    put(c->args, args, "args");
    c->force = force_;
    return handler_.on_command(*c);
  }
  std::optional<Outcome> force_command(nanoloop_msg_CommandKind kind, const std::string& axis,
                                       const std::string& args) {
    force_ = true;
    std::optional<Outcome> o = command(kind, axis, args);
    force_ = false;
    return o;
  }
  bool force_ = false;
  std::string client_ = "test";
  std::string setpoint_client_;  // a streaming program's: none
  /// Lease commands as client `who`.
  std::optional<Outcome> lease(nanoloop_msg_CommandKind kind, const std::string& who,
                               const std::string& args = "", bool steal = false) {
    const std::string before = client_;
    client_ = who;
    force_ = steal;
    std::optional<Outcome> o = command(kind, "all", args);
    force_ = false;
    client_ = before;
    return o;
  }
  // The handler's clock, moved by the test.
  RequestHandler::SteadyClock::time_point now_ = RequestHandler::SteadyClock::now();
  std::vector<std::string> lease_log_;
  void use_test_clock() {
    handler_.set_clock([this] { return now_; });
    handler_.set_lease_log([this](std::string_view l) { lease_log_.emplace_back(l); });
  }

  Config config_;
  Fake fake_;
  CommandProducer producer_;
  RequestHandler handler_;
};

// ---- the rejection table -------------------------------------------------------------------

struct BadCase {
  const char* name;
  AxisState x = AxisState::kRunning;
  AxisState y = AxisState::kRunning;
  FaultCause cause = FaultCause::kNone;
  std::function<std::optional<Outcome>(RequestHandlerTest&)> send;
  ReplyCode code;
  std::string message;
};

std::string pid_keys() {
  return "plant-gain, plant-w0, plant-zeta, delay, mass-factor, fc-hz, alpha, i-taming-hz, "
         "prewarp-hz";
}

std::string design_error(const Config& config, double alpha) {
  ControllerSpec spec = config.axes[0].controller;
  std::get<controllers::PidAlphaSpec>(spec.spec).alpha = alpha;
  try {
    (void)design_controller(spec);
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(the design accepted it)";
}

// What the config reader says of a controller mapping: the Reply carries it as it is.
std::string controller_error(const std::string& yaml) {
  try {
    (void)read_controller_text(yaml, "select-controller x");
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(the config reader accepted it)";
}

std::string parse_error(const std::string& spec) {
  try {
    (void)parse_trajectory(spec);
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(the parser accepted it)";
}

TEST_F(RequestHandlerTest, EveryKindOfBadSampleIsRejectedWithItsMessageAndPushesNothing) {
  using R = RequestHandlerTest;
  const AxisState kD = AxisState::kDisabled, kA = AxisState::kArmed, kR = AxisState::kRunning,
                  kF = AxisState::kFault;
  const std::vector<BadCase> cases = {
      // setpoints
      {"setpoint unknown axis",
       kR,
       kR,
       {},
       [](R& t) { return t.setpoint("z", 1e-3); },
       ReplyCode::kUnknownAxis,
       "setpoint: axis 'z' is not one of x, y"},
      {"setpoint NaN",
       kR,
       kR,
       {},
       [](R& t) { return t.setpoint("x", kNaN); },
       ReplyCode::kNotFinite,
       "setpoint x value: nan is not a finite number"},
      {"setpoint Inf",
       kR,
       kR,
       {},
       [](R& t) { return t.setpoint("x", -kInf); },
       ReplyCode::kNotFinite,
       "setpoint x value: -inf is not a finite number"},
      {"setpoint NaN velocity",
       kR,
       kR,
       {},
       [](R& t) { return t.setpoint("x", 1e-3, "fsm-demo", true, kNaN); },
       ReplyCode::kNotFinite,
       "setpoint x velocity: nan is not a finite number"},
      {"setpoint zero velocity",
       kR,
       kR,
       {},
       [](R& t) { return t.setpoint("x", 1e-3, "fsm-demo", true, 0.0); },
       ReplyCode::kOutOfRange,
       "setpoint x velocity: 0 is not allowed (> 0: the speed of the move; without a velocity it "
       "moves at the slew limit)"},
      {"setpoint negative velocity",
       kR,
       kR,
       {},
       [](R& t) { return t.setpoint("x", 1e-3, "fsm-demo", true, -0.5); },
       ReplyCode::kOutOfRange,
       "setpoint x velocity: -0.5 is not allowed (> 0: the speed of the move; without a velocity "
       "it moves at the slew limit)"},
      {"setpoint velocity above the slew limit",
       kR,
       kR,
       {},
       [](R& t) { return t.setpoint("x", 1e-3, "fsm-demo", true, 150.0); },
       ReplyCode::kOutOfRange,
       "setpoint x velocity: 150 is above the axis's slew limit 100"},
      {"setpoint out of range",
       kR,
       kR,
       {},
       [](R& t) { return t.setpoint("y", 0.03); },
       ReplyCode::kOutOfRange,
       "setpoint y value: 0.03 is outside the reference limits [-0.0262, 0.0262]"},
      {"setpoint to an ARMED axis",
       kA,
       kR,
       {},
       [](R& t) { return t.setpoint("x", 1e-3); },
       ReplyCode::kWrongState,
       "setpoint x: the axis is ARMED, RUNNING is needed (arm it first)"},
      {"setpoint to a FAULT axis", kF, kR, FaultCause::kSensor,
       [](R& t) { return t.setpoint("x", 1e-3); }, ReplyCode::kWrongState,
       "setpoint x: the axis is in FAULT (sensor), RUNNING is needed (reset, then arm)"},
      // trajectories
      {"trajectory without axis",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("", "step:amplitude=1e-3"); },
       ReplyCode::kMalformed,
       "trajectory: axes '': an axis name is empty"},
      {"trajectory on three axes",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("x,y,z", "step:amplitude=1e-3"); },
       ReplyCode::kMalformed,
       "trajectory: axes 'x,y,z': at most two axes (x,y for a circle)"},
      {"trajectory axis twice",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("x,x", "circle:radius=1e-3,freq=10"); },
       ReplyCode::kMalformed,
       "trajectory: axes 'x,x': axis 'x' is given twice"},
      {"trajectory unknown axis",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("z", "step:amplitude=1e-3"); },
       ReplyCode::kUnknownAxis,
       "trajectory: axis 'z' is not one of x, y"},
      {"trajectory unknown kind",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("x", "stpe:amplitude=1e-3"); },
       ReplyCode::kMalformed,
       "trajectory: " + parse_error("stpe:amplitude=1e-3")},
      {"trajectory NaN parameter",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("x", "sine:amplitude=nan,freq=10"); },
       ReplyCode::kMalformed,
       "trajectory: " + parse_error("sine:amplitude=nan,freq=10")},
      {"trajectory missing key",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("x", "smooth-step:amplitude=1e-3"); },
       ReplyCode::kMalformed,
       "trajectory: " + parse_error("smooth-step:amplitude=1e-3")},
      {"circle on one axis",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("x", "circle:radius=1e-3,freq=10"); },
       ReplyCode::kMalformed,
       "trajectory 'circle:radius=1e-3,freq=10': a circle moves two axes (axes \"x,y\"), got 'x'"},
      {"step on two axes",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("x,y", "step:amplitude=1e-3"); },
       ReplyCode::kMalformed,
       "trajectory 'step:amplitude=1e-3': a step moves one axis, got 'x,y'"},
      {"trajectory on a DISABLED axis",
       kR,
       kD,
       {},
       [](R& t) { return t.trajectory("x,y", "circle:radius=1e-3,freq=10"); },
       ReplyCode::kWrongState,
       "trajectory y: the axis is DISABLED, RUNNING is needed (arm it first)"},
      {"step beyond the limits",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("x", "step:amplitude=0.03"); },
       ReplyCode::kOutOfRange,
       "trajectory x 'step:amplitude=0.03': the reference would span [0, 0.03], outside the "
       "reference limits [-0.0262, 0.0262]"},
      {"sine beyond the limits",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("x", "sine:amplitude=0.03,freq=5"); },
       ReplyCode::kOutOfRange,
       "trajectory x 'sine:amplitude=0.03,freq=5': the reference would span [-0.03, 0.03], outside "
       "the reference limits "
       "[-0.0262, 0.0262]"},
      {"circle beyond the limits in y",
       kR,
       kR,
       {},
       [](R& t) { return t.trajectory("x,y", "circle:radius=0.02,freq=5"); },
       ReplyCode::kOutOfRange,
       "trajectory y 'circle:radius=0.02,freq=5': the reference would span [0, 0.04], outside the "
       "reference limits "
       "[-0.0262, 0.0262]"},
      // commands
      {"unknown command kind",
       kR,
       kR,
       {},
       [](R& t) { return t.command(raw_kind(42), "x"); },
       ReplyCode::kMalformed,
       "command: kind 42 is not one of arm, disarm, reset-fault, tune, set-limits, "
       "stop-trajectory, select-controller, start-excitation, stop-excitation, acquire-lease, "
       "renew-lease, release-lease, start-learning, stop-learning"},
      {"arm unknown axis",
       kD,
       kD,
       {},
       [](R& t) { return t.command(nanoloop_msg_ARM, "z"); },
       ReplyCode::kUnknownAxis,
       "arm: axis 'z' is not one of x, y (or all)"},
      {"arm with args",
       kD,
       kD,
       {},
       [](R& t) { return t.command(nanoloop_msg_ARM, "x", "now"); },
       ReplyCode::kMalformed,
       "arm: takes no args, got 'now'"},
      {"arm a FAULT axis", kF, kD, FaultCause::kFollowingError,
       [](R& t) { return t.command(nanoloop_msg_ARM, "x"); }, ReplyCode::kWrongState,
       "arm x: the axis is in FAULT (following_error): reset it first"},
      {"arm all with one axis in FAULT", kD, kF, FaultCause::kSaturation,
       [](R& t) { return t.command(nanoloop_msg_ARM, "all"); }, ReplyCode::kWrongState,
       "arm y: the axis is in FAULT (saturation): reset it first"},
      {"tune all",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_TUNE, "all", "fc-hz=300"); },
       ReplyCode::kUnknownAxis,
       "tune: axis 'all' is not allowed (one axis: x, y)"},
      {"tune unknown axis",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_TUNE, "z", "fc-hz=300"); },
       ReplyCode::kUnknownAxis,
       "tune: axis 'z' is not one of x, y"},
      {"tune without parameters",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_TUNE, "x", " "); },
       ReplyCode::kMalformed,
       "tune x: no parameters given (pid-alpha takes " + pid_keys() + ")"},
      {"tune without '='",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_TUNE, "x", "fc-hz 300"); },
       ReplyCode::kMalformed,
       "tune x: 'fc-hz' is not key=value"},
      {"tune key twice",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_TUNE, "x", "alpha=2 alpha=3"); },
       ReplyCode::kMalformed,
       "tune x: 'alpha' is given twice"},
      {"tune unknown key",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_TUNE, "x", "kp=3"); },
       ReplyCode::kBadTune,
       "tune x: 'kp' is not a pid-alpha parameter (allowed: " + pid_keys() + ")"},
      {"tune NaN",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_TUNE, "x", "fc-hz=nan"); },
       ReplyCode::kNotFinite,
       "tune x: fc-hz: nan is not a finite number"},
      {"tune not a number",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_TUNE, "x", "fc-hz=fast"); },
       ReplyCode::kMalformed,
       "tune x: fc-hz: 'fast' is not a number"},
      {"tune negative crossover",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_TUNE, "x", "fc-hz=-300"); },
       ReplyCode::kBadTune,
       "tune x: fc-hz -300 is not allowed (> 0)"},
      {"tune the design refuses",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_TUNE, "x", "alpha=0.8"); },
       ReplyCode::kBadTune,
       ""},  // message filled below from the design library
      {"set-limits all",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SET_LIMITS, "all", "slew=10"); },
       ReplyCode::kUnknownAxis,
       "set-limits: axis 'all' is not allowed (one axis: x, y)"},
      {"set-limits nothing",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SET_LIMITS, "x", ""); },
       ReplyCode::kMalformed,
       "set-limits x: no limits given (expected \"reference=MIN,MAX slew=V\")"},
      {"set-limits unknown key",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SET_LIMITS, "x", "speed=3"); },
       ReplyCode::kMalformed,
       "set-limits x: unknown key 'speed' (allowed: reference, slew)"},
      {"set-limits one number",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SET_LIMITS, "x", "reference=0.01"); },
       ReplyCode::kMalformed,
       "set-limits x: reference '0.01' is not MIN,MAX"},
      {"set-limits NaN",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SET_LIMITS, "x", "reference=nan,0.01"); },
       ReplyCode::kNotFinite,
       "set-limits x: reference MIN: nan is not a finite number"},
      {"set-limits empty range",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SET_LIMITS, "x", "reference=0.01,-0.01"); },
       ReplyCode::kOutOfRange,
       "set-limits x: reference [0.01, -0.01] is empty (MIN < MAX needed)"},
      {"set-limits zero slew",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SET_LIMITS, "x", "slew=0"); },
       ReplyCode::kOutOfRange,
       "set-limits x: slew 0 is not allowed (> 0)"},
      {"set-limits wider than the config",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SET_LIMITS, "x", "reference=-0.1,0.1"); },
       ReplyCode::kOutOfRange,
       "set-limits x: reference [-0.1, 0.1] is outside the configured range [-0.0262, 0.0262]"},
      {"set-limits faster than the config",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SET_LIMITS, "x", "slew=1000"); },
       ReplyCode::kOutOfRange,
       "set-limits x: slew 1000 is above the configured 100"},
      {"select-controller all",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SELECT_CONTROLLER, "all", "method: pi2d"); },
       ReplyCode::kUnknownAxis,
       "select-controller: axis 'all' is not allowed (one axis: x, y)"},
      {"select-controller without a controller",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SELECT_CONTROLLER, "x", "  "); },
       ReplyCode::kMalformed,
       "select-controller x: no controller given (the YAML of a config's axes[].controller)"},
      {"select-controller unknown method",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SELECT_CONTROLLER, "x", "method: lqr"); },
       ReplyCode::kBadTune,
       controller_error("method: lqr")},
      {"select-controller missing key",
       kR,
       kR,
       {},
       [](R& t) {
         return t.command(nanoloop_msg_SELECT_CONTROLLER, "x",
                          "method: damping-injection\nmass: 1.5\nzeta: 1\nA: 15\nvmax: 2\n");
       },
       ReplyCode::kBadTune,
       controller_error("method: damping-injection\nmass: 1.5\nzeta: 1\nA: 15\nvmax: 2\n")},
      {"select-controller YAML syntax",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SELECT_CONTROLLER, "x", "method: [pi2d"); },
       ReplyCode::kBadTune,
       controller_error("method: [pi2d")},
      {"select-controller not a mapping",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_SELECT_CONTROLLER, "x", "pvpf"); },
       ReplyCode::kBadTune,
       "select-controller x:1: a controller is a mapping with method: and its design keys"},
      {"stop-trajectory with args",
       kR,
       kR,
       {},
       [](R& t) { return t.command(nanoloop_msg_STOP_TRAJECTORY, "x", "now"); },
       ReplyCode::kMalformed,
       "stop-trajectory: takes no args, got 'now'"},
  };
  std::uint64_t rejected = 0;
  for (BadCase c : cases) {
    SCOPED_TRACE(c.name);
    if (c.message.empty()) c.message = "tune x: pid-alpha design: " + design_error(config_, 0.8);
    set_state(c.x, c.y, c.cause);
    fake_.pushed.clear();
    const std::optional<Outcome> o = c.send(*this);
    ASSERT_TRUE(o.has_value());
    EXPECT_EQ(o->code, c.code) << to_string(o->code) << ": " << o->message;
    EXPECT_EQ(o->message, c.message);
    EXPECT_TRUE(fake_.pushed.empty()) << fake_.pushed.size() << " command(s) pushed";
    EXPECT_EQ(handler_.rejected(), ++rejected);
  }
  EXPECT_EQ(handler_.accepted(), 0U);
  // A rejected tune or set-limits leaves the axis as it was.
  EXPECT_EQ(std::get<controllers::PidAlphaSpec>(handler_.controller(0).spec).fc_hz, 400.0);
  EXPECT_EQ(handler_.limits(0).ref_max, 0.0262);
}

TEST_F(RequestHandlerTest, SamplesForAnotherDaemonAreIgnoredNotRejected) {
  EXPECT_FALSE(setpoint("x", 1e-3, "other").has_value());
  EXPECT_FALSE(trajectory("x", "step:amplitude=1e-3", "other").has_value());
  EXPECT_FALSE(command(nanoloop_msg_ARM, "all", "", "other").has_value());
  EXPECT_FALSE(command(nanoloop_msg_ARM, "all", "", "").has_value());
  EXPECT_TRUE(fake_.pushed.empty());
  EXPECT_EQ(handler_.other_daemon(), 4U);
  EXPECT_EQ(handler_.rejected(), 0U);
}

TEST_F(RequestHandlerTest, AFullRingIsBusyAndAStoppingDaemonSaysSo) {
  fake_.full = true;
  std::optional<Outcome> o = setpoint("x", 1e-3);
  EXPECT_EQ(o->code, ReplyCode::kBusy);
  EXPECT_EQ(o->message, "command ring full for 1 ms: try again");
  fake_.full = false;
  handler_.stop();
  o = command(nanoloop_msg_ARM, "x");
  EXPECT_EQ(o->code, ReplyCode::kStopping);
  EXPECT_EQ(o->message, "nanoloopd 'fsm-demo' is stopping");
  EXPECT_TRUE(fake_.pushed.empty());
  EXPECT_EQ(handler_.rejected(), 2U);
}

// ---- what is accepted, and what reaches the loop ---------------------------------------------

TEST_F(RequestHandlerTest, ASetpointInsideTheLimitsOfARunningAxisIsPushed) {
  const std::optional<Outcome> o = setpoint("y", -0.01, "fsm-demo", true, 0.5);
  ASSERT_TRUE(o && o->ok()) << o->message;
  ASSERT_EQ(fake_.pushed.size(), 1U);
  EXPECT_EQ(fake_.pushed[0].kind, Command::Kind::kSetpoint);
  EXPECT_EQ(fake_.pushed[0].axis, 1);
  EXPECT_EQ(fake_.pushed[0].value, -0.01);
  EXPECT_EQ(fake_.pushed[0].velocity, 0.5);
  EXPECT_EQ(o->message, "ok: y -> -0.01 at 0.5/s");
  // Without a velocity: 0, the slew limit's speed.
  ASSERT_TRUE(setpoint("x", 0.01)->ok());
  EXPECT_EQ(fake_.pushed[1].velocity, 0.0);
}

TEST_F(RequestHandlerTest, ACircleIsOneCommandOverBothAxesWithTheRequestId) {
  const std::optional<Outcome> o = trajectory("x,y", "circle:radius=1e-3,freq=10");
  ASSERT_TRUE(o && o->ok()) << o->message;
  ASSERT_EQ(fake_.pushed.size(), 1U);
  const Command& c = fake_.pushed[0];
  EXPECT_EQ(c.kind, Command::Kind::kTrajectory);
  EXPECT_EQ(c.axis, 0);
  EXPECT_EQ(c.axis2, 1);
  EXPECT_EQ(c.id, 17U);
  EXPECT_EQ(c.trajectory.kind(), TrajectoryKind::kCircle);
  EXPECT_EQ(c.trajectory.amplitude(), 1e-3);
}

TEST_F(RequestHandlerTest, ArmAllArmsTheDisabledAxesAndLeavesTheRunningOne) {
  set_state(AxisState::kDisabled, AxisState::kRunning);
  const std::optional<Outcome> o = command(nanoloop_msg_ARM, "all");
  ASSERT_TRUE(o && o->ok()) << o->message;
  EXPECT_EQ(o->message, "ok: x arming, y already RUNNING");
  ASSERT_EQ(fake_.pushed.size(), 1U);
  EXPECT_EQ(fake_.pushed[0].kind, Command::Kind::kArm);
  EXPECT_EQ(fake_.pushed[0].axis, 0);
  EXPECT_EQ(fake_.pushed[0].id, 42U);
}

TEST_F(RequestHandlerTest, DisarmAndResetActOnlyWhereTheyMeanSomething) {
  set_state(AxisState::kFault, AxisState::kRunning, FaultCause::kSensor);
  std::optional<Outcome> o = command(nanoloop_msg_DISARM, "all");
  ASSERT_TRUE(o && o->ok()) << o->message;
  EXPECT_EQ(o->message, "ok: x already in FAULT (sensor), y disarmed");
  ASSERT_EQ(fake_.pushed.size(), 1U);
  EXPECT_EQ(fake_.pushed[0].kind, Command::Kind::kDisarm);
  EXPECT_EQ(fake_.pushed[0].axis, 1);
  fake_.pushed.clear();
  ASSERT_TRUE(lease(nanoloop_msg_ACQUIRE_LEASE, "test", "host=lab1")->ok());  // reset needs it
  o = command(nanoloop_msg_RESET_FAULT, "all");
  ASSERT_TRUE(o && o->ok()) << o->message;
  EXPECT_EQ(o->message, "ok: x reset from sensor, y not in FAULT (RUNNING)");
  ASSERT_EQ(fake_.pushed.size(), 1U);
  EXPECT_EQ(fake_.pushed[0].kind, Command::Kind::kResetFault);
  EXPECT_EQ(fake_.pushed[0].axis, 0);
}

// The swap carries exactly the coefficients the design discretizes to (same code path as a
// config file's controller): state-space matrices, sample time and output limits.
void expect_same_coefficients(const controllers::RuntimeCoefficients& got,
                              const controllers::RuntimeCoefficients& want) {
  EXPECT_EQ(got.n, want.n);
  EXPECT_EQ(got.A, want.A);
  EXPECT_EQ(got.B, want.B);
  EXPECT_EQ(got.C, want.C);
  EXPECT_EQ(got.D, want.D);
  EXPECT_EQ(got.dt_s, want.dt_s);
  EXPECT_EQ(got.limits.max, want.limits.max);
}

TEST_F(RequestHandlerTest, TuneDesignsOutsideTheLoopAndSwapsTheDiscretizedController) {
  const std::optional<Outcome> o = command(nanoloop_msg_TUNE, "x", "fc-hz=300 alpha=2.5");
  ASSERT_TRUE(o && o->ok()) << o->message;
  ASSERT_EQ(fake_.pushed.size(), 1U);
  EXPECT_EQ(fake_.pushed[0].kind, Command::Kind::kSwapController);
  EXPECT_EQ(fake_.pushed[0].axis, 0);
  // The same coefficients as a config with fc-hz: 300, alpha: 2.5 would give (Tustin at 50 kHz).
  ControllerSpec spec = config_.axes[0].controller;
  auto& pid = std::get<controllers::PidAlphaSpec>(spec.spec);
  pid.fc_hz = 300;
  pid.alpha = 2.5;
  const controllers::RuntimeCoefficients want = controllers::discretize(
      design_controller(spec).two_dof, config_.period_s(), config_.axes[0].output);
  const controllers::RuntimeCoefficients& got = fake_.pushed[0].coefficients;
  expect_same_coefficients(got, want);
  // ...and not the coefficients it had.
  EXPECT_NE(got.A, config_.axes[0].coefficients.A);
  EXPECT_EQ(std::get<controllers::PidAlphaSpec>(handler_.controller(0).spec).fc_hz, 300.0);
  // y keeps its controller.
  EXPECT_EQ(std::get<controllers::PidAlphaSpec>(handler_.controller(1).spec).fc_hz, 400.0);
}

TEST_F(RequestHandlerTest, TuneKeepsTheAxisFiltersInTheSwappedBlock) {
  // The axis's filters follow the controller through a tune: the pushed block is the new design
  // followed by the same low-pass (order 2 + 2), as with_filters composes them.
  Config cfg = config_;
  FilterEntry lp;
  lp.section = controllers::FilterSection::low_pass(5000.0);
  cfg.axes[0].filters = {lp};
  RequestHandler handler(
      cfg, [this] { return fake_.latest; }, producer_, std::chrono::milliseconds(1));
  const auto c = std::make_unique<nanoloop_msg_Command>();
  put(c->daemon, "fsm-demo", "daemon");
  put(c->client, "test", "client");
  c->request_id = 5;
  c->kind = nanoloop_msg_TUNE;
  put(c->axis, "x", "axis");
  put(c->args, "fc-hz=300", "args");
  const std::optional<Outcome> o = handler.on_command(*c);
  ASSERT_TRUE(o && o->ok()) << o->message;
  ASSERT_EQ(fake_.pushed.size(), 1U);
  ControllerSpec spec = cfg.axes[0].controller;
  std::get<controllers::PidAlphaSpec>(spec.spec).fc_hz = 300;
  const controllers::RuntimeCoefficients bare =
      controllers::discretize(design_controller(spec).two_dof, cfg.period_s(), cfg.axes[0].output);
  const controllers::RuntimeCoefficients want = controllers::with_filters(bare, {lp.section});
  EXPECT_EQ(fake_.pushed[0].coefficients.n, bare.n + 2);
  expect_same_coefficients(fake_.pushed[0].coefficients, want);
}

TEST_F(RequestHandlerTest, SelectReplacesTheMethodAndLaterTunesTakeTheNewMethodsKeys) {
  // Paper 001's damping-injection controller in place of PID-alpha on x, sized for the mirror:
  // its mass is the FSM's high-frequency equivalent 1 / (K w0) = 1 / (12.45 * 130.1) kg. (With
  // section V's 1.5 kg the sampled loop is unstable on the mirror, and the stability gate refuses
  // it: UnstableTuneOrSelectIsRefusedAndLeavesTheControllerAsItWas.)
  const std::string yaml =
      "method: damping-injection\nmass: 6.174e-4\nzeta: 1\nA: 15\nvmax: 0.05\nemax: 0.1\n";
  const std::optional<Outcome> o = command(nanoloop_msg_SELECT_CONTROLLER, "x", yaml);
  ASSERT_TRUE(o && o->ok()) << o->message;
  EXPECT_EQ(o->message.rfind("ok: x pid-alpha -> damping-injection: new controller swapped in; "
                             "stable: sampled loop at 50000 Hz",
                             0),
            0U)
      << o->message;
  ASSERT_EQ(fake_.pushed.size(), 1U);
  EXPECT_EQ(fake_.pushed[0].kind, Command::Kind::kSwapController);
  EXPECT_EQ(fake_.pushed[0].axis, 0);
  // The coefficients are that design's, discretized at the loop rate within x's output limits.
  ControllerSpec spec;
  spec.spec = controllers::DampingInjectionSpec{6.174e-4, 1.0, 15.0, 0.05, 0.1};
  const controllers::RuntimeCoefficients want = controllers::discretize(
      design_controller(spec).two_dof, config_.period_s(), config_.axes[0].output);
  expect_same_coefficients(fake_.pushed[0].coefficients, want);
  EXPECT_EQ(handler_.method(0), "damping-injection");
  EXPECT_EQ(handler_.method(1), "pid-alpha");
  // Tunes now speak damping-injection.
  const std::optional<Outcome> bad = command(nanoloop_msg_TUNE, "x", "alpha=3");
  ASSERT_TRUE(bad.has_value());
  EXPECT_EQ(bad->message,
            "tune x: 'alpha' is not a damping-injection parameter (allowed: mass, zeta, A, vmax, "
            "emax, prewarp-hz)");
  const std::optional<Outcome> good = command(nanoloop_msg_TUNE, "x", "zeta=0.7");
  ASSERT_TRUE(good && good->ok()) << good->message;
  EXPECT_EQ(std::get<controllers::DampingInjectionSpec>(handler_.controller(0).spec).zeta, 0.7);
}

// The stability gate on the tune/select path: the sampled loop at 50 kHz on the axis's plant.
// 3 kHz puts 108 deg of dead-time lag at the crossover against PID-alpha's 53 deg of lead
// (alpha = 3): unstable. Section V's 1.5 kg damping-injection design on the 0.6 g mirror is
// unstable too. Neither reaches the ring, and the axis keeps its controller.
TEST_F(RequestHandlerTest, UnstableTuneOrSelectIsRefusedAndLeavesTheControllerAsItWas) {
  std::optional<Outcome> o = command(nanoloop_msg_TUNE, "x", "fc-hz=3000");
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->code, ReplyCode::kUnstable);
  EXPECT_EQ(
      o->message.rfind("tune x: pid-alpha refused by the stability gate, the running controller is "
                       "unchanged: unstable: the sampled loop at 50000 Hz",
                       0),
      0U)
      << o->message;
  EXPECT_NE(o->message.find("closed-loop pole(s) on or outside the unit circle: z = "),
            std::string::npos);
  o = command(nanoloop_msg_SELECT_CONTROLLER, "x",
              "method: damping-injection\nmass: 1.5\nzeta: 1\nA: 15\nvmax: 2\nemax: 0.1\n");
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->code, ReplyCode::kUnstable) << o->message;
  // Force accepts low margins, never an unstable loop.
  o = force_command(nanoloop_msg_TUNE, "x", "fc-hz=3000");
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->code, ReplyCode::kUnstable);
  EXPECT_TRUE(fake_.pushed.empty());
  EXPECT_EQ(handler_.method(0), "pid-alpha");
  EXPECT_EQ(std::get<controllers::PidAlphaSpec>(handler_.controller(0).spec).fc_hz, 400.0);
}

// 1 kHz on the 50 kHz loop with 110 us of lag (dead time plus the hold's half sample): PID-alpha's
// 53.1 deg of lead minus 360 * 1000 * 110e-6 = 39.6 deg leaves about 13.5 deg, under the 20 deg
// floor but stable. Refused without force; with force accepted and marked as such.
TEST_F(RequestHandlerTest, LowMarginTuneNeedsForceAndSaysSo) {
  std::optional<Outcome> o = command(nanoloop_msg_TUNE, "x", "fc-hz=1000");
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->code, ReplyCode::kLowMargin) << o->message;
  EXPECT_NE(o->message.find("margins below the floors: phase margin 1"), std::string::npos)
      << o->message;
  EXPECT_TRUE(fake_.pushed.empty());
  o = force_command(nanoloop_msg_TUNE, "x", "fc-hz=1000");
  ASSERT_TRUE(o && o->ok()) << o->message;
  EXPECT_NE(o->message.find("LOW MARGIN accepted on request"), std::string::npos) << o->message;
  ASSERT_EQ(fake_.pushed.size(), 1U);
  // An acceptance always carries the margins.
  o = command(nanoloop_msg_TUNE, "x", "fc-hz=400");
  ASSERT_TRUE(o && o->ok()) << o->message;
  EXPECT_NE(o->message.find("new coefficients swapped in; stable: sampled loop at 50000 Hz"),
            std::string::npos)
      << o->message;
  EXPECT_NE(o->message.find("phase margin 3"), std::string::npos) << o->message;
}

TEST_F(RequestHandlerTest, SetLimitsNarrowsTheRangeThatLaterSetpointsAreCheckedAgainst) {
  std::optional<Outcome> o = command(nanoloop_msg_SET_LIMITS, "x", "reference=-0.01,0.01 slew=5");
  ASSERT_TRUE(o && o->ok()) << o->message;
  ASSERT_EQ(fake_.pushed.size(), 1U);
  EXPECT_EQ(fake_.pushed[0].kind, Command::Kind::kSetLimits);
  EXPECT_EQ(fake_.pushed[0].limits.ref_min, -0.01);
  EXPECT_EQ(fake_.pushed[0].limits.ref_max, 0.01);
  EXPECT_EQ(fake_.pushed[0].limits.slew_per_s, 5.0);
  fake_.pushed.clear();
  o = setpoint("x", 0.02);
  EXPECT_EQ(o->code, ReplyCode::kOutOfRange);
  EXPECT_EQ(o->message, "setpoint x value: 0.02 is outside the reference limits [-0.01, 0.01]");
  EXPECT_TRUE(fake_.pushed.empty());
  EXPECT_TRUE(setpoint("y", 0.02)->ok());  // y keeps the configured range
}

// A flag is true or false in tune as in the config file (controller_params.hpp): tune took 1 and
// 0 once, where the config file refused them.
TEST(RequestHandlerFlags, TuneTakesAFlagAsTheConfigFileDoes) {
  const Config config = load_config(NANOLOOP_CONFIG_DIR "/piezo-pi2d.yaml");
  std::vector<Command> pushed;
  CommandProducer producer([&](const Command& c) {
    pushed.push_back(c);
    return true;
  });
  CycleRecord latest{};
  latest.axis_count = static_cast<std::uint8_t>(config.axes.size());
  for (std::size_t i = 0; i < config.axes.size(); ++i) latest.axes[i].state = AxisState::kRunning;
  RequestHandler handler(
      config, [&] { return latest; }, producer, std::chrono::milliseconds(1));
  const auto tune = [&](const std::string& args) {
    const auto c = std::make_unique<nanoloop_msg_Command>();
    put(c->daemon, config.name, "daemon");
    put(c->client, "test", "client");
    c->kind = nanoloop_msg_TUNE;
    put(c->axis, "x", "axis");
    put(c->args, args, "args");
    c->force = true;  // the design plant's margins are below this config's floors
    return handler.on_command(*c);
  };
  for (const char* v : {"1", "0", "yes", "on"}) {
    const std::optional<Outcome> o = tune(std::string("ignore-delay=") + v);
    ASSERT_TRUE(o.has_value());
    EXPECT_EQ(o->code, ReplyCode::kMalformed) << v;
    EXPECT_EQ(o->message,
              std::string("tune x: ignore-delay '") + v + "' is not allowed (true or false)");
  }
  EXPECT_TRUE(pushed.empty());
  const std::optional<Outcome> o = tune("ignore-delay=false");
  ASSERT_TRUE(o && o->ok()) << o->message;
  EXPECT_EQ(pushed.size(), 1U);
}

// ---- the control lease (README "One operator at a time") ------------------------------------

// "controlled by C on host H since T": T is when the lease was acquired, in UTC.
bool full_match(const std::string& text, const std::string& pattern) {
  return std::regex_match(text, std::regex(pattern));
}
std::string matches(std::string p) { return p; }
std::string since_pattern() {
  return "since [0-9]{4}-[0-9]{2}-[0-9]{2} [0-9]{2}:[0-9]{2}:[0-9]{2} UTC";
}

TEST_F(RequestHandlerTest, WhileOneClientHoldsTheLeaseAnotherIsRefusedAndNothingIsPushed) {
  use_test_clock();
  std::optional<Outcome> o = lease(nanoloop_msg_ACQUIRE_LEASE, "alice", "host=lab1");
  ASSERT_TRUE(o && o->ok()) << o->message;
  EXPECT_EQ(o->message, "ok: control lease acquired for 2000 ms (renew it every 500 ms)");
  client_ = "bob";
  set_state(AxisState::kDisabled, AxisState::kDisabled);
  o = command(nanoloop_msg_ARM, "all");
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->code, ReplyCode::kLeased);
  EXPECT_PRED2(full_match, o->message,
               matches("arm all: refused, controlled by alice on host "
                       "lab1 " +
                       since_pattern() + " \\(`--steal REASON` takes the lease over\\)"));
  set_state(AxisState::kRunning, AxisState::kRunning);
  EXPECT_EQ(trajectory("x", "step:amplitude=1e-3")->code, ReplyCode::kLeased);
  EXPECT_EQ(command(nanoloop_msg_TUNE, "x", "alpha=2.5")->code, ReplyCode::kLeased);
  EXPECT_EQ(setpoint("x", 1e-3)->code, ReplyCode::kLeased);  // a streaming program too
  EXPECT_EQ(lease(nanoloop_msg_ACQUIRE_LEASE, "bob", "host=lab2")->code, ReplyCode::kLeased);
  EXPECT_EQ(lease(nanoloop_msg_RENEW_LEASE, "bob")->code, ReplyCode::kLeased);
  EXPECT_EQ(lease(nanoloop_msg_RELEASE_LEASE, "bob")->code, ReplyCode::kLeased);
  EXPECT_TRUE(fake_.pushed.empty());
  // Anyone may make the hardware safe.
  o = command(nanoloop_msg_DISARM, "all");
  ASSERT_TRUE(o && o->ok()) << o->message;
  EXPECT_EQ(fake_.pushed.size(), 2U);
  // The holder works as before.
  client_ = "alice";
  fake_.pushed.clear();
  EXPECT_TRUE(trajectory("x", "step:amplitude=1e-3")->ok());
  EXPECT_EQ(fake_.pushed.size(), 1U);
}

TEST_F(RequestHandlerTest, StealTakesTheLeaseOverWithAReasonAndLogsIt) {
  use_test_clock();
  ASSERT_TRUE(lease(nanoloop_msg_ACQUIRE_LEASE, "alice", "host=lab1")->ok());
  // --steal without a reason is refused: the log must say why.
  std::optional<Outcome> o = lease(nanoloop_msg_ACQUIRE_LEASE, "bob", "host=lab2", true);
  EXPECT_EQ(o->code, ReplyCode::kMalformed);
  o = lease(nanoloop_msg_ACQUIRE_LEASE, "bob", "host=lab2 reason=alice left for lunch", true);
  ASSERT_TRUE(o && o->ok()) << o->message;
  EXPECT_PRED2(full_match, o->message,
               matches("ok: control lease taken over from alice on host "
                       "lab1 " +
                       since_pattern() + " \\(reason: alice left for lunch\\)"));
  ASSERT_EQ(lease_log_.size(), 2U);
  EXPECT_PRED2(
      full_match, lease_log_[1],
      matches("control lease taken over by bob on host lab2 " + since_pattern() +
              " from alice on host lab1 " + since_pattern() + ": reason: alice left for lunch"));
  // Now alice is the other client.
  client_ = "alice";
  EXPECT_EQ(command(nanoloop_msg_STOP_TRAJECTORY, "x")->code, ReplyCode::kLeased);
  EXPECT_EQ(lease(nanoloop_msg_RENEW_LEASE, "alice")->code, ReplyCode::kLeased);
}

TEST_F(RequestHandlerTest, ALeaseNotRenewedExpiresChangingNothingInTheLoop) {
  use_test_clock();
  ASSERT_TRUE(lease(nanoloop_msg_ACQUIRE_LEASE, "alice", "host=lab1")->ok());
  // Renewed every 500 ms it lasts: 10 renewals, 5 s.
  for (int k = 0; k < 10; ++k) {
    now_ += kLeaseRenew;
    ASSERT_TRUE(lease(nanoloop_msg_RENEW_LEASE, "alice")->ok()) << k;
  }
  ASSERT_TRUE(handler_.lease().has_value());
  EXPECT_EQ(handler_.lease()->client, "alice");
  // Not renewed: still held 1 ms before kLeaseDuration, gone at it.
  now_ += kLeaseDuration - std::chrono::milliseconds(1);
  handler_.expire_lease();
  EXPECT_TRUE(handler_.lease().has_value());
  now_ += std::chrono::milliseconds(1);
  handler_.expire_lease();
  EXPECT_FALSE(handler_.lease().has_value());
  EXPECT_TRUE(fake_.pushed.empty());  // nothing went to the loop
  ASSERT_EQ(lease_log_.size(), 2U);
  EXPECT_PRED2(full_match, lease_log_[1],
               matches("control lease of alice on host lab1 " + since_pattern() +
                       " expired: not renewed for 2000 ms .*nothing in the loop changed"));
  // Its holder must acquire it again; anyone else may now.
  EXPECT_EQ(lease(nanoloop_msg_RENEW_LEASE, "alice")->code, ReplyCode::kLeased);
  EXPECT_TRUE(lease(nanoloop_msg_ACQUIRE_LEASE, "bob", "host=lab2")->ok());
}

TEST_F(RequestHandlerTest, ResettingAFaultNeedsTheLeaseEvenWhenNobodyHoldsIt) {
  set_state(AxisState::kFault, AxisState::kDisabled, FaultCause::kSensor);
  std::optional<Outcome> o = command(nanoloop_msg_RESET_FAULT, "x");
  EXPECT_EQ(o->code, ReplyCode::kLeased);
  EXPECT_EQ(o->message,
            "reset-fault x: needs the control lease, and this client (test) does not hold it: "
            "acquire it first (the nanoloop client does)");
  EXPECT_TRUE(fake_.pushed.empty());
  ASSERT_TRUE(lease(nanoloop_msg_ACQUIRE_LEASE, "test", "host=lab1")->ok());
  EXPECT_TRUE(command(nanoloop_msg_RESET_FAULT, "x")->ok());
  ASSERT_EQ(fake_.pushed.size(), 1U);
  EXPECT_EQ(fake_.pushed[0].kind, Command::Kind::kResetFault);
  EXPECT_TRUE(lease(nanoloop_msg_RELEASE_LEASE, "test")->ok());
  EXPECT_FALSE(handler_.lease().has_value());
}

// ---- bounds and sanitizing ---------------------------------------------------------------------

TEST_F(RequestHandlerTest, WhatARejectionRepeatsIsEscapedAndCut) {
  // An axis name with a newline and ESC: escaped, so no forged log line and no terminal codes.
  std::optional<Outcome> o =
      command(nanoloop_msg_ARM, "x\nnanoloopd error: RT loop stalled\x1b[2J");
  EXPECT_EQ(o->code, ReplyCode::kUnknownAxis);
  EXPECT_EQ(o->message,
            "arm: axis 'x\\nnanoloopd error: RT loop stalled\\e[2J' is not one of x, y (or all)");
  // 64 KiB of args (the IDL's bound) repeated: cut to kEchoMax bytes and the length.
  const std::string args(kMaxArgs - 1, 'a');
  o = command(nanoloop_msg_ARM, "x", args);
  EXPECT_EQ(o->code, ReplyCode::kMalformed);
  EXPECT_EQ(o->message, "arm: takes no args, got '" + std::string(kEchoMax, 'a') + "... (" +
                            std::to_string(kMaxArgs - 1) + " bytes)'");
}

TEST_F(RequestHandlerTest, ADeferredSelectIsAdmittedOnTheReaderAndDesignedWhenRun) {
  const std::string yaml =
      "method: pid-alpha\nplant-gain: 12.45\nplant-w0: 130.1\n"
      "plant-zeta: 0.06\ndelay: 1e-4\nfc-hz: 400\nalpha: 3\n";
  const auto c = std::make_unique<nanoloop_msg_Command>();
  put(c->daemon, "fsm-demo", "daemon");
  put(c->client, "test", "client");
  c->request_id = 77;
  c->kind = nanoloop_msg_SELECT_CONTROLLER;
  put(c->axis, "x", "axis");
  put(c->args, yaml, "args");
  std::optional<DeferredCommand> d;
  EXPECT_FALSE(handler_.on_command(*c, &d).has_value());
  ASSERT_TRUE(d.has_value());
  EXPECT_TRUE(fake_.pushed.empty());  // nothing designed or pushed on the reader
  EXPECT_EQ(handler_.accepted() + handler_.rejected(), 0U);
  const Outcome o = handler_.run_deferred(*d);
  EXPECT_TRUE(o.ok()) << o.message;
  ASSERT_EQ(fake_.pushed.size(), 1U);
  EXPECT_EQ(fake_.pushed[0].kind, Command::Kind::kSwapController);
  EXPECT_EQ(fake_.pushed[0].id, 77U);
  // The reader's checks stay on the reader: an unknown axis is answered there, not deferred.
  put(c->axis, "z", "axis");
  const std::optional<Outcome> r = handler_.on_command(*c, &d);
  ASSERT_TRUE(r.has_value());
  EXPECT_FALSE(d.has_value());
  EXPECT_EQ(r->code, ReplyCode::kUnknownAxis);
}

// ---- start-excitation / stop-excitation ----------------------------------------------------

// What the excitation parser says of a spec at the config's 50 kHz: the Reply carries it.
std::string excitation_error(const std::string& spec) {
  try {
    (void)parse_excitation(spec, 50000.0);
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(the parser accepted it)";
}

// A multisine of 20 lines 100..5000 Hz, 0.02 A peak, 3 periods of 0.01 s at 50 kHz: 1500 samples.
const std::string kSpec =
    "multisine:f-min=100,f-max=5000,lines=20,amplitude=0.02,periods=3,period-s=0.01,transient=1";

TEST_F(RequestHandlerTest, StartExcitationArgsAreParsedAndEveryBadOneIsRefusedByName) {
  using K = nanoloop_msg_CommandKind;
  const K start = nanoloop_msg_START_EXCITATION;
  struct Case {
    std::string args;
    ReplyCode code;
    std::string message;
  };
  const std::vector<Case> cases = {
      {"", ReplyCode::kMalformed,
       "start-excitation x: no excitation given (args: SPEC "
       "[point=plant-input|reference|open-loop], SPEC one of: " +
           excitation_grammar() + ")"},
      {"multisine:f-min=10", ReplyCode::kMalformed,
       "start-excitation x: " + excitation_error("multisine:f-min=10")},
      {"wobble:amplitude=1", ReplyCode::kMalformed,
       "start-excitation x: " + excitation_error("wobble:amplitude=1")},
      {kSpec + " point=sideways", ReplyCode::kMalformed,
       "start-excitation x: " +
           [] {
             try {
               (void)parse_excitation_point("sideways");
             } catch (const std::exception& e) {
               return std::string(e.what());
             }
             return std::string("(accepted)");
           }()},
      {kSpec + " place=reference", ReplyCode::kMalformed,
       "start-excitation x: unknown key 'place' after the spec (allowed: point)"},
      // 3 A of peak on a +-2 A amplifier, from an output of 0
      {"multisine:f-min=100,f-max=5000,lines=20,amplitude=3,periods=3,period-s=0.01",
       ReplyCode::kOutOfRange,
       "start-excitation x: amplitude: the peak 3 of d around the output 0 spans [-3, 3], outside "
       "the output limits "
       "[-2, 2] (allowed: a peak of at most 2)"},
      // 0.03 rad of peak at the reference, inside +-0.0262 rad
      {"multisine:f-min=100,f-max=5000,lines=20,amplitude=0.03,periods=3,period-s=0.01 "
       "point=reference",
       ReplyCode::kOutOfRange,
       "start-excitation x: amplitude: the peak 0.03 of d around the reference 0 spans [-0.03, "
       "0.03], outside the "
       "reference limits [-0.0262, 0.0262] (allowed: a peak of at most 0.0262)"},
      {"", ReplyCode::kMalformed, "stop-excitation x: takes no args, got 'now'"},
  };
  for (std::size_t k = 0; k < cases.size(); ++k) {
    const Case& c = cases[k];
    const bool stop = k + 1 == cases.size();
    const std::optional<Outcome> o =
        stop ? command(nanoloop_msg_STOP_EXCITATION, "x", "now") : command(start, "x", c.args);
    ASSERT_TRUE(o.has_value()) << c.args;
    EXPECT_EQ(o->code, c.code) << c.args << ": " << o->message;
    EXPECT_EQ(o->message, c.message) << c.args;
  }
  EXPECT_TRUE(fake_.pushed.empty());
  EXPECT_EQ(handler_.excitation_plan(0), nullptr);
  // Not RUNNING: the state, and what to do.
  set_state(AxisState::kDisabled, AxisState::kRunning);
  std::optional<Outcome> o = command(start, "x", kSpec);
  EXPECT_EQ(o->code, ReplyCode::kWrongState);
  EXPECT_EQ(o->message,
            "start-excitation x: the axis is DISABLED, RUNNING is needed (arm it first)");
  set_state(AxisState::kFault, AxisState::kRunning, FaultCause::kSaturation);
  o = command(start, "x", kSpec);
  EXPECT_EQ(
      o->message,
      "start-excitation x: the axis is in FAULT (saturation), RUNNING is needed (reset, then arm)");
  EXPECT_EQ(command(start, "all", kSpec)->code, ReplyCode::kUnknownAxis);
  EXPECT_TRUE(fake_.pushed.empty());
  // Another client's lease refuses it, as every motion command.
  set_state(AxisState::kRunning, AxisState::kRunning);
  use_test_clock();
  ASSERT_TRUE(lease(nanoloop_msg_ACQUIRE_LEASE, "alice", "host=lab1")->ok());
  o = command(start, "x", kSpec);
  EXPECT_EQ(o->code, ReplyCode::kLeased);
  EXPECT_EQ(o->message.rfind("start-excitation x: refused, controlled by alice on host lab1", 0),
            0U)
      << o->message;
  EXPECT_EQ(command(nanoloop_msg_STOP_EXCITATION, "x")->code, ReplyCode::kLeased);
  EXPECT_TRUE(fake_.pushed.empty());
  ASSERT_TRUE(lease(nanoloop_msg_RELEASE_LEASE, "alice")->ok());
  // Accepted: the reply names the run; the command points into the plan the handler keeps.
  o = command(start, "x", kSpec + " point=reference");
  ASSERT_TRUE(o && o->ok()) << o->message;
  const ExcitationPlan* plan = handler_.excitation_plan(0);
  ASSERT_NE(plan, nullptr);
  EXPECT_EQ(o->message,
            "ok: x excitation at the reference: " + plan->describe() + "; 1500 samples, 0.03 s");
  ASSERT_EQ(fake_.pushed.size(), 1U);
  const Command& c = fake_.pushed[0];
  EXPECT_EQ(c.kind, Command::Kind::kStartExcitation);
  EXPECT_EQ(c.id, 42U);
  EXPECT_EQ(c.excitation.point, ExcitationPoint::kReference);
  EXPECT_EQ(c.excitation.source, ExcitationSource::kTable);
  EXPECT_EQ(c.excitation.table, plan->multisine.table.data());
  EXPECT_EQ(c.excitation.cycles, 1500U);      // 3 periods of 500 samples
  EXPECT_EQ(c.excitation.fade_cycles, 500U);  // 10 ms at 50 kHz
  EXPECT_EQ(command(nanoloop_msg_STOP_EXCITATION, "x")->message, "ok: x had no excitation playing");
}

TEST(RequestHandlerExcitation, OpenLoopNeedsFiniteOutputLimits) {
  Config config = load_config(NANOLOOP_CONFIG_DIR "/fsm-pid-alpha.yaml");
  config.axes[0].output.min = -std::numeric_limits<double>::infinity();
  std::vector<Command> pushed;
  CommandProducer producer([&](const Command& c) {
    pushed.push_back(c);
    return true;
  });
  CycleRecord latest{};
  latest.axis_count = 2;
  latest.axes[0].state = AxisState::kRunning;
  RequestHandler h(
      config, [&] { return latest; }, producer, std::chrono::milliseconds(1));
  const auto c = std::make_unique<nanoloop_msg_Command>();
  put(c->daemon, "fsm-demo", "daemon");
  put(c->client, "test", "client");
  c->kind = nanoloop_msg_START_EXCITATION;
  put(c->axis, "x", "axis");
  put(c->args, kSpec + " point=open-loop", "args");
  const std::optional<Outcome> o = h.on_command(*c);
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->code, ReplyCode::kOutOfRange);
  EXPECT_EQ(o->message,
            "start-excitation x: point=open-loop needs finite output limits (limits.output), and "
            "the axis has [-inf, "
            "2] (allowed without them: point=plant-input or point=reference)");
  EXPECT_TRUE(pushed.empty());
}

// The plan's lifetime against a real loop: the handler's commands go into a ring the test drains
// into a LoopCore on the simulated FSM, stepped by the test, whose last record is "latest".
TEST(RequestHandlerExcitation, ThePlanOutlivesTheRunAndASecondStartWaitsForTheLoopToLetGo) {
  Config config = load_config(NANOLOOP_CONFIG_DIR "/fsm-pid-alpha.yaml");
  const std::unique_ptr<hal::Backend> backend = make_backend(config);
  backend->open();
  LoopCore::Options opt;
  opt.start_running = true;
  LoopCore core(loop_setup(config), *backend, opt);
  std::vector<Command> ring;
  CommandProducer producer([&](const Command& c) {
    ring.push_back(c);
    return true;
  });
  RequestHandler h(
      config, [&] { return core.last(); }, producer, std::chrono::milliseconds(1));
  const auto drain = [&] {
    for (const Command& c : ring) core.apply(c);
    ring.clear();
  };
  const auto start = [&](std::uint64_t id) {
    const auto c = std::make_unique<nanoloop_msg_Command>();
    put(c->daemon, "fsm-demo", "daemon");
    put(c->client, "test", "client");
    c->request_id = id;
    c->kind = nanoloop_msg_START_EXCITATION;
    put(c->axis, "x", "axis");
    put(c->args, kSpec, "args");
    return *h.on_command(*c);
  };
  core.step();
  ASSERT_EQ(core.state(0), AxisState::kRunning);
  ASSERT_TRUE(start(1).ok());
  const ExcitationPlan* first = h.excitation_plan(0);
  ASSERT_NE(first, nullptr);
  const std::vector<double> table = first->multisine.table;  // what the loop must play
  // Still in the ring (the loop has not taken it): the record says no run is engaged, but a
  // second start would replace the plan the ring's command points into. Refused.
  core.step();
  Outcome o = start(2);
  EXPECT_EQ(o.code, ReplyCode::kWrongState);
  EXPECT_EQ(o.message, "start-excitation x: an excitation run is already engaged on the axis (" +
                           kSpec + "): stop-excitation x first, or wait for it to end");
  EXPECT_EQ(ring.size(), 1U);
  EXPECT_EQ(h.excitation_plan(0), first);
  drain();
  // Playing: refused, and the plan stays; the loop plays the plan's table sample for sample.
  std::uint64_t n = 0;
  bool refused_while_playing = false;
  while (core.excitation_engaged(0)) {
    core.step();
    const AxisRecord& r = core.last().axes[0];
    if (r.excitation_active) {
      ASSERT_EQ(r.sample.excitation, table[n % table.size()]) << n;
      ASSERT_EQ(h.excitation_plan(0), first);
      ++n;
    }
    if (n == 700 && !refused_while_playing) {
      refused_while_playing = true;
      EXPECT_EQ(start(3).code, ReplyCode::kWrongState);
      EXPECT_TRUE(ring.empty());
    }
  }
  EXPECT_TRUE(refused_while_playing);
  EXPECT_EQ(n, 1500U);
  EXPECT_EQ(h.excitation_plan(0), first);  // kept until the next start
  // Over (the fade included): a second start is accepted and runs; the first plan is replaced.
  core.step();
  o = start(4);
  ASSERT_TRUE(o.ok()) << o.message;
  ASSERT_EQ(ring.size(), 1U);
  EXPECT_EQ(ring[0].excitation.table, h.excitation_plan(0)->multisine.table.data());
  drain();
  core.step();
  EXPECT_TRUE(core.excitation_engaged(0));
  EXPECT_TRUE(core.last().axes[0].excitation_active);
  EXPECT_EQ(core.last().axes[0].excitation_starts, 2U);
  // A stop fades it out; the axis stays RUNNING.
  const auto stop = std::make_unique<nanoloop_msg_Command>();
  put(stop->daemon, "fsm-demo", "daemon");
  put(stop->client, "test", "client");
  stop->kind = nanoloop_msg_STOP_EXCITATION;
  put(stop->axis, "x", "axis");
  EXPECT_EQ(h.on_command(*stop)->message, "ok: x excitation fading out");
  drain();
  for (int k = 0; k < 600 && core.excitation_engaged(0); ++k) core.step();
  EXPECT_FALSE(core.excitation_engaged(0));
  EXPECT_EQ(core.state(0), AxisState::kRunning);
  backend->close();
}

}  // namespace
}  // namespace nanoloop::daemon::dds
