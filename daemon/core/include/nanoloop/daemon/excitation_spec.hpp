#pragma once
// The design-time side of the identification excitation (excitation.hpp is the RT side): an
// ExcitationPlan made from a SPEC string (`nanoloop identify --excitation SPEC`) at the loop's
// rate. It owns the signal's storage (the multisine table, the stepped-sine schedule) and keeps
// what the estimator needs (lines, periods, the transient). Allocates and throws
// std::invalid_argument naming the spec, the key, the value and what is allowed; never on the RT
// thread.
//
// SPEC grammar: KIND:KEY=VALUE,... (keys exact, each once, any order; numbers as
// std::from_chars reads them; lists separated by ';'). Amplitudes are in the unit of the channel
// d is added to (the actuator's at the plant input or in open loop, the sensor's at the
// reference); `amplitude` is the peak of d.
//
//   multisine:f-min=F,f-max=F,lines=L,amplitude=A|rms=A,periods=P,period-s=S
//             [,transient=1][,phase=schroeder|random|zero][,seed=1][,dense=F1-F2;F3-F4]
//       L log-spaced lines f-min..f-max on the bins of a period of round(S fs) samples (line
//       spacing 1/S), plus every bin inside each dense band; P periods played, the first
//       `transient` discarded (P > transient). Schroeder phases (then crest-factor minimized) by
//       default.
//   stepped-sine:f=F1;F2;...|f-min=F,f-max=F,lines=L, amplitude=A
//             [,settle-cycles=10][,measure-cycles=10][,blocks=4]
//       one frequency at a time: settle-cycles periods of the sine, then `blocks` blocks of
//       measure-cycles periods each (a line's std from the block-to-block scatter)
//   chirp:f0=F,f1=F,duration=S,amplitude=A[,segment-s=duration/4]
//       logarithmic sweep f0 -> f1 in S seconds; Welch's H1 with segments of segment-s
//   prbs:order=N,amplitude=A,periods=P[,divider=1][,transient=1][,f-min=..][,f-max=0.4 fs/divider]
//       maximum-length binary sequence of period (2^N - 1) divider samples, P periods, analysed
//       at every bin between f-min and f-max

#include <cstdint>
#include <string>
#include <vector>

#include "nanoloop/controllers/ident/excitation.hpp"
#include "nanoloop/daemon/excitation.hpp"

namespace nanoloop::daemon {

struct ExcitationPlan {
  ExcitationSource source = ExcitationSource::kNone;
  std::string spec;  ///< as given
  double rate_hz = 0.0;
  controllers::ident::Multisine multisine;      ///< kTable
  controllers::ident::SteppedSine stepped;      ///< kSteppedSine
  controllers::ident::LogChirpGenerator chirp;  ///< kLogChirp
  controllers::ident::PrbsGenerator prbs;       ///< kPrbs
  int periods = 0;                              ///< kTable, kPrbs: periods played
  int transient_periods = 0;                    ///< kTable, kPrbs: the first ones, discarded
  long period_samples = 0;                      ///< kTable, kPrbs
  std::vector<int> bins;        ///< kTable, kPrbs: the DFT bins analysed (of a period)
  int segment_samples = 0;      ///< kLogChirp: Welch's segment
  double amplitude_peak = 0.0;  ///< max |d|

  /// Cycles the run lasts (its samples; the fade comes after).
  [[nodiscard]] std::uint64_t cycles() const noexcept;
  [[nodiscard]] double duration_s() const noexcept {
    return static_cast<double>(cycles()) / rate_hz;
  }
  /// The RT description, pointing into this plan (which must therefore stay where it is and
  /// alive until the run is over: excitation.hpp's ownership rule).
  [[nodiscard]] Excitation excitation(ExcitationPoint point,
                                      std::uint32_t fade_cycles) const noexcept;
  /// One line: what runs, e.g. "multisine, 50 lines 5..2000 Hz, 0.02 peak, 8 periods of 0.2 s".
  [[nodiscard]] std::string describe() const;
  /// How a run of `samples_done` samples reads for a progress line: "period 3 of 8" (multisine,
  /// PRBS), "frequency 2 of 5 (20 Hz)" (stepped sine), "0.40 of 2.00 s" (chirp).
  [[nodiscard]] std::string progress(std::uint64_t samples_done) const;
};

/// Parses SPEC (grammar above) at the loop's rate. Throws std::invalid_argument.
[[nodiscard]] ExcitationPlan parse_excitation(const std::string& spec, double rate_hz);

/// The grammar, one line per kind, for --help texts and messages.
[[nodiscard]] std::string excitation_grammar();

/// "plant-input", "reference", "open-loop" to the point; throws std::invalid_argument listing them.
[[nodiscard]] ExcitationPoint parse_excitation_point(const std::string& text);

}  // namespace nanoloop::daemon
