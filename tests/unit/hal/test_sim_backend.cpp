// The backend contract as the RT loop and the config loader see it: channels, registry, options
// (with errors that name the key), errors on the cycle path as status, determinism.

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <sstream>
#include <vector>

#include "nanoloop/hal/registry.hpp"
#include "nanoloop/hal/sim_backend.hpp"

namespace nanoloop::hal {
namespace {

Options all_plants() {
  return {
      {"seed", "11"},
      {"plants[0].kind", "fsm"},
      {"plants[1].kind", "piezo-xy"},
      {"plants[1].sensor.noise-density", "20e-6"},
      {"plants[2].kind", "link"},
      {"plants[3].kind", "mass"},
      {"plants[3].name", "cart"},
  };
}

std::string option_error(const Options& o, std::string* key = nullptr) {
  try {
    (void)BackendRegistry::with_builtin_backends().create("sim", o, {1e-4});
  } catch (const OptionError& e) {
    if (key != nullptr) *key = e.key();
    return e.what();
  }
  return "no error";
}

TEST(SimBackend, RegistryCreatesTheSimBackendByNameWithItsChannels) {
  const BackendRegistry r = BackendRegistry::with_builtin_backends();
  EXPECT_TRUE(r.contains("sim"));
  const auto b = r.create("sim", all_plants(), {1.0 / 30e3});
  EXPECT_EQ(b->kind(), "sim");
  EXPECT_DOUBLE_EQ(b->sample_period_s(), 1.0 / 30e3);
  std::vector<std::string> in, out;
  for (const ChannelInfo& c : b->inputs()) in.push_back(c.name);
  for (const ChannelInfo& c : b->outputs()) out.push_back(c.name);
  EXPECT_EQ(in, (std::vector<std::string>{"fsm.x.angle", "fsm.y.angle", "stage.x.position",
                                          "stage.y.position", "stage.x.stack_voltage",
                                          "stage.y.stack_voltage", "link.angle", "cart.position"}));
  EXPECT_EQ(out, (std::vector<std::string>{"fsm.x.current", "fsm.y.current", "stage.x.u",
                                           "stage.y.u", "link.torque", "cart.force"}));
  for (const ChannelInfo& c : b->inputs()) EXPECT_EQ(c.direction, Direction::kInput);
  for (const ChannelInfo& c : b->outputs()) EXPECT_EQ(c.direction, Direction::kOutput);
  // The capacitive sensor channel: raw volts, SI metres, 50 um per 10 V.
  const ChannelInfo& pos = b->inputs()[*find_channel(b->inputs(), "stage.x.position")];
  EXPECT_EQ(pos.unit, "m");
  EXPECT_DOUBLE_EQ(pos.scaling.to_si(10.0), 50e-6);
  EXPECT_DOUBLE_EQ(pos.range.max, 50e-6);
  const ChannelInfo& u = b->outputs()[*find_channel(b->outputs(), "stage.x.u")];
  EXPECT_EQ(u.unit, "V");
  EXPECT_EQ(u.range.min, -5.0);
  EXPECT_EQ(u.range.max, 5.0);
  EXPECT_EQ(b->outputs()[*find_channel(b->outputs(), "fsm.x.current")].unit, "A");
  EXPECT_EQ(b->outputs()[*find_channel(b->outputs(), "link.torque")].unit, "N m");
}

TEST(SimBackend, RegistryRejectsUnknownNamesDuplicatesAndBadPeriods) {
  BackendRegistry r = BackendRegistry::with_builtin_backends();
  try {
    (void)r.create("comedi", {}, {1e-4});
    FAIL() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("unknown backend \"comedi\" (known: sim)"),
              std::string::npos)
        << e.what();
  }
  EXPECT_THROW(r.add("sim", make_sim_backend), std::invalid_argument);
  EXPECT_THROW((void)r.create("sim", {}, {0.0}), std::invalid_argument);
  EXPECT_THROW((void)r.create("sim", {}, {std::numeric_limits<double>::quiet_NaN()}),
               std::invalid_argument);
  r.add("other", make_sim_backend);  // drivers/ registers its backends the same way
  EXPECT_EQ(r.names(), (std::vector<std::string>{"sim", "other"}));
}

TEST(SimBackend, OptionsFillTheSameConfigAsTheStructsWithThePapersDefaults) {
  const SimConfig c = sim_config_from_options(all_plants());
  EXPECT_EQ(c.seed, 11U);
  ASSERT_EQ(c.plants.size(), 4U);
  const auto& piezo = std::get<PiezoStageSpec>(c.plants[1].model);
  EXPECT_EQ(c.plants[1].name, "stage");
  EXPECT_EQ(piezo.tau_fix_s, 90e-6);
  EXPECT_EQ(piezo.modes.size(), 4U);
  EXPECT_EQ(piezo.sensor.noise_density, 20e-6);
  const auto& fsm = std::get<FsmSpec>(c.plants[0].model);
  EXPECT_EQ(fsm.axis.K, 12.45);
  EXPECT_EQ(fsm.axis.delay_s, 1e-4);
  EXPECT_EQ(std::get<RigidLinkSpec>(c.plants[2].model).J_kg_m2, 0.002);
  EXPECT_EQ(std::get<PointMassSpec>(c.plants[3].model).mass_kg, 1.5);

  const SimConfig d = sim_config_from_options({
      {"plants[0].kind", "piezo-xy"},
      {"plants[0].modes[0][0]", "51.2"},  // m/V: eq (15)'s 1.024e7 V/V over the sensor's 2e5 V/m
      {"plants[0].modes[0][1]", "99"},
      {"plants[0].modes[0][2]", "2.025e7"},
      {"plants[0].hysteresis.enabled", "true"},
      {"plants[0].creep.enabled", "true"},
      {"plants[0].creep.time-constant-s", "+2.5"},
      {"plants[1].kind", "fsm"},
      {"plants[1].mass-factor", "1.5"},
      {"faults[0].channel", "fsm.x.angle"},
      {"faults[0].kind", "noise-burst"},
      {"faults[0].t-start-s", "0.5"},
      {"faults[0].t-end-s", "0.6"},
      {"faults[0].parameter", "1e-6"},
      {"faults[1].kind", "slow-cycle"},
      {"faults[1].parameter", "5e-5"},
  });
  const auto& p = std::get<PiezoStageSpec>(d.plants[0].model);
  ASSERT_EQ(p.modes.size(), 1U);  // given modes replace eq (15)'s four
  // The model keeps eq (15)'s sensor-volt form: 51.2 m/V is its first mode, 1.024e7.
  EXPECT_DOUBLE_EQ(p.modes[0].sigma2, paper_002_eq15_modes()[0].sigma2);
  EXPECT_EQ(p.modes[0].a1, 99.0);
  EXPECT_EQ(p.modes[0].w2, 2.025e7);
  EXPECT_TRUE(p.hysteresis.enabled);
  EXPECT_TRUE(p.creep.enabled);
  EXPECT_EQ(p.creep.time_constant_s, 2.5);
  EXPECT_EQ(std::get<FsmSpec>(d.plants[1].model).axis.mass_factor, 1.5);
  ASSERT_EQ(d.faults.size(), 2U);
  EXPECT_EQ(d.faults[0].kind, FaultKind::kNoiseBurst);
  EXPECT_EQ(d.faults[0].t_end_s, 0.6);
  EXPECT_EQ(d.faults[1].kind, FaultKind::kSlowCycle);
  EXPECT_TRUE(std::isinf(d.faults[1].t_end_s));
}

TEST(SimBackend, NoiseBeyondTheConverterRangeIsRefusedWithTheBound) {
  // The mirror's ideal sensor spans 2 x 26.2 mrad (hal/fsm.hpp). Drawn over the widest band, half
  // of the fastest loop rate (100 kHz), one sample's sigma may not exceed that span.
  std::string key;
  const std::string m =
      option_error({{"plants[0].kind", "fsm"}, {"plants[0].sensor.noise-density", "1e300"}}, &key);
  EXPECT_EQ(key, "plants[0].sensor.noise-density");
  std::ostringstream bound;
  bound << 2 * 26.2e-3 / std::sqrt(1e5);
  EXPECT_NE(m.find("1e+300 is not allowed (0 .. " + bound.str() + " raw units/sqrt(Hz)"),
            std::string::npos)
      << m;
  EXPECT_EQ(option_error({{"plants[0].kind", "fsm"},
                          {"plants[0].sensor.noise-density",
                           std::to_string(0.99 * 2 * 26.2e-3 / std::sqrt(1e5))}}),
            "no error");
}

TEST(SimBackend, AnUnknownOptionListsTheKeysAllowedAtItsLevel) {
  // The FSM plant's keys (sim_backend.hpp), every plant's name and kind, and its sensor map.
  std::string key;
  std::string m = option_error({{"plants[0].kind", "fsm"}, {"plants[0].omega", "130"}}, &key);
  EXPECT_EQ(key, "plants[0].omega");
  EXPECT_EQ(m,
            "plants[0].omega: unknown option \"omega\" (allowed here: current-limit-a, delay-s, "
            "gain, kind, "
            "mass-factor, name, sensor, w0-rad-s, zeta)");
  m = option_error({{"plants[0].kind", "fsm"}, {"plants[0].sensor.bits", "16"}}, &key);
  EXPECT_EQ(m,
            "plants[0].sensor.bits: unknown option \"bits\" (allowed here: adc-bits, "
            "noise-density, raw-max, "
            "raw-min, raw-per-si)");
  m = option_error({{"sed", "1"}});
  EXPECT_EQ(m, "sed: unknown option \"sed\" (allowed here: faults, plants, seed)");
}

TEST(SimBackend, OldSnakeCaseKeysAndValuesAreRefusedWithTheirNewNames) {
  // Keys and word values are kebab-case like the rest of a config (options.hpp).
  std::string key;
  std::string m = option_error({{"plants[0].kind", "fsm"}, {"plants[0].w0_rad_s", "130.1"}}, &key);
  EXPECT_EQ(key, "plants[0].w0_rad_s");
  EXPECT_EQ(m,
            "plants[0].w0_rad_s: \"w0_rad_s\" is not allowed (it was renamed \"w0-rad-s\": keys "
            "are kebab-case like "
            "the rest of the configuration)");
  EXPECT_NE(option_error({{"plants[0].kind", "fsm"}, {"plants[0].sensor.noise_density", "0"}})
                .find("\"noise_density\" is not allowed (it was renamed \"noise-density\""),
            std::string::npos);
  // Paper symbols that were keys: the FSM's K, the link's J.
  EXPECT_EQ(option_error({{"plants[0].kind", "fsm"}, {"plants[0].K", "12.45"}}),
            "plants[0].K: \"K\" is not allowed (it was renamed \"gain\")");
  EXPECT_EQ(option_error({{"plants[0].kind", "link"}, {"plants[0].J_kg_m2", "0.002"}}),
            "plants[0].J_kg_m2: \"J_kg_m2\" is not allowed (it was renamed \"inertia-kg-m2\")");
  EXPECT_EQ(option_error({{"plants[0].kind", "piezo_xy"}}),
            "plants[0].kind: \"piezo_xy\" is not allowed (it was renamed \"piezo-xy\"; one of: "
            "fsm, piezo-xy, link, mass)");
  EXPECT_NE(option_error({{"faults[0].kind", "slow_cycle"}}).find("it was renamed \"slow-cycle\""),
            std::string::npos);
  // The new spellings are what the papers' defaults are read from.
  const SimConfig c = sim_config_from_options({{"plants[0].kind", "fsm"},
                                               {"plants[0].gain", "12.45"},
                                               {"plants[0].w0-rad-s", "130.1"},
                                               {"plants[1].kind", "link"},
                                               {"plants[1].inertia-kg-m2", "0.004"}});
  EXPECT_EQ(std::get<FsmSpec>(c.plants[0].model).axis.K, 12.45);
  EXPECT_EQ(std::get<FsmSpec>(c.plants[0].model).axis.w0_rad_s, 130.1);
  EXPECT_EQ(std::get<RigidLinkSpec>(c.plants[1].model).J_kg_m2, 0.004);
}

TEST(SimBackend, PiezoModesAreInMetresPerVoltAsUnderTheController) {
  // The old form, eq (15)'s sensor volts per volt in a map per mode, is refused with the unit.
  std::string key;
  std::string m = option_error({{"plants[0].kind", "piezo-xy"},
                                {"plants[0].modes[0].sigma2", "1.024e7"},
                                {"plants[0].modes[0].a1", "99"},
                                {"plants[0].modes[0].w2", "2.025e7"}},
                               &key);
  EXPECT_EQ(key, "plants[0].modes[0]");
  EXPECT_NE(m.find("a mode is [sigma2, a1, w2] as under the controller, sigma2 in m/V: eq (15)'s "
                   "sigma^2 times 5e-6 m/V"),
            std::string::npos)
      << m;
  m = option_error({{"plants[0].kind", "piezo-xy"}, {"plants[0].model_output_v_per_m", "2e5"}},
                   &key);
  EXPECT_EQ(key, "plants[0].model_output_v_per_m");
  EXPECT_NE(m.find("removed: modes are in m/V"), std::string::npos) << m;
  // Eq (15)'s four modes given in m/V (the paper's sigma^2 times 5e-6 m/V) are eq (15)'s model.
  const SimConfig c = sim_config_from_options({{"plants[0].kind", "piezo-xy"},
                                               {"plants[0].modes[0][0]", "51.2"},
                                               {"plants[0].modes[0][1]", "99"},
                                               {"plants[0].modes[0][2]", "2.025e7"},
                                               {"plants[0].modes[1][0]", "0.05"},
                                               {"plants[0].modes[1][1]", "7.76"},
                                               {"plants[0].modes[1][2]", "6.026e7"},
                                               {"plants[0].modes[2][0]", "0.3125"},
                                               {"plants[0].modes[2][1]", "13.01"},
                                               {"plants[0].modes[2][2]", "6.61e7"},
                                               {"plants[0].modes[3][0]", "0.6125"},
                                               {"plants[0].modes[3][1]", "15.86"},
                                               {"plants[0].modes[3][2]", "9.83e7"}});
  const auto& given = std::get<PiezoStageSpec>(c.plants[0].model).modes;
  const auto paper = paper_002_eq15_modes();
  ASSERT_EQ(given.size(), paper.size());
  for (std::size_t i = 0; i < paper.size(); ++i)
    EXPECT_NEAR(given[i].sigma2, paper[i].sigma2, 1e-9 * paper[i].sigma2) << i;
}

TEST(SimBackend, OptionErrorsNameTheKey) {
  std::string key;
  std::string m =
      option_error({{"plants[0].kind", "piezo-xy"}, {"plants[0].tau_fixs", "1e-4"}}, &key);
  EXPECT_EQ(key, "plants[0].tau_fixs");
  EXPECT_NE(m.find("unknown option"), std::string::npos) << m;

  m = option_error({{"plants[0].kind", "piezo-xy"}, {"plants[0].tau-fix-s", "90 us"}}, &key);
  EXPECT_EQ(key, "plants[0].tau-fix-s");
  EXPECT_NE(m.find("\"90 us\" is not a finite number"), std::string::npos) << m;

  m = option_error({{"plants[0].kind", "laser"}}, &key);
  EXPECT_EQ(key, "plants[0].kind");
  EXPECT_NE(m.find("fsm, piezo-xy, link, mass"), std::string::npos) << m;

  m = option_error({{"plants[0].name", "x"}}, &key);
  EXPECT_EQ(key, "plants[0].kind");
  EXPECT_NE(m.find("missing"), std::string::npos) << m;

  m = option_error({{"plants[0].kind", "fsm"}, {"plants[0].zeta", "-0.1"}}, &key);
  EXPECT_EQ(key, "plants[0].zeta");

  m = option_error({{"plants[0].kind", "link"},
                    {"plants[0].coulomb-n-m", "0.01"},
                    {"plants[0].static-n-m", "0.005"}},
                   &key);
  EXPECT_EQ(key, "plants[0].static-n-m");  // a cross-field check, from SimBackend's validation

  m = option_error({{"plants[0].kind", "piezo-xy"}, {"plants[0].modes[0][0]", "51.2"}}, &key);
  EXPECT_EQ(key, "plants[0].modes[0]");
  EXPECT_NE(m.find("a mode is [sigma2, a1, w2]: sigma2 in m/V"), std::string::npos) << m;

  m = option_error({{"plants[0].kind", "mass"}, {"plants[1].kind", "mass"}}, &key);
  EXPECT_EQ(key, "plants[1].name");
  EXPECT_NE(m.find("already used"), std::string::npos) << m;

  m = option_error({{"plants[0].kind", "mass"}, {"plants[0].sensor.adc-bits", "40"}}, &key);
  EXPECT_EQ(key, "plants[0].sensor.adc-bits");

  m = option_error({{"faults[0].kind", "gremlin"}, {"faults[0].channel", "mass.position"}}, &key);
  EXPECT_EQ(key, "faults[0].kind");

  m = option_error({{"plants[0].kind", "piezo-xy"}, {"plants[0].hysteresis.enabled", "maybe"}},
                   &key);
  EXPECT_EQ(key, "plants[0].hysteresis.enabled");
}

TEST(SimBackend, CyclePathErrorsAreStatusNotExceptions) {
  SimBackend b({1, {{"mass", PointMassSpec{}}}, {}}, 1e-3);
  std::vector<Sample> in(1);
  std::vector<double> out(1, 0.0);
  EXPECT_EQ(b.read_inputs(in).error, BackendError::kNotOpen);
  EXPECT_EQ(b.write_outputs(out).error, BackendError::kNotOpen);
  b.open();
  EXPECT_THROW(b.open(), std::runtime_error);
  std::vector<Sample> wrong(2);
  EXPECT_EQ(b.read_inputs(wrong).error, BackendError::kSizeMismatch);
  EXPECT_EQ(b.write_outputs(std::vector<double>(3, 0.0)).error, BackendError::kSizeMismatch);
  EXPECT_EQ(b.cycle(), 0U);  // a rejected write does not advance the plant

  // A non-finite output is rejected and the previous value kept; an out-of-range one clamped.
  out[0] = 100.0;
  ASSERT_TRUE(b.write_outputs(out).ok());
  out[0] = std::numeric_limits<double>::quiet_NaN();
  const CycleStatus st = b.write_outputs(out);
  EXPECT_TRUE(st.ok());
  EXPECT_EQ(st.outputs_rejected, 1);
  out[0] = 5000.0;  // force limit 1000 N
  EXPECT_EQ(b.write_outputs(out).outputs_clamped, 1);
  ASSERT_TRUE(b.read_inputs(in).ok());
  // The plant saw 100 N, 100 N (NaN rejected: previous kept), 1000 N (clamped), one sample each,
  // from rest (m = 1.5 kg, T = 1 ms): the superposition of force steps of +100 N at 0, +0 at T
  // and +900 N at 2T, each giving F (t - t_i)^2 / (2 m).
  const double T = 1e-3;
  const auto step = [&](double t) { return t > 0 ? t * t / 3.0 : 0.0; };  // 1 N step, m = 1.5
  const double x = 100 * step(3 * T) + 0 * step(2 * T) + 900 * step(1 * T);
  EXPECT_NEAR(in[0].value, x, 1e-15);
  b.close();
  EXPECT_FALSE(b.is_open());
  EXPECT_EQ(b.read_inputs(in).error, BackendError::kNotOpen);
}

TEST(SimBackend, SameConfigAndSeedGiveIdenticalRunsAndReopeningRepeatsTheRun) {
  SimConfig cfg = sim_config_from_options(all_plants());
  SimBackend a(cfg, 1.0 / 30e3);
  SimBackend b(cfg, 1.0 / 30e3);
  cfg.seed = 12;
  SimBackend c(cfg, 1.0 / 30e3);
  const std::size_t pos = *find_channel(a.inputs(), "stage.x.position");
  const auto run = [&](SimBackend& s) {
    s.open();
    std::vector<double> trace;
    std::vector<Sample> in(s.inputs().size());
    std::vector<double> out(s.outputs().size(), 0.0);
    for (int k = 0; k < 5000; ++k) {
      EXPECT_TRUE(s.read_inputs(in).ok());
      for (const Sample& x : in) trace.push_back(x.value);
      for (std::size_t i = 0; i < out.size(); ++i)
        out[i] = 0.1 * std::sin(0.001 * k * static_cast<double>(i + 1));
      EXPECT_TRUE(s.write_outputs(out).ok());
    }
    s.close();
    return trace;
  };
  const std::vector<double> ta = run(a);
  EXPECT_EQ(ta, run(b));
  EXPECT_EQ(ta, run(a));  // reopened: plants at rest, streams from their seeds
  const std::vector<double> tc = run(c);
  int differ = 0;
  for (std::size_t i = pos; i < ta.size(); i += a.inputs().size()) differ += ta[i] != tc[i] ? 1 : 0;
  EXPECT_GT(differ, 4500);  // the noisy channel differs in ~96 % of samples with another seed
}

}  // namespace
}  // namespace nanoloop::hal
