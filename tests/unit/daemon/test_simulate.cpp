// `nanoloop simulate` on the shipped configurations: the papers' closed-loop behaviour, through
// the same per-cycle code (LoopCore) the daemon runs, on the simulated plants.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/daemon/simulate_command.hpp"
#include "nanoloop/daemon/tracking_metrics.hpp"
#include "support/loop_prediction.hpp"
#include "support/run_command.hpp"

namespace nanoloop::daemon {
namespace {

std::string read_file(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

std::string config_text(const std::string& name) {
  return read_file(std::string(NANOLOOP_CONFIG_DIR) + "/" + name);
}

std::string replace_all(std::string s, const std::string& from, const std::string& to) {
  std::size_t pos = 0;
  bool found = false;
  while ((pos = s.find(from, pos)) != std::string::npos) {
    s.replace(pos, from.size(), to);
    pos += to.size();
    found = true;
  }
  EXPECT_TRUE(found) << from;
  return s;
}

nlohmann::json run(const Config& c, const std::string& axis, const std::string& spec,
                   double duration) {
  return metrics_json(simulate(c, {axis}, parse_trajectory(spec), duration))["axes"][axis];
}

// FSM with the delay-free plant of Fig. 4 and alpha as given; mass_factor scales the simulated
// mass only (the controller is designed for the nominal plant, as in the paper).
Config fsm(double alpha, double plant_mass_factor = 1.0) {
  std::string t = config_text("fsm-pid-alpha.yaml");
  t = replace_all(t, "        delay-s: 1.0e-4",
                  "        delay-s: 0\n        mass-factor: " + std::to_string(plant_mass_factor));
  t = replace_all(t, "      delay: 1.0e-4\n", "");
  t = replace_all(t, "      alpha: 3", "      alpha: " + std::to_string(alpha));
  t = replace_all(t, "      i-taming-hz: 1\n", "");
  // An ideal sensor: the 1e-4 rad step is a few hundred ADC codes, and quantisation would blur
  // the 2 % band the settling time is measured in.
  t = replace_all(t, "adc-bits: 16", "adc-bits: 0");
  return load_config_text(t, "fsm-fig4.yaml");
}

TEST(SimulateFsm, StepResponseHasTheCharacterOfFig4) {
  // Paper 000 Fig. 4a: about 50 / 25 / 15 % overshoot for alpha 2 / 3 / 4.5, shortest settling
  // with alpha = 3. Sampled at 50 kHz, the loop differs from the continuous one of
  // `nanoloop design` by the zero-order hold, which delays the actuation by half a sample on
  // average (T/2 = 10 us; Tustin keeps the controller's phase within 1.5 deg at the crossover).
  // So: (1) the simulation is close to the continuous prediction, (2) it is much closer to the
  // continuous loop with the extra T/2 dead time, which is the explanation.
  const double step = 1e-4;  // 0.1 mrad: small enough that the 2 A current limit never acts
  double settling[3];
  int i = 0;
  for (double alpha : {2.0, 3.0, 4.5}) {
    const Config c = fsm(alpha);
    const nlohmann::json m = run(c, "x", "step:amplitude=" + std::to_string(step), 0.05);
    const double os = m["overshoot_pct"].get<double>();
    const controllers::LoopAnalysis plain = test::continuous_loop(c.axes[0]);
    const controllers::LoopAnalysis zoh =
        test::continuous_loop(c.axes[0], test::hold_delay_s(c.rate_hz));
    EXPECT_NEAR(os, plain.step.overshoot_pct, 3.0) << "alpha " << alpha;
    EXPECT_GT(os, plain.step.overshoot_pct) << "the hold's lag can only add overshoot";
    EXPECT_NEAR(os, zoh.step.overshoot_pct, 0.5) << "alpha " << alpha;
    settling[i++] = m["settling_time_ms"].get<double>();
    EXPECT_NEAR(settling[i - 1], zoh.step.settling_time_s * 1e3,
                0.1 * zoh.step.settling_time_s * 1e3);
  }
  EXPECT_NEAR(run(fsm(2.0), "x", "step:amplitude=1e-4", 0.05)["overshoot_pct"].get<double>(), 50.0,
              5.0);
  EXPECT_NEAR(run(fsm(3.0), "x", "step:amplitude=1e-4", 0.05)["overshoot_pct"].get<double>(), 25.0,
              5.0);
  EXPECT_NEAR(run(fsm(4.5), "x", "step:amplitude=1e-4", 0.05)["overshoot_pct"].get<double>(), 15.0,
              5.0);
  EXPECT_LT(settling[1], settling[0]);
  EXPECT_LT(settling[1], settling[2]);
}

TEST(SimulateFsm, FiftyPercentMoreMassHurtsAlphaTwoMost) {
  // Section II-D / Fig. 4b: with 50 % more mass "the least robust controller (alpha = 2) shows a
  // significant increase of the oscillating transients, while with the more robust controllers,
  // apart from a slight increase in settling time and overshoot, the transient behaviour remains
  // basically unchanged". Overshoot rises by ~5 % points for every alpha (the lower mass line
  // lowers the crossover for all); the ringing, measured by the undershoot that follows the
  // first peak, is what grows for alpha = 2 only.
  struct Ringing {
    double overshoot_pct, undershoot_pct;
  };
  const auto ring = [](double alpha, double mass) {
    const SimulationResult r =
        simulate(fsm(alpha, mass), {"x"}, parse_trajectory("step:amplitude=1e-4"), 0.08);
    const std::vector<double>& y = r.axes[0].measurement;
    const auto peak = std::max_element(y.begin(), y.end());
    const double low = *std::min_element(peak, y.end());
    return Ringing{(*peak / 1e-4 - 1.0) * 100.0, std::max(0.0, (1.0 - low / 1e-4) * 100.0)};
  };
  const Ringing n2 = ring(2.0, 1.0), h2 = ring(2.0, 1.5);
  const Ringing n3 = ring(3.0, 1.0), h3 = ring(3.0, 1.5);
  const Ringing n45 = ring(4.5, 1.0), h45 = ring(4.5, 1.5);
  for (const auto& [n, h] : {std::pair{n2, h2}, {n3, h3}, {n45, h45}}) {
    EXPECT_GT(h.overshoot_pct, n.overshoot_pct);
    EXPECT_LT(h.overshoot_pct - n.overshoot_pct, 8.0);
  }
  const double d2 = h2.undershoot_pct - n2.undershoot_pct;
  EXPECT_GT(h2.undershoot_pct, 10.0);
  EXPECT_GT(d2, 3.0 * (h3.undershoot_pct - n3.undershoot_pct));
  EXPECT_GT(d2, 3.0 * (h45.undershoot_pct - n45.undershoot_pct));
  EXPECT_LT(h45.undershoot_pct, 3.0);
}

TEST(SimulateDampingInjection, TwoMetresPerSecondRampKeepsErrorAtEmax) {
  // Paper 001 section V: vmax = 2 m/s, emax = 0.1 m. At constant velocity the spring kc
  // balances the damper: kc e = b v, e = 120 * 2 / 2400 = 0.1 m (eq 21).
  const Config c = load_config(std::string(NANOLOOP_CONFIG_DIR) + "/mass-damping-injection.yaml");
  const SimulationResult r =
      simulate(c, {"x"}, parse_trajectory("ramp:velocity=2,distance=1"), 1.5);
  const nlohmann::json m = metrics_json(r)["axes"]["x"];
  EXPECT_LE(m["max_error"].get<double>(), 0.1 * 1.02);
  EXPECT_GE(m["max_error"].get<double>(), 0.1 * 0.95);
  // Mid-ramp (t = 0.4 s, after the 1/(zeta wn) transients) the error is the balance b v / kc.
  const std::size_t k = static_cast<std::size_t>(0.4 * c.rate_hz);
  EXPECT_NEAR(r.axes[0].error[k], 120.0 * 2.0 / 2400.0, 0.002);
  EXPECT_NEAR(m["final_error"].get<double>(), 0.0, 1e-3);  // the spring pulls it home
}

struct TriangleResult {
  double rms = 0.0;
  double mid_slope_error = 0.0;  // largest |error| at the middle of the slopes, last period
};

TriangleResult triangle(const std::string& config, double f_hz) {
  const Config c = load_config(std::string(NANOLOOP_CONFIG_DIR) + "/" + config);
  const double periods = 4.0;
  const SimulationResult r =
      simulate(c, {"x"}, parse_trajectory("triangle:amplitude=10e-6,freq=" + std::to_string(f_hz)),
               periods / f_hz);
  const AxisTrace& t = r.axes[0];
  TriangleResult out;
  out.rms = periodic_metrics(t.t_s, t.reference, t.measurement, 1.0 / f_hz, 1.0 / f_hz).rms_error;
  // Slopes cross the start position at u = 0 and u = 1/2 of each period (mid-slope).
  for (double u : {3.0, 3.5}) {
    const auto k = static_cast<std::size_t>(std::llround(u / f_hz * c.rate_hz));
    out.mid_slope_error = std::max(out.mid_slope_error, std::abs(t.error[k]));
  }
  return out;
}

TEST(SimulatePiezo, Pi2dHasTheLowestTriangleRmsErrorAtEveryFrequency) {
  // Paper 002 section 6.1.1 / Fig. 8: +-10 um triangles from 5 to 100 Hz.
  for (double f : {5.0, 10.0, 20.0, 35.0, 50.0, 75.0, 100.0}) {
    const TriangleResult pi2d = triangle("piezo-pi2d.yaml", f);
    const TriangleResult pvpf = triangle("piezo-pvpf.yaml", f);
    const TriangleResult ppf = triangle("piezo-ppf.yaml", f);
    EXPECT_LT(pi2d.rms, pvpf.rms) << f << " Hz";
    EXPECT_LT(pi2d.rms, ppf.rms) << f << " Hz";
    EXPECT_LT(pvpf.rms, ppf.rms) << f << " Hz";  // Fig. 8's order of the comparison controllers
  }
}

TEST(SimulatePiezo, Pi2dErrorOnTheSlopesGoesToZero) {
  // The double integrator of c1 tracks a ramp with zero steady error; the single integrator of
  // PVPF leaves a velocity error. With u = Ct (r - y) + Cd y, e/r = (1 - g Cd)/(1 - g Cd + g Ct),
  // so a ramp of slope v leaves e = v (1 - g(0) Cd(0)) / (kt g(0)) (eq 25, g(0) = sum sigma^2/w^2).
  const TriangleResult pi2d = triangle("piezo-pi2d.yaml", 5.0);
  const TriangleResult pvpf = triangle("piezo-pvpf.yaml", 5.0);
  const double v = 4 * 10e-6 * 5.0;
  double g0 = 0;
  for (auto [s2, w2] :
       {std::pair{51.2, 2.025e7}, {0.05, 6.026e7}, {0.3125, 6.61e7}, {0.6125, 9.83e7}})
    g0 += s2 / w2;
  const double expected = v * (1.0 - g0 * 1.4246e13 / 9.687e7) / (3.542e8 * g0);
  EXPECT_NEAR(pvpf.mid_slope_error, expected, 0.03 * expected);
  EXPECT_LT(pi2d.mid_slope_error, 0.01 * pvpf.mid_slope_error);
}

TEST(Simulate, SameConfigAndSeedGiveBitIdenticalCsv) {
  std::string t = config_text("piezo-pi2d.yaml");
  t = replace_all(t, "        name: stage\n",
                  "        name: stage\n        sensor:\n          noise-density: 1.0e-4\n         "
                  " adc-bits: 16\n");
  const Config a = load_config_text(t, "noisy.yaml");
  const Config b = load_config_text(replace_all(t, "seed: 1", "seed: 2"), "noisy2.yaml");
  const std::string dir = ::testing::TempDir();
  const Trajectory traj = parse_trajectory("smooth-step:amplitude=5e-6,time=2e-3");
  write_csv(simulate(a, {"x"}, traj, 0.02), dir + "run1.csv");
  write_csv(simulate(a, {"x"}, traj, 0.02), dir + "run2.csv");
  write_csv(simulate(b, {"x"}, traj, 0.02), dir + "run3.csv");
  const std::string r1 = read_file(dir + "run1.csv");
  EXPECT_GT(r1.size(), 1000u);
  EXPECT_EQ(r1, read_file(dir + "run2.csv"));
  EXPECT_NE(r1, read_file(dir + "run3.csv"));  // the noise is really there, and seeded
}

TEST(Simulate, UnknownChannelNamesTheAxisAndListsTheChannels) {
  std::string t =
      replace_all(config_text("fsm-pid-alpha.yaml"), "sensor: fsm.x.angle", "sensor: fsm.x.angel");
  const Config c = load_config_text(t, "typo.yaml");
  try {
    (void)simulate(c, {"x"}, parse_trajectory("step:amplitude=1e-4"), 0.01);
    FAIL();
  } catch (const ConfigError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("axes[0].sensor: 'fsm.x.angel' is not allowed (an input channel of the sim "
                     "backend: fsm.x.angle, fsm.y.angle)"),
              std::string::npos)
        << m;
  }
}

TEST(Simulate, BadBackendOptionIsReportedAtItsLine) {
  const std::string good = config_text("fsm-pid-alpha.yaml");
  const std::string t = replace_all(good, "        delay-s: 1.0e-4", "        delay-s: -1");
  const Config c = load_config_text(t, "bad.yaml");
  const auto line =
      1 + std::count(good.begin(),
                     good.begin() + static_cast<std::ptrdiff_t>(good.find("delay-s: 1.0e-4")),
                     '\n');
  try {
    (void)simulate(c, {"x"}, parse_trajectory("step:amplitude=1e-4"), 0.01);
    FAIL();
  } catch (const ConfigError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("bad.yaml:" + std::to_string(line) + ": backend.options.plants[0].delay-s"),
              std::string::npos)
        << m;
  }
}

// ---- trips ----------------------------------------------------------------------------------
// A step far beyond what limits.following-error allows. The reference slews at limits.slew
// (100 rad/s: 2 mrad per 20 us cycle) while the plant's dead time (100 us, five cycles) keeps
// the mirror where it was, so the error is the slewed reference itself: 2, 4, 6 mrad after
// cycles 0, 1, 2; 6 mrad > 5 mrad trips in cycle 2, at loop time 40 us.
struct SlewTrip {
  Config config = load_config_text(config_text("fsm-pid-alpha.yaml"), "fsm.yaml");
  double per_cycle = config.axes[0].limits.slew_per_s / config.rate_hz;
  std::uint64_t cycle =
      static_cast<std::uint64_t>(std::floor(config.axes[0].following_error_max / per_cycle));
  SimulationResult run = simulate(config, {"x"}, parse_trajectory("step:amplitude=0.05"), 0.01);
};

TEST(SimulateTrips, AStepBeyondTheFollowingErrorLimitIsReportedByCauseAxisCycleAndTime) {
  const SlewTrip s;
  ASSERT_EQ(s.cycle, 2u);  // the arithmetic above, from the config's own limits
  ASSERT_LT(static_cast<double>(s.cycle + 1) / s.config.rate_hz, 1.0e-4)
      << "the dead time must hold the mirror";
  ASSERT_EQ(s.run.trips.size(), 1u);
  const TripReport& t = s.run.trips[0];
  EXPECT_EQ(t.axis, "x");
  EXPECT_EQ(t.cause, FaultCause::kFollowingError);
  EXPECT_EQ(t.cycle, s.cycle);
  EXPECT_NEAR(t.t_s, static_cast<double>(s.cycle) / s.config.rate_hz, 1e-15);
  ASSERT_TRUE(t.detail.has_value());
  EXPECT_NEAR(t.detail->value, static_cast<double>(s.cycle + 1) * s.per_cycle, 1e-12);
  EXPECT_EQ(t.detail->limit, s.config.axes[0].following_error_max);
  EXPECT_EQ(
      trip_text(t),
      "axis x tripped: following_error at cycle 2 (loop time 0.04 ms, 0.04 ms into the move): "
      "following error 0.006 rad over the limit 0.005 rad (reference 0.006 rad, measurement 0 "
      "rad)");
  // The metrics say they were cut short, and cover the samples up to the trip.
  const nlohmann::json m = metrics_json(s.run);
  const nlohmann::json& x = m["axes"]["x"];
  EXPECT_TRUE(x["cut_short"].get<bool>());
  EXPECT_EQ(x["samples_measured"].get<std::size_t>(), s.cycle + 1);
  EXPECT_EQ(x["trip"]["cause"], "following_error");
  EXPECT_EQ(x["trip"]["cycle"].get<std::uint64_t>(), s.cycle);
  EXPECT_EQ(m["trips"].size(), 1u);
  EXPECT_EQ(axis_metrics_text("x", x).rfind(
                "axis x: CUT SHORT by a trip (following_error at cycle 2), measured up to it: ", 0),
            0u)
      << axis_metrics_text("x", x);
}

TEST(SimulateTrips, ARunWithoutTripIsNotCutShort) {
  const Config c = load_config_text(config_text("fsm-pid-alpha.yaml"), "fsm.yaml");
  const SimulationResult r = simulate(c, {"x"}, parse_trajectory("step:amplitude=1e-4"), 0.02);
  EXPECT_TRUE(r.trips.empty());
  const nlohmann::json x = metrics_json(r)["axes"]["x"];
  EXPECT_FALSE(x["cut_short"].get<bool>());
  EXPECT_TRUE(x["trip"].is_null());
}

TEST(SimulateTrips, TheErrorColumnIsReferenceMinusMeasurementAlsoAfterATrip) {
  // After the trip the loop no longer acts, but the record still says how far the axis is from
  // its reference (with a good sensor, the measurement the loop used is the sensor's value).
  const SlewTrip s;
  const AxisTrace& x = s.run.axes[0];
  for (std::size_t k = 0; k < x.t_s.size(); ++k) {
    ASSERT_EQ(x.sensor_status[k], 0) << k;
    ASSERT_EQ(x.error[k], x.reference[k] - x.measurement[k]) << "sample " << k;
  }
  EXPECT_GT(
      x.error.back(),
      s.config.axes[0].following_error_max);  // the reference stayed, the mirror did not follow
}

using CliRun = nanoloop::test::CommandResult;

CliRun run_cli(const std::string& args) {
  return nanoloop::test::run_command(std::string(NANOLOOP_BIN) + " " + args);
}

TEST(SimulateTrips, TheCommandLineExitsFourAndNamesTheTrip) {
  const std::string cfg = std::string(NANOLOOP_CONFIG_DIR) + "/fsm-pid-alpha.yaml";
  const CliRun r =
      run_cli("simulate --config " + cfg + " --trajectory step:amplitude=0.05 --duration 0.01");
  EXPECT_EQ(r.code, kExitTripped) << r.out << r.err;
  EXPECT_NE(r.err.find(
                "nanoloop simulate: axis x tripped: following_error at cycle 2 (loop time 0.04 ms"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.out.find("axis x: CUT SHORT by a trip (following_error at cycle 2)"),
            std::string::npos)
      << r.out;
  const CliRun j = run_cli("simulate --config " + cfg +
                           " --trajectory step:amplitude=0.05 --duration 0.01 --json");
  EXPECT_EQ(j.code, kExitTripped);
  const nlohmann::json m = nlohmann::json::parse(j.out);
  EXPECT_TRUE(m["axes"]["x"]["cut_short"].get<bool>());
  EXPECT_EQ(m["trips"][0]["cause"], "following_error");
  const CliRun ok =
      run_cli("simulate --config " + cfg + " --trajectory step:amplitude=1e-4 --duration 0.01");
  EXPECT_EQ(ok.code, 0) << ok.err;
}

TEST(SimulateTrips, ThePlotMarksTheTripOnEveryPanelOfTheAxis) {
  const SlewTrip s;
  const std::string path = ::testing::TempDir() + "nanoloop_trip.svg";
  write_simulation_plot(s.run, path, "trip");
  const std::string svg = read_file(path);
  std::size_t marks = 0;
  for (auto pos = svg.find(">TRIP: following_error</text>"); pos != std::string::npos;
       pos = svg.find(">TRIP: following_error</text>", pos + 1))
    ++marks;
  EXPECT_EQ(marks, 3u) << "reference/measurement, error and output panels";
  EXPECT_NE(svg.find("stroke=\"#d62728\"/>"), std::string::npos) << "a solid red line at the trip";
}

// The CSV as a scientist reads it: numpy's genfromtxt(names=True) takes the column names from the
// first line and keeps only letters, digits and '_' ("x.reference" became "xreference"); the
// '#' block after it says what the columns are, in which units (the FSM's channels: angle in
// rad, coil current in A), what the status numbers mean and which config ran.
TEST(SimulateCsv, ColumnNamesFirstThenAHashBlockWithUnitsLegendAndConfigName) {
  const std::string cfg = std::string(NANOLOOP_CONFIG_DIR) + "/fsm-pid-alpha.yaml";
  const CliRun r = run_cli("simulate --config " + cfg +
                           " --trajectory step:amplitude=1e-4 --duration 0.01 --csv -");
  ASSERT_EQ(r.code, 0) << r.err;
  std::stringstream in(r.out);
  std::string names, line, comments;
  std::getline(in, names);
  EXPECT_EQ(names, "t_s,x_reference,x_measurement,x_error,x_output,x_sensor");
  for (char ch : names)
    EXPECT_TRUE(std::isalnum(static_cast<unsigned char>(ch)) || ch == '_' || ch == ',') << names;
  std::size_t data = 0;
  while (std::getline(in, line)) {
    if (line.rfind('#', 0) == 0) {
      EXPECT_EQ(data, 0u) << "the block comes before the samples";
      comments += line + "\n";
    } else {
      ++data;
    }
  }
  EXPECT_EQ(data, 500u);  // 0.01 s at 50 kHz
  EXPECT_NE(comments.find("# nanoloop simulate: config 'fsm-demo' (" + cfg + ")"),
            std::string::npos)
      << comments;
  EXPECT_NE(comments.find(
                "# x: x_reference, x_measurement, x_error [rad] (angle); x_output [A] (current)"),
            std::string::npos)
      << comments;
  EXPECT_NE(comments.find("# *_sensor: sensor status, 0 ok, 1 stale, 2 out_of_range, 3 fault"),
            std::string::npos)
      << comments;
  EXPECT_NE(comments.find("# t_s: loop time [s]"), std::string::npos) << comments;
  // With the CSV on standard output, the report goes to standard error.
  EXPECT_NE(r.err.find("axis x: rms error"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace nanoloop::daemon
