#include "nanoloop/controllers/transfer_function.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace nanoloop::controllers {

TransferFunction::TransferFunction(Polynomial num, Polynomial den, double delay_s)
    : num_(std::move(num)), den_(std::move(den)), delay_s_(delay_s) {
  if (den_.is_zero()) throw std::invalid_argument("TransferFunction: denominator is zero");
  if (!(delay_s_ >= 0.0) || !std::isfinite(delay_s_))
    throw std::invalid_argument("TransferFunction: delay must be finite and >= 0");
}

Complex TransferFunction::operator()(Complex s) const noexcept {
  Complex v = num_(s) / den_(s);
  if (delay_s_ != 0.0) v *= std::exp(-delay_s_ * s);
  return v;
}

double TransferFunction::dc_gain() const noexcept { return num_[0] / den_[0]; }

TransferFunction TransferFunction::pade(int order) const {
  if (delay_s_ == 0.0) return *this;
  const TransferFunction d = pade_delay(delay_s_, order);
  return {num_ * d.num(), den_ * d.den(), 0.0};
}

TransferFunction pade_delay(double tau_s, int order) {
  if (order < 1) throw std::invalid_argument("pade_delay: order must be >= 1");
  // paper 002 eq (17): p(s) = sum_k C(n,k) (2n-k)! / (2n)! s^k, approximant p(-s tau)/p(s tau).
  const int n = order;
  std::vector<double> p(static_cast<std::size_t>(n + 1));
  double binom = 1.0;
  for (int k = 0; k <= n; ++k) {
    if (k > 0) binom = binom * (n - k + 1) / k;
    double ratio = 1.0;  // (2n-k)!/(2n)!
    for (int j = 0; j < k; ++j) ratio /= (2 * n - j);
    p[static_cast<std::size_t>(k)] = binom * ratio * std::pow(tau_s, k);
  }
  std::vector<double> q = p;
  for (std::size_t k = 1; k < q.size(); k += 2) q[k] = -q[k];
  return {Polynomial(q), Polynomial(p), 0.0};
}

TransferFunction operator*(const TransferFunction& a, const TransferFunction& b) {
  return {a.num_ * b.num_, a.den_ * b.den_, a.delay_s_ + b.delay_s_};
}

TransferFunction operator+(const TransferFunction& a, const TransferFunction& b) {
  if (a.delay_s_ != b.delay_s_)
    throw std::invalid_argument("TransferFunction: cannot add terms with different dead times");
  if (a.den_ == b.den_) return {a.num_ + b.num_, a.den_, a.delay_s_};
  return {a.num_ * b.den_ + b.num_ * a.den_, a.den_ * b.den_, a.delay_s_};
}

TransferFunction operator-(const TransferFunction& a, const TransferFunction& b) {
  return a + (-1.0 * b);
}

TransferFunction operator*(double k, const TransferFunction& a) {
  return {k * a.num_, a.den_, a.delay_s_};
}

namespace {
std::string poly_string(const Polynomial& p, const char* var) {
  std::ostringstream os;
  os.precision(6);
  bool first = true;
  for (int k = p.degree(); k >= 0; --k) {
    const double c = p[k];
    if (c == 0.0 && !(first && k == 0)) continue;
    if (!first)
      os << (c < 0 ? " - " : " + ");
    else if (c < 0)
      os << "-";
    const double m = std::abs(c);
    if (k == 0 || m != 1.0) os << m;
    if (k >= 1) os << (k == 0 || m != 1.0 ? " " : "") << var;
    if (k >= 2) os << "^" << k;
    first = false;
  }
  return os.str();
}
}  // namespace

std::string TransferFunction::to_string(const char* var) const {
  std::string s = "(" + poly_string(num_, var) + ") / (" + poly_string(den_, var) + ")";
  if (delay_s_ != 0.0) {
    std::ostringstream os;
    os << " * exp(-" << delay_s_ << " " << var << ")";
    s += os.str();
  }
  return s;
}

}  // namespace nanoloop::controllers
