// The AxisInfo sample (daemon/dds axis_info.hpp) of what an axis runs: built from a config the
// way nanoloopd builds it, written into the IDL's sample and read back whole; its parameters are
// the YAML's numbers under the YAML's keys (read here with yaml-cpp, not through the loader).
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <map>
#include <string>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/dds/axis_info.hpp"

namespace {

using namespace nanoloop::daemon;

ControllerInfo info_of(const Config& c, std::size_t i) {
  const AxisConfig& a = c.axes[i];
  return make_controller_info(a.controller, a.design, a.coefficients, a.filter_sections, c.rate_hz,
                              a.limits, a.following_error_max, a.saturation_max_s);
}

std::map<std::string, ParamValue> by_key(const ControllerInfo& i) {
  std::map<std::string, ParamValue> m;
  for (const ParamValue& p : i.parameters) m[p.key] = p;
  return m;
}

TEST(AxisInfo, PidAlphaAxisRoundTripsThroughTheSampleBitForBit) {
  const std::string file = std::string(NANOLOOP_CONFIG_DIR) + "/fsm-pid-alpha.yaml";
  const Config c = load_config(file);
  const ControllerInfo in = info_of(c, 0);
  const auto m = dds::make_axis_info(c.name, "x", 7, in);
  EXPECT_EQ(m->msg.revision, 7U);
  const ControllerInfo out = dds::from_axis_info(m->msg);
  EXPECT_EQ(out.method, "pid-alpha");
  ASSERT_EQ(out.parameters.size(), in.parameters.size());
  for (std::size_t k = 0; k < in.parameters.size(); ++k) {
    EXPECT_EQ(out.parameters[k].key, in.parameters[k].key);
    EXPECT_EQ(out.parameters[k].value, in.parameters[k].value);
    EXPECT_EQ(out.parameters[k].unit, in.parameters[k].unit);
  }
  EXPECT_EQ(out.coefficients.n, in.coefficients.n);
  EXPECT_EQ(out.coefficients.A, in.coefficients.A);
  EXPECT_EQ(out.coefficients.B, in.coefficients.B);
  EXPECT_EQ(out.coefficients.C, in.coefficients.C);
  EXPECT_EQ(out.coefficients.D, in.coefficients.D);
  EXPECT_EQ(out.coefficients.dt_s, 1.0 / 50000.0);
  EXPECT_EQ(out.plant.num(), in.plant.num());
  EXPECT_EQ(out.plant.den(), in.plant.den());
  EXPECT_EQ(out.plant.delay_s(), 1.0e-4);
  EXPECT_EQ(out.plant_kind, "second-order");
  // The YAML's keys and numbers, with the units of README's configuration section.
  const YAML::Node y = YAML::LoadFile(file)["axes"][0];
  const auto p = by_key(out);
  for (const char* key : {"plant-gain", "plant-w0", "plant-zeta", "delay", "fc-hz", "alpha"})
    EXPECT_EQ(p.at(key).value, y["controller"][key].as<double>()) << key;
  EXPECT_EQ(p.at("fc-hz").unit, "Hz");
  EXPECT_EQ(p.at("plant-w0").unit, "rad/s");
  EXPECT_EQ(p.at("delay").unit, "s");
  EXPECT_EQ(out.limits.ref_max, y["limits"]["reference"][1].as<double>());
  EXPECT_EQ(out.limits.slew_per_s, y["limits"]["slew"].as<double>());
  EXPECT_EQ(out.output.min, y["limits"]["output"][0].as<double>());
  EXPECT_EQ(out.following_error_max, y["limits"]["following-error"].as<double>());
  EXPECT_EQ(out.saturation_max_s, y["limits"]["saturation-time"].as<double>());
}

TEST(AxisInfo, Pi2dModesAreListedElementByElementWithTheirUnits) {
  const std::string file = std::string(NANOLOOP_CONFIG_DIR) + "/piezo-pi2d.yaml";
  const ControllerInfo out =
      dds::from_axis_info(dds::make_axis_info("piezo", "x", 1, info_of(load_config(file), 0))->msg);
  EXPECT_EQ(out.plant_kind, "modes");
  const YAML::Node modes = YAML::LoadFile(file)["axes"][0]["controller"]["modes"];
  const auto p = by_key(out);
  ASSERT_GT(modes.size(), 0U);
  for (std::size_t i = 0; i < modes.size(); ++i) {
    const std::string k = "modes[" + std::to_string(i) + "].";
    EXPECT_EQ(p.at(k + "sigma2").value, modes[i][0].as<double>());
    EXPECT_EQ(p.at(k + "a1").value, modes[i][1].as<double>());
    EXPECT_EQ(p.at(k + "w2").value, modes[i][2].as<double>());
    EXPECT_EQ(p.at(k + "a1").unit, "rad/s");
    EXPECT_EQ(p.at(k + "w2").unit, "rad^2/s^2");
  }
}

TEST(AxisInfo, SampleWhoseSizesDisagreeIsRefusedNamingThem) {
  const Config c = load_config(std::string(NANOLOOP_CONFIG_DIR) + "/fsm-pid-alpha.yaml");
  const auto m = dds::make_axis_info(c.name, "x", 1, info_of(c, 0));
  m->msg.order = static_cast<std::uint16_t>(m->msg.order + 1);
  try {
    (void)dds::from_axis_info(m->msg);
    FAIL() << "accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("order"), std::string::npos) << e.what();
  }
}

}  // namespace
