#include "nanoloop/controllers/damping_injection.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace nanoloop::controllers {

namespace {
void require(bool ok, const char* field, double v, const char* allowed) {
  if (ok) return;
  std::ostringstream os;
  os << "damping-injection: " << field << " = " << v << " is not allowed (" << allowed << ")";
  throw std::invalid_argument(os.str());
}
}  // namespace

void DampingInjectionSpec::validate() const {
  require(std::isfinite(mass_kg) && mass_kg > 0, "mass", mass_kg, "finite, > 0");
  require(std::isfinite(zeta) && zeta > 0, "zeta", zeta, "finite, > 0");
  require(std::isfinite(A) && A > 1, "A", A,
          "finite, > 1: the bridging spring must be stiffer "
          "than kc and the virtual mass lighter than the plant");
  require(std::isfinite(vmax) && vmax > 0, "vmax", vmax, "finite, > 0");
  require(std::isfinite(emax) && emax > 0, "emax", emax, "finite, > 0");
}

DampingInjectionDesign damping_injection_network(double m, double kc, double k, double b,
                                                 double mc) {
  require(std::isfinite(m) && m > 0, "mass", m, "finite, > 0");
  require(std::isfinite(kc) && kc > 0, "kc", kc, "finite, > 0");
  require(std::isfinite(k) && k > 0, "k", k, "finite, > 0");
  require(std::isfinite(b) && b > 0, "b", b, "finite, > 0");
  require(std::isfinite(mc) && mc > 0, "mc", mc, "finite, > 0");
  DampingInjectionDesign d;
  d.spec.mass_kg = m;
  d.kc = kc;
  d.k = k;
  d.b = b;
  d.mc = mc;
  // From eq (1): mc xc'' + b xc' + (k + kc) xc = k x + kc xv, force on the plant k (xc - x)
  //   => u = k (mc s^2 + b s + kc)/(mc s^2 + b s + k + kc) * (F xv - x), F = kc/(mc s^2 + b s +
  //   kc).
  const Polynomial D{k + kc, b, mc};
  d.C = {k * Polynomial{kc, b, mc}, D};
  d.F = {Polynomial{kc}, Polynomial{kc, b, mc}};
  d.plant = {Polynomial{1.0}, Polynomial{0.0, 0.0, m}};
  // Maximum phase lead of C and where it is, from eqs (14)-(15) with the network's own values.
  const double H = b * b - 2.0 * kc * mc - k * mc;
  const double Q = k * kc + kc * kc;
  d.wm_rad_s =
      std::sqrt((-H + std::sqrt(H * H + 12.0 * mc * mc * Q)) / (6.0 * mc * mc));  // eq (15)
  const double w = d.wm_rad_s;
  d.phi_max_deg =
      std::atan2(b * k * w, mc * mc * w * w * w * w + H * w * w + Q) * 180.0 / M_PI;  // eq (14)
  d.B = m * w * w / kc;  // eq (17) read backwards
  d.spec.A = k / kc;
  d.spec.zeta = b / (2.0 * std::sqrt(kc * m));
  return d;
}

DampingInjectionDesign design_damping_injection(const DampingInjectionSpec& s) {
  s.validate();
  const double A = s.A;
  const double z = s.zeta;
  const double x = 1.0 + 2.0 / A - 4.0 * z * z;
  const double B = A * A / 6.0 * (x + std::sqrt((12.0 * A + 12.0) / (A * A) + x * x));  // eq (18)
  const double wm = 2.0 * z * std::sqrt(B) * s.vmax / s.emax;                           // eq (22)
  const double kc = s.mass_kg * wm * wm / B;                                            // eq (17)
  const double k = A * kc;                                                              // eq (16)
  const double mc = s.mass_kg / A;                                                      // eq (16)
  const double b = 2.0 * z * std::sqrt(kc * s.mass_kg);                                 // eq (16)
  DampingInjectionDesign d = damping_injection_network(s.mass_kg, kc, k, b, mc);
  d.spec = s;
  d.B = B;
  d.wm_rad_s = wm;
  // Erratum, eq (19): substituting (16)-(17) into (14) gives in the denominator
  //   B^2/A^2 - 2B/A + 4 B zeta^2 - B + A + 1,
  // the paper prints +2B/A. With A = 15, zeta = 1 the printed form gives 64.6 deg, the phase of
  // C(j wm) is 65.6 deg (the paper's Fig. 8 choice "65 deg -> A = 15" matches the latter).
  // Test: DampingInjection.Eq19ErratumSignOfTwoBOverA.
  const double tan_phi =
      2.0 * z * A * std::sqrt(B) / (B * B / (A * A) - 2.0 * B / A + 4.0 * B * z * z - B + A + 1.0);
  d.phi_max_deg = std::atan(tan_phi) * 180.0 / M_PI;
  if (d.phi_max_deg < 0) d.phi_max_deg += 180.0;
  return d;
}

TwoDof DampingInjectionDesign::two_dof() const {
  // u = C (F r - y): C F = k kc / (mc s^2 + b s + k + kc) shares C's denominator, so the
  // runtime block is second order, like the physical network (one virtual mass).
  const TransferFunction CF{Polynomial{k * kc}, C.den()};
  return {CF, C};
}

}  // namespace nanoloop::controllers
