#include "nanoloop/hal/delayed_lti.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace nanoloop::hal {

DelaySplit split_delay(double delay_s, double dt_s) {
  if (!(dt_s > 0.0) || !std::isfinite(dt_s))
    throw std::invalid_argument("sample period must be finite and > 0 (got " +
                                std::to_string(dt_s) + " s)");
  if (!(delay_s >= 0.0) || !std::isfinite(delay_s))
    throw std::invalid_argument("dead time must be finite and >= 0 (got " +
                                std::to_string(delay_s) + " s)");
  const double n = delay_s / dt_s;
  if (n > 100000.0)
    throw std::invalid_argument("dead time of " + std::to_string(delay_s) + " s is " +
                                std::to_string(n) + " samples; at most 100000 are supported");
  const double whole = std::round(n);
  if (std::abs(n - whole) <= 1e-9) return {static_cast<int>(whole), 0.0};
  const double d = std::floor(n);
  return {static_cast<int>(d), n - d};
}

DelayedLti DelayedLti::discretize(const controllers::StateSpace& continuous, double delay_s,
                                  double dt_s) {
  if (continuous.is_discrete()) throw std::invalid_argument("plant model must be continuous-time");
  const int n = continuous.order();
  if (n < 1 || n > kMaxPlantOrder)
    throw std::invalid_argument("plant order " + std::to_string(n) + " is outside 1.." +
                                std::to_string(kMaxPlantOrder));
  if (continuous.inputs() != 1 || continuous.outputs() != 1)
    throw std::invalid_argument("plant model must have one input and one output");
  if (continuous.D(0, 0) != 0.0)
    throw std::invalid_argument("plant model must be strictly proper (D = 0)");

  DelayedLti p;
  p.delay_ = split_delay(delay_s, dt_s);
  p.dt_s_ = dt_s;
  const double f = p.delay_.fraction;
  const controllers::StateSpace full = controllers::zoh(continuous, dt_s);
  p.phi_ = full.A;
  if (f == 0.0) {
    p.gamma0_ = full.B.col(0);
    p.gamma1_ = Vector::Zero(n);
  } else {
    // Gamma0 = Gamma((1-f)T), Gamma1 = Phi((1-f)T) Gamma(fT): see the header.
    const controllers::StateSpace late = controllers::zoh(continuous, (1.0 - f) * dt_s);
    const controllers::StateSpace early = controllers::zoh(continuous, f * dt_s);
    p.gamma0_ = late.B.col(0);
    p.gamma1_ = late.A * early.B.col(0);
  }
  p.c_ = continuous.C.row(0);
  p.x_ = Vector::Zero(n);
  p.scratch_ = Vector::Zero(n);
  p.ring_.assign(static_cast<std::size_t>(p.delay_.whole_samples) + 2U, 0.0);
  p.head_ = 0;
  return p;
}

void DelayedLti::reset() noexcept {
  x_.setZero();
  for (double& u : ring_) u = 0.0;
  head_ = 0;
}

void DelayedLti::step(double u) noexcept {
  const std::size_t len = ring_.size();
  head_ = (head_ + 1U) % len;
  ring_[head_] = u;  // u[k]
  const auto d = static_cast<std::size_t>(delay_.whole_samples);
  const double u_d = ring_[(head_ + len - d) % len];        // u[k-d]
  const double u_d1 = ring_[(head_ + len - d - 1U) % len];  // u[k-d-1]
  scratch_.noalias() = phi_ * x_;
  scratch_ += gamma0_ * u_d;
  if (delay_.fraction != 0.0) scratch_ += gamma1_ * u_d1;
  x_ = scratch_;
}

}  // namespace nanoloop::hal
