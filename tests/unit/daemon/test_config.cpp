// The configuration file: one test per kind of mistake, each checking that the message says
// where (file:line), which key, the value and what is allowed.
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <fstream>
#include <sstream>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/hal/registry.hpp"
#include "support/fsm_test_config.hpp"

namespace nanoloop::daemon {
namespace {

// A valid config; each test breaks one thing in it. The messages below name its lines
// (tests/support/fsm_test_config.hpp lists them).
const std::string kGood = test::fsm_test_config();

std::string replace(std::string s, const std::string& from, const std::string& to) {
  const auto pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  return s.replace(pos, from.size(), to);
}

std::string error_of(const std::string& text) {
  try {
    (void)load_config_text(text, "test.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}

#define EXPECT_CONTAINS(haystack, needle) \
  EXPECT_NE((haystack).find(needle), std::string::npos) << "message: " << (haystack)

TEST(Config, GoodConfigLoadsDesignsAndDiscretizes) {
  const Config c = load_config_text(kGood, "test.yaml");
  EXPECT_EQ(c.name, "t");
  EXPECT_DOUBLE_EQ(c.rate_hz, 50000);
  ASSERT_EQ(c.axes.size(), 1u);
  EXPECT_EQ(c.axes[0].coefficients.n, 2);  // PID-alpha is second order
  EXPECT_DOUBLE_EQ(c.axes[0].coefficients.dt_s, 2e-5);
  EXPECT_EQ(c.backend_type, "sim");
  ASSERT_NE(c.backend_options.find("plants[0].kind"), nullptr);
  EXPECT_EQ(*c.backend_options.find("plants[0].kind"), "fsm");
  EXPECT_EQ(c.backend_option_lines.at("plants[0].kind"), "test.yaml:8");
}

TEST(Config, SyntaxErrorNamesFileAndLine) {
  const std::string m = error_of(replace(kGood, "  rate-hz: 50000", "  rate-hz: [50000"));
  EXPECT_CONTAINS(m, "test.yaml:");
  EXPECT_CONTAINS(m, "YAML syntax error");
}

TEST(Config, UnknownKeyIsATypoWithTheAllowedKeys) {
  // A typo of a required key: reported as missing, with the unrecognised key beside it.
  const std::string m = error_of(replace(kGood, "      alpha: 3", "      alpah: 3"));
  EXPECT_CONTAINS(m,
                  "test.yaml:14: axes[0].controller: missing required key 'alpha' (not recognised "
                  "here: 'alpah' at line 19)");
  // A typo of an optional key: reported as unknown, with the keys that are allowed.
  const std::string n =
      error_of(replace(kGood, "      alpha: 3", "      alpha: 3\n      i-taming-hzz: 1"));
  EXPECT_CONTAINS(
      n,
      "test.yaml:20: axes[0].controller.i-taming-hzz: unknown key 'i-taming-hzz' (allowed here:");
  EXPECT_CONTAINS(n, "i-taming-hz");
}

TEST(Config, UnknownTopLevelKeyIsRejected) {
  const std::string m = error_of(kGood + "extra: 1\n");
  EXPECT_CONTAINS(m, "test.yaml:25: extra: unknown key 'extra' (allowed here:");
}

TEST(Config, WrongTypeNamesValue) {
  const std::string m = error_of(replace(kGood, "rate-hz: 50000", "rate-hz: fast"));
  EXPECT_CONTAINS(m, "test.yaml:3: loop.rate-hz: 'fast' is not a number");
}

TEST(Config, OutOfRangeSaysWhatIsAllowed) {
  const std::string m = error_of(replace(kGood, "rate-hz: 50000", "rate-hz: 1e9"));
  EXPECT_CONTAINS(m, "loop.rate-hz: '1e9' is not allowed (100 .. 200000)");
  const std::string n = error_of(replace(kGood, "plant-w0: 130.1", "plant-w0: -1"));
  EXPECT_CONTAINS(n, "test.yaml:16: axes[0].controller.plant-w0: '-1' is not allowed (> 0)");
  const std::string inf = error_of(replace(kGood, "fc-hz: 400", "fc-hz: .inf"));
  EXPECT_CONTAINS(inf, "axes[0].controller.fc-hz: '.inf' is not");
}

TEST(Config, MissingRequiredKey) {
  const std::string m = error_of(replace(kGood, "    sensor: fsm.x.angle\n", ""));
  EXPECT_CONTAINS(m, "axes[0]: missing required key 'sensor'");
}

TEST(Config, UnknownMethodListsTheMethods) {
  const std::string m = error_of(replace(kGood, "method: pid-alpha", "method: lqr"));
  EXPECT_CONTAINS(m,
                  "axes[0].controller.method: 'lqr' is not allowed (one of: pid-alpha, pi2d, "
                  "damping-injection, ppf, pvpf)");
}

TEST(Config, ImpossibleDesignIsReportedAtTheController) {
  const std::string m = error_of(replace(kGood, "alpha: 3", "alpha: 0.8"));
  EXPECT_CONTAINS(m,
                  "test.yaml:14: axes[0].controller: pid-alpha design: alpha must be > 1 (got 0.8");
}

TEST(Config, IntervalMustBeOrdered) {
  const std::string m = error_of(replace(kGood, "output: [-2, 2]", "output: [2, -2]"));
  EXPECT_CONTAINS(m, "axes[0].limits.output: [2, -2] is not allowed (min < max)");
  const std::string n = error_of(replace(kGood, "output: [-2, 2]", "output: 2"));
  EXPECT_CONTAINS(n, "axes[0].limits.output: '2' is not allowed ([min, max])");
}

TEST(Config, SafeOutputMustLieInsideTheOutputLimits) {
  const std::string m = error_of(replace(kGood, "safe-output: 0", "safe-output: 3"));
  EXPECT_CONTAINS(m, "axes[0].safe-output: 3 is not allowed (inside limits.output [-2, 2])");
}

TEST(Config, DuplicateAxisName) {
  std::string twice = kGood;
  const std::string axis = kGood.substr(kGood.find("  - name: x"));
  twice += axis;
  const std::string m = error_of(twice);
  EXPECT_CONTAINS(m, "axis 'x' is defined twice (also at line 10)");
}

TEST(Config, TwoAxesWritingOneActuatorAreRefused) {
  // y would write fsm.x.current after x every cycle: x never moves, y drives the wrong mirror axis.
  const std::string axis = kGood.substr(kGood.find("  - name: x"));
  const std::string m =
      error_of(kGood + replace(replace(axis, "name: x", "name: y"), "fsm.x.angle", "fsm.y.angle"));
  EXPECT_CONTAINS(m,
                  "test.yaml:27: axes[1].actuator: 'fsm.x.current' is not allowed (axis 'x' at "
                  "line 12 writes it already: one axis per actuator)");
}

TEST(Config, MoreAxesThanTheLoopRunsAreRefusedAtLoad) {
  // kMaxAxes (loop_core.hpp) is 8; a ninth axis used to pass load_config and stop nanoloopd
  // later, as if the loop could not start.
  std::string text = kGood.substr(0, kGood.find("  - name: x"));
  const std::string axis = kGood.substr(kGood.find("  - name: x"));
  for (int i = 0; i < 9; ++i)
    text += replace(replace(axis, "name: x", "name: a" + std::to_string(i)), "fsm.x.current",
                    "fsm.x.current" + std::to_string(i));
  const std::string m = error_of(text);
  EXPECT_CONTAINS(m, "test.yaml:10: axes: 9 axes are not allowed (at most 8 per daemon)");
}

std::string backend_error_of(const std::string& text) {
  const Config c = load_config_text(text, "test.yaml");
  const auto backend = hal::BackendRegistry::with_builtin_backends().create(
      c.backend_type, c.backend_options, {c.period_s()});
  try {
    (void)check_backend(c, *backend);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}

std::string backend_option_error_of(const std::string& text) {
  const Config c = load_config_text(text, "test.yaml");
  try {
    try {
      (void)hal::BackendRegistry::with_builtin_backends().create(c.backend_type, c.backend_options,
                                                                 {c.period_s()});
    } catch (const hal::OptionError& e) {
      rethrow_option_error(c, e);
    }
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(Config, ABackendOptionErrorIsAtItsLineAndListsTheAllowedKeys) {
  EXPECT_EQ(backend_option_error_of(
                replace(kGood, "      - kind: fsm\n", "      - kind: fsm\n        omega: 130\n")),
            "test.yaml:9: backend.options.plants[0].omega: unknown option \"omega\" (allowed here: "
            "current-limit-a, "
            "delay-s, gain, kind, mass-factor, name, sensor, w0-rad-s, zeta)");
  // A config written before the keys became kebab-case: told the new name, at the line.
  EXPECT_EQ(backend_option_error_of(replace(kGood, "      - kind: fsm\n",
                                            "      - kind: fsm\n        delay_s: 1.0e-4\n")),
            "test.yaml:9: backend.options.plants[0].delay_s: \"delay_s\" is not allowed (it was "
            "renamed \"delay-s\": keys are "
            "kebab-case like the rest of the configuration)");
}

TEST(Config, AnOptionCheckedAsAWholeIsReportedAtItsFirstLine) {
  // The piezo plant's first mode, a [sigma2, a1, w2] list, given two numbers.
  std::ifstream f(std::string(NANOLOOP_CONFIG_DIR) + "/piezo-pi2d.yaml");
  std::stringstream piezo;
  piezo << f.rdbuf();
  const std::string text = replace(piezo.str(), "- [51.2, 99, 2.025e7]",
                                   "- [51.2, 99]");  // the plant's, first in the file
  const std::string before = text.substr(0, text.find("- [51.2, 99]"));
  const auto line = std::count(before.begin(), before.end(), '\n') + 1;
  EXPECT_CONTAINS(
      backend_option_error_of(text),
      fmt::format("test.yaml:{}: backend.options.plants[0].modes[0]: is not allowed (a mode is "
                  "[sigma2, a1, w2]: sigma2 in m/V",
                  line));
}

TEST(Config, ChannelsTheBackendDoesNotHaveAreConfigErrorsAtTheirLine) {
  // The simulated FSM has fsm.{x,y}.angle in, fsm.{x,y}.current out (sim_backend.hpp).
  EXPECT_EQ(backend_error_of(replace(kGood, "sensor: fsm.x.angle", "sensor: fsm.x.angel")),
            "test.yaml:11: axes[0].sensor: 'fsm.x.angel' is not allowed (an input channel of the "
            "sim backend: fsm.x.angle, fsm.y.angle)");
  EXPECT_EQ(backend_error_of(replace(kGood, "actuator: fsm.x.current", "actuator: fsm.x.angle")),
            "test.yaml:12: axes[0].actuator: 'fsm.x.angle' is not allowed (an output channel of "
            "the sim backend: fsm.x.current, fsm.y.current)");
  EXPECT_EQ(backend_error_of(kGood), "(no error)");
}

TEST(Config, FollowingErrorAndOutputLimitsAreRequiredAndCannotBeSwitchedOff) {
  EXPECT_CONTAINS(error_of(test::fsm_test_config({.following_error = ""})),
                  "test.yaml:21: axes[0].limits: missing required key 'following-error'");
  EXPECT_CONTAINS(error_of(replace(kGood, "      output: [-2, 2]\n", "")),
                  "test.yaml:21: axes[0].limits: missing required key 'output'");
  // 0 used to mean "off"; the width of [-0.02, 0.02] is the most that can mean anything.
  EXPECT_CONTAINS(
      error_of(test::fsm_test_config({.following_error = "0"})),
      "test.yaml:23: axes[0].limits.following-error: 0 is not allowed (0 < following-error <= "
      "0.04, the width of limits.reference; it cannot be switched off)");
  EXPECT_CONTAINS(
      error_of(test::fsm_test_config({.following_error = "0.05"})),
      "axes[0].limits.following-error: 0.05 is not allowed (0 < following-error <= 0.04");
}

TEST(Config, LimitsBeyondAnyLabSetupAreRefusedWithTheBound) {
  EXPECT_CONTAINS(error_of(test::fsm_test_config({.output = "[-1e308, 1e308]"})),
                  "test.yaml:22: axes[0].limits.output: [-1e+308, 1e+308] is not allowed (min < "
                  "max, both within +-1e+06)");
  EXPECT_CONTAINS(error_of(replace(kGood, "reference: [-0.02, 0.02]", "reference: [-1e308, 0.02]")),
                  "test.yaml:21: axes[0].limits.reference: [-1e+308, 0.02] is not allowed (min < "
                  "max, both within +-1e+06)");
  // 100 rad/s slew on the mirror is fine; one that crosses the 0.04 rad range in one 20 us cycle
  // (2000 rad/s) limits nothing.
  EXPECT_CONTAINS(error_of(test::fsm_test_config({.limits = "      slew: 1e308\n"})),
                  "axes[0].limits.slew: 1e+308 is not allowed (> 0, at most 2000: the width of "
                  "limits.reference per cycle");
  EXPECT_NO_THROW(
      (void)load_config_text(test::fsm_test_config({.limits = "      slew: 100\n"}), "test.yaml"));
  EXPECT_CONTAINS(error_of(test::fsm_test_config({.limits = "      saturation-time: 1e9\n"})),
                  "axes[0].limits.saturation-time: '1e9' is not allowed (0 .. 60)");
  // 0.1 s of cycles at 50 kHz.
  EXPECT_CONTAINS(error_of(test::fsm_test_config({.limits = "      stale-cycles: 1000000\n"})),
                  "axes[0].limits.stale-cycles: '1000000' is not allowed (0 .. 5000)");
}

TEST(Config, ReferenceWiderThanTheSimulatedPlantReachesIsAWarning) {
  const auto warnings_of = [](const std::string& text) {
    const Config c = load_config_text(text, "test.yaml");
    const auto b = hal::BackendRegistry::with_builtin_backends().create(
        c.backend_type, c.backend_options, {c.period_s()});
    return check_backend(c, *b);
  };
  EXPECT_TRUE(warnings_of(kGood).empty());
  // The simulated mirror's sensor is the OIM101's +-26.2 mrad (hal/fsm.hpp).
  const auto w = warnings_of(replace(kGood, "reference: [-0.02, 0.02]", "reference: [-0.2, 0.2]"));
  ASSERT_EQ(w.size(), 1u);
  EXPECT_EQ(
      w[0],
      "test.yaml:21: axes[0].limits.reference: [-0.2, 0.2] is wider than fsm.x.angle can reach "
      "([-0.0262, 0.0262] rad in the simulated plant): set-points outside that cannot be followed");
  // The piezo stage: its 20 um stroke about the bias point, not the probe's +-50 um (paper 002
  // section 4, hal/piezo_stage.hpp).
  std::ifstream f(std::string(NANOLOOP_CONFIG_DIR) + "/piezo-pi2d.yaml");
  std::stringstream piezo;
  piezo << f.rdbuf();
  EXPECT_TRUE(warnings_of(piezo.str()).empty());
  const auto p = warnings_of(
      replace(piezo.str(), "reference: [-10.0e-6, 10.0e-6]", "reference: [-20.0e-6, 20.0e-6]"));
  ASSERT_EQ(p.size(), 1u);
  EXPECT_CONTAINS(p[0],
                  "axes[0].limits.reference: [-2e-05, 2e-05] is wider than stage.x.position can "
                  "reach ([-1e-05, 1e-05] m in the simulated plant)");
}

TEST(Config, TheDefaultSpinFitsTheRateAndAHybridWaitWithoutSpinIsASleep) {
  // 100 kHz: a 10 us period, shorter than the 20 us default spin (the timer refuses a spin
  // longer than its period, on the RT thread: the config has to get it right).
  const Config fast =
      load_config_text(replace(kGood, "  rate-hz: 50000", "  rate-hz: 100000"), "test.yaml");
  EXPECT_EQ(fast.realtime.wait, rt::WaitMode::kHybrid);
  EXPECT_DOUBLE_EQ(fast.realtime.spin_us, 10.0);
  const Config none = load_config_text(
      test::fsm_test_config({.realtime = "    wait: hybrid\n    spin-us: 0\n"}), "test.yaml");
  EXPECT_EQ(none.realtime.wait, rt::WaitMode::kSleep);
}

TEST(Config, MissingFileIsNamed) {
  try {
    (void)load_config("/nonexistent/nanoloop.yaml");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_CONTAINS(std::string(e.what()), "/nonexistent/nanoloop.yaml: cannot open");
  }
}

std::string file_error_of(const std::string& path) {
  try {
    (void)load_config(path);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(ConfigReader, AFifoOrADirectorySaysWhatItIsInsteadOfBlocking) {
  // Opening a FIFO for reading blocks until a writer comes; the reader must not wait.
  const std::string fifo = ::testing::TempDir() + "nanoloop_config.fifo";
  ::unlink(fifo.c_str());
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  EXPECT_EQ(file_error_of(fifo),
            fifo + ": is a FIFO (named pipe), not allowed (a configuration is a regular file)");
  ::unlink(fifo.c_str());
  const std::string dir = ::testing::TempDir();
  EXPECT_EQ(file_error_of(dir),
            dir + ": is a directory, not allowed (a configuration is a regular file)");
  EXPECT_EQ(file_error_of("/dev/zero"),
            "/dev/zero: is a character device, not allowed (a configuration is a regular file)");
}

TEST(ConfigReader, AFileOverOneMebibyteIsRefusedBeforeParsing) {
  const std::string path =
      ::testing::TempDir() + "nanoloop_big_" + std::to_string(getpid()) + ".yaml";
  std::ofstream(path) << kGood << "# " << std::string(std::size_t{3} << 19, 'x')
                      << "\n";  // 1.5 MiB comment
  EXPECT_CONTAINS(file_error_of(path),
                  path + ": 1.5 MiB is not allowed (a configuration of at most 1 MiB)");
  EXPECT_CONTAINS(error_of(std::string((std::size_t{1} << 20) + 1, '#')),
                  "test.yaml: 1048577 bytes is not allowed (a configuration of at most 1 MiB)");
}

TEST(ConfigReader, AnAliasExpandingBeyondTheNodeBoundIsRefused) {
  // Each level is 10 aliases of the one before: level 5 is 10^5 nodes, two of them 2 10^5, over
  // the 100000 any walk of the tree may visit. (A "billion laughs" of nine levels is 300 bytes;
  // flattened as backend options it was 10^9 keys.)
  std::string bomb = "    l0: &l0 [x, x, x, x, x, x, x, x, x, x]\n";
  for (int i = 1; i <= 5; ++i) {
    const std::string prev = "*l" + std::to_string(i - 1);
    bomb += fmt::format("    l{}: &l{} [{}]\n", i, i,
                        fmt::join(std::vector<std::string>(10, prev), ", "));
  }
  bomb += "    l6: [*l5, *l5]\n";
  const std::string m = error_of(replace(kGood, "    plants:\n", bomb + "    plants:\n"));
  EXPECT_CONTAINS(m, "more than 100000 nodes, aliases expanded, are not allowed");
  EXPECT_CONTAINS(m, "test.yaml:");
}

TEST(ConfigReader, NestingKeysAndValuesAreBounded) {
  const std::string deep = std::string(40, '[') + std::string(40, ']');
  EXPECT_CONTAINS(
      error_of(replace(kGood, "    plants:\n", "    deep: " + deep + "\n    plants:\n")),
      "backend.options.deep[0][0][0]");
  EXPECT_CONTAINS(
      error_of(replace(kGood, "    plants:\n", "    deep: " + deep + "\n    plants:\n")),
      "nesting deeper than 32 levels is not allowed");
  const std::string key(100, 'k');
  EXPECT_CONTAINS(error_of(kGood + key + ": 1\n"),
                  "test.yaml:25: a key of 100 characters is not allowed (at most 64)");
  EXPECT_CONTAINS(
      error_of(replace(kGood, "sensor: fsm.x.angle", "sensor: " + std::string(5000, 's'))),
      "test.yaml:11: axes[0].sensor: a value of 5000 characters is not allowed (at most 4096)");
}

TEST(ConfigReader, NamesAreRequiredShortAndPlain) {
  EXPECT_CONTAINS(error_of(test::fsm_test_config({.name = ""})),
                  "test.yaml:1: missing required key 'name'");
  EXPECT_CONTAINS(
      error_of(test::fsm_test_config({.name = "fsm demo"})),
      "test.yaml:1: name: 'fsm demo' is not allowed (1 to 64 characters of A-Z a-z 0-9 _ - .)");
  EXPECT_CONTAINS(error_of(test::fsm_test_config({.name = std::string(100, 'n')})),
                  "test.yaml:1: name: 'nnnnnnnnnnnnnnnn... (100 characters)' is not allowed (1 to "
                  "64 characters of A-Z a-z 0-9 _ - .)");
  EXPECT_CONTAINS(error_of(test::fsm_test_config({.name = std::string(100000, 'n')})),
                  "test.yaml:1: name: a value of 100000 characters is not allowed (at most 4096)");
  EXPECT_EQ(load_config_text(test::fsm_test_config({.name = "lab-2.fsm_A"}), "test.yaml").name,
            "lab-2.fsm_A");
  EXPECT_CONTAINS(
      error_of(replace(kGood, "  - name: x", "  - name: x:1")),
      "test.yaml:10: axes[0].name: 'x:1' is not allowed (1 to 64 characters of A-Z a-z 0-9 _ - .)");
  EXPECT_CONTAINS(error_of(replace(kGood, "  - name: x", "  - name: all")),
                  "test.yaml:10: axes[0].name: 'all' is not allowed (it means every axis in "
                  "commands: `arm all`)");
}

TEST(ConfigReader, ADuplicateKeyIsRefusedNotSilentlyDropped) {
  // yaml-cpp keeps both; a lookup finds the first, so 'alpha: 4' would be ignored.
  EXPECT_CONTAINS(error_of(replace(kGood, "      alpha: 3\n", "      alpha: 3\n      alpha: 4\n")),
                  "test.yaml:20: axes[0].controller.alpha: 'alpha' is not allowed twice in one map "
                  "(also at line 19)");
}

TEST(ConfigReader, OneDocumentPlainKeysAndYamlErrorsWithFileAndLine) {
  EXPECT_CONTAINS(error_of(kGood + "---\nname: other\n"),
                  "test.yaml:26: a second YAML document is not allowed (one configuration per "
                  "text; no '---' after the first)");
  // A list as a key made yaml-cpp's own "bad conversion" escape without file or line.
  EXPECT_CONTAINS(error_of(kGood + "? [a, b]\n: 1\n"),
                  "test.yaml:25: a key is a plain name, not a list or a map");
  EXPECT_CONTAINS(error_of(replace(kGood, "  rate-hz: 50000", "  rate-hz: \"\\q\"")),
                  "test.yaml:3: YAML syntax error: ");
}

TEST(Config, ShippedConfigsLoad) {
  for (const char* f : {"fsm-pid-alpha.yaml", "piezo-pi2d.yaml", "piezo-pvpf.yaml",
                        "mass-damping-injection.yaml"}) {
    EXPECT_NO_THROW((void)load_config(std::string(NANOLOOP_CONFIG_DIR) + "/" + f)) << f;
  }
}

}  // namespace
}  // namespace nanoloop::daemon

namespace nanoloop::daemon {
namespace {

// A controller alone, as `nanoloop select` sends it: the config reader's keys and messages.
std::string controller_error_of(const std::string& yaml) {
  try {
    (void)read_controller_text(yaml, "select x");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(accepted)";
}

TEST(ControllerText, AMissingKeyHintsOnlyAtKeysSpelledLikeIt) {
  // 'delay' is a pvpf key not read yet when 'modes' is found missing: no hint.
  EXPECT_EQ(controller_error_of("method: pvpf\ndelay: 1e-4\n"),
            "select x:1: missing required key 'modes'");
  // 'mdoes' is the typo the hint is for.
  EXPECT_EQ(controller_error_of("method: pvpf\nmdoes: [[51.2, 99, 2.025e7]]\n"),
            "select x:1: missing required key 'modes' (not recognised here: 'mdoes' at line 2)");
}

TEST(ControllerText, IsValidatedAndDesignedLikeAConfigsController) {
  const ControllerSpec s = read_controller_text(
      "method: damping-injection\nmass: 1.5\nzeta: 1\nA: 15\nvmax: 2\nemax: 0.1\n", "select x");
  EXPECT_EQ(s.method(), "damping-injection");
  EXPECT_CONTAINS(controller_error_of(
                      "method: damping-injection\nmass: -1\nzeta: 1\nA: 15\nvmax: 2\nemax: 0.1\n"),
                  "select x:2: mass");
  EXPECT_CONTAINS(controller_error_of("method: pid-alpha\n"),
                  "select x:1: missing required key 'plant-gain'");
  EXPECT_CONTAINS(controller_error_of("[1, 2]"), "a controller is a mapping");
}

}  // namespace
}  // namespace nanoloop::daemon
