#pragma once
// The daemon's judgement of every DDS sample, without any DDS in it (the bridge's reader thread
// calls it; tests call it with a fake loop). A sample addressed to another daemon is ignored
// (nullopt: no reply, not counted as rejected: the other daemon answers it). Everything else gets
// an Outcome: code 0 and the Commands pushed into the loop, or a ReplyCode with a message naming
// the problem and NOTHING pushed (a command over several axes is validated whole first).
//
// Rules (daemon/dds/README.md "Topics"):
//   all     daemon name must be ours, else ignored
//   setpoint  axis known (unknown-axis); value finite, velocity finite when has_velocity
//           (not-finite); value inside the axis's current reference limits (out-of-range);
//           velocity > 0 and at most the axis's slew limit (out-of-range): the reference moves
//           to the value at that speed; axis RUNNING (wrong-state).
//   trajectory  axes "x" or "x,y" (malformed), known (unknown-axis); spec parses (malformed, the
//           parser's message); a circle needs two axes, the others one (malformed); every axis
//           RUNNING (wrong-state); the whole excursion from the axis's current reference inside
//           its reference limits (out-of-range).
//   command kind known (malformed); axis known or "all" where the kind takes it (unknown-axis);
//           arm/disarm/reset-fault/stop-trajectory take no args (malformed).
//           arm: rejected if any addressed axis is in FAULT (wrong-state: reset-fault first);
//                DISABLED axes are armed, ARMED/RUNNING ones left as they are.
//           disarm: ARMED/RUNNING axes are disarmed; DISABLED/FAULT ones are already safe.
//           reset-fault: FAULT axes go to DISABLED; others are left as they are.
//           stop-trajectory: any state.
//           tune AXIS "k=v ...": keys of the axis's design method (bad-tune), values numbers
//                (malformed / not-finite), the design rule and the discretization at the loop
//                rate must accept them (bad-tune, the design library's message); the new
//                coefficients are swapped in bumplessly by the RT thread.
//           select-controller AXIS "YAML": a whole controller, any method, as the mapping of a
//                config's axes[].controller (the config reader's checks and messages: bad-tune,
//                naming the key, the value and what is allowed); designed, discretized,
//                swapped in like a tune. Later tunes take the new method's keys.
//           set-limits AXIS "reference=MIN,MAX slew=V": grammar (malformed), MIN < MAX, V > 0
//                (out-of-range), and inside the configured limits (the config is the envelope a
//                lab cannot widen over DDS: out-of-range).
//           start-excitation AXIS "SPEC [point=plant-input|reference|open-loop]": SPEC the
//                excitation grammar (excitation_spec.hpp; malformed, the parser's message),
//                designed here at the loop rate (off the RT thread: a heavy kind); axis RUNNING
//                and no run engaged or still in the ring (wrong-state); open-loop only with
//                finite output limits (out-of-range); the peak of d from where the axis is now
//                (output at the plant input and open loop, reference at the reference) inside
//                the output limits, resp. the reference limits (out-of-range). The plan (its
//                table) is kept here, unchanged, until the loop has taken the start and no
//                longer has the run engaged (AxisRecord::excitation_starts, excitation_engaged);
//                only then may the next start replace it. The reply names the run (kind,
//                samples, seconds, lines and band).
//           stop-excitation AXIS: no args; fades the run out (bumpless); any state.
//           start-learning AXIS "SPEC [iterations=N] [cutoff-hz=F] [gain=A] [keep=1]
//                [model=...] [with=AXIS2 [model2=...]]" (a heavy kind: the worker): args
//                parse_learning_args() (malformed / out-of-range, naming the key); axis RUNNING
//                (wrong-state); SPEC a periodic trajectory (malformed; a circle needs with=AXIS2,
//                another axis, RUNNING too, that runs its y; with= is refused for one-axis
//                scans) whose excursion on each axis stays inside that axis's reference limits
//                (out-of-range);
//                a cut-off configured or given (malformed); the law converges on the gate's
//                plant (unstable: "rho ... at F Hz"); not learning already, iterations=0 only
//                with a kept table (wrong-state), each of it per axis for a circle. Then the
//                Learner (learner.hpp) starts the trajectory with its first table(s) and learns.
//           stop-learning AXIS: no args; any state: the kept table plays on.
//   ring    full for push_timeout: busy. After stop(): stopping.
//   lease   (README "One operator at a time") while a client holds the control lease, every
//           setpoint, trajectory and command of another client is refused (leased: "controlled
//           by C on host H since T"), except disarm: anyone may make the hardware safe.
//           reset-fault needs the lease even when nobody holds it. acquire-lease "host=H
//           [reason=TEXT]": granted when free, renewed when the caller holds it; held by
//           another: refused, or with force (--steal) taken over, reason required and logged.
//           renew-lease, release-lease: the holder only. A lease not renewed for
//           kLeaseDuration expires: logged, nothing in the loop changes.
//   bounds  strings a message repeats are sanitize()d and cut (protocol.hpp).
// The state checks use the loop's latest state; the RT thread checks again when it applies a
// command (a race of one cycle is counted there as commands_ignored).

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/controller_info.hpp"
#include "nanoloop/daemon/controller_spec.hpp"
#include "nanoloop/daemon/dds/command_producer.hpp"
#include "nanoloop/daemon/dds/learner.hpp"
#include "nanoloop/daemon/dds/protocol.hpp"
#include "nanoloop/daemon/excitation_spec.hpp"
#include "nanoloop/daemon/loop_core.hpp"

namespace nanoloop::daemon::dds {

/// start-excitation: the run's fade-out (at its end, or on stop-excitation) lasts this long, as
/// `nanoloop identify --config` offline.
inline constexpr double kExcitationFadeS = 0.01;

struct Outcome {
  ReplyCode code = ReplyCode::kOk;
  std::string message;
  [[nodiscard]] bool ok() const noexcept { return code == ReplyCode::kOk; }
};

/// A tune or select-controller admitted on the reader thread (daemon, kind, axis and lease
/// checked) and to be designed on the worker (run_deferred()).
struct DeferredCommand {
  std::string client;
  std::uint64_t request_id = 0;
  nanoloop_msg_CommandKind kind = nanoloop_msg_TUNE;
  std::size_t axis = 0;
  std::string args;
  bool force = false;
  /// A trajectory on an axis with `feedforward: {kind: inversion}` (its table is designed on the
  /// worker, inversion_feedforward.cpp): args is the spec, axes the axes as given.
  bool move = false;
  std::string axes;
};

/// The holder of the control lease.
struct LeaseHolder {
  std::string client;
  std::string host;
  std::chrono::system_clock::time_point since;  ///< when it was acquired (wall clock, for people)
  std::chrono::steady_clock::time_point expires;
};

class RequestHandler {
 public:
  using LatestFn = std::function<CycleRecord()>;
  using SteadyClock = std::chrono::steady_clock;

  /// latest: the loop's newest state (RtLoop::latest). producer: the way into the command ring.
  RequestHandler(const Config& config, LatestFn latest, CommandProducer& producer,
                 std::chrono::milliseconds push_timeout = std::chrono::milliseconds(100));

  [[nodiscard]] std::optional<Outcome> on_setpoint(const nanoloop_msg_Setpoint& s);
  [[nodiscard]] std::optional<Outcome> on_trajectory(const nanoloop_msg_Trajectory& t);
  /// The same, but a move that gets a model-inversion feedforward table (README
  /// "Model-inversion feedforward") passes the reader-side checks here and is deferred like a
  /// tune: *deferred set, nullopt returned; run_deferred() designs the table and starts the move.
  [[nodiscard]] std::optional<Outcome> on_trajectory(const nanoloop_msg_Trajectory& t,
                                                     std::optional<DeferredCommand>* deferred);
  [[nodiscard]] std::optional<Outcome> on_command(const nanoloop_msg_Command& c);
  /// The same, but a tune or select-controller that passes the reader-side checks is not
  /// designed here: it is copied into *deferred and nullopt returned with *deferred set (the
  /// caller runs it with run_deferred(), on another thread). Other kinds as on_command().
  [[nodiscard]] std::optional<Outcome> on_command(const nanoloop_msg_Command& c,
                                                  std::optional<DeferredCommand>* deferred);
  /// Designs, judges and swaps in a deferred command (any one thread at a time).
  [[nodiscard]] Outcome run_deferred(const DeferredCommand& d);
  /// A request refused before it was judged (the worker's queue full): counted as rejected.
  [[nodiscard]] Outcome refuse(ReplyCode code, std::string message);
  /// Tune and select-controller: the heavy kinds (YAML, design, discretization, the gate).
  /// And start-excitation (a multisine's design is an inverse FFT, its crest-factor search more).
  [[nodiscard]] static bool heavy(nanoloop_msg_CommandKind kind) noexcept {
    return kind == nanoloop_msg_TUNE || kind == nanoloop_msg_SELECT_CONTROLLER ||
           kind == nanoloop_msg_START_EXCITATION || kind == nanoloop_msg_START_LEARNING;
  }

  // ---- the control lease (thread-safe) ----
  /// Expires a lease not renewed in time (logged through the lease log). Called before every
  /// request and by the bridge every 100 ms.
  void expire_lease();
  [[nodiscard]] std::optional<LeaseHolder> lease() const;
  /// Where lease changes are logged (acquired, stolen with the reason, released, expired).
  void set_lease_log(std::function<void(std::string_view)> log) { lease_log_ = std::move(log); }
  /// Tests: a clock of their own (steady time) and the lease duration.
  void set_clock(std::function<SteadyClock::time_point()> now) { now_ = std::move(now); }

  /// From now on every sample is answered kStopping.
  void stop() noexcept { stopping_.store(true, std::memory_order_relaxed); }

  [[nodiscard]] const std::string& name() const noexcept { return config_.name; }
  // Counters, readable from any thread.
  [[nodiscard]] std::uint64_t rejected() const noexcept {
    return rejected_.load(std::memory_order_relaxed);
  }
  [[nodiscard]] std::uint64_t accepted() const noexcept {
    return accepted_.load(std::memory_order_relaxed);
  }
  [[nodiscard]] std::uint64_t other_daemon() const noexcept {
    return other_daemon_.load(std::memory_order_relaxed);
  }
  /// The axis's limits and controller as changed by set-limits and tune (reader thread only).
  [[nodiscard]] const AxisLimits& limits(std::size_t axis) const { return limits_.at(axis); }
  [[nodiscard]] const ControllerSpec& controller(std::size_t axis) const { return specs_.at(axis); }
  /// The method the axis runs ("pid-alpha", ...): any thread (Status).
  [[nodiscard]] std::string method(std::size_t axis) const;
  /// What the axis runs now (AxisInfo): its spec, design, coefficients, filters and limits as
  /// the last accepted tune, select-controller and set-limits left them. Any thread.
  [[nodiscard]] ControllerInfo info(std::size_t axis) const;
  /// The plan of the axis's latest accepted start-excitation, kept while the loop may point into
  /// it (and until the next start replaces it); nullptr before the first. Tests.
  [[nodiscard]] const ExcitationPlan* excitation_plan(std::size_t axis) const;
  /// Learning feedforward on the daemon (start-learning, stop-learning; Status).
  [[nodiscard]] Learner& learner() noexcept { return *learner_; }
  [[nodiscard]] const Learner& learner() const noexcept { return *learner_; }

 private:
  [[nodiscard]] bool for_me(const char* daemon);
  Outcome judge(const std::function<Outcome()>& f);
  [[nodiscard]] std::size_t axis_index(const std::string& name, const char* what) const;
  [[nodiscard]] std::vector<std::size_t> axes_of(const std::string& name, const char* what) const;
  void push_all(const std::vector<Command>& cs);
  Outcome setpoint(const nanoloop_msg_Setpoint& s);
  Outcome trajectory(const nanoloop_msg_Trajectory& t, std::optional<DeferredCommand>* deferred);
  Outcome move(const std::string& spec_raw, const std::string& axes_raw, const std::string& client,
               std::uint64_t request_id, std::optional<DeferredCommand>* deferred);
  // ---- model-inversion feedforward (inversion_feedforward.cpp) ----
  /// True when the axis's config says kind: inversion and t is a one-axis move or a periodic
  /// trajectory (a circle: its first axis's config decides; the second gets a table when its
  /// own config says kind: inversion too).
  [[nodiscard]] bool inversion_applies(std::size_t axis, const Trajectory& t) const;
  /// Designs the table for cmd's trajectory (the axis's current controller and limits), keeps it
  /// while the loop may use it, attaches it to cmd (one-shot) and pushes cmd; the reply's text.
  std::string push_move_with_inversion(std::size_t axis, Command cmd, const std::string& what);
  /// The same for a periodic trajectory: a table of one period per axis with kind: inversion,
  /// handed to the learner after the trajectory (inversion_feedforward.cpp).
  std::string push_periodic_with_inversion(Command cmd, const std::string& what);
  Outcome command(const nanoloop_msg_Command& c, std::optional<DeferredCommand>* deferred);
  Outcome lease_command(const nanoloop_msg_Command& c);
  /// Throws Rejection kLeased unless client may change things now (module comment).
  void require_lease(const std::string& client, const std::string& what, bool even_if_free);
  void lease_log(const std::string& line) const;
  Outcome tune(std::size_t axis, const std::string& args, std::uint64_t id, bool force);
  Outcome select_controller(std::size_t axis, const std::string& yaml, std::uint64_t id,
                            bool force);
  /// Designs and discretizes spec at the loop rate, judges it with the stability gate (against
  /// the axis's gate plant; force or the spec's allow_low_margin accept low margins), and pushes
  /// the swap; the axis's spec becomes spec. Returns the gate's verdict text; throws Rejection.
  std::string swap_in(std::size_t axis, const ControllerSpec& spec, const std::string& what,
                      std::uint64_t id, bool force);
  Outcome set_limits(std::size_t axis, const std::string& args, std::uint64_t id);
  Outcome start_excitation(std::size_t axis, const std::string& args, std::uint64_t id);
  Outcome stop_excitation(std::size_t axis, const std::string& args, std::uint64_t id);
  Outcome start_learning(std::size_t axis, const std::string& args, std::uint64_t id);
  Outcome stop_learning(std::size_t axis, const std::string& args);

  Config config_;
  LatestFn latest_;
  CommandProducer* producer_;
  std::chrono::milliseconds push_timeout_;
  std::vector<AxisLimits> limits_;
  // Written by the reader thread under specs_mu_, read there without it; method() reads it
  // from the publisher thread (Status) under the lock, a move with inversion feedforward (and
  // its limits_) from the worker. Never the RT thread's.
  std::vector<ControllerSpec> specs_;
  // The design, coefficients and filters of specs_ (info()); with specs_ under specs_mu_, and so
  // are the writes of limits_.
  struct Running {
    DesignedController designed;
    controllers::RuntimeCoefficients coefficients;
    std::vector<controllers::FilterSection> filters;
  };
  std::vector<Running> running_;
  mutable std::mutex specs_mu_;
  std::atomic<bool> stopping_{false};
  std::atomic<std::uint64_t> rejected_{0};
  std::atomic<std::uint64_t> accepted_{0};
  std::atomic<std::uint64_t> other_daemon_{0};
  mutable std::mutex lease_mu_;
  std::optional<LeaseHolder> lease_;
  std::function<SteadyClock::time_point()> now_ = [] { return SteadyClock::now(); };
  std::function<void(std::string_view)> lease_log_;
  // start-excitation: per axis the plan the loop may point into, and the starts pushed for the
  // axis (compared with AxisRecord::excitation_starts). The worker and the reader thread.
  struct ExcitationRun {
    std::unique_ptr<ExcitationPlan> plan;
    std::uint64_t pushed = 0;
  };
  std::vector<ExcitationRun> excitations_;
  mutable std::mutex excitation_mu_;
  std::unique_ptr<Learner> learner_;
};

}  // namespace nanoloop::daemon::dds
