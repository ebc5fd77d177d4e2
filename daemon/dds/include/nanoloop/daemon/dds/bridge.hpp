#pragma once
// nanoloopd's DDS bridge (README "Design": outside the RT thread). Two threads:
//
//   reader     a waitset on the setpoint, trajectory and command readers; every sample goes
//              through the RequestHandler (validation, then the command ring through the shared
//              CommandProducer); every Trajectory and Command addressed to this daemon, and
//              every Setpoint that names its client, gets one Reply (request_id, code,
//              message). Every rejection is counted (Status.commands_rejected); rejected
//              setpoints are also logged (at most once a second: a streaming program asks no
//              reply). Every judged Trajectory and Command goes to options.on_request (the
//              daemon logs the accepted ones with the client that asked).
//   publisher  drains the RT loop's telemetry ring (the loop's one consumer): every record goes
//              to the sink (nanoloopd's --run move recorder), every decimation-th into a
//              Telemetry batch; a batch is written when full or 50 ms old. Sample.seq =
//              cycle / decimation (the cycle number at full rate): consecutive, so a gap is a
//              lost sample, whether lost in the ring or on the wire. Status every status_period.
//              Also, for viewers, every D-th of those samples with the min/max envelope of the
//              D it stands for into a TelemetryDecimated batch, written when full or
//              decimated_max_age old (a few ms: a viewer's latency), so a viewer reads 1/D of the
//              bytes and still sees every spike. The full-rate batches do not change for it.
//
//   AxisInfo   what each axis runs (axis_info.hpp): written for every axis by start(), and for
//              an axis after each accepted tune / select-controller (worker) and set-limits
//              (reader), each time with the axis's revision + 1.
//
//   learner    learning feedforward (learner.hpp): the publisher hands it every record, it
//              hands the loop its tables through the command ring; its state is in Status.
//   worker     tune and select-controller (YAML, design, discretization, the stability gate):
//              the reader admits them (daemon, axis, lease) and queues them here, at most
//              worker_queue waiting; a full queue is answered at once (busy, "N tune/select
//              requests are waiting"). So the reader, and with it disarm, stop-trajectory and
//              the lease, never waits for a design however many are sent.
//
// The RT thread makes no DDS call; these threads never touch the loop except through its
// lock-free rings and latest()/stats().

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>

#include "nanoloop/daemon/dds/command_producer.hpp"
#include "nanoloop/daemon/dds/dds.hpp"
#include "nanoloop/daemon/dds/request_handler.hpp"
#include "nanoloop/daemon/rt_loop.hpp"

namespace nanoloop::daemon::dds {

/// A request the reader judged: every Trajectory and Command addressed to this daemon (not the
/// Setpoints: a stream), who asked and the answer. For the daemon's log and its record of moves.
struct JudgedRequest {
  std::string kind;  ///< "trajectory", or the command's name: "arm", "tune", "set-limits", ...
  std::string client;
  std::uint64_t request_id = 0;
  std::string axes;  ///< as sent: an axis, "x,y", "all"
  std::string args;  ///< the trajectory's spec, the command's args
  Outcome outcome;
};

struct BridgeOptions {
  dds_domainid_t domain = 0;
  std::string config_uri;        ///< as make_participant(): "" for $CYCLONEDDS_URI
  int telemetry_decimation = 1;  ///< publish every Nth cycle (1: full rate)
  int telemetry_batch = 0;       ///< samples per Telemetry message; 0: about 10 ms of samples
  std::chrono::milliseconds status_period = kStatusPeriod;
  std::chrono::milliseconds batch_max_age{50};  ///< a partial batch older than this is written
  /// nanoloop/telemetry_decimated: every D-th published sample and the envelope of the D it
  /// stands for. -1: D for about kDecimatedSamplesPerS; 0: not published.
  int decimated_every = -1;
  std::chrono::milliseconds decimated_max_age{4};  ///< a decimated batch at most this old
  /// SCHED_FIFO priority of the reader and publisher threads, below the RT loop's: they must not
  /// be starved by ordinary load (a compile, a browser) or the telemetry ring overflows, and must
  /// never preempt the loop. 0: normal scheduling. Refused (no privilege): normal scheduling,
  /// reported through warn.
  int thread_priority = 0;
  /// Warnings (rejected setpoints, failed writes); nothing is logged when empty.
  std::function<void(std::string_view)> warn;
  /// Called on the reader thread after each judged Trajectory and Command (after its Reply);
  /// on the worker thread for tune and select-controller.
  std::function<void(const JudgedRequest&)> on_request;
  /// Tune/select requests waiting for the worker; one more is refused (busy).
  std::size_t worker_queue = 4;
  /// Lease changes (acquired, stolen and why, released, expired): the daemon logs them all.
  std::function<void(std::string_view)> lease_log;
  /// Learning feedforward: where learned tables are kept (README "Learning feedforward");
  /// empty: in memory only. Lines worth logging (a table kept, one that could not be) go to warn.
  std::string feedforward_dir;
  /// Tests: called on the worker thread before each tune/select is designed.
  std::function<void()> before_deferred;
};

/// Samples per Telemetry message for options.telemetry_batch == 0: 10 ms at the published rate.
[[nodiscard]] int default_telemetry_batch(double rate_hz, int decimation) noexcept;

/// The decimated topic's default rate: what a browser's plot can use (about 2 per pixel of a
/// 1000-pixel 0.5 s time base), the gateway's default for a viewer.
inline constexpr double kDecimatedSamplesPerS = 2000.0;
/// D for options.decimated_every == -1: ceil(published rate / kDecimatedSamplesPerS), >= 1.
[[nodiscard]] int default_decimated_every(double rate_hz, int decimation) noexcept;

class Bridge {
 public:
  using RecordSink = std::function<void(const CycleRecord&)>;

  /// Creates the participant, readers and writers (throws DdsError). No thread runs yet.
  /// config: the one the loop was made from (rt_setup(config)); the request handler judges
  /// against it (axis names, limits, controller specs, the stability gate's plants).
  Bridge(const Config& config, RtLoop& loop, CommandProducer& producer, BridgeOptions options,
         RecordSink sink = {});
  ~Bridge();
  Bridge(const Bridge&) = delete;
  Bridge& operator=(const Bridge&) = delete;

  void start();
  /// Answer every further request with "stopping" (shutdown has begun; the threads still run).
  void stop_accepting() noexcept { handler_.stop(); }
  /// Joins both threads; the publisher first drains the ring and writes a last batch and Status.
  void stop();

  [[nodiscard]] const RequestHandler& handler() const noexcept { return handler_; }
  [[nodiscard]] RequestHandler& handler() noexcept { return handler_; }
  [[nodiscard]] int batch_size() const noexcept { return batch_; }
  /// D of nanoloop/telemetry_decimated, 0 when it is not published.
  [[nodiscard]] int decimated_every() const noexcept { return decimated_every_; }
  [[nodiscard]] const Participant& participant() const noexcept { return participant_; }

  struct Counters {
    std::uint64_t telemetry_messages = 0;
    std::uint64_t telemetry_samples = 0;
    std::uint64_t decimated_messages = 0;
    std::uint64_t decimated_samples = 0;
    std::uint64_t status_messages = 0;
    std::uint64_t info_messages = 0;  ///< AxisInfo samples written
    std::uint64_t replies = 0;
    std::uint64_t write_errors = 0;
    double publisher_cpu_s = 0.0;          ///< CPU time of the publisher thread so far
    double reader_cpu_s = 0.0;             ///< CPU time of the reader thread so far
    std::uint64_t clients_remembered = 0;  ///< Reply instances registered (<= 64)
    std::uint64_t clients_evicted = 0;     ///< ... unregistered to keep that bound
  };
  [[nodiscard]] Counters counters() const noexcept;

 private:
  struct Telemetry;
  struct Decimated;
  void reader_main();
  void publisher_main();
  void publish_status();
  /// Writes the axis's AxisInfo (revision + 1); a failure is counted and warned, never thrown.
  void publish_info(std::size_t axis);
  void reply(const char* client, std::uint64_t request_id, const Outcome& o);
  void warn(std::string_view what) const;
  void judged(const JudgedRequest& r) const;
  void worker_main();
  /// Queues a request for the design worker; false (nothing queued) when worker_queue wait already.
  bool to_worker(DeferredCommand&& d);
  void remember_client(const std::string& client);
  [[nodiscard]] std::uint64_t clients_remembered() const;

  RtLoop* loop_;
  Config config_;
  BridgeOptions options_;
  RecordSink sink_;
  RequestHandler handler_;
  int batch_ = 1;
  Participant participant_;
  Reader<nanoloop_msg_Setpoint> setpoints_;
  Reader<nanoloop_msg_Trajectory> trajectories_;
  Reader<nanoloop_msg_Command> commands_;
  Writer<nanoloop_msg_Reply> replies_;
  Writer<nanoloop_msg_Telemetry> telemetry_writer_;
  Writer<nanoloop_msg_Status> status_writer_;
  Writer<nanoloop_msg_AxisInfo> info_writer_;
  std::mutex info_mu_;                   // the reader and the worker publish
  std::vector<std::uint64_t> revision_;  // per axis, under info_mu_
  std::unique_ptr<Waitset> waitset_;
  std::unique_ptr<Telemetry> telemetry_;
  int decimated_every_ = 0;
  Writer<nanoloop_msg_TelemetryDecimated> decimated_writer_;
  std::unique_ptr<Decimated> decimated_;
  std::unique_ptr<rt::HistogramSnapshot> wake_snapshot_, exec_snapshot_;  // 26 KiB each
  std::thread reader_;
  std::thread publisher_;
  std::thread worker_;
  std::mutex work_mu_;
  std::condition_variable work_cv_;
  std::deque<DeferredCommand> work_;  // at most options_.worker_queue
  mutable std::mutex judged_mu_;
  mutable std::mutex clients_mu_;
  std::deque<std::string> clients_;  // Reply instances registered, oldest first
  std::atomic<std::uint64_t> clients_evicted_{0};
  std::atomic<bool> quit_{false};
  std::atomic<std::uint64_t> telemetry_messages_{0}, telemetry_samples_{0}, status_messages_{0},
      replies_sent_{0}, write_errors_{0}, info_messages_{0};
  std::atomic<std::uint64_t> decimated_messages_{0}, decimated_samples_{0};
  std::atomic<std::int64_t> publisher_cpu_ns_{0}, reader_cpu_ns_{0};
};

}  // namespace nanoloop::daemon::dds
