#include "nanoloop/controllers/polynomial.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace nanoloop::controllers {

Polynomial::Polynomial(std::vector<double> ascending) : c_(std::move(ascending)) {
  if (c_.empty()) c_.push_back(0.0);
  trim();
}

Polynomial::Polynomial(std::initializer_list<double> ascending)
    : Polynomial(std::vector<double>(ascending)) {}

Polynomial Polynomial::descending(std::vector<double> coefficients) {
  std::reverse(coefficients.begin(), coefficients.end());
  return Polynomial(std::move(coefficients));
}

Polynomial Polynomial::from_roots(const std::vector<Complex>& roots) {
  std::vector<Complex> c{Complex(1.0)};
  for (const Complex& r : roots) {
    std::vector<Complex> next(c.size() + 1, Complex(0.0));
    for (std::size_t i = 0; i < c.size(); ++i) {
      next[i + 1] += c[i];
      next[i] -= r * c[i];
    }
    c = std::move(next);
  }
  std::vector<double> real(c.size());
  for (std::size_t i = 0; i < c.size(); ++i) {
    // Conjugate pairs make the imaginary parts cancel; what is left is rounding.
    const double scale = std::max(1.0, std::abs(c[i]));
    if (std::abs(c[i].imag()) > 1e-9 * scale) {
      throw std::invalid_argument(
          "Polynomial::from_roots: complex roots must come in conjugate pairs");
    }
    real[i] = c[i].real();
  }
  return Polynomial(std::move(real));
}

double Polynomial::operator[](int power) const noexcept {
  if (power < 0 || power > degree()) return 0.0;
  return c_[static_cast<std::size_t>(power)];
}

Complex Polynomial::operator()(Complex s) const noexcept {
  Complex acc(0.0);
  for (auto it = c_.rbegin(); it != c_.rend(); ++it) acc = acc * s + *it;
  return acc;
}

double Polynomial::operator()(double s) const noexcept {
  double acc = 0.0;
  for (auto it = c_.rbegin(); it != c_.rend(); ++it) acc = acc * s + *it;
  return acc;
}

Polynomial Polynomial::derivative() const {
  if (degree() == 0) return Polynomial{0.0};
  std::vector<double> d(c_.size() - 1);
  for (std::size_t i = 1; i < c_.size(); ++i) d[i - 1] = static_cast<double>(i) * c_[i];
  return Polynomial(std::move(d));
}

std::vector<Complex> Polynomial::roots() const {
  // Roots at the origin are exact (integrators): take them out before the eigenvalue solve,
  // which would return them as +-1e-20 and let a stability test call an integrator unstable.
  std::size_t zeros = 0;
  while (zeros + 1 < c_.size() && c_[zeros] == 0.0) ++zeros;
  const Polynomial p0(
      std::vector<double>(c_.begin() + static_cast<std::ptrdiff_t>(zeros), c_.end()));
  std::vector<Complex> r(zeros, Complex(0.0));
  const int n = p0.degree();
  if (n >= 1) {
    // Frequency-scale first so the companion matrix is well conditioned: the papers'
    // polynomials have coefficients from 1 to 1e22.
    const double w = std::pow(std::abs(p0[0] / p0.leading()), 1.0 / n);
    const Polynomial p = p0.scaled_argument(w);
    Eigen::MatrixXd companion = Eigen::MatrixXd::Zero(n, n);
    for (int i = 1; i < n; ++i) companion(i, i - 1) = 1.0;
    for (int i = 0; i < n; ++i) companion(i, n - 1) = -p[i] / p.leading();
    Eigen::EigenSolver<Eigen::MatrixXd> es(companion, false);
    for (int i = 0; i < n; ++i) r.push_back(es.eigenvalues()(i) * w);
  }
  std::sort(r.begin(), r.end(), [](Complex a, Complex b) {
    return a.real() != b.real() ? a.real() > b.real() : a.imag() < b.imag();
  });
  return r;
}

Polynomial Polynomial::scaled_argument(double a) const {
  std::vector<double> c = c_;
  double ak = 1.0;
  for (double& ci : c) {
    ci *= ak;
    ak *= a;
  }
  return Polynomial(std::move(c));
}

void Polynomial::trim() {
  while (c_.size() > 1 && c_.back() == 0.0) c_.pop_back();
}

Polynomial operator+(const Polynomial& a, const Polynomial& b) {
  std::vector<double> c(std::max(a.c_.size(), b.c_.size()), 0.0);
  for (std::size_t i = 0; i < a.c_.size(); ++i) c[i] += a.c_[i];
  for (std::size_t i = 0; i < b.c_.size(); ++i) c[i] += b.c_[i];
  return Polynomial(std::move(c));
}

Polynomial operator-(const Polynomial& a) { return -1.0 * a; }
Polynomial operator-(const Polynomial& a, const Polynomial& b) { return a + (-b); }

Polynomial operator*(const Polynomial& a, const Polynomial& b) {
  std::vector<double> c(a.c_.size() + b.c_.size() - 1, 0.0);
  for (std::size_t i = 0; i < a.c_.size(); ++i)
    for (std::size_t j = 0; j < b.c_.size(); ++j) c[i + j] += a.c_[i] * b.c_[j];
  return Polynomial(std::move(c));
}

Polynomial operator*(double k, const Polynomial& a) {
  std::vector<double> c = a.c_;
  for (double& ci : c) ci *= k;
  return Polynomial(std::move(c));
}

}  // namespace nanoloop::controllers
