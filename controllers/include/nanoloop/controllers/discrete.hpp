#pragma once
// Discrete runtime blocks: what the RT loop steps every cycle.
//
// A Design (TwoDof, continuous) is discretized once, outside the RT thread, into
// RuntimeCoefficients (fixed-size storage, trivially copyable). A RuntimeController steps them:
// no allocation after construction, every member noexcept, no exceptions, no I/O.

#include <array>
#include <limits>

#include "nanoloop/controllers/state_space.hpp"
#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers {

/// Largest controller order the runtime holds, filters included (2DOF-PI2D is 4, PID-alpha with
/// I taming 2; each notch or low-pass section adds 2: PI2D with four sections is 12).
inline constexpr int kMaxRuntimeOrder = 12;

struct OutputLimits {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
};

/// x[k+1] = A x[k] + B w[k], u[k] = clamp(C x[k] + D w[k]), w = (ref, meas).
struct RuntimeCoefficients {
  int n = 0;                                                    ///< order, <= kMaxRuntimeOrder
  std::array<double, kMaxRuntimeOrder * kMaxRuntimeOrder> A{};  ///< row-major n x n: A[i * n + j]
  std::array<double, kMaxRuntimeOrder * 2> B{};                 ///< row-major n x 2: B[i * 2 + j]
  std::array<double, kMaxRuntimeOrder> C{};
  std::array<double, 2> D{};
  double dt_s = 0.0;
  OutputLimits limits{};
};

/// Tustin discretization (prewarped at prewarp_rad_s if > 0) of u = Cr r - Cy y.
/// Throws std::invalid_argument (with a message naming the problem) for an improper controller,
/// an order above kMaxRuntimeOrder, a dead time in the controller, bad dt or limits.
[[nodiscard]] RuntimeCoefficients discretize(const TwoDof& controller, double dt_s,
                                             OutputLimits limits = {}, double prewarp_rad_s = 0.0);
/// From an already discrete two-input, one-output state-space model.
[[nodiscard]] RuntimeCoefficients to_runtime(const StateSpace& discrete, OutputLimits limits = {});
/// The block as a discrete state-space model (inputs ref, meas; output before the clamp).
[[nodiscard]] StateSpace to_state_space(const RuntimeCoefficients& c);
/// The block's frequency response from ref (in = 0) or meas (in = 1) at w [rad/s].
[[nodiscard]] Complex frequency_response(const RuntimeCoefficients& c, double w_rad_s, int in);

class RuntimeController {
 public:
  RuntimeController() noexcept = default;
  explicit RuntimeController(const RuntimeCoefficients& c) noexcept : c_(c) {}

  /// One cycle: output for this sample, clamped to the limits, state advanced. Anti-windup by
  /// conditional integration: while the output is clamped, the state is not advanced in a
  /// direction that would drive the unclamped output further past the limit.
  ///
  /// output_offset: a signal the caller adds to this block's output before the actuator (a
  /// feedforward table's sample, an excitation at the plant input). The clamp and the
  /// anti-windup judge the sum, u = clamp(C x + D w + output_offset): the return value is that
  /// sum, saturated() says whether the sum was clamped. Clamping the block's own output first and
  /// the sum after let the state integrate on while the sum sat at its limit (the block saw no
  /// clamp of its own), and the output then stayed clamped after the error reversed for about as
  /// long as it had been held (Discrete.AntiWindupSeesTheOutputOffset).
  [[nodiscard]] double step(double ref, double meas, double output_offset = 0.0) noexcept;
  /// Zero state, output zero.
  void reset() noexcept;
  /// Sets the state so that the next step(ref, meas) returns u (least-norm state): used to arm
  /// without a bump from the output the actuator already has.
  void reset_to_output(double u, double ref, double meas) noexcept;
  /// Replaces the coefficients between two cycles without a bump in the output.
  /// How: the old state is kept where the orders overlap, and the old output map (C, D, limits) is
  /// remembered; the next step() first evaluates the old block's output for that cycle's inputs,
  /// then moves the state by the least-norm correction that makes the new block give the same
  /// output, and goes on with the new coefficients. The swap cycle's output is therefore exactly
  /// what the old block would have produced (matching only u_last_ for the last inputs would add
  /// D_new (w[k] - w[k-1]), a derivative kick, on D-heavy designs). coefficients() shows the new
  /// set at once; state() shows the corrected state only after that step.
  void swap_coefficients(const RuntimeCoefficients& c) noexcept;

  [[nodiscard]] bool saturated() const noexcept { return saturated_; }
  /// The last step()'s output (its offset included), or what reset_to_output() set.
  [[nodiscard]] double last_output() const noexcept { return u_last_; }
  [[nodiscard]] const RuntimeCoefficients& coefficients() const noexcept { return c_; }
  [[nodiscard]] const std::array<double, kMaxRuntimeOrder>& state() const noexcept { return x_; }

 private:
  RuntimeCoefficients c_{};
  std::array<double, kMaxRuntimeOrder> x_{};
  double u_last_ = 0.0;
  double ref_last_ = 0.0;
  double meas_last_ = 0.0;
  bool saturated_ = false;
  // Output map of the block a swap replaced, used once by the next step() (see swap_coefficients).
  bool swap_pending_ = false;
  int swap_n_ = 0;
  std::array<double, kMaxRuntimeOrder> swap_C_{};
  std::array<double, 2> swap_D_{};
  OutputLimits swap_limits_{};

  void finish_swap(double ref, double meas, double output_offset) noexcept;
};

}  // namespace nanoloop::controllers
