#include "nanoloop/controllers/ident/frf.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>

#include "fft.hpp"

namespace nanoloop::controllers::ident {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

[[noreturn]] void bad(const std::string& where, const std::string& field, double value,
                      const std::string& allowed) {
  std::ostringstream os;
  os << where << "." << field << " = " << value << ": " << allowed;
  throw std::invalid_argument(os.str());
}

void check_signals(const char* where, std::span<const double> d, std::span<const double> u,
                   std::span<const double> y, bool need_d) {
  if (u.size() != y.size())
    throw std::invalid_argument(std::string(where) + ": u has " + std::to_string(u.size()) +
                                " samples and y " + std::to_string(y.size()) +
                                "; they must have the same length");
  if (need_d && d.empty()) throw std::invalid_argument(std::string(where) + ": d is required");
  if (!d.empty() && d.size() != u.size())
    throw std::invalid_argument(std::string(where) + ": d has " + std::to_string(d.size()) +
                                " samples and u " + std::to_string(u.size()) +
                                "; they must have the same length (or d empty)");
}

/// invalid[n] for every sample of the record.
std::vector<bool> invalid_samples(const SampleValidity& v, std::size_t n, const char* where) {
  std::vector<bool> bad_sample(n, false);
  if (!v.mask.empty()) {
    if (v.mask.size() != n)
      throw std::invalid_argument(std::string(where) + ": validity.mask has " +
                                  std::to_string(v.mask.size()) + " entries for " +
                                  std::to_string(n) + " samples");
    for (std::size_t i = 0; i < n; ++i) bad_sample[i] = v.mask[i] == 0;
  }
  for (const std::size_t i : v.invalid) {
    if (i < n) bad_sample[i] = true;
  }
  return bad_sample;
}

bool any_invalid(const std::vector<bool>& invalid, long from, long count) {
  const auto b = invalid.begin() + from;
  return std::find(b, b + count, true) != b + count;
}

/// Spectra of the usable periods at the lines: X[p * lines + i] for period p, line i.
struct PeriodSpectra {
  std::vector<Complex> D, U, Y;
  int periods = 0;
  int lines = 0;
  std::vector<int> excluded;
  [[nodiscard]] std::size_t at(int p, int i) const {
    return static_cast<std::size_t>(p) * static_cast<std::size_t>(lines) +
           static_cast<std::size_t>(i);
  }
};

PeriodSpectra transform_periods(std::span<const double> d, std::span<const double> u,
                                std::span<const double> y, const std::vector<bool>& invalid,
                                long start, long end, int N, int skip,
                                const std::vector<int>& bins) {
  PeriodSpectra s;
  s.lines = static_cast<int>(bins.size());
  const long total = (end - start) / N;
  detail::RealFft fft(static_cast<std::size_t>(N));
  const auto transform = [&](std::span<const double> x, long from, std::vector<Complex>& out) {
    std::copy_n(x.begin() + from, N, fft.input().begin());
    fft.execute();
    const std::span<const Complex> X = fft.output();
    for (const int k : bins) out.push_back(X[static_cast<std::size_t>(k)]);
  };
  for (long q = skip; q < total; ++q) {
    const long from = start + q * N;
    if (any_invalid(invalid, from, N)) {
      s.excluded.push_back(static_cast<int>(q));
      continue;
    }
    if (!d.empty()) transform(d, from, s.D);
    transform(u, from, s.U);
    transform(y, from, s.Y);
    ++s.periods;
  }
  return s;
}

/// R = mean(A) / mean(B) with the first-order covariance from the scatter of
/// e_p = (A_p - R B_p) / mean(B) (frf.hpp), the variance of the mean scaled by `inflation`.
void ratio(const std::vector<Complex>& A, const std::vector<Complex>& B, const PeriodSpectra& s,
           int line, double inflation, FrfLine& out) {
  const int M = s.periods;
  Complex a = 0.0, b = 0.0;
  for (int p = 0; p < M; ++p) {
    a += A[s.at(p, line)];
    b += B[s.at(p, line)];
  }
  a /= M;
  b /= M;
  const Complex R = a / b;
  out.value = R;
  if (M < 2) {
    out.std = {kNaN, kNaN};
    out.abs_std = kNaN;
    out.arg_std_rad = kNaN;
    return;
  }
  double crr = 0.0, cii = 0.0, cri = 0.0;
  for (int p = 0; p < M; ++p) {
    const Complex e = (A[s.at(p, line)] - R * B[s.at(p, line)]) / b;  // mean(e) = 0 exactly
    crr += e.real() * e.real();
    cii += e.imag() * e.imag();
    cri += e.real() * e.imag();
  }
  const double k = inflation / (static_cast<double>(M - 1) * static_cast<double>(M));
  crr *= k;
  cii *= k;
  cri *= k;
  out.std = {std::sqrt(crr), std::sqrt(cii)};
  const double phi = std::arg(R);
  const double c = std::cos(phi), sn = std::sin(phi);
  out.abs_std = std::sqrt(std::max(0.0, c * c * crr + 2.0 * c * sn * cri + sn * sn * cii));
  out.arg_std_rad =
      std::sqrt(std::max(0.0, sn * sn * crr - 2.0 * c * sn * cri + c * c * cii)) / std::abs(R);
}

/// gamma^2 between D and X over the periods: |sum conj(D) X|^2 / (sum |D|^2 sum |X|^2).
double coherence(const std::vector<Complex>& D, const std::vector<Complex>& X,
                 const PeriodSpectra& s, int line) {
  if (D.empty()) return kNaN;
  Complex dx = 0.0;
  double dd = 0.0, xx = 0.0;
  for (int p = 0; p < s.periods; ++p) {
    const Complex dp = D[s.at(p, line)];
    const Complex xp = X[s.at(p, line)];
    dx += std::conj(dp) * xp;
    dd += std::norm(dp);
    xx += std::norm(xp);
  }
  return std::norm(dx) / (dd * xx);
}

Frf make_frf(const PeriodSpectra& s, double fs, int N, const std::vector<int>& bins,
             const std::vector<Complex>& A, const std::vector<Complex>& B) {
  Frf f;
  f.sample_rate_hz = fs;
  f.averages = s.periods;
  f.excluded = s.excluded;
  f.lines.resize(bins.size());
  for (int i = 0; i < s.lines; ++i) {
    FrfLine& l = f.lines[static_cast<std::size_t>(i)];
    l.bin = bins[static_cast<std::size_t>(i)];
    l.freq_hz = l.bin * fs / N;
    ratio(A, B, s, i, 1.0, l);
    l.coherence_y = coherence(s.D, s.Y, s, i);
    l.coherence_u = coherence(s.D, s.U, s, i);
  }
  return f;
}

PeriodSpectra periodic_spectra(std::span<const double> d, std::span<const double> u,
                               std::span<const double> y, const PeriodicOptions& opt,
                               const char* where) {
  opt.validate();
  check_signals(where, d, u, y, false);
  const std::vector<bool> invalid = invalid_samples(opt.validity, u.size(), where);
  const auto n = static_cast<long>(u.size());
  const long whole = opt.start_sample >= n ? 0 : (n - opt.start_sample) / opt.period_samples;
  if (whole <= opt.transient_periods) {
    std::ostringstream os;
    os << where << ": the record holds " << whole << " whole periods of " << opt.period_samples
       << " samples after start_sample " << opt.start_sample
       << "; at least transient_periods + 1 = " << opt.transient_periods + 1 << " are needed";
    throw std::invalid_argument(os.str());
  }
  PeriodSpectra s = transform_periods(d, u, y, invalid, opt.start_sample, n, opt.period_samples,
                                      opt.transient_periods, opt.bins);
  if (s.periods == 0) {
    std::ostringstream os;
    os << where << ": every one of the " << whole - opt.transient_periods
       << " periods after the transient contains an invalid sample; nothing left to average";
    throw std::invalid_argument(os.str());
  }
  return s;
}

}  // namespace

void PeriodicOptions::validate() const {
  const std::string w = "periodic";
  if (!(sample_rate_hz > 0.0) || !std::isfinite(sample_rate_hz))
    bad(w, "sample_rate_hz", sample_rate_hz, "must be finite and > 0");
  if (period_samples < 4) bad(w, "period_samples", period_samples, "must be >= 4");
  if (bins.empty()) bad(w, "bins", 0, "needs at least one excited bin");
  const int kmax = (period_samples - 1) / 2;
  for (const int k : bins) {
    if (k < 1 || k > kmax)
      bad(w, "bins[]", k, "must be in 1.." + std::to_string(kmax) + " (0 < k < N/2)");
  }
  if (start_sample < 0) bad(w, "start_sample", static_cast<double>(start_sample), "must be >= 0");
  if (transient_periods < 0) bad(w, "transient_periods", transient_periods, "must be >= 0");
}

Frf estimate_periodic(std::span<const double> d, std::span<const double> u,
                      std::span<const double> y, const PeriodicOptions& opt) {
  const PeriodSpectra s = periodic_spectra(d, u, y, opt, "estimate_periodic");
  return make_frf(s, opt.sample_rate_hz, opt.period_samples, opt.bins, s.Y, s.U);
}

ClosedLoopFrf estimate_closed_loop(std::span<const double> d, std::span<const double> u,
                                   std::span<const double> y, const PeriodicOptions& opt) {
  check_signals("estimate_closed_loop", d, u, y, true);
  const PeriodSpectra s = periodic_spectra(d, u, y, opt, "estimate_closed_loop");
  std::vector<Complex> e(s.D.size());  // D - U
  for (std::size_t i = 0; i < e.size(); ++i) e[i] = s.D[i] - s.U[i];
  const double fs = opt.sample_rate_hz;
  const int N = opt.period_samples;
  ClosedLoopFrf r;
  r.plant = make_frf(s, fs, N, opt.bins, s.Y, s.U);
  r.sensitivity = make_frf(s, fs, N, opt.bins, s.U, s.D);
  r.complementary = make_frf(s, fs, N, opt.bins, e, s.D);
  r.loop_gain = make_frf(s, fs, N, opt.bins, e, s.U);
  r.process_sensitivity = make_frf(s, fs, N, opt.bins, s.Y, s.D);
  return r;
}

Frf estimate_stepped_sine(std::span<const double> d, std::span<const double> u,
                          std::span<const double> y, const SteppedSine& design,
                          const SampleValidity& validity) {
  check_signals("estimate_stepped_sine", d, u, y, false);
  const std::vector<bool> invalid = invalid_samples(validity, u.size(), "estimate_stepped_sine");
  const auto n = static_cast<long>(u.size());
  Frf f;
  f.sample_rate_hz = design.sample_rate_hz;
  int min_blocks = std::numeric_limits<int>::max();
  for (std::size_t j = 0; j < design.steps.size(); ++j) {
    const SteppedSineStep& st = design.steps[j];
    if (st.measure_start + st.block_samples > n) break;  // record ends before this step's data
    const long end = std::min(n, st.end());
    const std::vector<int> bins{st.cycles_per_block};
    const PeriodSpectra s = transform_periods(d, u, y, invalid, st.measure_start, end,
                                              static_cast<int>(st.block_samples), 0, bins);
    if (s.periods == 0) {
      f.excluded.push_back(static_cast<int>(j));
      continue;
    }
    Frf one =
        make_frf(s, design.sample_rate_hz, static_cast<int>(st.block_samples), bins, s.Y, s.U);
    one.lines[0].freq_hz = st.f_hz;
    f.lines.push_back(one.lines[0]);
    min_blocks = std::min(min_blocks, s.periods);
  }
  f.averages = f.lines.empty() ? 0 : min_blocks;
  std::sort(f.lines.begin(), f.lines.end(),
            [](const FrfLine& a, const FrfLine& b) { return a.freq_hz < b.freq_hz; });
  return f;
}

void WelchOptions::validate() const {
  const std::string w = "welch";
  if (!(sample_rate_hz > 0.0) || !std::isfinite(sample_rate_hz))
    bad(w, "sample_rate_hz", sample_rate_hz, "must be finite and > 0");
  if (segment_samples < 8) bad(w, "segment_samples", segment_samples, "must be >= 8");
  if (start_sample < 0) bad(w, "start_sample", static_cast<double>(start_sample), "must be >= 0");
}

Frf estimate_h1(std::span<const double> d, std::span<const double> u, std::span<const double> y,
                const WelchOptions& opt) {
  opt.validate();
  check_signals("estimate_h1", d, u, y, true);
  const std::vector<bool> invalid = invalid_samples(opt.validity, u.size(), "estimate_h1");
  const int L = opt.segment_samples;
  const long hop = L / 2;
  const auto n = static_cast<long>(u.size());
  const long segments = n - opt.start_sample >= L ? (n - opt.start_sample - L) / hop + 1 : 0;
  if (segments < 1) {
    std::ostringstream os;
    os << "estimate_h1: the record has " << n - opt.start_sample << " samples after start_sample "
       << opt.start_sample << ", fewer than one segment of " << L;
    throw std::invalid_argument(os.str());
  }
  std::vector<double> w(static_cast<std::size_t>(L));
  double ww = 0.0, wlag = 0.0;
  for (int i = 0; i < L; ++i) {
    const double s = std::sin(std::numbers::pi * i / L);
    w[static_cast<std::size_t>(i)] = s * s;
  }
  for (int i = 0; i < L; ++i) {
    ww += w[static_cast<std::size_t>(i)] * w[static_cast<std::size_t>(i)];
    if (i + hop < L) wlag += w[static_cast<std::size_t>(i)] * w[static_cast<std::size_t>(i + hop)];
  }
  const double rho = wlag / ww;
  const int kmax = (L - 1) / 2;
  // The segment mean, removed, would still reach bin 1 through the Hann window's spectrum
  // (-1/4, 1/2, -1/4): with detrend_mean the lines start at bin 2.
  std::vector<int> bins;
  for (int k = opt.detrend_mean ? 2 : 1; k <= kmax; ++k) bins.push_back(k);

  detail::RealFft fft(static_cast<std::size_t>(L));
  PeriodSpectra s;  // one "period" per segment
  s.lines = static_cast<int>(bins.size());
  const auto transform = [&](std::span<const double> x, long from, std::vector<Complex>& out) {
    double mean = 0.0;
    if (opt.detrend_mean) {
      for (int i = 0; i < L; ++i) mean += x[static_cast<std::size_t>(from + i)];
      mean /= L;
    }
    std::span<double> in = fft.input();
    for (int i = 0; i < L; ++i)
      in[static_cast<std::size_t>(i)] =
          (x[static_cast<std::size_t>(from + i)] - mean) * w[static_cast<std::size_t>(i)];
    fft.execute();
    const std::span<const Complex> X = fft.output();
    for (const int k : bins) out.push_back(X[static_cast<std::size_t>(k)]);
  };
  for (long q = 0; q < segments; ++q) {
    const long from = opt.start_sample + q * hop;
    if (any_invalid(invalid, from, L)) {
      s.excluded.push_back(static_cast<int>(q));
      continue;
    }
    transform(d, from, s.D);
    transform(u, from, s.U);
    transform(y, from, s.Y);
    ++s.periods;
  }
  if (s.periods == 0)
    throw std::invalid_argument("estimate_h1: every one of the " + std::to_string(segments) +
                                " segments contains an invalid sample");
  // Per-segment cross-spectra conj(D) Y and conj(D) U: H1 is the ratio of their means.
  std::vector<Complex> X(s.Y.size()), W(s.U.size());
  for (std::size_t i = 0; i < X.size(); ++i) {
    X[i] = std::conj(s.D[i]) * s.Y[i];
    W[i] = std::conj(s.D[i]) * s.U[i];
  }
  Frf f;
  f.sample_rate_hz = opt.sample_rate_hz;
  f.averages = s.periods;
  f.excluded = s.excluded;
  f.lines.resize(bins.size());
  for (int i = 0; i < s.lines; ++i) {
    FrfLine& l = f.lines[static_cast<std::size_t>(i)];
    l.bin = bins[static_cast<std::size_t>(i)];
    l.freq_hz = l.bin * opt.sample_rate_hz / L;
    ratio(X, W, s, i, 1.0 + 2.0 * rho * rho, l);
    l.coherence_y = coherence(s.D, s.Y, s, i);
    l.coherence_u = coherence(s.D, s.U, s, i);
  }
  return f;
}

}  // namespace nanoloop::controllers::ident
