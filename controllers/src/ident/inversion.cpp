// Design time: the Q-bounded model inverse of a non-periodic move on the DFT bins of the move laid
// out with its mirror image, and of one period of a periodic reference (inversion.hpp).
#include "nanoloop/controllers/ident/inversion.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>

#include "fft.hpp"
#include "nanoloop/controllers/detail/fail.hpp"
#include "nanoloop/controllers/state_space.hpp"

namespace nanoloop::controllers::ident {

namespace {

using controllers::detail::fail;

constexpr std::size_t kMaxMoveSamples = std::size_t{1} << 20;
constexpr std::size_t kMaxTransform = std::size_t{1} << 22;
constexpr double kSettledTolerance = 1e-6;

// The smallest 2^a 3^b 5^c >= n: FFTW's fast sizes.
std::size_t smooth_size(std::size_t n) {
  for (std::size_t m = std::max<std::size_t>(n, 1);; ++m) {
    std::size_t k = m;
    for (const std::size_t p : {2U, 3U, 5U})
      while (k % p == 0) k /= p;
    if (k == 1) return m;
  }
}

// Q of learning.hpp: 1 up to 0.8 f_c, a raised cosine to 0 at f_c.
double q_of(double f, double fc) {
  const double flat = 0.8 * fc;
  if (f <= flat) return 1.0;
  if (f >= fc) return 0.0;
  return 0.5 * (1.0 + std::cos(std::numbers::pi * (f - flat) / (fc - flat)));
}

}  // namespace

void InversionSpec::validate() const {
  if (!std::isfinite(dt_s) || !(dt_s > 0.0)) fail("inversion: dt_s = ", dt_s, ": must be > 0");
  const double nyquist = 0.5 / dt_s;
  if (!std::isfinite(cutoff_hz) || !(cutoff_hz > 0.0) || cutoff_hz > nyquist)
    fail("inversion: cutoff-hz = ", cutoff_hz, ": must lie in (0, ", nyquist, "] Hz");
}

InversionTable invert_move(const InversionSpec& spec, std::span<const double> r, const Response& f,
                           double f0) {
  spec.validate();
  if (r.empty() || r.size() > kMaxMoveSamples)
    fail("inversion: the move has ", r.size(), " samples: must be 1 to ", kMaxMoveSamples);
  for (std::size_t i = 0; i < r.size(); ++i)
    if (!std::isfinite(r[i])) fail("inversion: reference sample ", i, " is ", r[i]);
  if (!std::isfinite(f0)) fail("inversion: F(0) = ", f0, ": must be finite");
  const std::size_t nm = r.size();
  const double r_end = r.back();
  // Q's impulse response is about 1 / (0.2 f_c) wide; start with 20 of those of rest and guard.
  std::size_t settle =
      std::max(nm, static_cast<std::size_t>(std::ceil(100.0 / (spec.cutoff_hz * spec.dt_s))));
  for (;;) {
    const std::size_t g = settle;
    const std::size_t half = smooth_size(g + nm + settle);
    const std::size_t m = half - g;  // the table: the move and its rest
    const std::size_t l = 2 * half;
    if (l > kMaxTransform)
      fail("inversion: the inverse has not settled within ", kMaxTransform,
           " samples after the move (a lightly damped zero of the model below cutoff-hz ",
           spec.cutoff_hz, " Hz rings too long): lower cutoff-hz");
    detail::RealFft fwd(l);
    detail::InverseRealFft inv(l);
    std::span<double> x = fwd.input();
    std::fill(x.begin(), x.end(), 0.0);
    for (std::size_t n = 0; n < m; ++n) {
      const double v = n < nm ? r[n] : r_end;
      x[g + n] = v;              // the move and its rest
      x[g + 2 * m - 1 - n] = v;  // its mirror image: the move back
    }
    fwd.execute();
    const std::span<const std::complex<double>> xk = fwd.output();
    std::span<std::complex<double>> out = inv.input();
    const double bin_hz = 1.0 / (static_cast<double>(l) * spec.dt_s);
    InversionTable t;
    t.q.assign(xk.size(), 0.0);
    t.bin_hz = bin_hz;
    for (std::size_t k = 0; k < xk.size(); ++k) {
      const double fk = static_cast<double>(k) * bin_hz;
      const double q = k == 0 ? 1.0 : q_of(fk, spec.cutoff_hz);
      t.q[k] = q;
      if (q == 0.0) {
        out[k] = 0.0;
        continue;
      }
      if (k == 0) {
        out[k] = f0 * xk[0].real();  // (2): FF(0) = F(0) R(0)
        continue;
      }
      const std::complex<double> fw = f(2.0 * std::numbers::pi * fk);
      if (!std::isfinite(fw.real()) || !std::isfinite(fw.imag()))
        fail("inversion: the model's inverse at ", fk,
             " Hz is not finite (a zero of the plant there): it must be finite on every "
             "inverted line (lower cutoff-hz below ",
             fk, " Hz)");
      out[k] = q * fw * xk[k];  // (2)
    }
    if (l % 2 == 0) out[xk.size() - 1] = out[xk.size() - 1].real();
    inv.execute();
    const std::span<const double> ff = inv.output();
    const double scale = 1.0 / static_cast<double>(l);
    t.table.resize(m);
    for (std::size_t n = 0; n < m; ++n) t.table[n] = ff[g + n] * scale;
    for (std::size_t n = 0; n < g; ++n)
      t.preview_peak = std::max(t.preview_peak, std::abs(ff[n] * scale));
    for (const double v : t.table) t.peak = std::max(t.peak, std::abs(v));
    t.final_value = f0 * r_end;
    t.move_samples = nm;
    t.guard_samples = g;
    const double ref = std::max({t.peak, std::abs(t.final_value), 1e-300});
    if (std::abs(t.table.back() - t.final_value) <= kSettledTolerance * ref) return t;
    settle *= 2;
  }
}

LoopInverse loop_inverse(const SampledLoop& loop, const RuntimeCoefficients& c,
                         double plant_dc_gain) {
  if (plant_dc_gain == 0.0 || std::isnan(plant_dc_gain))
    fail("inversion: the model's DC gain is ", plant_dc_gain,
         ": a plant that cannot hold a position has no inverse at DC");
  // u = Cr r - Cy y with r = y = v: u = (Cr - Cy) v, one input B0 + B1, D0 + D1.
  const StateSpace two = to_state_space(c);
  StateSpace diff;
  diff.A = two.A;
  diff.B = two.B.col(0) + two.B.col(1);
  diff.C = two.C;
  diff.D = two.D.col(0) + two.D.col(1);
  diff.dt_s = two.dt_s;
  LoopInverse li;
  // At z = 1 the common integrator makes zI - A singular although the input does not excite it:
  // the limit, taken a millionth of the sample rate away (error ~ 1e-6 of (Cy - Cr)'s slope).
  li.cy_minus_cr_dc = -diff.frequency_response(1e-6 / c.dt_s).real();
  li.f0 = (std::isfinite(plant_dc_gain) ? 1.0 / plant_dc_gain : 0.0) + li.cy_minus_cr_dc;
  li.f = [&loop, diff](double w) { return 1.0 / loop.P(w) - diff.frequency_response(w); };
  // Integral action: |Cy| ~ 1/w toward DC (header comment). 1e-7 fs and a decade above it: far
  // below any corner a design puts in (a tamed integrator at 1 Hz is 3e-5 fs at 30 kHz).
  const double w1 = 2.0 * std::numbers::pi * 1e-7 / c.dt_s;
  const double cy1 = std::abs(loop.Cy(w1)), cy10 = std::abs(loop.Cy(10.0 * w1));
  li.integral_action = !(cy1 <= 5.0 * cy10);  // an exact pole at z = 1 gives inf: true as well
  return li;
}

PeriodicInversionTable invert_period(const InversionSpec& spec, std::span<const double> r,
                                     const Response& f, std::optional<double> f0) {
  spec.validate();
  constexpr std::size_t kMaxPeriod = std::size_t{1} << 22;
  if (r.size() < 4 || r.size() > kMaxPeriod)
    fail("inversion: the period has ", r.size(), " samples: must be 4 to ", kMaxPeriod);
  for (std::size_t i = 0; i < r.size(); ++i)
    if (!std::isfinite(r[i])) fail("inversion: reference sample ", i, " is ", r[i]);
  if (f0 && !std::isfinite(*f0)) fail("inversion: F(0) = ", *f0, ": must be finite");
  const std::size_t n = r.size();
  detail::RealFft fwd(n);
  detail::InverseRealFft inv(n);
  std::copy(r.begin(), r.end(), fwd.input().begin());
  fwd.execute();
  const std::span<const std::complex<double>> rk = fwd.output();
  std::span<std::complex<double>> out = inv.input();
  PeriodicInversionTable t;
  t.bin_hz = 1.0 / (static_cast<double>(n) * spec.dt_s);
  t.q.assign(rk.size(), 0.0);
  out[0] = f0 ? *f0 * rk[0].real() : 0.0;  // (4), or the integrator's (3)
  t.q[0] = f0 ? 1.0 : 0.0;
  for (std::size_t k = 1; k < rk.size(); ++k) {
    const double fk = static_cast<double>(k) * t.bin_hz;
    const double q = q_of(fk, spec.cutoff_hz);
    t.q[k] = q;
    if (q == 0.0) {
      out[k] = 0.0;
      continue;
    }
    const std::complex<double> fw = f(2.0 * std::numbers::pi * fk);
    if (!std::isfinite(fw.real()) || !std::isfinite(fw.imag()))
      fail("inversion: the model's inverse at ", fk,
           " Hz is not finite (a zero of the plant there): it must be finite on every inverted "
           "line (lower cutoff-hz below ",
           fk, " Hz)");
    out[k] = q * fw * rk[k];  // (3)
  }
  if (n % 2 == 0) out[rk.size() - 1] = out[rk.size() - 1].real();
  inv.execute();
  const std::span<const double> ff = inv.output();
  const double scale = 1.0 / static_cast<double>(n);
  t.table.resize(n);
  double sum = 0.0;
  for (std::size_t k = 0; k < n; ++k) {
    t.table[k] = ff[k] * scale;
    t.peak = std::max(t.peak, std::abs(t.table[k]));
    sum += t.table[k];
  }
  t.mean = sum / static_cast<double>(n);
  return t;
}

}  // namespace nanoloop::controllers::ident
