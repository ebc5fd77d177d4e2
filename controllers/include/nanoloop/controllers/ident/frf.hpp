#pragma once
// Frequency-response estimation from logged loop signals (design time: allocates, throws
// std::invalid_argument naming the field, the value and what is allowed).
//
// Signals, per sample n (one sample per loop cycle, the same cycle for all three):
//   d[n]  the injected excitation (the table / generator value of cycle n),
//   u[n]  the plant input the loop wrote (controller output plus d),
//   y[n]  the measured plant output the loop read in that cycle.
// The loop's order within a cycle is: read y[n], compute u[n] = C(r - y)[n] + d[n], write u[n];
// the plant holds u[n] over [nT, (n+1)T). The estimate from u to y is therefore the *sampled*
// plant, hold included: P(e^{jwT}) ~ P_c(jw) e^{-jwT/2} (see fit.hpp for what this does to a
// fitted delay).
//
// Closed loop, d at the plant input, r = 0:  u = d - C y,  y = P u  (plus noise n on y).
//   U = D / (1 + C P) = S_i D,       Y = P S_i D,
// where L = C P is the loop gain broken at the plant input and S_i = 1/(1 + L) the input
// sensitivity (for SISO S_i = S, analysis.hpp). Hence, from the spectra synchronous with d:
//   P = Y / U = S_yd / S_ud     (the noise, uncorrelated with d, averages out of both)
//   S = U / D,   L = 1/S - 1 = (D - U) / U,   T = 1 - S = (D - U) / D = L / (1 + L),
//   P S = Y / D.
// Dividing the raw spectra Y/U of one period would be biased by the noise fed back into u;
// averaging Y and U over periods first (equivalently: cross-spectra with d) is not.
//
// Uncertainty. Every estimate is a ratio R = mean(A_p) / mean(B_p) of per-period (or per-segment)
// spectra. To first order, dR = (dA - R dB) / mean(B), so the scatter of the residuals
// e_p = (A_p - R B_p) / mean(B) gives the covariance of (Re R, Im R): cov(e) / M for M periods.
// FrfLine::std holds the standard deviations of Re and Im; abs_std and arg_std_rad project the
// same covariance on |R| and arg R. Valid when
//  - the errors are small against R (first order; abs_std / |value| < 0.1 is safe). In closed
//    loop U = S D is small where |L| is large (low frequencies, a plant resonance the loop
//    holds): those lines need the most excitation;
//  - the periods are independent, i.e. long against the memory of what the noise passes through.
//    One case fails in practice: sensor noise under a controller with a large high-frequency gain
//    (PID-alpha's D action) makes the noise in u strongly blue, and each period's rectangular
//    window leaks it into the low bins as an edge term. That term telescopes in the average
//    (only the first and last period edges remain) but not in the period-to-period scatter, so
//    there the reported std is larger than the true one (up to ~sqrt(periods) times, 3x below
//    30 Hz in the FSM loop of the tests): conservative, never optimistic.

#include <complex>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "nanoloop/controllers/ident/excitation.hpp"

namespace nanoloop::controllers::ident {

using Complex = std::complex<double>;

struct FrfLine {
  int bin = 0;  ///< DFT bin in the period (periodic), block (stepped sine), segment (H1)
  double freq_hz = 0.0;
  Complex value;
  /// Standard deviation of Re(value) (real part) and of Im(value) (imaginary part); NaN when it
  /// cannot be estimated (one period, one block).
  Complex std{0.0, 0.0};
  double abs_std = 0.0;      ///< of |value|
  double arg_std_rad = 0.0;  ///< of arg(value)
  /// Magnitude-squared coherence of the measurement with d: gamma^2 = |S_dx|^2 / (S_dd S_xx) for
  /// x = y (coherence_y) and x = u (coherence_u), over the periods / segments used. 1 for a
  /// noise-free linear system; NaN without d.
  double coherence_y = 0.0;
  double coherence_u = 0.0;
};

struct Frf {
  std::vector<FrfLine> lines;  ///< ascending frequency
  double sample_rate_hz = 0.0;
  int averages = 0;  ///< periods / blocks / segments averaged
  /// Periods (index from the record's first period, transient ones included) or segments left
  /// out because they contain an invalid sample.
  std::vector<int> excluded;
};

/// Which samples are usable: a sample is invalid if mask is non-empty and mask[n] == 0, or if n
/// is listed in invalid. Both empty: all valid. Non-owning views; they must outlive the call.
struct SampleValidity {
  std::span<const std::uint8_t> mask;
  std::span<const std::size_t> invalid;
};

struct PeriodicOptions {
  double sample_rate_hz = 0.0;
  int period_samples = 0;     ///< N, the excitation's period
  std::vector<int> bins;      ///< excited bins (Multisine::bins), 1 <= k < N/2
  long start_sample = 0;      ///< first sample of the first period (the record may start earlier)
  int transient_periods = 1;  ///< whole periods discarded after start_sample, >= 0
  SampleValidity validity;

  void validate() const;
};

/// The plant P = Y/U at the excited bins from the periods after the transient ones (whole
/// periods only; a trailing partial period is ignored). d may be empty (then no coherence);
/// otherwise d, u and y have the same length. Throws if fewer than one valid period remains.
[[nodiscard]] Frf estimate_periodic(std::span<const double> d, std::span<const double> u,
                                    std::span<const double> y, const PeriodicOptions& opt);

/// The plant and the loop's own responses, d injected at the plant input (header comment).
struct ClosedLoopFrf {
  Frf plant;                ///< P = Y/U
  Frf sensitivity;          ///< S = U/D
  Frf complementary;        ///< T = 1 - S = (D - U)/D
  Frf loop_gain;            ///< L = 1/S - 1 = (D - U)/U
  Frf process_sensitivity;  ///< P S = Y/D
};

/// d is required (same length as u and y).
[[nodiscard]] ClosedLoopFrf estimate_closed_loop(std::span<const double> d,
                                                 std::span<const double> u,
                                                 std::span<const double> y,
                                                 const PeriodicOptions& opt);

/// Per step of a stepped sine (design_stepped_sine): the step's measured blocks are periods of
/// block_samples with the one excited bin cycles_per_block, so this is estimate_periodic() per
/// step (the settling part is the transient). One line per step; a step with an invalid sample
/// in a block drops that block; a step with no valid block is left out and its index listed in
/// Frf::excluded. Records shorter than the schedule: the steps not covered are left out.
[[nodiscard]] Frf estimate_stepped_sine(std::span<const double> d, std::span<const double> u,
                                        std::span<const double> y, const SteppedSine& design,
                                        const SampleValidity& validity = {});

struct WelchOptions {
  double sample_rate_hz = 0.0;
  int segment_samples = 0;  ///< L: line spacing fs / L; >= 8
  long start_sample = 0;    ///< samples before it are ignored (e.g. the start-up transient)
  /// Subtract each segment's mean before the window (an offset in y would otherwise leak into
  /// the low bins). The mean still reaches bin 1 through the window, so the lines start at bin 2.
  bool detrend_mean = true;
  SampleValidity validity;

  void validate() const;
};

/// Welch's H1 estimate for a non-periodic excitation: segments of L samples with 50 % overlap,
/// periodic Hann window w[n] = sin^2(pi n / L), one-sided cross-spectra S_ab = sum_i conj(A_i) B_i,
///   P = S_dy / S_du     (closed loop, d at the plant input; open loop u = d gives S_dy / S_dd),
///   coherence_y = |S_dy|^2 / (S_dd S_yy),  coherence_u = |S_du|^2 / (S_dd S_uu),
/// at bins 2 .. L/2 - 1 (1 .. L/2 - 1 without detrend_mean). For output noise of spectrum S_nn on y
/// in open loop, gamma^2 = SNR / (1 + SNR), SNR = |P|^2 S_dd / S_nn (Bendat & Piersol, Random Data,
/// 4th ed., sec. 9.2.3), less the estimator's bias of about (1 - gamma^2)^2 / averages. Std: the
/// ratio's first-order propagation (header) from the per-segment products, the variance of their
/// mean increased by 1 + 2 rho^2 for the correlation of half-overlapping segments, rho = sum w[n]
/// w[n + L/2] / sum w^2 = 1/3 for Hann. A segment with an invalid sample is left out (Frf::excluded
/// lists it).
[[nodiscard]] Frf estimate_h1(std::span<const double> d, std::span<const double> u,
                              std::span<const double> y, const WelchOptions& opt);

}  // namespace nanoloop::controllers::ident
