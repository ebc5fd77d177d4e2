#pragma once
// A plain mass, force in, position out: P(s) = 1/(m s^2) e^{-delay s}; m = 1.5 kg, the example of
// paper 001 section V. Discretized exactly (ZOH of the double integrator with the split-ZOH
// dead time, delayed_lti.hpp).

#include "nanoloop/hal/delayed_lti.hpp"
#include "nanoloop/hal/sensor.hpp"

namespace nanoloop::hal {

struct PointMassSpec {
  double mass_kg = 1.5;  ///< paper 001 section V
  double delay_s = 0.0;
  double force_limit_n = 1000.0;                ///< actuator channel range
  SensorSpec sensor = SensorSpec::ideal(10.0);  ///< position [m]

  void validate(const std::string& where) const;
};

class PointMass {
 public:
  PointMass(const PointMassSpec& spec, double dt_s);

  void reset() noexcept { lti_.reset(); }
  void step(double force_n) noexcept { lti_.step(force_n); }
  [[nodiscard]] double position() const noexcept { return lti_.output(); }

  [[nodiscard]] controllers::TransferFunction continuous_model() const;
  [[nodiscard]] const PointMassSpec& spec() const noexcept { return spec_; }

 private:
  PointMassSpec spec_;
  DelayedLti lti_;
};

}  // namespace nanoloop::hal
