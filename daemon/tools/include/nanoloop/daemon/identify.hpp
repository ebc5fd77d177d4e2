#pragma once
// Identification from a recorded excitation run: record -> frequency response -> model fit ->
// JSON / CSV / Bode plot / model file (README "Identify the plant"). The same code serves
// `nanoloop identify --config` (offline, identify_command.cpp runs the sim backend through
// LoopCore and records) and a client that records the daemon's telemetry: fill an
// IdentRecord with the run's samples (AxisRecord::excitation_active ones, in order) and call
// analyse_identification().
//
// What is estimated: P = S_yd / S_ud from the injected d (the indirect closed-loop estimate,
// unbiased by the feedback), for every injection point. Periodic excitations (multisine, PRBS)
// average the DFT of whole periods after the transient ones; a period holding an invalid sample
// (sensor not ok, a sample lost in telemetry) is left out and reported. Stepped sine: per
// frequency, its blocks. Chirp: Welch's H1 with coherence. At the plant input with a periodic
// excitation, the loop's own L, S and T are estimated next to P.
//
// The fitted delay is that of the sampled loop: the plant's dead time plus the hold's T/2.

#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "nanoloop/controllers/ident/fit.hpp"
#include "nanoloop/controllers/ident/frf.hpp"
#include "nanoloop/daemon/excitation_spec.hpp"
#include "nanoloop/daemon/model_file.hpp"
#include "nanoloop/daemon/svg_plot.hpp"
#include "nanoloop/daemon/trip_report.hpp"

namespace nanoloop::daemon {

/// The run's samples, one per cycle of the run from its sample 0: d (AxisSample::excitation),
/// u (AxisSample::output), y (AxisSample::measurement), valid (sensor ok and not lost; 0 or 1).
/// A lost sample: append anything to d, u, y and 0 to valid, so the indices stay the run's.
struct IdentRecord {
  std::vector<double> d, u, y;
  std::vector<std::uint8_t> valid;
  double rate_hz = 0.0;
};

/// Which model, as --model says: "second-order", "modal:N", "mass".
struct ModelChoice {
  PlantModelKind kind = PlantModelKind::kSecondOrder;
  int modes = 1;  ///< modal
};
/// Throws std::invalid_argument naming the text and what is allowed.
[[nodiscard]] ModelChoice parse_model_choice(const std::string& text);

struct IdentifyOptions {
  std::string axis;
  ExcitationPoint point = ExcitationPoint::kPlantInput;
  ModelChoice model;
  AxisUnits units;  ///< input = output_unit, output = unit
  /// Fit range (default: the excited lines), and every k-th line held out for validation
  /// (0: none; default 5, dropped to 0 when fewer than 20 lines).
  double fit_f_min_hz = 0.0;
  double fit_f_max_hz = std::numeric_limits<double>::infinity();
  int validation_every = 5;
  /// PRBS and chirp only (a multisine's lines are the ones chosen): lines fitted at most; more
  /// (their thousands of uniform bins) are thinned to the
  /// ones nearest log-spaced frequencies over the range (0: all). The frf output keeps them all.
  std::size_t max_fit_lines = 400;
  /// Lines with a coherence of d with y below this stay out of the fit (0.5: SNR 1).
  double min_fit_coherence = 0.5;
  std::string source = "nanoloop identify";  ///< for the CSV/plot headers
};

struct IdentifyResult {
  std::string axis;
  double rate_hz = 0.0;
  ExcitationPoint point = ExcitationPoint::kPlantInput;
  // the excitation
  std::string spec, description;
  double seconds = 0.0;       ///< of excitation recorded
  int periods_total = 0;      ///< periods / frequencies / segments in the record
  int periods_transient = 0;  ///< discarded as transient
  int periods_used = 0;
  std::vector<int> periods_rejected;    ///< an invalid sample in them
  std::string period_name = "periods";  ///< "periods", "frequencies", "segments"
  std::size_t invalid_samples = 0;
  // the estimate
  controllers::ident::Frf plant;
  std::optional<controllers::ident::ClosedLoopFrf> loop;  ///< plant input, periodic
  // the fit
  controllers::ident::FitResult fit;
  ModelFile model;
  AxisUnits units;
  std::string source;
};

/// The whole analysis. Throws std::invalid_argument (too short a record, nothing valid, too few
/// lines for the model) with a message saying what was missing.
[[nodiscard]] IdentifyResult analyse_identification(const ExcitationPlan& plan,
                                                    const IdentRecord& record,
                                                    const IdentifyOptions& options);

/// The JSON: model (kind, parameters under their config names, std_error, rate_hz,
/// axis, units), frf (freq_hz, re, im, std_re, std_im, abs_std, arg_std_deg, coherence), loop
/// (L, S, T at the lines, plant input only), fit (rms_error_db, max_phase_error_deg,
/// validation_rms_db, ...), excitation (what ran, seconds, periods used and rejected).
[[nodiscard]] nlohmann::json identify_json(const IdentifyResult& r);
/// The result as lines of text for a terminal.
[[nodiscard]] std::vector<std::string> identify_text(const IdentifyResult& r);
/// One line per line of the FRF: freq_hz, re, im, std_re, std_im, mag_db, phase_deg, coherence,
/// model_re, model_im, held_out (and S, T, L where estimated); '#' lines say what. path "-":
/// standard output.
void write_frf_csv(const IdentifyResult& r, const std::string& path);
/// Bode plot: the measured points with +-2 std, the fitted model, the residual.
[[nodiscard]] Figure bode_figure(const IdentifyResult& r, const std::string& title);
void write_bode_plot(const IdentifyResult& r, const std::string& path, const std::string& title);

}  // namespace nanoloop::daemon
