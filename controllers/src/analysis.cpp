#include "nanoloop/controllers/analysis.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "frequency_search.hpp"

namespace nanoloop::controllers {

namespace {

using detail::bisect_log;
using detail::peak_on_grid;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kTwoPi = 2.0 * M_PI;

void append(std::vector<Complex>& to, const std::vector<Complex>& from) {
  to.insert(to.end(), from.begin(), from.end());
}

// arg(jw - r), continuous in w > 0 for every root off the imaginary axis.
double root_phase(double w, Complex r) {
  const double ph = std::atan2(w - r.imag(), -r.real());
  if (r.real() > 0.0 && ph < 0.0) return ph + kTwoPi;  // right half plane: keep on one branch
  return ph;
}

}  // namespace

Loop::Loop(TransferFunction plant, TwoDof controller)
    : plant_(std::move(plant)), controller_(std::move(controller)) {
  if (plant_.num().degree() >= plant_.den().degree())
    throw std::invalid_argument("analysis: the plant must be strictly proper");
  if (!controller_.cr.is_proper() || !controller_.cy.is_proper())
    throw std::invalid_argument("analysis: the controller must be proper");
  if (!controller_.cr.is_rational() || !controller_.cy.is_rational())
    throw std::invalid_argument("analysis: a controller with a dead time is not supported");
  append(zeros_, plant_.num().roots());
  append(zeros_, controller_.cy.num().roots());
  append(poles_, plant_.den().roots());
  append(poles_, controller_.cy.den().roots());
  const double k = plant_.num().leading() * controller_.cy.num().leading() /
                   (plant_.den().leading() * controller_.cy.den().leading());
  gain_sign_phase_ = k < 0 ? M_PI : 0.0;
}

Complex Loop::L(double w) const { return plant_.at(w) * controller_.cy.at(w); }
Complex Loop::T(double w) const { return plant_.at(w) * controller_.cr.at(w) / (1.0 + L(w)); }
Complex Loop::S(double w) const { return 1.0 / (1.0 + L(w)); }
Complex Loop::E(double w) const { return 1.0 - T(w); }

double Loop::loop_phase_deg(double w) const {
  double ph = gain_sign_phase_ - plant_.delay_s() * w;
  for (const Complex& z : zeros_) ph += root_phase(w, z);
  for (const Complex& p : poles_) ph -= root_phase(w, p);
  // The roots fix the branch; the value comes from L itself so root rounding cannot bias it.
  const double exact = std::arg(L(w));
  ph = exact + kTwoPi * std::round((ph - exact) / kTwoPi);
  return ph * 180.0 / M_PI;
}

std::vector<double> Loop::frequency_grid(const AnalysisOptions& opt) const {
  double rmin = std::numeric_limits<double>::infinity(), rmax = 0.0;
  std::vector<Complex> roots = zeros_;
  append(roots, poles_);
  append(roots, controller_.cr.num().roots());
  append(roots, controller_.cr.den().roots());
  for (const Complex& r : roots) {
    const double m = std::abs(r);
    if (m > 1e-9) {
      rmin = std::min(rmin, m);
      rmax = std::max(rmax, m);
    }
  }
  if (!std::isfinite(rmin)) {
    rmin = 1.0;
    rmax = 1.0;
  }
  double wlo = opt.w_min_rad_s > 0 ? opt.w_min_rad_s : 1e-2 * rmin;
  double whi = opt.w_max_rad_s > 0 ? opt.w_max_rad_s : 1e2 * rmax;
  if (plant_.delay_s() > 0 && opt.w_max_rad_s <= 0)
    whi = std::max(whi, 10.0 * M_PI / plant_.delay_s());
  // Poles and zeros alone do not place the crossover (L = k/s has none but the origin): extend
  // until the loop gain is well past 0 dB on both sides.
  if (opt.w_max_rad_s <= 0)
    for (int i = 0; i < 8 && std::abs(L(whi)) > 1e-2; ++i) whi *= 10.0;
  if (opt.w_min_rad_s <= 0)
    for (int i = 0; i < 5 && std::abs(L(wlo)) < 1e2 && std::abs(L(wlo)) > 1e-2; ++i) wlo /= 10.0;
  const int ppd = std::max(20, opt.points_per_decade);
  const int n = static_cast<int>(std::ceil(std::log10(whi / wlo) * ppd));
  std::vector<double> w;
  w.reserve(static_cast<std::size_t>(n) + 40 * roots.size());
  for (int i = 0; i <= n; ++i) w.push_back(wlo * std::pow(whi / wlo, static_cast<double>(i) / n));
  // Lightly damped roots change the response within a fraction zeta of |r|: sample them densely.
  for (const Complex& r : roots) {
    const double m = std::abs(r);
    if (m < 1e-9) continue;
    const double z = std::max(std::abs(r.real()) / m, 1e-5);
    for (int k = -16; k <= 16; ++k) {
      const double wk = m * (1.0 + 0.5 * k * z);
      if (wk > wlo && wk < whi) w.push_back(wk);
    }
  }
  std::sort(w.begin(), w.end());
  w.erase(std::unique(w.begin(), w.end()), w.end());
  return w;
}

StateSpace Loop::closed_loop(int pade_order) const {
  const TransferFunction p = plant_.is_rational() ? plant_ : plant_.pade(pade_order);
  const StateSpace P = realize(p);
  const StateSpace C = realize(controller_);  // inputs (r, y), u = C xc + D (r, y)
  const int np = P.order(), nc = C.order();
  if (P.D.norm() != 0.0) throw std::invalid_argument("analysis: the plant must be strictly proper");
  const double dr = C.D(0, 0), dy = C.D(0, 1);
  StateSpace cl;
  cl.A = Eigen::MatrixXd::Zero(np + nc, np + nc);
  cl.A.topLeftCorner(np, np) = P.A + P.B * dy * P.C;
  cl.A.topRightCorner(np, nc) = P.B * C.C;
  cl.A.bottomLeftCorner(nc, np) = C.B.col(1) * P.C;
  cl.A.bottomRightCorner(nc, nc) = C.A;
  cl.B = Eigen::MatrixXd::Zero(np + nc, 1);
  cl.B.topRows(np) = P.B * dr;
  cl.B.bottomRows(nc) = C.B.col(0);
  cl.C = Eigen::MatrixXd::Zero(2, np + nc);
  cl.C.block(0, 0, 1, np) = P.C;       // y
  cl.C.block(1, 0, 1, np) = dy * P.C;  // u = C xc + dr r + dy y
  cl.C.block(1, np, 1, nc) = C.C;
  cl.D = Eigen::MatrixXd::Zero(2, 1);
  cl.D(1, 0) = dr;
  return cl;
}

namespace {
// Diagonal similarity balancing (Parlett & Reinsch): plant and controller states live on very
// different scales, and an unbalanced matrix loses eigenvalue digits.
Eigen::MatrixXd balanced(Eigen::MatrixXd A) {
  const Eigen::Index n = A.rows();
  bool converged = false;
  for (int iter = 0; iter < 100 && !converged; ++iter) {
    converged = true;
    for (Eigen::Index i = 0; i < n; ++i) {
      double c = 0.0, r = 0.0;
      for (Eigen::Index j = 0; j < n; ++j) {
        if (j == i) continue;
        c += std::abs(A(j, i));
        r += std::abs(A(i, j));
      }
      if (c == 0.0 || r == 0.0) continue;
      double f = 1.0;
      const double s = c + r;
      while (c < r / 2.0) {
        c *= 2.0;
        r /= 2.0;
        f *= 2.0;
      }
      while (c >= r * 2.0) {
        c /= 2.0;
        r *= 2.0;
        f /= 2.0;
      }
      if ((c + r) < 0.95 * s) {
        converged = false;
        A.row(i) /= f;
        A.col(i) *= f;
      }
    }
  }
  return A;
}
}  // namespace

std::vector<Complex> Loop::closed_loop_poles(int pade_order) const {
  const StateSpace cl = closed_loop(pade_order);
  Eigen::EigenSolver<Eigen::MatrixXd> es(balanced(cl.A), false);
  std::vector<Complex> p(es.eigenvalues().begin(), es.eigenvalues().end());
  std::sort(p.begin(), p.end(), [](Complex a, Complex b) {
    return a.real() != b.real() ? a.real() > b.real() : a.imag() < b.imag();
  });
  return p;
}

StepResponse Loop::step_response(const AnalysisOptions& opt) const {
  const StateSpace cl = closed_loop(opt.pade_order);
  Eigen::EigenSolver<Eigen::MatrixXd> es(cl.A, false);
  double sigma_min = std::numeric_limits<double>::infinity(), wfast = 0.0;
  const double pade_poles_from =
      plant_.is_rational() ? std::numeric_limits<double>::infinity() : 1.0 / plant_.delay_s();
  for (const Complex& p : es.eigenvalues()) {
    const double m = std::abs(p);
    if (m < pade_poles_from) wfast = std::max(wfast, m);
    if (p.real() < 0) sigma_min = std::min(sigma_min, -p.real());
  }
  if (wfast == 0.0) wfast = pade_poles_from;
  StepResponse r;
  // Long enough for the slowest mode to decay to e^-8, but bounded: a slow pole almost cancelled
  // by a zero (the I taming of paper 000) would otherwise ask for seconds of a kHz loop.
  double dur = opt.step_duration_s;
  if (dur <= 0) dur = std::clamp(8.0 / sigma_min, 30.0 / wfast, 3000.0 / wfast);
  const double dt = std::min(dur / 2000.0, 0.05 / wfast);
  const int n = static_cast<int>(std::ceil(dur / dt));
  // Exact for a step input: ZOH discretization of the closed loop.
  const StateSpace d = zoh(cl, dt);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(cl.order());
  // Closed-loop DC gain -C A^-1 B (finite for a stable loop).
  r.final_value = (cl.D - cl.C * cl.A.fullPivLu().solve(cl.B))(0, 0);
  std::vector<double> y(static_cast<std::size_t>(n) + 1), u(static_cast<std::size_t>(n) + 1);
  for (int k = 0; k <= n; ++k) {
    const Eigen::VectorXd out = cl.C * x + cl.D;
    y[static_cast<std::size_t>(k)] = out(0);
    u[static_cast<std::size_t>(k)] = out(1);
    x = d.A * x + d.B;
  }
  r.duration_s = n * dt;
  r.dt_s = dt;
  const double yf = r.final_value;
  r.peak_value = *std::max_element(y.begin(), y.end());
  r.overshoot_pct = std::max(0.0, (r.peak_value - yf) / std::abs(yf) * 100.0);
  const double band = opt.settling_band * std::abs(yf);
  int last_out = -1;
  for (int k = n; k >= 0; --k) {
    if (std::abs(y[static_cast<std::size_t>(k)] - yf) > band) {
      last_out = k;
      break;
    }
  }
  r.settled = last_out < n;
  r.settling_time_s = r.settled ? (last_out + 1) * dt : kNaN;
  int k10 = -1, k90 = -1;
  for (int k = 0; k <= n; ++k) {
    const double v = y[static_cast<std::size_t>(k)] / yf;
    if (k10 < 0 && v >= 0.1) k10 = k;
    if (k90 < 0 && v >= 0.9) {
      k90 = k;
      break;
    }
  }
  r.rise_time_s = (k10 >= 0 && k90 >= 0) ? (k90 - k10) * dt : kNaN;
  // Keep at most ~4000 points for plots and JSON, always including the peak region.
  const int stride = std::max(1, n / 4000);
  for (int k = 0; k <= n; k += stride) {
    r.t_s.push_back(k * dt);
    r.y.push_back(y[static_cast<std::size_t>(k)]);
    r.u.push_back(u[static_cast<std::size_t>(k)]);
  }
  return r;
}

LoopAnalysis Loop::analyze(const AnalysisOptions& opt) const {
  LoopAnalysis a;
  const std::vector<double> w = frequency_grid(opt);
  a.w_min_rad_s = w.front();
  a.w_max_rad_s = w.back();
  const auto lmag = [&](double x) { return std::log(std::abs(L(x))); };
  const auto phase = [&](double x) { return loop_phase_deg(x); };
  // Phase crossings: the phase passes -180 - 360 k.
  const auto branch = [](double ph) { return std::floor((ph + 180.0) / 360.0); };
  double pm = std::numeric_limits<double>::infinity();
  a.crossover_hz = kNaN;
  a.phase_margin_deg = kNaN;
  double prev_l = lmag(w[0]), prev_ph = phase(w[0]);
  for (std::size_t i = 1; i < w.size(); ++i) {
    const double l = lmag(w[i]), ph = phase(w[i]);
    if ((l > 0) != (prev_l > 0)) {
      const double wc = bisect_log(lmag, w[i - 1], w[i], prev_l);
      a.gain_crossovers_hz.push_back(wc / kTwoPi);
      double m = std::fmod(phase(wc) + 180.0, 360.0);
      if (m > 180.0) m -= 360.0;
      if (m <= -180.0) m += 360.0;
      // With several crossings (the resonant piezo loops), the headline margin is the one
      // closest to -1: the smallest phase rotation, either way, that would close the loop
      // through the critical point. Every crossing is listed in gain_crossovers_hz.
      if (std::abs(m) < pm) {
        pm = std::abs(m);
        a.crossover_hz = wc / kTwoPi;
        a.phase_margin_deg = m;
      }
    }
    if (branch(ph) != branch(prev_ph)) {
      const double level = -180.0 + 360.0 * std::max(branch(ph), branch(prev_ph));
      const auto f = [&](double x) { return phase(x) - level; };
      const double wp = bisect_log(f, w[i - 1], w[i], prev_ph - level);
      a.phase_crossovers_hz.push_back(wp / kTwoPi);
      const double g = db(std::abs(L(wp)));
      Margin mg{std::abs(g), wp / kTwoPi};
      auto& slot = g > 0 ? a.lower_gain_margin : a.upper_gain_margin;
      if (!slot || mg.db < slot->db) slot = mg;
    }
    prev_l = l;
    prev_ph = ph;
  }
  // Closed-loop magnitudes.
  const double lvl = db(std::sqrt(0.5));  // -3.01 dB
  a.bandwidth_hz = kNaN;
  a.band_edge_3db_hz = kNaN;
  const auto tdb = [&](double x) { return db(std::abs(T(x))); };
  double prev_t = tdb(w[0]);
  for (std::size_t i = 1; i < w.size(); ++i) {
    const double t = tdb(w[i]);
    if (std::isnan(a.bandwidth_hz) && t < lvl && prev_t >= lvl)
      a.bandwidth_hz =
          bisect_log([&](double x) { return tdb(x) - lvl; }, w[i - 1], w[i], prev_t - lvl) / kTwoPi;
    if (std::isnan(a.band_edge_3db_hz) && std::abs(t) > -lvl && std::abs(prev_t) <= -lvl) {
      const auto f = [&](double x) { return std::abs(tdb(x)) + lvl; };
      a.band_edge_3db_hz = bisect_log(f, w[i - 1], w[i], std::abs(prev_t) + lvl) / kTwoPi;
    }
    prev_t = t;
  }
  const auto peak = [&](auto mag_db, double& peak_db, double& peak_hz) {
    const auto [v, wp] = peak_on_grid(mag_db, w);
    peak_db = v;
    peak_hz = wp / kTwoPi;
  };
  peak(tdb, a.peak_T_db, a.peak_T_hz);
  peak([&](double x) { return db(std::abs(S(x))); }, a.peak_S_db, a.peak_S_hz);
  peak([&](double x) { return db(std::abs(E(x))); }, a.peak_E_db, a.peak_E_hz);

  a.pade_order = plant_.is_rational() ? 0 : opt.pade_order;
  a.closed_loop_poles = closed_loop_poles(opt.pade_order);
  a.stable = std::all_of(a.closed_loop_poles.begin(), a.closed_loop_poles.end(),
                         [](Complex p) { return p.real() < 0.0; });
  if (a.stable) a.step = step_response(opt);
  return a;
}

}  // namespace nanoloop::controllers
