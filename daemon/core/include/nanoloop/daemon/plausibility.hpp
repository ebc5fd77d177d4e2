#pragma once
// Sensor plausibility: the measurement against the plant model's one-step prediction from the
// outputs actually applied. The faults no other check sees (a sensor frozen at its value, an
// output that never reaches the actuator, noise on the output) make the innovation
//   e[k] = y[k] - c xhat[k]
// leave the band the sensor's own noise explains; beyond `bound` for `cycles` cycles in a row
// trips the axis (FaultCause::kPlausibility).
//
// The model (filled by the loader from the axis's plant: the backend's model, else the
// controller's design plant) is the exact ZOH discretization with dead time (d whole samples and
// a fraction, controllers::zoh_with_delay):
//   x[k+1] = Phi x[k] + Gamma0 u[k-d] + Gamma1 u[k-d-1],   y[k] = c x[k]
// and the predictor a deadbeat observer (all poles of Phi - L c at 0, Ackermann's formula):
//   xhat[k+1] = F xhat[k] + L y[k] + Gamma0 u[k-d] + Gamma1 u[k-d-1],   F = Phi - L c.
// It forgets its initial state in n cycles (F^n = 0), so no plant state needs to be known at
// start. For a healthy plant with white sensor noise of deviation sigma, the innovation is
//   e[k] = v[k] - sum_{j=1..n} h_j v[k-j],  h_j = c F^{j-1} L,
// of deviation sigma * noise_gain, noise_gain = sqrt(1 + sum h_j^2) (for a second-order plant
// sampled fast, about sqrt(6): the second difference of the noise). The loader reports the gain;
// choose bound as a multiple of sigma * noise_gain (config/README.md: "Sensor plausibility").
//
// RT path: plain data, fixed-size arrays, noexcept, no allocation. While the sensor is not ok
// the prediction runs open loop and the monitor is not ready again until n + d + 2 good samples
// in a row have refilled it.

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>

namespace nanoloop::daemon {

inline constexpr std::size_t kMaxPlausibilityOrder = 8;   ///< plant states
inline constexpr std::size_t kMaxPlausibilityDelay = 62;  ///< whole samples of dead time

/// The discretized model and the trip rule; order 0: the check is off.
struct PlausibilityModel {
  std::size_t order = 0;                                                  ///< n
  std::size_t delay = 0;                                                  ///< d, whole samples
  std::array<double, kMaxPlausibilityOrder * kMaxPlausibilityOrder> f{};  ///< Phi - L c, row-major
  std::array<double, kMaxPlausibilityOrder> l{};
  std::array<double, kMaxPlausibilityOrder> gamma0{};
  std::array<double, kMaxPlausibilityOrder> gamma1{};
  std::array<double, kMaxPlausibilityOrder> c{};
  double bound = 0.0;        ///< |innovation| above this [sensor unit] ...
  std::uint32_t cycles = 0;  ///< ... this many cycles in a row trips
  double noise_gain = 1.0;   ///< innovation deviation / white sensor noise deviation

  [[nodiscard]] bool enabled() const noexcept { return order > 0; }
};

class InnovationMonitor {
 public:
  InnovationMonitor() = default;
  /// `u0`: what the actuator holds before the first cycle (the safe value).
  InnovationMonitor(const PlausibilityModel& m, double u0) noexcept : m_(m) { reset(u0); }

  void reset(double u0) noexcept {
    x_ = {};
    u_.fill(u0);
    head_ = 0;
    good_ = 0;
    over_ = 0;
    innovation_ = 0.0;
    have_y_ = false;
  }

  /// Cycle k, a good measurement: its innovation. Not ok: `bad()` instead.
  double measure(double y) noexcept {
    double p = 0.0;
    for (std::size_t i = 0; i < m_.order; ++i) p += m_.c[i] * x_[i];
    innovation_ = y - p;
    y_ = y;
    have_y_ = true;
    ++good_;
    return innovation_;
  }
  void bad() noexcept {
    have_y_ = false;
    good_ = 0;
    over_ = 0;
  }
  /// After the cycle's output u[k] is decided (the value written to the actuator).
  void advance(double u) noexcept {
    head_ = (head_ + 1) % kHistory;
    u_[head_] = u;  // u_[head_ - j] is u[k - j]
    const double ud = u_[(head_ + kHistory - m_.delay) % kHistory];
    const double ud1 = u_[(head_ + kHistory - m_.delay - 1) % kHistory];
    // Without a measurement the observer term is its own prediction: xhat[k+1] = Phi xhat + ...
    double y = y_;
    if (!have_y_) {
      y = 0.0;
      for (std::size_t i = 0; i < m_.order; ++i) y += m_.c[i] * x_[i];
    }
    std::array<double, kMaxPlausibilityOrder> next{};
    for (std::size_t i = 0; i < m_.order; ++i) {
      double s = m_.l[i] * y + m_.gamma0[i] * ud + m_.gamma1[i] * ud1;
      for (std::size_t j = 0; j < m_.order; ++j) s += m_.f[i * kMaxPlausibilityOrder + j] * x_[j];
      next[i] = s;
    }
    x_ = next;
    have_y_ = false;
  }
  /// The observer has forgotten its start and the history holds real outputs.
  [[nodiscard]] bool ready() const noexcept { return good_ > m_.order + m_.delay + 1; }
  /// Counts this cycle's innovation against the bound; true when `cycles` in a row are over it.
  [[nodiscard]] bool tripped() noexcept {
    if (!ready() || !(std::abs(innovation_) > m_.bound)) {
      over_ = 0;
      return false;
    }
    return ++over_ >= m_.cycles;
  }
  /// Forgets the run of cycles over the bound (an axis that starts RUNNING again starts afresh).
  void restart_count() noexcept { over_ = 0; }
  [[nodiscard]] double innovation() const noexcept { return innovation_; }
  [[nodiscard]] std::uint32_t cycles_over() const noexcept { return over_; }
  [[nodiscard]] const PlausibilityModel& model() const noexcept { return m_; }

 private:
  static constexpr std::size_t kHistory = kMaxPlausibilityDelay + 2;
  PlausibilityModel m_{};
  std::array<double, kMaxPlausibilityOrder> x_{};
  std::array<double, kHistory> u_{};
  std::size_t head_ = 0;
  std::uint64_t good_ = 0;
  std::uint32_t over_ = 0;
  double innovation_ = 0.0;
  double y_ = 0.0;
  bool have_y_ = false;
};

}  // namespace nanoloop::daemon
