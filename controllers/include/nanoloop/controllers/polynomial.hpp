#pragma once
// Real polynomials in s (or z), coefficients stored in ascending powers: c[0] + c[1] s + ...
// Design-time type: allocates freely. Nothing here runs on the RT path.

#include <complex>
#include <initializer_list>
#include <vector>

namespace nanoloop::controllers {

using Complex = std::complex<double>;

class Polynomial {
 public:
  Polynomial() : c_{0.0} {}
  explicit Polynomial(std::vector<double> ascending);
  Polynomial(std::initializer_list<double> ascending);
  /// From coefficients in descending powers, the way the papers write them: {1, 2*zeta*w, w*w}.
  [[nodiscard]] static Polynomial descending(std::vector<double> coefficients);
  /// Monic polynomial with the given roots (complex roots must come in conjugate pairs).
  [[nodiscard]] static Polynomial from_roots(const std::vector<Complex>& roots);

  [[nodiscard]] int degree() const noexcept { return static_cast<int>(c_.size()) - 1; }
  [[nodiscard]] double operator[](int power) const noexcept;
  [[nodiscard]] const std::vector<double>& ascending() const noexcept { return c_; }
  [[nodiscard]] double leading() const noexcept { return c_.back(); }
  [[nodiscard]] bool is_zero() const noexcept { return c_.size() == 1 && c_[0] == 0.0; }

  [[nodiscard]] Complex operator()(Complex s) const noexcept;  // Horner
  [[nodiscard]] double operator()(double s) const noexcept;
  [[nodiscard]] Polynomial derivative() const;
  /// All roots, from the eigenvalues of the companion matrix (Eigen).
  [[nodiscard]] std::vector<Complex> roots() const;
  /// Returns p(a*s): used to rescale frequency for well-conditioned realizations.
  [[nodiscard]] Polynomial scaled_argument(double a) const;

  friend Polynomial operator+(const Polynomial& a, const Polynomial& b);
  friend Polynomial operator-(const Polynomial& a, const Polynomial& b);
  friend Polynomial operator*(const Polynomial& a, const Polynomial& b);
  friend Polynomial operator*(double k, const Polynomial& a);
  friend Polynomial operator-(const Polynomial& a);
  friend bool operator==(const Polynomial& a, const Polynomial& b) = default;

 private:
  void trim();
  std::vector<double> c_;
};

}  // namespace nanoloop::controllers
