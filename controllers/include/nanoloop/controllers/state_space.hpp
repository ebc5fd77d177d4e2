#pragma once
// State-space models (design time, dynamic Eigen matrices), realization of transfer functions,
// and discretization: exact ZOH through the matrix exponential (plants) and Tustin with optional
// prewarping (controllers). The runtime blocks in discrete.hpp are built from these.

#include <Eigen/Dense>
#include <utility>
#include <vector>

#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers {

struct StateSpace {
  Eigen::MatrixXd A, B, C, D;
  double dt_s = 0.0;  ///< 0: continuous time; > 0: discrete time with this sample period

  [[nodiscard]] int order() const noexcept { return static_cast<int>(A.rows()); }
  [[nodiscard]] int inputs() const noexcept { return static_cast<int>(B.cols()); }
  [[nodiscard]] int outputs() const noexcept { return static_cast<int>(C.rows()); }
  [[nodiscard]] bool is_discrete() const noexcept { return dt_s > 0.0; }
  /// Response from input `in` to output `out` at w [rad/s]: C (sI - A)^-1 B + D, s = jw or
  /// z = exp(jw dt) for a discrete model.
  [[nodiscard]] Complex frequency_response(double w_rad_s, int in = 0, int out = 0) const;
};

/// Quotient and remainder of a / b.
[[nodiscard]] std::pair<Polynomial, Polynomial> divide(const Polynomial& a, const Polynomial& b);
/// True when b divides a up to rounding (remainder below rel_tol of a, after frequency scaling).
[[nodiscard]] bool divides(const Polynomial& b, const Polynomial& a, double rel_tol = 1e-9);

/// One-output realization of [num_0/den, num_1/den, ...] in observable canonical form, frequency
/// scaled so that the state matrix is O(1) times a characteristic frequency (the papers' polynomial
/// coefficients span twenty decades; the unscaled companion form loses digits). Dead time ignored.
[[nodiscard]] StateSpace realize(const std::vector<Polynomial>& nums, const Polynomial& den);
[[nodiscard]] StateSpace realize(const TransferFunction& tf);
/// Inputs (r, y), output u = Cr r - Cy y, on the least common denominator the structure allows.
[[nodiscard]] StateSpace realize(const TwoDof& c);

/// Exact zero-order-hold discretization: [[Ad Bd],[0 I]] = expm([[A B],[0 0]] dt).
[[nodiscard]] StateSpace zoh(const StateSpace& sys, double dt_s);
/// Bilinear (Tustin) discretization; prewarp_rad_s > 0 makes it exact at that frequency.
[[nodiscard]] StateSpace tustin(const StateSpace& sys, double dt_s, double prewarp_rad_s = 0.0);

}  // namespace nanoloop::controllers
