#include "nanoloop/controllers/ident/fit.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <numeric>
#include <sstream>
#include <stdexcept>
#include <unsupported/Eigen/LevenbergMarquardt>

namespace nanoloop::controllers::ident {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
const Complex kJ{0.0, 1.0};

/// One line as the fit sees it: w [rad/s], measured H, 1/std of Re and Im.
struct Line {
  double freq_hz = 0.0;
  double w = 0.0;
  Complex h;
  double wre = 1.0;
  double wim = 1.0;
};

struct Lines {
  std::vector<Line> fit;
  std::vector<Line> held;
  Weighting used = Weighting::kMeasured;
  std::size_t pooled_over = 1;  ///< kPooled: lines per pooled variance
};

Lines select_lines(const Frf& frf, const FitOptions& opt, int parameters, const char* where) {
  opt.validate();
  std::vector<Line> in_range;
  std::vector<bool> has_std;
  for (const FrfLine& l : frf.lines) {
    if (l.freq_hz < opt.f_min_hz || l.freq_hz > opt.f_max_hz) continue;
    if (!std::isfinite(l.value.real()) || !std::isfinite(l.value.imag()) || l.freq_hz <= 0.0) {
      std::ostringstream os;
      os << where << ": the line at " << l.freq_hz << " Hz has the value " << l.value
         << "; every fitted line needs a finite value and a frequency > 0";
      throw std::invalid_argument(os.str());
    }
    Line x;
    x.freq_hz = l.freq_hz;
    x.w = 2.0 * kPi * l.freq_hz;
    x.h = l.value;
    const bool ok = std::isfinite(l.std.real()) && std::isfinite(l.std.imag()) &&
                    l.std.real() > 0.0 && l.std.imag() > 0.0;
    if (ok) {
      x.wre = 1.0 / l.std.real();
      x.wim = 1.0 / l.std.imag();
    }
    has_std.push_back(ok);
    in_range.push_back(x);
  }
  std::vector<std::size_t> order(in_range.size());
  std::iota(order.begin(), order.end(), 0U);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return in_range[a].freq_hz < in_range[b].freq_hz;
  });
  Lines out;
  const bool all_std = std::all_of(has_std.begin(), has_std.end(), [](bool b) { return b; });
  // A line's std from M averages is a sample std with M - 1 degrees of freedom: weighted by its
  // inverse, the cost's expectation grows as (M - 1) / (M - 3) (the sample maximum likelihood
  // estimator: Pintelon and Schoukens, "System Identification: A Frequency Domain Approach",
  // Wiley-IEEE Press, 2nd ed. 2012), finite only from M = 4 on. With 2 or 3 averages a few lines
  // get weights many times too large by chance, and which ones changes with the noise: the fit
  // then follows them (over DDS, a delay 18 us off and a zeta 10 % off in one run of five).
  // The noise's variance changes slowly from line to line, so kAuto then pools it over
  // neighbouring lines (kPooled); relative weighting would give the noisy lines far above the
  // resonance as much say as the clean ones (the delay 6 us off in one run of three).
  const bool enough = frf.averages >= kMinAveragesForMeasuredWeighting;
  out.used =
      opt.weighting == Weighting::kAuto
          ? (!all_std ? Weighting::kRelative : (enough ? Weighting::kMeasured : Weighting::kPooled))
          : opt.weighting;
  if (out.used == Weighting::kPooled && !all_std) {
    std::ostringstream os;
    os << where << ": weighting kPooled needs a finite std > 0 on every line (use kRelative)";
    throw std::invalid_argument(os.str());
  }
  if (out.used == Weighting::kPooled) {
    // Variances (Re, Im) averaged over 2h + 1 lines in frequency order, h so that the pooled
    // estimate has at least kPooledDegreesOfFreedom degrees of freedom (h lines each side, fewer
    // at the ends of the range).
    const int dof = std::max(1, frf.averages - 1);
    const int lines = (kPooledDegreesOfFreedom + dof - 1) / dof;  // ceil(D / dof)
    const auto h = static_cast<std::size_t>(std::max(1, lines / 2));
    std::vector<double> vre(order.size()), vim(order.size());
    for (std::size_t j = 0; j < order.size(); ++j) {
      vre[j] = 1.0 / (in_range[order[j]].wre * in_range[order[j]].wre);
      vim[j] = 1.0 / (in_range[order[j]].wim * in_range[order[j]].wim);
    }
    for (std::size_t j = 0; j < order.size(); ++j) {
      const std::size_t lo = j >= h ? j - h : 0, hi = std::min(order.size() - 1, j + h);
      double sre = 0.0, sim = 0.0;
      for (std::size_t q = lo; q <= hi; ++q) {
        sre += vre[q];
        sim += vim[q];
      }
      const auto n = static_cast<double>(hi - lo + 1);
      in_range[order[j]].wre = 1.0 / std::sqrt(sre / n);
      in_range[order[j]].wim = 1.0 / std::sqrt(sim / n);
    }
    out.pooled_over = 2 * h + 1;
  }
  if (out.used == Weighting::kMeasured && !all_std) {
    const auto i = static_cast<std::size_t>(std::find(has_std.begin(), has_std.end(), false) -
                                            has_std.begin());
    std::ostringstream os;
    os << where << ": weighting kMeasured, but the line at " << in_range[i].freq_hz
       << " Hz has no finite std > 0 (use kRelative or kAuto)";
    throw std::invalid_argument(os.str());
  }
  for (std::size_t j = 0; j < order.size(); ++j) {
    Line x = in_range[order[j]];
    if (out.used == Weighting::kRelative) {
      const double a = std::abs(x.h);
      x.wre = x.wim = a > 0.0 ? 1.0 / a : 1.0;
    }
    const bool hold =
        opt.validation_every >= 2 && (j + 1) % static_cast<std::size_t>(opt.validation_every) == 0;
    (hold ? out.held : out.fit).push_back(x);
  }
  if (2 * static_cast<int>(out.fit.size()) <= parameters) {
    std::ostringstream os;
    os << where << ": " << out.fit.size() << " lines to fit (of " << frf.lines.size() << ", in "
       << opt.f_min_hz << " .. " << opt.f_max_hz << " Hz, validation lines removed) "
       << "are too few for " << parameters << " parameters";
    throw std::invalid_argument(os.str());
  }
  return out;
}

// --- models ------------------------------------------------------------------------------------
// theta: second order [K, w0, zeta, T]; modal [sigma2_i, a1_i, w2_i]... T; mass [m, T].
// eval() returns H(jw) and, if grad is non-null, dH/dtheta.

struct Model {
  ModelKind kind = ModelKind::kSecondOrder;
  int modes = 0;
  [[nodiscard]] int parameters() const {
    switch (kind) {
      case ModelKind::kSecondOrder:
        return 4;
      case ModelKind::kModal:
        return 3 * modes + 1;
      case ModelKind::kMass:
        return 2;
    }
    return 0;
  }

  Complex eval(const Eigen::VectorXd& th, double w, Complex* grad) const {
    const Eigen::Index p = th.size();
    const double T = th(p - 1);
    const Complex E = std::polar(1.0, -w * T);
    Complex h = 0.0;
    switch (kind) {
      case ModelKind::kSecondOrder: {
        const double K = th(0), w0 = th(1), z = th(2);
        const Complex den(w0 * w0 - w * w, 2.0 * z * w0 * w);
        const Complex g = K * w0 / den;
        h = g * E;
        if (grad != nullptr) {
          grad[0] = w0 / den * E;
          grad[1] = (K / den - K * w0 * Complex(2.0 * w0, 2.0 * z * w) / (den * den)) * E;
          grad[2] = -K * w0 * Complex(0.0, 2.0 * w0 * w) / (den * den) * E;
        }
        break;
      }
      case ModelKind::kModal: {
        for (int i = 0; i < modes; ++i) {
          const double sigma2 = th(3 * i), a1 = th(3 * i + 1), w2 = th(3 * i + 2);
          const Complex den(w2 - w * w, a1 * w);
          h += sigma2 / den;
          if (grad != nullptr) {
            grad[3 * i] = E / den;
            grad[3 * i + 1] = -sigma2 * Complex(0.0, w) / (den * den) * E;
            grad[3 * i + 2] = -sigma2 / (den * den) * E;
          }
        }
        h *= E;
        break;
      }
      case ModelKind::kMass: {
        const double m = th(0);
        h = -1.0 / (m * w * w) * E;
        if (grad != nullptr) grad[0] = -h / m;
        break;
      }
    }
    if (grad != nullptr) grad[p - 1] = -kJ * w * h;
    return h;
  }
};

/// The weighted residual vector and Jacobian in the scaled variables x = theta / scale.
struct Problem {
  Model model;
  const std::vector<Line>* lines = nullptr;
  Eigen::VectorXd scale;
};

struct LmFunctor : Eigen::DenseFunctor<double> {
  const Problem& pr;
  explicit LmFunctor(const Problem& p)
      : Eigen::DenseFunctor<double>(static_cast<int>(p.scale.size()),
                                    2 * static_cast<int>(p.lines->size())),
        pr(p) {}

  int operator()(const Eigen::VectorXd& x, Eigen::VectorXd& f) const {
    const Eigen::VectorXd th = x.cwiseProduct(pr.scale);
    const std::vector<Line>& L = *pr.lines;
    for (std::size_t k = 0; k < L.size(); ++k) {
      const Complex e = pr.model.eval(th, L[k].w, nullptr) - L[k].h;
      f(static_cast<Eigen::Index>(2 * k)) = e.real() * L[k].wre;
      f(static_cast<Eigen::Index>(2 * k + 1)) = e.imag() * L[k].wim;
    }
    return 0;
  }
  int df(const Eigen::VectorXd& x, Eigen::MatrixXd& J) const {
    const Eigen::VectorXd th = x.cwiseProduct(pr.scale);
    const std::vector<Line>& L = *pr.lines;
    std::vector<Complex> g(static_cast<std::size_t>(th.size()));
    for (std::size_t k = 0; k < L.size(); ++k) {
      (void)pr.model.eval(th, L[k].w, g.data());
      for (Eigen::Index j = 0; j < th.size(); ++j) {
        const Complex gj = g[static_cast<std::size_t>(j)] * pr.scale(j);
        J(static_cast<Eigen::Index>(2 * k), j) = gj.real() * L[k].wre;
        J(static_cast<Eigen::Index>(2 * k + 1), j) = gj.imag() * L[k].wim;
      }
    }
    return 0;
  }
};

double cost(const Model& m, const Eigen::VectorXd& th, const std::vector<Line>& lines) {
  double c = 0.0;
  for (const Line& l : lines) {
    const Complex e = m.eval(th, l.w, nullptr) - l.h;
    c += e.real() * e.real() * l.wre * l.wre + e.imag() * e.imag() * l.wim * l.wim;
  }
  return c;
}

/// One scalar weight per line for the linear initial fits: 1 / rms of the two stds.
double line_weight(const Line& l) {
  return std::sqrt(2.0 / (1.0 / (l.wre * l.wre) + 1.0 / (l.wim * l.wim)));
}

/// Real least squares with column equilibration (the unknowns differ by many decades).
Eigen::VectorXd solve_ls(Eigen::MatrixXd A, const Eigen::VectorXd& b) {
  Eigen::VectorXd norms = A.colwise().norm().transpose();
  for (Eigen::Index j = 0; j < norms.size(); ++j) {
    if (!(norms(j) > 0.0)) norms(j) = 1.0;
    A.col(j) /= norms(j);
  }
  return A.colPivHouseholderQr().solve(b).cwiseQuotient(norms);
}

// --- initial estimates for a given delay (NaN-filled vector if none) -------------------------

/// Sanathanan-Koerner iterations of Levy's linearized fit, H_r (s^2 + a s + b) = c.
Eigen::VectorXd init_second_order(const std::vector<Line>& lines, double T) {
  const auto n = static_cast<Eigen::Index>(lines.size());
  Eigen::MatrixXd A(2 * n, 3);
  Eigen::VectorXd rhs(2 * n);
  double a = 0.0, b = 0.0;
  bool first = true;
  for (int it = 0; it < 10; ++it) {
    for (Eigen::Index k = 0; k < n; ++k) {
      const Line& l = lines[static_cast<std::size_t>(k)];
      const Complex s(0.0, l.w);
      const Complex hr = l.h * std::polar(1.0, l.w * T);
      const double wk =
          line_weight(l) / (first ? 1.0 : std::abs(s * s + a * s + b));  // SK reweighting
      const Complex c_a = hr * s, c_b = hr, r = -hr * s * s;
      A(2 * k, 0) = wk * c_a.real();
      A(2 * k, 1) = wk * c_b.real();
      A(2 * k, 2) = -wk;
      rhs(2 * k) = wk * r.real();
      A(2 * k + 1, 0) = wk * c_a.imag();
      A(2 * k + 1, 1) = wk * c_b.imag();
      A(2 * k + 1, 2) = 0.0;
      rhs(2 * k + 1) = wk * r.imag();
    }
    const Eigen::VectorXd x = solve_ls(A, rhs);
    a = x(0);
    b = x(1);
    first = false;
    if (!(b > 0.0) || !(a >= 0.0) || !std::isfinite(a)) break;
    if (it == 9) {
      const double w0 = std::sqrt(b);
      Eigen::VectorXd th(4);
      th << x(2) / w0, w0, a / (2.0 * w0), T;
      return th;
    }
  }
  return Eigen::VectorXd::Constant(4, kNaN);
}

Eigen::VectorXd init_mass(const std::vector<Line>& lines, double T) {
  // H_r = -q / w^2, q = 1/m: weighted LS for q.
  double num = 0.0, den = 0.0;
  for (const Line& l : lines) {
    const double wk = line_weight(l);
    const Complex hr = l.h * std::polar(1.0, l.w * T);
    const double g = -1.0 / (l.w * l.w);
    num += wk * wk * g * hr.real();
    den += wk * wk * g * g;
  }
  const double q = num / den;
  Eigen::VectorXd th(2);
  if (!(q > 0.0)) return Eigen::VectorXd::Constant(2, kNaN);
  th << 1.0 / q, T;
  return th;
}

struct Peak {
  double w = 0.0;
  double zeta = 0.0;
};

/// The `count` most prominent local maxima of |H| (prominence: the peak over the higher of the
/// lowest points between it and the nearest higher line on each side), frequency refined by a
/// parabola through the three lines in dB, damping from the half-power width.
std::vector<Peak> pick_peaks(const std::vector<Line>& lines, int count) {
  const std::size_t n = lines.size();
  std::vector<double> m(n);
  for (std::size_t i = 0; i < n; ++i) m[i] = std::abs(lines[i].h);
  struct Candidate {
    std::size_t i;
    double prominence;
  };
  std::vector<Candidate> c;
  for (std::size_t i = 1; i + 1 < n; ++i) {
    if (!(m[i] > m[i - 1] && m[i] >= m[i + 1])) continue;
    double left = m[i], right = m[i];
    for (std::size_t j = i; j-- > 0 && m[j] <= m[i];) left = std::min(left, m[j]);
    for (std::size_t j = i + 1; j < n && m[j] <= m[i]; ++j) right = std::min(right, m[j]);
    c.push_back({i, m[i] / std::max(left, right)});
  }
  std::sort(c.begin(), c.end(),
            [](const Candidate& a, const Candidate& b) { return a.prominence > b.prominence; });
  std::vector<Peak> peaks;
  for (std::size_t q = 0; q < c.size() && static_cast<int>(peaks.size()) < count; ++q) {
    const std::size_t i = c[q].i;
    // Parabola in (w, dB) through i-1, i, i+1.
    const double x0 = lines[i - 1].w, x1 = lines[i].w, x2 = lines[i + 1].w;
    const double y0 = std::log(m[i - 1]), y1 = std::log(m[i]), y2 = std::log(m[i + 1]);
    const double d01 = (y1 - y0) / (x1 - x0), d12 = (y2 - y1) / (x2 - x1);
    const double curv = (d12 - d01) / (x2 - x0);
    double wp = x1;
    if (curv < 0.0) wp = std::clamp(0.5 * (x0 + x1) - d01 / (2.0 * curv), x0, x2);
    // Half-power crossings, walking away from the peak while the lines stay below it.
    const double half = m[i] / std::sqrt(2.0);
    double wl = kNaN, wr = kNaN;
    for (std::size_t j = i; j-- > 0 && m[j] <= m[i];) {
      if (m[j] < half) {
        wl = lines[j].w + (half - m[j]) / (m[j + 1] - m[j]) * (lines[j + 1].w - lines[j].w);
        break;
      }
    }
    for (std::size_t j = i + 1; j < n && m[j] <= m[i]; ++j) {
      if (m[j] < half) {
        wr = lines[j - 1].w + (m[j - 1] - half) / (m[j - 1] - m[j]) * (lines[j].w - lines[j - 1].w);
        break;
      }
    }
    double width;
    if (std::isfinite(wl) && std::isfinite(wr)) {
      width = wr - wl;
    } else if (std::isfinite(wl)) {
      width = 2.0 * (wp - wl);
    } else if (std::isfinite(wr)) {
      width = 2.0 * (wr - wp);
    } else {
      width = x2 - x0;  // narrower than the line spacing
    }
    peaks.push_back({wp, std::clamp(width / (2.0 * wp), 1e-6, 0.7)});
  }
  return peaks;
}

/// Given the peaks' w and zeta, the sigma2 by linear least squares.
Eigen::VectorXd init_modal(const std::vector<Line>& lines, const std::vector<Peak>& peaks,
                           double T) {
  const auto n = static_cast<Eigen::Index>(lines.size());
  const auto M = static_cast<Eigen::Index>(peaks.size());
  Eigen::MatrixXd A(2 * n, M);
  Eigen::VectorXd rhs(2 * n);
  for (Eigen::Index k = 0; k < n; ++k) {
    const Line& l = lines[static_cast<std::size_t>(k)];
    const double wk = line_weight(l);
    const Complex hr = l.h * std::polar(1.0, l.w * T);
    rhs(2 * k) = wk * hr.real();
    rhs(2 * k + 1) = wk * hr.imag();
    for (Eigen::Index i = 0; i < M; ++i) {
      const Peak& p = peaks[static_cast<std::size_t>(i)];
      const Complex g = 1.0 / Complex(p.w * p.w - l.w * l.w, 2.0 * p.zeta * p.w * l.w);
      A(2 * k, i) = wk * g.real();
      A(2 * k + 1, i) = wk * g.imag();
    }
  }
  const Eigen::VectorXd sigma = solve_ls(A, rhs);
  Eigen::VectorXd th(3 * M + 1);
  for (Eigen::Index i = 0; i < M; ++i) {
    const Peak& p = peaks[static_cast<std::size_t>(i)];
    th(3 * i) = sigma(i);
    th(3 * i + 1) = 2.0 * p.zeta * p.w;
    th(3 * i + 2) = p.w * p.w;
  }
  th(3 * M) = T;
  return th;
}

/// Peak picking places a mode at the local maximum of |H| with the half-power width, both
/// distorted by the other modes (a weak mode on a strong background shows as a dip-peak pair:
/// its maximum sits half a width off and its "width" is the pair's). Variable projection
/// refines them: with the sigma2 solved linearly (init_modal), each mode's (w, zeta) in turn is
/// searched on a 9 x 9 grid, w over +-2 half-power widths and zeta over x/÷ 30, the grid shrunk
/// three times around its best point; two sweeps over the modes.
void refine_peaks(const Model& model, const std::vector<Line>& lines, std::vector<Peak>& peaks,
                  double T) {
  double best = cost(model, init_modal(lines, peaks, T), lines);
  for (int sweep = 0; sweep < 2; ++sweep) {
    for (Peak& pk : peaks) {
      double w_span = 2.0 * pk.zeta * pk.w;  // +- this around the centre
      double z_span = std::log(30.0);        // +- this in ln(zeta)
      for (int level = 0; level < 4; ++level) {
        const Peak centre = pk;
        for (int a = -4; a <= 4; ++a) {
          for (int b = -4; b <= 4; ++b) {
            const Peak saved = pk;
            pk.w = centre.w + w_span * a / 4.0;
            pk.zeta = centre.zeta * std::exp(z_span * b / 4.0);
            const double c = pk.w > 0.0 ? cost(model, init_modal(lines, peaks, T), lines) : kInf;
            if (c < best) {
              best = c;
            } else {
              pk = saved;
            }
          }
        }
        w_span /= 3.0;
        z_span /= 3.0;
      }
    }
  }
}

std::string lm_status(Eigen::LevenbergMarquardtSpace::Status s) {
  using namespace Eigen::LevenbergMarquardtSpace;
  switch (s) {
    case RelativeReductionTooSmall:
      return "converged: relative reduction of the cost below ftol";
    case RelativeErrorTooSmall:
      return "converged: relative change of the parameters below xtol";
    case RelativeErrorAndReductionTooSmall:
      return "converged: cost and parameters below tolerance";
    case CosinusTooSmall:
      return "converged: residual orthogonal to the Jacobian";
    case TooManyFunctionEvaluation:
      return "stopped: too many function evaluations";
    case FtolTooSmall:
      return "stopped: ftol too small";
    case XtolTooSmall:
      return "stopped: xtol too small";
    case GtolTooSmall:
      return "stopped: gtol too small";
    case ImproperInputParameters:
      return "failed: improper input parameters";
    case UserAsked:
      return "stopped by the functor";
    default:
      return "not finished";
  }
}

struct Solution {
  Eigen::VectorXd theta;
  double chi2 = kInf;
  int evaluations = 0;
  std::string status;
};

Solution refine(const Model& model, const std::vector<Line>& lines, const Eigen::VectorXd& th0,
                double delay_scale, int max_fev) {
  Problem pr;
  pr.model = model;
  pr.lines = &lines;
  pr.scale = th0.cwiseAbs();
  for (Eigen::Index j = 0; j + 1 < pr.scale.size(); ++j) {
    if (!(pr.scale(j) > 0.0)) pr.scale(j) = 1.0;
  }
  pr.scale(pr.scale.size() - 1) = delay_scale;
  LmFunctor f(pr);
  Eigen::LevenbergMarquardt<LmFunctor> lm(f);
  lm.setMaxfev(max_fev);
  lm.setXtol(1e-12);
  lm.setFtol(1e-14);
  Eigen::VectorXd x = th0.cwiseQuotient(pr.scale);
  const auto status = lm.minimize(x);
  Solution s;
  s.theta = x.cwiseProduct(pr.scale);
  s.chi2 = cost(model, s.theta, lines);
  s.evaluations = static_cast<int>(lm.nfev());
  s.status = lm_status(status);
  return s;
}

Complex eval_result(const FitResult& r, double w) {
  const Complex E = std::polar(1.0, -w * r.delay_s);
  switch (r.kind) {
    case ModelKind::kSecondOrder: {
      const SecondOrderPlant& p = r.second_order;
      return p.K * p.w0_rad_s /
             Complex(p.w0_rad_s * p.w0_rad_s - w * w, 2.0 * p.zeta * p.w0_rad_s * w) * E;
    }
    case ModelKind::kModal: {
      Complex h = 0.0;
      for (const Mode& m : r.modes) h += m.sigma2 / Complex(m.w2 - w * w, m.a1 * w);
      return h * E;
    }
    case ModelKind::kMass:
      return -1.0 / (r.mass_kg * w * w) * E;
  }
  return kNaN;
}

FitResult fit(const Frf& frf, const Model& model, const FitOptions& opt, const char* where) {
  const Lines L = select_lines(frf, opt, model.parameters(), where);
  const std::vector<Line>& lines = L.fit;
  const double w_max = lines.back().w;
  const double T_hi = opt.max_delay_s > 0.0      ? opt.max_delay_s
                      : frf.sample_rate_hz > 0.0 ? 40.0 / frf.sample_rate_hz
                                                 : 4.0 * kPi / w_max;
  const double dT = std::min(0.05 / w_max, T_hi / 20.0);
  const int steps = static_cast<int>(std::ceil(T_hi / dT));

  std::vector<Peak> peaks;
  if (model.kind == ModelKind::kModal) {
    peaks = pick_peaks(lines, model.modes);
    if (static_cast<int>(peaks.size()) < model.modes) {
      std::ostringstream os;
      os << where << ": modes = " << model.modes << " requested, but |H| has only " << peaks.size()
         << " resonance peaks (local maxima) between " << lines.front().freq_hz << " and "
         << lines.back().freq_hz << " Hz";
      throw std::invalid_argument(os.str());
    }
  }
  const auto initial = [&](double T) -> Eigen::VectorXd {
    switch (model.kind) {
      case ModelKind::kSecondOrder:
        return init_second_order(lines, T);
      case ModelKind::kModal:
        return init_modal(lines, peaks, T);
      case ModelKind::kMass:
        return init_mass(lines, T);
    }
    return {};
  };
  // Delay grid: cost of each linear start; the three best local minima go to LM.
  std::vector<double> grid_cost(static_cast<std::size_t>(steps) + 1U, kInf);
  std::vector<Eigen::VectorXd> grid_theta(grid_cost.size());
  const auto scan = [&] {
    for (int i = 0; i <= steps; ++i) {
      const Eigen::VectorXd th = initial(i * dT);
      grid_theta[static_cast<std::size_t>(i)] = th;
      grid_cost[static_cast<std::size_t>(i)] = th.allFinite() ? cost(model, th, lines) : kInf;
    }
  };
  scan();
  if (model.kind == ModelKind::kModal) {
    // Refine the peaks at the best delay, then scan the delays again with them.
    const auto best_i = static_cast<std::size_t>(
        std::min_element(grid_cost.begin(), grid_cost.end()) - grid_cost.begin());
    if (std::isfinite(grid_cost[best_i])) {
      refine_peaks(model, lines, peaks, static_cast<double>(best_i) * dT);

      scan();
    }
  }
  std::vector<std::size_t> minima;
  for (std::size_t i = 0; i < grid_cost.size(); ++i) {
    const double c = grid_cost[i];
    if (!std::isfinite(c)) continue;
    if ((i == 0 || c <= grid_cost[i - 1]) && (i + 1 == grid_cost.size() || c <= grid_cost[i + 1]))
      minima.push_back(i);
  }
  if (minima.empty()) {
    throw std::invalid_argument(std::string(where) +
                                ": no physical initial estimate (positive stiffness, damping and "
                                "gain) for any delay in 0 .. " +
                                std::to_string(T_hi) + " s; is this the right model?");
  }
  std::sort(minima.begin(), minima.end(),
            [&](std::size_t a, std::size_t b) { return grid_cost[a] < grid_cost[b]; });
  minima.resize(std::min<std::size_t>(minima.size(), 3U));
  // A start 1000 times worse than the best one is not worth a Levenberg-Marquardt run.
  const double worst_start = 1e3 * grid_cost[minima.front()];
  minima.erase(std::remove_if(minima.begin() + 1, minima.end(),
                              [&](std::size_t i) { return grid_cost[i] > worst_start; }),
               minima.end());

  Solution best;
  int evaluations = 0;
  for (const std::size_t i : minima) {
    Solution s = refine(model, lines, grid_theta[i], 1.0 / w_max, opt.max_function_evaluations);
    evaluations += s.evaluations;

    if (s.chi2 < best.chi2) best = s;
  }

  // Covariance in theta from the Jacobian at the solution (unscaled: scale = 1).
  Problem pr;
  pr.model = model;
  pr.lines = &lines;
  pr.scale = Eigen::VectorXd::Ones(best.theta.size());
  const LmFunctor f(pr);
  const Eigen::Index p = best.theta.size();
  const auto n_res = static_cast<Eigen::Index>(2 * lines.size());
  Eigen::MatrixXd J(n_res, p);
  f.df(best.theta, J);
  // Equilibrate the columns before inverting J^T J (parameters span many decades).
  Eigen::VectorXd cn = J.colwise().norm().transpose();
  for (Eigen::Index j = 0; j < p; ++j) {
    if (!(cn(j) > 0.0)) cn(j) = 1.0;
  }
  const Eigen::MatrixXd Js = J * cn.cwiseInverse().asDiagonal();
  const Eigen::MatrixXd JtJ = Js.transpose() * Js;
  const double dof = static_cast<double>(n_res - p);
  const double s2 = best.chi2 / dof;
  Eigen::MatrixXd cov = JtJ.completeOrthogonalDecomposition().pseudoInverse() * s2;
  cov = cn.cwiseInverse().asDiagonal() * cov * cn.cwiseInverse().asDiagonal();

  FitResult r;
  r.kind = model.kind;
  r.weighting = L.used;
  r.weights_pooled_over = L.pooled_over;
  r.function_evaluations = evaluations;
  r.status = best.status;
  r.fitted_lines = static_cast<int>(lines.size());
  r.chi2 = best.chi2;
  r.chi2_reduced = s2;
  Eigen::VectorXd th = best.theta;
  r.delay_s = th(p - 1);

  if (model.kind == ModelKind::kModal) {
    // Ascending natural frequency; permute theta and the covariance alike.
    std::vector<int> idx(static_cast<std::size_t>(model.modes));
    std::iota(idx.begin(), idx.end(), 0);
    std::sort(idx.begin(), idx.end(), [&](int a, int b) { return th(3 * a + 2) < th(3 * b + 2); });
    Eigen::VectorXi perm(p);
    for (int i = 0; i < model.modes; ++i) {
      for (int j = 0; j < 3; ++j) perm(3 * i + j) = 3 * idx[static_cast<std::size_t>(i)] + j;
    }
    perm(p - 1) = static_cast<int>(p - 1);
    Eigen::VectorXd th2(p);
    Eigen::MatrixXd cov2(p, p);
    for (Eigen::Index a = 0; a < p; ++a) {
      th2(a) = th(perm(a));
      for (Eigen::Index b = 0; b < p; ++b) cov2(a, b) = cov(perm(a), perm(b));
    }
    th = th2;
    cov = cov2;
  }
  r.covariance = cov;
  const auto sd = [&](Eigen::Index j) { return std::sqrt(std::max(0.0, cov(j, j))); };
  switch (model.kind) {
    case ModelKind::kSecondOrder:
      r.second_order = SecondOrderPlant{th(0), th(1), th(2), th(3), 1.0};
      r.parameters = {{"K", th(0), sd(0)},
                      {"w0_rad_s", th(1), sd(1)},
                      {"zeta", th(2), sd(2)},
                      {"delay_s", th(3), sd(3)}};
      break;
    case ModelKind::kModal:
      for (int i = 0; i < model.modes; ++i) {
        const Eigen::Index b = 3 * i;
        const std::string k = std::to_string(i + 1);
        Mode m{th(b), th(b + 1), th(b + 2)};
        r.modes.push_back(m);
        r.parameters.push_back({"sigma2_" + k, m.sigma2, sd(b)});
        r.parameters.push_back({"a1_" + k, m.a1, sd(b + 1)});
        r.parameters.push_back({"w2_" + k, m.w2, sd(b + 2)});
        // w = sqrt(w2), zeta = a1 / (2 sqrt(w2)): first-order propagation.
        ModeEstimate e;
        const double w = std::sqrt(std::max(0.0, m.w2));
        e.sigma2 = m.sigma2;
        e.sigma2_std = sd(b);
        e.f_hz = w / (2.0 * kPi);
        e.f_std_hz = sd(b + 2) / (2.0 * w) / (2.0 * kPi);
        e.zeta = m.a1 / (2.0 * w);
        const double dz_da1 = 1.0 / (2.0 * w);
        const double dz_dw2 = -m.a1 / (4.0 * w * w * w);
        e.zeta_std = std::sqrt(std::max(0.0, dz_da1 * dz_da1 * cov(b + 1, b + 1) +
                                                 2.0 * dz_da1 * dz_dw2 * cov(b + 1, b + 2) +
                                                 dz_dw2 * dz_dw2 * cov(b + 2, b + 2)));
        r.mode_estimates.push_back(e);
      }
      r.parameters.push_back({"delay_s", th(p - 1), sd(p - 1)});
      break;
    case ModelKind::kMass:
      r.mass_kg = th(0);
      r.parameters = {{"mass_kg", th(0), sd(0)}, {"delay_s", th(1), sd(1)}};
      break;
  }

  // Residuals and error figures on the fitted and the held-out lines.
  double sum_db2 = 0.0, max_ph = 0.0, val_db2 = 0.0, val_ph = 0.0;
  const auto add = [&](const Line& l, bool held) {
    LineResidual x;
    x.freq_hz = l.freq_hz;
    x.measured = l.h;
    x.model = eval_result(r, l.w);
    const Complex e = x.model - x.measured;
    x.weighted = {e.real() * l.wre, e.imag() * l.wim};
    const Complex q = x.model / x.measured;
    x.error_db = 20.0 * std::log10(std::abs(q));
    x.phase_error_deg = std::arg(q) * 180.0 / kPi;
    x.held_out = held;
    if (held) {
      val_db2 += x.error_db * x.error_db;
      val_ph = std::max(val_ph, std::abs(x.phase_error_deg));
    } else {
      sum_db2 += x.error_db * x.error_db;
      max_ph = std::max(max_ph, std::abs(x.phase_error_deg));
    }
    r.residuals.push_back(x);
  };
  for (const Line& l : lines) add(l, false);
  for (const Line& l : L.held) add(l, true);
  std::sort(r.residuals.begin(), r.residuals.end(),
            [](const LineResidual& a, const LineResidual& b) { return a.freq_hz < b.freq_hz; });
  r.rms_error_db = std::sqrt(sum_db2 / static_cast<double>(lines.size()));
  r.max_phase_error_deg = max_ph;
  r.validation_lines = static_cast<int>(L.held.size());
  if (!L.held.empty()) {
    r.validation_rms_db = std::sqrt(val_db2 / static_cast<double>(L.held.size()));
    r.validation_max_phase_error_deg = val_ph;
  }
  return r;
}

}  // namespace

void FitOptions::validate() const {
  if (!(f_min_hz >= 0.0) || std::isnan(f_max_hz) || !(f_max_hz > f_min_hz))
    throw std::invalid_argument("fit.f_max_hz = " + std::to_string(f_max_hz) +
                                ": must be > f_min_hz = " + std::to_string(f_min_hz) + " >= 0");
  if (validation_every == 1 || validation_every < 0)
    throw std::invalid_argument("fit.validation_every = " + std::to_string(validation_every) +
                                ": must be 0 (no validation) or >= 2");
  if (!(max_delay_s >= 0.0) || !std::isfinite(max_delay_s))
    throw std::invalid_argument("fit.max_delay_s = " + std::to_string(max_delay_s) +
                                ": must be >= 0 (0: 40 samples)");
  if (max_function_evaluations < 10)
    throw std::invalid_argument("fit.max_function_evaluations = " +
                                std::to_string(max_function_evaluations) + ": must be >= 10");
}

Complex FitResult::response(double w_rad_s) const { return eval_result(*this, w_rad_s); }

TransferFunction FitResult::transfer_function() const {
  switch (kind) {
    case ModelKind::kSecondOrder:
      return second_order.transfer_function();
    case ModelKind::kModal:
      return modal_plant(modes, delay_s);
    case ModelKind::kMass:
      return TransferFunction(Polynomial{1.0}, Polynomial{0.0, 0.0, mass_kg}, delay_s);
  }
  return {};
}

FitResult fit_second_order(const Frf& frf, const FitOptions& opt) {
  return fit(frf, Model{ModelKind::kSecondOrder, 0}, opt, "fit_second_order");
}

FitResult fit_modal(const Frf& frf, int modes, const FitOptions& opt) {
  if (modes < 1)
    throw std::invalid_argument("fit_modal: modes = " + std::to_string(modes) + ": must be >= 1");
  return fit(frf, Model{ModelKind::kModal, modes}, opt, "fit_modal");
}

FitResult fit_mass(const Frf& frf, const FitOptions& opt) {
  return fit(frf, Model{ModelKind::kMass, 0}, opt, "fit_mass");
}

}  // namespace nanoloop::controllers::ident
