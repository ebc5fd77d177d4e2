// The configuration file: one test per kind of mistake, each checking that the message says
// where (file:line), which key, the value and what is allowed.
#include "nanoloop/daemon/config.hpp"

#include <gtest/gtest.h>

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
  EXPECT_CONTAINS(m, "test.yaml:14: axes[0].controller: missing required key 'alpha' (not recognised here: 'alpah' at line 19)");
  // A typo of an optional key: reported as unknown, with the keys that are allowed.
  const std::string n = error_of(replace(kGood, "      alpha: 3", "      alpha: 3\n      i-taming-hzz: 1"));
  EXPECT_CONTAINS(n, "test.yaml:20: axes[0].controller.i-taming-hzz: unknown key 'i-taming-hzz' (allowed here:");
  EXPECT_CONTAINS(n, "i-taming-hz");
}

TEST(Config, UnknownTopLevelKeyIsRejected) {
  const std::string m = error_of(kGood + "extra: 1\n");
  EXPECT_CONTAINS(m, "test.yaml:24: extra: unknown key 'extra' (allowed here:");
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
  EXPECT_CONTAINS(m, "axes[0].controller.method: 'lqr' is not allowed (one of: pid-alpha, pi2d, damping-injection, ppf, pvpf)");
}

TEST(Config, ImpossibleDesignIsReportedAtTheController) {
  const std::string m = error_of(replace(kGood, "alpha: 3", "alpha: 0.8"));
  EXPECT_CONTAINS(m, "test.yaml:14: axes[0].controller: pid-alpha design: alpha must be > 1 (got 0.8");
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

TEST(Config, TheDefaultSpinFitsTheRateAndAHybridWaitWithoutSpinIsASleep) {
  // 100 kHz: a 10 us period, shorter than the 20 us default spin (the timer refuses a spin
  // longer than its period, on the RT thread: the config has to get it right).
  const Config fast = load_config_text(replace(kGood, "  rate-hz: 50000", "  rate-hz: 100000"), "test.yaml");
  EXPECT_EQ(fast.realtime.wait, rt::WaitMode::hybrid);
  EXPECT_DOUBLE_EQ(fast.realtime.spin_us, 10.0);
  const Config none = load_config_text(test::fsm_test_config({.realtime = "    wait: hybrid\n    spin-us: 0\n"}), "test.yaml");
  EXPECT_EQ(none.realtime.wait, rt::WaitMode::sleep);
}

TEST(Config, MissingFileIsNamed) {
  try {
    (void)load_config("/nonexistent/nanoloop.yaml");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_CONTAINS(std::string(e.what()), "/nonexistent/nanoloop.yaml: cannot open");
  }
}

TEST(Config, ShippedConfigsLoad) {
  for (const char* f : {"fsm-pid-alpha.yaml", "piezo-pi2d.yaml", "piezo-pvpf.yaml", "mass-damping-injection.yaml"}) {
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
  EXPECT_EQ(controller_error_of("method: pvpf\ndelay: 1e-4\n"), "select x:1: missing required key 'modes'");
  // 'mdoes' is the typo the hint is for.
  EXPECT_EQ(controller_error_of("method: pvpf\nmdoes: [[51.2, 99, 2.025e7]]\n"),
            "select x:1: missing required key 'modes' (not recognised here: 'mdoes' at line 2)");
}

TEST(ControllerText, IsValidatedAndDesignedLikeAConfigsController) {
  const ControllerSpec s =
      read_controller_text("method: damping-injection\nmass: 1.5\nzeta: 1\nA: 15\nvmax: 2\nemax: 0.1\n", "select x");
  EXPECT_EQ(s.method(), "damping-injection");
  EXPECT_CONTAINS(controller_error_of("method: damping-injection\nmass: -1\nzeta: 1\nA: 15\nvmax: 2\nemax: 0.1\n"),
                  "select x:2: mass");
  EXPECT_CONTAINS(controller_error_of("method: pid-alpha\n"), "select x:1: missing required key 'plant-gain'");
  EXPECT_CONTAINS(controller_error_of("[1, 2]"), "a controller is a mapping");
}

}  // namespace
}  // namespace nanoloop::daemon
