// start-learning and stop-learning (dds/request_handler.hpp, dds/learner.hpp, protocol.hpp's
// parse_learning_args), without DDS: each bad request refused with its code and a message that
// names the key, the value and what is allowed, and nothing pushed into the command ring; an
// accepted one pushes the trajectory on a whole period and its first table together. The config
// is config/piezo-pi2d.yaml: axis x, reference [-10, 10] um, output [-5, 5] V, 30 kHz, no
// feedforward: block (so a cut-off must be given). And a circle on an axis pair with
// `kind: inversion` (InversionMoves): the trajectory with a table per axis riding in it, each
// owned by the learner until the records let it go.
#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <cmath>
#include <fstream>
#include <memory>
#include <mutex>
#include <sstream>
#include <thread>
#include <utility>

#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/dds/request_handler.hpp"
#include "nanoloop/daemon/feedforward.hpp"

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
            "gain, keep, model, model-source, with, model2, model2-source)");
  EXPECT_EQ(r("triangle:amplitude=1e-5,freq=35 gain=0.5 gain=0.4").first, ReplyCode::kMalformed);
}

class LearningRequests : public ::testing::Test {
 protected:
  LearningRequests()
      : config_(gated(load_config(NANOLOOP_CONFIG_DIR "/piezo-pi2d.yaml"))),
        producer_([this](const Command& c) {
          const std::lock_guard lock(mu_);  // the learner pushes from its own thread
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

  /// What the learner pushed since the last call (its thread pushes too).
  std::vector<Command> take() {
    const std::lock_guard lock(mu_);
    return std::exchange(pushed_, {});
  }

  Config config_;
  CycleRecord latest_{};
  std::mutex mu_;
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
       {"learning needs a periodic trajectory (triangle, sine, or circle with=AXIS)"}},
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
  // One command: the trajectory with its first table riding in it (plays from the first sample).
  ASSERT_EQ(pushed_.size(), 1U);
  // 30 kHz / 35 Hz = 857.14 cycles: the period is 857 cycles, 35.0058 Hz.
  EXPECT_EQ(pushed_[0].kind, Command::Kind::kTrajectory);
  EXPECT_NEAR(pushed_[0].trajectory.freq_hz(), 30000.0 / 857.0, 1e-9);
  EXPECT_EQ(pushed_[0].trajectory.amplitude(), 10e-6);
  ASSERT_EQ(pushed_[0].feedforward.size, 857U);
  EXPECT_FALSE(pushed_[0].feedforward.one_shot);
  EXPECT_FALSE(pushed_[0].feedforward2.valid());
  // Trial 0 is feedback alone: a table of zeros (it plays nothing, the record indexes it).
  for (std::uint32_t k = 0; k < 857; ++k) ASSERT_EQ(pushed_[0].feedforward.samples[k], 0.0);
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

TEST(LearningArgs, AModelTravelsAsCoefficientsAndBadOnesAreRefusedNamingThePart) {
  LearningArgs a = parse_learning_args(
      "triangle:amplitude=1e-5,freq=35 model=num:3000;den:40000,16,1;delay:5e-05 "
      "model-source=fsm.json",
      "start-learning x");
  ASSERT_TRUE(a.model.has_value());
  EXPECT_EQ(a.model->num, std::vector<double>({3000.0}));
  EXPECT_EQ(a.model->den, std::vector<double>({40000.0, 16.0, 1.0}));
  EXPECT_EQ(a.model->delay_s, 5e-5);
  EXPECT_EQ(a.model->source, "fsm.json");
  // What the client sends is what the daemon reads, to the last bit.
  a.model->num = {1.0 / 3.0};
  a.model->source = "my model.json";
  const LearningArgs b = parse_learning_args(format_learning_args(a));
  EXPECT_EQ(b.model->num, a.model->num);
  EXPECT_EQ(b.model->den, a.model->den);
  EXPECT_EQ(b.model->source, "my_model.json");
  const auto r = [](const std::string& model) {
    return rejection([&] {
      (void)parse_learning_args("sine:amplitude=1e-6,freq=10 model=" + model, "start-learning x");
    });
  };
  EXPECT_EQ(r("num:1;delay:0"), std::pair(ReplyCode::kMalformed,
                                          std::string("start-learning x: model: den missing "
                                                      "(model=num:B0,B1,...;den:A0,A1,...;delay:T, "
                                                      "ascending powers of s)")));
  EXPECT_EQ(r("num:1;den:1,nan").first, ReplyCode::kNotFinite);
  EXPECT_TRUE(has(r("num:1;den:1,x").second, "start-learning x: model den[1]: 'x' is not a number"))
      << r("num:1;den:1,x").second;
  EXPECT_EQ(r("num:1,2,3;den:1,1"),
            std::pair(ReplyCode::kOutOfRange,
                      std::string("start-learning x: model: num has degree 2 above den's 1 (a "
                                  "plant is proper)")));
  EXPECT_EQ(r("num:1;den:0,0").first, ReplyCode::kOutOfRange);
  EXPECT_TRUE(has(r("num:1;den:1;delay:1").second, "delay 1 s is not allowed (0 to 0.1 s)"));
  EXPECT_TRUE(has(r("num:1;den:1;gain:2").second, "'gain:2' is not num:..., den:... or delay:..."));
  EXPECT_TRUE(has(r("num:1;den:1;num:2").second, "num is given twice"));
  std::string many = "num:1;den:1";
  for (int k = 0; k < 40; ++k) many += ",1";
  EXPECT_TRUE(has(r(many).second, "more than 33 coefficients")) << r(many).second;
  EXPECT_EQ(rejection([] {
              (void)parse_learning_args("sine:amplitude=1e-6,freq=10 model-source=m.json");
            }).first,
            ReplyCode::kMalformed);
}

TEST_F(LearningRequests, AModelFromTheClientGivesLAndThePerfectOneConvergesAtOneMinusAlpha) {
  // The simulator's four modes and its 90 us dead time (config/piezo-pi2d.yaml's stage, as the
  // offline test LearningFeedforward.AnIdentifiedModelGivesL... has them): L G = alpha on every
  // learned line, rho = max Q (1 - alpha) = 0.5 (the axis's design plant gives 0.5469).
  const std::vector<controllers::Mode> modes = {
      {51.2, 99, 2.025e7}, {0.05, 7.76, 6.026e7}, {0.3125, 13.01, 6.61e7}, {0.6125, 15.86, 9.83e7}};
  const controllers::TransferFunction p = controllers::modal_plant(modes, 90e-6);
  LearningArgs a;
  a.spec = kScan;
  a.cutoff_hz = 1000.0;
  a.model = LearningModel{p.num().ascending(), p.den().ascending(), p.delay_s(), "stage.json"};
  const Outcome o = command(nanoloop_msg_START_LEARNING, format_learning_args(a));
  ASSERT_EQ(o.code, ReplyCode::kOk) << o.message;
  EXPECT_TRUE(has(o.message, "rho 0.5 (L from the model stage.json")) << o.message;
  EXPECT_NEAR(handler_.learner().status(0).rho, 0.5, 1e-6);
  ASSERT_EQ(command(nanoloop_msg_STOP_LEARNING, "").code, ReplyCode::kOk);
  // The same modes without the dead time, up to 3 kHz: refused (the phase error 360 f 90e-6 deg
  // passes acos(alpha / 2) above 2.3 kHz), naming the model.
  a.model->delay_s = 0.0;
  a.cutoff_hz = 3000.0;
  (void)take();
  const Outcome bad = command(nanoloop_msg_START_LEARNING, format_learning_args(a));
  EXPECT_EQ(bad.code, ReplyCode::kUnstable) << bad.message;
  EXPECT_TRUE(has(bad.message, "L from the model stage.json")) << bad.message;
}

// The loop's side of the tables as LoopCore plays them (feedforward.hpp: a set is pending until
// the next period boundary, then active; a clear or the trajectory's end drops both), fed to the
// learner record by record as the publisher does. The error each table leaves is made up: it
// halves with every new table, so every trial lowers it and the last one is kept.
struct FakeLoop {
  FeedforwardPlayer player;
  std::uint64_t sets = 0, index = 0, swaps = 0, last_active = 0;
  std::uint64_t halvings = 1000;  ///< the error stops falling after this many tables
  bool trajectory = false;
  double ff = 0.0;
  double phase = 0.0;          ///< of the made-up error (a second axis's differs)
  std::uint64_t period = 857;  ///< of the made-up error: the trajectory's

  CycleRecord cycle(const std::vector<Command>& commands) {
    CycleRecord r;
    for (const Command& c : commands) {
      if (c.kind == Command::Kind::kTrajectory) {
        trajectory = true;
        index = 0;
        player.clear();
        if (c.feedforward.valid()) {  // a table riding with its trajectory
          ++sets;
          (void)player.set(c.feedforward);
        }
      } else if (c.kind == Command::Kind::kSetFeedforward) {
        ++sets;
        if (trajectory) (void)player.set(c.feedforward);
      } else if (c.kind == Command::Kind::kClearFeedforward ||
                 c.kind == Command::Kind::kStopTrajectory) {
        player.clear();
        trajectory = c.kind != Command::Kind::kStopTrajectory;
      }
    }
    ff = trajectory ? player.next(index) : 0.0;
    if (player.active_id() != last_active) {
      last_active = player.active_id();
      ++swaps;
    }
    r.axis_count = 1;
    AxisRecord& x = r.axes[0];
    x.state = AxisState::kRunning;
    x.feedforward_sets = sets;
    x.feedforward_active_id = player.active_id();
    x.feedforward_pending_id = player.pending_id();
    x.feedforward_period = player.last_period();
    x.feedforward_index = player.last_index();
    x.sample.feedforward = ff;
    x.sample.error =
        1e-6 * std::pow(0.5, static_cast<double>(std::min(swaps, halvings))) *
        std::sin(2.0 * M_PI * static_cast<double>(index % period) / static_cast<double>(period) +
                 phase);
    ++index;
    return r;
  }
};

TEST_F(LearningRequests, FadeOutScalesTheKeptTableDownPeriodByPeriodThenClearsIt) {
  // The learner follows the loop through the records it is fed (RtLoop::latest() carries no
  // feedforward fields: a fade that read it waited forever for its first copy to play).
  const Outcome o =
      command(nanoloop_msg_START_LEARNING, std::string(kScan) + " iterations=2 cutoff-hz=1000");
  ASSERT_EQ(o.code, ReplyCode::kOk) << o.message;
  FakeLoop loop;
  std::vector<Command> sets;                // every kSetFeedforward and kClearFeedforward, in order
  std::vector<std::vector<double>> tables;  // their samples, copied (the learner frees them)
  std::vector<std::uint64_t> active_when_pushed;
  std::vector<double> kept;
  bool stopped = false;
  double largest_ff_step = 0.0, previous_ff = 0.0;
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (std::chrono::steady_clock::now() < until) {
    for (int k = 0; k < 50; ++k) {
      std::vector<Command> in = take();
      for (const Command& c : in)
        if (c.kind == Command::Kind::kSetFeedforward ||
            c.kind == Command::Kind::kClearFeedforward) {
          sets.push_back(c);
          tables.emplace_back(c.feedforward.samples, c.feedforward.samples + c.feedforward.size);
          active_when_pushed.push_back(loop.player.active_id());
        }
      handler_.learner().on_record(loop.cycle(in));
      if (stopped) largest_ff_step = std::max(largest_ff_step, std::abs(loop.ff - previous_ff));
      previous_ff = loop.ff;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    const LearningStatus s = handler_.learner().status(0);
    if (!stopped && s.state == "converged") {
      ASSERT_EQ(s.kept_iteration, 2U) << s.detail;
      // The kept table: the last one pushed, playing now or at the next boundary.
      kept = tables.back();
      sets.clear();
      tables.clear();
      active_when_pushed.clear();
      const Outcome f = command(nanoloop_msg_STOP_LEARNING, "fade-out");
      ASSERT_EQ(f.code, ReplyCode::kOk) << f.message;
      EXPECT_TRUE(has(f.message, "fades out over 8 periods")) << f.message;
      stopped = true;
    }
    if (stopped && s.faded && handler_.learner().tables_owned() == 0) break;
  }
  const LearningStatus s = handler_.learner().status(0);
  ASSERT_TRUE(stopped) << s.state << ": " << s.detail;
  ASSERT_TRUE(s.faded) << s.detail;
  EXPECT_TRUE(has(s.detail, "the table faded out")) << s.detail;
  // Eight scaled copies, (1 - j/8) of the kept table, each pushed once the one before it plays,
  // then the clear.
  ASSERT_EQ(sets.size(), 9U);
  double peak = 0.0;
  for (double v : kept) peak = std::max(peak, std::abs(v));
  ASSERT_GT(peak, 0.0);
  for (std::size_t j = 0; j < 8; ++j) {
    SCOPED_TRACE(j);
    ASSERT_EQ(sets[j].kind, Command::Kind::kSetFeedforward);
    ASSERT_EQ(tables[j].size(), kept.size());
    const double k = 1.0 - static_cast<double>(j + 1) / 8.0;
    for (std::size_t n = 0; n < kept.size(); ++n) {
      ASSERT_NEAR(tables[j][n], k * kept[n], 1e-12 * peak) << n;
    }
    if (j > 0) {
      EXPECT_EQ(active_when_pushed[j], sets[j - 1].feedforward.id);
    }
  }
  EXPECT_EQ(sets[8].kind, Command::Kind::kClearFeedforward);
  EXPECT_EQ(active_when_pushed[8], sets[7].feedforward.id);  // the zero table played first
  EXPECT_EQ(loop.player.active_id(), 0U);
  // No step larger than an eighth of the table's peak plus what the table itself moves in a
  // cycle (a triangle's table changes by far less than its peak from one sample to the next).
  double slope = 0.0;
  for (std::size_t n = 0; n < kept.size(); ++n)
    slope = std::max(slope, std::abs(kept[(n + 1) % kept.size()] - kept[n]));
  EXPECT_LE(largest_ff_step, peak / 8.0 + slope + 1e-12) << peak;
  // Every table let go by the loop is freed.
  EXPECT_EQ(handler_.learner().tables_owned(), 0U);
}

TEST(LearningArgs, KeepIsOneOrZero) {
  EXPECT_FALSE(parse_learning_args("sine:amplitude=1e-6,freq=10").keep);
  const LearningArgs a = parse_learning_args("sine:amplitude=1e-6,freq=10 keep=1");
  EXPECT_TRUE(a.keep);
  EXPECT_TRUE(parse_learning_args(format_learning_args(a)).keep);
  const auto bad = rejection([] {
    (void)parse_learning_args("sine:amplitude=1e-6,freq=10 keep=yes", "start-learning x");
  });
  EXPECT_EQ(bad, std::pair(ReplyCode::kMalformed,
                           std::string("start-learning x: keep 'yes' is not allowed (1: keep "
                                       "learning for all the iterations, 0: stop when the error "
                                       "stops falling)")));
}

TEST_F(LearningRequests,
       KeptOnTheLawRunsAllItsIterationsWhereTheDefaultStopsWhenTheErrorStopsFalling) {
  // The made-up error halves with the first two tables, then stays: the default run stops at the
  // third trial (it lowered the error by less than 1 %), keep=1 runs all four updates.
  for (const bool keep : {false, true}) {
    SCOPED_TRACE(keep ? "keep=1" : "default");
    (void)take();
    const Outcome o =
        command(nanoloop_msg_START_LEARNING,
                std::string(kScan) + " iterations=4 cutoff-hz=1000" + (keep ? " keep=1" : ""));
    ASSERT_EQ(o.code, ReplyCode::kOk) << o.message;
    EXPECT_EQ(has(o.message, "(kept on: all of them"), keep) << o.message;
    FakeLoop loop;
    loop.halvings = 2;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (std::chrono::steady_clock::now() < until &&
           handler_.learner().status(0).state == "learning") {
      for (int k = 0; k < 50; ++k) handler_.learner().on_record(loop.cycle(take()));
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    const LearningStatus s = handler_.learner().status(0);
    EXPECT_EQ(s.state, "converged") << s.detail;
    EXPECT_EQ(s.iterations.size(), keep ? 5U : 3U) << s.detail;
  }
  const Outcome zero =
      command(nanoloop_msg_START_LEARNING, std::string(kScan) + " iterations=0 keep=1");
  // A table is kept now (the runs above), so iterations=0 would play it: keep=1 has nothing to
  // keep learning.
  EXPECT_EQ(zero.code, ReplyCode::kMalformed) << zero.message;
  EXPECT_TRUE(has(zero.message, "keep=1 learns on for the iterations given")) << zero.message;
}

// A circle's two axes as LoopCore plays them: each its own FakeLoop, fed the commands for its
// axis (a kTrajectory with axis2 starts both), the records joined.
struct FakeCircle {
  std::array<FakeLoop, 2> axis;
  bool x_tripped = false;
  FakeCircle() {
    for (FakeLoop& a : axis) a.period = 300;
    axis[1].phase = 1.0;
  }
  CycleRecord cycle(const std::vector<Command>& commands) {
    std::array<std::vector<Command>, 2> in;
    for (const Command& c : commands) {
      if (c.axis < 2) in[c.axis].push_back(c);
      if (c.kind == Command::Kind::kTrajectory && c.trajectory.axis_count() == 2 && c.axis2 < 2) {
        Command second = c;  // the second axis's table rides as feedforward2
        second.feedforward = c.feedforward2;
        in[c.axis2].push_back(second);
      }
    }
    CycleRecord r;
    r.axis_count = 2;
    for (std::size_t k = 0; k < 2; ++k) r.axes[k] = axis[k].cycle(in[k]).axes[0];
    if (x_tripped) {
      axis[0].player.clear();  // a trip drops the table (LoopCore::trip)
      r.axes[0].state = AxisState::kFault;
      r.axes[0].cause = FaultCause::kFollowingError;
    }
    return r;
  }
};

constexpr const char* kCircle = "circle:radius=5e-6,freq=100";  // 300 cycles at 30 kHz

TEST_F(LearningRequests, ACircleNeedsItsSecondAxisRunningAndInsideItsLimitsOrNothingIsPushed) {
  latest_.axes[1].state = AxisState::kRunning;
  struct Case {
    const char* name;
    std::string args;
    ReplyCode code;
    std::string says;
  };
  const std::vector<Case> cases = {
      {"no second axis", std::string(kCircle) + " cutoff-hz=1000", ReplyCode::kMalformed,
       "drives two axes: say with=AXIS, the axis that runs its y (one of x, y)"},
      {"the same axis twice", std::string(kCircle) + " cutoff-hz=1000 with=x",
       ReplyCode::kMalformed, "with=x: the circle's y needs another axis than its x"},
      {"an axis the config does not have", std::string(kCircle) + " cutoff-hz=1000 with=z",
       ReplyCode::kUnknownAxis, "axis 'z' is not one of"},
      // y = y0 + R (1 - cos): a 6 um circle spans [0, 12] um on y, past its +-10 um; x's
      // [-6, 6] um fits.
      {"the y excursion outside y's limits", "circle:radius=6e-6,freq=100 cutoff-hz=1000 with=y",
       ReplyCode::kOutOfRange, "the reference of axis y would span [0, 1.2e-05]"},
      {"with= on a one-axis scan", std::string(kScan) + " cutoff-hz=1000 with=y",
       ReplyCode::kMalformed, "with=y is for a circle's second axis"},
      {"model2 without with=", std::string(kScan) + " model2=num:1;den:1;delay:0",
       ReplyCode::kMalformed, "model2 is the second axis's model: it needs with=AXIS"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    (void)take();
    const Outcome o = command(nanoloop_msg_START_LEARNING, c.args);
    EXPECT_EQ(o.code, c.code) << o.message;
    EXPECT_TRUE(has(o.message, c.says)) << o.message;
    EXPECT_TRUE(take().empty());
    EXPECT_EQ(handler_.learner().status(0).state, "off");
    EXPECT_EQ(handler_.learner().status(1).state, "off");
  }
  latest_.axes[1].state = AxisState::kArmed;
  const Outcome idle =
      command(nanoloop_msg_START_LEARNING, std::string(kCircle) + " cutoff-hz=1000 with=y");
  EXPECT_EQ(idle.code, ReplyCode::kWrongState) << idle.message;
  EXPECT_TRUE(has(idle.message, "start-learning y: the axis is ARMED, RUNNING is needed"))
      << idle.message;
  EXPECT_TRUE(take().empty());
  // A law refused on the second axis (its model without the stage's 90 us dead time, learned up
  // to 3 kHz: as AModelFromTheClient... shows for x) refuses the whole start, naming the model.
  latest_.axes[1].state = AxisState::kRunning;
  const std::vector<controllers::Mode> modes = {
      {51.2, 99, 2.025e7}, {0.05, 7.76, 6.026e7}, {0.3125, 13.01, 6.61e7}, {0.6125, 15.86, 9.83e7}};
  const controllers::TransferFunction p = controllers::modal_plant(modes, 0.0);
  LearningArgs a;
  a.spec = kCircle;
  a.cutoff_hz = 3000.0;
  a.with = "y";
  a.model2 = LearningModel{p.num().ascending(), p.den().ascending(), 0.0, "y-no-delay.json"};
  const Outcome bad = command(nanoloop_msg_START_LEARNING, format_learning_args(a));
  EXPECT_EQ(bad.code, ReplyCode::kUnstable) << bad.message;
  EXPECT_TRUE(has(bad.message, "learning refused on axis y")) << bad.message;
  EXPECT_TRUE(has(bad.message, "L from the model y-no-delay.json")) << bad.message;
  EXPECT_TRUE(take().empty());
  EXPECT_EQ(handler_.learner().status(0).state, "off");
  EXPECT_EQ(handler_.learner().tables_owned(), 0U);
}

TEST_F(LearningRequests, ACircleLearnsOnBothAxesEachFromItsOwnErrorAndKeepsATablePerAxis) {
  latest_.axes[1].state = AxisState::kRunning;
  const std::string args = std::string(kCircle) + " iterations=3 cutoff-hz=1000 with=y";
  const Outcome o = command(nanoloop_msg_START_LEARNING, args);
  ASSERT_EQ(o.code, ReplyCode::kOk) << o.message;
  EXPECT_TRUE(has(o.message, "ok: x,y learning circle")) << o.message;
  EXPECT_TRUE(has(o.message, "axis x: Q cut-off 1000 Hz")) << o.message;
  EXPECT_TRUE(has(o.message, "axis y: Q cut-off 1000 Hz")) << o.message;
  // One trajectory for both axes with each axis's first table in it (zeros: feedback alone).
  std::vector<Command> in = take();
  ASSERT_EQ(in.size(), 1U);
  EXPECT_EQ(in[0].kind, Command::Kind::kTrajectory);
  EXPECT_EQ(in[0].trajectory.kind(), TrajectoryKind::kCircle);
  EXPECT_EQ(in[0].axis, 0U);
  EXPECT_EQ(in[0].axis2, 1U);
  EXPECT_NEAR(in[0].trajectory.freq_hz(), 100.0, 1e-12);
  EXPECT_EQ(in[0].feedforward.size, 300U);
  EXPECT_EQ(in[0].feedforward2.size, 300U);
  EXPECT_NE(in[0].feedforward.id, in[0].feedforward2.id);
  for (std::size_t k = 0; k < 2; ++k) {
    const LearningStatus s = handler_.learner().status(k);
    EXPECT_EQ(s.state, "learning");
    EXPECT_EQ(s.period_samples, 300);
    EXPECT_LT(s.rho, 1.0);
  }
  FakeCircle loop;
  std::array<std::vector<double>, 2> last_table;
  const auto run_until = [&](const auto& done) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (std::chrono::steady_clock::now() < until && !done()) {
      for (int k = 0; k < 50; ++k) {
        for (const Command& c : in)
          if (c.kind == Command::Kind::kSetFeedforward && c.axis < 2)
            last_table[c.axis].assign(c.feedforward.samples,
                                      c.feedforward.samples + c.feedforward.size);
          else if (c.kind == Command::Kind::kTrajectory)
            for (std::size_t ax = 0; ax < 2; ++ax) {
              const FeedforwardTable& f = ax == 0 ? c.feedforward : c.feedforward2;
              if (f.valid()) last_table[ax].assign(f.samples, f.samples + f.size);
            }
        handler_.learner().on_record(loop.cycle(in));
        in = take();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  };
  const auto state = [&](std::size_t k) { return handler_.learner().status(k).state; };
  run_until([&] { return state(0) != "learning" && state(1) != "learning"; });
  std::array<std::vector<double>, 2> kept;
  for (std::size_t k = 0; k < 2; ++k) {
    SCOPED_TRACE(k);
    const LearningStatus s = handler_.learner().status(k);
    EXPECT_EQ(s.state, "converged") << s.detail;
    ASSERT_EQ(s.iterations.size(), 4U) << s.detail;  // iteration 0 and three updates
    // Each axis's own error: its trials' RMS halves with each of its tables (the fake's).
    for (std::size_t j = 1; j < 4; ++j)
      EXPECT_NEAR(s.iterations[j].rms_error, 0.5 * s.iterations[j - 1].rms_error,
                  0.02 * s.iterations[j - 1].rms_error);
    kept[k] = last_table[k];
    ASSERT_EQ(kept[k].size(), 300U);
  }
  EXPECT_NE(kept[0], kept[1]);  // learned from different errors: x's table is not y's
  // The same circle again: each axis starts from its own kept table, faded in: trial 0 first
  // plays the copies j/8 of it, each pushed only once the one before plays, then the whole.
  for (auto& a : loop.axis) a.swaps = 0;
  const Outcome again = command(nanoloop_msg_START_LEARNING,
                                std::string(kCircle) + " iterations=50 cutoff-hz=1000 with=y");
  ASSERT_EQ(again.code, ReplyCode::kOk) << again.message;
  EXPECT_TRUE(has(again.message,
                  "starts from the table kept in memory, fading in over 8 periods "
                  "first"))
      << again.message;
  in = take();
  ASSERT_EQ(in.size(), 1U);
  std::array<std::vector<std::vector<double>>, 2> copies;
  std::array<std::vector<std::uint64_t>, 2> active_when_pushed, ids;
  const auto collect = [&](const std::vector<Command>& cs) {
    for (const Command& c : cs)
      for (std::size_t k = 0; k < 2; ++k) {
        // The first copies ride with the trajectory, the rest come as kSetFeedforward.
        const FeedforwardTable& f =
            c.kind == Command::Kind::kTrajectory ? (k == 0 ? c.feedforward : c.feedforward2)
            : c.kind == Command::Kind::kSetFeedforward && c.axis == k ? c.feedforward
                                                                      : FeedforwardTable{};
        if (!f.valid()) continue;
        copies[k].emplace_back(f.samples, f.samples + f.size);
        active_when_pushed[k].push_back(loop.axis[k].player.active_id());
        ids[k].push_back(f.id);
      }
  };
  collect(in);
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (std::chrono::steady_clock::now() < until &&
         (copies[0].size() < 8 || copies[1].size() < 8)) {
    for (int k = 0; k < 50; ++k) {
      handler_.learner().on_record(loop.cycle(in));
      in = take();
      collect(in);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  for (std::size_t k = 0; k < 2; ++k) {
    SCOPED_TRACE(k);
    EXPECT_TRUE(handler_.learner().status(k).from_kept);
    ASSERT_GE(copies[k].size(), 8U);
    double peak = 0.0;
    for (double v : kept[k]) peak = std::max(peak, std::abs(v));
    for (std::size_t j = 0; j < 8; ++j) {
      ASSERT_EQ(copies[k][j].size(), 300U);
      for (std::size_t n = 0; n < 300; ++n)
        ASSERT_NEAR(copies[k][j][n], kept[k][n] * static_cast<double>(j + 1) / 8.0, 1e-12 * peak)
            << "copy " << j << " sample " << n;
      if (j > 0) {
        EXPECT_EQ(active_when_pushed[k][j], ids[k][j - 1]) << "copy " << j;
      }
    }
  }
  EXPECT_TRUE(has(handler_.learner().status(1).detail, "the kept table faded in"))
      << handler_.learner().status(1).detail;
  // stop-learning on y stops both: they learn one trajectory.
  run_until([&] { return handler_.learner().status(0).iterations.size() >= 2; });
  const Outcome stop = command(nanoloop_msg_STOP_LEARNING, "", "y");
  ASSERT_EQ(stop.code, ReplyCode::kOk) << stop.message;
  EXPECT_TRUE(has(stop.message, "ok: y learning stopped")) << stop.message;
  EXPECT_TRUE(has(stop.message, "ok: x learning stopped")) << stop.message;
  EXPECT_EQ(state(0), "stopped");
  EXPECT_EQ(state(1), "stopped");
  // Started once more: a trip of x freezes y's learning too.
  (void)take();
  ASSERT_EQ(command(nanoloop_msg_START_LEARNING,
                    std::string(kCircle) + " iterations=50 cutoff-hz=1000 with=y")
                .code,
            ReplyCode::kOk);
  in = take();
  run_until([&] { return handler_.learner().status(1).iterations.size() >= 2; });
  loop.x_tripped = true;
  run_until([&] { return state(0) != "learning" && state(1) != "learning"; });
  EXPECT_EQ(state(0), "stopped");
  EXPECT_TRUE(has(handler_.learner().status(0).detail, "following"))
      << handler_.learner().status(0).detail;
  EXPECT_EQ(state(1), "stopped");
  EXPECT_TRUE(has(handler_.learner().status(1).detail, "axis x of the circle tripped"))
      << handler_.learner().status(1).detail;
}

// Model inversion of periodic moves (dds/src/inversion_feedforward.cpp): a circle on x,y of
// config/piezo-pi2d.yaml with `feedforward: {kind: inversion, cutoff-hz: 1000}` on both axes
// pushes the trajectory with one table of a period per axis in it; the learner owns both until a
// record shows the loop took their sets and holds neither (feedforward.hpp's rule).
class InversionMoves : public LearningRequests {
 protected:
  InversionMoves() {
    latest_.axes[1].state = AxisState::kRunning;
    latest_inv_ = latest_;
  }
  static Config inversion_config() {
    std::string text;
    {
      std::ifstream f(NANOLOOP_CONFIG_DIR "/piezo-pi2d.yaml");
      std::stringstream b;
      b << f.rdbuf();
      text = b.str();
    }
    const std::string key = "    feedforward: {kind: inversion, cutoff-hz: 1000}\n";
    for (const std::string& at :
         {std::string(
              "    safe-output: 0.0                   # 100 V bias: the middle of the stroke\n"),
          std::string("    safe-output: 0.0\n# The stability gate")}) {
      const std::size_t pos = text.find(at);
      EXPECT_NE(pos, std::string::npos) << at;
      text.insert(text.find('\n', pos) + 1, key);
    }
    return load_config_text(text, "piezo-inversion.yaml");
  }
  /// A move of `spec` on `axes` through the handler on the inversion config (the fixture's
  /// handler has no inversion key in its config; the fixture's producer records the pushes).
  Outcome move(const std::string& axes, const std::string& spec) {
    const auto t = std::make_unique<nanoloop_msg_Trajectory>();
    put(t->daemon, cfg_.name, "daemon");
    put(t->client, "test", "client");
    t->request_id = 9;
    put(t->axes, axes, "axes");
    put(t->spec, spec, "spec");
    const std::optional<Outcome> o = h_.on_trajectory(*t);
    EXPECT_TRUE(o.has_value());
    return o.value_or(Outcome{});
  }

  Config cfg_ = LearningRequests::gated(inversion_config());
  CycleRecord latest_inv_ = latest_;
  RequestHandler h_{cfg_, [this] { return latest_inv_; }, producer_, std::chrono::milliseconds(1)};
};

TEST_F(InversionMoves, ACirclePushesTheTrajectoryWithATablePerAxisOwnedUntilTheLoopLetsThemGo) {
  const Outcome o = move("x,y", "circle:radius=4e-6,freq=100");
  ASSERT_EQ(o.code, ReplyCode::kOk) << o.message;
  EXPECT_TRUE(has(o.message, "x: inversion feedforward on (peak ")) << o.message;
  EXPECT_TRUE(has(o.message, "y: inversion feedforward on (peak ")) << o.message;
  RequestHandler& h = h_;
  CycleRecord& latest = latest_inv_;
  // One command: the circle with both axes' tables riding in it.
  const std::vector<Command> p = take();
  ASSERT_EQ(p.size(), 1U);
  EXPECT_EQ(p[0].kind, Command::Kind::kTrajectory);
  EXPECT_EQ(p[0].trajectory.kind(), TrajectoryKind::kCircle);
  EXPECT_EQ(p[0].axis, 0);
  EXPECT_EQ(p[0].axis2, 1);
  for (const FeedforwardTable* f : {&p[0].feedforward, &p[0].feedforward2}) {
    EXPECT_EQ(f->size, 300U);  // 30 kHz / 100 Hz
    EXPECT_FALSE(f->one_shot);
  }
  const std::uint64_t id0 = p[0].feedforward.id, id1 = p[0].feedforward2.id;
  EXPECT_NE(id0, id1);
  EXPECT_EQ(h.learner().tables_owned(), 2U);
  const auto fed = [&](std::uint64_t sets, std::uint64_t a0, std::uint64_t a1) {
    CycleRecord r = latest;
    for (std::size_t k = 0; k < 2; ++k) r.axes[k].feedforward_sets = sets;
    r.axes[0].feedforward_active_id = a0;
    r.axes[1].feedforward_active_id = a1;
    h.learner().on_record(r);
    std::this_thread::sleep_for(std::chrono::milliseconds(60));  // the learner checks every 20 ms
    return h.learner().tables_owned();
  };
  EXPECT_EQ(fed(0, 0, 0), 2U);      // not taken yet: still in the ring
  EXPECT_EQ(fed(1, id0, id1), 2U);  // taken and playing
  EXPECT_EQ(fed(1, 0, id1), 1U);    // x's trajectory ended: its table is free, y's plays on
  EXPECT_EQ(fed(1, 0, 0), 0U);
}

TEST_F(InversionMoves, AOneShotTableOfAMoveIsFreedOnceTheLoopLetsItGo) {
  // A smooth step's one-shot table rides in its move and is owned by the learner, which follows
  // the loop through the records it is fed. (Judged from RtLoop::latest(), whose snapshot has no
  // feedforward fields, no table of a move was ever freed.)
  const Outcome o = move("x", "smooth-step:amplitude=2e-6,time=0.01");
  ASSERT_EQ(o.code, ReplyCode::kOk) << o.message;
  EXPECT_TRUE(has(o.message, "inversion feedforward on (peak ")) << o.message;
  RequestHandler& h = h_;
  CycleRecord& latest = latest_inv_;
  const std::vector<Command> p = take();
  ASSERT_EQ(p.size(), 1U);
  EXPECT_EQ(p[0].kind, Command::Kind::kTrajectory);
  ASSERT_TRUE(p[0].feedforward.valid());
  EXPECT_TRUE(p[0].feedforward.one_shot);
  const std::uint64_t id = p[0].feedforward.id;
  EXPECT_EQ(h.learner().tables_owned(), 1U);
  const auto fed = [&](std::uint64_t sets, std::uint64_t active) {
    CycleRecord r = latest;
    r.axes[0].feedforward_sets = sets;
    r.axes[0].feedforward_active_id = active;
    h.learner().on_record(r);
    std::this_thread::sleep_for(std::chrono::milliseconds(60));  // the learner checks every 20 ms
    return h.learner().tables_owned();
  };
  EXPECT_EQ(fed(0, 0), 1U);   // still in the ring
  EXPECT_EQ(fed(1, id), 1U);  // playing, or held at its last value
  EXPECT_EQ(fed(1, 0), 0U);   // the move ended: freed
}

}  // namespace
}  // namespace nanoloop::daemon::dds
