#pragma once
// Feedforward in the running loop (README "Learning feedforward"): a table of one period of the
// axis's running periodic trajectory, added to the controller's output,
//     u = [C(r - y) + ff[k]],   k = (trajectory sample index) mod N,
// with [.] the clamp to the controller's output limits. The sum is clamped inside the controller
// (RuntimeController::step's output offset), so its anti-windup stops integrating when C + ff
// saturates, not only when C alone would. The limits and trips stay in force: a
// table that drives the output to its clamp longer than limits.saturation-time trips the axis
// like any other output. The tables are designed off the RT thread (the learning law of
// controllers/ident/learning.hpp, from the error the record shows for a period); this header is
// the RT side: a FeedforwardTable is a small, trivially copyable description that travels in a
// Command (kSetFeedforward, kClearFeedforward); a FeedforwardPlayer in each axis plays it.
// Everything here is noexcept and allocates nothing.
//
// Double buffer. The player holds the table in use (`active`) and at most one waiting
// (`pending`). kSetFeedforward makes the table pending (replacing a pending one that never
// played); it becomes active at the next period boundary of the trajectory, the cycle whose
// trajectory sample index is a multiple of N, so a table always plays whole periods from its
// first sample. Sample index 0 is a boundary: a table set in the same break between cycles as
// the trajectory's start command plays from the trajectory's first sample.
//
// LoopCore accepts kSetFeedforward only on a RUNNING axis with a periodic trajectory active whose
// period is exactly N cycles (N F T = 1 to 1e-9) and a table of N > 0 samples; otherwise it is
// ignored (commands_ignored). A periodic table may also ride with its trajectory's own
// kTrajectory command (Command::feedforward, and feedforward2 for a circle's second axis), under
// the same rule: the start and the tables then come in one command, so each table plays from
// the trajectory's first sample even when the loop drains the ring between two pushes (a table
// with a mean, a model inversion's for a circle's y, swapped in a period late would step the
// input by the mean the integrator took over meanwhile).
//
// Dropping a table. Two ways, by who drops it:
//   - faded out (drop()): by kClearFeedforward and by the end of the trajectory (a stop, a
//     set-point, a new trajectory). A table carries much of the output (a learned scan's, volts
//     on the piezo stage); taken away in one cycle it steps the plant's input by its value, and
//     the stage by microns (a following-error trip). Instead the value played last is held and
//     ramped linearly to 0 over the axis's fade time (AxisSetup::feedforward_fade_s, the config's
//     `feedforward: {fade-time: S}`, 50 ms by default: long against the loops' settling, a few
//     ms, so the controller's integrator takes the value over with an error of a fraction of the
//     step's; short enough that a new command is not held up), |ff| / F per cycle for F cycles.
//     A new trajectory's table (one set for it, a one-shot one riding with it) plays on top of
//     the fade; a drop without a table leaves a fade in progress as it is.
//   - at once (clear()): by a disarm, the loop's stop request and a trip: the safe value takes
//     the output in that cycle (a trip's own cycle: the controller is reset, and a new move
//     starts only after reset-fault and arm), so a table of that move has nothing left to play and
//     dropping it is not a bump. A trip also freezes the learning: the learner sees the table
//     leave the record and stops.
// Either way the table is gone from the drop on: feedforward_active_id and _pending_id are 0 in
// the record of the next cycle (nothing plays from a table any more) while AxisSample::feedforward
// shows the fading value. The fade holds one double, a copy: it needs no table memory, so the
// ownership rule below is unchanged (a table's samples are free once its id has left both ids).
//
// The record (AxisRecord) says per cycle the feedforward added (AxisSample::feedforward, before
// the clamp), the ids of the active and the pending table, the period count p and the index k
// (trajectory sample index = p N + k) of the table's sample played: the learner gathers the error
// of one whole period played by one table from it, off the RT thread.
//
// One-shot tables (FeedforwardTable::one_shot; README "Model-inversion feedforward"): the table
// of a non-periodic move (a smooth step, a ramp), computed from the model before the move
// (controllers/ident/inversion.hpp). It is swapped in only at trajectory sample index 0, plays
// ff[k] for k < N and then holds ff[N-1], the steady-state input of where the move rests, for as
// long as the trajectory stays active; it never wraps. LoopCore takes it with the trajectory's
// own kTrajectory command (Command::feedforward: the start and the table in the same break, so
// it plays from the first sample), or as a kSetFeedforward before the trajectory's first cycle;
// only for a non-periodic trajectory. It is dropped as a periodic table is (faded out by a stop,
// a set-point, a new trajectory; at once by a disarm, the loop's stop, a trip: above): the
// steady-state input it held fades while the integrator takes it over. In the record,
// feedforward_period is 0
// while the table plays and 1 once it holds its last sample (feedforward_index = N - 1).
//
// Ownership rule: the samples are owned by the caller, outside the RT thread; a table must stay
// alive and unchanged from the moment its command is pushed until a record with
// last_command_id at or past that command's id shows neither feedforward_active_id nor
// feedforward_pending_id equal to the table's id (or the LoopCore is destroyed). Ids are the
// caller's, non-zero, distinct for distinct tables; 0 means none.

#include <cstddef>
#include <cstdint>
#include <type_traits>

namespace nanoloop::daemon {

struct FeedforwardTable {
  const double* samples = nullptr;  ///< N samples of one period, caller-owned (rule above)
  std::uint32_t size = 0;           ///< N
  std::uint64_t id = 0;             ///< caller's, non-zero
  /// One-shot (a non-periodic move, model inversion): played once from the trajectory's sample
  /// 0, then its last sample held (below).
  bool one_shot = false;

  [[nodiscard]] bool valid() const noexcept { return samples != nullptr && size > 0 && id != 0; }
};

static_assert(std::is_trivially_copyable_v<FeedforwardTable>,
              "a FeedforwardTable travels through rings");

/// One axis's feedforward state (inside LoopCore; usable alone by tests).
class FeedforwardPlayer {
 public:
  /// Makes t pending (swapped in at the next period boundary). False when t is not valid().
  bool set(const FeedforwardTable& t) noexcept {
    if (!t.valid()) return false;
    pending_ = t;
    return true;
  }
  /// Drops both tables and everything playing, a fade included: no feedforward from the next
  /// cycle on (a trip, a disarm, the loop's stop: the safe value takes the output at once).
  void clear() noexcept {
    active_ = {};
    pending_ = {};
    last_period_ = 0;
    last_index_ = 0;
    last_value_ = 0.0;
    fade_from_ = 0.0;
    fade_cycles_ = 0;
    fade_left_ = 0;
  }
  /// Drops both tables without a bump: the feedforward last played (the table's sample plus what
  /// was still fading) is held and ramped linearly to 0 over `fade_cycles` cycles, so each cycle
  /// changes it by |ff| / fade_cycles. 0 cycles: at once, as clear(). Without a table nothing
  /// changes: a fade in progress goes on as it was.
  void drop(std::uint32_t fade_cycles) noexcept {
    if (!engaged()) return;
    const double from = last_value_;
    clear();
    if (fade_cycles > 0 && from != 0.0) {
      fade_from_ = from;
      fade_cycles_ = fade_cycles;
      fade_left_ = fade_cycles;
    }
  }
  /// The feedforward for trajectory sample `index`: swaps the pending table in when index is a
  /// period boundary (a multiple of the pending table's N; 0 only for a one-shot table), then
  /// plays active[index mod N] (a one-shot table: active[min(index, N - 1)]); 0 without an
  /// active table. A fade in progress (drop()) adds its next step.
  double next(std::uint64_t index) noexcept {
    if (pending_.valid() && (pending_.one_shot ? index == 0 : index % pending_.size == 0)) {
      active_ = pending_;
      pending_ = {};
    }
    double table = 0.0;
    if (!active_.valid()) {
      last_period_ = 0;
      last_index_ = 0;
    } else if (active_.one_shot) {
      // Played once, then the last sample held: no wrap.
      const bool held = index >= active_.size;
      last_period_ = held ? 1 : 0;
      last_index_ = held ? active_.size - 1 : static_cast<std::uint32_t>(index);
      table = active_.samples[last_index_];
    } else {
      last_period_ = index / active_.size;
      last_index_ = static_cast<std::uint32_t>(index % active_.size);
      table = active_.samples[last_index_];
    }
    double fade = 0.0;
    if (fade_left_ > 0) {
      --fade_left_;
      fade = fade_from_ * static_cast<double>(fade_left_) / static_cast<double>(fade_cycles_);
    }
    last_value_ = table + fade;
    return last_value_;
  }

  [[nodiscard]] std::uint64_t active_id() const noexcept { return active_.id; }
  [[nodiscard]] std::uint64_t pending_id() const noexcept { return pending_.id; }
  /// A table is active or pending (a fade after drop() is not a table: see fading()).
  [[nodiscard]] bool engaged() const noexcept { return active_.valid() || pending_.valid(); }
  /// A dropped table's last value is still being ramped to 0 (drop()).
  [[nodiscard]] bool fading() const noexcept { return fade_left_ > 0; }
  [[nodiscard]] bool one_shot() const noexcept {
    return active_.valid() ? active_.one_shot : pending_.one_shot;
  }
  /// Period count and index of the sample the last next() played (0 when none did).
  [[nodiscard]] std::uint64_t last_period() const noexcept { return last_period_; }
  [[nodiscard]] std::uint32_t last_index() const noexcept { return last_index_; }

 private:
  FeedforwardTable active_{};
  FeedforwardTable pending_{};
  std::uint64_t last_period_ = 0;
  std::uint32_t last_index_ = 0;
  double last_value_ = 0.0;  ///< what the last next() returned
  // The fade of drop(): a copy of one value, no table memory.
  double fade_from_ = 0.0;
  std::uint32_t fade_cycles_ = 0;
  std::uint32_t fade_left_ = 0;
};

}  // namespace nanoloop::daemon
