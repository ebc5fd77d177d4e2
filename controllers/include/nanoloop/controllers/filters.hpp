#pragma once
// Notch and low-pass filters in series with a controller's output: u = F(z) u_c, F a chain of
// second-order sections. Designed as continuous prototypes, each discretized by Tustin prewarped
// at its own centre frequency (so the notch's centre and depth, and the low-pass's corner gain,
// are exact in the loop), then composed with the discrete controller into one RuntimeCoefficients
// block: the RT thread steps one state-space model as before, and the stability gate, which
// analyses that block, sees the filters in every margin it reports.
//
// Prototypes (w = 2 pi f):
//   notch     N(s) = (s^2 + 2 zeta_z w s + w^2) / (s^2 + 2 zeta_p w s + w^2)
//             zeta_p = width / (2 f): for a deep notch the -3 dB band of N is 2 zeta_p w wide
//             (|N(jw')| = 1/sqrt(2) where |w'^2 - w^2| = 2 zeta_p w w'), so `width` is that band in
//             Hz; zeta_z = zeta_p 10^(-depth/20): |N(jw)| = zeta_z / zeta_p, the depth exactly; |N|
//             -> 1 far from w on both sides (unit DC and high-frequency gain).
//   low-pass  H(s) = w^2 / (s^2 + 2 zeta w s + w^2): unit DC gain, |H(jw)| = 1 / (2 zeta).
// A filter adds phase lag below its frequency (a notch at w_n with pole damping zeta_p costs about
// 2 zeta_p (w/w_n) / (1 - (w/w_n)^2) rad at w << w_n); the gate's margins include it.

#include <string>
#include <vector>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/controllers/state_space.hpp"
#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers {

struct FilterSection {
  enum class Kind { kNotch, kLowPass };
  Kind kind = Kind::kNotch;
  double f_hz = 0.0;                 ///< notch centre / low-pass corner, 0 < f < fs/2
  double depth_db = 0.0;             ///< notch: attenuation at f_hz, > 0
  double width_hz = 0.0;             ///< notch: -3 dB bandwidth, 0 < width < 2 f
  double zeta = 0.7071067811865476;  ///< low-pass damping, > 0

  [[nodiscard]] static FilterSection notch(double f_hz, double depth_db, double width_hz) {
    return {Kind::kNotch, f_hz, depth_db, width_hz, 0.0};
  }
  [[nodiscard]] static FilterSection low_pass(double f_hz, double zeta = 0.7071067811865476) {
    return {Kind::kLowPass, f_hz, 0.0, 0.0, zeta};
  }
  /// "notch 1578 Hz, 40 dB deep, 316 Hz wide" / "low-pass 5000 Hz, zeta 0.707".
  [[nodiscard]] std::string describe() const;
};

/// Throws std::invalid_argument naming the field, its value and what is allowed (name: where
/// the section came from, e.g. "axes[0].filters[1]"). dt_s: the loop period (f < fs/2).
void validate(const FilterSection& f, double dt_s, const std::string& name);

/// The continuous prototype (see the header comment).
[[nodiscard]] TransferFunction prototype(const FilterSection& f);
/// Tustin prewarped at the section's frequency: a discrete SISO state-space model (order 2).
[[nodiscard]] StateSpace discretize(const FilterSection& f, double dt_s);

/// The controller followed by the filters: u = F_m(z) ... F_1(z) u_c, u_c the controller's
/// output before the clamp. State (controller, section 1, ..., section m), output limits the
/// controller's. Throws std::invalid_argument when a section is invalid or the total order
/// exceeds kMaxRuntimeOrder (naming both).
[[nodiscard]] RuntimeCoefficients with_filters(const RuntimeCoefficients& controller,
                                               const std::vector<FilterSection>& filters);

/// Automatic notches ("notch: auto"): one per lightly damped pole pair of `plant` (damping below
/// zeta_max) whose frequency lies above `above_hz` (the loop's first gain crossover) and below
/// fs/2, except the plant's lowest-frequency pole pair when skip_first_mode is set: that is the
/// mode every design rule here shapes (PID-alpha's w0, PI2D's and PPF/PVPF's first mode), and a
/// notch on it would undo the design. f the pole pair's natural frequency, depth the resonance's
/// height over its background, 20 log10(1 / (2 zeta)) clamped to [min_depth_db, max_depth_db],
/// width `width_ratio` f: narrow, because a notch's phase lag below it (about
/// 2 zeta_p r / (1 - r^2) rad at r = f / f_notch, zeta_p = width_ratio / 2) comes out of the phase
/// margin, and wide enough for a mode that drifts by a quarter of it. Pole pairs closer than half
/// a width share one notch at their mean frequency, widened by their spread. Empty when the plant
/// has no such mode.
struct AutoNotchOptions {
  double zeta_max = 0.05;
  double width_ratio = 0.05;
  double min_depth_db = 10.0;
  double max_depth_db = 40.0;
  bool skip_first_mode = true;
};
[[nodiscard]] std::vector<FilterSection> auto_notches(const TransferFunction& plant,
                                                      double above_hz, double dt_s,
                                                      const AutoNotchOptions& opt = {});

}  // namespace nanoloop::controllers
