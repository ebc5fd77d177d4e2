#pragma once
// nanoloop on DDS: topic names, QoS, and a small RAII layer over the Cyclone DDS C API, shared by
// nanoloopd (the bridge) and the `nanoloop` client. The types are daemon/dds/idl/nanoloop.idl,
// compiled by idlc into "nanoloop.h" (nanoloop_msg_Setpoint, ..., nanoloop_msg_Setpoint_desc).
//
// Topics and QoS (daemon/dds/README.md "Topics"; every topic is keyed by the daemon's name):
//
//   topic                type        QosKind     reliability  history          durability
//   nanoloop/setpoint    Setpoint    kSetpoint   reliable     keep-last 1/key  volatile
//   nanoloop/trajectory  Trajectory  kRequest    reliable     keep-all         volatile
//   nanoloop/command     Command     kRequest    reliable     keep-all         volatile
//   nanoloop/reply       Reply       kReply      reliable     keep-all         volatile
//   nanoloop/telemetry   Telemetry   kTelemetry  best-effort  keep-last 64     volatile
//   nanoloop/telemetry_decimated  TelemetryDecimated  kTelemetry (as Telemetry)
//   nanoloop/status      Status      kStatus     reliable     keep-last 1/key  transient-local
//   nanoloop/axis_info   AxisInfo    kInfo       reliable     keep-last 1/key  transient-local
// Keys: Setpoint and AxisInfo (daemon, axis), Reply (daemon, client), the others daemon. Status:
// deadline 500 ms, written every 100 ms. Request and reply writers: no write batching. Reliable
// writes block at most 100 ms.
//
// Readers and writers of a topic use the same QoS (make_qos(kind)), so they always match.
// Request/Reply are volatile: a command written before the daemon's reader is matched is lost, so
// a client waits for the match first (wait_for_readers()). Status is transient-local: a client that
// starts late still gets each daemon's last status at once; the daemon writes it every 100 ms, and
// a reader whose 500 ms deadline passes without a new sample (requested_deadline_missed) knows the
// daemon is dead or stuck.
//
// Write batching: Cyclone 0.10 has no per-writer batching QoS; batching is the process-wide
// Internal/WriteBatch setting, off by default and off in config/cyclonedds-loopback.xml. Writers of
// kRequest/kReply flush after every write anyway (Writer::write()), so a user config that turns
// batching on does not delay commands.
//
// Configuration (which network, discovery): make_participant(domain, config_uri). config_uri as in
// CYCLONEDDS_URI: "file:///path.xml", a plain path, or inline XML ("<CycloneDDS>..."); empty: the
// CYCLONEDDS_URI environment variable, as every Cyclone program does; neither: Cyclone's defaults.
// Tests and the demo use file://<repo>/config/cyclonedds-loopback.xml (loopback only) and a domain
// id of their own.
//
// Errors are DdsError (a std::runtime_error naming the call, the entity and Cyclone's return code).
// Nothing here may be called from the RT thread.

#include <dds/dds.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "nanoloop.h"

namespace nanoloop::daemon::dds {

// ---- topic names ------------------------------------------------------------------------------
namespace topic {
inline constexpr const char* kSetpoint = "nanoloop/setpoint";
inline constexpr const char* kTrajectory = "nanoloop/trajectory";
inline constexpr const char* kCommand = "nanoloop/command";
inline constexpr const char* kReply = "nanoloop/reply";
inline constexpr const char* kTelemetry = "nanoloop/telemetry";
inline constexpr const char* kTelemetryDecimated = "nanoloop/telemetry_decimated";
inline constexpr const char* kStatus = "nanoloop/status";
inline constexpr const char* kAxisInfo = "nanoloop/axis_info";
}  // namespace topic

// ---- QoS --------------------------------------------------------------------------------------
/// kInfo: as kStatus without the deadline (AxisInfo is written when it changes, not periodically).
enum class QosKind { kSetpoint, kRequest, kReply, kTelemetry, kStatus, kInfo };

inline constexpr std::chrono::milliseconds kStatusPeriod{
    100};  ///< the daemon writes Status this often
inline constexpr std::chrono::milliseconds kStatusDeadline{
    500};                                            ///< offered and requested deadline
inline constexpr std::int32_t kTelemetryDepth = 64;  ///< batches (~640 ms at the default size)
inline constexpr std::chrono::milliseconds kMaxBlocking{100};  ///< reliable write blocking time

struct QosDeleter {
  void operator()(dds_qos_t* q) const noexcept { dds_delete_qos(q); }
};
using Qos = std::unique_ptr<dds_qos_t, QosDeleter>;

/// The QoS of a topic kind (table above), for both its readers and its writers.
[[nodiscard]] Qos make_qos(QosKind kind);

/// Every reader's resource limits (samples, instances, samples per instance), added to
/// make_qos(kind) by create_reader: what a peer flooding samples or unique keys can make a
/// reader hold. A reliable sample beyond them is not acknowledged (its writer waits, then
/// retries); a new key beyond max_instances is dropped.
struct ReaderLimits {
  std::int32_t max_samples, max_instances, max_samples_per_instance;
};
[[nodiscard]] ReaderLimits reader_limits(QosKind kind) noexcept;
/// Clients whose Reply instance the daemon keeps registered; the oldest is unregistered
/// (readers forget it) when one more asks.
inline constexpr std::size_t kMaxRememberedClients = 64;
[[nodiscard]] const char* to_string(QosKind kind) noexcept;

// ---- errors -----------------------------------------------------------------------------------
class DdsError : public std::runtime_error {
 public:
  DdsError(const std::string& what, dds_return_t code);
  [[nodiscard]] dds_return_t code() const noexcept { return code_; }

 private:
  dds_return_t code_;
};

/// Returns r when it is a valid handle / non-negative; throws DdsError("what: <retcode name>").
dds_return_t check(dds_return_t r, const std::string& what);

// ---- entities ---------------------------------------------------------------------------------
/// Owns one Cyclone entity; dds_delete() on destruction (which also deletes its children).
class Entity {
 public:
  Entity() = default;
  explicit Entity(dds_entity_t handle) noexcept : handle_(handle) {}
  ~Entity() { reset(); }
  Entity(Entity&& o) noexcept : handle_(std::exchange(o.handle_, 0)) {}
  Entity& operator=(Entity&& o) noexcept {
    if (this != &o) {
      reset();
      handle_ = std::exchange(o.handle_, 0);
    }
    return *this;
  }
  Entity(const Entity&) = delete;
  Entity& operator=(const Entity&) = delete;

  [[nodiscard]] dds_entity_t get() const noexcept { return handle_; }
  [[nodiscard]] explicit operator bool() const noexcept { return handle_ > 0; }
  void reset() noexcept;

 private:
  dds_entity_t handle_ = 0;
};

/// A domain participant. Participants of one process on one domain id share one Cyclone domain
/// (created by the first with its config, deleted with the last); a later config_uri for a domain
/// that already exists in this process is ignored.
class Participant {
 public:
  Participant() = default;
  [[nodiscard]] dds_entity_t get() const noexcept { return participant_.get(); }
  [[nodiscard]] dds_domainid_t domain() const noexcept { return domain_id_; }
  [[nodiscard]] explicit operator bool() const noexcept { return static_cast<bool>(participant_); }

 private:
  friend Participant make_participant(dds_domainid_t domain, const std::string& config_uri);
  std::shared_ptr<Entity> domain_;  // declared first: destroyed after the participant
  Entity participant_;
  dds_domainid_t domain_id_ = 0;
};

/// Throws DdsError (a config file that cannot be read, a config Cyclone refuses, a bad domain id).
[[nodiscard]] Participant make_participant(dds_domainid_t domain,
                                           const std::string& config_uri = {});

/// What make_participant() hands to dds_create_domain(): config_uri, else $CYCLONEDDS_URI, with a
/// file (file://path or a path) read here so a missing file is named; "" for Cyclone's defaults.
[[nodiscard]] std::string resolve_config(const std::string& config_uri);

// ---- topics, readers, writers -------------------------------------------------------------------
template <class T>
struct TopicTraits;
#define NANOLOOP_DDS_TOPIC(T, NAME, KIND)                                            \
  template <>                                                                        \
  struct TopicTraits<T> {                                                            \
    static constexpr const char* name = NAME;                                        \
    static constexpr QosKind qos = KIND;                                             \
    static const dds_topic_descriptor_t* descriptor() noexcept { return &T##_desc; } \
  };
NANOLOOP_DDS_TOPIC(nanoloop_msg_Setpoint, topic::kSetpoint, QosKind::kSetpoint)
NANOLOOP_DDS_TOPIC(nanoloop_msg_Trajectory, topic::kTrajectory, QosKind::kRequest)
NANOLOOP_DDS_TOPIC(nanoloop_msg_Command, topic::kCommand, QosKind::kRequest)
NANOLOOP_DDS_TOPIC(nanoloop_msg_Reply, topic::kReply, QosKind::kReply)
NANOLOOP_DDS_TOPIC(nanoloop_msg_Telemetry, topic::kTelemetry, QosKind::kTelemetry)
NANOLOOP_DDS_TOPIC(nanoloop_msg_Status, topic::kStatus, QosKind::kStatus)
NANOLOOP_DDS_TOPIC(nanoloop_msg_TelemetryDecimated, topic::kTelemetryDecimated, QosKind::kTelemetry)
NANOLOOP_DDS_TOPIC(nanoloop_msg_AxisInfo, topic::kAxisInfo, QosKind::kInfo)
#undef NANOLOOP_DDS_TOPIC

/// Creates (or finds) the topic of T called name on the participant.
[[nodiscard]] Entity create_topic(const Participant& p, const dds_topic_descriptor_t* descriptor,
                                  const char* name);

namespace detail {
/// partitions: the DDS partitions of the endpoint (empty: the default partition).
[[nodiscard]] Entity create_writer(const Participant& p, dds_entity_t topic, QosKind kind,
                                   const std::vector<std::string>& partitions = {});
[[nodiscard]] Entity create_reader(const Participant& p, dds_entity_t topic, QosKind kind,
                                   const std::vector<std::string>& partitions = {});
void write(dds_entity_t writer, const void* sample, bool flush, const char* topic_name);
[[nodiscard]] std::uint32_t matched(dds_entity_t entity, bool writer);
[[nodiscard]] bool wait_matched(dds_entity_t entity, bool writer, std::uint32_t n,
                                std::chrono::milliseconds timeout);
}  // namespace detail

/// A writer of T. write() throws DdsError; try_write() returns Cyclone's code (0: written).
/// Strings in a sample are `char*`: pointing them at std::string::data() is fine, write() only
/// reads the sample (see str()).
template <class T>
class Writer {
 public:
  Writer() = default;
  Writer(Entity topic, Entity writer, QosKind kind, const char* name)
      : topic_(std::move(topic)), writer_(std::move(writer)), kind_(kind), name_(name) {}

  void write(const T& sample) const {
    detail::write(writer_.get(), &sample, kind_ == QosKind::kRequest || kind_ == QosKind::kReply,
                  name_);
  }
  [[nodiscard]] dds_return_t try_write(const T& sample) const noexcept {
    return dds_write(writer_.get(), &sample);
  }
  /// Waits until at least n readers are matched; false on timeout.
  [[nodiscard]] bool wait_for_readers(std::uint32_t n, std::chrono::milliseconds timeout) const {
    return detail::wait_matched(writer_.get(), true, n, timeout);
  }
  [[nodiscard]] dds_entity_t get() const noexcept { return writer_.get(); }
  [[nodiscard]] dds_entity_t topic() const noexcept { return topic_.get(); }
  [[nodiscard]] const char* name() const noexcept { return name_; }

 private:
  Entity topic_;  // declared first: deleted after the writer
  Entity writer_;
  QosKind kind_ = QosKind::kRequest;
  const char* name_ = "";
};

/// A reader of T. take() hands each valid sample (not the invalid ones that only carry an
/// instance-state change) to f(const T&, const dds_sample_info_t&) or f(const T&), on Cyclone's
/// loaned buffers: copy what you keep. Returns how many valid samples it handed on.
template <class T>
class Reader {
 public:
  Reader() = default;
  Reader(Entity topic, Entity reader, const char* name)
      : topic_(std::move(topic)), reader_(std::move(reader)), name_(name) {}

  template <class F>
  std::size_t take(F&& f, std::size_t max = 64) const {
    constexpr std::size_t kBuf = 64;
    void* buf[kBuf] = {nullptr};
    dds_sample_info_t info[kBuf];
    std::size_t handed = 0;
    for (;;) {
      const std::size_t want = max - handed < kBuf ? max - handed : kBuf;
      if (want == 0) break;
      buf[0] = nullptr;
      const dds_return_t n =
          check(dds_take(reader_.get(), buf, info, want, static_cast<std::uint32_t>(want)),
                std::string("dds_take ") + name_);
      if (n == 0) break;
      struct Loan {
        dds_entity_t reader;
        void** buf;
        dds_return_t n;
        ~Loan() { dds_return_loan(reader, buf, n); }
      } loan{reader_.get(), buf, n};
      for (dds_return_t i = 0; i < n; ++i) {
        const auto k = static_cast<std::size_t>(i);
        if (!info[k].valid_data) continue;
        if constexpr (std::is_invocable_v<F&, const T&, const dds_sample_info_t&>) {
          f(*static_cast<const T*>(buf[k]), info[k]);
        } else {
          f(*static_cast<const T*>(buf[k]));
        }
        ++handed;
      }
      if (static_cast<std::size_t>(n) < want) break;
    }
    return handed;
  }
  [[nodiscard]] bool wait_for_writers(std::uint32_t n, std::chrono::milliseconds timeout) const {
    return detail::wait_matched(reader_.get(), false, n, timeout);
  }
  /// Total count of missed deadlines (Status: a daemon that stopped publishing).
  [[nodiscard]] std::uint32_t deadline_missed_total() const {
    dds_requested_deadline_missed_status_t s{};
    check(dds_get_requested_deadline_missed_status(reader_.get(), &s),
          std::string("deadline status ") + name_);
    return s.total_count;
  }
  [[nodiscard]] dds_entity_t get() const noexcept { return reader_.get(); }
  [[nodiscard]] dds_entity_t topic() const noexcept { return topic_.get(); }
  [[nodiscard]] const char* name() const noexcept { return name_; }

 private:
  Entity topic_;
  Entity reader_;
  const char* name_ = "";
};

/// create_writer<nanoloop_msg_Command>(participant) uses the topic's name and QoS; the other
/// arguments exist for tests (a private topic name, a deliberately different QoS).
template <class T>
[[nodiscard]] Writer<T> create_writer(const Participant& p,
                                      const char* topic_name = TopicTraits<T>::name,
                                      QosKind kind = TopicTraits<T>::qos) {
  Entity t = create_topic(p, TopicTraits<T>::descriptor(), topic_name);
  Entity w = detail::create_writer(p, t.get(), kind);
  return Writer<T>(std::move(t), std::move(w), kind, topic_name);
}

/// Requests (Setpoint, Trajectory, Command) to one daemon are written in the partition
/// request_partition(daemon) ("nanoloop.<name>"), so that DDS Security permissions can grant an
/// operator the daemons it may drive (README "Securing the lab network"); the daemon reads them
/// there and in the default partition. Status, Reply and Telemetry stay in the default partition.
[[nodiscard]] inline std::string request_partition(const std::string& daemon) {
  return "nanoloop." + daemon;
}

template <class T>
[[nodiscard]] Writer<T> create_request_writer(const Participant& p, const std::string& daemon) {
  Entity t = create_topic(p, TopicTraits<T>::descriptor(), TopicTraits<T>::name);
  Entity w = detail::create_writer(p, t.get(), TopicTraits<T>::qos, {request_partition(daemon)});
  return Writer<T>(std::move(t), std::move(w), TopicTraits<T>::qos, TopicTraits<T>::name);
}

template <class T>
[[nodiscard]] Reader<T> create_request_reader(const Participant& p, const std::string& daemon) {
  Entity t = create_topic(p, TopicTraits<T>::descriptor(), TopicTraits<T>::name);
  Entity r =
      detail::create_reader(p, t.get(), TopicTraits<T>::qos, {"", request_partition(daemon)});
  return Reader<T>(std::move(t), std::move(r), TopicTraits<T>::name);
}

template <class T>
[[nodiscard]] Reader<T> create_reader(const Participant& p,
                                      const char* topic_name = TopicTraits<T>::name,
                                      QosKind kind = TopicTraits<T>::qos) {
  Entity t = create_topic(p, TopicTraits<T>::descriptor(), topic_name);
  Entity r = detail::create_reader(p, t.get(), kind);
  return Reader<T>(std::move(t), std::move(r), topic_name);
}

/// For the `char*` fields of the generated structs when writing: Cyclone only reads them.
[[nodiscard]] inline char* str(const std::string& s) noexcept {
  return const_cast<char*>(s.c_str());
}
/// A received `char*` field (never null in a valid sample, but be safe).
[[nodiscard]] inline std::string from(const char* s) {
  return s != nullptr ? std::string(s) : std::string();
}

/// A waitset over readers plus a guard condition to wake it (stop()).
class Waitset {
 public:
  explicit Waitset(const Participant& p);
  /// Wakes wait() when any sample is in reader's cache; wait() returns that reader's handle.
  void attach(dds_entity_t reader);
  /// Returns the readers with data, or none on timeout or after wake().
  [[nodiscard]] std::size_t wait(std::chrono::milliseconds timeout, dds_entity_t* ready,
                                 std::size_t max);
  void wake();

 private:
  Entity waitset_;
  Entity guard_;
  std::vector<Entity> conditions_;
};

}  // namespace nanoloop::daemon::dds

#include "nanoloop/daemon/dds/protocol.hpp"
