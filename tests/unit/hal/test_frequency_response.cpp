// Each simulated plant, driven through the backend's channels with sines and fitted after its
// transients, has the frequency response of its continuous model with dead time, sampled
// through a ZOH (plant_response.hpp explains what is exact and what is approximate).
//
// Two statements per frequency, up to fs/10:
//  1. Exact: the fitted response equals the exact sampled response sum_n G(jw_n) H0(jw_n)
//     within 1e-9 (relative, complex). Justification: the fit is unbiased (integer periods, the
//     free response modelled or decayed below 1e-9 of the signal), the recursion is stable so
//     rounding stays near 1e-13, and the image sum is truncated where its tail is < 1e-10. A
//     modelling error is far larger: a 1 % of a sample error in the fractional delay shifts the
//     phase by 2 pi (f/fs) 0.01 = 6e-4 rad at fs/10, a wrong ZOH factor by (wT)^2/24 = 1.6e-2.
//  2. Continuous: the fitted response equals G(jw) e^{-jw tau} sin(wT/2)/(wT/2) e^{-jwT/2}
//     within B(w) + 1e-9, B the computed bound of the aliased images, and B(w) <= 1 % at every
//     tested frequency: magnitude within 0.09 dB and phase within 0.6 deg of the continuous
//     model with delay and ZOH.
// The continuous models come from controllers/ (SecondOrderPlant, eq 1 of paper 000) or are
// written here from the papers (paper 002 eq 15 mode by mode, 1/(m s^2), 1/(J s^2 + b s)).

#include <gtest/gtest.h>

#include <numbers>

#include "nanoloop/hal/sim_backend.hpp"
#include "plant_response.hpp"

namespace nanoloop::hal {
namespace {

using test::Complex;
using test::Drift;

constexpr double kExact = 1e-9;
constexpr double kImageBoundMax = 0.01;
constexpr double kPi = std::numbers::pi;

void check_frequency(Backend& b, const test::SineRun& run, const test::Model& g) {
  const double T = b.sample_period_s();
  const double w = 2.0 * kPi * run.f_hz;
  const Complex h = test::measure_response(b, run);
  const Complex exact = test::sampled_response(g, w, T);
  const Complex main = test::continuous_with_zoh(g, w, T);
  const double bound = test::image_bound(g, w, T);
  SCOPED_TRACE(testing::Message() << "f = " << run.f_hz << " Hz: simulated " << test::mag_db(h)
                                  << " dB " << test::phase_deg(h) << " deg, continuous+ZOH "
                                  << test::mag_db(main) << " dB " << test::phase_deg(main)
                                  << " deg, image bound " << bound);
  EXPECT_LE(std::abs(h - exact), kExact * std::abs(exact));
  EXPECT_LE(bound, kImageBoundMax);
  EXPECT_LE(std::abs(h - main), (bound + kExact) * std::abs(main));
}

std::size_t out_index(const Backend& b, const char* name) {
  const auto i = find_channel(b.outputs(), name);
  if (!i) throw std::runtime_error(std::string("no output ") + name);
  return *i;
}

std::size_t in_index(const Backend& b, const char* name) {
  const auto i = find_channel(b.inputs(), name);
  if (!i) throw std::runtime_error(std::string("no input ") + name);
  return *i;
}

// --- FSM, paper 000 eqs (1), (8), at the paper's 50 kHz --------------------------------------

void check_fsm(const FsmSpec& spec) {
  SimBackend b({1, {{"fsm", spec}}, {}}, 1.0 / 50e3);
  const test::Model g = [tf = spec.axis.transfer_function()](double w) { return tf.at(w); };
  // Slowest decay zeta w0 / mass_factor >= 5.2 /s: after 5 s the transient is e^-26 ~ 5e-12 of
  // its start, negligible even against the 5 kHz response (1e-5 of the DC response).
  for (const double f : {10.0, 21.0, 100.0, 400.0, 1000.0, 5000.0}) {
    test::SineRun run;
    run.output = out_index(b, "fsm.x.current");
    run.input = in_index(b, "fsm.x.angle");
    run.amplitude = 0.01;  // A: at most ~10 mrad at the resonance, inside +-26.2 mrad
    run.f_hz = f;
    run.settle_s = 5.0;
    run.window_s = 1.0;
    check_frequency(b, run, g);
  }
}

TEST(FrequencyResponse, FsmNominalMatchesPaper000Eq8WithZoh) {
  check_fsm(FsmSpec{});  // T = 1e-4 s: 5 whole samples at 50 kHz
}

TEST(FrequencyResponse, FsmWithFiftyPercentMoreMassAndFractionalDelayMatchesModel) {
  FsmSpec spec;
  spec.axis.mass_factor = 1.5;  // paper 000 section III-C
  spec.axis.delay_s = 1.23e-4;  // 6.15 samples: exercises the split ZOH
  check_fsm(spec);
}

// --- piezo stage, paper 002 eq (15), at 30 kHz -----------------------------------------------

TEST(FrequencyResponse, PiezoStageMatchesPaper002Eq15WithDelayAndZoh) {
  PiezoStageSpec spec;
  spec.sensor.adc_bits = 0;  // the fit wants the plant, not the quantiser
  const double fs = 30e3;
  SimBackend b({1, {{"stage", spec}}, {}}, 1.0 / fs);
  // Paper 002 eq (15), mode by mode, written from the paper (not from the simulator's lists):
  // control voltage -> sensor voltage, then 50 um / 10 V, and the dead time tau_fix = 90 us.
  // Together with the ZOH's e^{-jwT/2} the loop sees tau = Ts/2 + tau_fix, eq (3).
  const test::Model g = [](double w) {
    const Complex s(0.0, w);
    const Complex g4 =
        1.024e7 / (s * s + 99.0 * s + 2.025e7) + 10000.0 / (s * s + 7.76 * s + 6.026e7) +
        62500.0 / (s * s + 13.01 * s + 6.61e7) + 122500.0 / (s * s + 15.86 * s + 9.83e7);
    return g4 * (50e-6 / 10.0) * std::exp(-s * 90e-6);
  };
  // Frequencies away from the anti-resonances just below modes 2-4 (1235, 1294, 1578 Hz), where
  // the response has a zero and a relative comparison means nothing. The slowest mode decays
  // at 7.76/2 /s: 7 s of settling leave e^-27.
  for (const double f : {100.0, 500.0, 700.0, 1000.0, 1400.0, 2000.0, 3000.0}) {
    test::SineRun run;
    run.output = out_index(b, "stage.x.u");
    run.input = in_index(b, "stage.x.position");
    run.amplitude =
        0.02;  // V: 0.46 V of sensor signal (2.3 um) at the first mode, inside the stroke
    run.f_hz = f;
    run.settle_s = 7.0;
    run.window_s = 1.0;
    check_frequency(b, run, g);
  }
}

TEST(FrequencyResponse, PiezoStageCrossCouplingIsMinus40DbAtEveryFrequency) {
  PiezoStageSpec spec;
  spec.sensor.adc_bits = 0;
  SimBackend b({1, {{"stage", spec}}, {}}, 1.0 / 30e3);
  for (const double f : {100.0, 700.0, 3000.0}) {
    test::SineRun run;
    run.output = out_index(b, "stage.x.u");
    run.amplitude = 0.02;
    run.f_hz = f;
    run.settle_s = 2.0;
    run.window_s = 1.0;
    run.input = in_index(b, "stage.x.position");
    const Complex hx = test::measure_response(b, run);
    run.input = in_index(b, "stage.y.position");
    const Complex hy = test::measure_response(b, run);
    // The y sensor sees 0.01 of the x motion (section 4: -40 dB), instantaneously.
    EXPECT_NEAR(std::abs(hy / hx), 0.01, 1e-12) << f << " Hz";
    EXPECT_NEAR(std::arg(hy / hx), 0.0, 1e-9) << f << " Hz";
    EXPECT_NEAR(test::mag_db(hy / hx), -40.0, 1e-9);
  }
}

// --- plain mass, paper 001 section V, 10 kHz -------------------------------------------------

TEST(FrequencyResponse, MassMatchesOneOverMsSquaredWithDelayAndZoh) {
  PointMassSpec spec;      // 1.5 kg
  spec.delay_s = 1.35e-4;  // 1.35 samples
  const double fs = 10e3;
  SimBackend b({1, {{"mass", spec}}, {}}, 1.0 / fs);
  const test::Model g = [](double w) {
    const Complex s(0.0, w);
    return 1.0 / (1.5 * s * s) * std::exp(-s * 1.35e-4);
  };
  for (const double f : {2.0, 20.0, 200.0, 1000.0}) {
    test::SineRun run;
    run.output = out_index(b, "mass.force");
    run.input = in_index(b, "mass.position");
    run.amplitude = 1.0;  // N
    run.f_hz = f;
    run.settle_s = 0.01;  // only the delay line's d + 1 samples; the drift is fitted
    run.window_s = 1.0;
    run.drift = Drift::kRamp;
    check_frequency(b, run, g);
  }
}

// --- 1-DOF link, paper 001 section V, Coulomb friction off (the linear part) -----------------

TEST(FrequencyResponse, LinkWithoutCoulombMatchesOneOverJsSquaredPlusBsWithDelayAndZoh) {
  RigidLinkSpec spec;  // J = 0.002 kg m^2, b = 1e-3 N m s
  spec.coulomb_n_m = 0.0;
  spec.static_n_m = 0.0;
  spec.delay_s = 2.5e-4;  // 2.5 samples: the fractional split on the nonlinear integrator
  const double fs = 10e3;
  const double T = 1.0 / fs;
  SimBackend b({1, {{"link", spec}}, {}}, T);
  const test::Model g = [](double w) {
    const Complex s(0.0, w);
    return 1.0 / (0.002 * s * s + 1e-3 * s) * std::exp(-s * 2.5e-4);
  };
  for (const double f : {2.0, 20.0, 200.0, 1000.0}) {
    test::SineRun run;
    run.output = out_index(b, "link.torque");
    run.input = in_index(b, "link.angle");
    run.amplitude = 0.01;  // N m
    run.f_hz = f;
    run.settle_s = 0.01;
    run.window_s = 1.0;
    run.drift = Drift::kDecay;
    run.rho = std::exp(-(1e-3 / 0.002) * T);  // the velocity pole e^{-bT/J}
    check_frequency(b, run, g);
  }
}

}  // namespace
}  // namespace nanoloop::hal
