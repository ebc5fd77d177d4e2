// The RT side: RuntimeController, stepped every cycle — noexcept, no allocation, no exception.
// The design-time side (discretize, to_runtime, frequency_response) is discrete.cpp.
#include "nanoloop/controllers/discrete.hpp"

namespace nanoloop::controllers {

namespace {

constexpr auto kMax = static_cast<std::size_t>(kMaxRuntimeOrder);

// A hand-made coefficient set may carry any n; clamping it keeps every loop inside the fixed
// arrays (step() cannot report an error, and must never index past them).
[[nodiscard]] std::size_t order_of(const RuntimeCoefficients& c) noexcept {
  if (c.n <= 0) return 0;
  const auto n = static_cast<std::size_t>(c.n);
  return n < kMax ? n : kMax;
}

// Least-norm change of x that makes C x + D w equal u: x += C^T (u - C x - D w) / |C|^2.
// Returns the resulting (unclamped) output. Leaves x alone when C = 0 (output is D w then).
double correct_to_output(const RuntimeCoefficients& c, std::array<double, kMaxRuntimeOrder>& x,
                         double u, double ref, double meas) noexcept {
  const std::size_t n = order_of(c);
  const double feedthrough = c.D[0] * ref + c.D[1] * meas;
  double y = feedthrough;
  double c_norm2 = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    y += c.C[i] * x[i];
    c_norm2 += c.C[i] * c.C[i];
  }
  if (!(c_norm2 > 0.0)) return y;
  const double k = (u - y) / c_norm2;
  for (std::size_t i = 0; i < n; ++i) x[i] += k * c.C[i];
  y = feedthrough;
  for (std::size_t i = 0; i < n; ++i) y += c.C[i] * x[i];
  return y;
}

}  // namespace

double RuntimeController::step(double ref, double meas, double output_offset) noexcept {
  if (swap_pending_) [[unlikely]]
    finish_swap(ref, meas, output_offset);
  const std::size_t n = order_of(c_);
  const double feedthrough = c_.D[0] * ref + c_.D[1] * meas;

  double u_free = feedthrough;  // unclamped output C x + D w
  for (std::size_t i = 0; i < n; ++i) u_free += c_.C[i] * x_[i];

  std::array<double, kMaxRuntimeOrder> x_next;  // only [0, n) is written and read
  for (std::size_t i = 0; i < n; ++i) {
    double acc = c_.B[2 * i] * ref + c_.B[2 * i + 1] * meas;
    const double* a_row = &c_.A[i * n];
    for (std::size_t j = 0; j < n; ++j) acc += a_row[j] * x_[j];
    x_next[i] = acc;
  }

  // The clamp judges what reaches the actuator: this block's output plus the caller's offset.
  const double u_sum = u_free + output_offset;
  const bool high = u_sum > c_.limits.max;
  const bool low = u_sum < c_.limits.min;
  const double u = high ? c_.limits.max : (low ? c_.limits.min : u_sum);
  saturated_ = high || low;

  // Conditional integration (as LinuxCNC's pid): while clamped, advance only if the step does
  // not push the unclamped output further past the limit it is held at. The offset is the same
  // on both sides of the comparison (it is this cycle's), so the block's own outputs compare.
  bool advance = true;
  if (saturated_) {
    double u_pred = feedthrough;
    for (std::size_t i = 0; i < n; ++i) u_pred += c_.C[i] * x_next[i];
    advance = high ? !(u_pred > u_free) : !(u_pred < u_free);
  }
  if (advance) {
    for (std::size_t i = 0; i < n; ++i) x_[i] = x_next[i];
  }

  u_last_ = u;
  ref_last_ = ref;
  meas_last_ = meas;
  return u;
}

void RuntimeController::reset() noexcept {
  x_.fill(0.0);
  swap_pending_ = false;
  u_last_ = 0.0;
  ref_last_ = 0.0;
  meas_last_ = 0.0;
  saturated_ = false;
}

void RuntimeController::reset_to_output(double u, double ref, double meas) noexcept {
  x_.fill(0.0);
  swap_pending_ = false;
  const double y = correct_to_output(c_, x_, u, ref, meas);
  const bool high = y > c_.limits.max;
  const bool low = y < c_.limits.min;
  u_last_ = high ? c_.limits.max : (low ? c_.limits.min : y);
  saturated_ = high || low;
  ref_last_ = ref;
  meas_last_ = meas;
}

void RuntimeController::swap_coefficients(const RuntimeCoefficients& c) noexcept {
  // A second swap before the next step keeps the first one's old map: that is still the block
  // whose output the actuator would have seen.
  if (!swap_pending_) {
    swap_n_ = static_cast<int>(order_of(c_));
    swap_C_ = c_.C;
    swap_D_ = c_.D;
    swap_limits_ = c_.limits;
    swap_pending_ = true;
  }
  c_ = c;
}

void RuntimeController::finish_swap(double ref, double meas, double output_offset) noexcept {
  // The old block's output for this cycle's inputs, as it would have produced it (the sum with
  // the offset clamped to its own limits, so a saturated block hands over at the limit, unwound).
  const auto n_old = static_cast<std::size_t>(swap_n_);
  double u_old = swap_D_[0] * ref + swap_D_[1] * meas;
  for (std::size_t i = 0; i < n_old; ++i) u_old += swap_C_[i] * x_[i];
  if (u_old + output_offset > swap_limits_.max) u_old = swap_limits_.max - output_offset;
  if (u_old + output_offset < swap_limits_.min) u_old = swap_limits_.min - output_offset;
  // Keep the old state where the orders overlap: both come from the same canonical form, so the
  // overlapping states carry comparable meaning and the correction below stays small.
  for (std::size_t i = order_of(c_); i < kMax; ++i) x_[i] = 0.0;
  correct_to_output(c_, x_, u_old, ref, meas);
  swap_pending_ = false;
}

}  // namespace nanoloop::controllers
