// Excitation design: what each signal must be, from its definition.
//  - multisine: a sum of equal cosines on distinct DFT bins of the period, so the DFT of one
//    period is a N/2 on those bins and exactly nothing elsewhere; zero phases have the crest
//    factor sqrt(2 L) (peak L a at n = 0, rms a sqrt(L/2)); Schroeder's phases keep it low.
//  - stepped sine: every measured block holds a whole number of cycles and of samples, and the
//    generator is the sine of its definition.
//  - log chirp: phase 2 pi f0 D / ln(k) (k^(t/D) - 1) (the integral of f0 k^(t/D)).
//  - PRBS: a maximum-length sequence has period 2^n - 1, 2^(n-1) ones, and a two-valued circular
//    autocorrelation (N a^2 at lag 0, -a^2 elsewhere), hence |X(k)|^2 = a^2 (N + 1) for k != 0
//    (Golomb, Shift Register Sequences, 1967; Godfrey, Perturbation Signals for System
//    Identification, 1993).
//  - the generators run allocation-free (counted with nanoloop::alloc_counter).

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <numbers>
#include <stdexcept>
#include <type_traits>
#include <vector>

#include "nanoloop/controllers/ident/excitation.hpp"
#include "nanoloop/daemon/rt/alloc_counter.hpp"

namespace nanoloop::controllers::ident {
namespace {

using Complex = std::complex<double>;
constexpr double kPi = std::numbers::pi;

/// Direct DFT of x at bin k (O(N), no FFT: the reference the FFT-built table is checked with),
/// with the argument reduced exactly (k n mod N) and long double sums.
Complex dft(const std::vector<double>& x, long k) {
  const auto N = static_cast<long>(x.size());
  static std::vector<Complex> twiddle;
  if (twiddle.size() != x.size()) {
    twiddle.resize(x.size());
    for (long m = 0; m < N; ++m)
      twiddle[static_cast<std::size_t>(m)] =
          std::polar(1.0, -2.0 * kPi * static_cast<double>(m) / static_cast<double>(N));
  }
  long double re = 0.0L, im = 0.0L;
  for (long n = 0; n < N; ++n) {
    const Complex w = twiddle[static_cast<std::size_t>((k * n) % N)];
    re += x[static_cast<std::size_t>(n)] * w.real();
    im += x[static_cast<std::size_t>(n)] * w.imag();
  }
  return {static_cast<double>(re), static_cast<double>(im)};
}

MultisineSpec fsm_multisine(int lines, MultisinePhase phase) {
  MultisineSpec s;
  s.sample_rate_hz = 20e3;
  s.period_samples = 20000;  // 1 Hz lines
  s.f_min_hz = 2.0;
  s.f_max_hz = 2000.0;
  s.lines = lines;
  s.amplitude = 0.1;
  s.amplitude_kind = AmplitudeKind::kRms;
  s.phase = phase;
  return s;
}

// --- multisine -----------------------------------------------------------------------------

TEST(Multisine, TableEnergyIsOnlyOnTheExcitedBins) {
  const Multisine m = design_multisine(fsm_multisine(50, MultisinePhase::kSchroeder));
  ASSERT_EQ(m.bins.size(), 50U);
  ASSERT_EQ(m.table.size(), 20000U);
  const double line = m.line_amplitude * m.period_samples / 2.0;  // |X(k)| of a cos of amplitude a
  std::vector<bool> excited(m.table.size() / 2 + 1, false);
  for (const int k : m.bins) excited[static_cast<std::size_t>(k)] = true;
  // Every bin of the half spectrum, by direct DFT: |X| = a N / 2 on the lines, < 1e-12 of that
  // elsewhere (DC and Nyquist included).
  double worst_off = 0.0, worst_on = 0.0;
  for (long k = 0; k <= 10000; k += (k < 2100 ? 1 : 37)) {
    const double a = std::abs(dft(m.table, k));
    if (excited[static_cast<std::size_t>(k)]) {
      worst_on = std::max(worst_on, std::abs(a - line) / line);
    } else {
      worst_off = std::max(worst_off, a / line);
    }
  }
  EXPECT_LT(worst_on, 1e-12);
  EXPECT_LT(worst_off, 1e-12);
  // The phases are the designed ones: X(k) = a N/2 e^{j phi}.
  for (std::size_t i = 0; i < m.bins.size(); i += 7) {
    const Complex X = dft(m.table, m.bins[i]);
    EXPECT_NEAR(std::abs(std::arg(X * std::polar(1.0, -m.phases_rad[i]))), 0.0, 1e-12);
  }
}

TEST(Multisine, LinesAreDistinctLogSpacedBinsInsideTheBand) {
  const Multisine m = design_multisine(fsm_multisine(150, MultisinePhase::kSchroeder));
  ASSERT_EQ(m.bins.size(), 150U);
  EXPECT_GE(m.freqs_hz.front(), 2.0);
  EXPECT_LE(m.freqs_hz.back(), 2000.0);
  for (std::size_t i = 1; i < m.bins.size(); ++i) EXPECT_GT(m.bins[i], m.bins[i - 1]);
  for (std::size_t i = 0; i < m.bins.size(); ++i)
    EXPECT_DOUBLE_EQ(m.freqs_hz[i], m.bins[i] * 20e3 / 20000.0);
  // Above the crowded low end the lines follow the log grid f_j = 2 * 1000^(j/149) to half a bin.
  for (std::size_t j = 100; j < 150; ++j) {
    const double f = 2.0 * std::pow(1000.0, static_cast<double>(j) / 149.0);
    EXPECT_NEAR(m.freqs_hz[j], f, 0.5) << "line " << j;
  }
  EXPECT_EQ(m.bins.front(), 2);
  EXPECT_EQ(m.bins.back(), 2000);
}

TEST(Multisine, ZeroPhaseCrestFactorIsSqrtTwoL) {
  const Multisine m = design_multisine(fsm_multisine(50, MultisinePhase::kZero));
  EXPECT_NEAR(m.crest_factor, std::sqrt(2.0 * 50.0), 1e-9);
}

TEST(Multisine, SchroederPhasesAloneGiveACrestFactorBelowTwoForHarmonics) {
  // Schroeder's own case: 50 consecutive harmonics (1..50 Hz on 1 Hz bins), flat spectrum.
  MultisineSpec h = fsm_multisine(50, MultisinePhase::kSchroeder);
  h.f_min_hz = 1.0;
  h.f_max_hz = 50.0;
  h.minimize_crest = false;
  const Multisine s = design_multisine(h);
  ASSERT_EQ(s.bins.back() - s.bins.front(), 49);
  EXPECT_LT(s.crest_factor, 2.0);
  // The reported crest factor is the table's own peak / rms.
  double peak = 0.0, sum2 = 0.0;
  for (const double v : s.table) {
    peak = std::max(peak, std::abs(v));
    sum2 += v * v;
  }
  EXPECT_NEAR(s.crest_factor, peak / std::sqrt(sum2 / static_cast<double>(s.table.size())), 1e-12);
}

TEST(Multisine, LogSpacedLinesGetALowCrestFactorFromTheMinimization) {
  // 50 log-spaced lines 5 Hz..2 kHz on 5 Hz bins (N = 4000 at 20 kHz): zero phase sqrt(100) = 10.
  MultisineSpec m = fsm_multisine(50, MultisinePhase::kSchroeder);
  m.period_samples = 4000;
  m.f_min_hz = 5.0;
  m.minimize_crest = false;
  const double schroeder = design_multisine(m).crest_factor;
  m.minimize_crest = true;
  const double minimized = design_multisine(m).crest_factor;
  EXPECT_LT(minimized, 2.0);
  EXPECT_LT(minimized, schroeder);
  // 50 lines 2 Hz..2 kHz on 1 Hz bins (the low end is 30 consecutive bins, the top sparse).
  const double dense = design_multisine(fsm_multisine(50, MultisinePhase::kSchroeder)).crest_factor;
  EXPECT_LT(dense, 2.5);
  // 200 lines on the same grid.
  EXPECT_LT(design_multisine(fsm_multisine(200, MultisinePhase::kSchroeder)).crest_factor, 2.0);
}

TEST(Multisine, AmplitudeIsPeakOrRmsAsAsked) {
  MultisineSpec s = fsm_multisine(50, MultisinePhase::kSchroeder);
  s.amplitude = 0.3;
  s.amplitude_kind = AmplitudeKind::kPeak;
  const Multisine p = design_multisine(s);
  EXPECT_NEAR(*std::max_element(p.table.begin(), p.table.end(),
                                [](double a, double b) { return std::abs(a) < std::abs(b); }),
              0.3, 0.0);
  s.amplitude_kind = AmplitudeKind::kRms;
  const Multisine r = design_multisine(s);
  double sum2 = 0.0;
  for (const double v : r.table) sum2 += v * v;
  EXPECT_NEAR(std::sqrt(sum2 / static_cast<double>(r.table.size())), 0.3, 1e-14);
  // rms of L equal cosines = a sqrt(L/2).
  EXPECT_NEAR(r.line_amplitude, 0.3 / std::sqrt(25.0), 1e-14);
}

TEST(Multisine, RandomPhasesDependOnlyOnTheSeed) {
  MultisineSpec s = fsm_multisine(50, MultisinePhase::kRandom);
  s.seed = 7;
  const Multisine a = design_multisine(s);
  const Multisine b = design_multisine(s);
  s.seed = 8;
  const Multisine c = design_multisine(s);
  EXPECT_EQ(a.table, b.table);
  EXPECT_NE(a.phases_rad, c.phases_rad);
}

TEST(Multisine, ExtraBinsAreMergedOnce) {
  MultisineSpec s = fsm_multisine(10, MultisinePhase::kSchroeder);
  const Multisine base = design_multisine(s);
  s.extra_bins = {base.bins[3], 1500, 1501, 1502};
  const Multisine m = design_multisine(s);
  EXPECT_EQ(m.bins.size(), 13U);
  EXPECT_TRUE(std::is_sorted(m.bins.begin(), m.bins.end()));
}

TEST(Multisine, RefusesLinesThatDoNotFitAndNamesTheField) {
  MultisineSpec s = fsm_multisine(50, MultisinePhase::kSchroeder);
  s.f_max_hz = 40.0;  // 39 bins from 2 to 40 Hz
  try {
    (void)design_multisine(s);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("multisine.lines"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("39 bins"), std::string::npos) << e.what();
  }
  s = fsm_multisine(50, MultisinePhase::kSchroeder);
  s.f_max_hz = 10e3;
  EXPECT_THROW((void)design_multisine(s), std::invalid_argument);
  s = fsm_multisine(50, MultisinePhase::kSchroeder);
  s.amplitude = -1.0;
  EXPECT_THROW((void)design_multisine(s), std::invalid_argument);
  s = fsm_multisine(50, MultisinePhase::kSchroeder);
  s.extra_bins = {10000};  // N/2: not allowed
  EXPECT_THROW((void)design_multisine(s), std::invalid_argument);
}

// --- stepped sine --------------------------------------------------------------------------

TEST(SteppedSine, BlocksHoldWholeCyclesAndTheGeneratorIsTheSine) {
  SteppedSineSpec spec;
  spec.sample_rate_hz = 30e3;
  spec.frequencies_hz = {10.0, 333.3, 1234.5, 7000.0};
  spec.amplitude = 0.2;
  spec.settle_cycles = 5;
  spec.measure_cycles = 8;
  spec.blocks = 3;
  const SteppedSine s = design_stepped_sine(spec);
  ASSERT_EQ(s.steps.size(), 4U);
  long t = 0;
  for (const SteppedSineStep& st : s.steps) {
    EXPECT_EQ(st.start, t);
    // f = c fs / B exactly, and within half a block-bin of the request.
    EXPECT_DOUBLE_EQ(st.f_hz * static_cast<double>(st.block_samples) / 30e3, 8.0);
    EXPECT_LE(std::abs(st.f_hz - st.requested_hz),
              0.5 * 30e3 / static_cast<double>(st.block_samples) * 1.0000001);
    EXPECT_EQ(st.measure_start, st.start + st.settle_samples);
    t = st.end();
  }
  EXPECT_EQ(s.total_samples, t);
  SteppedSineGenerator g = s.generator;
  double worst = 0.0;
  for (long n = 0; n < s.total_samples; ++n) {
    const SteppedSineStep* st = nullptr;
    for (const SteppedSineStep& x : s.steps)
      if (n >= x.start && n < x.end()) st = &x;
    const double want =
        0.2 * std::sin(2.0 * kPi * st->f_hz * static_cast<double>(n - st->start) / 30e3);
    worst = std::max(worst, std::abs(g.next() - want));
  }
  EXPECT_LT(worst, 1e-12);
  EXPECT_TRUE(g.done());
  EXPECT_EQ(g.next(), 0.0);
}

TEST(SteppedSine, RefusesBadSpecs) {
  SteppedSineSpec spec;
  spec.sample_rate_hz = 30e3;
  spec.amplitude = 1.0;
  EXPECT_THROW((void)design_stepped_sine(spec), std::invalid_argument);  // no frequency
  spec.frequencies_hz = {20e3};
  EXPECT_THROW((void)design_stepped_sine(spec), std::invalid_argument);  // above fs/2
  spec.frequencies_hz.assign(kMaxSteppedSineSteps + 1, 100.0);
  EXPECT_THROW((void)design_stepped_sine(spec), std::invalid_argument);
}

// --- log chirp ------------------------------------------------------------------------------

TEST(LogChirp, FollowsTheExponentialSweepPhase) {
  LogChirpSpec spec{20e3, 1.0, 2000.0, 5.0, 0.05};
  LogChirpGenerator g = design_log_chirp(spec);
  EXPECT_EQ(g.samples, 100000);
  const double k = 2000.0;
  const double D = 5.0;
  double worst = 0.0;
  for (long n = 0; n < g.samples; ++n) {
    const double t = static_cast<double>(n) / 20e3;
    const double phi = 2.0 * kPi * 1.0 * D / std::log(k) * (std::pow(k, t / D) - 1.0);
    worst = std::max(worst, std::abs(g.next() - 0.05 * std::sin(phi)));
  }
  // Phase up to 2 pi D f1 / ln k = 9000 rad: the recurrence's n eps relative error gives < 1e-7.
  EXPECT_LT(worst, 0.05 * 1e-7);
  EXPECT_TRUE(g.done());
  EXPECT_EQ(g.next(), 0.0);
  EXPECT_NEAR(g.frequency_hz(0, 20e3), 1.0, 1e-12);
  EXPECT_NEAR(g.frequency_hz(100000, 20e3), 2000.0, 1e-8);
  EXPECT_THROW((void)design_log_chirp({20e3, 1.0, 1.0, 5.0, 0.05}), std::invalid_argument);
  EXPECT_THROW((void)design_log_chirp({20e3, 1.0, 12e3, 5.0, 0.05}), std::invalid_argument);
}

// --- PRBS ----------------------------------------------------------------------------------

TEST(Prbs, EveryOrderHasTheMaximumPeriodAndBalance) {
  for (int n = kMinPrbsOrder; n <= kMaxPrbsOrder; ++n) {
    PrbsGenerator g = design_prbs({n, 1.0, 1});
    const std::uint32_t start = g.state;
    const long N = (1L << n) - 1L;
    long ones = 0;
    long period = 0;
    for (long i = 1; i <= N; ++i) {
      ones += g.next() > 0.0 ? 1 : 0;
      if (g.state == start) {
        period = i;
        break;
      }
    }
    EXPECT_EQ(period, N) << "order " << n;
    EXPECT_EQ(ones, 1L << (n - 1)) << "order " << n;
  }
}

TEST(Prbs, AutocorrelationIsTwoValuedAndTheSpectrumFlat) {
  const int n = 8;
  const long N = 255;
  PrbsGenerator g = design_prbs({n, 0.5, 1});
  std::vector<double> x(static_cast<std::size_t>(N));
  for (double& v : x) v = g.next();
  for (long lag = 0; lag < N; ++lag) {
    double r = 0.0;
    for (long i = 0; i < N; ++i)
      r += x[static_cast<std::size_t>(i)] * x[static_cast<std::size_t>((i + lag) % N)];
    EXPECT_NEAR(r, lag == 0 ? N * 0.25 : -0.25, 1e-12) << "lag " << lag;
  }
  for (long k = 1; k < N; ++k) EXPECT_NEAR(std::norm(dft(x, k)), 0.25 * (N + 1), 1e-9);
}

TEST(Prbs, DividerHoldsEachBit) {
  PrbsGenerator a = design_prbs({7, 1.0, 1});
  PrbsGenerator b = design_prbs({7, 1.0, 3});
  EXPECT_EQ(b.period_samples(), 127L * 3L);
  for (int i = 0; i < 300; ++i) {
    const double bit = a.next();
    for (int j = 0; j < 3; ++j) EXPECT_EQ(b.next(), bit);
  }
  EXPECT_THROW((void)design_prbs({1, 1.0, 1}), std::invalid_argument);
  EXPECT_THROW((void)design_prbs({25, 1.0, 1}), std::invalid_argument);
  EXPECT_THROW((void)design_prbs({10, 1.0, 0}), std::invalid_argument);
}

// --- the RT side -------------------------------------------------------------------------------

static_assert(std::is_trivially_copyable_v<SteppedSineGenerator>);
static_assert(std::is_trivially_copyable_v<LogChirpGenerator>);
static_assert(std::is_trivially_copyable_v<PrbsGenerator>);
static_assert(noexcept(std::declval<SteppedSineGenerator&>().next()));
static_assert(noexcept(std::declval<LogChirpGenerator&>().next()));
static_assert(noexcept(std::declval<PrbsGenerator&>().next()));

TEST(Generators, NextNeverAllocates) {
  SteppedSineSpec ss;
  ss.sample_rate_hz = 20e3;
  ss.frequencies_hz = {10.0, 100.0, 1000.0};
  ss.amplitude = 1.0;
  SteppedSineGenerator s = design_stepped_sine(ss).generator;
  LogChirpGenerator c = design_log_chirp({20e3, 1.0, 1000.0, 2.0, 1.0});
  PrbsGenerator p = design_prbs({12, 1.0, 2});
  double sum = 0.0;
  daemon::rt::AllocCounts counts;
  {
    const daemon::rt::ScopedAllocCount count;
    for (int i = 0; i < 100000; ++i) sum += s.next() + c.next() + p.next();
    counts = count.counts();
  }
  EXPECT_EQ(counts.allocations, 0U);
  EXPECT_TRUE(std::isfinite(sum));
}

}  // namespace
}  // namespace nanoloop::controllers::ident
