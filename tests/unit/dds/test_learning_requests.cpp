// start-learning and stop-learning (dds/request_handler.hpp, dds/learner.hpp, protocol.hpp's
// parse_learning_args), without DDS: each bad request refused with its code and a message that
// names the key, the value and what is allowed, and nothing pushed into the command ring; an
// accepted one pushes the trajectory on a whole period and its first table together. The config
// is config/piezo-pi2d.yaml: axis x, reference [-10, 10] um, output [-5, 5] V, 30 kHz, no
// feedforward: block (so a cut-off must be given).
#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/dds/request_handler.hpp"

namespace nanoloop::daemon::dds {
namespace {

template <class F>
std::pair<ReplyCode, std::string> rejection(F&& f) {
  try {
    f();
  } catch (const Rejection& r) {
    return {r.code(), r.what()};
  }
  return {ReplyCode::kOk, "(accepted)"};
}

bool has(const std::string& s, const std::string& part) {
  return s.find(part) != std::string::npos;
}

TEST(LearningArgs, TheGrammarIsSpecThenKeysWithDefaults) {
  const LearningArgs a = parse_learning_args("triangle:amplitude=1e-5,freq=35", "start-learning x");
  EXPECT_EQ(a.spec, "triangle:amplitude=1e-5,freq=35");
  EXPECT_EQ(a.iterations, 30);
  EXPECT_FALSE(a.cutoff_hz.has_value());
  EXPECT_FALSE(a.gain.has_value());
  const LearningArgs b =
      parse_learning_args("  sine:amplitude=2e-6,freq=10 iterations=5 cutoff-hz=800 gain=0.4");
  EXPECT_EQ(b.spec, "sine:amplitude=2e-6,freq=10");
  EXPECT_EQ(b.iterations, 5);
  EXPECT_EQ(b.cutoff_hz, 800.0);
  EXPECT_EQ(b.gain, 0.4);
  // What the client sends is what the daemon reads.
  const LearningArgs c = parse_learning_args(format_learning_args(b));
  EXPECT_EQ(c.spec, b.spec);
  EXPECT_EQ(c.iterations, b.iterations);
  EXPECT_EQ(c.cutoff_hz, b.cutoff_hz);
  EXPECT_EQ(c.gain, b.gain);
}

TEST(LearningArgs, BadArgsAreRefusedNamingTheKeyTheValueAndWhatIsAllowed) {
  const auto r = [](const char* args) {
    return rejection([&] { (void)parse_learning_args(args, "start-learning x"); });
  };
  EXPECT_EQ(r("").first, ReplyCode::kMalformed);
  EXPECT_TRUE(has(r("").second, "no trajectory given")) << r("").second;
  EXPECT_TRUE(has(r("iterations=3").second, "no trajectory given")) << r("iterations=3").second;
  const auto many = r("triangle:amplitude=1e-5,freq=35 iterations=201");
  EXPECT_EQ(many.first, ReplyCode::kOutOfRange);
  EXPECT_EQ(many.second,
            "start-learning x: iterations 201 is not allowed (a whole number, 0 to 200; 0 plays a "
            "kept table)");
  EXPECT_EQ(r("triangle:amplitude=1e-5,freq=35 iterations=2.5").first, ReplyCode::kOutOfRange);
  EXPECT_EQ(r("triangle:amplitude=1e-5,freq=35 iterations=lots").first, ReplyCode::kMalformed);
  const auto gain = r("triangle:amplitude=1e-5,freq=35 gain=1.5");
  EXPECT_EQ(gain,
            std::pair(ReplyCode::kOutOfRange,
                      std::string("start-learning x: gain 1.5 is not allowed (0 < gain <= 1)")));
  const auto cut = r("triangle:amplitude=1e-5,freq=35 cutoff-hz=-3");
  EXPECT_EQ(cut.first, ReplyCode::kOutOfRange);
  EXPECT_TRUE(has(cut.second, "cutoff-hz -3 is not allowed (> 0")) << cut.second;
  EXPECT_EQ(r("triangle:amplitude=1e-5,freq=35 cutoff-hz=nan").first, ReplyCode::kNotFinite);
  const auto key = r("triangle:amplitude=1e-5,freq=35 gian=0.5");
  EXPECT_EQ(key.first, ReplyCode::kMalformed);
  EXPECT_EQ(key.second,
            "start-learning x: unknown key 'gian' after the spec (allowed: iterations, cutoff-hz, "
            "gain)");
  EXPECT_EQ(r("triangle:amplitude=1e-5,freq=35 gain=0.5 gain=0.4").first, ReplyCode::kMalformed);
}

class LearningRequests : public ::testing::Test {
 protected:
  LearningRequests()
      : config_(gated(load_config(NANOLOOP_CONFIG_DIR "/piezo-pi2d.yaml"))),
        producer_([this](const Command& c) {
          if (full_) return false;
          pushed_.push_back(c);
          return true;
        }),
        handler_(
            config_, [this] { return latest_; }, producer_, std::chrono::milliseconds(1)) {
    latest_.axis_count = static_cast<std::uint8_t>(config_.axes.size());
    latest_.axes[0].state = AxisState::kRunning;
  }
  static Config gated(Config c) {
    (void)make_backend(c);  // the gate's plant: the simulator's, as nanoloopd judges with
    return c;
  }
  Outcome command(nanoloop_msg_CommandKind kind, const std::string& args,
                  const std::string& axis = "x") {
    const auto c = std::make_unique<nanoloop_msg_Command>();
    put(c->daemon, config_.name, "daemon");
    put(c->client, "test", "client");
    c->request_id = 7;
    c->kind = kind;
    put(c->axis, axis, "axis");
    put(c->args, args, "args");
    const std::optional<Outcome> o = handler_.on_command(*c);
    EXPECT_TRUE(o.has_value());
    return o.value_or(Outcome{});
  }

  Config config_;
  CycleRecord latest_{};
  std::vector<Command> pushed_;
  bool full_ = false;
  CommandProducer producer_;
  RequestHandler handler_;
};

constexpr const char* kScan = "triangle:amplitude=10e-6,freq=35";

TEST_F(LearningRequests, EachRefusalNamesTheProblemAndPushesNothing) {
  struct Case {
    const char* name;
    std::string args;
    ReplyCode code;
    std::vector<std::string> says;
    AxisState state = AxisState::kRunning;
  };
  const std::vector<Case> cases = {
      {"not running",
       std::string(kScan) + " cutoff-hz=1000",
       ReplyCode::kWrongState,
       {"start-learning x: the axis is ARMED, RUNNING is needed"},
       AxisState::kArmed},
      {"a step is not periodic",
       "step:amplitude=1e-6 cutoff-hz=1000",
       ReplyCode::kMalformed,
       {"learning needs a one-axis periodic trajectory (triangle or sine)"}},
      {"spec that does not parse",
       "triangle:amplitude=1e-5,frq=35 cutoff-hz=1000",
       ReplyCode::kMalformed,
       {"start-learning x: ", "frq"}},
      // The config's reference limits are +-10 um about 0.
      {"excursion outside the reference limits",
       "triangle:amplitude=20e-6,freq=35 cutoff-hz=1000",
       ReplyCode::kOutOfRange,
       {"outside the reference limits [-1e-05, 1e-05]"}},
      {"no cut-off configured or given",
       kScan,
       ReplyCode::kMalformed,
       {"axes.x has no feedforward.cutoff-hz", "cutoff-hz=F"}},
      // Above the design plant's delay error the law cannot converge (README: the hold's T/2
      // counted twice is 60 deg at 12 kHz): refused naming the frequency, as simulate does.
      {"a law that does not converge",
       std::string(kScan) + " cutoff-hz=15000 gain=1",
       ReplyCode::kUnstable,
       {"learning refused on axis x", "rho", "Hz"}},
      {"cut-off above half the loop rate",
       std::string(kScan) + " cutoff-hz=20000",
       ReplyCode::kOutOfRange,
       {"cutoff-hz = 20000", "15000"}},
      {"iterations=0 without a kept table",
       std::string(kScan) + " iterations=0",
       ReplyCode::kWrongState,
       {"iterations=0 plays a kept table, and none is kept"}},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    latest_.axes[0].state = c.state;
    pushed_.clear();
    const Outcome o = command(nanoloop_msg_START_LEARNING, c.args);
    EXPECT_EQ(o.code, c.code) << o.message;
    for (const std::string& s : c.says) EXPECT_TRUE(has(o.message, s)) << o.message;
    EXPECT_TRUE(pushed_.empty()) << pushed_.size() << " commands pushed";
    EXPECT_EQ(handler_.learner().status(0).state, "off");
  }
  latest_.axes[0].state = AxisState::kRunning;
  const Outcome args = command(nanoloop_msg_STOP_LEARNING, "now");
  EXPECT_EQ(args.code, ReplyCode::kMalformed);
  EXPECT_EQ(args.message, "stop-learning x: 'now' is not allowed (no args, or fade-out)");
  const Outcome all = command(nanoloop_msg_START_LEARNING, kScan, "all");
  EXPECT_EQ(all.code, ReplyCode::kUnknownAxis);
}

TEST_F(LearningRequests, ARefusedRateIsFoundInTheLawsMessage) {
  // rho >= 1 names the frequency where it is reached: above 10 kHz for this stage, where the
  // delay's phase error passes 90 deg (the offline test's bound, LearningFeedforward).
  const Outcome o =
      command(nanoloop_msg_START_LEARNING, std::string(kScan) + " cutoff-hz=15000 gain=1");
  ASSERT_EQ(o.code, ReplyCode::kUnstable) << o.message;
  const auto at = o.message.find(" at ");
  ASSERT_NE(at, std::string::npos) << o.message;
  EXPECT_GT(std::stod(o.message.substr(at + 4)), 10000.0) << o.message;
}

TEST_F(LearningRequests, AnAcceptedStartPushesTheTrajectoryOnAWholePeriodAndItsFirstTable) {
  const Outcome o = command(nanoloop_msg_START_LEARNING, std::string(kScan) + " cutoff-hz=1000");
  ASSERT_EQ(o.code, ReplyCode::kOk) << o.message;
  ASSERT_EQ(pushed_.size(), 2U);
  // 30 kHz / 35 Hz = 857.14 cycles: the period is 857 cycles, 35.0058 Hz.
  EXPECT_EQ(pushed_[0].kind, Command::Kind::kTrajectory);
  EXPECT_NEAR(pushed_[0].trajectory.freq_hz(), 30000.0 / 857.0, 1e-9);
  EXPECT_EQ(pushed_[0].trajectory.amplitude(), 10e-6);
  EXPECT_EQ(pushed_[1].kind, Command::Kind::kSetFeedforward);
  ASSERT_EQ(pushed_[1].feedforward.size, 857U);
  // Trial 0 is feedback alone: a table of zeros (it plays nothing, the record indexes it).
  for (std::uint32_t k = 0; k < 857; ++k) ASSERT_EQ(pushed_[1].feedforward.samples[k], 0.0);
  EXPECT_TRUE(has(o.message, "857 samples per period")) << o.message;
  EXPECT_TRUE(has(o.message, "moved to 35.00583431 Hz")) << o.message;
  // rho on the model itself is 1 - alpha on the flat part of Q; on the simulator's plant a bit
  // more, and below 1 (the offline run's check).
  const LearningStatus s = handler_.learner().status(0);
  EXPECT_EQ(s.state, "learning");
  EXPECT_EQ(s.period_samples, 857);
  EXPECT_EQ(s.cutoff_hz, 1000.0);
  EXPECT_EQ(s.gain, 0.5);
  EXPECT_GE(s.rho, 0.5 - 1e-9);
  EXPECT_LT(s.rho, 1.0);
  EXPECT_EQ(handler_.learner().tables_owned(), 1U);
  // A second start while it learns: refused, nothing pushed.
  pushed_.clear();
  const Outcome again =
      command(nanoloop_msg_START_LEARNING, std::string(kScan) + " cutoff-hz=1000");
  EXPECT_EQ(again.code, ReplyCode::kWrongState);
  EXPECT_TRUE(has(again.message, "learning already runs on the axis")) << again.message;
  EXPECT_TRUE(pushed_.empty());
  // stop-learning: stopped, and the table stays owned while the loop may hold it.
  const Outcome stop = command(nanoloop_msg_STOP_LEARNING, "");
  ASSERT_EQ(stop.code, ReplyCode::kOk) << stop.message;
  EXPECT_EQ(handler_.learner().status(0).state, "stopped");
  EXPECT_TRUE(has(handler_.learner().status(0).detail, "stop-learning")) << stop.message;
  EXPECT_EQ(handler_.learner().tables_owned(), 1U);
}

TEST_F(LearningRequests, AFullRingRefusesBusyAndStartsNothing) {
  full_ = true;
  const Outcome o = command(nanoloop_msg_START_LEARNING, std::string(kScan) + " cutoff-hz=1000");
  EXPECT_EQ(o.code, ReplyCode::kBusy) << o.message;
  EXPECT_EQ(handler_.learner().status(0).state, "off");
  EXPECT_EQ(handler_.learner().tables_owned(), 0U);
}

}  // namespace
}  // namespace nanoloop::daemon::dds
