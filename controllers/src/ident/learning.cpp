// Design time: the Q-filtered inverse-model learning law on the DFT bins of one period, its
// convergence check and one learning step (learning.hpp).
#include "nanoloop/controllers/ident/learning.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>

#include "fft.hpp"
#include "nanoloop/controllers/detail/fail.hpp"

namespace nanoloop::controllers::ident {

namespace {

using controllers::detail::fail;

constexpr int kMaxPeriodSamples = 1 << 22;

}  // namespace

void LearningSpec::validate() const {
  if (period_samples < 4 || period_samples > kMaxPeriodSamples)
    fail("learning: period_samples = ", period_samples, ": must lie in [4, ", kMaxPeriodSamples,
         "]");
  if (!std::isfinite(dt_s) || !(dt_s > 0.0)) fail("learning: dt_s = ", dt_s, ": must be > 0");
  const double nyquist = 0.5 / dt_s;
  if (!std::isfinite(cutoff_hz) || !(cutoff_hz > 0.0) || cutoff_hz > nyquist)
    fail("learning: cutoff-hz = ", cutoff_hz, ": must lie in (0, ", nyquist, "] Hz");
  const double spacing = 1.0 / (period_samples * dt_s);
  if (cutoff_hz < spacing)
    fail("learning: cutoff-hz = ", cutoff_hz, ": below the period's first harmonic (", spacing,
         " Hz): nothing would be learned");
  if (!std::isfinite(gain) || !(gain > 0.0) || gain > 1.0)
    fail("learning: gain = ", gain, ": must lie in (0, 1]");
}

LearningLaw design_learning(const LearningSpec& spec, const Response& g_model) {
  spec.validate();
  LearningLaw law;
  law.spec = spec;
  const std::size_t bins = static_cast<std::size_t>(spec.period_samples) / 2 + 1;
  law.q.assign(bins, 0.0);
  law.l.assign(bins, {0.0, 0.0});
  const double f_flat = 0.8 * spec.cutoff_hz;
  for (std::size_t k = 0; k < bins; ++k) {
    const double f = law.bin_hz(k);
    double q = 0.0;
    if (f <= f_flat)
      q = 1.0;
    else if (f < spec.cutoff_hz)
      q = 0.5 * (1.0 + std::cos(std::numbers::pi * (f - f_flat) / (spec.cutoff_hz - f_flat)));
    if (q == 0.0) continue;
    const std::complex<double> g = g_model(2.0 * std::numbers::pi * f);
    const bool usable = std::isfinite(g.real()) && std::isfinite(g.imag()) && std::abs(g) > 0.0;
    // DC: a loop with integral action has G(0) = P(0) S(0) = 0 and leaves no mean error.
    if (k == 0 && !usable) continue;
    if (!usable)
      fail("learning: the model's response at ", f, " Hz is ", g.real(), (g.imag() < 0 ? "" : "+"),
           g.imag(), "j: it must be finite and non-zero on every learned line (lower cutoff-hz)");
    law.q[k] = q;
    law.l[k] = spec.gain / g;
  }
  return law;
}

Convergence check_convergence(const LearningLaw& law, const Response& g) {
  Convergence c;
  for (std::size_t k = 0; k < law.q.size(); ++k) {
    if (law.q[k] == 0.0) continue;
    const double f = law.bin_hz(k);
    const double rho = law.q[k] * std::abs(1.0 - law.l[k] * g(2.0 * std::numbers::pi * f));
    if (!(rho <= c.rho)) {  // NaN counts as the worst
      c.rho = rho;
      c.worst_hz = f;
    }
  }
  return c;
}

std::vector<double> learn(const LearningLaw& law, std::span<const double> u,
                          std::span<const double> e) {
  const auto n = static_cast<std::size_t>(law.spec.period_samples);
  if (e.size() != n) fail("learn: the error has ", e.size(), " samples, the period ", n);
  if (!u.empty() && u.size() != n)
    fail("learn: the table has ", u.size(), " samples, the period ", n);
  detail::RealFft fwd(n);
  detail::InverseRealFft inv(n);
  std::span<double> x = fwd.input();
  for (std::size_t i = 0; i < n; ++i) x[i] = e[i];
  fwd.execute();
  std::vector<std::complex<double>> ek(fwd.output().begin(), fwd.output().end());
  std::vector<std::complex<double>> uk(ek.size(), {0.0, 0.0});
  if (!u.empty()) {
    for (std::size_t i = 0; i < n; ++i) x[i] = u[i];
    fwd.execute();
    uk.assign(fwd.output().begin(), fwd.output().end());
  }
  std::span<std::complex<double>> out = inv.input();
  for (std::size_t k = 0; k < ek.size(); ++k) out[k] = law.q[k] * (uk[k] + law.l[k] * ek[k]);
  // A real signal's Nyquist bin (N even) must be real; the DC bin is real already.
  if (n % 2 == 0) out[ek.size() - 1] = out[ek.size() - 1].real();
  out[0] = out[0].real();
  inv.execute();
  std::vector<double> next(inv.output().begin(), inv.output().end());
  for (double& v : next) v /= static_cast<double>(n);
  return next;
}

// ---- the law over trials ---------------------------------------------------------------

LearningRun::LearningRun(LearningLaw law, int iterations, double out_min, double out_max,
                         std::vector<double> start, LearningMode mode)
    : law_(std::move(law)),
      iterations_(iterations),
      out_min_(out_min),
      out_max_(out_max),
      trial_(std::move(start)),
      mode_(mode) {
  if (iterations < 0) fail("learning: iterations = ", iterations, ": must be >= 0");
  if (!trial_.empty() && trial_.size() != static_cast<std::size_t>(law_.spec.period_samples))
    fail("learning: the start table has ", trial_.size(), " samples, the period ",
         law_.spec.period_samples);
}

namespace {
double peak_of(const std::vector<double>& u) {
  double p = 0.0;
  for (double v : u) p = std::max(p, std::abs(v));
  return p;
}
}  // namespace

void LearningRun::propose() {
  trial_ = learn(law_, kept_, e_kept_);
  trial_clipped_ = 0;
  for (double& v : trial_) {
    const double c = std::clamp(v, out_min_, out_max_);
    trial_clipped_ += c != v ? 1U : 0U;
    v = c;
  }
}

bool LearningRun::observe(std::span<const double> e) {
  if (!running()) return false;
  if (e.size() != static_cast<std::size_t>(law_.spec.period_samples))
    fail("learning: the measured period has ", e.size(), " samples, the law ",
         law_.spec.period_samples);
  TrialStats s;
  s.iteration = trial_iteration();
  double sum = 0.0;
  for (double v : e) {
    sum += v * v;
    s.max_error = std::max(s.max_error, std::abs(v));
  }
  s.rms_error = std::sqrt(sum / static_cast<double>(e.size()));
  s.feedforward_peak = peak_of(trial_);
  s.clipped = trial_clipped_;
  history_.push_back(s);
  const int j = s.iteration;
  if (j == 0) {
    kept_ = trial_;
    e_start_.assign(e.begin(), e.end());
    e_kept_ = e_start_;
  } else if (mode_ == LearningMode::kContinuous) {
    kept_ = trial_;  // the law goes on from what played, whatever its error did
    e_kept_.assign(e.begin(), e.end());
    best_ = static_cast<std::size_t>(j);
  } else if (s.rms_error > last_rms_) {
    end_ = LearningEnd::kRose;  // its table undone: kept_ stays the previous one
    end_iteration_ = j;
    return false;
  } else {
    kept_ = trial_;
    e_kept_.assign(e.begin(), e.end());
    best_ = static_cast<std::size_t>(j);
    if (s.rms_error > 0.99 * last_rms_) {
      end_ = LearningEnd::kConverged;
      end_iteration_ = j;
      return false;
    }
  }
  last_rms_ = s.rms_error;
  if (j >= iterations_) {
    end_ = LearningEnd::kIterationsDone;
    end_iteration_ = j;
    return false;
  }
  propose();
  return true;
}

void LearningRun::trip() noexcept {
  if (!running()) return;
  end_ = LearningEnd::kTripped;
  end_iteration_ = trial_iteration();
}

void LearningRun::stop() noexcept {
  if (!running()) return;
  end_ = LearningEnd::kStopped;
  end_iteration_ = trial_iteration();
}

}  // namespace nanoloop::controllers::ident
