#pragma once
// The `nanoloop` client's side of the DDS protocol (nanoloop/daemon/dds/dds.hpp has the topics
// and QoS): one Session per command run, talking to one daemon by name.
//
// A request (Command or Trajectory) is volatile and reliable: written before the daemon's reader
// is matched, it is lost. So a request first waits for the daemon's Status (transient-local:
// it arrives as soon as the daemon is discovered, and names the daemon's participant), then
// until the request writer is matched with a reader *of that participant* and the Reply reader
// with a writer of it (on a shared domain another daemon's match proves nothing), then writes,
// then waits for the Reply carrying this process's client id and the request id. All of it
// within one timeout (--timeout, 2 s by default), after which the message says which daemon and
// domain did not answer and what was seen instead.
//
// The control lease (README "One operator at a time"): the first request that changes anything
// (every one but disarm) is preceded by an acquire-lease (host=this host; with --steal, force
// and the reason), written just before it, without waiting for its reply; a thread renews the
// lease every 500 ms while the session lives, and the destructor releases it. A refused acquire
// shows as the request's own refusal ("controlled by C on host H since T").
//
// A Setpoint is a request too: it carries this client's id and a request id, and the daemon
// answers it on Reply (a program streaming set-points leaves the client id empty and gets none).
//
// Exit codes of every client command (README "The client"):
//   0 accepted / done, 1 rejected by the daemon (its message printed), 2 usage or local error,
//   3 no reply (daemon not seen or silent within --timeout), 4 done but incomplete (telemetry
//   lost or cut short, a state not reached).

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "nanoloop/daemon/client/telemetry.hpp"
#include "nanoloop/daemon/dds/dds.hpp"

namespace nanoloop::daemon::client {

using Clock = std::chrono::steady_clock;

enum ExitCode : int {
  kExitOk = 0,
  kExitRejected = 1,
  kExitUsage = 2,
  kExitNoReply = 3,
  kExitIncomplete = 4,
};

/// What a client command reports to the person: the message, and the exit code it ends with.
class ClientError : public std::runtime_error {
 public:
  ClientError(int exit_code, const std::string& message)
      : std::runtime_error(message), exit_code_(exit_code) {}
  [[nodiscard]] int exit_code() const noexcept { return exit_code_; }

 private:
  int exit_code_;
};

/// Where to talk: --daemon, --domain, --timeout, and the Cyclone config (CYCLONEDDS_URI).
struct Endpoint {
  std::string daemon;  ///< empty: the one daemon seen on the domain
  std::uint32_t domain = 0;
  double timeout_s = 2.0;
  std::string config_uri;  ///< empty: $CYCLONEDDS_URI, else Cyclone's defaults
  /// The session takes telemetry (move, record, scope): ask for a large socket receive buffer
  /// (kTelemetryReceiveBuffer) under the user's config.
  bool telemetry = false;
  /// --steal REASON: take the control lease over from the client that holds it (logged by the
  /// daemon with the reason). Empty: a lease held by another client refuses this one's commands.
  std::string steal_reason{};
  /// DDS Security: an identity directory of `nanoloop security add` (--security DIR or
  /// $NANOLOOP_SECURITY); empty: none. Its files are checked before the domain is joined.
  std::string security_dir = {};
};

/// Best-effort telemetry at 50 kHz is about 4 MB/s; Cyclone's default socket receive buffer
/// (1 MiB) holds 250 ms of it, and a receive thread kept off the CPU that long by a loaded
/// machine loses whole batches (measured: 2 runs in 4 lost 0.6-1.3 s worth on a loaded 2-CPU VM,
/// none with this). `max` asks for up to 8 MiB, as much as net.core.rmem_max allows, and is no
/// error when less is granted; a SocketReceiveBufferSize in $CYCLONEDDS_URI comes later and wins.
inline constexpr const char* kTelemetryReceiveBuffer =
    R"(<CycloneDDS><Domain Id="any"><Internal><SocketReceiveBufferSize max="8MiB"/></Internal></Domain></CycloneDDS>)";

struct LatencyNs {
  std::uint64_t min = 0, p50 = 0, p99 = 0, p999 = 0, max = 0;
};

/// One bin of a Status histogram: [lo_ns, lo_ns + width_ns) held count records (width_ns 0:
/// the open overflow bin).
struct HistogramBinNs {
  std::uint64_t lo_ns = 0, width_ns = 0, count = 0;
};
struct HistogramNs {
  std::uint64_t count = 0;  ///< sum of the bins' counts
  std::vector<HistogramBinNs> bins;
};

struct AxisStatus {
  std::string name;
  nanoloop_msg_AxisState state = nanoloop_msg_DISABLED;
  std::string fault;
  std::string controller;  ///< the method the axis runs
  double reference = 0.0;
  double measurement = 0.0;
  double output = 0.0;
  std::string sensor, sensor_unit;      ///< its channels and their SI units ("fsm.x.angle", "rad")
  std::string actuator, actuator_unit;  ///< ("fsm.x.current", "A")
  /// Learning feedforward (AxisStatus.learning*: README "Learning feedforward").
  struct Learning {
    std::string state = "off";  ///< off, learning, converged, stopped
    std::string detail, spec;
    double freq_hz = 0.0;
    int period_samples = 0;
    double cutoff_hz = 0.0, gain = 0.0, rho = 0.0, worst_hz = 0.0;
    int iteration = -1;  ///< the iteration measured last (-1: none yet)
    double rms_error = 0.0;
    int kept_iteration = 0;
    bool from_kept = false;
    struct Iteration {
      int iteration = 0;
      double rms_error = 0.0, max_error = 0.0, feedforward_peak = 0.0;
      std::size_t clipped = 0;
    };
    std::vector<Iteration> iterations;
    std::vector<double> error_start, error_kept;  ///< decimated to <= 1024 samples
  } learning{};
};

/// The newest Status of one daemon, and what the client knows about its liveness.
struct DaemonStatus {
  std::string name;
  double rate_hz = 0.0;
  bool realtime = false;
  std::vector<AxisStatus> axes;
  std::uint64_t cycles = 0, overruns = 0, trips = 0, commands_rejected = 0, telemetry_dropped = 0;
  LatencyNs wake_latency, exec_time;
  HistogramNs wake_latency_histogram, exec_time_histogram;  ///< bins behind the percentiles
  std::uint32_t telemetry_decimated_every = 0;  ///< D of nanoloop/telemetry_decimated, 0: none

  Clock::time_point received{};  ///< when the newest sample arrived here
  std::uint64_t samples = 0;     ///< Status samples received from it
  dds_instance_handle_t instance = 0;
  dds_guid_t participant{};  ///< the daemon's DDS participant
  bool have_participant = false;
  bool deadline_missed = false;  ///< the reader's Status deadline expired since the newest sample
  bool writer_gone = false;      ///< its Status writer left (an orderly stop, or lease expiry)

  /// No Status within the deadline (or its writer gone): the daemon is dead, stuck or stopped.
  [[nodiscard]] bool lost(Clock::time_point now) const noexcept;
  [[nodiscard]] const AxisStatus* find_axis(const std::string& axis) const noexcept;
};

struct Reply {
  std::uint64_t request_id = 0;
  std::int32_t code = 0;
  std::string message;
};

class Session {
 public:
  /// Joins the domain and creates the request writers and the Reply and Status readers, so
  /// discovery runs while the command prepares. Throws ClientError kExitUsage on a DDS setup
  /// error (bad domain id, unreadable CYCLONEDDS_URI file).
  explicit Session(Endpoint endpoint);
  ~Session();
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;

  [[nodiscard]] const Endpoint& endpoint() const noexcept { return endpoint_; }
  [[nodiscard]] const std::string& client_id() const noexcept { return client_id_; }
  [[nodiscard]] const dds::Participant& participant() const noexcept { return participant_; }
  /// --timeout from now.
  [[nodiscard]] Clock::time_point deadline() const;

  // --- Status ----------------------------------------------------------------------------------
  /// Takes every new Status sample and liveness change (non-blocking).
  void poll_status();
  /// Waits up to `until` for new Status samples (returns early when one arrives).
  void wait_status(Clock::time_point until);
  [[nodiscard]] const std::map<std::string, DaemonStatus>& daemons() const noexcept {
    return daemons_;
  }
  [[nodiscard]] std::vector<std::string> daemon_names() const;

  /// The daemon this session talks to: --daemon, or, when that is empty, the only daemon seen on
  /// the domain (ClientError kExitUsage if several are). Waits for its Status until `until`;
  /// ClientError kExitNoReply with no_reply_message() if it does not come.
  const DaemonStatus& wait_for_daemon(Clock::time_point until);
  /// Waits until at least one daemon is seen, and a moment longer for the others (all of them
  /// on one host are discovered together); ClientError kExitNoReply if none is by `until`.
  void discover(Clock::time_point until);
  /// The name resolved by wait_for_daemon() (or --daemon).
  [[nodiscard]] const std::string& daemon() const noexcept { return daemon_; }

  /// "no reply from daemon 'X' on domain N within 2 s — is nanoloopd running? (status shows the
  /// daemons it can see)", plus what was seen.
  [[nodiscard]] std::string no_reply_message(const std::string& detail = {}) const;

  // --- requests ----------------------------------------------------------------------------------
  /// Sends a Command and waits for its Reply (the whole within --timeout from now). A rejection
  /// is a Reply with code != 0, not an exception; no reply is ClientError kExitNoReply.
  /// force: accept margins below the daemon's stability-gate floors (tune, select).
  [[nodiscard]] Reply command(nanoloop_msg_CommandKind kind, const std::string& axis,
                              const std::string& args = {}, bool force = false);
  [[nodiscard]] Reply trajectory(const std::string& axes, const std::string& spec);

  /// Sends a Setpoint and waits for its Reply, as command().
  /// velocity > 0: the reference moves to value at that speed (else at the slew limit).
  [[nodiscard]] Reply setpoint(const std::string& axis, double value,
                               std::optional<double> velocity = std::nullopt);
  /// When the last request was written (just before dds_write): the start of a latency.
  [[nodiscard]] Clock::time_point last_sent() const noexcept { return last_sent_; }

 private:
  template <class T>
  Reply request(const dds::Writer<T>& writer, T& sample, bool lease = true);
  /// Writes an acquire-lease (with --steal's reason and force); returns its request id.
  std::uint64_t send_acquire();
  void renew_main();
  /// The request writers, in the partition of the resolved daemon (dds::request_partition),
  /// made on the first request; an identity whose permissions grant no publish of them gets
  /// ClientError kExitRejected naming its permissions file.
  void ensure_writers();
  std::string writers_daemon_;
  void wait_matched(dds_entity_t endpoint, bool writer, const char* what, Clock::time_point until);
  [[nodiscard]] std::uint64_t next_request_id() noexcept { return ++last_request_id_; }

  Endpoint endpoint_;
  std::string client_id_;
  std::string daemon_;
  dds::Participant participant_;
  dds::Writer<nanoloop_msg_Command> command_writer_;
  dds::Writer<nanoloop_msg_Trajectory> trajectory_writer_;
  dds::Writer<nanoloop_msg_Setpoint> setpoint_writer_;
  dds::Reader<nanoloop_msg_Reply> reply_reader_;
  dds::Reader<nanoloop_msg_Status> status_reader_;
  std::unique_ptr<dds::Waitset> reply_waitset_;
  std::unique_ptr<dds::Waitset> status_waitset_;
  std::map<std::string, DaemonStatus> daemons_;
  std::atomic<std::uint64_t> last_request_id_{0};
  bool lease_held_ = false;
  std::mutex write_mu_;  // the command writer: the command and the renewing thread
  std::mutex renew_mu_;
  std::condition_variable renew_cv_;
  bool renew_quit_ = false;
  std::thread renew_;
  Clock::time_point last_sent_{};
};

/// A Telemetry reader that matches the daemon's writer (same reliability and durability) with a
/// deeper history, `depth` batches, so a consumer that falls behind for a moment loses nothing.
/// Throws dds::DdsError.
[[nodiscard]] dds::Reader<nanoloop_msg_Telemetry> deep_telemetry_reader(const dds::Participant& p,
                                                                        std::int32_t depth);

/// Takes one daemon's Telemetry on its own thread (from construction to destruction) so that a
/// slow consumer (writing a CSV, drawing) cannot make the best-effort reader drop batches; the
/// reader's history is deep (kClientTelemetryDepth batches) for the same reason.
class TelemetryRecorder {
 public:
  static constexpr std::int32_t kClientTelemetryDepth = 1024;

  TelemetryRecorder(const Session& session, std::string daemon);
  ~TelemetryRecorder();
  TelemetryRecorder(const TelemetryRecorder&) = delete;
  TelemetryRecorder& operator=(const TelemetryRecorder&) = delete;

  /// The samples that arrived since the previous drain(), in arrival order.
  [[nodiscard]] TelemetryRecord drain();
  /// Waits until at least one sample arrived (true) or `until` passed (false); drains nothing.
  [[nodiscard]] bool wait_first(Clock::time_point until) const;
  /// Loss over everything received since construction.
  [[nodiscard]] SequenceTracker sequence() const;
  [[nodiscard]] std::uint64_t batches() const;
  /// The longest wall-clock time between two batches since the first (a stalled publisher, a
  /// starved receive thread).
  [[nodiscard]] double max_batch_interval_s() const;
  /// Batches whose axis layout differed from the first (ignored).
  [[nodiscard]] std::uint64_t mismatched_batches() const;
  void stop();

 private:
  void run();

  std::string daemon_;
  dds::Reader<nanoloop_msg_Telemetry> reader_;
  std::unique_ptr<dds::Waitset> waitset_;
  std::atomic<bool> quit_{false};
  mutable std::mutex mu_;
  TelemetryRecord pending_;
  std::vector<std::string> axis_names_;
  SequenceTracker sequence_;
  std::uint64_t batches_ = 0;
  Clock::time_point last_batch_{};
  Clock::duration max_batch_interval_{};
  std::uint64_t mismatched_ = 0;
  std::thread thread_;
};

}  // namespace nanoloop::daemon::client
