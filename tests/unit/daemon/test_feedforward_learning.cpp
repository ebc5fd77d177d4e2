// `nanoloop simulate --learn` (feedforward_learning.hpp) on paper 002's simulated piezo stage:
// the RMS error falls monotonically to the learning law's fixed point, computed here from the
// model alone (the sampled loop's T on the simulator's plant gives feedback alone's error e0 =
// (1 - T) r per DFT bin of the trajectory; the law's Q gives e* = e0 (1 - Q) / (1 - Q + alpha Q));
// with Bouc-Wen hysteresis and creep on, learning still cuts the error by 10x and more; PVPF and
// PPF learn as well; the tables are saved and loaded for their own trajectory only; the config
// key is validated; a law that cannot converge is refused before learning starts.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <memory>
#include <numbers>
#include <sstream>

#include "nanoloop/controllers/sampled_loop.hpp"
#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/feedforward_learning.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/hal/piezo_stage.hpp"
#include "nanoloop/hal/sensor.hpp"
#include "support/run_command.hpp"

namespace nanoloop::daemon {
namespace {

constexpr double kPi = std::numbers::pi;
using C = std::complex<double>;
const std::string kTriangle = "triangle:amplitude=10e-6,freq=35";  // paper 002's tracking test

std::string read_file(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}
std::string config_path(const std::string& name) {
  return std::string(NANOLOOP_CONFIG_DIR) + "/" + name;
}
std::string replace_once(std::string s, const std::string& from, const std::string& to) {
  const std::size_t pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  if (pos != std::string::npos) s.replace(pos, from.size(), to);
  return s;
}

// The RMS of the fixed point e* over one period, from the model: the simulator's linear plant
// (the stability gate's) in the sampled loop of the axis's controller.
struct Prediction {
  double e0_rms = 0.0, e_star_rms = 0.0;
};
Prediction predict(const Config& config, const std::string& axis, int n, double cutoff_hz,
                   double alpha) {
  Config gated = config;
  (void)make_backend(gated);
  const AxisConfig& a = *gated.find_axis(axis);
  const controllers::SampledLoop loop(a.gate_plant.model, a.coefficients,
                                      a.gate_plant.computation_delay_s);
  const double dt = config.period_s();
  const controllers::ident::LearningLaw law = controllers::ident::design_learning(
      {n, dt, cutoff_hz, alpha}, [&](double w) { return loop.P(w) * loop.S(w); });
  // The triangle as Trajectory samples it (starts at 0 going up), amplitude 10 um.
  std::vector<double> r(static_cast<std::size_t>(n));
  for (int k = 0; k < n; ++k) {
    const double u = static_cast<double>(k) / n;
    r[static_cast<std::size_t>(k)] = 10e-6 * (u < 0.25   ? 4.0 * u
                                              : u < 0.75 ? 2.0 - 4.0 * u
                                                         : 4.0 * u - 4.0);
  }
  Prediction p;
  double s0 = 0.0, ss = 0.0;
  // From bin 1: the loop's integral action leaves no mean error (T(0) = 1), and Q does not learn
  // DC.
  for (std::size_t k = 1; k < law.q.size(); ++k) {
    C rk = 0.0;
    for (int i = 0; i < n; ++i)
      rk += r[static_cast<std::size_t>(i)] *
            std::polar(1.0, -2 * kPi * static_cast<double>(k) * i / n);
    const double w = 2 * kPi * law.bin_hz(k);
    const C e0 = (1.0 - loop.T(w)) * rk;
    const double q = law.q[k];
    const C es = e0 * (1.0 - q) / (1.0 - q + alpha * q);
    s0 += 2.0 * std::norm(e0);  // n odd: every bin has its mirror, no Nyquist bin
    ss += 2.0 * std::norm(es);
  }
  p.e0_rms = std::sqrt(s0) / n;
  p.e_star_rms = std::sqrt(ss) / n;
  return p;
}

LearnOptions learning(int iterations, double cutoff_hz = 1000.0, double gain = 0.5) {
  LearnOptions o;
  o.iterations = iterations;
  o.cutoff_hz = cutoff_hz;
  o.gain = gain;
  return o;
}

// Every iteration up to the kept one lowered the error.
void expect_monotonic(const LearnResult& r) {
  ASSERT_GE(r.iterations.size(), 2U);
  for (std::size_t j = 1; j <= r.best; ++j)
    EXPECT_LT(r.iterations[j].rms_error, r.iterations[j - 1].rms_error) << "iteration " << j;
}

TEST(LearningFeedforward, ThePi2dScanFallsMonotonicallyToTheLawsFixedPoint) {
  const Config cfg = load_config(config_path("piezo-pi2d.yaml"));
  const LearnResult r = learn_feedforward(cfg, "x", kTriangle, learning(30));
  // 30000 / 35 = 857.14: the period is moved to 857 cycles, 35.006 Hz.
  EXPECT_EQ(r.period_samples, 857);
  EXPECT_NEAR(r.trajectory.freq_hz(), 30000.0 / 857.0, 1e-9);
  const Prediction p = predict(cfg, "x", 857, 1000.0, 0.5);
  // Feedback alone as the linear model predicts it: 365 nm; the simulated stage (sensor noise
  // and quantization, the other axis's coupling on top) runs 390 nm, as `simulate` without
  // learning shows too.
  EXPECT_NEAR(r.iterations[0].rms_error, p.e0_rms, 0.1 * p.e0_rms);
  expect_monotonic(r);
  const double kept = r.iterations[r.best].rms_error;
  EXPECT_NEAR(kept, p.e_star_rms, 0.2 * p.e_star_rms)
      << "e0 " << p.e0_rms << ", e* " << p.e_star_rms << "; " << r.stopped;
  EXPECT_LT(r.convergence.rho, 1.0);
  EXPECT_EQ(r.table.size(), 857U);
  EXPECT_TRUE(r.trips.empty());
}

TEST(LearningFeedforward, WithHysteresisAndCreepLearningStillCutsTheErrorTenfold) {
  // Bouc-Wen hysteresis and creep on the stack (the simulator's defaults): feedback alone leaves
  // their periodic part at the scan's harmonics, which the table absorbs. At +-5 um, the middle
  // half of the stroke: at +-10 um the hysteresis loop needs more than the +-5 V DAQ range at the
  // turning points (feedback alone's error peaks at 3.6 um there), which no table can give.
  const std::string spec = "triangle:amplitude=5e-6,freq=35";
  const std::string text = replace_once(
      read_file(config_path("piezo-pi2d.yaml")), "        name: stage\n",
      "        name: stage\n        hysteresis: {enabled: true}\n        creep: {enabled: true}\n");
  const Config cfg = load_config_text(text, "piezo-pi2d-hysteresis.yaml");
  const Config linear = load_config(config_path("piezo-pi2d.yaml"));
  const LearnResult r = learn_feedforward(cfg, "x", spec, learning(30));
  const LearnResult base = learn_feedforward(linear, "x", spec, learning(1));
  // Hysteresis is really there: feedback alone is worse than on the linear stage.
  EXPECT_GT(r.iterations[0].rms_error, 1.05 * base.iterations[0].rms_error);
  expect_monotonic(r);
  EXPECT_LT(r.iterations[r.best].rms_error, r.iterations[0].rms_error / 10.0) << r.stopped;
}

TEST(LearningFeedforward, PvpfAndPpfLearnTheirScansToo) {
  for (const std::string name : {"piezo-pvpf.yaml", "piezo-ppf.yaml"}) {
    const Config cfg = load_config(config_path(name));
    const LearnResult r = learn_feedforward(cfg, "x", kTriangle, learning(30));
    const Prediction p = predict(cfg, "x", 857, 1000.0, 0.5);
    expect_monotonic(r);
    EXPECT_NEAR(r.iterations[r.best].rms_error, p.e_star_rms, 0.2 * p.e_star_rms)
        << name << ": " << r.stopped;
    EXPECT_LT(r.iterations[r.best].rms_error, r.iterations[0].rms_error / 10.0) << name;
  }
}

TEST(LearningFeedforward, A100HzScanAndTheMirrorsTriangleLearnTenfoldToo) {
  // The other scans: paper 002's stage at 100 Hz (300 cycles a period at 30 kHz; the
  // cut-off raised to 2.5 kHz, 25 harmonics, so that the corners' harmonics are learned), and
  // paper 000's mirror on a 50 Hz +-1 mrad triangle (1000 cycles at 50 kHz). Each at least ten
  // times below feedback alone, monotonically.
  struct Case {
    const char* config;
    const char* spec;
    double cutoff_hz;
    int period;
  };
  for (const Case c :
       {Case{"piezo-pi2d.yaml", "triangle:amplitude=10e-6,freq=100", 2500.0, 300},
        Case{"fsm-pid-alpha.yaml", "triangle:amplitude=1e-3,freq=50", 1000.0, 1000}}) {
    const Config cfg = load_config(config_path(c.config));
    const LearnResult r = learn_feedforward(cfg, "x", c.spec, learning(30, c.cutoff_hz));
    EXPECT_EQ(r.period_samples, c.period) << c.config;
    expect_monotonic(r);
    EXPECT_LT(r.iterations[r.best].rms_error, r.iterations[0].rms_error / 10.0)
        << c.config << " " << c.spec << ": " << r.stopped;
    EXPECT_TRUE(r.trips.empty()) << c.config;
  }
}

TEST(LearningFeedforward, ALawThatCannotConvergeIsRefusedNamingTheFrequency) {
  // L from the PI2D's design plant (106.7 us: the hold's T/2 counted again on top of the sampled
  // loop's own), G the simulator's (90 us): the phase error 360 f 16.7e-6 deg exceeds
  // acos(alpha / 2) = 60 deg (alpha 1) above 10 kHz.
  const Config cfg = load_config(config_path("piezo-pi2d.yaml"));
  try {
    (void)learn_feedforward(cfg, "x", kTriangle, learning(5, 15000.0, 1.0));
    ADD_FAILURE() << "accepted";
  } catch (const std::invalid_argument& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("learning refused on axis x"), std::string::npos) << m;
    EXPECT_NE(m.find("rho"), std::string::npos) << m;
    const std::size_t at = m.find(" at ");
    ASSERT_NE(at, std::string::npos) << m;
    EXPECT_GT(std::stod(m.substr(at + 4)), 10000.0) << m;
  }
}

TEST(LearningFeedforward, AnIdentifiedModelGivesLAndAPerfectOneConvergesAtOneMinusAlpha) {
  // MODEL.json as `identify --save` writes it for the piezo: the simulator's four modes and its
  // 90 us dead time, the fitted delay including the hold's T/2. L G = alpha on every learned line:
  // rho = max Q (1 - alpha) = 0.5.
  const Config cfg = load_config(config_path("piezo-pi2d.yaml"));
  ModelFile m;
  m.kind = PlantModelKind::kModal;
  m.modes = {
      {51.2, 99, 2.025e7}, {0.05, 7.76, 6.026e7}, {0.3125, 13.01, 6.61e7}, {0.6125, 15.86, 9.83e7}};
  m.delay = 90e-6 + 0.5 / 30000.0;
  m.delay_includes_hold = true;
  LearnOptions o = learning(2);
  o.model = model_plant(m, cfg.period_s());
  o.model_source = "model.json";
  const LearnResult r = learn_feedforward(cfg, "x", kTriangle, o);
  EXPECT_NEAR(r.convergence.rho, 0.5, 1e-6);
  ASSERT_EQ(r.iterations.size(), 3U);
  expect_monotonic(
      r);  // (not yet the steady 0.5 per step: each swap makes modes 2-4 ring for 5-9 periods)
  // The same modes without the dead time, learned up to 3 kHz: the phase error 360 f 90e-6 deg
  // exceeds acos(alpha / 2) = 75.5 deg above 2.3 kHz.
  m.delay = 0.0;
  m.delay_includes_hold = false;
  o = learning(2, 3000.0);
  o.model = model_plant(m, cfg.period_s());
  o.model_source = "model.json";
  try {
    (void)learn_feedforward(cfg, "x", kTriangle, o);
    ADD_FAILURE() << "accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("(L from model.json"), std::string::npos) << e.what();
  }
}

TEST(LearningFeedforward, ASavedTableStartsConvergedAndIsRefusedForAnotherTrajectoryRateOrAxis) {
  const Config cfg = load_config(config_path("piezo-pi2d.yaml"));
  const LearnResult r = learn_feedforward(cfg, "x", kTriangle, learning(12));
  const std::string path = ::testing::TempDir() + "ff_table_" + std::to_string(getpid()) + ".json";
  write_feedforward_file(to_file(r), path);
  LearnOptions play;
  play.start = read_feedforward_file(path);
  play.start_source = path;
  const LearnResult again = learn_feedforward(cfg, "x", kTriangle, play);
  ASSERT_EQ(again.iterations.size(), 1U);
  // The first periods with the saved table: the learned error, not feedback alone's.
  EXPECT_LT(again.iterations[0].rms_error, 1.15 * r.iterations[r.best].rms_error);
  EXPECT_LT(again.iterations[0].rms_error, r.iterations[0].rms_error / 5.0);
  const auto refused = [&](const std::string& axis, const std::string& spec, const Config& c) {
    try {
      (void)learn_feedforward(c, axis, spec, play);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_NE(
      refused("y", kTriangle, cfg).find("the table is for axis 'x'; this run drives axis 'y'"),
      std::string::npos);
  EXPECT_NE(refused("x", "triangle:amplitude=5e-6,freq=35", cfg)
                .find("the table is for the trajectory triangle"),
            std::string::npos);
  EXPECT_NE(refused("x", "sine:amplitude=10e-6,freq=35", cfg).find("this run is sine"),
            std::string::npos);
  FeedforwardFile other_rate = *play.start;
  other_rate.rate_hz = 20000.0;
  write_feedforward_file(other_rate, path);
  play.start = read_feedforward_file(path);
  EXPECT_NE(refused("x", kTriangle, cfg)
                .find("the table is for a loop at 20000 Hz; this one runs at 30000 Hz"),
            std::string::npos);
  std::remove(path.c_str());
}

TEST(FeedforwardFile, ACircleTableSaysWhichOfItsAxesItIsForAndIsRefusedForTheOther) {
  const std::string path = ::testing::TempDir() + "ff_circle_" + std::to_string(getpid()) + ".json";
  const Trajectory circle = Trajectory::circle(5e-6, 100.0);  // 300 cycles at 30 kHz
  FeedforwardFile f{"y",
                    30000.0,
                    TrajectoryKind::kCircle,
                    5e-6,
                    100.0,
                    "circle:radius=5e-6,freq=100",
                    "test",
                    std::vector<double>(300, 0.25)};
  f.component = 1;  // y runs the circle's R (1 - cos w t)
  write_feedforward_file(f, path);
  const FeedforwardFile back = read_feedforward_file(path);
  EXPECT_EQ(back.kind, TrajectoryKind::kCircle);
  EXPECT_EQ(back.component, 1U);
  EXPECT_NO_THROW(check_feedforward_file(back, path, "y", 30000.0, circle, 300, 1));
  const auto refused = [&](const FeedforwardFile& g, std::size_t component) {
    try {
      check_feedforward_file(g, path, "y", 30000.0, circle, 300, component);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_NE(refused(back, 0).find("the table is for the circle's y (component 1) on axis 'y'; this "
                                  "run gives the axis its x (component 0)"),
            std::string::npos)
      << refused(back, 0);
  // Out of range for the kind: named, with what is allowed.
  const auto read_error = [&](const std::string& from, const std::string& to) {
    std::string text = replace_once(read_file(path), from, to);
    std::ofstream(path) << text;
    try {
      (void)read_feedforward_file(path);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_NE(read_error("\"component\": 1", "\"component\": 2")
                .find("component: 2 is not allowed (0 (x) or 1 (y) of the circle)"),
            std::string::npos);
  EXPECT_NE(read_error("\"circle\"", "\"sine\"").find("component: 2 is not allowed (0 (one axis))"),
            std::string::npos);
  // A file without the key is component 0: what every one-axis table (and an older file) is.
  f.component = 0;
  write_feedforward_file(f, path);
  EXPECT_EQ(read_file(path).find("component"), std::string::npos);
  EXPECT_EQ(read_feedforward_file(path).component, 0U);
  std::remove(path.c_str());
}

TEST(LearningFeedforward, TheConfigKeyIsValidatedNamingKeyValueAndWhatIsAllowed) {
  const std::string base = read_file(config_path("piezo-pi2d.yaml"));
  const auto err = [&](const std::string& ff) {
    try {
      (void)load_config_text(
          replace_once(
              base,
              "    safe-output: 0.0                   # 100 V bias: the middle of the stroke\n",
              "    safe-output: 0.0\n    feedforward: " + ff + "\n"),
          "ff.yaml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_EQ(err("{kind: learning, cutoff-hz: 1000, gain: 0.5}"), "(accepted)");
  EXPECT_EQ(err("{kind: none}"), "(accepted)");
  EXPECT_NE(
      err("{kind: learnin}")
          .find("feedforward.kind: 'learnin' is not allowed (one of: learning, inversion, none)"),
      std::string::npos)
      << err("{kind: learnin}");
  EXPECT_NE(err("{kind: learning}").find("cutoff-hz"), std::string::npos);
  EXPECT_NE(err("{kind: learning, cutoff-hz: 20000}")
                .find("20000 is not allowed (0 < cutoff-hz <= 15000, half the loop rate)"),
            std::string::npos)
      << err("{kind: learning, cutoff-hz: 20000}");
  EXPECT_NE(err("{kind: learning, cutoff-hz: 1000, gain: 1.5}")
                .find("1.5 is not allowed (0 < gain <= 1)"),
            std::string::npos);
  // kind inversion (README "Model-inversion feedforward"): cutoff-hz required, no gain.
  EXPECT_EQ(err("{kind: inversion, cutoff-hz: 1000}"), "(accepted)");
  EXPECT_NE(err("{kind: inversion}").find("cutoff-hz"), std::string::npos)
      << err("{kind: inversion}");
  EXPECT_NE(err("{kind: inversion, cutoff-hz: 16000}")
                .find("16000 is not allowed (0 < cutoff-hz <= 15000, half the loop rate)"),
            std::string::npos);
  EXPECT_NE(err("{kind: inversion, cutoff-hz: 1000, gain: 0.5}")
                .find("gain: 0.5 is not allowed with kind: inversion"),
            std::string::npos)
      << err("{kind: inversion, cutoff-hz: 1000, gain: 0.5}");
  EXPECT_NE(err("{kind: learning, cutoff-hz: 1000, gian: 1}").find("gian"), std::string::npos);
  // fade-time (feedforward.hpp: a dropped table fades out over it), for any kind.
  EXPECT_EQ(err("{kind: none, fade-time: 0.2}"), "(accepted)");
  EXPECT_EQ(err("{kind: learning, cutoff-hz: 1000, fade-time: 0}"), "(accepted)");
  for (const std::string bad : {"-0.01", "11"})
    EXPECT_NE(err("{kind: none, fade-time: " + bad + "}")
                  .find("feedforward.fade-time: " + bad +
                        " is not allowed (0 <= fade-time <= 10 s; 0: a dropped table stops at "
                        "once)"),
              std::string::npos)
        << err("{kind: none, fade-time: " + bad + "}");
  // The key gives simulate --learn its law.
  const Config cfg = load_config_text(
      replace_once(
          base, "    safe-output: 0.0                   # 100 V bias: the middle of the stroke\n",
          "    safe-output: 0.0\n    feedforward: {kind: learning, cutoff-hz: 800, gain: 0.4}\n"),
      "ff.yaml");
  LearnOptions o;
  o.iterations = 1;
  const LearnResult r = learn_feedforward(cfg, "x", kTriangle, o);
  EXPECT_EQ(r.cutoff_hz, 800.0);
  EXPECT_EQ(r.gain, 0.4);
  try {
    (void)learn_feedforward(cfg, "y", kTriangle, o);  // y has no feedforward key
    ADD_FAILURE() << "accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("axes.y has no feedforward.cutoff-hz"), std::string::npos)
        << e.what();
  }
}

// --- learning kept on for 1000 periods: no slow divergence -----------------------------------

// The capacitive sensor's noise as the test sets it: 1.63e-6 V/sqrt(Hz) at 2e5 V/m, 1 nm RMS at
// 30 kHz, on top of the 16-bit converter's quantization (LSB 20 V / 2^16 = 1.53 nm).
constexpr double kNoiseDensity = 1.63e-6;

// piezo-pi2d.yaml with the sensor noise on and the simulated plant's four modes moved by
// `factor` in frequency (w -> factor w at the same damping ratio and static gain: sigma^2 and
// w^2 times factor^2, 2 zeta w times factor); the controller, and with it L, keep eq (15)'s.
std::string noisy_stage(double factor) {
  std::string text =
      replace_once(read_file(config_path("piezo-pi2d.yaml")), "        name: stage\n",
                   fmt::format("        name: stage\n        sensor: {{noise-density: "
                               "{}}}\n",
                               kNoiseDensity));
  struct Mode {
    const char* line;  // as the config writes it
    double sigma2, a1, w2;
  };
  for (const Mode m : {Mode{"[51.2, 99, 2.025e7]", 51.2, 99, 2.025e7},
                       Mode{"[0.05, 7.76, 6.026e7]", 0.05, 7.76, 6.026e7},
                       Mode{"[0.3125, 13.01, 6.61e7]", 0.3125, 13.01, 6.61e7},
                       Mode{"[0.6125, 15.86, 9.83e7]", 0.6125, 15.86, 9.83e7}}) {
    // The plant's list is indented by 10, the controller's by 8: only the plant's moves.
    text = replace_once(text, fmt::format("          - {}\n", m.line),
                        fmt::format("          - [{}, {}, {}]\n", m.sigma2 * factor * factor,
                                    m.a1 * factor, m.w2 * factor * factor));
  }
  // Modes 20 % up leave the fourth mode's upper gain margin at 1.4 dB (1.9 kHz), below the
  // config's 2 dB floor: the feedback loop is stable, and that is all this test needs of it.
  if (factor != 1.0)
    text = replace_once(text, "  upper-gain-margin-db: 2\n", "  upper-gain-margin-db: 1\n");
  return text;
}

// How much the noise can raise one period's error, from the model (the simulator's plant in the
// sampled loop, the law the learner designs). The sensor noise v (white, variance sigma_v^2:
// the density over fs / 2, plus the quantization's LSB^2 / 12) reaches the error as -S v, so the
// error of every period carries noise of variance sigma_e^2 = sigma_v^2 mean_k |S(w_k)|^2 over
// the N DFT bins. The law takes that noise into the table: on a learned bin, with r = |Q (1 - L
// G)| < 1, du_{j+1} = Q (1 - L G) du_j + Q L n_j, whose stationary variance, through G to the
// error, is |G Q L|^2 sigma_v^2 |S|^2 / (1 - r^2) (for the exact model, alpha / (2 - alpha) of
// that bin's noise): its mean over the bins is `law_e2`, what continuing to learn adds to the
// mean square error on average. The mean square of one period, ms = |e|^2 / N, scatters about
// its mean by sd(ms)^2 = (4 ms_det max_k sigma_v^2 |S_k|^2 + 2 sigma_e^4) / N (the cross term of
// the deterministic error with the noise, bounded with the noise's largest line, and the
// noise's own chi-square spread).
struct NoiseModel {
  double sigma_e2 = 0.0, law_e2 = 0.0, max_line = 0.0;
  controllers::ident::Convergence convergence;
  [[nodiscard]] double sd_ms(double ms, int n) const {
    return std::sqrt((4.0 * ms * max_line + 2.0 * sigma_e2 * sigma_e2) / n);
  }
};
NoiseModel noise_model(const Config& config, int n, double cutoff_hz, double alpha) {
  Config gated = config;
  (void)make_backend(gated);
  const AxisConfig& a = *gated.find_axis("x");
  const controllers::SampledLoop loop(a.gate_plant.model, a.coefficients,
                                      a.gate_plant.computation_delay_s);
  // The law as the learner designs it (README: L = alpha / G_model, G = P S of the sampled loop
  // on the controller's design plant), and rho against the simulator's plant.
  const controllers::SampledLoop model(a.design.plant, a.coefficients,
                                       a.gate_plant.computation_delay_s);
  struct {
    controllers::ident::LearningLaw law;
  } law{controllers::ident::design_learning({n, config.period_s(), cutoff_hz, alpha},
                                            [&](double w) { return model.P(w) * model.S(w); })};
  const hal::SensorSpec sensor = hal::SensorSpec::capacitive();
  const double lsb_m = sensor.lsb_raw() / sensor.raw_per_si;
  const double sigma_v2 =
      std::pow(kNoiseDensity / sensor.raw_per_si, 2) * config.rate_hz / 2.0 + lsb_m * lsb_m / 12.0;
  NoiseModel m;
  m.convergence = controllers::ident::check_convergence(
      law.law, [&](double w) { return loop.P(w) * loop.S(w); });
  // Every bin but DC (S(0) = 0: the loop's integral action leaves no noise there); k and n - k
  // are mirrors.
  for (int k = 1; k < n; ++k) {
    const std::size_t b = static_cast<std::size_t>(std::min(k, n - k));
    const double w = 2 * kPi * law.law.bin_hz(b);
    const double line = sigma_v2 * std::norm(loop.S(w));
    m.sigma_e2 += line / n;
    m.max_line = std::max(m.max_line, line);
    const double q = law.law.q[b];
    if (q == 0.0) continue;
    const C g = loop.P(w) * loop.S(w);
    const double r = q * std::abs(1.0 - law.law.l[b] * g);
    m.law_e2 += std::norm(g * q * law.law.l[b]) * line / (1.0 - r * r) / n;
  }
  return m;
}

// Learn to convergence, then keep applying the law every period (repetitive control) for 1000
// periods; no period's error may exceed the converged one by more than the noise explains:
// ms_j <= ms_conv + law_e2 + 6 sd, sd = sqrt(2) sd(ms) (two independent periods' scatter; 6 sd:
// below 1e-8 per period for a Gaussian, 1e-6 over 1000 periods).
void expect_no_slow_divergence(const Config& cfg, double cutoff_hz) {
  const NoiseModel noise = noise_model(cfg, 857, cutoff_hz, 0.5);
  ASSERT_LT(noise.convergence.rho, 1.0);
  const LearnResult r = learn_feedforward(cfg, "x", kTriangle, learning(30, cutoff_hz));
  EXPECT_NEAR(r.convergence.rho, noise.convergence.rho, 1e-9);
  ASSERT_TRUE(r.trips.empty());
  const double rms_conv = r.iterations[r.best].rms_error;
  LearnOptions keep = learning(1000, cutoff_hz);
  keep.keep_learning = true;
  keep.settle_periods = 0;
  keep.start = to_file(r);
  keep.start_source = "converged";
  const LearnResult k = learn_feedforward(cfg, "x", kTriangle, keep);
  ASSERT_TRUE(k.trips.empty());
  ASSERT_EQ(k.iterations.size(), 1001U) << k.stopped;  // 1000 periods, each learned
  const double ms_conv = rms_conv * rms_conv;
  const double bound =
      std::sqrt(ms_conv + noise.law_e2 + 6.0 * std::sqrt(2.0) * noise.sd_ms(ms_conv, 857));
  double worst = 0.0;
  std::size_t at = 0;
  for (std::size_t j = 1; j < k.iterations.size(); ++j)
    if (k.iterations[j].rms_error > worst) {
      worst = k.iterations[j].rms_error;
      at = j;
    }
  EXPECT_LE(worst, bound) << "period " << at << "; converged " << rms_conv << ", sigma_e "
                          << std::sqrt(noise.sigma_e2) << ", law " << std::sqrt(noise.law_e2)
                          << ", rho " << r.convergence.rho;
  // The band is narrow against the error: a drift of a tenth would leave it.
  EXPECT_LT(bound, 1.1 * rms_conv);
}

TEST(LearningFeedforward, KeptOnForAThousandPeriodsTheErrorStaysWithinTheNoiseOfTheConverged) {
  // The stage L is designed for, with sensor noise: rho = 0.547.
  expect_no_slow_divergence(load_config_text(noisy_stage(1.0), "noisy-piezo.yaml"), 1000.0);
}

TEST(LearningFeedforward, WithTheModesTwentyPercentOffTheLawIsRefusedWhereItWouldDiverge) {
  // Modes 20 % up: near the first mode, moved from 716 to 859 Hz, G's phase is off the model's
  // by more than acos(alpha / 2) = 75.5 deg, so rho = |Q (1 - L G)| > 1 at 805 Hz (the 23rd
  // harmonic of the scan, which the triangle excites): kept on, the law would raise that line
  // by rho every period. The convergence check refuses it, naming the frequency.
  const Config up = load_config_text(noisy_stage(1.2), "piezo-modes-up.yaml");
  const NoiseModel at_1000 = noise_model(up, 857, 1000.0, 0.5);
  EXPECT_GT(at_1000.convergence.rho, 1.0);
  try {
    (void)learn_feedforward(up, "x", kTriangle, learning(30, 1000.0));
    ADD_FAILURE() << "accepted";
  } catch (const std::invalid_argument& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("learning refused on axis x"), std::string::npos) << m;
    EXPECT_NE(m.find(fmt::format("at {:.1f} Hz", at_1000.convergence.worst_hz)), std::string::npos)
        << m;
  }
  // Below it (the refusal says: lower cutoff-hz), at 800 Hz, rho < 1 on that plant, and the law
  // kept on for 1000 periods stays within the noise of where it converged.
  expect_no_slow_divergence(up, 800.0);
  // Modes 20 % down: the PI2D loop itself is unstable (its design mode moved below what it was
  // designed on); the gate refuses it on the simulator's plant before any learning can start.
  try {
    Config down = load_config_text(noisy_stage(0.8), "piezo-modes-down.yaml");
    (void)make_backend(down);
    ADD_FAILURE() << "accepted";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("refused by the stability gate: unstable"),
              std::string::npos)
        << e.what();
  }
}

// --- a learned table dropped in the loop: faded out (feedforward.hpp) -------------------------

std::string with_axis_x_feedforward(const std::string& ff) {
  return replace_once(
      read_file(config_path("piezo-pi2d.yaml")),
      "    safe-output: 0.0                   # 100 V bias: the middle of the stroke\n",
      "    safe-output: 0.0\n    feedforward: " + ff + "\n");
}

struct StopRun {
  double ff_last = 0.0;       ///< the table's sample played in the cycle before the stop
  double scan_step = 0.0;     ///< the largest |u[k] - u[k-1]| over the period before the stop
  std::vector<double> u, ff;  ///< from the last cycle before the stop on
  std::vector<std::uint64_t> active_id;
  std::vector<AxisState> state;
  FaultCause cause = FaultCause::kNone;
  std::uint32_t fade_cycles = 0;
};

// The learned table plays on the piezo stage for three periods; STOP_TRAJECTORY comes right after
// the cycle that played the table's largest sample; then 0.3 s more.
StopRun stop_while_the_table_plays(const Config& config, const LearnResult& learned) {
  Config gated = config;
  const std::unique_ptr<hal::Backend> backend = make_backend(gated);
  backend->open();
  const LoopSetup setup = loop_setup(gated);
  LoopCore core(setup, *backend, LoopCore::Options{.start_running = true});
  const std::size_t ax = core.axis_index("x");
  const auto n = static_cast<std::size_t>(learned.period_samples);
  std::size_t k_peak = 0;
  for (std::size_t k = 0; k < n; ++k)
    if (std::abs(learned.table[k]) > std::abs(learned.table[k_peak])) k_peak = k;
  core.apply(Command{.kind = Command::Kind::kTrajectory,
                     .axis = static_cast<std::uint8_t>(ax),
                     .trajectory = learned.trajectory});
  core.apply(Command{.kind = Command::Kind::kSetFeedforward,
                     .axis = static_cast<std::uint8_t>(ax),
                     .feedforward = {learned.table.data(), static_cast<std::uint32_t>(n), 1}});
  StopRun s;
  s.fade_cycles =
      static_cast<std::uint32_t>(std::llround(setup.axes[ax].feedforward_fade_s * config.rate_hz));
  double u_prev = 0.0;
  for (std::size_t c = 0; c <= 3 * n + k_peak; ++c) {
    core.step();
    const AxisSample& a = core.last().axes[ax].sample;
    if (c + n > 3 * n + k_peak) s.scan_step = std::max(s.scan_step, std::abs(a.output - u_prev));
    u_prev = a.output;
  }
  EXPECT_EQ(core.last().axes[ax].feedforward_index, k_peak);
  s.ff_last = core.last().axes[ax].sample.feedforward;
  s.u.push_back(u_prev);
  s.ff.push_back(s.ff_last);
  core.apply(
      Command{.kind = Command::Kind::kStopTrajectory, .axis = static_cast<std::uint8_t>(ax)});
  for (int c = 0; c < 9000 && core.state(ax) == AxisState::kRunning; ++c) {
    core.step();
    const AxisRecord& a = core.last().axes[ax];
    s.u.push_back(a.sample.output);
    s.ff.push_back(a.sample.feedforward);
    s.active_id.push_back(a.feedforward_active_id);
    s.state.push_back(a.state);
  }
  s.cause = core.fault_cause(ax);
  backend->close();
  return s;
}

TEST(LearningFeedforward, StoppingTheScanFadesTheLearnedTableOutInTheLoopWithoutATrip) {
  // The learned table carries volts of the output (its peak, 2.7 V, would hold the stage 6.8 um
  // off, eq 15's static gain 51.2 / 2.025e7 m/V, beyond the 5 um following-error limit).
  const Config cfg = load_config(config_path("piezo-pi2d.yaml"));
  const LearnResult learned = learn_feedforward(cfg, "x", kTriangle, learning(30));
  ASSERT_TRUE(learned.trips.empty());

  // The default fade (no fade-time key): the table's last value held and ramped to 0 over F
  // cycles, |ff| / F per cycle, while the controller's integrator takes it over.
  const StopRun f = stop_while_the_table_plays(cfg, learned);
  EXPECT_EQ(f.fade_cycles,
            static_cast<std::uint32_t>(std::llround(kDefaultFeedforwardFade_s * cfg.rate_hz)));
  ASSERT_GT(std::abs(f.ff_last), 1.0);
  ASSERT_EQ(f.state.size(), 9000U) << "tripped: " << to_string(f.cause);
  const double ramp_step = std::abs(f.ff_last) / f.fade_cycles;
  double ff_step = 0.0, u_step = 0.0;
  for (std::size_t j = 1; j < f.u.size(); ++j) {
    ff_step = std::max(ff_step, std::abs(f.ff[j] - f.ff[j - 1]));
    u_step = std::max(u_step, std::abs(f.u[j] - f.u[j - 1]));
    ASSERT_EQ(f.active_id[j - 1], 0U) << j;  // no table plays from the stop's cycle on
  }
  EXPECT_NEAR(ff_step, ramp_step, 1e-12 * std::abs(f.ff_last));
  EXPECT_EQ(f.ff[f.fade_cycles], 0.0);
  EXPECT_NE(f.ff[f.fade_cycles - 1], 0.0);
  // The output: the ramp's step on top of the loop's own per-cycle change in the scan.
  EXPECT_LE(u_step, ramp_step + f.scan_step);

  // fade-time: 0, the drop in one cycle as it was: the output steps by the table's value.
  const Config at_once = load_config_text(
      with_axis_x_feedforward("{kind: learning, cutoff-hz: 1000, fade-time: 0}"), "at-once.yaml");
  const StopRun d = stop_while_the_table_plays(at_once, learned);
  EXPECT_EQ(d.fade_cycles, 0U);
  ASSERT_GE(d.u.size(), 2U);
  EXPECT_EQ(d.ff[1], 0.0);
  EXPECT_NEAR(d.u[1] - d.u[0], -d.ff_last, d.scan_step);
  // ... and the stage, pushed by it, trips on its following error within a millisecond.
  EXPECT_EQ(d.cause, FaultCause::kFollowingError);
  EXPECT_LT(d.state.size(), 30U);
}

TEST(LearningFeedforward, TheCommandLinePrintsTheIterationsAsJson) {
  const std::string out_file =
      ::testing::TempDir() + "ff_cli_" + std::to_string(getpid()) + ".json";
  const std::string cmd = std::string(NANOLOOP_BIN) + " simulate --config " +
                          config_path("piezo-pi2d.yaml") + " --trajectory " + kTriangle +
                          " --learn 3 --cutoff-hz 1000 --json --save " + out_file;
  const nanoloop::test::CommandResult r = nanoloop::test::run_command(cmd);
  const std::string& out = r.out;
  ASSERT_NE(r.code, -1);
  EXPECT_EQ(r.code, 0) << out;
  const nlohmann::json j = nlohmann::json::parse(out);
  ASSERT_EQ(j["iterations"].size(), 4U);
  EXPECT_LT(j["iterations"][3]["rms_error"].get<double>(),
            j["iterations"][0]["rms_error"].get<double>());
  EXPECT_EQ(j["converged_error"],
            j["iterations"][j["kept_iteration"].get<std::size_t>()]["rms_error"]);
  EXPECT_EQ(read_feedforward_file(out_file).table.size(), 857U);
  std::remove(out_file.c_str());
}

TEST(LearningFeedforward, TheCommandLinePlotsTheErrorPerIterationAndBothPeriods) {
  const std::string svg_file =
      ::testing::TempDir() + "ff_plot_" + std::to_string(getpid()) + ".svg";
  const std::string cmd = std::string(NANOLOOP_BIN) + " simulate --config " +
                          config_path("piezo-pi2d.yaml") + " --trajectory " + kTriangle +
                          " --learn 3 --cutoff-hz 1000 --plot " + svg_file + " >/dev/null 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  const std::string svg = read_file(svg_file);
  ASSERT_EQ(svg.rfind("<svg", 0), 0U) << svg.substr(0, 100);
  EXPECT_EQ(std::system(("python3 -c \"import sys, xml.etree.ElementTree as E; "
                         "E.parse(sys.argv[1])\" " +
                         svg_file)
                            .c_str()),
            0)
      << "not well-formed XML";
  EXPECT_NE(svg.find("RMS error of the measured period, per iteration"), std::string::npos);
  EXPECT_NE(svg.find("RMS error [m]"), std::string::npos);
  EXPECT_NE(svg.find("feedback alone (iteration 0)"), std::string::npos);
  EXPECT_NE(svg.find("learned (iteration 3)"), std::string::npos);
  // Three series: the RMS per iteration, the period before and after learning.
  std::size_t lines = 0;
  for (auto at = svg.find("<polyline"); at != std::string::npos; at = svg.find("<polyline", at + 1))
    ++lines;
  EXPECT_EQ(lines, 3U);
  std::remove(svg_file.c_str());
}

// --- a circle: both axes learned in lockstep --------------------------------------------------

// 100 Hz at 30 kHz: 300 cycles a period, whole. The circle starts at its bottom: y runs from the
// start to 2R above it, x +-R. From the middle of the 20 um stroke, R = 4 um keeps y (8 um, plus
// feedback alone's 0.6 um lag) inside the stage's +-10 um; at R = 5 um the stage clips y at the
// top of its stroke (its error is then twice x's, and no table can give the missing stroke).
const std::string kCircle = "circle:radius=4e-6,freq=100";
constexpr double kRadius = 4e-6;

// Feedback alone on the circle, from the model (the simulator's plant in the sampled loop of the
// axis's controller): each axis runs one sine at w, x = R sin w t (phasor X = -j R) and y = R (1
// - cos w t) (Y = -R; its DC leaves no error, T(0) = 1). The stage's cross-coupling c (each axis
// measures c times the other's position: an output disturbance of its loop, S from there to the
// error) adds, to first order in c, -c S T of the other's reference:
//   E_x = (1 - T) X - c S T Y,   E_y = (1 - T) Y - c S T X.
// A sine's RMS is |E| / sqrt 2; the sensor noise adds sigma_e^2 (noise_model: sigma_v^2 through
// S). The contour error's mean square is the sum of the axes' (|(e_x, e_y)|^2 = e_x^2 + e_y^2).
struct CirclePrediction {
  std::array<double, 2> axis{};
  double contour = 0.0;
};
CirclePrediction predict_circle(const Config& config, double coupling, bool noise) {
  Config gated = config;
  (void)make_backend(gated);
  const AxisConfig& a = *gated.find_axis("x");  // y's controller and plant are x's
  const controllers::SampledLoop loop(a.gate_plant.model, a.coefficients,
                                      a.gate_plant.computation_delay_s);
  const double w = 2 * kPi * 100.0;
  const C x = C(0.0, -kRadius), y = -kRadius;
  const C one_minus_t = 1.0 - loop.T(w), st = loop.S(w) * loop.T(w);
  const C ex = one_minus_t * x - coupling * st * y, ey = one_minus_t * y - coupling * st * x;
  const double sigma_e2 = noise ? noise_model(config, 300, 1000.0, 0.5).sigma_e2 : 0.0;
  CirclePrediction p;
  p.axis = {std::sqrt(std::norm(ex) / 2 + sigma_e2), std::sqrt(std::norm(ey) / 2 + sigma_e2)};
  p.contour = std::hypot(p.axis[0], p.axis[1]);
  return p;
}

std::string with_coupling(const std::string& text, double c) {
  return replace_once(text, "        name: stage\n",
                      fmt::format("        name: stage\n        coupling: {}\n", c));
}

// Both axes: feedback alone as predicted, monotonic, at least ten times below it; the contour
// likewise, and each trial's contour RMS the root sum of the axes' squares (its definition).
void expect_circle_learned(const Config& cfg, double coupling) {
  const LockstepLearnResult r =
      learn_feedforward_lockstep(cfg, {"x", "y"}, kCircle, {learning(30), learning(30)});
  EXPECT_EQ(r.period_samples, 300);
  EXPECT_TRUE(r.trips.empty()) << r.stopped;
  ASSERT_EQ(r.axes.size(), 2U);
  const CirclePrediction p = predict_circle(cfg, coupling, true);
  for (std::size_t i = 0; i < 2; ++i) {
    const LearnResult& a = r.axes[i];
    EXPECT_EQ(a.component, i);
    EXPECT_LT(a.convergence.rho, 1.0);
    // The model is the simulator's linear plant: what it leaves out is the noise's scatter about
    // sigma_e (1e-3 of the error) and c^2 (0.25 % at c = 0.05).
    EXPECT_NEAR(a.iterations[0].rms_error, p.axis[i], 0.02 * p.axis[i]) << a.axis;
    expect_monotonic(a);
    EXPECT_LE(a.iterations[a.best].rms_error, a.iterations[0].rms_error / 10.0)
        << a.axis << ": " << a.stopped;
    EXPECT_EQ(a.table.size(), 300U);
  }
  // The coupling makes the axes differ (x's disturbance is y's cosine, y's is x's sine): by
  // what the model says, within a fifth (and the noise's scatter, 0.5 nm).
  const double apart = p.axis[0] - p.axis[1];
  EXPECT_NEAR(r.axes[0].iterations[0].rms_error - r.axes[1].iterations[0].rms_error, apart,
              0.2 * std::abs(apart) + 0.5e-9);
  ASSERT_FALSE(r.contour.empty());
  EXPECT_NEAR(r.contour[0].rms_error, p.contour, 0.02 * p.contour);
  const std::size_t both = std::min(r.axes[0].iterations.size(), r.axes[1].iterations.size());
  for (std::size_t j = 0; j < both; ++j)
    EXPECT_NEAR(r.contour[j].rms_error,
                std::hypot(r.axes[0].iterations[j].rms_error, r.axes[1].iterations[j].rms_error),
                1e-9 * r.contour[j].rms_error)
        << j;
  // An axis whose run ended plays its kept table on while the other learns: its error in those
  // trials, from the contour less the other's, sqrt(c_j^2 - e_j^2), stays at its converged one
  // (within the noise's scatter, 1.5x: 4 % per period over 300 samples, and the other axis's
  // table moving the coupled part).
  for (std::size_t i = 0; i < 2; ++i) {
    const LearnResult& done = r.axes[i];
    const LearnResult& other = r.axes[1 - i];
    for (std::size_t j = done.iterations.size(); j < other.iterations.size(); ++j) {
      const double c2 = r.contour[j].rms_error * r.contour[j].rms_error;
      const double o2 = other.iterations[j].rms_error * other.iterations[j].rms_error;
      EXPECT_LT(std::sqrt(std::max(0.0, c2 - o2)), 1.5 * done.iterations[done.best].rms_error)
          << done.axis << " ended at " << done.iterations.size() - 1 << ", trial " << j;
    }
  }
  ASSERT_TRUE(r.contour_kept.has_value()) << r.stopped;
  EXPECT_LE(r.contour[*r.contour_kept].rms_error, r.contour[0].rms_error / 10.0) << r.stopped;
  // The max of the distance is at least its RMS, and at least either axis's max error.
  EXPECT_GE(r.contour[0].max_error, r.contour[0].rms_error);
  EXPECT_GE(r.contour[0].max_error, r.axes[0].iterations[0].max_error);
}

TEST(LearningFeedforwardCircle, BothAxesLearnInLockstepTenfoldBelowFeedbackAloneAsPredicted) {
  // The stage with sensor noise (1 nm RMS) and its own -40 dB coupling.
  expect_circle_learned(load_config_text(noisy_stage(1.0), "noisy-piezo.yaml"),
                        hal::PiezoStageSpec{}.coupling);
}

TEST(LearningFeedforwardCircle, WithFivePercentCrossCouplingLockstepLearningStillConverges) {
  // Each axis measures 5 % of the other's position: a periodic disturbance of its loop, which
  // its table learns along with its own reference.
  const double c = 0.05;
  expect_circle_learned(load_config_text(with_coupling(noisy_stage(1.0), c), "coupled.yaml"), c);
}

TEST(LearningFeedforwardCircle, SavedTablesStartConvergedAndAreRefusedForTheOtherComponent) {
  const Config cfg = load_config(config_path("piezo-pi2d.yaml"));
  const LockstepLearnResult r =
      learn_feedforward_lockstep(cfg, {"x", "y"}, kCircle, {learning(12), learning(12)});
  ASSERT_TRUE(r.trips.empty());
  const std::string base = ::testing::TempDir() + "ff_circle_" + std::to_string(getpid());
  const std::array<std::string, 2> path = {base + "_x.json", base + "_y.json"};
  std::array<LearnOptions, 2> play;
  for (std::size_t i = 0; i < 2; ++i) {
    write_feedforward_file(to_file(r.axes[i]), path[i]);
    const FeedforwardFile f = read_feedforward_file(path[i]);
    EXPECT_EQ(f.axis, r.axes[i].axis);
    EXPECT_EQ(f.component, i);
    EXPECT_EQ(f.kind, TrajectoryKind::kCircle);
    EXPECT_EQ(f.table, r.axes[i].table);
    play[i].start = f;
    play[i].start_source = path[i];
  }
  const LockstepLearnResult again =
      learn_feedforward_lockstep(cfg, {"x", "y"}, kCircle, {play[0], play[1]});
  for (std::size_t i = 0; i < 2; ++i) {
    const LearnResult& a = again.axes[i];
    ASSERT_EQ(a.iterations.size(), 1U);
    // The first periods with the saved table: the learned error, not feedback alone's.
    EXPECT_LT(a.iterations[0].rms_error, 1.15 * r.axes[i].iterations[r.axes[i].best].rms_error)
        << a.axis;
    EXPECT_LT(a.iterations[0].rms_error, r.axes[i].iterations[0].rms_error / 5.0) << a.axis;
  }
  ASSERT_TRUE(again.contour_kept.has_value());
  EXPECT_LT(again.contour[0].rms_error, 1.15 * r.contour[*r.contour_kept].rms_error);
  const auto refused = [&](const std::vector<std::string>& axes,
                           const std::vector<LearnOptions>& o) {
    try {
      (void)learn_feedforward_lockstep(cfg, axes, kCircle, o);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  // The files swapped between the axes: named by axis and component.
  const std::string swapped = refused({"x", "y"}, {play[1], play[0]});
  EXPECT_NE(swapped.find("the table is for axis 'y', the circle's y (component 1); this run "
                         "drives axis 'x' with the circle's x (component 0)"),
            std::string::npos)
      << swapped;
  // The axes swapped on the circle (--axis y,x: y runs its x): each file is its axis's, but for
  // the other component.
  const std::string turned = refused({"y", "x"}, {play[1], play[0]});
  EXPECT_NE(turned.find("the table is for the circle's y (component 1) on axis 'y'; this run "
                        "gives the axis its x (component 0)"),
            std::string::npos)
      << turned;
  // x's table on both axes: y's is refused.
  EXPECT_NE(refused({"x", "y"}, {play[0], play[0]}).find("the table is for axis 'x'"),
            std::string::npos);
  for (const std::string& f : path) std::remove(f.c_str());
}

TEST(LearningFeedforwardCircle, ATripOnOneAxisFreezesBoth) {
  // y's following-error limit at 0.5 um, below feedback alone's peak on the circle (|1 - T| R,
  // 0.76 um): y trips in its first period; x, which would not, stops with it.
  const std::string text = replace_once(
      read_file(config_path("piezo-pi2d.yaml")),
      "      following-error: 5.0e-6\n      saturation-time: 0.01\n      stale-cycles: 5\n    "
      "safe-output: 0.0\n# The stability gate",
      "      following-error: 0.5e-6\n      saturation-time: 0.01\n      stale-cycles: 5\n    "
      "safe-output: 0.0\n# The stability gate");
  const Config cfg = load_config_text(text, "tight-y.yaml");
  const CirclePrediction p = predict_circle(cfg, hal::PiezoStageSpec{}.coupling, false);
  ASSERT_GT(std::sqrt(2.0) * p.axis[1], 0.5e-6);
  const LockstepLearnResult r =
      learn_feedforward_lockstep(cfg, {"x", "y"}, kCircle, {learning(30), learning(30)});
  ASSERT_EQ(r.trips.size(), 1U);
  EXPECT_EQ(r.trips[0].axis, "y");
  EXPECT_EQ(r.trips[0].cause, FaultCause::kFollowingError);
  EXPECT_TRUE(r.axes[0].trips.empty());
  for (const LearnResult& a : r.axes) {
    EXPECT_TRUE(a.iterations.empty()) << a.axis;
    EXPECT_TRUE(a.table.empty()) << a.axis;
  }
  EXPECT_NE(r.axes[0].stopped.find("(axis y tripped: the circle is broken)"), std::string::npos)
      << r.axes[0].stopped;
  EXPECT_NE(r.stopped.find("a trip on axis y in iteration 0"), std::string::npos) << r.stopped;
  EXPECT_FALSE(r.contour_kept.has_value());
  EXPECT_LT(r.cycles, 300U);  // within its first period
}

// piezo-pi2d.yaml with a feedforward key under each axis.
std::string with_axis_feedforward(const std::string& x, const std::string& y) {
  std::string text = replace_once(
      read_file(config_path("piezo-pi2d.yaml")),
      "    safe-output: 0.0                   # 100 V bias: the middle of the stroke\n",
      "    safe-output: 0.0\n    feedforward: " + x + "\n");
  return replace_once(text, "    safe-output: 0.0\n# The stability gate",
                      "    safe-output: 0.0\n    feedforward: " + y + "\n# The stability gate");
}

TEST(LearningFeedforwardCircle, ALawRefusedOnOneAxisIsRefusedNamingThatAxis) {
  const auto refusal = [](const Config& cfg, const std::vector<LearnOptions>& o) {
    try {
      (void)learn_feedforward_lockstep(cfg, {"x", "y"}, kCircle, o);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  LearnOptions from_config;
  from_config.iterations = 5;
  // Each axis's own cut-off and gain from its key: x's converges, y's (15 kHz, gain 1: the design
  // plant's extra T/2 of delay is more than acos(1/2) = 60 deg off above 10 kHz) does not.
  const Config cfg =
      load_config_text(with_axis_feedforward("{kind: learning, cutoff-hz: 1000}",
                                             "{kind: learning, cutoff-hz: 15000, gain: 1}"),
                       "ff-xy.yaml");
  std::string m = refusal(cfg, {from_config, from_config});
  EXPECT_NE(m.find("learning refused on axis y"), std::string::npos) << m;
  EXPECT_EQ(m.find("axis x"), std::string::npos) << m;
  // The same law on both, from the keys swapped: now x is refused.
  const Config other =
      load_config_text(with_axis_feedforward("{kind: learning, cutoff-hz: 15000, gain: 1}",
                                             "{kind: learning, cutoff-hz: 1000}"),
                       "ff-yx.yaml");
  m = refusal(other, {from_config, from_config});
  EXPECT_NE(m.find("learning refused on axis x"), std::string::npos) << m;
  // --from-model per axis: the right modes and delay for x (rho 1 - alpha), a model without the
  // 90 us dead time for y (off by 360 f 90e-6 deg, beyond acos(alpha / 2) above 2.3 kHz).
  ModelFile good;
  good.kind = PlantModelKind::kModal;
  good.modes = {
      {51.2, 99, 2.025e7}, {0.05, 7.76, 6.026e7}, {0.3125, 13.01, 6.61e7}, {0.6125, 15.86, 9.83e7}};
  good.delay = 90e-6 + 0.5 / 30000.0;
  good.delay_includes_hold = true;
  ModelFile no_delay = good;
  no_delay.delay = 0.0;
  no_delay.delay_includes_hold = false;
  const Config plain = load_config(config_path("piezo-pi2d.yaml"));
  std::vector<LearnOptions> o = {learning(2, 3000.0), learning(2, 3000.0)};
  o[0].model = model_plant(good, plain.period_s());
  o[0].model_source = "x-model.json";
  o[1].model = model_plant(no_delay, plain.period_s());
  o[1].model_source = "y-model.json";
  m = refusal(plain, o);
  EXPECT_NE(m.find("learning refused on axis y"), std::string::npos) << m;
  EXPECT_NE(m.find("(L from y-model.json"), std::string::npos) << m;
  // With the right model on both, the same run is accepted: rho = 1 - alpha on each.
  o[1].model = o[0].model;
  o[1].iterations = 1;
  o[0].iterations = 1;
  const LockstepLearnResult ok = learn_feedforward_lockstep(plain, {"x", "y"}, kCircle, o);
  for (const LearnResult& a : ok.axes) EXPECT_NEAR(a.convergence.rho, 0.5, 1e-6) << a.axis;
  // The trajectory and the axes must agree.
  EXPECT_NE(refusal(plain, {learning(2)}).find("lockstep"), std::string::npos);
  try {
    (void)learn_feedforward(plain, "x", kCircle, learning(2));
    ADD_FAILURE() << "accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("a circle drives two axes: give both (--axis x,y)"),
              std::string::npos)
        << e.what();
  }
}

TEST(LearningFeedforwardCircle, TheCommandLinePrintsBothAxesAndTheContourAsJson) {
  const std::string base = ::testing::TempDir() + "ff_cli_circle_" + std::to_string(getpid());
  const std::string x_file = base + "_x.json", y_file = base + "_y.json", svg = base + ".svg";
  const std::string cmd = std::string(NANOLOOP_BIN) + " simulate --config " +
                          config_path("piezo-pi2d.yaml") + " --trajectory " + kCircle +
                          " --axis x,y --learn 3 --cutoff-hz 1000 --json --save " + x_file + "," +
                          y_file + " --plot " + svg;
  const nanoloop::test::CommandResult r = nanoloop::test::run_command(cmd);
  ASSERT_NE(r.code, -1);
  ASSERT_EQ(r.code, 0) << r.all();
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["period_samples"], 300);
  for (const auto& [name, component] : {std::pair{"x", 0}, std::pair{"y", 1}}) {
    const nlohmann::json& a = j["axes"][name];
    EXPECT_EQ(a["component"], component) << name;
    ASSERT_EQ(a["iterations"].size(), 4U) << name;
    EXPECT_LT(a["iterations"][3]["rms_error"].get<double>(),
              a["iterations"][0]["rms_error"].get<double>())
        << name;
    EXPECT_EQ(a["converged_error"],
              a["iterations"][a["kept_iteration"].get<std::size_t>()]["rms_error"]);
    EXPECT_EQ(a["law"]["cutoff_hz"], 1000.0);
    const FeedforwardFile f = read_feedforward_file(component == 0 ? x_file : y_file);
    EXPECT_EQ(f.component, static_cast<std::size_t>(component));
    EXPECT_EQ(f.axis, name);
    EXPECT_EQ(f.table.size(), 300U);
  }
  const nlohmann::json& c = j["contour"];
  ASSERT_GE(c["iterations"].size(), 4U);
  const double x0 = j["axes"]["x"]["iterations"][0]["rms_error"].get<double>();
  const double y0 = j["axes"]["y"]["iterations"][0]["rms_error"].get<double>();
  EXPECT_NEAR(c["iterations"][0]["rms_error"].get<double>(), std::hypot(x0, y0),
              1e-9 * std::hypot(x0, y0));
  EXPECT_EQ(c["converged_error"],
            c["iterations"][c["kept_iteration"].get<std::size_t>()]["rms_error"]);
  // The plot: the axes' and the contour's RMS per iteration, then each axis's period before and
  // after (2 x 2 series).
  const std::string text = read_file(svg);
  ASSERT_EQ(text.rfind("<svg", 0), 0U) << text.substr(0, 100);
  EXPECT_NE(text.find("contour |(e_x, e_y)|"), std::string::npos);
  EXPECT_NE(text.find("axis y: error over one period, before and after learning"),
            std::string::npos);
  std::size_t lines = 0;
  for (auto at = text.find("<polyline"); at != std::string::npos;
       at = text.find("<polyline", at + 1))
    ++lines;
  EXPECT_EQ(lines, 7U);
  for (const std::string& f : {x_file, y_file, svg}) std::remove(f.c_str());

  // One model for a circle: refused, saying why; nothing runs, nothing is saved.
  const std::string model = base + "_model.json";
  std::ofstream(model) << "{}";
  const nanoloop::test::CommandResult one = nanoloop::test::run_command(
      std::string(NANOLOOP_BIN) + " simulate --config " + config_path("piezo-pi2d.yaml") +
      " --trajectory " + kCircle + " --axis x,y --learn 3 --cutoff-hz 1000 --from-model " + model +
      " --save " + x_file + "," + y_file);
  EXPECT_EQ(one.code, 2) << one.all();
  EXPECT_NE(one.err.find("--from-model '" + model +
                         "': a circle has a table and a law per axis: give one file per axis, "
                         "comma-separated in --axis order (--from-model x.json,y.json)"),
            std::string::npos)
      << one.err;
  EXPECT_FALSE(std::ifstream(x_file).good());
  // A law refused on y: nothing runs on x either, nothing is saved.
  const std::string cfg_file = base + "_cfg.yaml";
  std::ofstream(cfg_file) << with_axis_feedforward("{kind: learning, cutoff-hz: 1000}",
                                                   "{kind: learning, cutoff-hz: 15000, gain: 1}");
  const nanoloop::test::CommandResult bad = nanoloop::test::run_command(
      std::string(NANOLOOP_BIN) + " simulate --config " + cfg_file + " --trajectory " + kCircle +
      " --axis x,y --learn 3 --save " + x_file + "," + y_file);
  EXPECT_EQ(bad.code, 2) << bad.all();
  EXPECT_NE(bad.err.find("learning refused on axis y"), std::string::npos) << bad.err;
  EXPECT_TRUE(bad.out.empty()) << bad.out;
  EXPECT_FALSE(std::ifstream(x_file).good());
  EXPECT_FALSE(std::ifstream(y_file).good());
  for (const std::string& f : {model, cfg_file}) std::remove(f.c_str());
}

}  // namespace
}  // namespace nanoloop::daemon
