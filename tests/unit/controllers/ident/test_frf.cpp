// Frequency-response estimation, checked against the model that generated the data: the
// simulator's FSM (hal::Fsm, exact ZOH discretization with dead time) in closed loop under a
// PID-alpha designed for it (controllers::design_pid_alpha, Tustin, RuntimeController), the loop
// run in nanoloopd's order (ident_sim.hpp). Truth:
//  - the plant: H(z) = C (zI - Phi)^-1 (Gamma0 z^-d + Gamma1 z^-(d+1)) of the hal model;
//  - the loop: the controller block's own response K(z) from the measurement (the block computes
//    u = K y + d), so S = 1/(1 - K H), T = 1 - S, L = -K H, P S = H S (frf.hpp derives these);
//  - noise: the std a line reports must match the scatter of the estimate over independent runs;
//  - coherence: gamma^2 = SNR / (1 + SNR) for output noise (Bendat & Piersol sec. 9.2.3).

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "ident_sim.hpp"
#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/ident/excitation.hpp"
#include "nanoloop/controllers/ident/frf.hpp"
#include "nanoloop/controllers/pid_alpha.hpp"
#include "nanoloop/hal/fsm.hpp"

namespace nanoloop::controllers::ident {
namespace {

using test::Complex;
using test::kPi;

constexpr double kFs = 20e3;
constexpr double kT = 1.0 / kFs;

// An FSM unlike paper 000's: w0 = 200 rad/s, zeta = 0.04, K = 15, 50 us of dead time (1 sample).
hal::FsmSpec fsm_spec() {
  hal::FsmSpec s;
  s.axis = SecondOrderPlant{15.0, 200.0, 0.04, 50e-6, 1.0};
  return s;
}

// PID-alpha (paper 000) for it: fc = 200 Hz, alpha = 3, designed with the delay the sampled loop
// has (50 us + T/2).
RuntimeCoefficients fsm_controller() {
  PidAlphaSpec spec;
  spec.plant = SecondOrderPlant{15.0, 200.0, 0.04, 50e-6 + kT / 2.0, 1.0};
  spec.fc_hz = 200.0;
  spec.alpha = 3.0;
  return discretize(design_pid_alpha(spec).two_dof(), kT);
}

struct FsmLoop {
  hal::Fsm fsm{fsm_spec(), kT};
  RuntimeController ctrl{fsm_controller()};
  test::PlantIo io{[this] { return fsm.angle(0); }, [this](double u) { fsm.step({u, 0.0}); }};

  test::Record run(const Multisine& m, int periods, test::Noise noise = {}, bool closed = true) {
    fsm.reset();
    ctrl.reset();
    const auto N = static_cast<long>(m.table.size());
    return test::run_loop(
        io, closed ? &ctrl : nullptr,
        [&](long k) { return m.table[static_cast<std::size_t>(k % N)]; }, N * periods, noise);
  }
};

Multisine fsm_multisine(int period_samples, int lines, double f_min_hz) {
  MultisineSpec s;
  s.sample_rate_hz = kFs;
  s.period_samples = period_samples;
  s.f_min_hz = f_min_hz;
  s.f_max_hz = 2000.0;
  s.lines = lines;
  s.amplitude = 0.02;  // A rms: y stays within a few mrad
  return design_multisine(s);
}

PeriodicOptions options(const Multisine& m, int transient) {
  PeriodicOptions o;
  o.sample_rate_hz = kFs;
  o.period_samples = m.period_samples;
  o.bins = m.bins;
  o.transient_periods = transient;
  return o;
}

double rel(Complex a, Complex b) { return std::abs(a - b) / std::abs(b); }

// Slowest closed-loop pole of this loop: ~ the controller zero near w_i = wc/alpha^2 = 140 rad/s
// (checked below); a 0.2 s period therefore leaves e^-28 of any transient after 1 period.
TEST(PeriodicEstimate, EqualsTheExactDiscretePlantWithoutNoise) {
  FsmLoop loop;
  const Multisine m = fsm_multisine(4000, 50, 5.0);
  const test::Record r = loop.run(m, 6);
  const Frf f = estimate_periodic(r.d, r.u, r.y, options(m, 2));
  ASSERT_EQ(f.lines.size(), m.bins.size());
  EXPECT_EQ(f.averages, 4);
  EXPECT_TRUE(f.excluded.empty());
  double worst = 0.0;
  for (const FrfLine& l : f.lines) {
    EXPECT_DOUBLE_EQ(l.freq_hz, l.bin * kFs / 4000.0);
    const Complex h = test::discrete_response(loop.fsm.axis(0), 2.0 * kPi * l.freq_hz);
    worst = std::max(worst, rel(l.value, h));
    EXPECT_NEAR(l.coherence_y, 1.0, 1e-12);
    EXPECT_NEAR(l.coherence_u, 1.0, 1e-12);
  }
  EXPECT_LT(worst, 1e-9);
}

TEST(PeriodicEstimate, ClosedLoopSensitivitiesEqualTheDiscreteLoop) {
  FsmLoop loop;
  const Multisine m = fsm_multisine(4000, 50, 5.0);
  const test::Record r = loop.run(m, 5);
  const ClosedLoopFrf c = estimate_closed_loop(r.d, r.u, r.y, options(m, 2));
  const RuntimeCoefficients k = fsm_controller();
  double worst = 0.0;
  for (std::size_t i = 0; i < m.bins.size(); ++i) {
    const double w = 2.0 * kPi * m.freqs_hz[i];
    const Complex H = test::discrete_response(loop.fsm.axis(0), w);
    const Complex K = frequency_response(k, w, 1);  // u = K y + d
    const Complex S = 1.0 / (1.0 - K * H);
    worst = std::max({worst, rel(c.plant.lines[i].value, H), rel(c.sensitivity.lines[i].value, S),
                      rel(c.complementary.lines[i].value, 1.0 - S),
                      rel(c.loop_gain.lines[i].value, -K * H),
                      rel(c.process_sensitivity.lines[i].value, H * S)});
  }
  EXPECT_LT(worst, 1e-9);
}

struct Scatter {
  std::vector<double> ratio_re, ratio_im;  ///< observed / reported std per line
  double worst_rel_std = 0.0;
  double worst_bias_sigmas = 0.0;  ///< |mean - truth| / (observed std / sqrt(runs))
};

/// 100 runs with independent noise; per line the observed std of Re P and Im P over the runs
/// against the rms of the reported stds.
Scatter scatter(FsmLoop& loop, const Multisine& m, test::Noise noise, bool closed) {
  constexpr int kRuns = 100;
  const PeriodicOptions opt = options(m, 2);
  const std::size_t L = m.bins.size();
  std::vector<Complex> sum(L), sum2(L);  // of (Re, Im) and of their squares
  std::vector<double> rep_re2(L, 0.0), rep_im2(L, 0.0);
  Scatter out;
  for (int run = 0; run < kRuns; ++run) {
    noise.seed = 1000 + static_cast<std::uint64_t>(run);
    const test::Record r = loop.run(m, 10, noise, closed);
    const Frf f = estimate_periodic(r.d, r.u, r.y, opt);
    for (std::size_t i = 0; i < L; ++i) {
      const Complex v = f.lines[i].value;
      sum[i] += v;
      sum2[i] += Complex(v.real() * v.real(), v.imag() * v.imag());
      rep_re2[i] += f.lines[i].std.real() * f.lines[i].std.real();
      rep_im2[i] += f.lines[i].std.imag() * f.lines[i].std.imag();
      out.worst_rel_std = std::max(out.worst_rel_std, f.lines[i].abs_std / std::abs(v));
    }
  }
  for (std::size_t i = 0; i < L; ++i) {
    const Complex mean = sum[i] / double(kRuns);
    const double obs_re =
        std::sqrt((sum2[i].real() - kRuns * mean.real() * mean.real()) / (kRuns - 1));
    const double obs_im =
        std::sqrt((sum2[i].imag() - kRuns * mean.imag() * mean.imag()) / (kRuns - 1));
    out.ratio_re.push_back(obs_re / std::sqrt(rep_re2[i] / kRuns));
    out.ratio_im.push_back(obs_im / std::sqrt(rep_im2[i] / kRuns));
    const Complex h = test::discrete_response(loop.fsm.axis(0), 2.0 * kPi * m.freqs_hz[i]);
    const double se = std::hypot(obs_re, obs_im) / std::sqrt(double(kRuns));
    out.worst_bias_sigmas = std::max(out.worst_bias_sigmas, std::abs(mean - h) / se);
  }
  return out;
}

// The reported std is the standard deviation of the estimate: over 100 independent noise
// sequences the observed scatter of Re P and Im P per line matches the rms of the reported stds
// within a factor 1.5 (the sample std of 100 runs is itself uncertain by ~7 %), and the mean is
// the true plant (within 5 standard errors of the mean of 100 runs, for 30 lines).
// 1 s periods, long against the plant's memory (1/(zeta w0) = 0.125 s).
//  - open loop, sensor noise: u = d is periodic, only y is noisy;
//  - closed loop (PID-alpha), a force disturbance at the plant input: u and y both noisy and
//    correlated, the case the ratio's first-order propagation is for.
TEST(PeriodicEstimate, ReportedStdMatchesTheScatterOverRepeatedSeeds) {
  FsmLoop loop;
  const Multisine m = fsm_multisine(20000, 30, 10.0);
  for (const bool closed : {false, true}) {
    test::Noise noise;
    if (closed) {
      noise.process_rms = 5e-4;  // A per sample
    } else {
      noise.sensor_rms = 2e-7;  // rad
    }
    const Scatter s = scatter(loop, m, noise, closed);
    SCOPED_TRACE(closed ? "closed loop, process noise" : "open loop, sensor noise");
    // First order holds (the noise is a small fraction of every line), and there is noise to see.
    EXPECT_LT(s.worst_rel_std, 0.1);
    EXPECT_GT(s.worst_rel_std, 1e-3);
    for (std::size_t i = 0; i < m.bins.size(); ++i) {
      SCOPED_TRACE(testing::Message() << m.freqs_hz[i] << " Hz: observed / reported std ("
                                      << s.ratio_re[i] << ", " << s.ratio_im[i] << ")");
      EXPECT_LT(std::max(s.ratio_re[i], 1.0 / s.ratio_re[i]), 1.5);
      EXPECT_LT(std::max(s.ratio_im[i], 1.0 / s.ratio_im[i]), 1.5);
    }
    EXPECT_LT(s.worst_bias_sigmas, 5.0);
  }
}

// Sensor noise under PID-alpha is strongly blue in u (the D action: ~1750 A/rad above crossover
// against ~13 A/rad of loop gain need at low frequency). Each period's rectangular window leaks
// that high-frequency noise into the low bins as an edge term, which telescopes in the average
// over periods but not in the period-to-period scatter: the reported std is then larger than the
// true one at low frequency (frf.hpp). It is never smaller: conservative, never optimistic.
TEST(PeriodicEstimate, ReportedStdIsConservativeForSensorNoiseUnderADHeavyController) {
  FsmLoop loop;
  const Multisine m = fsm_multisine(20000, 30, 10.0);
  test::Noise noise;
  noise.sensor_rms = 2e-6;
  const Scatter s = scatter(loop, m, noise, true);
  double most_conservative = 1.0;
  for (std::size_t i = 0; i < m.bins.size(); ++i) {
    EXPECT_LT(s.ratio_re[i], 1.5) << m.freqs_hz[i] << " Hz";
    EXPECT_LT(s.ratio_im[i], 1.5) << m.freqs_hz[i] << " Hz";
    most_conservative = std::min({most_conservative, s.ratio_re[i], s.ratio_im[i]});
  }
  EXPECT_LT(most_conservative, 0.6);  // the effect is there (below ~30 Hz), as explained
  EXPECT_LT(s.worst_bias_sigmas, 5.0);
}

TEST(PeriodicEstimate, APeriodWithAnInvalidSampleIsExcludedAndReported) {
  FsmLoop loop;
  const Multisine m = fsm_multisine(4000, 50, 5.0);
  test::Record r = loop.run(m, 8);
  // Sample 4000 * 5 + 123 is in period 5 (counted from the record's start): lost, garbage in y.
  const std::size_t lost = 4000U * 5U + 123U;
  r.y[lost] = std::numeric_limits<double>::quiet_NaN();
  PeriodicOptions opt = options(m, 2);
  // Without the validity information the NaN poisons every line (what the exclusion prevents).
  EXPECT_TRUE(std::isnan(estimate_periodic(r.d, r.u, r.y, opt).lines[0].value.real()));

  std::vector<std::uint8_t> mask(r.y.size(), 1);
  mask[lost] = 0;
  opt.validity.mask = mask;
  const Frf a = estimate_periodic(r.d, r.u, r.y, opt);
  const std::vector<std::size_t> list{lost};
  opt.validity = {};
  opt.validity.invalid = list;
  const Frf b = estimate_periodic(r.d, r.u, r.y, opt);
  for (const Frf* f : {&a, &b}) {
    EXPECT_EQ(f->excluded, std::vector<int>{5});
    EXPECT_EQ(f->averages, 5);  // 8 - 2 transient - 1 excluded
    double worst = 0.0;
    for (const FrfLine& l : f->lines)
      worst = std::max(
          worst, rel(l.value, test::discrete_response(loop.fsm.axis(0), 2.0 * kPi * l.freq_hz)));
    EXPECT_LT(worst, 1e-9);
  }
  // Every period invalid: a clear error.
  std::vector<std::uint8_t> none(r.y.size(), 0);
  opt.validity = {};
  opt.validity.mask = none;
  EXPECT_THROW((void)estimate_periodic(r.d, r.u, r.y, opt), std::invalid_argument);
}

TEST(PeriodicEstimate, RefusesBadOptionsNamingTheField) {
  const std::vector<double> x(1000, 0.0);
  PeriodicOptions o;
  o.sample_rate_hz = kFs;
  o.period_samples = 100;
  o.bins = {50};  // N/2
  try {
    (void)estimate_periodic(x, x, x, o);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("periodic.bins"), std::string::npos) << e.what();
  }
  o.bins = {5};
  o.transient_periods = 10;  // 10 whole periods: none left
  EXPECT_THROW((void)estimate_periodic(x, x, x, o), std::invalid_argument);
  const std::vector<double> shorter(999, 0.0);
  o.transient_periods = 1;
  EXPECT_THROW((void)estimate_periodic(x, x, shorter, o), std::invalid_argument);
}

// --- stepped sine ---------------------------------------------------------------------------

TEST(SteppedSineEstimate, EqualsTheExactDiscretePlantAtTheSnappedFrequencies) {
  FsmLoop loop;
  SteppedSineSpec spec;
  spec.sample_rate_hz = kFs;
  spec.frequencies_hz = {50.0, 210.0, 777.0, 1600.0};
  spec.amplitude = 0.02;
  spec.settle_cycles = 300;  // >= 0.19 s: the closed loop's transient (140 rad/s) is gone
  spec.measure_cycles = 10;
  spec.blocks = 3;
  const SteppedSine s = design_stepped_sine(spec);
  SteppedSineGenerator g = s.generator;
  loop.fsm.reset();
  loop.ctrl.reset();
  test::Record r =
      test::run_loop(loop.io, &loop.ctrl, [&](long) { return g.next(); }, s.total_samples, {});
  // A lost sample in the second block of the third step: that block is dropped.
  const SteppedSineStep& st = s.steps[2];
  std::vector<std::size_t> lost{static_cast<std::size_t>(st.measure_start + st.block_samples + 7)};
  r.y[lost[0]] = 1e3;
  const Frf f = estimate_stepped_sine(r.d, r.u, r.y, s, {{}, lost});
  ASSERT_EQ(f.lines.size(), 4U);
  EXPECT_EQ(f.averages, 2);  // the smallest number of blocks any line averaged
  for (std::size_t j = 0; j < 4; ++j) {
    const Complex h = test::discrete_response(loop.fsm.axis(0), 2.0 * kPi * s.steps[j].f_hz);
    EXPECT_DOUBLE_EQ(f.lines[j].freq_hz, s.steps[j].f_hz);
    EXPECT_LT(rel(f.lines[j].value, h), 1e-9) << s.steps[j].f_hz << " Hz";
  }
}

// --- Welch H1 -------------------------------------------------------------------------------

// A well-damped plant for the H1 checks (leakage of a sharp resonance would be a second effect):
// 1/(s/wc + 1), wc = 2 pi 300 Hz, 2.5 samples of dead time, discretized by hal exactly.
hal::DelayedLti lowpass() {
  const double wc = 2.0 * kPi * 300.0;
  return hal::DelayedLti::discretize(
      realize(TransferFunction(Polynomial{1.0}, Polynomial{1.0, 1.0 / wc})), 2.5 * kT, kT);
}

struct WhiteRun {
  test::Record r;
  hal::DelayedLti plant = lowpass();
};

WhiteRun white_open_loop(long n, double noise_rms, std::uint64_t seed) {
  WhiteRun w;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  hal::DelayedLti& p = w.plant;
  const test::PlantIo io{[&p] { return p.output(); }, [&p](double u) { p.step(u); }};
  w.r =
      test::run_loop(io, nullptr, [&](long) { return normal(rng); }, n, {noise_rms, 0.0, seed + 1});
  return w;
}

TEST(WelchH1, CoherenceIsOneWithoutNoiseAndTheEstimateIsThePlant) {
  const WhiteRun w = white_open_loop(1L << 18, 0.0, 5);
  WelchOptions o;
  o.sample_rate_hz = kFs;
  o.segment_samples = 1024;
  o.start_sample = 100;
  const Frf f = estimate_h1(w.r.d, w.r.u, w.r.y, o);
  EXPECT_EQ(f.averages, (262144 - 100 - 1024) / 512 + 1);
  double worst_coh = 1.0, worst = 0.0;
  for (const FrfLine& l : f.lines) {
    if (l.freq_hz > 3000.0) continue;
    worst_coh = std::min(worst_coh, l.coherence_y);
    worst = std::max(worst, rel(l.value, test::discrete_response(w.plant, 2.0 * kPi * l.freq_hz)));
    EXPECT_NEAR(l.coherence_u, 1.0, 1e-12);  // u = d
  }
  // Not exactly 1: a segment's y also holds the response to d from before the segment (the
  // plant's memory, ~ 1/wc = 0.5 ms = 11 samples, against 1024).
  EXPECT_GT(worst_coh, 0.99);
  EXPECT_LT(worst, 0.01);
  EXPECT_EQ(f.lines.front().bin, 2);  // the mean removed still reaches bin 1 (frf.hpp)
  // Without detrending, bin 1 is reported and as good (d and y have zero mean here).
  o.detrend_mean = false;
  const Frf g = estimate_h1(w.r.d, w.r.u, w.r.y, o);
  EXPECT_EQ(g.lines.front().bin, 1);
  EXPECT_LT(rel(g.lines.front().value,
                test::discrete_response(w.plant, 2.0 * kPi * g.lines.front().freq_hz)),
            0.01);
}

TEST(WelchH1, CoherenceFollowsSnrOverOnePlusSnrForOutputNoise) {
  const double sigma_n = 0.3;  // d has unit variance: SNR = |H|^2 / 0.09, 11 at DC, < 1 near 1 kHz
  const WhiteRun w = white_open_loop(1L << 20, sigma_n, 9);
  WelchOptions o;
  o.sample_rate_hz = kFs;
  o.segment_samples = 1024;
  o.start_sample = 100;
  const Frf f = estimate_h1(w.r.d, w.r.u, w.r.y, o);
  // Groups of 10 adjacent bins (19.5 Hz each) up to 5 kHz: mean estimate vs mean theory.
  double worst = 0.0, snr_min = 1e9, snr_max = 0.0;
  double z2 = 0.0;
  int z_count = 0;
  for (std::size_t g = 0; g + 10 <= f.lines.size() && f.lines[g].freq_hz < 5000.0; g += 10) {
    double est = 0.0, theory = 0.0;
    for (std::size_t i = g; i < g + 10; ++i) {
      const FrfLine& l = f.lines[i];
      const Complex h = test::discrete_response(w.plant, 2.0 * kPi * l.freq_hz);
      const double snr = std::norm(h) / (sigma_n * sigma_n);
      snr_min = std::min(snr_min, snr);
      snr_max = std::max(snr_max, snr);
      est += l.coherence_y / 10.0;
      theory += snr / (1.0 + snr) / 10.0;
      const Complex e = l.value - h;
      z2 += e.real() * e.real() / (l.std.real() * l.std.real()) +
            e.imag() * e.imag() / (l.std.imag() * l.std.imag());
      z_count += 2;
    }
    worst = std::max(worst, std::abs(est - theory));
  }
  EXPECT_LT(snr_min, 0.5);  // the range covers coherence from ~0.3 to ~0.9
  EXPECT_GT(snr_max, 10.0);
  EXPECT_LT(worst, 0.02);
  // The H1 std describes the actual error: mean squared normalized error ~ 1.
  const double chi2 = z2 / z_count;
  EXPECT_GT(chi2, 1.0 / 1.5);
  EXPECT_LT(chi2, 1.5);
}

TEST(WelchH1, ClosedLoopEstimateIsThePlantNotTheLoop) {
  // FSM closed loop, white d at the plant input (no noise): S_dy / S_du is the plant P, not the
  // closed-loop response P S = S_dy / S_dd (which differs from P by S, up to 6 dB here).
  FsmLoop loop;
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal(0.0, 0.02);
  loop.fsm.reset();
  loop.ctrl.reset();
  const test::Record r =
      test::run_loop(loop.io, &loop.ctrl, [&](long) { return normal(rng); }, 1L << 19, {});
  WelchOptions o;
  o.sample_rate_hz = kFs;
  o.segment_samples = 8192;
  o.start_sample = 20000;
  const Frf f = estimate_h1(r.d, r.u, r.y, o);
  double worst = 0.0;
  for (const FrfLine& l : f.lines) {
    if (l.freq_hz < 100.0 || l.freq_hz > 2000.0) continue;
    worst = std::max(
        worst, rel(l.value, test::discrete_response(loop.fsm.axis(0), 2.0 * kPi * l.freq_hz)));
  }
  EXPECT_LT(worst, 0.01);
}

TEST(WelchH1, AnInvalidSegmentIsLeftOut) {
  const WhiteRun w = white_open_loop(1L << 14, 0.0, 5);
  WelchOptions o;
  o.sample_rate_hz = kFs;
  o.segment_samples = 1024;
  std::vector<std::size_t> lost{5000};  // in segments 8 (4096..5119) and 9 (4608..5631)
  o.validity.invalid = lost;
  const Frf f = estimate_h1(w.r.d, w.r.u, w.r.y, o);
  EXPECT_EQ(f.excluded, (std::vector<int>{8, 9}));
  EXPECT_EQ(f.averages, (16384 - 1024) / 512 + 1 - 2);
}

}  // namespace
}  // namespace nanoloop::controllers::ident
