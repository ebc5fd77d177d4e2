#pragma once
// Parametric models fitted to a measured frequency response (Frf), with the parameters the
// design rules take (design time: allocates, throws std::invalid_argument).
//
// Models (s = jw, w in rad/s, SI units; the plant's own units, e.g. rad/A, m/V):
//  - second order, paper 000 eq (1) with the dead time of eq (8):
//        P(s) = K w0 / (s^2 + 2 zeta w0 s + w0^2) e^{-T s}       -> controllers::SecondOrderPlant
//  - modal sum, paper 002 eqs (2)/(15), N modes:
//        P(s) = e^{-tau s} sum_i sigma2_i / (s^2 + a1_i s + w2_i)   -> controllers::Mode, delay
//  - mass, paper 001: P(s) = e^{-T s} / (m s^2)
//
// Which delay. The measurement is of the *sampled* loop: the plant input is held for a sample,
// which to first order is a further delay of half a sample (hold transfer e^{-sT/2} sinc). A
// continuous model fitted to it therefore reports
//     delay_s = (the plant's own dead time) + T/2:
// the simulated FSM with 50 us of dead time in a 20 kHz loop measures as 50 + 25 = 75 us, the
// piezo stage's 90 us at 30 kHz as 106.7 us (= paper 002 eq (3)'s tau = Ts/2 + tau_fix). This is
// the delay the design rules want (pi2d's delay_s, pid_alpha's plant.delay_s): they design a
// continuous controller that will run in the same sampled loop. The hold's sinc magnitude
// (-0.06 dB at fs/15) and the aliased images are not modelled; they are small below fs/10.
//
// Method. (1) A linear initial estimate for each delay on a grid 0 .. max_delay_s (steps of
// 0.05 rad of phase at the highest line; the delay removed from the phase, e^{+jwT} H): second
// order by Sanathanan-Koerner iterations of Levy's linear least squares on the rational part;
// modes by peak picking (the most prominent local maxima of |H|: frequency from the peak,
// damping from the half-power width), each mode's (w, zeta) then refined by a grid search
// with the sigma2 solved by linear least squares (variable projection: a weak mode on a strong
// background shows as a dip-peak pair whose maximum and width are off by half a width), and the
// delay grid scanned again; mass by linear least squares in 1/m. (2) From the best local minima
// of the grid (at most three, none 1000 times worse than the best), weighted nonlinear least
// squares of all parameters, the delay included, with Eigen's Levenberg-Marquardt (analytic
// Jacobian); the lowest chi-square wins:
//     r_k = [Re(H_model - H_meas) / std_re, Im(H_model - H_meas) / std_im]  per line k.
// Standard errors: cov = (J^T J)^-1 s^2 at the solution, s^2 = chi^2 / (2 lines - parameters)
// the reduced chi-square (so they are right even when the line variances are only relative).
// They describe the noise only: a model error (the hold's sinc and images, unmodelled
// dynamics) shows as chi2_reduced >> 1 and as a bias the standard errors do not cover (the
// piezo test: sigma2_1 off by 0.1 % with a standard error of 0.002 %).

#include <Eigen/Dense>
#include <limits>
#include <string>
#include <vector>

#include "nanoloop/controllers/ident/frf.hpp"
#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/pid_alpha.hpp"
#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers::ident {

enum class ModelKind { kSecondOrder, kModal, kMass };

/// Fewest averages (Frf::averages) whose per-line std kAuto weights by (fit.cpp says why).
inline constexpr int kMinAveragesForMeasuredWeighting = 4;
/// kPooled: the degrees of freedom a pooled variance has at least (M - 1 per line).
inline constexpr int kPooledDegreesOfFreedom = 10;

enum class Weighting {
  kAuto,      ///< kMeasured when every fitted line has a finite std > 0 from at least
              ///< kMinAveragesForMeasuredWeighting averages; kPooled with fewer; else kRelative
  kMeasured,  ///< each line's std (Re and Im separately): the maximum-likelihood fit
  kRelative,  ///< |H_meas| per line: relative complex error (noise-free or std-less data)
  /// Each line's variance averaged with its neighbours' (at least kPooledDegreesOfFreedom): the
  /// measured weighting for 2 or 3 averages, whose per-line std alone is too erratic.
  kPooled,
};

struct FitOptions {
  double f_min_hz = 0.0;  ///< lines used: f_min_hz <= f <= f_max_hz
  double f_max_hz = std::numeric_limits<double>::infinity();
  /// k >= 2: every k-th line (the k-th, 2k-th, ... of the lines in range) is held out of the fit
  /// and used for validation. 0: no validation.
  int validation_every = 0;
  Weighting weighting = Weighting::kAuto;
  /// Upper end of the initial delay search [s]; 0: 40 samples at the Frf's sample rate.
  double max_delay_s = 0.0;
  int max_function_evaluations = 2000;  ///< for Levenberg-Marquardt

  void validate() const;
};

struct Parameter {
  std::string
      name;  ///< "K", "w0_rad_s", "zeta", "delay_s"; "sigma2_1", "a1_1", "w2_1", ...; "mass_kg"
  double value = 0.0;
  double std_error = 0.0;
};

/// One mode's physical reading: w = sqrt(w2), zeta = a1 / (2 w), with errors propagated from the
/// fitted (sigma2, a1, w2) covariance.
struct ModeEstimate {
  double f_hz = 0.0, f_std_hz = 0.0;
  double zeta = 0.0, zeta_std = 0.0;
  double sigma2 = 0.0, sigma2_std = 0.0;
};

struct LineResidual {
  double freq_hz = 0.0;
  Complex measured;
  Complex model;
  Complex weighted;       ///< ((model - measured).re / std_re, (model - measured).im / std_im)
  double error_db = 0.0;  ///< 20 log10 |model / measured|
  double phase_error_deg = 0.0;  ///< arg(model / measured)
  bool held_out = false;         ///< a validation line, not fitted
};

struct FitResult {
  ModelKind kind = ModelKind::kSecondOrder;
  std::vector<Parameter> parameters;  ///< fitted, in the order named above, delay last
  Eigen::MatrixXd covariance;         ///< of the parameters, same order
  // The same parameters in the design rules' types:
  SecondOrderPlant second_order;             ///< kSecondOrder (mass_factor 1)
  std::vector<Mode> modes;                   ///< kModal, ascending natural frequency
  std::vector<ModeEstimate> mode_estimates;  ///< kModal, same order
  double mass_kg = 0.0;                      ///< kMass
  double delay_s = 0.0;                      ///< every kind; includes the hold's T/2 (header)

  std::vector<LineResidual> residuals;  ///< fitted and held-out lines, ascending frequency
  int fitted_lines = 0;
  double chi2 = 0.0;
  double chi2_reduced = 0.0;
  double rms_error_db = 0.0;         ///< over the fitted lines
  double max_phase_error_deg = 0.0;  ///< over the fitted lines, |.|
  int validation_lines = 0;
  double validation_rms_db = std::numeric_limits<double>::quiet_NaN();  ///< held-out lines
  double validation_max_phase_error_deg = std::numeric_limits<double>::quiet_NaN();
  Weighting weighting = Weighting::kMeasured;  ///< the one used (kAuto resolved)
  std::size_t weights_pooled_over = 1;         ///< kPooled: lines each variance is pooled over
  int function_evaluations = 0;
  std::string status;  ///< Levenberg-Marquardt's stopping reason

  /// The fitted model with its delay at w [rad/s].
  [[nodiscard]] Complex response(double w_rad_s) const;
  [[nodiscard]] TransferFunction transfer_function() const;
};

/// Throws std::invalid_argument if fewer lines than parameters are in range, or a line's value
/// is not finite.
[[nodiscard]] FitResult fit_second_order(const Frf& frf, const FitOptions& opt = {});
/// modes >= 1. The modes are found as the `modes` most prominent peaks of |H| in range.
[[nodiscard]] FitResult fit_modal(const Frf& frf, int modes, const FitOptions& opt = {});
[[nodiscard]] FitResult fit_mass(const Frf& frf, const FitOptions& opt = {});

}  // namespace nanoloop::controllers::ident
