#pragma once
// Continuous-time SISO transfer functions num(s)/den(s) * exp(-delay_s * s), and the
// two-degree-of-freedom controller structure every design in nanoloop produces.

#include <string>

#include "nanoloop/controllers/polynomial.hpp"

namespace nanoloop::controllers {

class TransferFunction {
 public:
  TransferFunction() : num_{0.0}, den_{1.0} {}
  TransferFunction(Polynomial num, Polynomial den, double delay_s = 0.0);
  [[nodiscard]] static TransferFunction gain(double k) { return {Polynomial{k}, Polynomial{1.0}}; }

  [[nodiscard]] const Polynomial& num() const noexcept { return num_; }
  [[nodiscard]] const Polynomial& den() const noexcept { return den_; }
  [[nodiscard]] double delay_s() const noexcept { return delay_s_; }
  [[nodiscard]] bool is_proper() const noexcept { return num_.degree() <= den_.degree(); }
  [[nodiscard]] bool is_rational() const noexcept { return delay_s_ == 0.0; }

  /// Value at a point of the s-plane, dead time included.
  [[nodiscard]] Complex operator()(Complex s) const noexcept;
  /// Frequency response at w [rad/s].
  [[nodiscard]] Complex at(double w_rad_s) const noexcept { return (*this)(Complex(0.0, w_rad_s)); }
  [[nodiscard]] TransferFunction without_delay() const { return {num_, den_, 0.0}; }
  [[nodiscard]] TransferFunction with_delay(double delay_s) const { return {num_, den_, delay_s}; }
  /// The dead time replaced by its [n/n] Pade approximant (paper 002 eqs 16-17).
  [[nodiscard]] TransferFunction pade(int order) const;
  [[nodiscard]] std::vector<Complex> poles() const { return den_.roots(); }
  [[nodiscard]] double dc_gain() const noexcept;

  /// Series and parallel connection; dead times add in series and must agree in parallel.
  friend TransferFunction operator*(const TransferFunction& a, const TransferFunction& b);
  friend TransferFunction operator+(const TransferFunction& a, const TransferFunction& b);
  friend TransferFunction operator-(const TransferFunction& a, const TransferFunction& b);
  friend TransferFunction operator*(double k, const TransferFunction& a);

  [[nodiscard]] std::string to_string(const char* var = "s") const;

 private:
  Polynomial num_;
  Polynomial den_;
  double delay_s_ = 0.0;
};

/// Numerator and denominator of the [n/n] Pade approximant of exp(-tau s): p(-s tau)/p(s tau).
[[nodiscard]] TransferFunction pade_delay(double tau_s, int order);

/// u = Cr(s) r - Cy(s) y. Every controller of the papers has this form:
///  - 1-DOF (PID-alpha):             Cr = Cy = C
///  - 2DOF-PI2D (paper 002 Fig. 1):  u = c1 (r - y) - c2 y  -> Cr = c1, Cy = c1 + c2
///  - PPF / PVPF (paper 002 23-25):  u = Ct (r - y) + Cd y  -> Cr = Ct, Cy = Ct - Cd
///  - damping injection (paper 001 Fig. 6): u = C (F r - y) -> Cr = C F, Cy = C
struct TwoDof {
  TransferFunction cr;
  TransferFunction cy;

  [[nodiscard]] static TwoDof one_dof(const TransferFunction& c) { return {c, c}; }
  [[nodiscard]] static TwoDof tracking_damping(const TransferFunction& c1,
                                               const TransferFunction& c2) {
    return {c1, c1 + c2};
  }
  [[nodiscard]] static TwoDof tracking_positive_feedback(const TransferFunction& ct,
                                                         const TransferFunction& cd) {
    return {ct, ct - cd};
  }
};

}  // namespace nanoloop::controllers
