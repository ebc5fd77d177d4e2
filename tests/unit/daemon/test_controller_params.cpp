// The parameter table (controller_params.hpp) is the one source of every controller key: the
// config reader, tune's key list and the design command's flags are made from it, with one
// grammar for flags (true or false).
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <set>
#include <string>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/controller_params.hpp"
#include "nanoloop/daemon/design_command.hpp"

namespace nanoloop::daemon {
namespace {

TEST(ControllerParams, TuneKeysAreTheConfigKeysOfEachMethod) {
  for (const char* m : {"pid-alpha", "pi2d", "damping-injection", "ppf", "pvpf"}) {
    const std::vector<std::string> k = tune_keys(m);
    EXPECT_FALSE(k.empty()) << m;
    EXPECT_EQ(k.back(), "prewarp-hz") << m;
  }
  EXPECT_TRUE(tune_keys("lqr").empty());
  const std::vector<std::string> ppf = tune_keys("ppf");
  EXPECT_EQ(std::count(ppf.begin(), ppf.end(), "cd-n1"), 0);  // PPF's Cd has no s term
}

// The required keys of each method with the papers' values (README "nanoloop design" examples).
std::string required_yaml(std::string_view method) {
  const std::string modes = "modes: [[1.024e7, 99, 2.025e7]]\n";
  if (method == "pid-alpha")
    return "plant-gain: 12.45\nplant-w0: 130.1\nplant-zeta: 0.06\nfc-hz: 400\nalpha: 3\n";
  if (method == "pi2d") return modes;
  if (method == "damping-injection") return "mass: 1.5\nzeta: 1\nA: 15\nvmax: 2\nemax: 0.1\n";
  if (method == "ppf")
    return modes + "ct-gain: 973.2\ncd-n0: 3.689e7\ncd-d1: 1.062e4\ncd-d0: 3.977e7\n";
  return modes + "ct-gain: 1771\ncd-n1: -9450\ncd-n0: 7.123e7\ncd-d1: 1.298e4\ncd-d0: 9.687e7\n";
}

// The config reader names the keys it allows when it meets one it does not: they are the table's.
TEST(ControllerParams, TheConfigFileTakesExactlyTheTableKeys) {
  for (const ControllerMethod& m : controller_methods()) {
    std::string allowed = "method";
    std::set<std::string> keys{"method"};
    for (const ControllerParam& p : common_params()) keys.emplace(p.key);
    for (const ControllerParam& p : m.params) keys.emplace(p.key);
    allowed = fmt::format("{}", fmt::join(keys, ", "));
    const std::string yaml =
        "method: " + std::string(m.name) + "\n" + required_yaml(m.name) + "kp: 1\n";
    try {
      (void)read_controller_text(yaml, "t.yaml");
      ADD_FAILURE() << m.name << ": kp accepted";
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("unknown key 'kp' (allowed here: " + allowed + ")"),
                std::string::npos)
          << e.what();
    }
    EXPECT_NO_THROW((void)read_controller_text(
        "method: " + std::string(m.name) + "\n" + required_yaml(m.name), "t.yaml"))
        << m.name;
  }
}

// Each row with a design flag is a flag of `nanoloop design METHOD`, required when the config
// requires the key. The plant's flags are the ones --from-model replaces (it excludes them): those
// are checked in the callback instead, "--plant-w0 is required (or --from-model MODEL.json)"
// (DesignCli.FromModel*).
TEST(ControllerParams, DesignFlagsAreTheTableRows) {
  CLI::App app;
  add_design_command(app);
  CLI::App* design = app.get_subcommand("design");
  for (const ControllerMethod& m : controller_methods()) {
    CLI::App* sub = design->get_subcommand(std::string(m.name));
    const CLI::Option* from_model = sub->get_option("--from-model");
    for (const ControllerParam& p : m.params) {
      ASSERT_FALSE(p.flag.empty()) << m.name << " " << p.key;
      CLI::Option* o = sub->get_option("--" + std::string(p.flag));
      const bool plant = from_model->get_excludes().count(o) > 0;
      EXPECT_EQ(o->get_required(), p.required && !plant) << m.name << " --" << p.flag;
      EXPECT_NE(o->get_description().find(p.help), std::string::npos) << m.name << " --" << p.flag;
    }
  }
}

// Flags are true or false in the config file, as in tune (test_request_handler) and in backend
// options (hal test_parse): 1, yes and on are refused everywhere.
TEST(ControllerParams, AFlagIsTrueOrFalse) {
  const std::string pi2d = "method: pi2d\n" + required_yaml("pi2d");
  EXPECT_TRUE(std::get<controllers::Pi2dSpec>(
                  read_controller_text(pi2d + "ignore-delay: true\n", "t.yaml").spec)
                  .ignore_delay);
  for (const char* v : {"1", "yes", "on"}) {
    try {
      (void)read_controller_text(pi2d + "ignore-delay: " + v + "\n", "t.yaml");
      ADD_FAILURE() << v << " accepted";
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("ignore-delay: '") + v +
                                           "' is not allowed (true or false)"),
                std::string::npos)
          << e.what();
    }
  }
}

// A constraint of the table holds in the config file as in tune: a zero crossover is refused.
TEST(ControllerParams, ConstraintsComeFromTheTable) {
  for (const ControllerMethod& m : controller_methods())
    for (const ControllerParam& p : m.params) {
      if (p.kind != ParamKind::kNumber || p.constraint != Constraint::kPositive || !p.required)
        continue;
      std::string yaml = "method: " + std::string(m.name) + "\n" + required_yaml(m.name);
      const std::string key = std::string(p.key) + ": ";
      const auto at = yaml.find(key);
      ASSERT_NE(at, std::string::npos) << p.key;
      yaml.replace(at, yaml.find('\n', at) - at, key + "0");
      try {
        (void)read_controller_text(yaml, "t.yaml");
        ADD_FAILURE() << m.name << " " << p.key << ": 0 accepted";
      } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find(std::string(p.key) + ": '0' is not allowed (> 0)"),
                  std::string::npos)
            << e.what();
      }
    }
}

}  // namespace
}  // namespace nanoloop::daemon
