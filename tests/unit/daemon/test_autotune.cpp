// `nanoloop autotune` offline on the simulated FSM whose moving mass is 50 % above the paper's
// (paper 000 section III-C): identify, fit, design PID-alpha from the fit, check the margins on
// the measured response. Truth from the simulator's configuration and the paper's design rule.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <complex>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "support/ident_fsm.hpp"
#include "support/run_command.hpp"

namespace {

using Complex = std::complex<double>;

using CliRun = nanoloop::test::CommandResult;

CliRun run(const std::string& args) {
  return nanoloop::test::run_command(std::string(NANOLOOP_BIN) + " " + args);
}

// The simulated mirror: paper 000 eq (1) K = 12.45, w0 = 130.1 rad/s, zeta = 0.06, dead time
// 100 us, mass x 1.5; a 20 kHz loop under the nominal PID-alpha; a little sensor noise.
constexpr double kK = 12.45, kW0 = 130.1, kZeta = 0.06, kDead = 1e-4, kMass = 1.5, kRate = 20000;

std::string write_config() {
  // One file per test process: ctest runs the cases of this file in parallel.
  const std::string path =
      ::testing::TempDir() + "nanoloop_autotune_fsm_" + std::to_string(getpid()) + ".yaml";
  std::ofstream(path) << R"(name: autotune-test
loop:
  rate-hz: 20000
backend:
  type: sim
  options:
    seed: 3
    plants:
      - kind: fsm
        gain: 12.45
        w0-rad-s: 130.1
        zeta: 0.06
        delay-s: 1.0e-4
        mass-factor: 1.5
        sensor:
          noise-density: 2.0e-8
axes:
  - name: x
    sensor: fsm.x.angle
    actuator: fsm.x.current
    controller:
      method: pid-alpha
      plant-gain: 12.45
      plant-w0: 130.1
      plant-zeta: 0.06
      delay: 1.0e-4
      fc-hz: 400
      alpha: 3
    limits:
      reference: [-0.02, 0.02]
      output: [-2, 2]
      following-error: 0.005
    safe-output: 0
)";
  return path;
}

// The plant the simulator runs (SecondOrderPlant with mass_factor mu): K w0 / (mu s^2 + 2 zeta
// w0 s + w0^2) e^{-s T}, seen through the sampled loop's hold: a further T_s / 2 of delay.
Complex true_plant(double w) {
  const Complex s(0, w);
  return kK * kW0 / (kMass * s * s + 2 * kZeta * kW0 * s + kW0 * kW0) *
         std::exp(-s * (kDead + 0.5 / kRate));
}

// The phase margin paper 000's rule aims at for this plant: C(s) = kp + ki/s + kd s/(s/wt + 1)
// with eqs (3)-(7) on the true plant (kp = 1/(alpha |G(j wc)|), kd = kp alpha/wc, ki = kp wc /
// alpha^2, wt = alpha wc), and the margin 180 + arg(C P) at the frequency where |C P| = 1.
double target_phase_margin_deg(double fc_hz, double alpha) {
  return nanoloop::daemon::test::pid_alpha_target_phase_margin_deg(true_plant, fc_hz, alpha);
}

const char* kExcitation = "multisine:f-min=5,f-max=3000,lines=60,rms=0.1,periods=4,period-s=0.2";

TEST(Autotune, PidAlphaOnTheHeavierMirrorMeetsItsTargetPhaseMarginOnTheMeasurement) {
  const std::string cfg = write_config();
  const CliRun r =
      run("autotune x --config " + cfg + " --method pid-alpha --fc-hz 400 --alpha 3 --excitation " +
          kExcitation + " --json");
  ASSERT_EQ(r.code, 0) << r.err << r.out;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  // The fit: +50 % mass scales w0 by 1/sqrt(1.5), zeta by 1/sqrt(1.5), K by 1/sqrt(1.5) (the
  // second-order form K' w0' / (s^2 + 2 zeta' w0' s + w0'^2) of the heavier plant).
  const nlohmann::json& m = j["model"];
  EXPECT_NEAR(m["plant-w0"].get<double>(), kW0 / std::sqrt(kMass), 0.01 * kW0 / std::sqrt(kMass));
  EXPECT_NEAR(m["plant-gain"].get<double>(), kK / std::sqrt(kMass), 0.02 * kK / std::sqrt(kMass));
  EXPECT_NEAR(m["delay"].get<double>(), kDead + 0.5 / kRate, 5e-6);
  // The controller YAML carries the fitted plant and the targets, ready for the config.
  const std::string yaml = j["controller_yaml"].get<std::string>();
  EXPECT_EQ(yaml.rfind("method: pid-alpha\n", 0), 0u) << yaml;
  EXPECT_NE(yaml.find("fc-hz: 400\n"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("alpha: 3\n"), std::string::npos) << yaml;
  // The measured loop's phase margin within 2 deg of the rule's target.
  const nlohmann::json& ml = j["measured_loop"];
  EXPECT_TRUE(ml["accepted"].get<bool>()) << ml["verdict"];
  const double target = target_phase_margin_deg(400, 3);
  EXPECT_NEAR(ml["phase_margin_deg"].get<double>(), target, 2.0) << ml["verdict"];
  EXPECT_GT(ml["crossover_hz"].get<double>(), 400);  // |L(j wc)| = |C/kp| / alpha = 1.07 > 1
  EXPECT_LT(ml["crossover_hz"].get<double>(), 480);
}

// A target the rule cannot meet: alpha just above 1 leaves almost no phase lead against the
// 110 us of delay at 2 kHz; the measured margin falls below the gate's 20 deg floor: refused
// with the gate's wording, no YAML printed.
TEST(Autotune, RefusesADesignWhoseMeasuredMarginsAreBelowTheFloors) {
  const std::string cfg = write_config();
  const CliRun r = run("autotune x --config " + cfg +
                       " --method pid-alpha --fc-hz 1500 --alpha 1.2 --excitation " + kExcitation);
  EXPECT_EQ(r.code, 3) << r.err << r.out;
  EXPECT_NE(r.err.find("refused: measured margins below the floors: phase margin"),
            std::string::npos)
      << r.err;
  EXPECT_EQ(r.out.find("method: pid-alpha"), std::string::npos) << r.out;
}

TEST(Autotune, NamesWhatIsMissingOrWrong) {
  const std::string cfg = write_config();
  CliRun r = run("autotune x --config " + cfg + " --method pid-alpha --alpha 3 --excitation " +
                 kExcitation);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--method pid-alpha needs --fc-hz"), std::string::npos) << r.err;
  r = run("autotune x --config " + cfg + " --method ppf --excitation " + kExcitation);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--method ppf: its coefficients are given"), std::string::npos) << r.err;
}

}  // namespace
