// One axis lookup (Config::find_axis): the request handler, the --run script and
// `nanoloop select --from-config` find an axis by name the same way, and the last reads the other
// config with the same strict loader as nanoloopd.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <string>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/script.hpp"

namespace nanoloop::daemon {
namespace {

const Config& fsm() {
  static const Config c = load_config(NANOLOOP_CONFIG_DIR "/fsm-pid-alpha.yaml");
  return c;
}

TEST(AxisLookup, TheScriptNamesTheAxesItHas) {
  try {
    (void)parse_script("setpoint z 0", fsm());
    ADD_FAILURE() << "axis z accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()), "--run action 1 'setpoint z 0': no axis 'z' (axes: x, y)");
  }
}

// The --run script reads numbers in the grammar of the config file and tune (hal/parse.hpp):
// a leading '+' was refused there alone.
TEST(AxisLookup, TheScriptTakesASignedNumber) {
  const std::vector<ScriptAction> a = parse_script("setpoint x +1e-4; wait +0.5", fsm());
  ASSERT_EQ(a.size(), 2U);
  EXPECT_EQ(a[0].value, 1e-4);
  EXPECT_EQ(a[1].value, 0.5);
}

// The controller an axis of another config has, read by the loader: a file nanoloopd would
// refuse (here without its loop section) is refused, before anything is sent.
TEST(AxisLookup, SelectFromConfigReadsTheFileWithTheLoader) {
  std::ifstream in(NANOLOOP_CONFIG_DIR "/fsm-pid-alpha.yaml");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto at = text.find("\nloop:");
  ASSERT_NE(at, std::string::npos);
  text.replace(at + 1, 5, "loopp:");  // a typo
  const std::string path =
      ::testing::TempDir() + "nanoloop_axis_lookup_" + std::to_string(getpid()) + ".yaml";
  std::ofstream(path) << text;
  const std::string log = path + ".out";
  const int status = std::system((std::string(NANOLOOP_BIN) + " select x --from-config " + path +
                                  " --domain 229 --timeout 0.2 >" + log + " 2>&1")
                                     .c_str());
  std::ifstream got(log);
  const std::string out((std::istreambuf_iterator<char>(got)), std::istreambuf_iterator<char>());
  EXPECT_EQ(WEXITSTATUS(status), 2) << out;
  EXPECT_NE(out.find("--from-config " + path + ":"), std::string::npos) << out;
  EXPECT_NE(out.find("missing required key 'loop'"), std::string::npos) << out;
}

}  // namespace
}  // namespace nanoloop::daemon
