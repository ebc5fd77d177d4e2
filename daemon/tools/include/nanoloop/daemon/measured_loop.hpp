#pragma once
// The loop's margins on the *measured* plant response: L_k = P_measured(w_k) Cy(e^{j w_k T}) at
// the identified lines, with Cy the runtime controller exactly as the RT thread steps it (Tustin
// coefficients at the loop period). P_measured is the sampled plant as the loop sees it (hold and
// dead time included, controllers/ident/frf.hpp), so L_k is the sampled loop's gain at the line:
// no model in between. What `nanoloop autotune` checks a design against before it prints or
// applies it; the daemon's stability gate (safety_gate.hpp) still judges the model on --apply.
//
// Between two lines |L| and the unwrapped phase are interpolated linearly in log frequency:
//  - gain crossovers: |L| = 1; phase margin = 180 deg + arg L there (wrapped to (-180, 180]),
//    the smallest in size over all crossovers;
//  - phase crossovers: arg L = -180 deg (mod 360); |L| > 1 there gives the lower gain margin
//    (gain may drop by 20 log10 |L| dB), |L| < 1 the upper one (gain may rise by -20 log10 |L|);
//    the smallest of each;
//  - peak |S| = max_k 1 / |1 + L_k|.
// Only the measured band is seen: a crossing below the lowest or above the highest line is not,
// and the result says which band it judged.

#include <complex>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "nanoloop/controllers/analysis.hpp"
#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/daemon/safety_gate.hpp"

namespace nanoloop::daemon {

struct MeasuredMargins {
  int lines = 0;
  double f_min_hz = 0.0, f_max_hz = 0.0;  ///< the band judged
  double crossover_hz = 0.0;              ///< NaN: |L| does not cross 1 in the band
  double phase_margin_deg = 0.0;          ///< signed as above; NaN without a crossover
  std::vector<double> gain_crossovers_hz;
  std::vector<double> phase_crossovers_hz;
  std::optional<controllers::Margin> lower_gain_margin;
  std::optional<controllers::Margin> upper_gain_margin;
  double peak_S_db = 0.0, peak_S_hz = 0.0;
};

/// freq_hz ascending, at least two lines, L finite. Throws std::invalid_argument otherwise.
[[nodiscard]] MeasuredMargins measured_margins(std::span<const double> freq_hz,
                                               std::span<const std::complex<double>> L);

/// L_k = P_k Cy(e^{j w_k dt}) for the runtime controller c (its dt_s is the loop period).
[[nodiscard]] std::vector<std::complex<double>> measured_loop_gain(
    std::span<const double> freq_hz, std::span<const std::complex<double>> plant,
    const controllers::RuntimeCoefficients& c);

struct MeasuredVerdict {
  bool accepted = false;
  std::string text;  ///< "measured margins ...", or "measured margins below the floors: ..."
  MeasuredMargins margins;
};

/// The gate's floors on the measured margins, in the gate's message style.
[[nodiscard]] MeasuredVerdict judge_measured(const MeasuredMargins& m, const GateFloors& floors);

[[nodiscard]] nlohmann::json to_json(const MeasuredMargins& m);

}  // namespace nanoloop::daemon
