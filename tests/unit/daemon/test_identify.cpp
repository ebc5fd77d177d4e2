// `nanoloop identify` offline: the simulated plant measured through LoopCore with an excitation
// in the loop, fitted, and checked against the simulator's own configuration (the parameters
// the plant was built from, and its linear_model()); the excitation SPEC errors; the model file;
// a too-large excitation tripping the axis, reported by the tool.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <sstream>
#include <string>

#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/excitation_spec.hpp"
#include "nanoloop/daemon/identify.hpp"
#include "nanoloop/daemon/identify_command.hpp"
#include "nanoloop/daemon/model_file.hpp"
#include "nanoloop/hal/registry.hpp"
#include "support/ident_fsm.hpp"

namespace nanoloop::daemon {
namespace {

constexpr double kPi = std::numbers::pi;

// The issue's FSM, unlike paper 000's: K = 15, w0 = 200 rad/s, zeta = 0.04, 50 us dead time, at
// 20 kHz, with 1 urad rms of white sensor noise (noise-density = 1e-6 / sqrt(fs/2) for the ideal
// sensor, 1 raw unit per rad) under PID-alpha designed for it.
constexpr double kFsmRate = 20000.0;
const std::string kFsm = test::ident_fsm_config("fsm-ident");

// config/piezo-pi2d.yaml's stage and controller (paper 002 eq (15), 90 us of dead time, 30 kHz)
// with 1 nm rms of sensor noise (2e5 V/m: 2e-4 V rms, / sqrt(15 kHz)) and a following-error limit
// of 20 um, room for the excitation (the shipped 5 um trips it: see the trip test). The x-y
// coupling is off: with it (-40 dB) the y axis's own loop feeds back into x and moves the
// lightly damped modes 2-4 by ~0.05 % (0.5-0.7 Hz, a third of their half-power width), which
// the backend's linear_model(), x alone, leaves out.
std::string piezo(bool hysteresis, const std::string& following_error = "2.0e-5") {
  return std::string(R"(name: piezo-ident
loop:
  rate-hz: 30000
backend:
  type: sim
  options:
    seed: 1
    plants:
      - kind: piezo-xy
        name: stage
        coupling: 0
        sensor:
          noise-density: 1.63e-6
)") + (hysteresis ? "        hysteresis:\n          enabled: true\n" : "") +
         R"(axes:
  - name: x
    sensor: stage.x.position
    actuator: stage.x.u
    controller: &pi2d
      method: pi2d
      modes:
        - [51.2, 99, 2.025e7]
        - [0.05, 7.76, 6.026e7]
        - [0.3125, 13.01, 6.61e7]
        - [0.6125, 15.86, 9.83e7]
      delay: 106.667e-6
      radius-ratio: 0.85
    limits:
      reference: [-10.0e-6, 10.0e-6]
      output: [-5.0, 5.0]
      following-error: )" +
         following_error + R"(
      saturation-time: 0.01
    safe-output: 0.0
  - name: y
    sensor: stage.y.position
    actuator: stage.y.u
    controller: *pi2d
    limits:
      reference: [-10.0e-6, 10.0e-6]
      output: [-5.0, 5.0]
      following-error: 2.0e-5
    safe-output: 0.0
safety-gate:
  upper-gain-margin-db: 2
)";
}

// 200 log-spaced lines 10 Hz..2 kHz on 0.5 Hz bins and every bin around the four modes (their
// half-power widths are 1.2-2.5 Hz for modes 2-4), 0.3 V rms at the DAQ output, random phases
// (the crest-factor minimization of a 60000-sample table would cost seconds), 2 + 3 periods.
const std::string kPiezoExcitation =
    "multisine:f-min=10,f-max=2000,lines=200,rms=0.3,periods=5,transient=2,period-s=2,dense=600-"
    "800;1150-1650,phase="
    "random";

IdentifyResult identify(const Config& c, const std::string& spec, const std::string& model,
                        ExcitationPoint point = ExcitationPoint::kPlantInput, double f_min = 0.0,
                        double f_max = std::numeric_limits<double>::infinity()) {
  const ExcitationPlan plan = parse_excitation(spec, c.rate_hz);
  const IdentifyRun run = run_identification(c, "x", plan, point);
  EXPECT_TRUE(run.trips.empty()) << trip_text(run.trips.front());
  EXPECT_EQ(run.record.d.size(), plan.cycles());
  IdentifyOptions o;
  o.axis = "x";
  o.point = point;
  o.model = parse_model_choice(model);
  o.units = run.units;
  o.fit_f_min_hz = f_min;
  o.fit_f_max_hz = f_max;
  return analyse_identification(plan, run.record, o);
}

TEST(Identify, FsmWithSensorNoiseGivesW0ZetaKAndTheDelayPlusHalfASample) {
  const Config c = load_config_text(kFsm, "fsm-ident.yaml");
  const IdentifyResult r = identify(
      c, "multisine:f-min=2,f-max=2000,lines=100,rms=0.02,periods=8,period-s=1", "second-order");
  const ModelFile& m = r.model;
  EXPECT_NEAR(m.plant_w0, 200.0, 0.01 * 200.0);
  EXPECT_NEAR(m.plant_zeta, 0.04, 0.10 * 0.04);
  EXPECT_NEAR(m.plant_gain, 15.0, 0.02 * 15.0);
  EXPECT_NEAR(m.delay, 50e-6 + 0.5 / kFsmRate, 5e-6);  // the dead time plus the hold's T/2
  EXPECT_EQ(r.periods_total, 8);
  EXPECT_EQ(r.periods_transient, 1);
  EXPECT_EQ(r.periods_used, 7);
  EXPECT_TRUE(r.periods_rejected.empty());
  EXPECT_EQ(r.plant.lines.size(), r.loop->loop_gain.lines.size());
  EXPECT_EQ(m.input_unit, "A");
  EXPECT_EQ(m.output_unit, "rad");
  // The JSON carries the issue's keys.
  const nlohmann::json j = identify_json(r);
  for (const char* k : {"plant-gain", "plant-w0", "plant-zeta", "delay", "std_error", "kind"})
    EXPECT_TRUE(j["model"].contains(k)) << k;
  EXPECT_EQ(j["model"]["kind"], "second-order");
  for (const char* k : {"freq_hz", "re", "im", "std_re", "std_im", "coherence"})
    EXPECT_TRUE(j["frf"].contains(k)) << k;
  for (const char* k : {"rms_error_db", "max_phase_error_deg", "validation_rms_db"})
    EXPECT_TRUE(j["fit"].contains(k)) << k;
  EXPECT_DOUBLE_EQ(j["excitation"]["seconds"].get<double>(), 8.0);
  EXPECT_EQ(j["excitation"]["periods_used"], 7);
  EXPECT_TRUE(j.contains("loop"));
}

TEST(Identify, AnInvalidSampleRejectsItsPeriodAndOnlyIt) {
  // The same run with a sensor dropout of 2 cycles in the 4th period (t = 3.5 s): that period
  // is reported and left out, the others give the same plant.
  std::string text = kFsm;
  text.replace(
      text.find("    plants:"), 0,
      "    faults:\n      - channel: fsm.x.angle\n        kind: dropout\n        t-start-s: 3.5\n"
      "        t-end-s: 3.5001\n        parameter: 0\n");
  const Config c = load_config_text(text, "fsm-dropout.yaml");
  const IdentifyResult r = identify(
      c, "multisine:f-min=2,f-max=2000,lines=100,rms=0.02,periods=8,period-s=1", "second-order");
  ASSERT_EQ(r.periods_rejected.size(), 1U);
  EXPECT_EQ(r.periods_rejected[0], 3);  // counted from 0, the transient period included
  EXPECT_EQ(r.periods_used, 6);
  EXPECT_EQ(r.invalid_samples, 2U);
  EXPECT_NEAR(r.model.plant_w0, 200.0, 0.01 * 200.0);
}

TEST(Identify, PiezoFourModesHysteresisOffMatchesTheSimulatorsLinearModel) {
  const Config c = load_config_text(piezo(false), "piezo-ident.yaml");
  const IdentifyResult r =
      identify(c, kPiezoExcitation, "modal:4", ExcitationPoint::kPlantInput, 10.0, 2000.0);
  ASSERT_EQ(r.model.modes.size(), 4U);
  const double f1 = std::sqrt(2.025e7) / (2 * kPi);
  EXPECT_NEAR(r.fit.mode_estimates[0].f_hz, f1, 0.01 * f1);
  EXPECT_NEAR(r.model.modes[0][0], 51.2, 0.05 * 51.2);
  EXPECT_NEAR(r.model.delay, 90e-6 + 0.5 / 30000.0, 5e-6);
  // Against the plant the backend says it simulates (continuous, with its 90 us), times the
  // hold's half-sample delay, on a dense grid 10 Hz..2 kHz and at each mode.
  Config gated = c;
  const auto backend = make_backend(gated);
  const auto out = hal::find_channel(backend->outputs(), "stage.x.u");
  const auto in = hal::find_channel(backend->inputs(), "stage.x.position");
  const auto truth = backend->linear_model(*out, *in);
  ASSERT_TRUE(truth.has_value());
  std::vector<double> grid;
  for (int i = 0; i <= 2000; ++i) grid.push_back(10.0 * std::pow(200.0, i / 2000.0));
  for (const double w2 : {2.025e7, 6.026e7, 6.61e7, 9.83e7})
    grid.push_back(std::sqrt(w2) / (2 * kPi));
  double worst_db = 0.0, worst_deg = 0.0, at_db = 0.0, at_deg = 0.0;
  for (const double f : grid) {
    const double w = 2 * kPi * f;
    const std::complex<double> q =
        r.fit.response(w) /
        (truth->at(w) * std::exp(std::complex<double>(0.0, -w * 0.5 / 30000.0)));
    if (std::abs(20 * std::log10(std::abs(q))) > worst_db) {
      worst_db = std::abs(20 * std::log10(std::abs(q)));
      at_db = f;
    }
    if (std::abs(std::arg(q)) * 180 / kPi > worst_deg) {
      worst_deg = std::abs(std::arg(q)) * 180 / kPi;
      at_deg = f;
    }
  }
  EXPECT_LT(worst_db, 1.0) << "at " << at_db << " Hz";
  EXPECT_LT(worst_deg, 5.0) << "at " << at_deg << " Hz";
}

TEST(Identify, PiezoWithBoucWenHysteresisMeasuresTheSmallSignalGainOneMinusAlpha) {
  // Bouc-Wen on the stack voltage, v_eff = v - h with dh = alpha dv - beta |dv| h: for swings far
  // below 1/beta (250 V; here ~6 V on the stack) h follows alpha v, so the stage sees (1 - alpha)
  // of the voltage: the first mode's sigma2 measures 51.2 (1 - 0.5) = 25.6, its frequency is
  // unchanged. (A four-mode fit 10 Hz..2 kHz then also returns spurious low-frequency "modes":
  // README "Identify the plant".)
  // One mode fitted below 1 kHz (the first mode and its band only, to keep the test short).
  const Config c = load_config_text(piezo(true), "piezo-hyst.yaml");
  const IdentifyResult r = identify(c,
                                    "multisine:f-min=10,f-max=1000,lines=100,rms=0.3,periods=5,"
                                    "transient=2,period-s=2,dense=650-780,phase=random",
                                    "modal:1", ExcitationPoint::kPlantInput, 10.0, 1000.0);
  ASSERT_EQ(r.model.modes.size(), 1U);
  const double f1 = std::sqrt(2.025e7) / (2 * kPi);
  EXPECT_NEAR(r.fit.mode_estimates[0].f_hz, f1, 0.01 * f1);
  EXPECT_NEAR(r.model.modes[0][0], 51.2 * (1.0 - 0.5), 0.05 * 25.6);
}

TEST(Identify, TooLargeAnExcitationTripsTheAxisToItsSafeOutputAndTheToolSaysSo) {
  // The shipped 5 um following-error limit: 0.3 V rms of multisine through the lightly damped
  // stage drives the error past it within the first period. The run stops there, the axis holds
  // its safe output, and `nanoloop identify` exits 4 with the trip on stderr and no model.
  const Config c = load_config_text(piezo(false, "5.0e-6"), "piezo-trip.yaml");
  const ExcitationPlan plan = parse_excitation(kPiezoExcitation, c.rate_hz);
  const IdentifyRun run = run_identification(c, "x", plan, ExcitationPoint::kPlantInput);
  ASSERT_EQ(run.trips.size(), 1U);
  EXPECT_EQ(run.trips[0].cause, FaultCause::kFollowingError);
  EXPECT_GT(std::abs(run.trips[0].detail->value), 5e-6);
  EXPECT_LT(run.record.d.size(), plan.cycles());

  const std::string path = ::testing::TempDir() + "/piezo-trip.yaml";
  std::ofstream(path) << piezo(false, "5.0e-6");
  const std::string err = ::testing::TempDir() + "/identify-trip.err";
  const std::string cmd = std::string(NANOLOOP_BIN) + " identify x --config " + path +
                          " --excitation '" + kPiezoExcitation + "' --model modal:4 --save " +
                          ::testing::TempDir() + "/never.json 2>" + err + " >/dev/null";
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 4);
  std::stringstream text;
  text << std::ifstream(err).rdbuf();
  EXPECT_NE(text.str().find("tripped the axis to its safe output"), std::string::npos)
      << text.str();
  EXPECT_NE(text.str().find("following_error"), std::string::npos) << text.str();
  EXPECT_FALSE(std::ifstream(::testing::TempDir() + "/never.json").good());
}

TEST(Identify, OpenLoopAndReferenceRunsGiveTheSameFsm) {
  // d at the reference and in open loop: the same plant from S_yd / S_ud (open loop: the mirror
  // rings freely, so 2 transient periods).
  const Config c = load_config_text(kFsm, "fsm-ident.yaml");
  for (const ExcitationPoint p : {ExcitationPoint::kReference, ExcitationPoint::kOpenLoop}) {
    const std::string spec =
        p == ExcitationPoint::kReference
            ? "multisine:f-min=2,f-max=2000,lines=100,amplitude=0.001,periods=8,period-s=1"
            : "multisine:f-min=2,f-max=2000,lines=100,rms=0.005,periods=8,period-s=1,transient=2";
    const IdentifyResult r = identify(c, spec, "second-order", p);
    EXPECT_NEAR(r.model.plant_w0, 200.0, 0.01 * 200.0) << to_string(p);
    EXPECT_NEAR(r.model.plant_zeta, 0.04, 0.10 * 0.04) << to_string(p);
    EXPECT_NEAR(r.model.plant_gain, 15.0, 0.02 * 15.0) << to_string(p);
    EXPECT_FALSE(r.loop.has_value());
  }
}

TEST(ExcitationSpec, EveryBadFieldIsNamedWithItsValueAndWhatIsAllowed) {
  const auto message = [](const std::string& spec) {
    try {
      (void)parse_excitation(spec, 20000.0);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  const auto has = [&](const std::string& spec, const std::string& part) {
    const std::string m = message(spec);
    EXPECT_NE(m.find(part), std::string::npos) << spec << " -> " << m;
  };
  has("sweep:f0=1", "unknown kind \"sweep\"; kinds are multisine, stepped-sine, chirp, prbs");
  has("multisine:f-min=5,f-max=2000,lines=50,amplitude=0.02,periods=8", "missing key \"period-s\"");
  has("multisine:f-min=5,f-max=2000,lines=x,amplitude=0.02,periods=8,period-s=0.2",
      "value \"x\" of key \"lines\" is not an integer");
  has("multisine:f-min=5,f-max=20000,lines=50,amplitude=0.02,periods=8,period-s=0.2",
      "key \"f-max\" = 20000 is not allowed: must be below half the loop rate, 10000 Hz");
  has("multisine:f-min=5,f-max=2000,lines=50,amplitude=-1,periods=8,period-s=0.2",
      "key \"amplitude\" = -1");
  has("multisine:f-min=5,f-max=2000,lines=50,amplitude=0.02,rms=0.01,periods=8,period-s=0.2",
      "exactly one of amplitude");
  has("multisine:f-min=5,f-max=2000,lines=50,amplitude=0.02,periods=1,period-s=0.2",
      "key \"periods\" = 1 is not allowed");
  has("multisine:f-min=5,f-max=2000,lines=50,amplitude=0.02,periods=8,period-s=0.2,phase=pink",
      "key \"phase\" = pink");
  has("multisine:f-min=5,f-max=2000,lines=50,amplitude=0.02,periods=8,period-s=0.2,colour=1",
      "unknown key \"colour\"");
  has("multisine:f-min=5,f-max=2000,lines=50,amplitude=0.02,periods=8,period-s=0.2,lines=3",
      "duplicate key \"lines\"");
  has("stepped-sine:f=10;20000,amplitude=0.1", "stepped-sine");
  has("stepped-sine:amplitude=0.1", "give either f=HZ;HZ;... or f-min, f-max and lines");
  has("chirp:f0=1,f1=100,duration=1,amplitude=0.1,segment-s=2",
      "key \"segment-s\" = 2 is not allowed");
  has("prbs:order=30,amplitude=0.1,periods=4",
      "key \"order\" = 30 is out of range; expected register length");
  has("prbs:order=10,amplitude=0.1", "missing key \"periods\"");
  EXPECT_EQ(message("prbs:order=10,amplitude=0.1,periods=4"), "accepted");
  EXPECT_THROW((void)parse_excitation_point("input"), std::invalid_argument);
  EXPECT_THROW((void)parse_model_choice("modal:0"), std::invalid_argument);
  EXPECT_EQ(parse_model_choice("modal:3").modes, 3);
}

TEST(ExcitationSpec, ThePlanHoldsWhatTheSpecSays) {
  const ExcitationPlan m = parse_excitation(
      "multisine:f-min=5,f-max=2000,lines=50,amplitude=0.02,periods=8,period-s=0.2", 20000.0);
  EXPECT_EQ(m.period_samples, 4000);
  EXPECT_EQ(m.cycles(), 8U * 4000U);
  EXPECT_NEAR(m.multisine.peak, 0.02, 1e-12);  // amplitude is the peak
  EXPECT_EQ(m.bins.size(), 50U);
  EXPECT_EQ(m.transient_periods, 1);
  const Excitation e = m.excitation(ExcitationPoint::kReference, 10);
  EXPECT_EQ(e.table, m.multisine.table.data());
  EXPECT_EQ(e.length(), 32000U);
  const ExcitationPlan p =
      parse_excitation("prbs:order=10,divider=2,amplitude=0.1,periods=4", 20000.0);
  EXPECT_EQ(p.period_samples, 1023L * 2L);
  // bins up to 0.4 fs / divider = 4 kHz on a spacing of fs / 2046.
  EXPECT_EQ(p.bins.back(), static_cast<int>(std::floor(4000.0 / (20000.0 / 2046.0))));
  const ExcitationPlan s = parse_excitation("stepped-sine:f=10;20;50,amplitude=0.1", 20000.0);
  EXPECT_EQ(s.stepped.steps.size(), 3U);
  const ExcitationPlan c = parse_excitation("chirp:f0=1,f1=100,duration=2,amplitude=0.1", 20000.0);
  EXPECT_EQ(c.cycles(), 40000U);
  EXPECT_EQ(c.segment_samples, 10000);
}

TEST(ModelFile, RoundTripsAndNamesBadFields) {
  ModelFile m;
  m.kind = PlantModelKind::kModal;
  m.modes = {{51.2, 99, 2.025e7}, {0.05, 7.76, 6.026e7}};
  m.modes_std = {{0.1, 0.2, 30}, {0.01, 0.1, 40}};
  m.delay = 106.7e-6;
  m.axis = "x";
  m.rate_hz = 30000;
  m.input_unit = "V";
  m.output_unit = "m";
  const nlohmann::json j = to_json(m);
  EXPECT_EQ(j["kind"], "modal");
  EXPECT_EQ(j["modes"][1][2], 6.026e7);
  EXPECT_EQ(j["std_error"]["modes"][0][2], 30.0);
  EXPECT_EQ(j["delay"], 106.7e-6);
  const ModelFile back = model_from_json(j);
  EXPECT_EQ(back.modes, m.modes);
  EXPECT_EQ(back.modes_std, m.modes_std);
  EXPECT_EQ(back.delay, m.delay);
  EXPECT_EQ(back.output_unit, "m");
  // The whole identify JSON is accepted too (its "model").
  EXPECT_EQ(model_from_json(nlohmann::json{{"model", j}}).modes, m.modes);
  const auto message = [](const nlohmann::json& bad) {
    try {
      (void)model_from_json(bad, "m.json");
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_EQ(message({{"kind", "second-order"},
                     {"plant-gain", 15},
                     {"plant-w0", -2},
                     {"plant-zeta", 0.04},
                     {"delay", 0}}),
            "m.json: plant-w0: -2 is not allowed (must be > 0)");
  EXPECT_EQ(message({{"kind", "lti"}}),
            "m.json: kind: \"lti\" is not one of \"second-order\", \"modal\", \"mass\"");
  EXPECT_EQ(message({{"kind", "mass"}, {"delay", 1e-4}}), "m.json: mass: missing");
  EXPECT_EQ(message({{"kind", "modal"}, {"modes", {{1, 2}}}, {"delay", 0}}),
            "m.json: modes[0]: [1,2] is not [sigma2, a1, w2]");
  EXPECT_EQ(message({{"kind", "mass"}, {"mass", 1.5}, {"delay", 1e-4}}), "accepted");
}

}  // namespace
}  // namespace nanoloop::daemon
