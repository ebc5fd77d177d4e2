// Design time: discretization of a continuous controller into runtime coefficients, and the
// frequency response of a coefficient set. Throws std::invalid_argument; the RT side (what the
// loop steps every cycle) is runtime_controller.cpp.
#include "nanoloop/controllers/discrete.hpp"

#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>

#include "nanoloop/controllers/detail/fail.hpp"

namespace nanoloop::controllers {

namespace {

using detail::fail;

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

StateSpace to_state_space(const RuntimeCoefficients& c) {
  if (!(c.dt_s > 0.0)) fail("to_state_space: dt_s must be > 0 (got ", c.dt_s, ")");
  if (c.n < 0 || c.n > kMaxRuntimeOrder)
    fail("to_state_space: order ", c.n, " outside [0, ", kMaxRuntimeOrder, "]");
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
  return ss;
}

Complex frequency_response(const RuntimeCoefficients& c, double w_rad_s, int in) {
  if (in != 0 && in != 1) fail("frequency_response: in must be 0 (ref) or 1 (meas), got ", in);
  return to_state_space(c).frequency_response(w_rad_s, in, 0);
}

}  // namespace nanoloop::controllers
