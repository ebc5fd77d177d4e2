// `nanoloop design` as a lab engineer (or a script) uses it: the JSON contract, the paper's
// numbers through the command line, and exit codes with messages for bad input.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "support/run_command.hpp"

namespace {

using CliRun = nanoloop::test::CommandResult;

CliRun run(const std::string& args) {
  return nanoloop::test::run_command(std::string(NANOLOOP_BIN) + " " + args,
                                     nanoloop::test::Stderr::kMerged);
}

nlohmann::json run_json(const std::string& args) {
  const CliRun r = run(args + " --json");
  EXPECT_EQ(r.code, 0) << r.out;
  return nlohmann::json::parse(r.out);
}

// "phase margin 38.8 deg": the size of the signed margin the JSON reports.
std::string fmt_pm(double pm_deg) {
  char b[64];
  std::snprintf(b, sizeof b, "phase margin %.1f deg", std::abs(pm_deg));
  return b;
}

const char* kFsm =
    "design pid-alpha --plant-gain 12.45 --plant-w0 130.1 --plant-zeta 0.06 --fc-hz 400";
const char* kG4 =
    "--mode 1.024e7,99,2.025e7 --mode 1e4,7.76,6.026e7 --mode 62500,13.01,6.61e7 --mode "
    "122500,15.86,9.83e7";

TEST(DesignCli, PidAlphaJsonCarriesTheContractKeysWithPaperValues) {
  const nlohmann::json j = run_json(std::string(kFsm) + " --alpha 3");
  for (const char* group : {"gains", "corners", "loop", "closed_loop", "step"})
    ASSERT_TRUE(j.contains(group)) << group;
  for (const char* k : {"kp", "ki", "kd"}) EXPECT_TRUE(j["gains"][k].is_number()) << k;
  for (const char* k : {"wi_rad_s", "wd_rad_s", "wt_rad_s"})
    EXPECT_TRUE(j["corners"][k].is_number()) << k;
  for (const char* k : {"crossover_hz", "phase_margin_deg", "lower_gain_margin_db"})
    EXPECT_TRUE(j["loop"][k].is_number()) << k;
  EXPECT_TRUE(
      j["loop"]["upper_gain_margin_db"].is_null());  // no dead time: no phase crossing above fc
  for (const char* k : {"bandwidth_hz", "band_edge_3db_hz", "peak_T_db", "peak_S_db"})
    EXPECT_TRUE(j["closed_loop"][k].is_number()) << k;
  // eq (4): kp = 1/(alpha |G(j wc)|), |G(j wc)| = K w0 / |w0^2 - wc^2 + 2 j zeta w0 wc|.
  const double wc = 2 * M_PI * 400, w0 = 130.1;
  const double g = 12.45 * w0 / std::hypot(w0 * w0 - wc * wc, 2 * 0.06 * w0 * wc);
  EXPECT_NEAR(j["gains"]["kp"].get<double>(), 1 / (3 * g), 1e-9 / g);
  EXPECT_NEAR(j["corners"]["wd_rad_s"].get<double>(), wc / 3, 1e-9);
  EXPECT_NEAR(j["loop"]["phase_margin_deg"].get<double>(), 53.9, 0.2);      // Table I
  EXPECT_NEAR(j["loop"]["lower_gain_margin_db"].get<double>(), 20.5, 0.5);  // Table I
  EXPECT_NEAR(j["closed_loop"]["bandwidth_hz"].get<double>(), 706, 2);      // section II-C
  EXPECT_NEAR(j["step"]["overshoot_pct"].get<double>(), 25, 3);             // section II-D
}

TEST(DesignCli, Pi2dWithDelayPrintsEquations20And21) {
  const nlohmann::json j =
      run_json(std::string("design pi2d ") + kG4 + " --delay 105e-6 --radius-ratio 0.8");
  const nlohmann::json& c = j["coefficients"];
  EXPECT_NEAR(c["N11"].get<double>(), 2480, 0.5);
  EXPECT_NEAR(c["N10"].get<double>(), 2.41e6, 0.005e6);
  EXPECT_NEAR(c["D21"].get<double>(), 1.28e4, 0.005e4);
  EXPECT_NEAR(j["closed_loop"]["band_edge_3db_hz"].get<double>(), 154.4, 1.544);  // Table 2
}

TEST(DesignCli, DampingInjectionPrintsSectionVValues) {
  const nlohmann::json j =
      run_json("design damping-injection --mass 1.5 --zeta 1 --A 15 --vmax 2 --emax 0.1");
  const nlohmann::json& c = j["coefficients"];
  EXPECT_NEAR(c["wm_rad_s"].get<double>(), 93.3, 0.05);
  EXPECT_NEAR(c["kc"].get<double>(), 2400, 0.5);
  EXPECT_NEAR(c["b"].get<double>(), 120, 0.05);
  EXPECT_NEAR(c["mc"].get<double>(), 0.1, 1e-12);
  EXPECT_NEAR(c["k"].get<double>(), 36000, 0.5);
}

TEST(DesignCli, PpfAndPvpfReRunTable2) {
  const nlohmann::json p =
      run_json(std::string("design ppf ") + kG4 +
               " --delay 105e-6 --ct-gain 973.2 --cd-n0 3.689e7 --cd-d1 1.062e4 --cd-d0 3.977e7");
  EXPECT_NEAR(p["closed_loop"]["band_edge_3db_hz"].get<double>(), 246.6, 2.466);
  const nlohmann::json v = run_json(std::string("design pvpf ") + kG4 +
                                    " --delay 105e-6 --ct-gain 1771 --cd-n1 -9450 --cd-n0 7.123e7 "
                                    "--cd-d1 1.298e4 --cd-d0 9.687e7");
  EXPECT_NEAR(v["closed_loop"]["band_edge_3db_hz"].get<double>(), 712.2, 7.122);
}

TEST(DesignCli, ImpossibleDesignsExitNonZeroNamingTheProblem) {
  CliRun r = run(std::string(kFsm) + " --alpha 0.8");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("alpha must be > 1 (got 0.8"), std::string::npos) << r.out;
  r = run("design pi2d --mode 1.024e7,99");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("expected 3 comma-separated numbers, got 2"), std::string::npos) << r.out;
  r = run("design pi2d --mode 1.024e7,99,2.025e7 --delay 400e-6 --ignore-delay");  // section 5.1
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.out.find("unstable"), std::string::npos) << r.out;
  r = run("design pi2d --mode 1.024e7,99,2.025e7 --pole -1,1 --pole -1,-1");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("must have 6 poles (got 2)"), std::string::npos) << r.out;
  r = run(std::string(kFsm));  // --alpha missing
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("--alpha"), std::string::npos) << r.out;
  r = run("design lqr");
  EXPECT_NE(r.code, 0);
}

// A program reading --json needs the numbers most when the loop is unstable: the whole object
// (stdout) and exit 3. 3 kHz with 100 us of dead time is 108 deg of lag against PID-alpha's 53 deg
// of lead: unstable continuous and sampled (at 20 kHz) alike.
TEST(DesignCli, UnstableJsonIsPrintedWholeThenExitsThree) {
  const std::string cmd =
      std::string(NANOLOOP_BIN) +
      " design pid-alpha --plant-gain 12.45 --plant-w0 130.1 --plant-zeta 0.06 --delay 1e-4"
      " --alpha 3 --fc-hz 3000 --rate-hz 20000 --json";
  const nanoloop::test::CommandResult r = nanoloop::test::run_command(cmd);
  ASSERT_NE(r.code, -1);
  EXPECT_EQ(r.code, 3);
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_FALSE(j["closed_loop"]["stable"].get<bool>());
  bool rhp = false;
  for (const auto& pole : j["closed_loop"]["poles"]) rhp = rhp || pole[0].get<double>() > 0;
  EXPECT_TRUE(rhp);
  EXPECT_FALSE(j["sampled"]["stable"].get<bool>());
  EXPECT_GT(j["sampled"]["spectral_radius"].get<double>(), 1.0);
  EXPECT_NE(j["sampled"]["verdict"].get<std::string>().find("unstable"), std::string::npos);
}

// --rate-hz: the stability gate's sampled analysis next to the continuous one. The hold costs
// half a sample of phase: 360 * 400 Hz * 10 us = 1.4 deg at 50 kHz.
TEST(DesignCli, RateHzAddsTheSampledLoopAsTheGateJudgesIt) {
  const nlohmann::json j = run_json(std::string(kFsm) + " --delay 1e-4 --alpha 3 --rate-hz 50000");
  ASSERT_TRUE(j.contains("sampled"));
  EXPECT_TRUE(j["sampled"]["stable"].get<bool>());
  EXPECT_TRUE(j["sampled"]["accepted"].get<bool>());
  const double cont = j["loop"]["phase_margin_deg"].get<double>();
  const double sampled = j["sampled"]["phase_margin_deg"].get<double>();
  const double fc = j["sampled"]["crossover_hz"].get<double>();
  EXPECT_NEAR(cont - sampled, 360.0 * fc * 1e-5, 0.3);
}

TEST(DesignCli, PlotIsAnSvgDocument) {
  const std::string path = ::testing::TempDir() + "nanoloop_design_plot.svg";
  std::remove(path.c_str());
  const CliRun r = run(std::string(kFsm) + " --alpha 3 --delay 1e-4 --plot " + path);
  ASSERT_EQ(r.code, 0) << r.out;
  std::ifstream f(path);
  const std::string svg((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  EXPECT_EQ(svg.rfind("<svg", 0), 0u);
  EXPECT_NE(svg.find("Phase of L"), std::string::npos);
  EXPECT_NE(svg.find("Step response"), std::string::npos);
  const CliRun bad = run(std::string(kFsm) + " --alpha 3 --plot /nonexistent-dir/x.svg");
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.out.find("/nonexistent-dir/x.svg"), std::string::npos) << bad.out;
}

// The text summary of the papers' cases: numbers formatted for a reader (no "-0.00", no
// "nan ms", a space after every group name), the signed phase margin of a loop with several
// crossovers shown as a margin with its side, the continuous step model said to be one.
TEST(DesignCli, SummaryFormatsItsNumbersAndSaysWhatTheyAre) {
  const std::vector<std::string> cases = {
      std::string(kFsm) + " --alpha 3 --delay 1e-4 --i-taming-hz 1",
      std::string("design pi2d ") + kG4 + " --delay 105e-6 --radius-ratio 0.85",
      "design damping-injection --mass 1.5 --zeta 1 --A 15 --vmax 2 --emax 0.1",
      std::string("design ppf ") + kG4 +
          " --delay 105e-6 --ct-gain 973.2 --cd-n0 3.689e7 --cd-d1 1.062e4 --cd-d0 3.977e7",
      std::string("design pvpf ") + kG4 +
          " --delay 105e-6 --ct-gain 1771 --cd-n1 -9450 --cd-n0 7.123e7 --cd-d1 1.298e4 --cd-d0 "
          "9.687e7"};
  for (const std::string& c : cases) {
    const CliRun r = run(c);
    ASSERT_EQ(r.code, 0) << c << "\n" << r.out;
    EXPECT_EQ(r.out.find("-0.00"), std::string::npos) << r.out;
    std::string text = r.out;  // without the tool's own name, which starts with "nan"
    for (auto at = text.find("nanoloop"); at != std::string::npos; at = text.find("nanoloop"))
      text.erase(at, 8);
    EXPECT_EQ(text.find("nan"), std::string::npos) << r.out;
    EXPECT_EQ(r.out.find("never ms"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("(continuous model. `nanoloop simulate` runs the sampled loop"),
              std::string::npos)
        << r.out;
    const nlohmann::json j = run_json(c);
    const double pm = j["loop"]["phase_margin_deg"].get<double>();
    EXPECT_EQ(r.out.find("phase margin -"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find(fmt_pm(pm)), std::string::npos) << fmt_pm(pm) << "\n" << r.out;
  }
  const CliRun pi2d = run(cases[1]);
  EXPECT_NE(pi2d.out.find("  characteristic K0 = "), std::string::npos) << pi2d.out;
  const CliRun fsm = run(cases[0]);
  EXPECT_NE(fsm.out.find("(|L| = 1; design fc 400 Hz)"), std::string::npos) << fsm.out;
  // PVPF: several gain crossovers, its margin on the lag side, and the loop stable.
  const CliRun pvpf = run(cases[4]);
  EXPECT_NE(pvpf.out.find("gain crossovers (|L| = 1) at "), std::string::npos) << pvpf.out;
  EXPECT_NE(pvpf.out.find("deg (lag side: arg L = "), std::string::npos) << pvpf.out;
  EXPECT_NE(pvpf.out.find("the closed-loop poles do: stable"), std::string::npos) << pvpf.out;
}

}  // namespace

// ---- design --from-model: the plant from a model file (nanoloop identify --save) --------------

std::string write_model(const std::string& name, const nlohmann::json& model) {
  const std::string path = ::testing::TempDir() + name;
  std::ofstream(path) << nlohmann::json{{"model", model}}.dump(2);
  return path;
}

// The design's JSON without the key that names the file.
nlohmann::json without_source(nlohmann::json j) {
  j.erase("from_model");
  j.erase("model_delay_unused_s");
  return j;
}

// A model file holding the papers' plants gives exactly the design from the papers' flags.
TEST(DesignCli, FromModelGivesTheDesignOfThePapersFlags) {
  const std::string so = write_model("nanoloop_fsm_model.json", {{"kind", "second-order"},
                                                                 {"plant-gain", 12.45},
                                                                 {"plant-w0", 130.1},
                                                                 {"plant-zeta", 0.06},
                                                                 {"delay", 1e-4},
                                                                 {"rate_hz", 20000}});
  const nlohmann::json fsm =
      run_json("design pid-alpha --from-model " + so + " --fc-hz 400 --alpha 3");
  EXPECT_EQ(fsm["from_model"].get<std::string>(), so);
  EXPECT_EQ(without_source(fsm), run_json(std::string(kFsm) + " --delay 1e-4 --alpha 3"));
  EXPECT_NEAR(fsm["plant"]["K"].get<double>(), 12.45, 0.0);

  const nlohmann::json g4 = {{"kind", "modal"},
                             {"modes",
                              {{1.024e7, 99, 2.025e7},
                               {1e4, 7.76, 6.026e7},
                               {62500, 13.01, 6.61e7},
                               {122500, 15.86, 9.83e7}}},
                             {"delay", 105e-6}};
  const std::string modal = write_model("nanoloop_g4_model.json", g4);
  const nlohmann::json pi2d = run_json("design pi2d --from-model " + modal + " --radius-ratio 0.8");
  EXPECT_EQ(without_source(pi2d),
            run_json(std::string("design pi2d ") + kG4 + " --delay 105e-6 --radius-ratio 0.8"));
  EXPECT_NEAR(pi2d["coefficients"]["N11"].get<double>(), 2480, 0.5);  // paper 002 eq (20)
  const std::string ppf = " --ct-gain 973.2 --cd-n0 3.689e7 --cd-d1 1.062e4 --cd-d0 3.977e7";
  EXPECT_EQ(without_source(run_json("design ppf --from-model " + modal + ppf)),
            run_json(std::string("design ppf ") + kG4 + " --delay 105e-6" + ppf));
  const std::string pvpf =
      " --ct-gain 1771 --cd-n1 -9450 --cd-n0 7.123e7 --cd-d1 1.298e4 --cd-d0 9.687e7";
  EXPECT_EQ(without_source(run_json("design pvpf --from-model " + modal + pvpf)),
            run_json(std::string("design pvpf ") + kG4 + " --delay 105e-6" + pvpf));

  const std::string mass =
      write_model("nanoloop_mass_model.json", {{"kind", "mass"}, {"mass", 1.5}, {"delay", 5e-5}});
  const std::string di = " --zeta 1 --A 15 --vmax 2 --emax 0.1";
  const nlohmann::json dij = run_json("design damping-injection --from-model " + mass + di);
  EXPECT_EQ(without_source(dij), run_json("design damping-injection --mass 1.5" + di));
  EXPECT_EQ(dij["model_delay_unused_s"].get<double>(),
            5e-5);  // the rule has no delay: said, not used
}

TEST(DesignCli, FromModelRefusesAWrongKindAMissingOrNonFiniteField) {
  const std::string modal =
      write_model("nanoloop_modal1.json",
                  {{"kind", "modal"}, {"modes", {{1.024e7, 99, 2.025e7}}}, {"delay", 1e-4}});
  CliRun r = run("design pid-alpha --from-model " + modal + " --fc-hz 400 --alpha 3");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(
      r.out.find("the model is of kind 'modal', but pid-alpha designs from a 'second-order' model"),
      std::string::npos)
      << r.out;
  const std::string so = write_model("nanoloop_so1.json", {{"kind", "second-order"},
                                                           {"plant-gain", 12.45},
                                                           {"plant-w0", 130.1},
                                                           {"plant-zeta", 0.06},
                                                           {"delay", 0}});
  r = run("design pi2d --from-model " + so);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(
      r.out.find("the model is of kind 'second-order', but pi2d designs from a 'modal' model"),
      std::string::npos)
      << r.out;
  r = run("design damping-injection --from-model " + so + " --zeta 1 --A 15 --vmax 2 --emax 0.1");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("damping-injection designs from a 'mass' model"), std::string::npos)
      << r.out;

  const std::string missing = write_model(
      "nanoloop_so2.json",
      {{"kind", "second-order"}, {"plant-gain", 12.45}, {"plant-w0", 130.1}, {"delay", 0}});
  r = run("design pid-alpha --from-model " + missing + " --fc-hz 400 --alpha 3");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find(missing + ": plant-zeta: missing"), std::string::npos) << r.out;
  const std::string nonfinite = write_model("nanoloop_so3.json", {{"kind", "second-order"},
                                                                  {"plant-gain", 12.45},
                                                                  {"plant-w0", nullptr},
                                                                  {"plant-zeta", 0.06},
                                                                  {"delay", 0}});
  r = run("design pid-alpha --from-model " + nonfinite + " --fc-hz 400 --alpha 3");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find(nonfinite + ": plant-w0: null is not a number"), std::string::npos) << r.out;
  const std::string badmode = write_model(
      "nanoloop_modal2.json", {{"kind", "modal"}, {"modes", {{1.0, 2.0}}}, {"delay", 0}});
  r = run("design pi2d --from-model " + badmode);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find(badmode + ": modes[0]: [1.0,2.0] is not [sigma2, a1, w2]"),
            std::string::npos)
      << r.out;
  const std::string kind =
      write_model("nanoloop_kind.json", {{"kind", "fourth-order"}, {"delay", 0}});
  r = run("design pid-alpha --from-model " + kind + " --fc-hz 400 --alpha 3");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(
      r.out.find("kind: \"fourth-order\" is not one of \"second-order\", \"modal\", \"mass\""),
      std::string::npos)
      << r.out;
  r = run("design pid-alpha --from-model /nonexistent/m.json --fc-hz 400 --alpha 3");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("cannot read /nonexistent/m.json"), std::string::npos) << r.out;

  // The model or the flags, not both; without the model the flags are required.
  r = run("design pid-alpha --from-model " + so + " --plant-gain 10 --fc-hz 400 --alpha 3");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("excludes"), std::string::npos) << r.out;
  r = run("design pid-alpha --plant-gain 12.45 --plant-w0 130.1 --fc-hz 400 --alpha 3");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--plant-zeta is required (or --from-model MODEL.json)"), std::string::npos)
      << r.out;
}
