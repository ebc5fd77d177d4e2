#pragma once
// 2DOF-PI2D pole placement with delay compensation, paper 002 (San-Millan, Feliu & Aphale).

#include <array>
#include <vector>

#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers {

/// One resonant mode of paper 002 eq (2): sigma^2 / (s^2 + a1 s + w2), a1 = 2 zeta w, w2 = w^2.
struct Mode {
  double sigma2 = 0.0;
  double a1 = 0.0;
  double w2 = 0.0;

  [[nodiscard]] double w_rad_s() const;
  [[nodiscard]] double zeta() const;
  void validate(int index) const;  // throws naming the mode index and field
};

/// g_M(s, tau) = exp(-tau s) * sum_i sigma_i^2 / (s^2 + 2 zeta_i w_i s + w_i^2), eq (2).
[[nodiscard]] TransferFunction modal_plant(const std::vector<Mode>& modes, double delay_s);

/// The six poles on a circle of radius R with Butterworth spacing (paper 002 section 3.2).
[[nodiscard]] std::vector<Complex> butterworth_poles(double radius_rad_s, int n = 6);

/// Controller coefficients of eqs (4)-(5):
///   c1(s) = (N11 s + N10)/s^2,  c2(s) = (N21 s + N20)/(s^2 + D21 s + D20),  u = c1 (r - y) - c2 y.
struct Pi2dCoefficients {
  double N11 = 0, N10 = 0, N21 = 0, N20 = 0, D21 = 0, D20 = 0;

  [[nodiscard]] TransferFunction c1() const;
  [[nodiscard]] TransferFunction c2() const;
  [[nodiscard]] TwoDof two_dof() const { return TwoDof::tracking_damping(c1(), c2()); }
};

/// Eq (9): controller coefficients from the characteristic-polynomial constants K0..K5 (eq 7).
[[nodiscard]] Pi2dCoefficients pi2d_from_characteristic(const Mode& design_mode,
                                                        const std::array<double, 6>& K);

/// Pole placement of the six closed-loop poles for the design mode with dead time delay_s
/// (eqs 11-14; delay_s = 0 reduces to eqs 7-9). Poles must be closed under conjugation and lie
/// in the open left half plane. Repeated poles are handled by also zeroing the derivatives of
/// the characteristic function at them (the paper's A' matrix). Returns K0..K5.
/// Throws std::invalid_argument when the placement is singular or the poles are not valid.
[[nodiscard]] std::array<double, 6> pi2d_place_characteristic(const Mode& design_mode,
                                                              const std::vector<Complex>& poles,
                                                              double delay_s);

struct Pi2dSpec {
  std::vector<Mode> modes;     ///< first: design mode; all: analysis plant
  double delay_s = 0.0;        ///< tau of eq (3)
  double radius_ratio = 1.0;   ///< R = radius_ratio * w1
  bool ignore_delay = false;   ///< design as in section 5.1 (eqs 8-9) even when delay_s > 0
  std::vector<Complex> poles;  ///< if non-empty: these six poles instead of the Butterworth set
  void validate() const;
};

struct Pi2dDesign {
  Pi2dSpec spec;
  std::vector<Complex> placed_poles;
  std::array<double, 6> K{};  ///< K0..K5
  Pi2dCoefficients coefficients;
  TransferFunction plant;  ///< all modes, with the dead time: what the analysis uses
  [[nodiscard]] TwoDof two_dof() const { return coefficients.two_dof(); }
};

[[nodiscard]] Pi2dDesign design_pi2d(const Pi2dSpec& spec);

}  // namespace nanoloop::controllers
