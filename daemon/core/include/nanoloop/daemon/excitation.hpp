#pragma once
// Identification excitation in the running loop (README "Identify the plant"): a signal d added,
// every cycle, at the plant input, at the reference, or (on explicit request) in open loop, while
// the axis's limits and trips stay in force. The signals themselves are designed at design time
// by nanoloop::controllers::ident (excitation.hpp): a multisine table, or a generator struct
// (stepped sine, log chirp, PRBS). This header is the RT side: an Excitation is a small,
// trivially copyable description that travels in a Command; the ExcitationPlayer inside each
// axis plays it. Everything here is noexcept and allocates nothing.
//
// Where d goes (ExcitationPoint), with C the axis's controller, r its (limited) reference, y the
// measurement the loop uses this cycle and [.] the clamp to the controller's output limits:
//   kPlantInput  u = [C(r - y) + d]   the controller keeps running (the default: a lightly
//                                     damped mirror must not be excited open loop)
//   kReference   u = C(r_d - y), r_d = r + d clamped to the reference range (limits.reference)
//   kOpenLoop    u = [u_hold + d]     the controller is out of the loop; u_hold is the output of
//                                     the cycle before the start. Only on explicit request, and
//                                     only on an axis whose output limits are finite (otherwise
//                                     the start is ignored). The reference stays where it was.
// The following-error and saturation checks run on these values as in any cycle: an excitation
// that drives |r - y| (kReference: |r_d - y|) past limits.following-error or holds the output at
// its clamp longer than limits.saturation-time trips the axis like any other fault.
//
// Sample n of the run (n = 0 the first cycle after the start command) is the source's n-th value:
//   kTable       table[n % table_size]
//   kSteppedSine / kLogChirp / kPrbs   the generator's n-th next() (the generator is copied into
//                the axis at the start and advanced there; the caller's copy is not touched)
// The run lasts `cycles` cycles (0: the source's own length, only for the stepped sine and the
// chirp, which end; a table or a PRBS needs cycles > 0). Then, or on a stop command, d fades to
// zero: fade sample k = 1 .. F (F = fade_cycles) is the source's value times 1 - k/F, so the gain
// falls by 1/F per cycle and the last fade sample is exactly 0 (F = 1: removed at once). A trip,
// a disarm or the loop's stop request ends the run at once (the safe value or the stop ramp
// takes over the output). After an open-loop run, once the fade is over, the controller is set
// to continue from the output the axis has (RuntimeController::reset_to_output with the
// current reference and measurement): no bump.
//
// The record (AxisRecord) says, per cycle, the d injected (AxisSample::excitation, fade
// included, before any clamp: the exogenous signal an estimator divides by), whether the cycle
// is a sample of the run (excitation_active: the source played, not fading) and its index n.
// A recorder keeps the active samples: d, u = output, y = measurement.
//
// Ownership rule for a table (and for the stepped-sine generator a Command points to): the
// storage is owned by the caller, outside the RT thread; it must stay alive and unchanged from
// the moment the start command is pushed until the axis no longer has the run engaged: a record
// with last_command_id at or past the start command's id and AxisRecord::excitation_engaged
// false (the start was ignored, or the run has ended), LoopCore::excitation_engaged() false on
// the loop's own thread, or the LoopCore destroyed. Keeping the design
// object (ExcitationPlan, excitation_spec.hpp) alive for the whole identification run does it.

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <type_traits>

#include "nanoloop/controllers/ident/excitation.hpp"

namespace nanoloop::daemon {

enum class ExcitationPoint : std::uint8_t { kPlantInput, kReference, kOpenLoop };
enum class ExcitationSource : std::uint8_t { kNone, kTable, kSteppedSine, kLogChirp, kPrbs };

/// "plant-input", "reference", "open-loop"; "none", "table", "stepped-sine", "chirp", "prbs".
[[nodiscard]] std::string_view to_string(ExcitationPoint p) noexcept;
[[nodiscard]] std::string_view to_string(ExcitationSource s) noexcept;

/// What to inject (header comment). Plain data; fill it through the static makers (or directly).
struct Excitation {
  ExcitationSource source = ExcitationSource::kNone;
  ExcitationPoint point = ExcitationPoint::kPlantInput;
  const double* table = nullptr;  ///< kTable: one period, caller-owned (ownership rule above)
  std::size_t table_size = 0;
  /// kSteppedSine: caller-owned (ownership rule above); copied into the axis at the start.
  const controllers::ident::SteppedSineGenerator* stepped = nullptr;
  controllers::ident::LogChirpGenerator chirp{};  ///< kLogChirp, by value (its state restarts)
  controllers::ident::PrbsGenerator prbs{};       ///< kPrbs, by value (its state restarts)
  std::uint64_t cycles = 0;       ///< length of the run; 0: the source's own (stepped, chirp)
  std::uint32_t fade_cycles = 1;  ///< F of the removal ramp, >= 1 (0 counts as 1)

  [[nodiscard]] static Excitation from_table(const double* table, std::size_t size,
                                             std::uint64_t cycles,
                                             ExcitationPoint point = ExcitationPoint::kPlantInput,
                                             std::uint32_t fade_cycles = 1) noexcept;
  [[nodiscard]] static Excitation from_stepped_sine(
      const controllers::ident::SteppedSineGenerator& g,
      ExcitationPoint point = ExcitationPoint::kPlantInput, std::uint32_t fade_cycles = 1) noexcept;
  [[nodiscard]] static Excitation from_chirp(const controllers::ident::LogChirpGenerator& g,
                                             ExcitationPoint point = ExcitationPoint::kPlantInput,
                                             std::uint32_t fade_cycles = 1) noexcept;
  [[nodiscard]] static Excitation from_prbs(const controllers::ident::PrbsGenerator& g,
                                            std::uint64_t cycles,
                                            ExcitationPoint point = ExcitationPoint::kPlantInput,
                                            std::uint32_t fade_cycles = 1) noexcept;

  /// The run's length in cycles (cycles, or the source's own length when cycles is 0; 0 when
  /// the source has none: such an Excitation is not valid()).
  [[nodiscard]] std::uint64_t length() const noexcept;
  /// Can be played: a source, its storage, a positive length. (LoopCore also refuses kOpenLoop on
  /// an axis without finite output limits.)
  [[nodiscard]] bool valid() const noexcept;
};

static_assert(std::is_trivially_copyable_v<Excitation>, "an Excitation travels through rings");

/// One axis's excitation state (inside LoopCore; usable alone, e.g. by tests and tools).
class ExcitationPlayer {
 public:
  /// Starts e from its sample 0; false (and nothing changes) when e is not valid() or a run is
  /// still engaged.
  bool start(const Excitation& e) noexcept;
  /// Begins the fade (no effect when not playing, or already fading).
  void stop() noexcept;
  /// Ends at once: d = 0 from the next cycle.
  void abort() noexcept { phase_ = Phase::kIdle; }

  /// This cycle's d, and advances. 0 when not engaged.
  double next() noexcept;

  /// Playing or fading: next() still injects.
  [[nodiscard]] bool engaged() const noexcept { return phase_ != Phase::kIdle; }
  /// The value last returned by next() was sample last_index() of the run (not a fade sample).
  [[nodiscard]] bool last_active() const noexcept { return last_active_; }
  [[nodiscard]] std::uint64_t last_index() const noexcept { return last_index_; }
  [[nodiscard]] ExcitationPoint point() const noexcept { return e_.point; }
  [[nodiscard]] const Excitation& excitation() const noexcept { return e_; }

 private:
  enum class Phase : std::uint8_t { kIdle, kPlaying, kFading };
  double source_next() noexcept;

  Excitation e_{};
  controllers::ident::SteppedSineGenerator stepped_{};
  Phase phase_ = Phase::kIdle;
  std::uint64_t n_ = 0;  ///< samples of the source played (run and fade)
  std::uint64_t length_ = 0;
  std::uint32_t fade_k_ = 0;  ///< fade samples played
  bool last_active_ = false;
  std::uint64_t last_index_ = 0;
};

}  // namespace nanoloop::daemon
