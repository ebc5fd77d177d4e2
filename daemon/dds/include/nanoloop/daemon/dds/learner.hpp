#pragma once
// nanoloopd's learner (README "Learning feedforward"): START_LEARNING runs the learning law of
// `nanoloop simulate --learn` (controllers/ident/learning.hpp's LearningRun, the law of
// learning_law.hpp) on the running loop. Three threads touch it, none of them the RT thread:
//   worker     start(): the law designed and checked (rho < 1 against the gate's plant, refused
//              naming the frequency), the trajectory and the first table pushed together
//              through the command ring (the table riding in the kTrajectory command: it plays
//              from the trajectory's first sample);
//   publisher  on_record(): every cycle record; it gathers, for the table being tried, the
//              error of one whole period played by it (AxisRecord feedforward_active_id,
//              feedforward_period, feedforward_index), `settle` periods after the swap, and
//              notices a trip (FAULT) or the table leaving the loop (the trajectory ended);
//   learner    its own thread: each measured period goes to the LearningRun, the next table is
//              pushed with kSetFeedforward; at the end the kept table plays on (pushed again if
//              the last trial's was undone) and is kept for the next run of the same trajectory.
// The first trial plays a table too, zeros without a kept one (feedback alone, with the
// record's period count and index to gather it by), as simulate's first trial is feedback alone.
//
// Ownership (feedforward.hpp): every table pushed stays here, unchanged, until a record shows
// the loop has taken its command (AxisRecord::feedforward_sets at or past its number) and holds
// it neither active nor pending; the learner thread checks that every 20 ms.
//
// Kept tables: per (axis, rate, trajectory as run) in memory, and with `dir` in
// DIR/AXIS_RATEHz_KIND_aAMPLITUDE_fFREQ.json in the format of `nanoloop simulate --save` (read
// back at the next start-learning of that trajectory; written when a run ends with a table that
// lowered the error). A later start-learning of the same trajectory starts from it:
// iteration 0 then plays it, and its error is already the converged one.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "nanoloop/controllers/ident/learning.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/dds/command_producer.hpp"
#include "nanoloop/daemon/dds/protocol.hpp"
#include "nanoloop/daemon/feedforward_file.hpp"
#include "nanoloop/daemon/learning_law.hpp"
#include "nanoloop/daemon/loop_core.hpp"

namespace nanoloop::daemon::dds {

/// One axis's learning, as AxisStatus publishes it.
struct LearningStatus {
  std::string state = "off";  ///< "off", "learning", "converged", "stopped"
  std::string detail;         ///< why it stopped, or what it does
  std::string spec;           ///< as given
  double freq_hz = 0.0;       ///< as run
  int period_samples = 0;
  double cutoff_hz = 0.0, gain = 0.0, rho = 0.0, worst_hz = 0.0;
  std::vector<controllers::ident::TrialStats> iterations;
  std::size_t kept_iteration = 0;
  bool from_kept = false;
  std::vector<double> error_start, error_kept;  ///< once ended
  bool faded = false;                           ///< stop-learning fade-out done: no table plays
};

class Learner {
 public:
  /// dir: where kept tables are written and read ("": memory only). What the loop does with the
  /// tables (which one plays, which waits, how many sets it took) the learner reads from the
  /// records on_record() is fed, never from RtLoop::latest(), whose snapshot has no
  /// feedforward fields.
  Learner(const Config& config, CommandProducer& producer, std::string dir = {},
          std::chrono::milliseconds push_timeout = std::chrono::milliseconds(100));
  ~Learner();
  Learner(const Learner&) = delete;
  Learner& operator=(const Learner&) = delete;

  /// Starts learning on `axis` (axis: its config, with the controller running now). The caller
  /// checked the lease, the state and the excursion. Throws Rejection (nothing pushed) naming
  /// what is wrong. Returns the reply's text.
  std::string start(std::size_t axis, const AxisConfig& ac, const LearningArgs& args,
                    std::uint64_t request_id);
  /// The same for a circle (args.spec): `axis` runs its x (component 0), `axis2` its y
  /// (component 1), one kTrajectory starts both, each with its first table in the same go. Each
  /// axis learns with its own law (its controller, cut-off, gain; args.model for axis,
  /// args.model2 for axis2; rho checked per axis, a refusal names the axis) and its own
  /// LearningRun on its own error: an axis that has converged plays its kept table on while the
  /// other learns. Its kept table is the axis's own (component in the key and the file), and
  /// it fades in: played whole from the circle's first sample it would step the output by its
  /// first value (the circle's y starts where its table is largest: on the piezo stage -1.07 V
  /// for a 4 um circle, a following-error trip), so trial 0 first plays scaled copies j/8 of it,
  /// each pushed once the one before plays (at least a period each; the pushes are
  /// asynchronous, so a one-period ramp whose successor came late would wrap with that step),
  /// and measures the whole table kSettlePeriods after it swaps in (the offline run, which hands
  /// tables over synchronously, ramps it in over the first period). The two stay paired: stop()
  /// of either stops both, and a trip of either freezes both (the circle is broken). Nothing is
  /// pushed when either axis is refused.
  std::string start_circle(std::size_t axis, const AxisConfig& ac, std::size_t axis2,
                           const AxisConfig& ac2, const LearningArgs& args,
                           std::uint64_t request_id);
  /// Stops learning on `axis` (and on the other axis of its circle): the kept table plays on. With
  /// fade_out, the table is then faded to nothing over kFadePeriods (protocol.hpp) periods (scaled
  /// copies, one per period boundary) and cleared, so that the trajectory can be stopped without
  /// the table's share of the output vanishing in one cycle (on the piezo stage, a following-error
  /// trip); LearningStatus::faded says when. Returns the reply's text.
  std::string stop(std::size_t axis, bool fade_out = false);
  /// Every cycle record (the publisher thread, in order). While an axis is watched, fading or
  /// owns a table, it also keeps the record's feedforward fields for the learner's thread.
  void on_record(const CycleRecord& r);
  [[nodiscard]] LearningStatus status(std::size_t axis) const;
  /// Tables the loop may still use, over all axes (tests).
  [[nodiscard]] std::size_t tables_owned() const;
  /// Pushes `trajectory` (a kTrajectory command) with, for each axes[k] (axes[0] its axis,
  /// axes[1] its axis2), its periodic table tables[k] riding in it (made elsewhere: model
  /// inversion of a periodic move, inversion_feedforward.cpp; nullptr or empty: none), so the
  /// loop starts the trajectory and its tables in the same cycle, and owns the tables under the
  /// rule above: one count of the axis's sets, whoever pushes them. Throws Rejection kBusy when
  /// the ring stays full (nothing pushed).
  /// With one_shot, the one table is a one-shot one (a non-periodic move's model inversion).
  void push_trajectory_with_tables(const Command& trajectory, const std::vector<std::size_t>& axes,
                                   const std::vector<const std::vector<double>*>& tables,
                                   bool one_shot = false);
  /// The directory of kept tables ("": memory only); before the first start().
  void set_dir(std::string dir);
  /// Where a line worth logging goes (a kept table written, one that could not be).
  void set_log(std::function<void(std::string_view)> log) { log_ = std::move(log); }
  /// Periods after a swap before the measured one (simulate's default).
  static constexpr int kSettlePeriods = 2;

 private:
  struct Table {
    std::uint64_t id = 0;
    std::vector<double> u;
    std::uint64_t set_number = 0;  ///< the axis's n-th kSetFeedforward
  };
  struct Axis {
    std::unique_ptr<controllers::ident::LearningRun> run;
    LearningStatus status;
    std::string key;  ///< of the kept table
    FeedforwardFile kept_meta;
    double out_min = 0.0, out_max = 0.0;
    // What the publisher gathers for the table being tried.
    std::uint64_t watch = 0;  ///< its id (0: nothing watched)
    std::uint64_t watch_set = 0;
    bool seen = false;
    bool first_trial = false;
    std::uint64_t measure_period = 0;
    std::size_t got = 0;
    std::vector<double> e;
    enum class Event { kNone, kPeriod, kTrip, kEnded } event = Event::kNone;
    FaultCause cause = FaultCause::kNone;
    std::list<Table> owned;
    std::uint64_t sets_pushed = 0;
    bool fading = false;  ///< stop fade-out under way
    int fade_step = 0;    ///< the scaled copy pushed last (1..kFadePeriods; 0: none yet)
    std::uint64_t fade_id = 0;
    /// The loop's side as the last record fed to on_record showed it.
    struct Loop {
      std::uint64_t sets = 0;     ///< AxisRecord::feedforward_sets
      std::uint64_t active = 0;   ///< feedforward_active_id
      std::uint64_t pending = 0;  ///< feedforward_pending_id
      bool fault = false;         ///< the axis is FAULT
      FaultCause cause = FaultCause::kNone;
    } loop;
    [[nodiscard]] bool busy() const noexcept { return watch != 0 || fading || !owned.empty(); }
    std::size_t partner = kNoPartner;  ///< the other axis of the circle it learns
    /// A circle's kept table fades in before trial 0: the copy j/kFadePeriods pushed last
    /// (0: no fade-in), the next one once it plays; trial 0 watches the whole table (below).
    int fade_in_step = 0;
    std::uint64_t fade_in_id = 0;
  };
  static constexpr std::size_t kNoPartner = static_cast<std::size_t>(-1);
  /// One axis's part of a start, checked and designed, nothing pushed yet.
  struct Prepared {
    std::size_t axis = 0;
    std::size_t component = 0;  ///< of the trajectory: 0, or 1 for a circle's y
    std::unique_ptr<controllers::ident::LearningRun> run;
    std::string key;
    FeedforwardFile meta;
    std::vector<double> start;  ///< the kept table it starts from (empty: feedback alone)
    std::string start_source;
    LearningParams params{0.0, 0.0};
    AxisLearningLaw law;
  };
  /// Under mu_: throws Rejection naming what is wrong.
  Prepared prepare(std::size_t axis, const AxisConfig& ac, const LearningArgs& args,
                   const std::optional<LearningModel>& model, const PeriodicPlan& plan,
                   std::size_t component, const std::string& what);
  /// Under mu_ (the lock released before it returns): pushes the trajectory and each axis's
  /// first table, installs the runs; returns the reply.
  std::string launch(std::vector<Prepared>& ps, const LearningArgs& args, const PeriodicPlan& plan,
                     std::uint64_t request_id, std::unique_lock<std::mutex>& lock);
  std::string stop_one(std::size_t axis, bool fade_out);
  void fade(std::size_t axis);
  void fade_in(std::size_t axis);

  void main();
  /// Pushes u as the axis's next table (under mu_); throws Rejection kBusy when the ring stays
  /// full.
  std::uint64_t hand_over(std::size_t axis, const std::vector<double>& u);
  /// Owns u as the axis's next table (its set number the next) for a command the caller pushes;
  /// unadopt() takes the last one back when that push failed.
  FeedforwardTable adopt(std::size_t axis, const std::vector<double>& u, bool one_shot = false);
  void unadopt(std::size_t axis);
  /// Under mu_: tables[k] (null or empty: none) rides in `trajectory` for axes[k] (k < 2:
  /// Command::feedforward, feedforward2) and the one command is pushed; kBusy when the ring stays
  /// full (nothing owned then).
  void push_with_tables(Command& trajectory, const std::vector<std::size_t>& axes,
                        const std::vector<const std::vector<double>*>& tables,
                        bool one_shot = false);
  void watch(Axis& a, std::uint64_t id, bool first);
  void handle(std::size_t axis);
  void finish(std::size_t axis, const std::string& state, const std::string& detail);
  void release();
  [[nodiscard]] std::string file_of(const std::string& key) const;
  void log(const std::string& line) const;

  Config config_;
  CommandProducer* producer_;
  std::string dir_;
  std::chrono::milliseconds push_timeout_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::vector<Axis> axes_;
  std::map<std::string, std::vector<double>> kept_;  ///< key -> table
  std::uint64_t next_id_ = 1;
  std::atomic<bool> active_{false};  ///< any axis busy(): on_record does something
  bool quit_ = false;
  std::function<void(std::string_view)> log_;
  std::thread thread_;
};

}  // namespace nanoloop::daemon::dds
