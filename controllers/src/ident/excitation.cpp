#include "nanoloop/controllers/ident/excitation.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <numbers>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>

#include "fft.hpp"

namespace nanoloop::controllers::ident {
namespace {

constexpr double kPi = std::numbers::pi;

[[noreturn]] void bad(const std::string& where, const std::string& field, double value,
                      const std::string& allowed) {
  std::ostringstream os;
  os << where << "." << field << " = " << value << ": " << allowed;
  throw std::invalid_argument(os.str());
}

void check_rate(const std::string& where, double fs) {
  if (!(fs > 0.0) || !std::isfinite(fs)) bad(where, "sample_rate_hz", fs, "must be finite and > 0");
}

/// The unit-amplitude table for given phases, and the Lp objective with its gradient.
class Synthesis {
 public:
  Synthesis(int N, const std::vector<int>& bins)
      : N_(N), bins_(bins), ifft_(static_cast<std::size_t>(N)), fft_(static_cast<std::size_t>(N)) {}

  std::span<const double> table(const std::vector<double>& phi) {
    std::span<detail::Complex> X = ifft_.input();
    std::fill(X.begin(), X.end(), detail::Complex(0.0, 0.0));
    for (std::size_t i = 0; i < bins_.size(); ++i)
      X[static_cast<std::size_t>(bins_[i])] = std::polar(0.5, phi[i]);
    ifft_.execute();
    return ifft_.output();
  }

  /// F = ln mean((x/rms)^p) for even p, and dF/dphi in grad if non-null. The rms is fixed by the
  /// amplitudes (Parseval): sqrt(L/2) for unit lines.
  double objective(const std::vector<double>& phi, int p, std::vector<double>* grad) {
    const std::span<const double> x = table(phi);
    const double inv_rms = 1.0 / std::sqrt(static_cast<double>(bins_.size()) / 2.0);
    double mean = 0.0;
    std::span<double> g = fft_.input();
    for (std::size_t n = 0; n < x.size(); ++n) {
      const double a = x[n] * inv_rms;
      double q = 1.0;  // a^(p-2) = (a^2)^(p/2-1), by squaring
      double b = a * a;
      for (int e = p / 2 - 1; e != 0; e >>= 1) {
        if ((e & 1) != 0) q *= b;
        b *= b;
      }
      mean += q * a * a;
      g[n] = q * a;  // a^(p-1)
    }
    mean /= N_;
    if (grad != nullptr) {
      // x_n = sum_i cos(2 pi k_i n / N + phi_i), so dx_n/dphi_i = -sin(...) and
      // dF/dphi_i = -(p / (N mean rms)) Im(e^{j phi_i} conj(G[k_i])), G the DFT of a^(p-1).
      fft_.execute();
      const std::span<const detail::Complex> G = fft_.output();
      const double k = -static_cast<double>(p) * inv_rms / (static_cast<double>(N_) * mean);
      for (std::size_t i = 0; i < bins_.size(); ++i)
        (*grad)[i] = k * std::imag(std::polar(1.0, phi[i]) *
                                   std::conj(G[static_cast<std::size_t>(bins_[i])]));
    }
    return std::log(mean);
  }

 private:
  int N_;
  const std::vector<int>& bins_;
  detail::InverseRealFft ifft_;
  detail::RealFft fft_;
};

double crest_of(std::span<const double> x) {
  double peak = 0.0, sum2 = 0.0;
  for (const double v : x) {
    peak = std::max(peak, std::abs(v));
    sum2 += v * v;
  }
  return peak / std::sqrt(sum2 / static_cast<double>(x.size()));
}

/// Polak-Ribiere conjugate gradient with Armijo backtracking on the Lp objective, p doubling
/// from 4 to 128 (header). Returns the phases of the lowest crest factor seen.
std::vector<double> minimize_crest_factor(Synthesis& syn, std::vector<double> phi) {
  const std::size_t L = phi.size();
  std::vector<double> best = phi;
  double best_crest = crest_of(syn.table(phi));
  std::vector<double> g(L), g_prev(L), dir(L), trial(L);
  for (int p = 4; p <= 128; p *= 2) {
    double f = syn.objective(phi, p, &g);
    for (std::size_t i = 0; i < L; ++i) dir[i] = -g[i];
    double step = 1.0;
    for (int it = 0; it < 60; ++it) {
      double slope = 0.0;
      for (std::size_t i = 0; i < L; ++i) slope += g[i] * dir[i];
      if (slope >= 0.0) {  // not a descent direction: restart along the gradient
        slope = 0.0;
        for (std::size_t i = 0; i < L; ++i) {
          dir[i] = -g[i];
          slope -= g[i] * g[i];
        }
      }
      if (slope == 0.0) break;
      double t = step, f_new = f;
      for (int back = 0; back < 40; ++back, t *= 0.5) {
        for (std::size_t i = 0; i < L; ++i) trial[i] = phi[i] + t * dir[i];
        f_new = syn.objective(trial, p, nullptr);
        if (f_new <= f + 1e-4 * t * slope) break;
      }
      if (!(f_new < f)) break;
      phi = trial;
      g_prev = g;
      f = syn.objective(phi, p, &g);
      const double c = crest_of(syn.table(phi));
      if (c < best_crest) {
        best_crest = c;
        best = phi;
      }
      double num = 0.0, den = 0.0;
      for (std::size_t i = 0; i < L; ++i) {
        num += g[i] * (g[i] - g_prev[i]);
        den += g_prev[i] * g_prev[i];
      }
      const double beta = den > 0.0 ? std::max(0.0, num / den) : 0.0;
      for (std::size_t i = 0; i < L; ++i) dir[i] = -g[i] + beta * dir[i];
      step = 2.0 * t;
    }
  }
  for (double& v : best) v = std::remainder(v, 2.0 * kPi);
  return best;
}

}  // namespace

// --- multisine -------------------------------------------------------------------------------

void MultisineSpec::validate() const {
  const std::string w = "multisine";
  check_rate(w, sample_rate_hz);
  if (period_samples < 4) bad(w, "period_samples", period_samples, "must be >= 4");
  if (lines < 0) bad(w, "lines", lines, "must be >= 0");
  if (lines == 0 && extra_bins.empty()) bad(w, "lines", lines, "must be >= 1 (or give extra_bins)");
  if (lines > 0) {
    if (!(f_min_hz > 0.0) || !std::isfinite(f_min_hz)) bad(w, "f_min_hz", f_min_hz, "must be > 0");
    if (!(f_max_hz >= f_min_hz) || !std::isfinite(f_max_hz))
      bad(w, "f_max_hz", f_max_hz, "must be >= f_min_hz (" + std::to_string(f_min_hz) + ")");
    if (f_max_hz >= sample_rate_hz / 2.0)
      bad(w, "f_max_hz", f_max_hz,
          "must be below fs/2 = " + std::to_string(sample_rate_hz / 2.0) + " Hz");
    if (lines > 1 && f_max_hz == f_min_hz)
      bad(w, "f_max_hz", f_max_hz, "must be > f_min_hz for more than one line");
  }
  const int kmax = (period_samples - 1) / 2;  // largest k < N/2
  for (const int k : extra_bins) {
    if (k < 1 || k > kmax)
      bad(w, "extra_bins[]", k, "must be in 1.." + std::to_string(kmax) + " (0 < k < N/2)");
  }
  if (!(amplitude > 0.0) || !std::isfinite(amplitude))
    bad(w, "amplitude", amplitude, "must be > 0");
}

Multisine design_multisine(const MultisineSpec& spec) {
  spec.validate();
  const int N = spec.period_samples;
  const double fs = spec.sample_rate_hz;
  const double per_bin = static_cast<double>(N) / fs;  // bins per Hz
  std::vector<int> bins;
  if (spec.lines > 0) {
    const int top = (N - 1) / 2;
    const int kmin = std::max(1, static_cast<int>(std::ceil(spec.f_min_hz * per_bin - 1e-9)));
    const int kmax = std::min(top, static_cast<int>(std::floor(spec.f_max_hz * per_bin + 1e-9)));
    const int L = spec.lines;
    if (kmax < kmin || kmax - kmin + 1 < L) {
      std::ostringstream os;
      os << L << " lines do not fit between f_min_hz = " << spec.f_min_hz
         << " and f_max_hz = " << spec.f_max_hz << " at the line spacing fs/N = " << fs / N
         << " Hz (" << std::max(0, kmax - kmin + 1) << " bins available); lengthen period_samples";
      throw std::invalid_argument("multisine.lines: " + os.str());
    }
    std::vector<int> k(static_cast<std::size_t>(L));
    for (int j = 0; j < L; ++j) {
      const double f = L == 1 ? spec.f_min_hz
                              : spec.f_min_hz * std::pow(spec.f_max_hz / spec.f_min_hz,
                                                         static_cast<double>(j) / (L - 1));
      k[static_cast<std::size_t>(j)] =
          std::clamp(static_cast<int>(std::lround(f * per_bin)), kmin, kmax);
    }
    // Distinct: push collisions up, then pull the top back under kmax (fits, checked above).
    for (std::size_t j = 1; j < k.size(); ++j) k[j] = std::max(k[j], k[j - 1] + 1);
    k.back() = std::min(k.back(), kmax);
    for (std::size_t j = k.size() - 1; j-- > 0;) k[j] = std::min(k[j], k[j + 1] - 1);
    bins = std::move(k);
  }
  bins.insert(bins.end(), spec.extra_bins.begin(), spec.extra_bins.end());
  std::sort(bins.begin(), bins.end());
  bins.erase(std::unique(bins.begin(), bins.end()), bins.end());

  const std::size_t L = bins.size();
  std::vector<double> phi(L, 0.0);
  if (spec.phase == MultisinePhase::kSchroeder) {
    // phi_i = phi_{i-1} - 2 pi (k_i - k_{i-1}) C_{i-1}, C_{i-1} = sum_{l<i} p_l = i / L:
    // the cumulative form of -2 pi sum_{l<i} (k_i - k_l) p_l (header). Reduced mod 1 turn
    // before multiplying by 2 pi to keep the digits.
    double turns = 0.0;
    for (std::size_t i = 1; i < L; ++i) {
      const double dk = static_cast<double>(bins[i] - bins[i - 1]);
      turns = std::fmod(turns - dk * static_cast<double>(i) / static_cast<double>(L), 1.0);
      phi[i] = 2.0 * kPi * turns;
    }
  } else if (spec.phase == MultisinePhase::kRandom) {
    std::mt19937_64 rng(spec.seed);
    std::uniform_real_distribution<double> u(0.0, 2.0 * kPi);
    for (double& p : phi) p = u(rng);
  }

  // Unit line amplitude: X[k] = e^{j phi} / 2 gives x[n] = cos(2 pi k n / N + phi) through the
  // unnormalized c2r transform (the conjugate bin N - k supplies the other half).
  Synthesis syn(N, bins);
  if (spec.phase == MultisinePhase::kSchroeder && spec.minimize_crest && L > 1)
    phi = minimize_crest_factor(syn, phi);
  const std::span<const double> x = syn.table(phi);

  double peak = 0.0;
  double sum2 = 0.0;
  for (const double v : x) {
    peak = std::max(peak, std::abs(v));
    sum2 += v * v;
  }
  const double rms = std::sqrt(sum2 / N);
  const double a = spec.amplitude / (spec.amplitude_kind == AmplitudeKind::kPeak ? peak : rms);

  Multisine m;
  m.table.resize(static_cast<std::size_t>(N));
  for (std::size_t n = 0; n < m.table.size(); ++n) m.table[n] = a * x[n];
  m.bins = bins;
  m.freqs_hz.reserve(L);
  for (const int k : bins) m.freqs_hz.push_back(k / per_bin);
  m.phases_rad = phi;
  m.period_samples = N;
  m.sample_rate_hz = fs;
  m.line_amplitude = a;
  m.peak = a * peak;
  m.rms = a * rms;
  m.crest_factor = peak / rms;
  return m;
}

// --- stepped sine ----------------------------------------------------------------------------

void SteppedSineSpec::validate() const {
  const std::string w = "stepped_sine";
  check_rate(w, sample_rate_hz);
  if (frequencies_hz.empty()) bad(w, "frequencies_hz", 0, "needs at least one frequency");
  if (static_cast<int>(frequencies_hz.size()) > kMaxSteppedSineSteps)
    bad(w, "frequencies_hz", static_cast<double>(frequencies_hz.size()),
        "at most " + std::to_string(kMaxSteppedSineSteps) + " frequencies");
  for (const double f : frequencies_hz) {
    if (!(f > 0.0) || !(f < sample_rate_hz / 2.0))
      bad(w, "frequencies_hz[]", f,
          "must be in (0, fs/2 = " + std::to_string(sample_rate_hz / 2.0) + ") Hz");
  }
  if (!(amplitude > 0.0) || !std::isfinite(amplitude))
    bad(w, "amplitude", amplitude, "must be > 0");
  if (settle_cycles < 0) bad(w, "settle_cycles", settle_cycles, "must be >= 0");
  if (measure_cycles < 1) bad(w, "measure_cycles", measure_cycles, "must be >= 1");
  if (blocks < 1) bad(w, "blocks", blocks, "must be >= 1");
}

SteppedSine design_stepped_sine(const SteppedSineSpec& spec) {
  spec.validate();
  const double fs = spec.sample_rate_hz;
  SteppedSine out;
  out.sample_rate_hz = fs;
  out.amplitude = spec.amplitude;
  SteppedSineGenerator& g = out.generator;
  g.amplitude = spec.amplitude;
  long t = 0;
  for (const double f : spec.frequencies_hz) {
    SteppedSineStep s;
    s.requested_hz = f;
    s.cycles_per_block = spec.measure_cycles;
    // A block of B samples holding exactly c cycles: f = c fs / B; at least 3 samples per cycle
    // keeps the snapped frequency below fs/2.
    s.block_samples = std::max(std::lround(spec.measure_cycles * fs / f),
                               static_cast<long>(spec.measure_cycles) * 3L);
    s.f_hz = spec.measure_cycles * fs / static_cast<double>(s.block_samples);
    s.blocks = spec.blocks;
    s.start = t;
    s.settle_samples = std::lround(spec.settle_cycles * fs / s.f_hz);
    s.measure_start = t + s.settle_samples;
    t = s.end();
    out.steps.push_back(s);
    SteppedSineGenerator::Step& gs = g.steps[static_cast<std::size_t>(g.step_count++)];
    gs.length = s.end() - s.start;
    gs.cos_w = std::cos(2.0 * kPi * s.f_hz / fs);
    gs.sin_w = std::sin(2.0 * kPi * s.f_hz / fs);
  }
  out.total_samples = t;
  g.reset();
  return out;
}

// --- log chirp -------------------------------------------------------------------------------

void LogChirpSpec::validate() const {
  const std::string w = "log_chirp";
  check_rate(w, sample_rate_hz);
  const double nyq = sample_rate_hz / 2.0;
  if (!(f0_hz > 0.0) || !(f0_hz < nyq))
    bad(w, "f0_hz", f0_hz, "must be in (0, fs/2 = " + std::to_string(nyq) + ") Hz");
  if (!(f1_hz > 0.0) || !(f1_hz < nyq))
    bad(w, "f1_hz", f1_hz, "must be in (0, fs/2 = " + std::to_string(nyq) + ") Hz");
  if (f1_hz == f0_hz) bad(w, "f1_hz", f1_hz, "must differ from f0_hz");
  if (!(duration_s * sample_rate_hz >= 2.0) || !std::isfinite(duration_s))
    bad(w, "duration_s", duration_s, "must be at least two samples long");
  if (!(amplitude > 0.0) || !std::isfinite(amplitude))
    bad(w, "amplitude", amplitude, "must be > 0");
}

LogChirpGenerator design_log_chirp(const LogChirpSpec& spec) {
  spec.validate();
  const double k = spec.f1_hz / spec.f0_hz;
  LogChirpGenerator g;
  g.amplitude = spec.amplitude;
  g.phase_scale = 2.0 * kPi * spec.f0_hz * spec.duration_s / std::log(k);
  g.ratio = std::pow(k, 1.0 / (spec.sample_rate_hz * spec.duration_s));
  g.samples = std::lround(spec.duration_s * spec.sample_rate_hz);
  return g;
}

double LogChirpGenerator::next() noexcept {
  if (n >= samples) return 0.0;
  const double out = amplitude * std::sin(phase_scale * (g - 1.0));
  g *= ratio;
  ++n;
  return out;
}

double LogChirpGenerator::frequency_hz(long sample, double sample_rate_hz) const noexcept {
  // f = (1 / 2 pi) d phi / dt = phase_scale ln(k) / (2 pi D) g = f0 g, with ln(k)/D = fs ln(ratio).
  return phase_scale * sample_rate_hz * std::log(ratio) / (2.0 * kPi) *
         std::pow(ratio, static_cast<double>(sample));
}

// --- PRBS ------------------------------------------------------------------------------------

namespace {

// Taps of maximum-length Fibonacci LFSRs (exponents of a primitive feedback polynomial; the
// register's bit p, counted 1..n from the input end, feeds back), orders 2..24. Source: the
// table in Xilinx XAPP052 (Alfke 1996, "Efficient shift registers, LFSR counters, and long
// pseudo-random sequence generators"); the unit tests run each register through its whole
// period 2^n - 1 to check it.
struct Taps {
  int n;
  std::array<int, 4> t;  // 0 = unused
};
constexpr std::array<Taps, 23> kTaps{{
    {2, {2, 1, 0, 0}},    {3, {3, 2, 0, 0}},    {4, {4, 3, 0, 0}},      {5, {5, 3, 0, 0}},
    {6, {6, 5, 0, 0}},    {7, {7, 6, 0, 0}},    {8, {8, 6, 5, 4}},      {9, {9, 5, 0, 0}},
    {10, {10, 7, 0, 0}},  {11, {11, 9, 0, 0}},  {12, {12, 6, 4, 1}},    {13, {13, 4, 3, 1}},
    {14, {14, 5, 3, 1}},  {15, {15, 14, 0, 0}}, {16, {16, 15, 13, 4}},  {17, {17, 14, 0, 0}},
    {18, {18, 11, 0, 0}}, {19, {19, 6, 2, 1}},  {20, {20, 17, 0, 0}},   {21, {21, 19, 0, 0}},
    {22, {22, 21, 0, 0}}, {23, {23, 18, 0, 0}}, {24, {24, 23, 22, 17}},
}};

}  // namespace

void PrbsSpec::validate() const {
  const std::string w = "prbs";
  if (order < kMinPrbsOrder || order > kMaxPrbsOrder)
    bad(w, "order", order,
        "must be in " + std::to_string(kMinPrbsOrder) + ".." + std::to_string(kMaxPrbsOrder));
  if (!(amplitude > 0.0) || !std::isfinite(amplitude))
    bad(w, "amplitude", amplitude, "must be > 0");
  if (divider < 1) bad(w, "divider", divider, "must be >= 1");
}

PrbsGenerator design_prbs(const PrbsSpec& spec) {
  spec.validate();
  PrbsGenerator g;
  g.order = spec.order;
  g.divider = spec.divider;
  g.amplitude = spec.amplitude;
  const Taps& taps = kTaps[static_cast<std::size_t>(spec.order - kMinPrbsOrder)];
  // Shifting right, tap p (1 = input end) is bit n - p of the state (bit 0 leaves next).
  for (const int p : taps.t) {
    if (p > 0) g.mask |= 1U << static_cast<unsigned>(spec.order - p);
  }
  g.reset();
  return g;
}

void PrbsGenerator::reset() noexcept {
  state = (1U << static_cast<unsigned>(order)) - 1U;
  count = 0;
}

double PrbsGenerator::next() noexcept {
  const double out = (state & 1U) != 0U ? amplitude : -amplitude;
  if (++count >= divider) {
    count = 0;
    const std::uint32_t bit = static_cast<std::uint32_t>(std::popcount(state & mask)) & 1U;
    state = (state >> 1U) | (bit << static_cast<unsigned>(order - 1));
  }
  return out;
}

}  // namespace nanoloop::controllers::ident
