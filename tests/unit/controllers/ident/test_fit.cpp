// Model fits on data from the simulator's own plants in closed loop, with sensor noise, checked
// against the parameters of the model that generated the data (hal's specs) and against its
// exact discrete response. The fitted delay is the plant's dead time plus the hold's T/2
// (fit.hpp): that is the value expected.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <vector>

#include "ident_sim.hpp"
#include "nanoloop/controllers/damping_injection.hpp"
#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/ident/excitation.hpp"
#include "nanoloop/controllers/ident/fit.hpp"
#include "nanoloop/controllers/ident/frf.hpp"
#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/pid_alpha.hpp"
#include "nanoloop/hal/fsm.hpp"
#include "nanoloop/hal/piezo_stage.hpp"
#include "nanoloop/hal/point_mass.hpp"
#include "nanoloop/hal/sensor.hpp"

namespace nanoloop::controllers::ident {
namespace {

using test::Complex;
using test::kPi;

double mag_db(Complex z) { return 20.0 * std::log10(std::abs(z)); }
double phase_deg(Complex z) { return std::arg(z) * 180.0 / kPi; }

/// A white sensor noise of `rms` per sample at fs, as hal::SensorSpec specifies it (one-sided
/// density, sigma = density sqrt(fs/2)).
hal::SensorSpec with_noise(hal::SensorSpec s, double rms_si, double fs) {
  s.noise_density = rms_si * s.raw_per_si / std::sqrt(fs / 2.0);
  return s;
}

// --- FSM: K = 15, w0 = 200 rad/s, zeta = 0.04, 50 us dead time, 20 kHz ------------------------

TEST(FitSecondOrder, ClosedLoopFsmMultisineRecoversThePlant) {
  constexpr double fs = 20e3;
  constexpr double T = 1.0 / fs;
  const SecondOrderPlant truth{15.0, 200.0, 0.04, 50e-6, 1.0};
  hal::FsmSpec spec;
  spec.axis = truth;
  hal::Fsm fsm(spec, T);
  // The OIM101's range, 1 urad rms of white noise per sample.
  hal::Sensor sensor(with_noise(hal::SensorSpec::ideal(26.2e-3), 1e-6, fs), T, 42);
  ASSERT_NEAR(sensor.sigma_raw(), 1e-6, 1e-15);

  PidAlphaSpec design;  // a stabilizing controller for this plant (paper 000's rule)
  design.plant = SecondOrderPlant{15.0, 200.0, 0.04, 50e-6 + T / 2.0, 1.0};
  design.fc_hz = 200.0;
  design.alpha = 3.0;
  RuntimeController ctrl(discretize(design_pid_alpha(design).two_dof(), T));

  MultisineSpec ms;
  ms.sample_rate_hz = fs;
  ms.period_samples = 40000;  // 2 s, 0.5 Hz lines: ~5 lines in the resonance's half-power band
  ms.f_min_hz = 2.0;
  ms.f_max_hz = 2000.0;
  ms.lines = 150;
  ms.amplitude = 0.02;  // A rms
  const Multisine m = design_multisine(ms);

  const test::PlantIo io{[&] { return sensor.measure(fsm.angle(0)).raw; },
                         [&](double u) {
                           fsm.step({u, 0.0});
                         }};
  const test::Record r = test::run_loop(
      io, &ctrl, [&](long k) { return m.table[static_cast<std::size_t>(k % 40000)]; }, 40000L * 11L,
      {});

  PeriodicOptions po;
  po.sample_rate_hz = fs;
  po.period_samples = m.period_samples;
  po.bins = m.bins;
  po.transient_periods = 1;
  const Frf frf = estimate_periodic(r.d, r.u, r.y, po);
  FitOptions fo;
  fo.validation_every = 5;
  const FitResult fit = fit_second_order(frf, fo);
  for (const Parameter& p : fit.parameters)
    std::printf("  %-10s %.6g +- %.2g\n", p.name.c_str(), p.value, p.std_error);
  std::printf(
      "  rms %.3f dB, max phase %.2f deg, validation rms %.3f dB (%d lines), chi2_r %.2f, %s\n",
      fit.rms_error_db, fit.max_phase_error_deg, fit.validation_rms_db, fit.validation_lines,
      fit.chi2_reduced, fit.status.c_str());

  EXPECT_EQ(fit.weighting, Weighting::kMeasured);
  EXPECT_NEAR(fit.second_order.w0_rad_s, truth.w0_rad_s, 0.01 * truth.w0_rad_s);
  EXPECT_NEAR(fit.second_order.zeta, truth.zeta, 0.10 * truth.zeta);
  EXPECT_NEAR(fit.second_order.K, truth.K, 0.02 * truth.K);
  EXPECT_NEAR(fit.delay_s, truth.delay_s + T / 2.0, 5e-6);
  EXPECT_DOUBLE_EQ(fit.second_order.delay_s, fit.delay_s);
  for (const Parameter& p : fit.parameters) EXPECT_GT(p.std_error, 0.0) << p.name;
  EXPECT_EQ(fit.validation_lines, 30);
  EXPECT_EQ(fit.fitted_lines, 120);
  // The hold's sinc (0.14 dB at fs/10) and the images are the only model error besides noise.
  EXPECT_LT(fit.validation_rms_db, 0.3);
  EXPECT_LT(fit.rms_error_db, 0.3);
}

TEST(FitSecondOrder, TwoAveragesPoolTheVarianceOverNeighbouringLinesInsteadOfTrustingEachLine) {
  // `identify`'s usual run: 3 periods of 0.5 s, the first discarded, so 2 averages: each line's
  // std has 1 degree of freedom and its inverse is no weight to trust (fit.cpp). kAuto pools the
  // variance over 11 lines (10 degrees of freedom); over six noise realizations every fit then
  // meets the tolerances the DDS test asks, and the delay scatters much less than with the
  // per-line weights.
  constexpr double fs = 20e3;
  constexpr double T = 1.0 / fs;
  const SecondOrderPlant truth{15.0, 200.0, 0.04, 50e-6, 1.0};
  PidAlphaSpec design;
  design.plant = SecondOrderPlant{15.0, 200.0, 0.04, 50e-6 + T / 2.0, 1.0};
  design.fc_hz = 200.0;
  design.alpha = 3.0;
  MultisineSpec ms;
  ms.sample_rate_hz = fs;
  ms.period_samples = 10000;  // 0.5 s
  ms.f_min_hz = 2.0;
  ms.f_max_hz = 2000.0;
  ms.lines = 100;
  ms.amplitude = 0.02;
  const Multisine m = design_multisine(ms);
  double pooled_sq = 0.0, measured_sq = 0.0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    SCOPED_TRACE(seed);
    hal::FsmSpec spec;
    spec.axis = truth;
    hal::Fsm fsm(spec, T);
    hal::Sensor sensor(with_noise(hal::SensorSpec::ideal(26.2e-3), 1e-6, fs), T, seed);
    RuntimeController ctrl(discretize(design_pid_alpha(design).two_dof(), T));
    const test::PlantIo io{[&] { return sensor.measure(fsm.angle(0)).raw; },
                           [&](double u) {
                             fsm.step({u, 0.0});
                           }};
    const test::Record r = test::run_loop(
        io, &ctrl, [&](long k) { return m.table[static_cast<std::size_t>(k % 10000)]; }, 30000L,
        {});
    PeriodicOptions po;
    po.sample_rate_hz = fs;
    po.period_samples = m.period_samples;
    po.bins = m.bins;
    po.transient_periods = 1;
    const Frf frf = estimate_periodic(r.d, r.u, r.y, po);
    ASSERT_EQ(frf.averages, 2);
    FitOptions fo;
    fo.validation_every = 5;
    const FitResult fit = fit_second_order(frf, fo);
    EXPECT_EQ(fit.weighting, Weighting::kPooled);
    EXPECT_EQ(fit.weights_pooled_over, 11U);
    EXPECT_NEAR(fit.second_order.w0_rad_s, truth.w0_rad_s, 0.01 * truth.w0_rad_s);
    EXPECT_NEAR(fit.second_order.zeta, truth.zeta, 0.10 * truth.zeta);
    EXPECT_NEAR(fit.second_order.K, truth.K, 0.02 * truth.K);
    EXPECT_NEAR(fit.delay_s, truth.delay_s + T / 2.0, 5e-6);
    pooled_sq += std::pow(fit.delay_s - (truth.delay_s + T / 2.0), 2);
    fo.weighting = Weighting::kMeasured;
    const FitResult raw = fit_second_order(frf, fo);
    measured_sq += std::pow(raw.delay_s - (truth.delay_s + T / 2.0), 2);
    // With 3 averages, 5 lines; from 4 on, each line's own std.
    Frf three = frf;
    three.averages = 3;
    EXPECT_EQ(fit_second_order(three).weights_pooled_over, 5U);
    Frf four = frf;
    four.averages = 4;
    EXPECT_EQ(fit_second_order(four).weighting, Weighting::kMeasured);
  }
  std::printf("  delay rms error over 6 runs: pooled %.3g us, per-line std %.3g us\n",
              1e6 * std::sqrt(pooled_sq / 6.0), 1e6 * std::sqrt(measured_sq / 6.0));
  EXPECT_LT(pooled_sq, measured_sq / 4.0);
}

// --- piezo stage, paper 002 eq (15), 90 us dead time, 30 kHz ---------------------------------

TEST(FitModal, ClosedLoopPiezoFourModesMatchThePlantFrom10HzTo2kHz) {
  constexpr double fs = 30e3;
  constexpr double T = 1.0 / fs;
  hal::PiezoStageSpec spec;  // eq (15) modes, tau_fix = 90 us, amplifier, coupling, no hysteresis
  hal::PiezoStage stage(spec, T);
  // Paper 002's sensor (16 bit, +-10 V for +-50 um) with 1 nm rms of white noise.
  hal::Sensor sensor(with_noise(hal::SensorSpec::capacitive(), 1e-9, fs), T, 7);
  // The plant in SI [m/V]: sigma2 / model_output_v_per_m (config/piezo-pi2d.yaml).
  std::vector<Mode> truth = hal::paper_002_eq15_modes();
  for (Mode& md : truth) md.sigma2 /= spec.model_output_v_per_m;

  Pi2dSpec design;  // config/piezo-pi2d.yaml's controller
  design.modes = truth;
  design.delay_s = spec.tau_fix_s + T / 2.0;
  design.radius_ratio = 0.85;
  RuntimeController ctrl(discretize(design_pi2d(design).two_dof(), T));

  MultisineSpec ms;
  ms.sample_rate_hz = fs;
  ms.period_samples = 60000;  // 2 s: 0.5 Hz lines
  ms.f_min_hz = 10.0;
  ms.f_max_hz = 2000.0;
  ms.lines = 200;
  // Modes 2-4 have zeta ~ 5e-4, half-power widths of 1.2-2.5 Hz: log-spaced lines (33 Hz apart
  // there) step over them. Every bin of the two resonance bands a coarse run would show.
  for (int k = 2 * 690; k <= 2 * 740; ++k) ms.extra_bins.push_back(k);
  for (int k = 2 * 1200; k <= 2 * 1610; ++k) ms.extra_bins.push_back(k);
  ms.amplitude = 0.3;  // V rms at the DAQ output
  const Multisine m = design_multisine(ms);

  const test::PlantIo io{
      [&] { return sensor.measure(stage.position(0)).raw / spec.sensor.raw_per_si; },
      [&](double u) {
        stage.step({u, 0.0});
      }};
  // The undamped modes decay as e^{-a1 t / 2} >= e^{-3.9 t}: after 2 periods (4 s), 2e-7.
  const test::Record r = test::run_loop(
      io, &ctrl, [&](long k) { return m.table[static_cast<std::size_t>(k % 60000)]; }, 60000L * 6L,
      {});

  PeriodicOptions po;
  po.sample_rate_hz = fs;
  po.period_samples = m.period_samples;
  po.bins = m.bins;
  po.transient_periods = 2;
  const Frf frf = estimate_periodic(r.d, r.u, r.y, po);
  FitOptions fo;
  fo.f_min_hz = 10.0;
  fo.f_max_hz = 2000.0;
  fo.validation_every = 5;
  const FitResult fit = fit_modal(frf, 4, fo);
  for (const Parameter& p : fit.parameters)
    std::printf("  %-10s %.6g +- %.2g\n", p.name.c_str(), p.value, p.std_error);
  std::printf(
      "  rms %.3f dB, max phase %.2f deg, validation rms %.3f dB (%d lines), chi2_r %.2f, %s\n",
      fit.rms_error_db, fit.max_phase_error_deg, fit.validation_rms_db, fit.validation_lines,
      fit.chi2_reduced, fit.status.c_str());

  ASSERT_EQ(fit.modes.size(), 4U);
  const double f1 = std::sqrt(truth[0].w2) / (2.0 * kPi);
  EXPECT_NEAR(fit.mode_estimates[0].f_hz, f1, 0.01 * f1);
  EXPECT_NEAR(fit.modes[0].sigma2, truth[0].sigma2, 0.05 * truth[0].sigma2);
  EXPECT_NEAR(fit.delay_s, spec.tau_fix_s + T / 2.0, 5e-6);

  // Against the exact discrete plant on a dense grid (and at each mode's own frequency).
  const hal::DelayedLti& plant = stage.axis(0);
  std::vector<double> grid;
  for (int i = 0; i <= 4000; ++i) grid.push_back(10.0 * std::pow(200.0, i / 4000.0));
  for (const Mode& md : truth) grid.push_back(std::sqrt(md.w2) / (2.0 * kPi));
  double worst_db = 0.0, worst_deg = 0.0, at_db = 0.0, at_deg = 0.0;
  for (const double f : grid) {
    const double w = 2.0 * kPi * f;
    const Complex q =
        fit.response(w) / (test::discrete_response(plant, w) / spec.model_output_v_per_m);
    if (std::abs(mag_db(q)) > worst_db) {
      worst_db = std::abs(mag_db(q));
      at_db = f;
    }
    if (std::abs(phase_deg(q)) > worst_deg) {
      worst_deg = std::abs(phase_deg(q));
      at_deg = f;
    }
  }
  std::printf("  worst %.3f dB at %.2f Hz, %.2f deg at %.2f Hz\n", worst_db, at_db, worst_deg,
              at_deg);
  EXPECT_LT(worst_db, 1.0) << "at " << at_db << " Hz";
  EXPECT_LT(worst_deg, 5.0) << "at " << at_deg << " Hz";
}

// --- mass, paper 001: 1.5 kg, 100 us dead time, 10 kHz, damping injection ---------------------

TEST(FitMass, ClosedLoopMassUnderDampingInjectionRecoversMassAndDelay) {
  constexpr double fs = 10e3;
  constexpr double T = 1.0 / fs;
  hal::PointMassSpec spec;
  spec.mass_kg = 1.5;
  spec.delay_s = 100e-6;
  hal::PointMass mass(spec, T);
  hal::Sensor sensor(with_noise(hal::SensorSpec::ideal(10.0), 1e-7, fs), T, 3);  // 0.1 um rms
  // Paper 001 section V: m = 1.5 kg, zeta = 1, A = 15, vmax = 2 m/s, emax = 0.1 m.
  RuntimeController ctrl(
      discretize(design_damping_injection({1.5, 1.0, 15.0, 2.0, 0.1}).two_dof(), T));

  MultisineSpec ms;
  ms.sample_rate_hz = fs;
  ms.period_samples = 10000;  // 1 s
  ms.f_min_hz = 1.0;
  ms.f_max_hz = 200.0;
  ms.lines = 80;
  ms.amplitude = 2.0;  // N rms
  const Multisine m = design_multisine(ms);
  const test::PlantIo io{[&] { return sensor.measure(mass.position()).raw; },
                         [&](double u) { mass.step(u); }};
  const test::Record r = test::run_loop(
      io, &ctrl, [&](long k) { return m.table[static_cast<std::size_t>(k % 10000)]; }, 10000L * 12L,
      {});
  PeriodicOptions po;
  po.sample_rate_hz = fs;
  po.period_samples = m.period_samples;
  po.bins = m.bins;
  po.transient_periods = 2;
  const Frf frf = estimate_periodic(r.d, r.u, r.y, po);
  FitOptions fo;
  fo.validation_every = 4;
  const FitResult fit = fit_mass(frf, fo);
  for (const Parameter& p : fit.parameters)
    std::printf("  %-10s %.6g +- %.2g\n", p.name.c_str(), p.value, p.std_error);
  std::printf("  rms %.3f dB, max phase %.2f deg, validation rms %.3f dB (%d lines)\n",
              fit.rms_error_db, fit.max_phase_error_deg, fit.validation_rms_db,
              fit.validation_lines);
  EXPECT_EQ(fit.kind, ModelKind::kMass);
  EXPECT_NEAR(fit.mass_kg, 1.5, 0.01 * 1.5);
  EXPECT_NEAR(fit.delay_s, spec.delay_s + T / 2.0, 5e-6);
  EXPECT_EQ(fit.validation_lines, 20);
  EXPECT_LT(fit.validation_rms_db, 0.3);
  // The fitted model as a transfer function: 1 / (m s^2) with the delay.
  const TransferFunction tf = fit.transfer_function();
  EXPECT_NEAR(std::abs(tf.at(100.0)), 1.0 / (fit.mass_kg * 1e4), 1e-12);
  EXPECT_DOUBLE_EQ(tf.delay_s(), fit.delay_s);
}

// --- noise-free data, the weighting and the errors ------------------------------------------

/// Open-loop FSM data without noise: the periodic estimate is the exact discrete plant.
Frf fsm_open_loop_frf(double fs, int lines) {
  const double T = 1.0 / fs;
  hal::FsmSpec spec;
  spec.axis = SecondOrderPlant{15.0, 200.0, 0.04, 50e-6, 1.0};
  hal::Fsm fsm(spec, T);
  MultisineSpec ms;
  ms.sample_rate_hz = fs;
  ms.period_samples = static_cast<int>(2.0 * fs);  // 2 s, 0.5 Hz
  ms.f_min_hz = 2.0;
  ms.f_max_hz = fs / 20.0;
  ms.lines = lines;
  ms.amplitude = 0.02;
  ms.minimize_crest = false;
  const Multisine m = design_multisine(ms);
  const test::PlantIo io{[&] { return fsm.angle(0); }, [&](double u) { fsm.step({u, 0.0}); }};
  const auto N = static_cast<long>(m.period_samples);
  // Open loop the resonance decays as e^{-zeta w0 t} = e^{-8 t}: 3 periods (6 s) leave 1e-21.
  const test::Record r = test::run_loop(
      io, nullptr, [&](long k) { return m.table[static_cast<std::size_t>(k % N)]; }, N * 5, {});
  PeriodicOptions po;
  po.sample_rate_hz = fs;
  po.period_samples = m.period_samples;
  po.bins = m.bins;
  po.transient_periods = 3;
  return estimate_periodic(r.d, r.u, r.y, po);
}

TEST(FitSecondOrder, NoiseFreeDataFallBackToRelativeWeightingAndConverge) {
  // Without noise (or from a single period) the lines have no usable std: kAuto weights them
  // by |H| (relative error), kMeasured refuses.
  Frf frf = fsm_open_loop_frf(20e3, 100);
  for (FrfLine& l : frf.lines) l.std = {std::nan(""), std::nan("")};
  const FitResult fit = fit_second_order(frf);
  EXPECT_EQ(fit.weighting, Weighting::kRelative);
  // The only model error is the hold's (sinc, images): below fs/20 it moves nothing by 0.2 %.
  EXPECT_NEAR(fit.second_order.K, 15.0, 0.002 * 15.0);
  EXPECT_NEAR(fit.second_order.w0_rad_s, 200.0, 0.002 * 200.0);
  EXPECT_NEAR(fit.second_order.zeta, 0.04, 0.002 * 0.04);
  EXPECT_NEAR(fit.delay_s, 75e-6, 1e-6);
  EXPECT_LT(fit.rms_error_db, 0.05);
  FitOptions measured;
  measured.weighting = Weighting::kMeasured;
  EXPECT_THROW((void)fit_second_order(frf, measured), std::invalid_argument);
}

TEST(Fit, RefusesTooFewLinesAndBadOptionsNamingTheProblem) {
  const Frf frf = fsm_open_loop_frf(20e3, 20);
  FitOptions o;
  o.f_min_hz = 900.0;  // 1 line left
  try {
    (void)fit_second_order(frf, o);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("too few"), std::string::npos) << e.what();
  }
  o = {};
  o.validation_every = 1;
  EXPECT_THROW((void)fit_second_order(frf, o), std::invalid_argument);
  EXPECT_THROW((void)fit_modal(frf, 0), std::invalid_argument);
  // The FSM has one resonance: two modes cannot be found as peaks.
  try {
    (void)fit_modal(frf, 2);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("peaks"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace nanoloop::controllers::ident
