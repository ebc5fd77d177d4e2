#pragma once
// The loop as the RT thread runs it: the discrete controller (RuntimeCoefficients, Tustin at the
// loop period) around the continuous plant seen through the DAC's zero-order hold and sampled by
// the ADC every period. The continuous analysis (analysis.hpp) is what the papers design with;
// this is what decides whether the loop nanoloop actually runs is stable, and with what margins.
//
// Timing. Cycle k samples y[k] = y(kT), computes u[k] and holds it over [kT + t_c, (k+1)T + t_c)
// where t_c is the computation delay (0 for the simulator, which applies u[k] at kT exactly; on
// hardware, the time from the ADC sample to the DAC update). A computation delay is an input
// dead time, so it is added to the plant's: tau = delay_s + t_c = (d + f) T, d whole samples,
// 0 <= f < 1. Over one period the held input the plant sees is u[k-d-1] for the first fT and
// u[k-d] for the rest, which gives the exact discrete plant (modified z-transform; Franklin,
// Powell & Workman, Digital Control of Dynamic Systems, 3rd ed., sec. 4.3.4):
//   x[k+1] = Phi x[k] + Gamma0 u[k-d] + Gamma1 u[k-d-1],   y[k] = C x[k]
//   Phi = e^{AT},  Gamma0 = Gamma((1-f)T),  Gamma1 = e^{A(1-f)T} Gamma(fT)
// (hal::DelayedLti simulates exactly this model). Nothing is approximated: no Pade, no
// half-sample rule; the hold's T/2 lag is in Phi and the Gammas.
//
// Stability: the eigenvalues of the closed loop's state matrix (plant, its d + 1 delayed inputs,
// controller), stable iff all lie strictly inside the unit circle.
// Margins: of L(e^{jwT}) = P(e^{jwT}) Cy(e^{jwT}) on 0 < w <= pi/T (loop broken at the plant
// input, as in analysis.hpp). Phase margins need no unwrapping: at a gain crossover the margin is
// 180 + arg L wrapped to (-180, 180]; a phase crossover is where L crosses the negative real
// axis. With several crossovers the headline phase margin is the one of smallest magnitude (the
// smallest phase rotation, either way, that puts L through -1); a negative value on a stable
// loop means that rotation is a phase lead, and its magnitude is still the margin.

#include <optional>
#include <vector>

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/state_space.hpp"
#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers {

/// A closed-loop pole in z, with its s-plane equivalent s = ln(z) / T for a person to read.
struct SampledPole {
  Complex z;
  double magnitude = 0.0;     ///< |z|: > 1 unstable
  double frequency_hz = 0.0;  ///< |ln z| / (2 pi T)
  double damping = 0.0;       ///< -Re(ln z) / |ln z| (negative: growing)
};

struct SampledLoopAnalysis {
  double dt_s = 0.0;
  double delay_s = 0.0;  ///< plant dead time plus computation delay
  bool stable = false;
  double spectral_radius = 0.0;    ///< largest |z| of the closed loop
  std::vector<SampledPole> poles;  ///< sorted by |z|, largest first
  double crossover_hz = 0.0;       ///< NaN: |L| never crosses 1
  double phase_margin_deg = 0.0;   ///< signed, see the header comment; NaN: no crossover
  std::vector<double> gain_crossovers_hz;
  std::vector<double> phase_crossovers_hz;
  std::optional<Margin> lower_gain_margin;  ///< gain may drop by this before instability
  std::optional<Margin> upper_gain_margin;  ///< gain may rise by this before instability
  double peak_S_db = 0.0, peak_S_hz = 0.0;  ///< 1/|S| peak = modulus margin
  double peak_T_db = 0.0, peak_T_hz = 0.0;
  double nyquist_hz = 0.0;
};

class SampledLoop {
 public:
  /// plant: continuous, strictly proper, dead time allowed. controller: the runtime block (its
  /// dt_s is the loop period). Throws std::invalid_argument for an improper plant, a bad period,
  /// a negative computation delay, or a dead time of more than 10000 samples.
  SampledLoop(const TransferFunction& plant, const RuntimeCoefficients& controller,
              double computation_delay_s = 0.0);

  [[nodiscard]] Complex P(double w_rad_s) const;   ///< discrete plant at z = e^{jwT}
  [[nodiscard]] Complex Cy(double w_rad_s) const;  ///< feedback part: u = Cr r - Cy y
  [[nodiscard]] Complex Cr(double w_rad_s) const;
  [[nodiscard]] Complex L(double w_rad_s) const { return P(w_rad_s) * Cy(w_rad_s); }
  [[nodiscard]] Complex S(double w_rad_s) const { return 1.0 / (1.0 + L(w_rad_s)); }
  [[nodiscard]] Complex T(double w_rad_s) const { return P(w_rad_s) * Cr(w_rad_s) * S(w_rad_s); }

  /// The exact discrete plant with its delay line as one state-space model (input u[k]).
  [[nodiscard]] const StateSpace& plant_discrete() const noexcept { return plant_d_; }
  /// Closed loop from r to y: state (plant, delay line, controller).
  [[nodiscard]] StateSpace closed_loop() const;
  [[nodiscard]] std::vector<SampledPole> closed_loop_poles() const;
  /// The grid the margins are searched on: log-spaced up to just below pi/T, dense around the
  /// plant's and the controller's lightly damped roots.
  [[nodiscard]] std::vector<double> frequency_grid(int points_per_decade = 400) const;
  [[nodiscard]] SampledLoopAnalysis analyze(int points_per_decade = 400) const;

  [[nodiscard]] double dt_s() const noexcept { return dt_s_; }
  [[nodiscard]] double delay_s() const noexcept { return delay_s_; }

 private:
  RuntimeCoefficients c_;
  double dt_s_ = 0.0;
  double delay_s_ = 0.0;
  int d_ = 0;  // whole samples of delay
  Eigen::MatrixXd phi_;
  Eigen::VectorXd gamma0_, gamma1_;
  Eigen::RowVectorXd cp_;
  StateSpace plant_d_;
  std::vector<Complex> plant_poles_;  // continuous, for the grid
};

}  // namespace nanoloop::controllers
