#pragma once
// Model-inversion feedforward for a non-periodic move (a smooth step, a ramp): the plant input
// that makes the model's output follow the reference exactly, computed once before the move
// from its whole, known future, and played by the loop from the move's first sample (then held
// at its last value); and for a periodic one (a triangle, a sine, one axis of a circle): the
// table of one period the loop plays over and over (invert_period(), below). Design time only
// (allocates, throws std::invalid_argument naming the field); the loop plays the table (daemon/core
// feedforward.hpp, one-shot mode).
//
// What is inverted. The loop runs u[k] = Cr r[k] - Cy y[k] + ff[k] and y = P u, with P the
// sampled plant as the loop sees it (controllers/sampled_loop.hpp: the zero-order hold, the
// plant's dead time and the computation delay, exact in z; u[k] reaches y first at k + 1, the
// loop's own one-cycle delay, so P is strictly proper). Then
//     y = (P Cr r + P ff) / (1 + P Cy),   e = r - y = S (r + P (Cy - Cr) r - P ff),
// and e = 0 for every r exactly when
//     ff = F r,   F = 1/P + Cy - Cr.                                                         (1)
// For a one-DOF controller (Cr = Cy) that is ff = P^-1 r; a 2DOF controller's own reference
// path is cancelled as well (PI2D: Cy - Cr = c2). The feedback loop is untouched (2DOF: ff adds
// to the controller's output): stability and margins stay the gate's. With F from a model P_m
// of the true P the error is e = S (1 - P / P_m) r: what the model does not explain, for a
// one-DOF loop the fraction |1 - P / P_m| of feedback alone's S r (a model 20 % high: 1/6).
//
// Why in the frequency domain. For P = K w0^2/(s^2 + 2 zeta w0 s + w0^2) e^{-s Td} the exact
// continuous inverse is ff = (r'' + 2 zeta w0 r' + w0^2 r)(t + Td) / (K w0^2): r's derivatives,
// advanced by Td. That needs r in C2 (the smooth step is, a ramp is not), a model in that form
// (not a modal sum with lightly damped zeros, nor a non-minimum-phase one), and the sampled
// loop's hold and delays approximated. Evaluating (1) on the DFT bins of the move instead uses
// the loop's exact P(e^{jwT}) (the same G the learning law of learning.hpp inverts: hold, dead
// time, one-cycle delay and all), works for any stable model and controller, and takes the
// preview (Td and more) from the reference's future samples, which a move that is known in
// advance has. What is inverted is bounded by a zero-phase low-pass Q (real, as in
// learning.hpp: 1 up to 0.8 f_c, a raised-cosine roll-off to 0 at f_c), so F's growth at high
// frequency (|1/P| ~ w^2 for the second-order plant) and the lines where the model is not
// trusted are never played:
//     FF(k) = Q(k) F(e^{j w_k T}) R(k),   FF(0) = F(0) R(0).                                 (2)
//
// The move is not periodic; the DFT is. The reference r[n] (n = 0 .. M-1, relative to the start,
// the move and then rest at its final value r_M) is laid out as
//     x = [ 0 (G samples) | r[0 .. M-1] | r[M-1 .. 0] | 0 (G samples) ],  length 2 (G + M),
// a guard of zeros, the move, its mirror image (the move back) and the guard again: x is
// continuous where it wraps, so the DFT sees no jump that is not in r itself. ff = IDFT of (2)
// on x, and the table is ff over the r part, ff[G .. G + M - 1]. The rest of M after the move
// (the settle part) lets the inverse's response to the move die out before the mirror's
// move back, whose preview (Q's acausal half, the advance of Td) would otherwise reach into the
// table's end; the guard keeps the move back's tail out of the table's start. What (2) asks for
// before sample 0 (the preview of the start itself: ff[0 .. G-1]) cannot be played, since the
// loop starts the table with the move; its largest magnitude is reported (`preview_peak`): for
// a smooth step (r ~ 10 A (t/T)^3 near t = 0) it is small, for a hard step it is half of a
// Q-filtered impulse, which is why the daemon refuses inversion for a step.
// The table's last value is F(0) r_M, the steady-state input; the padding is doubled until the
// table's end is within 1e-6 of it (relative to the table's peak), so holding the last value
// after the table is the steady state to that precision.
//
// Periodic trajectories (invert_period()). In the periodic steady state r, ff, y and e are all
// N-periodic (N the period in loop cycles, a whole number), and an N-periodic signal through a
// stable LTI system is exactly the circular convolution of one period: its N-point DFT is the
// system's response at the bins w_k = 2 pi k / (N T) times the input's DFT, with nothing
// truncated. So (2) on the N-point DFT of one period R(k) is exact there, the preview is free (the
// period wraps: what the inverse asks for "before" sample 0 is the end of the previous period,
// which the loop plays), and there is no padding, mirror or settling to wait for:
//     FF(k) = Q(k) F(e^{j w_k T}) R(k),   k = 1 .. N/2 (the Nyquist bin's real part).         (3)
// DC. At DC e(0) = S(1) (R(0) + P(1) (Cy - Cr)(1) R(0) - P(1) FF(0)) (z = 1). When the
// controller's Cy has integral action (Cy(1) infinite), S(1) = 0 and P(1) S(1) = 1 / (1/P(1) +
// Cy(1)) = 0, so the mean error is zero whatever the table's mean: the integrator supplies the
// mean input itself. Then FF(0) = 0 (a zero-mean table): the integrator's steady state does not
// depend on the table, so the table can be swapped in (or dropped) at ANY period boundary
// without bumping it. (A plant with integral behaviour and no integral action in Cy, P(1)
// infinite, still has P(1) S(1) = 1 / Cy(1) != 0: the mean of ff matters there.) Without integral
// action the mean error is zero only with
//     FF(0) = F(1) R(0),   F(1) = 1/P(1) + (Cy - Cr)(1)  (loop_inverse()'s f0).               (4)
// loop_inverse() says which (LoopInverse::integral_action: |Cy| grows as 1/w toward DC, judged
// from |Cy| a decade apart far below any design's corner) and periodic_dc() turns that into
// invert_period()'s f0: nullopt for (3) without DC, F(1) for (4). Which to use depends on when the
// table starts as well: a table that starts with its trajectory (sample 0) finds the integrator
// holding none of the mean yet, so a zero-mean table would step the plant's input by -F(1) R(0)
// there; such tables carry the mean, (4), with integral action too (daemon/loader
// inversion_feedforward.hpp), and the integrator corrects what the model's F(1) misses. (3) is
// for a table swapped into a scan already running.

#include <complex>
#include <cstddef>
#include <optional>
#include <span>
#include <vector>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/ident/learning.hpp"  // Response
#include "nanoloop/controllers/sampled_loop.hpp"

namespace nanoloop::controllers::ident {

struct InversionSpec {
  double dt_s = 0.0;       ///< the loop period
  double cutoff_hz = 0.0;  ///< f_c of Q, 0 < f_c <= fs/2

  void validate() const;
};

struct InversionTable {
  std::vector<double> table;  ///< ff[0 .. M-1] from the move's first sample; hold the last after
  double final_value = 0.0;   ///< F(0) r_M: what the table ends at (the steady-state input)
  double peak = 0.0;          ///< max |table|
  double preview_peak = 0.0;  ///< max |ff| the move asks for before its first sample (not played)
  std::size_t move_samples = 0;  ///< samples of r given
  std::size_t guard_samples = 0;
  std::vector<double> q;  ///< Q(k) on the bins used, k = 0 .. L/2
  double bin_hz = 0.0;    ///< their spacing, 1 / (L T)
};

/// The table of (2) for the reference samples r (r[0] at the move's first cycle, relative to the
/// start; the last sample is where the move rests). f: F of (1) at w [rad/s] (evaluated on the
/// bins where Q > 0, except DC); f0: F(0) (0 for a plant with integral behaviour, P(0) = inf).
/// Throws std::invalid_argument when r is empty, longer than 2^20 samples or not finite, when F
/// is not finite on a bin that is inverted, or when the inverse has not settled within 2^22
/// samples (a lightly damped zero of P below f_c: lower cutoff-hz).
[[nodiscard]] InversionTable invert_move(const InversionSpec& spec, std::span<const double> r,
                                         const Response& f, double f0);

/// F of (1) for a loop: `loop` the sampled loop of the runtime controller `c` on the model
/// (plant_dc_gain its P(0), +-inf for integral behaviour). f(w) = 1/P(e^{jwT}) + (Cy -
/// Cr)(e^{jwT}), the difference evaluated as one system (input r = y) so an integrator common to Cr
/// and Cy cancels exactly; f0 its value at DC (1/P(0) + (Cy - Cr)(1)). Throws when P(0) = 0 (a
/// model that cannot hold a position). f refers to `loop`: keep it alive while f is used.
struct LoopInverse {
  Response f;
  double f0 = 0.0;
  double cy_minus_cr_dc = 0.0;  ///< (Cy - Cr)(1): 0 for a one-DOF controller
  /// Cy has integral action (Cy(1) infinite): |Cy| at 1e-7 fs is more than 5x its value a decade
  /// higher (an integrator gives 10x, a finite DC gain 1x; a leaky integrator's corner, 1 Hz on
  /// the FSM, lies far above both). The mean of a periodic table is then the integrator's.
  bool integral_action = false;
};
[[nodiscard]] LoopInverse loop_inverse(const SampledLoop& loop, const RuntimeCoefficients& c,
                                       double plant_dc_gain);

/// The DC rule of a periodic table (header comment, (3) and (4)): nullopt (zero-mean table, the
/// integrator holds the mean) with integral action, else F(1).
[[nodiscard]] inline std::optional<double> periodic_dc(const LoopInverse& li) {
  return li.integral_action ? std::nullopt : std::optional<double>(li.f0);
}

struct PeriodicInversionTable {
  std::vector<double> table;  ///< one period, N samples: ff[k] for trajectory sample p N + k
  double peak = 0.0;          ///< max |table|
  double mean = 0.0;          ///< FF(0) / N: 0 when DC is left to the integrator
  std::vector<double> q;      ///< Q(k), k = 0 .. N/2
  double bin_hz = 0.0;        ///< 1 / (N T): the period's frequency
};

/// The table of (3) for one period r[0 .. N-1] of a periodic reference (r[k] at trajectory sample
/// k, relative to the start). f: F of (1); f0: F(1) for (4), or nullopt to leave DC to the
/// integrator. Throws std::invalid_argument naming the value: fewer than 4 or more than 2^22
/// samples, a sample or f0 not finite, F not finite on an inverted bin.
[[nodiscard]] PeriodicInversionTable invert_period(const InversionSpec& spec,
                                                   std::span<const double> r, const Response& f,
                                                   std::optional<double> f0);

}  // namespace nanoloop::controllers::ident
