// Learning feedforward on the daemon (README "Learning feedforward"): `nanoloop move --learn`
// against nanoloopd on the simulated piezo stage (config/piezo-pi2d.yaml), both as built, over
// DDS on loopback (config/cyclonedds-loopback.xml). The numbers it must reach are the
// simulator's: `nanoloop simulate --learn` on the same config, in this process.
//
// Domain ids (no other test's):
// - 185: the 35 Hz +-10 um triangle learned to 1/10 of feedback alone's RMS error; status shows
//        the iterations; the plot; a second move of the same trajectory starts converged, from
//        the table kept in --feedforward-dir
// - 186: with the stack's hysteresis on, the table of the first iteration trips the axis: the
//        learning freezes, the client says so
// - 197: a 100 Hz circle on x and y: both axes learned to 1/10 of feedback alone's error (from
//        the sampled loop's T at the circle's frequency), a table kept per axis and component
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "nanoloop/controllers/sampled_loop.hpp"
#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/feedforward_learning.hpp"
#include "nanoloop/daemon/model_file.hpp"
#include "support/dds_daemon.hpp"
#include "support/run_command.hpp"

namespace {

using nlohmann::json;

using nanoloop::test::config_copy;
using nanoloop::test::Daemon;
using nanoloop::test::kConfigDir;
using nanoloop::test::parse;
using nanoloop::test::slurp;
using Result = nanoloop::test::CommandResult;

const std::string kScan = "triangle:amplitude=10e-6,freq=35";  // paper 002's tracking test

std::string tmp(const std::string& name) { return ::testing::TempDir() + "nanoloop_learn_" + name; }

Result run(const std::string& cmd) { return nanoloop::test::run_command(cmd); }

// What the simulator gives feedback alone on this config and scan (the offline run's trial 0).
double simulated_feedback_alone_rms() {
  nanoloop::daemon::LearnOptions o;
  o.iterations = 1;
  o.cutoff_hz = 1000.0;
  const nanoloop::daemon::LearnResult r = nanoloop::daemon::learn_feedforward(
      nanoloop::daemon::load_config(kConfigDir + "/piezo-pi2d.yaml"), "x", kScan, o);
  return r.iterations.at(0).rms_error;
}

TEST(LearnOverDds, TheScanIsLearnedToATenthAndASecondMoveStartsConverged) {
  const double e0_sim = simulated_feedback_alone_rms();
  const std::string dir = tmp("kept");
  std::filesystem::remove_all(dir);
  const std::string stats = tmp("stats.json");
  std::filesystem::remove(stats);
  Daemon d(config_copy("piezo-pi2d.yaml", "learn-185"), 185, "learn-185",
           {"--feedforward-dir", dir, "--stats-json", stats});
  ASSERT_TRUE(d.ready_and_armed()) << d.log();
  const std::string plot = tmp("learn.svg");
  std::filesystem::remove(plot);
  const Result r = d.client("move x --trajectory " + kScan +
                            " --learn --iterations 30 --cutoff-hz 1000 --json --plot " + plot);
  ASSERT_EQ(r.code, 0) << r.all() << d.log();
  const json j = parse(r);
  ASSERT_GE(j["iterations"].size(), 2U) << r.out;
  const double e0 = j["iterations"][0]["rms_error"].get<double>();
  const double learned = j["converged_error"].get<double>();
  // Feedback alone as the simulator has it (its sensor noise is seeded, the daemon's trial 0 is
  // a later stretch of it), and learning to a tenth of it, as the offline tests require.
  EXPECT_NEAR(e0, e0_sim, 0.1 * e0_sim);
  EXPECT_LT(learned, e0_sim / 10.0) << r.out;
  EXPECT_EQ(j["state"], "converged") << r.out;
  EXPECT_EQ(j["from_kept"], false);
  EXPECT_NEAR(j["freq_hz"].get<double>(), 30000.0 / 857.0, 1e-9);
  for (std::size_t k = 1; k <= j["kept_iteration"].get<std::size_t>(); ++k)
    EXPECT_LT(j["iterations"][k]["rms_error"].get<double>(),
              j["iterations"][k - 1]["rms_error"].get<double>())
        << "iteration " << k;
  // Status: the learning state, the iteration measured last and its error.
  const json st = d.axis("x")["learning"];
  EXPECT_EQ(st["state"], "converged") << st.dump();
  EXPECT_EQ(st["iteration"].get<std::size_t>(), j["iterations"].size() - 1) << st.dump();
  EXPECT_EQ(st["kept_iteration"], j["kept_iteration"]);
  EXPECT_EQ(st["rms_error"], j["iterations"].back()["rms_error"]);
  // The plot: valid XML, a log y axis of the RMS per iteration, both periods' errors.
  const std::string svg = slurp(plot);
  ASSERT_EQ(svg.rfind("<svg", 0), 0U) << svg.substr(0, 200);
  EXPECT_EQ(
      run("python3 -c \"import sys, xml.etree.ElementTree as E; E.parse(sys.argv[1])\" " + plot)
          .code,
      0);
  EXPECT_NE(svg.find("RMS error of the measured period, per iteration"), std::string::npos);
  EXPECT_NE(svg.find("feedback alone (iteration 0)"), std::string::npos);
  EXPECT_NE(svg.find("learned (iteration " + std::to_string(j["kept_iteration"].get<int>()) + ")"),
            std::string::npos);
  // The table is kept (memory and the directory); the same scan again starts from it: its first
  // period's error is already the converged one (as simulate --load: within 15 %).
  std::size_t files = 0;
  for (const auto& f : std::filesystem::directory_iterator(dir)) files += f.is_regular_file();
  EXPECT_EQ(files, 1U);
  // The client faded the kept table out before it stopped the trajectory (STOP_LEARNING
  // fade-out): the stage did not trip on the way back to where the scan began.
  const json after = d.axis("x");
  EXPECT_NE(after["state"], "FAULT") << after.dump();
  EXPECT_NE(after["learning"]["detail"].get<std::string>().find("the table faded out"),
            std::string::npos)
      << after.dump();
  const Result again =
      d.client("move x --trajectory " + kScan + " --learn --iterations 3 --cutoff-hz 1000 --json");
  ASSERT_EQ(again.code, 0) << again.all() << d.log();
  const json k = parse(again);
  EXPECT_EQ(k["from_kept"], true) << again.out;
  const double first = k["iterations"][0]["rms_error"].get<double>();
  EXPECT_LT(first, 1.15 * learned) << again.out;
  EXPECT_LT(first, e0_sim / 5.0) << again.out;
  // --from-model: L from MODEL.json (as `identify --save` writes it) instead of the controller's
  // design plant. The simulator's own four modes and 90 us dead time (config/piezo-pi2d.yaml's
  // stage; the fitted delay includes the hold's T/2): L G = alpha on every learned line, so
  // rho = max Q (1 - alpha) = 0.5, where the design plant gives 0.5469.
  nanoloop::daemon::ModelFile mf;
  mf.kind = nanoloop::daemon::PlantModelKind::kModal;
  mf.modes = {
      {51.2, 99, 2.025e7}, {0.05, 7.76, 6.026e7}, {0.3125, 13.01, 6.61e7}, {0.6125, 15.86, 9.83e7}};
  mf.delay = 90e-6 + 0.5 / 30000.0;
  mf.delay_includes_hold = true;
  const std::string model = tmp("stage-model.json");
  nanoloop::daemon::write_model_file(mf, model);
  const Result fm = d.client("move x --trajectory " + kScan +
                             " --learn --iterations 1 --cutoff-hz 1000 --json --keep-learning "
                             "--from-model " +
                             model);
  ASSERT_EQ(fm.code, 0) << fm.all() << d.log();
  const json fj = parse(fm);
  EXPECT_NEAR(fj["law"]["rho"].get<double>(), 0.5, 1e-6) << fm.out;
  EXPECT_EQ(fj["law"]["model"], model) << fm.out;
  EXPECT_NE(d.log().find("L from the model nanoloop_learn_stage-model.json"), std::string::npos)
      << d.log();
  // --keep-learning reached the daemon (keep=1: LearningMode::kContinuous).
  EXPECT_NE(d.log().find("1 iterations (kept on: all of them, whatever the error does)"),
            std::string::npos)
      << d.log();
  // The RT thread allocated nothing while the tables came and went (nanoloopd's own count).
  d.stop();
  const json sj = json::parse(slurp(stats), nullptr, false);
  ASSERT_TRUE(sj.is_object()) << slurp(stats);
  EXPECT_EQ(sj["rt_thread"]["allocations"].get<std::uint64_t>(), 0U) << sj.dump();
}

TEST(LearnOverDds, ATripFreezesTheLearning) {
  // Bouc-Wen hysteresis on the stack: at +-10 um the loop needs more than the +-5 V DAQ range at
  // the turning points (README "Learning feedforward"): the first learned table takes the output
  // to its clamp and the axis trips; the loop drops the table and the learning stops there.
  Daemon d(config_copy("piezo-pi2d.yaml", "learn-186",
                       {{"        name: stage\n",
                         "        name: stage\n        hysteresis: {enabled: true}\n"}}),
           186, "learn-186");
  ASSERT_TRUE(d.ready_and_armed()) << d.log();
  const Result r =
      d.client("move x --trajectory " + kScan + " --learn --iterations 30 --cutoff-hz 1000");
  EXPECT_EQ(r.code, 4) << r.all();  // kExitTripped
  EXPECT_NE(r.err.find("tripped"), std::string::npos) << r.all();
  const json a = d.axis("x");
  EXPECT_EQ(a["state"], "FAULT") << a.dump();
  const json l = a["learning"];
  EXPECT_EQ(l["state"], "stopped") << l.dump();
  EXPECT_NE(l["detail"].get<std::string>().find("trip"), std::string::npos) << l.dump();
  EXPECT_LT(l["iteration"].get<int>(), 30) << l.dump();
}

// Feedback alone's RMS error on `axis` for a circle of radius R at f Hz: each axis runs one
// sine of amplitude R (y's offset R is DC, which the integral action leaves no error of), so
// e0 = |1 - T(w)| R / sqrt 2 with T the sampled loop's on the simulator's plant (the gate's).
double circle_feedback_alone_rms(const std::string& axis, double radius, double freq_hz) {
  nanoloop::daemon::Config c = nanoloop::daemon::load_config(kConfigDir + "/piezo-pi2d.yaml");
  (void)nanoloop::daemon::make_backend(c);
  const nanoloop::daemon::AxisConfig& a = *c.find_axis(axis);
  const nanoloop::controllers::SampledLoop loop(a.gate_plant.model, a.coefficients,
                                                a.gate_plant.computation_delay_s);
  return std::abs(1.0 - loop.T(2.0 * M_PI * freq_hz)) * radius / std::sqrt(2.0);
}

TEST(LearnOverDds, ACircleIsLearnedOnBothAxesToATenthWithATableKeptPerAxis) {
  const std::string circle = "circle:radius=4e-6,freq=100";  // 300 cycles at 30 kHz
  const std::string dir = tmp("kept-circle");
  std::filesystem::remove_all(dir);
  Daemon d(config_copy("piezo-pi2d.yaml", "learn-197"), 197, "learn-197",
           {"--feedforward-dir", dir});
  ASSERT_TRUE(d.ready_and_armed()) << d.log();
  const Result r = d.client("move x,y --trajectory " + circle +
                            " --learn --iterations 30 --cutoff-hz 1000 --json");
  ASSERT_EQ(r.code, 0) << r.all() << d.log();
  const json j = parse(r);
  ASSERT_EQ(j["axes"].size(), 2U) << r.out;
  EXPECT_EQ(j["contour"], nullptr) << r.out;  // each axis measures its own periods
  for (std::size_t k = 0; k < 2; ++k) {
    const std::string name = k == 0 ? "x" : "y";
    SCOPED_TRACE(name);
    ASSERT_TRUE(j["axes"].contains(name)) << r.out;
    const json& a = j["axes"][name];
    EXPECT_EQ(a["axis"], name) << r.out;
    EXPECT_EQ(a["component"], k) << r.out;
    EXPECT_EQ(a["state"], "converged") << r.out;
    EXPECT_EQ(a["period_samples"], 300) << r.out;
    ASSERT_GE(a["iterations"].size(), 2U) << r.out;
    const double e0_model = circle_feedback_alone_rms(name, 4e-6, 100.0);
    EXPECT_NEAR(a["iterations"][0]["rms_error"].get<double>(), e0_model, 0.1 * e0_model) << r.out;
    EXPECT_LT(a["converged_error"].get<double>(), e0_model / 10.0) << r.out;
    std::printf(
        "[ measured ] circle axis %s: feedback alone %.4g m (model %.4g), learned %.4g m "
        "in iteration %d\n",
        name.c_str(), a["iterations"][0]["rms_error"].get<double>(), e0_model,
        a["converged_error"].get<double>(), a["kept_iteration"].get<int>());
    // Faded out and back to the start: no trip on either axis.
    const json st = d.axis(name);
    EXPECT_NE(st["state"], "FAULT") << st.dump();
    EXPECT_NE(st["learning"]["detail"].get<std::string>().find("the table faded out"),
              std::string::npos)
        << st.dump();
  }
  // One kept table per axis, y's saying it runs the circle's y.
  std::vector<json> files;
  for (const auto& f : std::filesystem::directory_iterator(dir))
    files.push_back(json::parse(slurp(f.path().string())));
  ASSERT_EQ(files.size(), 2U);
  for (const json& f : files) {
    EXPECT_EQ(f["trajectory"]["kind"], "circle");
    EXPECT_EQ(f.value("component", 0), f["axis"] == "y" ? 1 : 0) << f["axis"];
  }
  // The same circle again starts from each axis's own table, faded in over 8 periods (played
  // whole from the first sample, y's table would step the stage 5 um below its reference: a
  // following-error trip). Its first measured period is near the converged error already: within
  // 1.5x (not the triangle's 15 %: here that error is at the sensor's noise, 1 nm, and a rerun
  // of the same table scatters by some 20 %), and far below a tenth of feedback alone.
  const Result again = d.client("move x,y --trajectory " + circle +
                                " --learn --iterations 2 --cutoff-hz 1000 --json");
  ASSERT_EQ(again.code, 0) << again.all() << d.log();
  const json k = parse(again);
  for (std::size_t i = 0; i < 2; ++i) {
    const std::string name = i == 0 ? "x" : "y";
    EXPECT_EQ(k["axes"][name]["from_kept"], true) << again.out;
    const double first = k["axes"][name]["iterations"][0]["rms_error"].get<double>();
    EXPECT_LT(first, 1.5 * j["axes"][name]["converged_error"].get<double>()) << again.out;
    EXPECT_LT(first, circle_feedback_alone_rms(name, 4e-6, 100.0) / 10.0) << again.out;
    EXPECT_NE(d.axis(name)["state"], "FAULT");
    std::printf("[ measured ] circle axis %s restarted from its kept table: %.4g m\n", name.c_str(),
                first);
  }
  EXPECT_NE(d.log().find("starts from the table kept in memory, fading in over 8 periods first"),
            std::string::npos)
      << d.log();
  // A circle needs two axes, a scan one: said before anything reaches the daemon.
  const Result one = d.client("move x --trajectory " + circle + " --learn --cutoff-hz 1000");
  EXPECT_EQ(one.code, 2) << one.all();  // kExitUsage
  EXPECT_NE(one.err.find("a circle drives two axes: give them as X,Y"), std::string::npos)
      << one.all();
}

}  // namespace
