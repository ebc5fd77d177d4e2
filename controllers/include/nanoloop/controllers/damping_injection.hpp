#pragma once
// Damping-injection impedance control tuned by PID rules, paper 001 (Tadele, de Vries &
// Stramigioli). The controller is the physical network of Fig. 2: a virtual mass mc on a
// damper b, tied to the set-point by the interaction spring kc and to the plant by a stiff
// bridging spring k.

#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers {

struct DampingInjectionSpec {
  double mass_kg = 1.5;  ///< m (or an inertia J in kg m^2 for a rotary link)
  double zeta = 1.0;     ///< damping ratio, eq (16); the paper recommends 0.7..1
  double A = 15.0;       ///< scaling parameter: k = A kc, mc = m / A, eq (16)
  double vmax = 2.0;     ///< maximum set-point velocity [m/s or rad/s]
  double emax = 0.1;     ///< allowed motion error [m or rad]
  void validate() const;
};

struct DampingInjectionDesign {
  DampingInjectionSpec spec;
  double B = 0.0;            ///< eq (18)
  double wm_rad_s = 0.0;     ///< eq (22): frequency of maximum phase lead
  double phi_max_deg = 0.0;  ///< maximum phase lead of C(s) (eq 19, corrected: see .cpp)
  double kc = 0.0;           ///< eq (17): interaction stiffness
  double k = 0.0;            ///< eq (16): bridging spring
  double b = 0.0;            ///< eq (16): injected damping
  double mc = 0.0;           ///< eq (16): controller virtual mass
  TransferFunction C;        ///< Fig. 6 controller: k (mc s^2 + b s + kc)/(mc s^2 + b s + k + kc)
  TransferFunction F;        ///< Fig. 6 prefilter: kc/(mc s^2 + b s + kc)
  TransferFunction plant;    ///< 1/(m s^2)
  [[nodiscard]] TwoDof two_dof() const;  ///< u = C (F r - y)
};

[[nodiscard]] DampingInjectionDesign design_damping_injection(const DampingInjectionSpec& spec);

/// The network of eq (1) for given physical parameters (no tuning rule): used for what-ifs
/// such as the paper's kc = 1 and 5 Nm/rad experiments.
[[nodiscard]] DampingInjectionDesign damping_injection_network(double mass_kg, double kc, double k,
                                                               double b, double mc);

}  // namespace nanoloop::controllers
