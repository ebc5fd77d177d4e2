#include "nanoloop/controllers/discrete.hpp"

#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>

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

template <typename... Parts>
[[noreturn]] void fail(const Parts&... parts) {
  std::ostringstream os;
  os.precision(10);
  (os << ... << parts);
  throw std::invalid_argument(os.str());
}

void check_limits(const char* where, const OutputLimits& limits) {
  if (std::isnan(limits.min)) fail(where, ": limits.min is NaN");
  if (std::isnan(limits.max)) fail(where, ": limits.max is NaN");
  if (limits.min > limits.max)
    fail(where, ": limits.min (", limits.min, ") is above limits.max (", limits.max, ")");
}

void check_term(const char* name, const TransferFunction& tf) {
  if (!tf.is_rational())
    fail("discretize: controller.", name, " has a dead time (delay_s = ", tf.delay_s(),
         " s); a controller cannot hold a dead time, replace it with pade() first");
  if (!tf.is_proper())
    fail("discretize: controller.", name, " is improper (numerator degree ", tf.num().degree(),
         " > denominator degree ", tf.den().degree(), "); add a roll-off pole");
}

}  // namespace

RuntimeCoefficients discretize(const TwoDof& controller, double dt_s, OutputLimits limits,
                               double prewarp_rad_s) {
  if (!std::isfinite(dt_s) || !(dt_s > 0.0))
    fail("discretize: dt_s must be finite and > 0 (got ", dt_s, ")");
  check_limits("discretize", limits);
  const double nyquist_rad_s = std::numbers::pi / dt_s;
  if (!std::isfinite(prewarp_rad_s) || prewarp_rad_s < 0.0 || prewarp_rad_s >= nyquist_rad_s)
    fail("discretize: prewarp_rad_s (", prewarp_rad_s,
         ") must lie in [0, Nyquist = pi/dt_s = ", nyquist_rad_s, " rad/s); 0 means no prewarping");
  check_term("cr", controller.cr);
  check_term("cy", controller.cy);

  const StateSpace continuous = realize(controller);
  if (continuous.order() > kMaxRuntimeOrder)
    fail("discretize: controller order ", continuous.order(),
         " exceeds kMaxRuntimeOrder = ", kMaxRuntimeOrder,
         " (realized on the common denominator of cr and cy)");
  return to_runtime(tustin(continuous, dt_s, prewarp_rad_s), limits);
}

RuntimeCoefficients to_runtime(const StateSpace& discrete, OutputLimits limits) {
  if (!discrete.is_discrete())
    fail("to_runtime: model is continuous (dt_s = ", discrete.dt_s, "); discretize it first");
  if (!std::isfinite(discrete.dt_s)) fail("to_runtime: dt_s is not finite (", discrete.dt_s, ")");
  check_limits("to_runtime", limits);
  const int n = discrete.order();
  if (n > kMaxRuntimeOrder)
    fail("to_runtime: order ", n, " exceeds kMaxRuntimeOrder = ", kMaxRuntimeOrder);
  if (discrete.A.cols() != n || discrete.B.rows() != n || discrete.C.cols() != n)
    fail("to_runtime: inconsistent dimensions (A ", discrete.A.rows(), "x", discrete.A.cols(),
         ", B ", discrete.B.rows(), "x", discrete.B.cols(), ", C ", discrete.C.rows(), "x",
         discrete.C.cols(), ")");
  if (discrete.inputs() != 2 || discrete.D.cols() != 2)
    fail("to_runtime: expected 2 inputs (ref, meas), got ", discrete.inputs());
  if (discrete.outputs() != 1 || discrete.D.rows() != 1)
    fail("to_runtime: expected 1 output, got ", discrete.outputs());
  if (!discrete.A.allFinite() || !discrete.B.allFinite() || !discrete.C.allFinite() ||
      !discrete.D.allFinite())
    fail(
        "to_runtime: coefficients are not finite (a continuous pole at s = 2/dt_s makes the "
        "Tustin map singular)");

  RuntimeCoefficients c;
  c.n = n;
  const auto un = static_cast<std::size_t>(n);
  for (int i = 0; i < n; ++i) {
    const auto ui = static_cast<std::size_t>(i);
    for (int j = 0; j < n; ++j) c.A[ui * un + static_cast<std::size_t>(j)] = discrete.A(i, j);
    c.B[2 * ui] = discrete.B(i, 0);
    c.B[2 * ui + 1] = discrete.B(i, 1);
    c.C[ui] = discrete.C(0, i);
  }
  c.D[0] = discrete.D(0, 0);
  c.D[1] = discrete.D(0, 1);
  c.dt_s = discrete.dt_s;
  c.limits = limits;
  return c;
}

Complex frequency_response(const RuntimeCoefficients& c, double w_rad_s, int in) {
  if (in != 0 && in != 1) fail("frequency_response: in must be 0 (ref) or 1 (meas), got ", in);
  if (!(c.dt_s > 0.0)) fail("frequency_response: dt_s must be > 0 (got ", c.dt_s, ")");
  if (c.n < 0 || c.n > kMaxRuntimeOrder)
    fail("frequency_response: order ", c.n, " outside [0, ", kMaxRuntimeOrder, "]");
  const int n = c.n;
  const auto un = static_cast<std::size_t>(n);
  StateSpace ss;
  ss.A.resize(n, n);
  ss.B.resize(n, 2);
  ss.C.resize(1, n);
  ss.D.resize(1, 2);
  for (int i = 0; i < n; ++i) {
    const auto ui = static_cast<std::size_t>(i);
    for (int j = 0; j < n; ++j) ss.A(i, j) = c.A[ui * un + static_cast<std::size_t>(j)];
    ss.B(i, 0) = c.B[2 * ui];
    ss.B(i, 1) = c.B[2 * ui + 1];
    ss.C(0, i) = c.C[ui];
  }
  ss.D(0, 0) = c.D[0];
  ss.D(0, 1) = c.D[1];
  ss.dt_s = c.dt_s;
  return ss.frequency_response(w_rad_s, in, 0);
}

namespace {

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

double RuntimeController::step(double ref, double meas) noexcept {
  if (swap_pending_) [[unlikely]]
    finish_swap(ref, meas);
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

  const bool high = u_free > c_.limits.max;
  const bool low = u_free < c_.limits.min;
  const double u = high ? c_.limits.max : (low ? c_.limits.min : u_free);
  saturated_ = high || low;

  // Conditional integration (as LinuxCNC's pid): while clamped, advance only if the step does
  // not push the unclamped output further past the limit it is held at.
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

void RuntimeController::finish_swap(double ref, double meas) noexcept {
  // The old block's output for this cycle's inputs, as it would have produced it (clamped to
  // its own limits, so a saturated block hands over at the limit, unwound).
  const auto n_old = static_cast<std::size_t>(swap_n_);
  double u_old = swap_D_[0] * ref + swap_D_[1] * meas;
  for (std::size_t i = 0; i < n_old; ++i) u_old += swap_C_[i] * x_[i];
  if (u_old > swap_limits_.max) u_old = swap_limits_.max;
  if (u_old < swap_limits_.min) u_old = swap_limits_.min;
  // Keep the old state where the orders overlap: both come from the same canonical form, so the
  // overlapping states carry comparable meaning and the correction below stays small.
  for (std::size_t i = order_of(c_); i < kMax; ++i) x_[i] = 0.0;
  correct_to_output(c_, x_, u_old, ref, meas);
  swap_pending_ = false;
}

}  // namespace nanoloop::controllers
