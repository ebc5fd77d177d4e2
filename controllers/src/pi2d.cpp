#include "nanoloop/controllers/pi2d.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace nanoloop::controllers {

double Mode::w_rad_s() const { return std::sqrt(w2); }
double Mode::zeta() const { return a1 / (2.0 * std::sqrt(w2)); }

void Mode::validate(int index) const {
  auto bad = [&](const char* field, double v, const char* allowed) {
    std::ostringstream os;
    os << "mode " << index << ": " << field << " = " << v << " is not allowed (" << allowed << ")";
    throw std::invalid_argument(os.str());
  };
  if (!std::isfinite(sigma2) || sigma2 == 0.0) bad("sigma^2", sigma2, "finite and non-zero");
  if (!std::isfinite(a1) || a1 < 0.0) bad("a1 = 2 zeta w", a1, "finite and >= 0");
  if (!std::isfinite(w2) || w2 <= 0.0) bad("w^2", w2, "finite and > 0");
}

TransferFunction modal_plant(const std::vector<Mode>& modes, double delay_s) {
  if (modes.empty()) throw std::invalid_argument("modal_plant: at least one mode is needed");
  TransferFunction g{Polynomial{0.0}, Polynomial{1.0}};
  for (std::size_t i = 0; i < modes.size(); ++i) {
    const Mode& m = modes[i];
    m.validate(static_cast<int>(i) + 1);
    g = g + TransferFunction{Polynomial{m.sigma2}, Polynomial{m.w2, m.a1, 1.0}};
  }
  return g.with_delay(delay_s);
}

std::vector<Complex> butterworth_poles(double radius_rad_s, int n) {
  if (!(radius_rad_s > 0.0)) throw std::invalid_argument("butterworth_poles: radius must be > 0");
  std::vector<Complex> p;
  for (int k = 0; k < n; ++k) {
    const double th = M_PI / 2.0 + M_PI * (2.0 * k + 1.0) / (2.0 * n);
    p.push_back(std::polar(radius_rad_s, th));
  }
  return p;
}

TransferFunction Pi2dCoefficients::c1() const {
  return {Polynomial{N10, N11}, Polynomial{0.0, 0.0, 1.0}};  // eq (4)
}

TransferFunction Pi2dCoefficients::c2() const {
  return {Polynomial{N20, N21}, Polynomial{D20, D21, 1.0}};  // eq (5)
}

Pi2dCoefficients pi2d_from_characteristic(const Mode& m, const std::array<double, 6>& K) {
  // eq (9), solved in sequence. Erratum: eq (8) prints K3 = (N21 + N11) + ..., without the
  // factor sigma_1^2; the closed loop of eq (6)/(10) has sigma_1^2 (N21 + N11), and eq (9) (the
  // N21 line divides by sigma_1^2) follows the correct form. We follow eq (9); see
  // tests/unit/controllers/test_pi2d.cpp (Eq8ErratumSigmaSquaredOnK3).
  const double s2 = m.sigma2;
  const double a1 = m.a1;  // 2 zeta_1 w_1
  const double w2 = m.w2;  // w_1^2
  Pi2dCoefficients c;
  c.D21 = K[5] - a1;
  c.D20 = K[4] - w2 - a1 * c.D21;
  if (std::abs(c.D20) < 1e-12 * std::max(1.0, std::abs(K[4])))
    throw std::invalid_argument(
        "pole placement is singular: D20 = 0, so N10 = K0/(sigma^2 D20) has no solution; choose "
        "other poles");
  c.N10 = K[0] / (s2 * c.D20);
  c.N11 = (K[1] - s2 * c.D21 * c.N10) / (s2 * c.D20);
  c.N20 = (K[2] - c.D20 * w2 - (c.D21 * c.N11 + c.N10) * s2) / s2;
  c.N21 = (K[3] - c.D21 * w2 - a1 * c.D20 - c.N11 * s2) / s2;
  return c;
}

namespace {

// Truncated Taylor series in (p - p0), enough terms for a pole of multiplicity 6: evaluating the
// characteristic function on it gives the function and its derivatives at p0 at once, which is
// what the paper's A' (derivative conditions for repeated poles) needs.
constexpr int kJet = 6;
struct Jet {
  std::array<Complex, kJet> c{};
  static Jet variable(Complex p0) {
    Jet j;
    j.c[0] = p0;
    j.c[1] = 1.0;
    return j;
  }
  static Jet constant(Complex v) {
    Jet j;
    j.c[0] = v;
    return j;
  }
};
Jet operator+(const Jet& a, const Jet& b) {
  Jet r;
  for (int i = 0; i < kJet; ++i)
    r.c[static_cast<std::size_t>(i)] =
        a.c[static_cast<std::size_t>(i)] + b.c[static_cast<std::size_t>(i)];
  return r;
}
Jet operator*(const Jet& a, const Jet& b) {
  Jet r;
  for (std::size_t i = 0; i < kJet; ++i)
    for (std::size_t j = 0; i + j < kJet; ++j) r.c[i + j] += a.c[i] * b.c[j];
  return r;
}
Jet operator*(double k, const Jet& a) {
  Jet r = a;
  for (Complex& v : r.c) v *= k;
  return r;
}
// exp(-tau p) for p = p0 + eps: exp(-tau p0) * sum (-tau eps)^k / k!
Jet delay_jet(Complex p0, double tau) {
  Jet r;
  Complex term = std::exp(-tau * p0);
  for (int k = 0; k < kJet; ++k) {
    r.c[static_cast<std::size_t>(k)] = term;
    term *= -tau / (k + 1.0);
  }
  return r;
}

// The characteristic function with delay, linear in K (eq 11):
//   Q(p) = c(p) + sum_i a_i(p) K_i.
// Derived from eq (10) with eq (8) (sigma^2 corrected): the s^3 and s^2 terms become
//   E K3 + (1 - E)(D21 w2 + a1 D20)  and  E K2 + (1 - E) D20 w2, E = exp(-tau p),
// with D21, D20 eliminated through K5 and K4. Term by term this is eqs (13)-(14).
struct Row {
  std::array<Jet, 6> a;
  Jet c;
};
Row characteristic_row(const Mode& m, Complex p0, double tau) {
  const double a1 = m.a1;
  const double w2 = m.w2;
  const Jet p = Jet::variable(p0);
  const Jet E = delay_jet(p0, tau);
  const Jet one_m_E = Jet::constant(1.0) + (-1.0 * E);
  const Jet p2 = p * p, p3 = p2 * p, p4 = p3 * p, p5 = p4 * p, p6 = p5 * p;
  Row r;
  r.a[0] = E;
  r.a[1] = E * p;
  r.a[2] = E * p2;
  r.a[3] = E * p3;
  r.a[4] = p4 + one_m_E * (a1 * p3 + w2 * p2);                      // a_{n,5}
  r.a[5] = p5 + one_m_E * ((w2 - a1 * a1) * p3 + (-a1 * w2) * p2);  // a_{n,6}
  r.c =
      p6 + one_m_E * ((a1 * a1 * a1 - 2.0 * a1 * w2) * p3 + (a1 * a1 * w2 - w2 * w2) * p2);  // -b_n
  return r;
}

}  // namespace

std::array<double, 6> pi2d_place_characteristic(const Mode& m, const std::vector<Complex>& poles,
                                                double delay_s) {
  if (poles.size() != 6) {
    throw std::invalid_argument("2DOF-PI2D places exactly 6 closed-loop poles (got " +
                                std::to_string(poles.size()) + ")");
  }
  if (!(delay_s >= 0.0) || !std::isfinite(delay_s))
    throw std::invalid_argument("delay must be finite and >= 0 (got " + std::to_string(delay_s) +
                                ")");
  double scale = 0.0;
  for (const Complex& p : poles) scale = std::max(scale, std::abs(p));
  for (const Complex& p : poles) {
    if (!(p.real() < 0.0)) {
      std::ostringstream os;
      os << "pole " << p << " is not in the open left half plane";
      throw std::invalid_argument(os.str());
    }
    const bool has_conjugate = std::any_of(poles.begin(), poles.end(), [&](Complex q) {
      return std::abs(q - std::conj(p)) <= 1e-9 * scale;
    });
    if (!has_conjugate) {
      std::ostringstream os;
      os << "pole " << p << " has no conjugate in the set: the controller would be complex";
      throw std::invalid_argument(os.str());
    }
  }
  // Group repeated poles: a pole of multiplicity k contributes Q and its first k-1 derivatives.
  Eigen::Matrix<Complex, 6, 6> A;
  Eigen::Matrix<Complex, 6, 1> b;
  std::vector<bool> used(6, false);
  int row = 0;
  for (std::size_t i = 0; i < 6; ++i) {
    if (used[i]) continue;
    int mult = 0;
    for (std::size_t j = i; j < 6; ++j) {
      if (!used[j] && std::abs(poles[j] - poles[i]) <= 1e-9 * scale) {
        used[j] = true;
        ++mult;
      }
    }
    const Row r = characteristic_row(m, poles[i], delay_s);
    for (int d = 0; d < mult; ++d) {
      // The d-th Taylor coefficient in (p - p0)/scale: same size as the value row.
      const double rs = std::pow(scale, d);
      for (int k = 0; k < 6; ++k)
        A(row, k) = rs * r.a[static_cast<std::size_t>(k)].c[static_cast<std::size_t>(d)];
      b(row) = -rs * r.c.c[static_cast<std::size_t>(d)];
      ++row;
    }
  }
  // Unknowns scaled by R^(6-k) keep the solve well conditioned (K0 ~ R^6 ~ 1e22 for the piezo).
  Eigen::Matrix<Complex, 6, 6> As = A;
  for (int k = 0; k < 6; ++k) As.col(k) *= std::pow(scale, 6 - k);
  const double bs = std::pow(scale, 6);
  Eigen::FullPivLU<Eigen::Matrix<Complex, 6, 6>> lu(As / bs);
  lu.setThreshold(1e-10);
  if (lu.rank() < 6) {
    throw std::invalid_argument(
        "pole placement is singular for these poles and this delay (the 6x6 system of eq (12) "
        "has rank " +
        std::to_string(lu.rank()) + ")");
  }
  const Eigen::Matrix<Complex, 6, 1> Ks = lu.solve(b / bs);
  std::array<double, 6> K{};
  for (int k = 0; k < 6; ++k) {
    const Complex v = Ks(k) * std::pow(scale, 6 - k);
    if (std::abs(v.imag()) > 1e-6 * std::max(std::abs(v), std::pow(scale, 6 - k))) {
      throw std::invalid_argument("pole placement gave a complex K" + std::to_string(k) +
                                  ": the pole set must be closed under conjugation");
    }
    K[static_cast<std::size_t>(k)] = v.real();
  }
  return K;
}

void Pi2dSpec::validate() const {
  if (modes.empty())
    throw std::invalid_argument("pi2d: at least one --mode is needed (the design mode)");
  for (std::size_t i = 0; i < modes.size(); ++i) modes[i].validate(static_cast<int>(i) + 1);
  if (!(delay_s >= 0.0) || !std::isfinite(delay_s))
    throw std::invalid_argument("pi2d: delay = " + std::to_string(delay_s) +
                                " s is not allowed (finite, >= 0)");
  if (!(radius_ratio > 0.0) || !std::isfinite(radius_ratio))
    throw std::invalid_argument("pi2d: radius ratio = " + std::to_string(radius_ratio) +
                                " is not allowed (finite, > 0)");
  if (!poles.empty() && poles.size() != 6)
    throw std::invalid_argument("pi2d: explicit pole sets must have 6 poles (got " +
                                std::to_string(poles.size()) + ")");
}

Pi2dDesign design_pi2d(const Pi2dSpec& spec) {
  spec.validate();
  Pi2dDesign d;
  d.spec = spec;
  const Mode& m = spec.modes.front();
  d.placed_poles =
      spec.poles.empty() ? butterworth_poles(spec.radius_ratio * m.w_rad_s()) : spec.poles;
  const double design_delay = spec.ignore_delay ? 0.0 : spec.delay_s;
  d.K = pi2d_place_characteristic(m, d.placed_poles, design_delay);
  d.coefficients = pi2d_from_characteristic(m, d.K);
  d.plant = modal_plant(spec.modes, spec.delay_s);
  return d;
}

}  // namespace nanoloop::controllers
