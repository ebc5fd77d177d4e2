#include "nanoloop/controllers/pid_alpha.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace nanoloop::controllers {

namespace {
void require_positive(double v, const char* name) {
  if (!(v > 0.0) || !std::isfinite(v))
    throw std::invalid_argument(std::string(name) + " must be a finite number > 0 (got " +
                                std::to_string(v) + ")");
}
}  // namespace

TransferFunction SecondOrderPlant::transfer_function() const {
  validate();
  const double mu = mass_factor;
  return {Polynomial{K * w0_rad_s / mu},
          Polynomial{w0_rad_s * w0_rad_s / mu, 2.0 * zeta * w0_rad_s / mu, 1.0}, delay_s};
}

void SecondOrderPlant::validate() const {
  require_positive(K, "plant gain K");
  require_positive(w0_rad_s, "plant w0 [rad/s]");
  if (!(zeta >= 0.0) || !std::isfinite(zeta))
    throw std::invalid_argument("plant zeta must be >= 0 (got " + std::to_string(zeta) + ")");
  if (!(delay_s >= 0.0) || !std::isfinite(delay_s))
    throw std::invalid_argument("plant delay [s] must be >= 0 (got " + std::to_string(delay_s) +
                                ")");
  require_positive(mass_factor, "plant mass factor");
}

void PidAlphaSpec::validate() const {
  plant.validate();
  require_positive(fc_hz, "fc [Hz]");
  if (!(alpha > 1.0) || !std::isfinite(alpha))
    throw std::invalid_argument(
        "alpha must be > 1 (got " + std::to_string(alpha) +
        "): alpha <= 1 puts the D action at or above the crossover and leaves no phase lead");
  if (!(i_taming_hz >= 0.0) || !std::isfinite(i_taming_hz))
    throw std::invalid_argument("I taming frequency [Hz] must be >= 0 (got " +
                                std::to_string(i_taming_hz) + ")");
  const double wi = 2.0 * M_PI * fc_hz / (alpha * alpha);
  if (2.0 * M_PI * i_taming_hz >= wi)
    throw std::invalid_argument("I taming frequency " + std::to_string(i_taming_hz) +
                                " Hz must lie below the end of the I action w_i = fc/alpha^2 = " +
                                std::to_string(wi / (2.0 * M_PI)) + " Hz");
}

PidAlphaDesign design_pid_alpha(const PidAlphaSpec& spec) {
  spec.validate();
  PidAlphaDesign d;
  d.spec = spec;
  d.plant = spec.plant.transfer_function();
  const double a = spec.alpha;
  const double wc = 2.0 * M_PI * spec.fc_hz;
  d.wc_rad_s = wc;
  // The gains are set on the nominal plant (mass_factor is a what-if for analysis): the design
  // of the paper does not know the mass is off.
  SecondOrderPlant nominal = spec.plant;
  nominal.mass_factor = 1.0;
  const double g_wc = std::abs(nominal.transfer_function().at(wc));
  d.kp = 1.0 / (a * g_wc);      // eq (4)
  d.kd = d.kp * a / wc;         // eq (5)
  d.ki = d.kp * wc / (a * a);   // eq (7)
  d.wd_rad_s = wc / a;          // eq (3)
  d.wi_rad_s = d.wd_rad_s / a;  // section II-A: w_i = w_d / alpha
  d.wt_rad_s = a * wc;          // eq (6)
  d.wti_rad_s = 2.0 * M_PI * spec.i_taming_hz;

  // C(s) = kp + ki/(s + wti) + kd s/(s/wt + 1) over (s + wti)(s + wt): the form of eq (9).
  const double wt = d.wt_rad_s;
  const double wti = d.wti_rad_s;
  const double n2 = d.kp + d.kd * wt;
  const double n1 = d.kp * (wti + wt) + d.ki + d.kd * wt * wti;
  const double n0 = d.kp * wti * wt + d.ki * wt;
  d.controller = {Polynomial{n0, n1, n2}, Polynomial{wti * wt, wti + wt, 1.0}};
  d.eq9_gain = n2;
  d.wz_rad_s = std::sqrt(n0 / n2);
  d.zeta_z = n1 / (2.0 * n2 * d.wz_rad_s);
  d.wp1_rad_s = wt;
  d.wp2_rad_s = wti;
  return d;
}

}  // namespace nanoloop::controllers
