#include "nanoloop/controllers/sampled_loop.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "frequency_search.hpp"

namespace nanoloop::controllers {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kTwoPi = 2.0 * M_PI;

// Wraps 180 + phase to (-180, 180].
double margin_deg(Complex l) {
  double m = std::arg(l) * 180.0 / M_PI + 180.0;
  while (m > 180.0) m -= 360.0;
  while (m <= -180.0) m += 360.0;
  return m;
}

SampledPole describe(Complex z, double dt) {
  SampledPole p;
  p.z = z;
  p.magnitude = std::abs(z);
  if (p.magnitude > 0.0) {
    const Complex s = std::log(z) / dt;
    const double ws = std::abs(s);
    p.frequency_hz = ws / kTwoPi;
    p.damping = ws > 0.0 ? -s.real() / ws : 1.0;
  } else {
    p.frequency_hz = std::numeric_limits<double>::infinity();
    p.damping = 1.0;
  }
  return p;
}

}  // namespace

SampledLoop::SampledLoop(const TransferFunction& plant, const RuntimeCoefficients& controller,
                         double computation_delay_s)
    : c_(controller), dt_s_(controller.dt_s) {
  if (!(dt_s_ > 0.0) || !std::isfinite(dt_s_))
    throw std::invalid_argument(
        "sampled loop: the controller's sample period must be finite and > 0");
  if (!(computation_delay_s >= 0.0) || !std::isfinite(computation_delay_s))
    throw std::invalid_argument("sampled loop: the computation delay must be finite and >= 0");
  if (plant.num().degree() >= plant.den().degree())
    throw std::invalid_argument("sampled loop: the plant must be strictly proper");
  delay_s_ = plant.delay_s() + computation_delay_s;
  if (delay_s_ / dt_s_ > 10000.0)
    throw std::invalid_argument("sampled loop: a dead time of " + std::to_string(delay_s_) +
                                " s is more than 10000 samples");
  const DelayedZoh z = zoh_with_delay(realize(plant.without_delay()), delay_s_, dt_s_);
  phi_ = z.phi;
  gamma0_ = z.gamma0;
  gamma1_ = z.gamma1;
  cp_ = z.c;
  d_ = z.delay.whole_samples;
  plant_poles_ = plant.poles();

  // State (x, v_1 .. v_{d+1}) with v_j[k] = u[k-j]: the held inputs still in flight.
  const int n = static_cast<int>(phi_.rows());
  const int m = d_ + 1;
  plant_d_.dt_s = dt_s_;
  plant_d_.A = Eigen::MatrixXd::Zero(n + m, n + m);
  plant_d_.B = Eigen::MatrixXd::Zero(n + m, 1);
  plant_d_.C = Eigen::MatrixXd::Zero(1, n + m);
  plant_d_.D = Eigen::MatrixXd::Zero(1, 1);
  plant_d_.A.topLeftCorner(n, n) = phi_;
  // u[k-d]: the input itself when d = 0, else v_d.
  if (d_ == 0)
    plant_d_.B.topRows(n) = gamma0_;
  else
    plant_d_.A.block(0, n + d_ - 1, n, 1) = gamma0_;
  plant_d_.A.block(0, n + d_, n, 1) = gamma1_;                     // u[k-d-1] = v_{d+1}
  plant_d_.B(n, 0) = 1.0;                                          // v_1[k+1] = u[k]
  for (int j = 1; j < m; ++j) plant_d_.A(n + j, n + j - 1) = 1.0;  // v_{j+1}[k+1] = v_j[k]
  plant_d_.C.leftCols(n) = cp_;
}

Complex SampledLoop::P(double w) const {
  const Complex z = std::exp(Complex(0.0, w * dt_s_));
  const auto n = phi_.rows();
  const Eigen::MatrixXcd zi = z * Eigen::MatrixXcd::Identity(n, n) - phi_.cast<Complex>();
  const Eigen::VectorXcd g = gamma0_.cast<Complex>() + gamma1_.cast<Complex>() / z;
  const Complex x = (cp_.cast<Complex>() * zi.partialPivLu().solve(g))(0);
  return x * std::pow(z, -d_);
}

Complex SampledLoop::Cy(double w) const { return -frequency_response(c_, w, 1); }
Complex SampledLoop::Cr(double w) const { return frequency_response(c_, w, 0); }

StateSpace SampledLoop::closed_loop() const {
  const StateSpace& P = plant_d_;
  const int np = P.order(), nc = c_.n;
  Eigen::MatrixXd Ac(nc, nc), Bc(nc, 2), Cc(1, nc);
  for (int i = 0; i < nc; ++i) {
    for (int j = 0; j < nc; ++j) Ac(i, j) = c_.A[static_cast<std::size_t>(i * nc + j)];
    Bc(i, 0) = c_.B[static_cast<std::size_t>(i * 2)];
    Bc(i, 1) = c_.B[static_cast<std::size_t>(i * 2 + 1)];
    Cc(0, i) = c_.C[static_cast<std::size_t>(i)];
  }
  const double dr = c_.D[0], dy = c_.D[1];
  // u = Cc xc + dr r + dy y, y = Cp xp.
  StateSpace cl;
  cl.dt_s = dt_s_;
  cl.A = Eigen::MatrixXd::Zero(np + nc, np + nc);
  cl.A.topLeftCorner(np, np) = P.A + P.B * dy * P.C;
  if (nc > 0) {
    cl.A.topRightCorner(np, nc) = P.B * Cc;
    cl.A.bottomLeftCorner(nc, np) = Bc.col(1) * P.C;
    cl.A.bottomRightCorner(nc, nc) = Ac;
  }
  cl.B = Eigen::MatrixXd::Zero(np + nc, 1);
  cl.B.topRows(np) = P.B * dr;
  if (nc > 0) cl.B.bottomRows(nc) = Bc.col(0);
  cl.C = Eigen::MatrixXd::Zero(1, np + nc);
  cl.C.leftCols(np) = P.C;
  cl.D = Eigen::MatrixXd::Zero(1, 1);
  return cl;
}

std::vector<SampledPole> SampledLoop::closed_loop_poles() const {
  const StateSpace cl = closed_loop();
  Eigen::EigenSolver<Eigen::MatrixXd> es(cl.A, false);
  std::vector<SampledPole> p;
  for (const Complex& z : es.eigenvalues()) p.push_back(describe(z, dt_s_));
  std::sort(p.begin(), p.end(), [](const SampledPole& a, const SampledPole& b) {
    return a.magnitude != b.magnitude ? a.magnitude > b.magnitude : a.z.imag() > b.z.imag();
  });
  return p;
}

std::vector<double> SampledLoop::frequency_grid(int points_per_decade) const {
  const double wn = M_PI / dt_s_;
  // Roots as continuous frequencies: the plant's poles, the controller's (from ln z / T).
  std::vector<Complex> roots = plant_poles_;
  if (c_.n > 0) {
    Eigen::MatrixXd Ac(c_.n, c_.n);
    for (int i = 0; i < c_.n; ++i)
      for (int j = 0; j < c_.n; ++j) Ac(i, j) = c_.A[static_cast<std::size_t>(i * c_.n + j)];
    Eigen::EigenSolver<Eigen::MatrixXd> es(Ac, false);
    for (const Complex& z : es.eigenvalues())
      if (std::abs(z) > 0.0) roots.push_back(std::log(z) / dt_s_);
  }
  double rmin = wn;
  for (const Complex& r : roots)
    if (std::abs(r) > 1e-9 * wn) rmin = std::min(rmin, std::abs(r));
  double wlo = 1e-2 * rmin;
  for (int i = 0; i < 5 && std::abs(L(wlo)) < 1e2 && std::abs(L(wlo)) > 1e-2; ++i) wlo /= 10.0;
  const double whi = wn * (1.0 - 1e-9);
  const int ppd = std::max(50, points_per_decade);
  const int n = static_cast<int>(std::ceil(std::log10(whi / wlo) * ppd));
  std::vector<double> w;
  w.reserve(static_cast<std::size_t>(n) + 1 + 66 * roots.size());
  for (int i = 0; i <= n; ++i) w.push_back(wlo * std::pow(whi / wlo, static_cast<double>(i) / n));
  // Lightly damped roots change the response within a fraction zeta of |r|: sample densely.
  for (const Complex& r : roots) {
    const double m = std::abs(r);
    if (m < 1e-9 * wn) continue;
    const double z = std::max(std::abs(r.real()) / m, 1e-5);
    for (int k = -32; k <= 32; ++k) {
      const double wk = m * (1.0 + 0.25 * k * z);
      if (wk > wlo && wk < whi) w.push_back(wk);
    }
  }
  std::sort(w.begin(), w.end());
  w.erase(std::unique(w.begin(), w.end()), w.end());
  return w;
}

SampledLoopAnalysis SampledLoop::analyze(int points_per_decade) const {
  SampledLoopAnalysis a;
  a.dt_s = dt_s_;
  a.delay_s = delay_s_;
  a.nyquist_hz = 0.5 / dt_s_;
  a.poles = closed_loop_poles();
  a.spectral_radius = a.poles.empty() ? 0.0 : a.poles.front().magnitude;
  a.stable = a.spectral_radius < 1.0;

  const std::vector<double> w = frequency_grid(points_per_decade);
  const auto lmag = [&](double x) { return std::log(std::abs(L(x))); };
  const auto lim = [&](double x) { return L(x).imag(); };
  a.crossover_hz = kNaN;
  a.phase_margin_deg = kNaN;
  double best = std::numeric_limits<double>::infinity();
  const auto phase_crossing = [&](double wp) {
    a.phase_crossovers_hz.push_back(wp / kTwoPi);
    const double g = db(std::abs(L(wp)));
    const Margin mg{std::abs(g), wp / kTwoPi};
    auto& slot = g > 0 ? a.lower_gain_margin : a.upper_gain_margin;
    if (!slot || mg.db < slot->db) slot = mg;
  };
  Complex prev = L(w[0]);
  double prev_l = std::log(std::abs(prev));
  for (std::size_t i = 1; i < w.size(); ++i) {
    const Complex cur = L(w[i]);
    const double l = std::log(std::abs(cur));
    if ((l > 0) != (prev_l > 0)) {
      const double wc = detail::bisect_log(lmag, w[i - 1], w[i], prev_l);
      a.gain_crossovers_hz.push_back(wc / kTwoPi);
      const double m = margin_deg(L(wc));
      if (std::abs(m) < best) {
        best = std::abs(m);
        a.crossover_hz = wc / kTwoPi;
        a.phase_margin_deg = m;
      }
    }
    // The negative real axis: Im L changes sign with Re L < 0 at the crossing.
    if ((cur.imag() > 0) != (prev.imag() > 0) && (cur.real() < 0 || prev.real() < 0)) {
      const double wp = detail::bisect_log(lim, w[i - 1], w[i], prev.imag());
      if (L(wp).real() < 0) phase_crossing(wp);
    }
    prev = cur;
    prev_l = l;
  }
  // At the Nyquist frequency z = -1 and L is real: a crossing when it is negative.
  const Complex ln = L(M_PI / dt_s_);
  if (ln.real() < 0 && std::abs(ln.imag()) <= 1e-9 * std::abs(ln)) phase_crossing(M_PI / dt_s_);

  const auto peak = [&](auto mag_db, double& peak_db, double& peak_hz) {
    const auto [v, wp] = detail::peak_on_grid(mag_db, w);
    peak_db = v;
    peak_hz = wp / kTwoPi;
  };
  peak([&](double x) { return db(std::abs(S(x))); }, a.peak_S_db, a.peak_S_hz);
  peak([&](double x) { return db(std::abs(T(x))); }, a.peak_T_db, a.peak_T_hz);
  return a;
}

}  // namespace nanoloop::controllers
