#pragma once
// Frequency- and time-domain analysis of a plant under a two-degree-of-freedom controller
// u = Cr r - Cy y (see TwoDof). Loop gain broken at the plant input: L = P Cy.
//   T = y / r = P Cr / (1 + L)      (complementary sensitivity / reference response)
//   S = 1 / (1 + L)                 (loop sensitivity: robustness, peak = 1/(modulus margin))
//   E = e / r = 1 - T               (tracking error; paper 002 eq (22))
// For a 1-DOF controller S and E coincide.

#include <cmath>
#include <optional>
#include <vector>

#include "nanoloop/controllers/state_space.hpp"
#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers {

struct AnalysisOptions {
  double w_min_rad_s = 0.0;  ///< 0: from the loop's poles and zeros
  double w_max_rad_s = 0.0;  ///< 0: from the loop's poles and zeros and the dead time
  int points_per_decade = 200;
  /// Dead times are replaced by an [n/n] Pade approximant for the closed-loop poles and the
  /// step response (the frequency-domain figures use the exact exp(-tau s)).
  int pade_order = 6;
  double step_duration_s = 0.0;  ///< 0: from the closed-loop poles
  double settling_band = 0.02;   ///< 2 % band
};

struct Margin {
  double db = 0.0;  ///< how far the gain may move (always >= 0 for a stable loop)
  double frequency_hz = 0.0;
};

struct StepResponse {
  std::vector<double> t_s;  ///< decimated for output
  std::vector<double> y;
  std::vector<double> u;
  double final_value = 0.0;  ///< closed-loop DC gain
  double peak_value = 0.0;
  double overshoot_pct = 0.0;
  double settling_time_s = 0.0;  ///< NaN if not settled within the simulated time
  double rise_time_s = 0.0;      ///< 10 % -> 90 %
  double duration_s = 0.0;
  double dt_s = 0.0;
  bool settled = false;
};

struct LoopAnalysis {
  double crossover_hz = 0.0;  ///< gain crossover that sets the phase margin (NaN: none)
  /// 180 + arg L at that crossover, wrapped to (-180, 180]. With several crossovers, the one
  /// with the smallest |margin| is reported (one crossover: the classical phase margin).
  double phase_margin_deg = 0.0;
  std::optional<Margin> lower_gain_margin;  ///< phase -180 where |L| > 1: gain may drop by this
  std::optional<Margin> upper_gain_margin;  ///< phase -180 where |L| < 1: gain may rise by this
  std::vector<double> gain_crossovers_hz;
  std::vector<double> phase_crossovers_hz;
  double bandwidth_hz = 0.0;      ///< first frequency where |T| < -3 dB (NaN: none in range)
  double band_edge_3db_hz = 0.0;  ///< first frequency where |T| leaves the +-3 dB band
  double peak_T_db = 0.0, peak_T_hz = 0.0;
  double peak_S_db = 0.0, peak_S_hz = 0.0;
  double peak_E_db = 0.0, peak_E_hz = 0.0;
  bool stable = false;
  int pade_order = 0;  ///< 0 when the loop is rational (poles exact)
  std::vector<Complex> closed_loop_poles;
  StepResponse step;
  double w_min_rad_s = 0.0, w_max_rad_s = 0.0;
};

class Loop {
 public:
  Loop(TransferFunction plant, TwoDof controller);

  [[nodiscard]] Complex L(double w_rad_s) const;
  [[nodiscard]] Complex T(double w_rad_s) const;
  [[nodiscard]] Complex S(double w_rad_s) const;
  [[nodiscard]] Complex E(double w_rad_s) const;
  /// Phase of L in degrees, continuous in w (branch from the poles and zeros, value exact).
  [[nodiscard]] double loop_phase_deg(double w_rad_s) const;

  /// Closed loop from r to (y, u), dead time replaced by its Pade approximant of `pade_order`.
  [[nodiscard]] StateSpace closed_loop(int pade_order) const;
  [[nodiscard]] std::vector<Complex> closed_loop_poles(int pade_order) const;
  [[nodiscard]] StepResponse step_response(const AnalysisOptions& opt = {}) const;
  [[nodiscard]] std::vector<double> frequency_grid(const AnalysisOptions& opt = {}) const;
  [[nodiscard]] LoopAnalysis analyze(const AnalysisOptions& opt = {}) const;

  [[nodiscard]] const TransferFunction& plant() const noexcept { return plant_; }
  [[nodiscard]] const TwoDof& controller() const noexcept { return controller_; }

 private:
  TransferFunction plant_;
  TwoDof controller_;
  double gain_sign_phase_ = 0.0;  // arg of the leading-coefficient ratio of L
  std::vector<Complex> zeros_;    // of the rational part of L
  std::vector<Complex> poles_;
};

[[nodiscard]] inline double db(double magnitude) { return 20.0 * std::log10(magnitude); }

}  // namespace nanoloop::controllers
