#pragma once
// PID-alpha loop-shaping tuning, paper 000 (Csencsics & Schitter, FSM).

#include <optional>

#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers {

/// Mass-spring-damper plant of paper 000 eq (1), with the dead time of eq (8):
///   P(s) = K w0 / (s^2 + 2 zeta w0 s + w0^2) * exp(-T s).
/// mass_factor scales the moving mass (1.5 = the paper's +50 % case): with m -> mu m the mass
/// line K w0 / s^2, the stiffness term w0^2 and the damping term 2 zeta w0 all divide by mu.
struct SecondOrderPlant {
  double K = 12.45;
  double w0_rad_s = 130.1;
  double zeta = 0.06;
  double delay_s = 0.0;
  double mass_factor = 1.0;

  [[nodiscard]] TransferFunction transfer_function() const;
  void validate() const;  // throws std::invalid_argument naming the field
};

struct PidAlphaSpec {
  SecondOrderPlant plant;
  double fc_hz = 400.0;
  double alpha = 3.0;
  /// > 0: the integrator ki/s becomes ki/(s + w_ti), w_ti = 2 pi i_taming_hz (paper 000 III-B:
  /// "the I-control is tamed below 1 Hz"). 0: pure integrator.
  double i_taming_hz = 0.0;

  void validate() const;
};

struct PidAlphaDesign {
  PidAlphaSpec spec;
  double wc_rad_s = 0.0;
  double kp = 0.0;         ///< eq (4)
  double ki = 0.0;         ///< eq (7)
  double kd = 0.0;         ///< k'_d of eq (5); the D action is tamed by a pole at w_t, eq (6)
  double wi_rad_s = 0.0;   ///< w_d / alpha: end of the I action
  double wd_rad_s = 0.0;   ///< eq (3): start of the D action
  double wt_rad_s = 0.0;   ///< alpha w_c: D taming pole
  double wti_rad_s = 0.0;  ///< I taming pole, 0 for a pure integrator
  /// The same controller in the form of eq (9): Kc (s^2 + 2 zeta_z w_z s +
  /// w_z^2)/((s+w_p1)(s+w_p2))
  double eq9_gain = 0.0;
  double wz_rad_s = 0.0;
  double zeta_z = 0.0;
  double wp1_rad_s = 0.0;
  double wp2_rad_s = 0.0;
  TransferFunction controller;  ///< C(s) = kp + ki/(s + w_ti) + kd s/(s/w_t + 1)
  TransferFunction plant;

  [[nodiscard]] TwoDof two_dof() const { return TwoDof::one_dof(controller); }
};

/// Throws std::invalid_argument for alpha <= 1, non-positive frequencies or plant parameters,
/// or an I taming corner not below w_i.
[[nodiscard]] PidAlphaDesign design_pid_alpha(const PidAlphaSpec& spec);

}  // namespace nanoloop::controllers
