#include "nanoloop/daemon/client/session.hpp"

#include <fmt/format.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <random>

#include "nanoloop/daemon/security/files.hpp"

namespace nanoloop::daemon::client {

namespace {

std::string make_client_id() {
  std::array<char, 256> host{};
  if (gethostname(host.data(), host.size() - 1) != 0)
    std::snprintf(host.data(), host.size(), "host");
  std::random_device rd;
  // At most 64 bytes (the IDL's bound): the host name is cut to 40.
  return fmt::format("{:.40}:{}:{:08x}", host.data(), static_cast<long>(getpid()), rd());
}

bool same(const dds_guid_t& a, const dds_guid_t& b) noexcept {
  return std::memcmp(a.v, b.v, sizeof a.v) == 0;
}

// Whether a writer (matched subscriptions) or a reader (matched publications) is matched with an
// endpoint of the given participant.
bool matched_with(dds_entity_t endpoint, bool writer, const dds_guid_t& participant) {
  std::array<dds_instance_handle_t, 64> hs{};
  const dds_return_t n = writer ? dds_get_matched_subscriptions(endpoint, hs.data(), hs.size())
                                : dds_get_matched_publications(endpoint, hs.data(), hs.size());
  if (n <= 0) return false;
  for (std::size_t i = 0; i < std::min(static_cast<std::size_t>(n), hs.size()); ++i) {
    dds_builtintopic_endpoint_t* d = writer ? dds_get_matched_subscription_data(endpoint, hs[i])
                                            : dds_get_matched_publication_data(endpoint, hs[i]);
    if (d == nullptr) continue;
    const bool hit = same(d->participant_key, participant);
    dds_builtintopic_free_endpoint(d);
    if (hit) return true;
  }
  return false;
}

std::chrono::milliseconds until_ms(Clock::time_point until) {
  const auto left = until - Clock::now();
  if (left <= Clock::duration::zero()) return std::chrono::milliseconds(0);
  return std::chrono::ceil<std::chrono::milliseconds>(left);
}

// After the first daemon is discovered, how long to wait for the others of the domain.
constexpr std::chrono::milliseconds kDiscoveryGrace{250};

// A bounded field of a request (the IDL's bounds, protocol.hpp): too long is a usage error.
template <std::size_t N>
void field(char (&dst)[N], std::string_view s, std::string_view what) {
  try {
    dds::put(dst, s, what);
  } catch (const std::length_error& e) {
    throw ClientError(kExitUsage, e.what());
  }
}

HistogramNs histogram(const nanoloop_msg_LatencyHistogram& h) {
  HistogramNs out;
  out.count = h.count;
  for (std::uint32_t i = 0; i < h.bins._length; ++i)
    out.bins.push_back(
        {h.bins._buffer[i].lo_ns, h.bins._buffer[i].width_ns, h.bins._buffer[i].count});
  return out;
}

LatencyNs latency(const nanoloop_msg_Latency& l) {
  return {l.min_ns, l.p50_ns, l.p99_ns, l.p999_ns, l.max_ns};
}

}  // namespace

// ---- DaemonStatus
// ---------------------------------------------------------------------------------

bool DaemonStatus::lost(Clock::time_point now) const noexcept {
  return writer_gone || deadline_missed || now - received > dds::kStatusDeadline;
}

const AxisStatus* DaemonStatus::find_axis(const std::string& axis) const noexcept {
  for (const AxisStatus& a : axes)
    if (a.name == axis) return &a;
  return nullptr;
}

// ---- Session
// --------------------------------------------------------------------------------------

Session::Session(Endpoint endpoint)
    : endpoint_(std::move(endpoint)), client_id_(make_client_id()), daemon_(endpoint_.daemon) {
  if (!(endpoint_.timeout_s > 0.0) || !std::isfinite(endpoint_.timeout_s))
    throw ClientError(kExitUsage, fmt::format("--timeout {} is not allowed (finite, > 0 s)",
                                              endpoint_.timeout_s));
  try {
    std::string config = endpoint_.config_uri;
    if (config.empty() && endpoint_.telemetry) {
      const char* env = std::getenv("CYCLONEDDS_URI");
      config = kTelemetryReceiveBuffer;
      if (env != nullptr && env[0] != '\0') config += std::string(",") + env;
    }
    if (!endpoint_.security_dir.empty()) {
      const security::SecurityFiles files = security::files_in(endpoint_.security_dir);
      const std::vector<security::FileProblem> problems = security::check_files(files);
      if (!problems.empty())
        throw ClientError(kExitUsage, fmt::format("--security {}: {} {}: {}",
                                                  endpoint_.security_dir, problems.front().key,
                                                  problems.front().path, problems.front().problem));
      if (config.empty()) {
        const char* env = std::getenv("CYCLONEDDS_URI");
        if (env != nullptr) config = env;
      }
      const auto text = config.find_first_not_of(" \t\r\n");
      config = (text == std::string::npos ? std::string() : config + ",") +
               security::cyclone_security_xml(files);
    }
    participant_ = dds::make_participant(static_cast<dds_domainid_t>(endpoint_.domain), config);
    // Readers first: a daemon's reply can only reach a reply reader it has already discovered.
    reply_reader_ = dds::create_reader<nanoloop_msg_Reply>(participant_);
    status_reader_ = dds::create_reader<nanoloop_msg_Status>(participant_);
    // With --daemon the request writers exist from the start, so discovery runs while the
    // command prepares (an identity that may not write them learns it at its first request).
    if (!daemon_.empty()) {
      try {
        ensure_writers();
      } catch (const ClientError& e) {
        if (e.exit_code() != kExitRejected) throw;
      }
    }
    reply_waitset_ = std::make_unique<dds::Waitset>(participant_);
    reply_waitset_->attach(reply_reader_.get());
    status_waitset_ = std::make_unique<dds::Waitset>(participant_);
    status_waitset_->attach(status_reader_.get());
  } catch (const dds::DdsError& e) {
    throw ClientError(kExitUsage, fmt::format("DDS: {}", e.what()));
  }
}

Session::~Session() {
  if (renew_.joinable()) {
    {
      const std::lock_guard lock(renew_mu_);
      renew_quit_ = true;
    }
    renew_cv_.notify_all();
    renew_.join();
  }
  if (!lease_held_) return;
  // Released at once rather than left to expire; not waited for beyond its delivery.
  try {
    nanoloop_msg_Command c{};
    c.kind = nanoloop_msg_RELEASE_LEASE;
    dds::put(c.daemon, daemon_, "daemon");
    dds::put(c.client, client_id_, "client");
    dds::put(c.axis, dds::kAllAxes, "axis");
    c.request_id = next_request_id();
    const std::lock_guard lock(write_mu_);
    command_writer_.write(c);
    (void)dds_wait_for_acks(command_writer_.get(), DDS_MSECS(200));
  } catch (const std::exception&) {
    // the lease expires on its own
  }
}

std::uint64_t Session::send_acquire() {
  std::array<char, 256> host{};
  if (gethostname(host.data(), host.size() - 1) != 0) std::snprintf(host.data(), host.size(), "?");
  std::string args = fmt::format("host={:.64}", host.data());
  if (!endpoint_.steal_reason.empty()) args += " reason=" + endpoint_.steal_reason;
  const auto c = std::make_unique<nanoloop_msg_Command>();
  c->kind = nanoloop_msg_ACQUIRE_LEASE;
  c->force = !endpoint_.steal_reason.empty();
  field(c->daemon, daemon_, "--daemon");
  field(c->client, client_id_, "client id");
  field(c->axis, dds::kAllAxes, "axis");
  field(c->args, args, "--steal reason");
  c->request_id = next_request_id();
  const std::lock_guard lock(write_mu_);
  command_writer_.write(*c);
  return c->request_id;
}

void Session::renew_main() {
  nanoloop_msg_Command c{};
  c.kind = nanoloop_msg_RENEW_LEASE;
  try {
    dds::put(c.daemon, daemon_, "daemon");
    dds::put(c.client, client_id_, "client");
    dds::put(c.axis, dds::kAllAxes, "axis");
  } catch (const std::exception&) {
    return;
  }
  std::unique_lock lock(renew_mu_);
  while (!renew_cv_.wait_for(lock, dds::kLeaseRenew, [&] { return renew_quit_; })) {
    c.request_id = next_request_id();  // its Reply is read by nobody: a late reply, dropped
    const std::lock_guard w(write_mu_);
    (void)command_writer_.try_write(c);
  }
}

Clock::time_point Session::deadline() const {
  return Clock::now() + std::chrono::duration_cast<Clock::duration>(
                            std::chrono::duration<double>(endpoint_.timeout_s));
}

std::vector<std::string> Session::daemon_names() const {
  std::vector<std::string> out;
  for (const auto& [name, d] : daemons_) out.push_back(name);
  return out;
}

void Session::poll_status() {
  constexpr std::size_t kBuf = 16;
  const Clock::time_point now = Clock::now();
  for (;;) {
    void* buf[kBuf] = {nullptr};
    dds_sample_info_t info[kBuf];
    const dds_return_t n = dds_take(status_reader_.get(), buf, info, kBuf, kBuf);
    if (n <= 0) break;
    for (std::size_t i = 0; i < static_cast<std::size_t>(n); ++i) {
      if (!info[i].valid_data) {
        // An instance-state change only: its writer left (disposed or no writers).
        if (info[i].instance_state != DDS_IST_ALIVE)
          for (auto& [name, d] : daemons_)
            if (d.instance == info[i].instance_handle) d.writer_gone = true;
        continue;
      }
      const auto& s = *static_cast<const nanoloop_msg_Status*>(buf[i]);
      DaemonStatus& d = daemons_[dds::from(s.daemon)];
      d.name = dds::from(s.daemon);
      d.rate_hz = s.rate_hz;
      d.realtime = s.realtime;
      d.axes.clear();
      for (std::uint32_t a = 0; a < s.axes._length; ++a) {
        const nanoloop_msg_AxisStatus& x = s.axes._buffer[a];
        d.axes.push_back({dds::from(x.name), x.state, dds::from(x.fault), dds::from(x.controller),
                          x.reference, x.measurement, x.output, dds::from(x.sensor),
                          dds::from(x.sensor_unit), dds::from(x.actuator),
                          dds::from(x.actuator_unit)});
        AxisStatus::Learning& l = d.axes.back().learning;
        l.state = dds::from(x.learning);
        if (l.state.empty()) l.state = "off";
        l.detail = dds::from(x.learning_detail);
        l.spec = dds::from(x.learning_trajectory);
        l.freq_hz = x.learning_freq_hz;
        l.period_samples = x.learning_period_samples;
        l.cutoff_hz = x.learning_cutoff_hz;
        l.gain = x.learning_gain;
        l.rho = x.learning_rho;
        l.worst_hz = x.learning_worst_hz;
        l.iteration = x.learning_iteration;
        l.rms_error = x.learning_rms_error;
        l.kept_iteration = x.learning_kept_iteration;
        l.from_kept = x.learning_from_kept;
        for (std::uint32_t k = 0; k < x.learning_iterations._length; ++k) {
          const nanoloop_msg_LearningIteration& t = x.learning_iterations._buffer[k];
          l.iterations.push_back(
              {t.iteration, t.rms_error, t.max_error, t.feedforward_peak, t.clipped});
        }
        l.error_start.assign(x.learning_error_start._buffer,
                             x.learning_error_start._buffer + x.learning_error_start._length);
        l.error_kept.assign(x.learning_error_kept._buffer,
                            x.learning_error_kept._buffer + x.learning_error_kept._length);
      }
      d.cycles = s.cycles;
      d.overruns = s.overruns;
      d.trips = s.trips;
      d.commands_rejected = s.commands_rejected;
      d.telemetry_dropped = s.telemetry_dropped;
      d.wake_latency = latency(s.wake_latency);
      d.exec_time = latency(s.exec_time);
      d.wake_latency_histogram = histogram(s.wake_latency_histogram);
      d.exec_time_histogram = histogram(s.exec_time_histogram);
      d.telemetry_decimated_every = s.telemetry_decimated_every;
      d.received = now;
      ++d.samples;
      d.instance = info[i].instance_handle;
      d.deadline_missed = false;
      d.writer_gone = info[i].instance_state != DDS_IST_ALIVE;
      if (dds_builtintopic_endpoint_t* p =
              dds_get_matched_publication_data(status_reader_.get(), info[i].publication_handle)) {
        d.participant = p->participant_key;
        d.have_participant = true;
        dds_builtintopic_free_endpoint(p);
      }
    }
    (void)dds_return_loan(status_reader_.get(), buf, n);
    if (static_cast<std::size_t>(n) < kBuf) break;
  }
  dds_requested_deadline_missed_status_t dl{};
  if (dds_get_requested_deadline_missed_status(status_reader_.get(), &dl) == DDS_RETCODE_OK &&
      dl.total_count_change > 0)
    for (auto& [name, d] : daemons_)
      if (d.instance == dl.last_instance_handle) d.deadline_missed = true;
}

void Session::wait_status(Clock::time_point until) {
  dds_entity_t ready[1];
  (void)status_waitset_->wait(until_ms(until), ready, 1);
  poll_status();
}

const DaemonStatus& Session::wait_for_daemon(Clock::time_point until) {
  std::optional<Clock::time_point> first_seen;
  for (;;) {
    poll_status();
    const Clock::time_point now = Clock::now();
    if (!daemon_.empty()) {
      const auto it = daemons_.find(daemon_);
      if (it != daemons_.end() && it->second.have_participant && !it->second.lost(now))
        return it->second;
    } else if (!daemons_.empty()) {
      // No --daemon: the one daemon on the domain. Give the others a moment to be discovered.
      if (!first_seen) first_seen = now;
      if (now - *first_seen > kDiscoveryGrace || now >= until) {
        std::vector<std::string> alive;
        for (const auto& [name, d] : daemons_)
          if (!d.lost(now)) alive.push_back(name);
        if (alive.size() > 1)
          throw ClientError(
              kExitUsage, fmt::format("{} daemons on domain {} ({}): say which with --daemon NAME",
                                      alive.size(), endpoint_.domain, fmt::join(alive, ", ")));
        if (alive.size() == 1) {
          daemon_ = alive.front();
          return daemons_.at(daemon_);
        }
      }
    }
    if (now >= until) throw ClientError(kExitNoReply, no_reply_message());
    wait_status(std::min(until, now + std::chrono::milliseconds(50)));
  }
}

void Session::discover(Clock::time_point until) {
  std::optional<Clock::time_point> first_seen;
  for (;;) {
    poll_status();
    const Clock::time_point now = Clock::now();
    if (!daemons_.empty() && !first_seen) first_seen = now;
    if (first_seen && (now - *first_seen > kDiscoveryGrace || now >= until)) return;
    if (now >= until) throw ClientError(kExitNoReply, no_reply_message());
    wait_status(std::min(until, now + std::chrono::milliseconds(20)));
  }
}

std::string Session::no_reply_message(const std::string& detail) const {
  const std::string who =
      daemon_.empty() ? std::string("any daemon") : fmt::format("daemon '{}'", daemon_);
  std::string m = fmt::format(
      "no reply from {} on domain {} within {:g} s — is nanoloopd running? "
      "(status shows the daemons it can see)",
      who, endpoint_.domain, endpoint_.timeout_s);
  if (!detail.empty()) return m + "; " + detail;
  std::vector<std::string> seen;
  const Clock::time_point now = Clock::now();
  for (const auto& [name, d] : daemons_) seen.push_back(d.lost(now) ? name + " (lost)" : name);
  if (seen.empty()) return m + "; no daemon seen on this domain";
  return m + fmt::format("; seen on this domain: {}", fmt::join(seen, ", "));
}

void Session::wait_matched(dds_entity_t endpoint, bool writer, const char* what,
                           Clock::time_point until) {
  const DaemonStatus& d = daemons_.at(daemon_);
  for (;;) {
    if (matched_with(endpoint, writer, d.participant)) return;
    if (Clock::now() >= until)
      throw ClientError(kExitNoReply,
                        no_reply_message(fmt::format("its status was seen, but not its {} {}", what,
                                                     writer ? "reader" : "writer")));
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

// Every request names the daemon (resolved here), this client and a fresh request id, and is
// answered by the Reply with that id; the whole within --timeout from now.
template <class T>
Reply Session::request(const dds::Writer<T>& writer, T& sample, bool lease) {
  const Clock::time_point until = deadline();
  wait_for_daemon(until);
  ensure_writers();
  const std::uint64_t id = next_request_id();
  field(sample.daemon, daemon_, "--daemon");
  field(sample.client, client_id_, "client id");
  sample.request_id = id;
  wait_matched(writer.get(), true, writer.name(), until);
  wait_matched(reply_reader_.get(), false, dds::topic::kReply, until);
  // The lease is acquired on the way, not in a round trip of its own: the acquire is written
  // just before the request (on the command topic: a command is judged after it; a trajectory
  // or set-point may be judged first, which matters only when nobody holds the lease, and then
  // it is allowed anyway). A refused acquire shows in the request's own refusal.
  std::uint64_t acquire_id = 0;
  std::optional<std::int32_t> acquire_code;
  try {
    if (lease && !lease_held_) {
      wait_matched(command_writer_.get(), true, dds::topic::kCommand, until);
      acquire_id = send_acquire();
    }
    last_sent_ = Clock::now();
    const std::lock_guard lock(write_mu_);
    writer.write(sample);
  } catch (const dds::DdsError& e) {
    throw ClientError(kExitNoReply,
                      fmt::format("cannot send to daemon '{}': {}", daemon_, e.what()));
  }
  std::optional<Reply> got;
  for (;;) {
    (void)reply_reader_.take([&](const nanoloop_msg_Reply& r) {
      if (dds::from(r.client) != client_id_) return;
      // Others are late replies to this client's earlier requests: nobody waits for them.
      if (dds::from(r.daemon) != daemon_) return;
      if (acquire_id != 0 && r.request_id == acquire_id) acquire_code = r.code;
      if (r.request_id == id && !got)
        got = Reply{r.request_id, r.code, dds::sanitize(dds::from(r.message), dds::kMaxMessage)};
    });
    if (got) {
      // Held unless refused; a renewal or release of a lease not held is refused harmlessly.
      if (acquire_id != 0 && (!acquire_code || *acquire_code == 0)) {
        lease_held_ = true;
        renew_ = std::thread([this] { renew_main(); });
      }
      return *got;
    }
    if (Clock::now() >= until)
      throw ClientError(kExitNoReply, no_reply_message(fmt::format(
                                          "request {} was sent, the reply did not come", id)));
    dds_entity_t ready[1];
    (void)reply_waitset_->wait(until_ms(until), ready, 1);
  }
}

void Session::ensure_writers() {
  if (writers_daemon_ == daemon_ && command_writer_.get() > 0) return;
  try {
    command_writer_ = dds::create_request_writer<nanoloop_msg_Command>(participant_, daemon_);
    trajectory_writer_ = dds::create_request_writer<nanoloop_msg_Trajectory>(participant_, daemon_);
    setpoint_writer_ = dds::create_request_writer<nanoloop_msg_Setpoint>(participant_, daemon_);
    writers_daemon_ = daemon_;
  } catch (const dds::DdsError& e) {
    if (e.code() == DDS_RETCODE_NOT_ALLOWED_BY_SECURITY)
      throw ClientError(
          kExitRejected,
          fmt::format("refused by access control: the permissions of {} ({}) do not let "
                      "this identity send requests to daemon '{}' (an observer, or an "
                      "operator of other daemons: `nanoloop security add --role operator "
                      "--daemons PATTERN`)",
                      endpoint_.security_dir,
                      security::files_in(endpoint_.security_dir).permissions, daemon_));
    throw ClientError(kExitUsage, fmt::format("DDS: {}", e.what()));
  }
}

Reply Session::command(nanoloop_msg_CommandKind kind, const std::string& axis,
                       const std::string& args, bool force) {
  // 64 KiB of args: on the heap, not the stack
  const auto c = std::make_unique<nanoloop_msg_Command>();
  c->kind = kind;
  c->force = force;
  field(c->axis, axis, "axis");
  field(c->args, args, fmt::format("{} args", dds::to_string(kind)));
  // Anyone may disarm (make the hardware safe): no lease taken for it.
  return request(command_writer_, *c, kind != nanoloop_msg_DISARM);
}

Reply Session::trajectory(const std::string& axes, const std::string& spec) {
  nanoloop_msg_Trajectory t{};
  field(t.axes, axes, "axes");
  field(t.spec, spec, "trajectory");
  return request(trajectory_writer_, t);
}

Reply Session::setpoint(const std::string& axis, double value, std::optional<double> velocity) {
  nanoloop_msg_Setpoint sp{};
  field(sp.axis, axis, "axis");
  sp.value = value;
  sp.has_velocity = velocity.has_value();
  sp.velocity = velocity.value_or(0.0);
  return request(setpoint_writer_, sp);
}

// ---- TelemetryRecorder
// ----------------------------------------------------------------------------

dds::Reader<nanoloop_msg_Telemetry> deep_telemetry_reader(const dds::Participant& p,
                                                          std::int32_t depth) {
  dds::Entity topic = dds::create_topic(p, &nanoloop_msg_Telemetry_desc, dds::topic::kTelemetry);
  dds::Qos q = dds::make_qos(dds::QosKind::kTelemetry);
  dds_qset_history(q.get(), DDS_HISTORY_KEEP_LAST, depth);
  const dds::ReaderLimits l = dds::reader_limits(dds::QosKind::kTelemetry);
  dds_qset_resource_limits(q.get(), 4 * depth, l.max_instances, depth);
  dds::Entity r(dds::check(dds_create_reader(p.get(), topic.get(), q.get(), nullptr),
                           "dds_create_reader (telemetry)"));
  return dds::Reader<nanoloop_msg_Telemetry>(std::move(topic), std::move(r),
                                             dds::topic::kTelemetry);
}

TelemetryRecorder::TelemetryRecorder(const Session& session, std::string daemon)
    : daemon_(std::move(daemon)) {
  try {
    const dds::Participant& p = session.participant();
    reader_ = deep_telemetry_reader(p, kClientTelemetryDepth);
    waitset_ = std::make_unique<dds::Waitset>(p);
    waitset_->attach(reader_.get());
  } catch (const dds::DdsError& e) {
    throw ClientError(kExitUsage, fmt::format("DDS: {}", e.what()));
  }
  thread_ = std::thread([this] { run(); });
}

TelemetryRecorder::~TelemetryRecorder() { stop(); }

void TelemetryRecorder::stop() {
  quit_ = true;
  if (waitset_) waitset_->wake();
  if (thread_.joinable()) thread_.join();
}

void TelemetryRecorder::run() {
  std::vector<AxisValues> axes;
  while (!quit_.load()) {
    dds_entity_t ready[1];
    try {
      (void)waitset_->wait(std::chrono::milliseconds(50), ready, 1);
      (void)reader_.take(
          [&](const nanoloop_msg_Telemetry& t) {
            if (dds::from(t.daemon) != daemon_) return;
            std::lock_guard lock(mu_);
            if (axis_names_.empty()) {
              for (std::uint32_t i = 0; i < t.axis_names._length; ++i)
                axis_names_.push_back(dds::from(t.axis_names._buffer[i]));
              pending_ = TelemetryRecord(axis_names_);
            }
            const Clock::time_point now = Clock::now();
            if (batches_ > 0)
              max_batch_interval_ = std::max(max_batch_interval_, now - last_batch_);
            last_batch_ = now;
            ++batches_;
            if (t.axis_names._length != axis_names_.size()) {
              ++mismatched_;
              return;
            }
            for (std::uint32_t k = 0; k < t.samples._length; ++k) {
              const nanoloop_msg_Sample& s = t.samples._buffer[k];
              if (s.axes._length != axis_names_.size()) {
                ++mismatched_;
                continue;
              }
              axes.clear();
              for (std::uint32_t a = 0; a < s.axes._length; ++a) {
                const nanoloop_msg_AxisValues& v = s.axes._buffer[a];
                axes.push_back({v.reference, v.measurement, v.error, v.output, v.state,
                                v.excitation, v.excitation_active});
              }
              sequence_.observe(s.seq);
              (void)pending_.push(s.seq, s.t, axes.data(), axes.size(), s.due_ns);
            }
          },
          std::size_t{1} << 20);
    } catch (const dds::DdsError&) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));  // the domain is going away
    }
  }
}

TelemetryRecord TelemetryRecorder::drain() {
  std::lock_guard lock(mu_);
  TelemetryRecord out = std::move(pending_);
  pending_ = TelemetryRecord(axis_names_);
  return out;
}

bool TelemetryRecorder::wait_first(Clock::time_point until) const {
  for (;;) {
    {
      std::lock_guard lock(mu_);
      if (sequence_.received() > 0) return true;
    }
    if (Clock::now() >= until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
}

SequenceTracker TelemetryRecorder::sequence() const {
  std::lock_guard lock(mu_);
  return sequence_;
}

std::uint64_t TelemetryRecorder::batches() const {
  std::lock_guard lock(mu_);
  return batches_;
}

double TelemetryRecorder::max_batch_interval_s() const {
  std::lock_guard lock(mu_);
  return std::chrono::duration<double>(max_batch_interval_).count();
}

std::uint64_t TelemetryRecorder::mismatched_batches() const {
  std::lock_guard lock(mu_);
  return mismatched_;
}

}  // namespace nanoloop::daemon::client
