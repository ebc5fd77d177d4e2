#include "nanoloop/controllers/state_space.hpp"

#include <cmath>
#include <stdexcept>
#include <string>
#include <unsupported/Eigen/MatrixFunctions>

namespace nanoloop::controllers {

Complex StateSpace::frequency_response(double w_rad_s, int in, int out) const {
  const Complex s = is_discrete() ? std::exp(Complex(0.0, w_rad_s * dt_s)) : Complex(0.0, w_rad_s);
  const int n = order();
  const Complex d = D(out, in);
  if (n == 0) return d;
  Eigen::MatrixXcd M = s * Eigen::MatrixXcd::Identity(n, n) - A.cast<Complex>();
  Eigen::VectorXcd x = M.partialPivLu().solve(B.col(in).cast<Complex>());
  return (C.row(out).cast<Complex>() * x)(0) + d;
}

namespace {

// Characteristic frequency of a polynomial: (|c_k / c_n|)^(1/(n-k)) for the lowest non-zero c_k.
double characteristic_frequency(const Polynomial& p) {
  const int n = p.degree();
  for (int k = 0; k < n; ++k) {
    if (p[k] != 0.0) return std::pow(std::abs(p[k] / p.leading()), 1.0 / (n - k));
  }
  return 1.0;
}

}  // namespace

std::pair<Polynomial, Polynomial> divide(const Polynomial& a, const Polynomial& b) {
  if (b.is_zero()) throw std::invalid_argument("divide: division by the zero polynomial");
  std::vector<double> r = a.ascending();
  const int nb = b.degree();
  const int na = a.degree();
  if (na < nb) return {Polynomial{0.0}, a};
  std::vector<double> q(static_cast<std::size_t>(na - nb + 1), 0.0);
  for (int k = na - nb; k >= 0; --k) {
    const double c = r[static_cast<std::size_t>(k + nb)] / b.leading();
    q[static_cast<std::size_t>(k)] = c;
    for (int j = 0; j <= nb; ++j) r[static_cast<std::size_t>(k + j)] -= c * b[j];
  }
  r.resize(static_cast<std::size_t>(std::max(nb, 1)));
  return {Polynomial(q), Polynomial(r)};
}

bool divides(const Polynomial& b, const Polynomial& a, double rel_tol) {
  const double w = characteristic_frequency(a);
  const Polynomial as = a.scaled_argument(w);
  const Polynomial bs = b.scaled_argument(w);
  const auto [q, r] = divide((1.0 / as.leading()) * as, (1.0 / bs.leading()) * bs);
  double norm = 0.0;
  for (double c : r.ascending()) norm = std::max(norm, std::abs(c));
  return norm <= rel_tol;
}

StateSpace realize(const std::vector<Polynomial>& nums, const Polynomial& den) {
  const int n = den.degree();
  const int m = static_cast<int>(nums.size());
  for (const Polynomial& p : nums) {
    if (p.degree() > n) throw std::invalid_argument("realize: transfer function is not proper");
  }
  const double ws = n > 0 ? characteristic_frequency(den) : 1.0;
  // In s' = s / ws: den'(s') = den(ws s') / (d_n ws^n) is monic with O(1) coefficients.
  const double norm = den.leading() * std::pow(ws, n);
  const Polynomial dsc = (1.0 / norm) * den.scaled_argument(ws);
  StateSpace ss;
  ss.A = Eigen::MatrixXd::Zero(n, n);
  ss.B = Eigen::MatrixXd::Zero(n, m);
  ss.C = Eigen::MatrixXd::Zero(1, n);
  ss.D = Eigen::MatrixXd::Zero(1, m);
  for (int i = 0; i < n; ++i) {
    ss.A(i, 0) = -dsc[n - 1 - i];
    if (i + 1 < n) ss.A(i, i + 1) = 1.0;
  }
  if (n > 0) ss.C(0, 0) = 1.0;
  for (int j = 0; j < m; ++j) {
    const Polynomial nsc = (1.0 / norm) * nums[static_cast<std::size_t>(j)].scaled_argument(ws);
    const double d = nsc[n];
    ss.D(0, j) = d;
    const Polynomial rem = nsc - d * dsc;  // degree < n
    for (int i = 0; i < n; ++i) ss.B(i, j) = rem[n - 1 - i];
  }
  ss.A *= ws;
  ss.B *= ws;
  return ss;
}

StateSpace realize(const TransferFunction& tf) { return realize({tf.num()}, tf.den()); }

StateSpace realize(const TwoDof& c) {
  const Polynomial& dr = c.cr.den();
  const Polynomial& dy = c.cy.den();
  Polynomial den;
  Polynomial nr;
  Polynomial ny;
  // Use the larger denominator when it contains the other (c1 = N1/s^2 inside c1 + c2 of
  // paper 002), so the realization stays minimal; otherwise the product.
  if (dr == dy) {
    den = dr;
    nr = c.cr.num();
    ny = c.cy.num();
  } else if (dy.degree() >= dr.degree() && divides(dr, dy)) {
    den = dy;
    nr = c.cr.num() * divide(dy, dr).first;
    ny = c.cy.num();
  } else if (dr.degree() > dy.degree() && divides(dy, dr)) {
    den = dr;
    nr = c.cr.num();
    ny = c.cy.num() * divide(dr, dy).first;
  } else {
    den = dr * dy;
    nr = c.cr.num() * dy;
    ny = c.cy.num() * dr;
  }
  return realize({nr, -ny}, den);
}

StateSpace zoh(const StateSpace& sys, double dt_s) {
  if (sys.is_discrete()) throw std::invalid_argument("zoh: model is already discrete");
  if (!(dt_s > 0.0) || !std::isfinite(dt_s))
    throw std::invalid_argument("zoh: sample period must be finite and > 0");
  const int n = sys.order();
  const int m = sys.inputs();
  Eigen::MatrixXd M = Eigen::MatrixXd::Zero(n + m, n + m);
  M.topLeftCorner(n, n) = sys.A * dt_s;
  M.topRightCorner(n, m) = sys.B * dt_s;
  const Eigen::MatrixXd E = M.exp();
  StateSpace d;
  d.A = E.topLeftCorner(n, n);
  d.B = E.topRightCorner(n, m);
  d.C = sys.C;
  d.D = sys.D;
  d.dt_s = dt_s;
  return d;
}

StateSpace tustin(const StateSpace& sys, double dt_s, double prewarp_rad_s) {
  if (sys.is_discrete()) throw std::invalid_argument("tustin: model is already discrete");
  if (!(dt_s > 0.0) || !std::isfinite(dt_s))
    throw std::invalid_argument("tustin: sample period must be finite and > 0");
  if (!(prewarp_rad_s >= 0.0) || prewarp_rad_s * dt_s >= M_PI)
    throw std::invalid_argument("tustin: prewarp frequency must lie in [0, Nyquist)");
  // Trapezoidal rule x[k+1] = x[k] + a (f[k+1] + f[k]); a = dt/2, or tan(wp dt/2)/wp prewarped.
  // With xi = (I - aA) x - aB w the update is explicit:
  //   Ad = (I + aA) M, Bd = 2a M B, Cd = C M, Dd = D + a C M B, M = (I - aA)^-1.
  const double a =
      prewarp_rad_s > 0.0 ? std::tan(prewarp_rad_s * dt_s / 2.0) / prewarp_rad_s : dt_s / 2.0;
  const int n = sys.order();
  const Eigen::MatrixXd I = Eigen::MatrixXd::Identity(n, n);
  const Eigen::MatrixXd Mi = (I - a * sys.A).inverse();
  StateSpace d;
  d.A = (I + a * sys.A) * Mi;
  d.B = 2.0 * a * Mi * sys.B;
  d.C = sys.C * Mi;
  d.D = sys.D + a * sys.C * Mi * sys.B;
  d.dt_s = dt_s;
  return d;
}

DelaySplit split_delay(double delay_s, double dt_s) {
  if (!(dt_s > 0.0) || !std::isfinite(dt_s))
    throw std::invalid_argument("sample period must be finite and > 0 (got " +
                                std::to_string(dt_s) + " s)");
  if (!(delay_s >= 0.0) || !std::isfinite(delay_s))
    throw std::invalid_argument("dead time must be finite and >= 0 (got " +
                                std::to_string(delay_s) + " s)");
  const double n = delay_s / dt_s;
  if (n > 100000.0)
    throw std::invalid_argument("dead time of " + std::to_string(delay_s) + " s is " +
                                std::to_string(n) + " samples; at most 100000 are supported");
  const double whole = std::round(n);
  if (std::abs(n - whole) <= 1e-9) return {static_cast<int>(whole), 0.0};
  const double d = std::floor(n);
  return {static_cast<int>(d), n - d};
}

DelayedZoh zoh_with_delay(const StateSpace& continuous, double delay_s, double dt_s) {
  if (continuous.is_discrete()) throw std::invalid_argument("plant model must be continuous-time");
  if (continuous.inputs() != 1 || continuous.outputs() != 1)
    throw std::invalid_argument("plant model must have one input and one output");
  if (continuous.D(0, 0) != 0.0)
    throw std::invalid_argument("plant model must be strictly proper (D = 0)");
  DelayedZoh p;
  p.delay = split_delay(delay_s, dt_s);
  const double f = p.delay.fraction;
  const StateSpace full = zoh(continuous, dt_s);
  p.phi = full.A;
  if (f == 0.0) {
    p.gamma0 = full.B.col(0);
    p.gamma1 = Eigen::VectorXd::Zero(continuous.order());
  } else {
    const StateSpace late = zoh(continuous, (1.0 - f) * dt_s);
    const StateSpace early = zoh(continuous, f * dt_s);
    p.gamma0 = late.B.col(0);
    p.gamma1 = late.A * early.B.col(0);
  }
  p.c = continuous.C.row(0);
  return p;
}

}  // namespace nanoloop::controllers
