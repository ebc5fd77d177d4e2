// nanoloopd over DDS, seen from a client on the same host: how long a set-point takes to reach
// the loop, and what telemetry arrives. Reported, not asserted (README "Design": testing).
//
//   bench_dds [--daemon NAME] [--domain D] [--axis x] [--setpoints 400] [--rate-hz 40]
//             [--step 1e-6] [--duration 10] [--timeout 2] [--json FILE] [--security DIR]
//
// Needs a running nanoloopd with the axis RUNNING (`nanoloop arm`), and the same CYCLONEDDS_URI.
// tests/bench/dds_vs_ddsperf.sh runs it next to ddsperf.
//
// 1. Set-point latency. N set-points on the axis, R per second, alternating between
//    reference -step/2 and reference +step/2 (within one cycle's slew, so each applies in one
//    cycle and the telemetry reference equals the value bit for bit). For each:
//      t_write  Session::last_sent(): steady_clock (CLOCK_MONOTONIC) just before dds_write
//      t_reply  when Session::setpoint() returned with the daemon's Reply
//      applying the first telemetry sample after the previous set-point's applying sample
//               whose reference is the new value; latency = its due_ns - t_write. due_ns is
//               the cycle's deadline on the same clock, so this is the DDS path plus the wait
//               for the next cycle (0..1 period), not the cycle's execution. A cycle that ran
//               late (an overrun) can take a set-point written after its deadline: negative,
//               counted apart.
//    The round trip is split at the Reply's source timestamp (the daemon's CLOCK_REALTIME at its
//    dds_write, mapped onto CLOCK_MONOTONIC once at the start): there (DDS + validation + push)
//    and back.
//    A set-point is "not observed" when that sample, or the one before it, was not received
//    (a lost best-effort batch: the applying cycle is then unknown).
// 2. Telemetry throughput over --duration s, no set-points: samples/s, batches/s, samples per
//    batch, loss from seq gaps, the daemon's own ring drops (Status.telemetry_dropped), and
//    payload MB/s (1e6 bytes). The bytes are computed from the IDL's CDR layout for the
//    representation the daemon's writer announces (XCDR1 or XCDR2), not measured on the wire;
//    RTPS, UDP and IP headers are not included. (Checked once by hand against Cyclone 0.10.2:
//    dds_takecdr's serdata of a 500-sample, 2-axis batch is 56 040 bytes, as computed here.)
//
// Percentiles are nearest rank over the observed set-points. Exit: 0 measured, 1 the axis is not
// RUNNING or every set-point was rejected, 2 usage or DDS setup, 3 the daemon did not answer.

#include <fmt/format.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "nanoloop/daemon/client/session.hpp"
#include "nanoloop/daemon/client/telemetry.hpp"
#include "nanoloop/daemon/dds/dds.hpp"

namespace client = nanoloop::daemon::client;
namespace dds = nanoloop::daemon::dds;
using client::Clock;
using json = nlohmann::json;

namespace {

std::int64_t ns_of(Clock::time_point t) {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
}

// ---- CDR size of a Telemetry message ---------------------------------------------------------
// As Cyclone serializes it: a 4-byte encapsulation header, then the body. XCDR1 aligns each
// primitive to its size (8 for double); XCDR2 to at most 4, and puts a DHEADER (uint32) before
// every sequence of non-primitive elements (strings, structs). The body is padded to 4 bytes.
class CdrSize {
 public:
  explicit CdrSize(bool xcdr2) : xcdr2_(xcdr2) {}
  void primitive(std::size_t n) {
    const std::size_t a = xcdr2_ ? std::min<std::size_t>(n, 4) : n;
    offset_ = (offset_ + a - 1) / a * a + n;
  }
  void string(std::size_t length) {
    primitive(4);
    offset_ += length + 1;
  }
  void sequence_of_nonprimitive() {
    if (xcdr2_) primitive(4);
    primitive(4);
  }
  [[nodiscard]] std::size_t bytes() const { return 4 + (offset_ + 3) / 4 * 4; }

 private:
  bool xcdr2_;
  std::size_t offset_ = 0;
};

std::size_t telemetry_cdr_bytes(std::size_t daemon_length,
                                const std::vector<std::size_t>& axis_name_lengths,
                                std::size_t samples, bool xcdr2) {
  CdrSize c(xcdr2);
  c.string(daemon_length);
  c.sequence_of_nonprimitive();
  for (std::size_t n : axis_name_lengths) c.string(n);
  c.sequence_of_nonprimitive();
  for (std::size_t k = 0; k < samples; ++k) {
    c.primitive(8);  // seq
    c.primitive(8);  // t
    c.primitive(8);  // due_ns
    c.sequence_of_nonprimitive();
    for (std::size_t a = 0; a < axis_name_lengths.size(); ++a) {
      for (int f = 0; f < 4; ++f) c.primitive(8);  // reference, measurement, error, output
      c.primitive(1);                              // state
    }
  }
  return c.bytes();
}

// ---- telemetry, on its own thread ---------------------------------------------------------------
struct TapSample {
  std::uint64_t seq = 0;
  std::uint64_t due_ns = 0;
  double reference = 0.0;  // of the benchmarked axis
  nanoloop_msg_AxisState state = nanoloop_msg_DISABLED;
};

struct Window {
  Clock::time_point start{}, end{}, last_batch{};
  Clock::duration max_batch_interval{};  // a stalled publisher or receive thread shows here
  std::uint64_t batches = 0, samples = 0, bytes = 0;
  std::uint32_t batch_min = 0, batch_max = 0;
  client::SequenceTracker sequence;
};

// A best-effort Telemetry reader with a deep history (as TelemetryRecorder, which does not keep
// due_ns): records (seq, due_ns, reference) of one axis while asked to, and counts a window.
class TelemetryTap {
 public:
  static constexpr std::int32_t kDepth = 1024;  // batches: ~10 s at the default 10 ms

  TelemetryTap(const client::Session& session, std::string daemon, std::string axis)
      : daemon_(std::move(daemon)), axis_(std::move(axis)) {
    const dds::Participant& p = session.participant();
    reader_ = client::deep_telemetry_reader(p, kDepth);
    waitset_ = std::make_unique<dds::Waitset>(p);
    waitset_->attach(reader_.get());
    thread_ = std::thread([this] { run(); });
  }
  ~TelemetryTap() {
    quit_ = true;
    waitset_->wake();
    thread_.join();
  }
  TelemetryTap(const TelemetryTap&) = delete;
  TelemetryTap& operator=(const TelemetryTap&) = delete;

  /// The newest sample of the axis, once one arrived (waits until `until`).
  [[nodiscard]] std::optional<TapSample> wait_latest(Clock::time_point until) {
    std::unique_lock lock(mu_);
    cv_.wait_until(lock, until, [&] { return latest_.has_value() || !error_.empty(); });
    return latest_;
  }
  /// Waits until a sample due at or after due_ns arrived; false at `until`.
  bool wait_due(std::uint64_t due_ns, Clock::time_point until) {
    std::unique_lock lock(mu_);
    return cv_.wait_until(lock, until, [&] { return latest_ && latest_->due_ns >= due_ns; });
  }
  void start_recording(std::size_t expected) {
    std::lock_guard lock(mu_);
    recorded_.clear();
    recorded_.reserve(expected);
    recording_ = true;
  }
  std::vector<TapSample> stop_recording() {
    std::lock_guard lock(mu_);
    recording_ = false;
    return std::move(recorded_);
  }
  void start_window() {
    std::lock_guard lock(mu_);
    window_ = Window{};
    window_.start = Clock::now();
  }
  [[nodiscard]] Window window() const {
    std::lock_guard lock(mu_);
    Window w = window_;
    w.end = Clock::now();
    return w;
  }
  [[nodiscard]] std::vector<std::string> axis_names() const {
    std::lock_guard lock(mu_);
    return axis_names_;
  }
  [[nodiscard]] std::string error() const {
    std::lock_guard lock(mu_);
    return error_;
  }
  /// The daemon writer's data representation (from its QoS), "" until seen.
  [[nodiscard]] std::string representation() const {
    std::lock_guard lock(mu_);
    return representation_;
  }
  [[nodiscard]] std::size_t daemon_name_length() const { return daemon_.size(); }

 private:
  void run() {
    while (!quit_.load()) {
      dds_entity_t ready[1];
      try {
        (void)waitset_->wait(std::chrono::milliseconds(50), ready, 1);
        (void)reader_.take([&](const nanoloop_msg_Telemetry& t,
                               const dds_sample_info_t& info) { on_batch(t, info); },
                           std::size_t{1} << 20);
      } catch (const dds::DdsError& e) {
        std::lock_guard lock(mu_);
        error_ = e.what();
        cv_.notify_all();
        return;
      }
    }
  }

  void on_batch(const nanoloop_msg_Telemetry& t, const dds_sample_info_t& info) {
    if (dds::from(t.daemon) != daemon_) return;
    std::lock_guard lock(mu_);
    if (axis_names_.empty()) {
      for (std::uint32_t i = 0; i < t.axis_names._length; ++i) {
        axis_names_.push_back(dds::from(t.axis_names._buffer[i]));
        axis_name_lengths_.push_back(axis_names_.back().size());
        if (axis_names_.back() == axis_) axis_index_ = i;
      }
      if (!axis_index_) error_ = fmt::format("daemon '{}' has no axis '{}'", daemon_, axis_);
      find_representation(info.publication_handle);
    }
    if (!axis_index_ || t.axis_names._length != axis_names_.size()) return;
    const std::uint32_t n = t.samples._length;
    if (window_.start != Clock::time_point{}) {
      const Clock::time_point now = Clock::now();
      if (window_.batches > 0)
        window_.max_batch_interval = std::max(window_.max_batch_interval, now - window_.last_batch);
      window_.last_batch = now;
      ++window_.batches;
      window_.samples += n;
      window_.bytes += telemetry_cdr_bytes(daemon_.size(), axis_name_lengths_, n, xcdr2_);
      window_.batch_min = window_.batches == 1 ? n : std::min(window_.batch_min, n);
      window_.batch_max = std::max(window_.batch_max, n);
    }
    for (std::uint32_t k = 0; k < n; ++k) {
      const nanoloop_msg_Sample& s = t.samples._buffer[k];
      if (s.axes._length <= *axis_index_) continue;
      const nanoloop_msg_AxisValues& v = s.axes._buffer[*axis_index_];
      const TapSample x{s.seq, s.due_ns, v.reference, v.state};
      if (window_.start != Clock::time_point{}) window_.sequence.observe(s.seq);
      if (recording_) recorded_.push_back(x);
      latest_ = x;
    }
    cv_.notify_all();
  }

  void find_representation(dds_instance_handle_t writer) {
    representation_ = "XCDR1 (not announced: Cyclone's default for this type)";
    dds_builtintopic_endpoint_t* e = dds_get_matched_publication_data(reader_.get(), writer);
    if (e == nullptr) return;
    std::uint32_t n = 0;
    dds_data_representation_id_t* ids = nullptr;
    if (e->qos != nullptr && dds_qget_data_representation(e->qos, &n, &ids) && n > 0) {
      xcdr2_ = ids[0] == DDS_DATA_REPRESENTATION_XCDR2;
      representation_ = xcdr2_ ? "XCDR2"
                        : ids[0] == DDS_DATA_REPRESENTATION_XCDR1
                            ? "XCDR1"
                            : fmt::format("representation {}", ids[0]);
    }
    dds_free(ids);
    dds_builtintopic_free_endpoint(e);
  }

  std::string daemon_, axis_;
  dds::Reader<nanoloop_msg_Telemetry> reader_;
  std::unique_ptr<dds::Waitset> waitset_;
  std::atomic<bool> quit_{false};
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::vector<std::string> axis_names_;
  std::vector<std::size_t> axis_name_lengths_;
  std::optional<std::uint32_t> axis_index_;
  std::string representation_, error_;
  bool xcdr2_ = false;
  bool recording_ = false;
  std::vector<TapSample> recorded_;
  std::optional<TapSample> latest_;
  Window window_;
  std::thread thread_;
};

// ---- statistics ---------------------------------------------------------------------------------
struct Summary {
  std::size_t n = 0;
  double min_us = NAN, p50_us = NAN, p99_us = NAN, max_us = NAN;
  std::size_t over_1ms = 0;  // the tail, counted: on a VM it is a mode of its own
};

double nearest_rank(const std::vector<double>& sorted, double p) {
  const auto n = static_cast<double>(sorted.size());
  const auto rank = static_cast<std::size_t>(std::max(1.0, std::ceil(p / 100.0 * n)));
  return sorted[std::min(rank, sorted.size()) - 1];
}

Summary summarize(std::vector<double> us) {
  Summary s;
  s.n = us.size();
  if (us.empty()) return s;
  std::sort(us.begin(), us.end());
  s.min_us = us.front();
  s.p50_us = nearest_rank(us, 50);
  s.p99_us = nearest_rank(us, 99);
  s.max_us = us.back();
  s.over_1ms = static_cast<std::size_t>(us.end() - std::upper_bound(us.begin(), us.end(), 1000.0));
  return s;
}

json to_json(const Summary& s) {
  const auto v = [](double x) { return std::isfinite(x) ? json(x) : json(nullptr); };
  return {{"n", s.n},
          {"min_us", v(s.min_us)},
          {"p50_us", v(s.p50_us)},
          {"p99_us", v(s.p99_us)},
          {"max_us", v(s.max_us)},
          {"over_1ms", s.over_1ms}};
}

// ---- the set-point run
// -----------------------------------------------------------------------------
struct Shot {
  double value = 0.0;
  std::int64_t write_ns = 0;
  std::optional<std::int64_t> reply_ns;  // none: no reply within --timeout
  std::int32_t code = 0;                 // the Reply's (0 accepted)
  std::string message;
  std::optional<std::uint64_t> applied_seq;
  std::optional<std::int64_t> applied_due_ns;  // only when observed
  std::uint64_t request_id = 0;
  std::optional<std::int64_t> reply_written_ns;  // the Reply's source timestamp, on steady_clock
};

// A second Reply reader in the session's participant: the same samples the session takes, with
// their source timestamps (CLOCK_REALTIME when the daemon called dds_write), which split the
// round trip into the way there (with the daemon's validation and push) and the way back. Same
// host, so one clock: realtime is mapped onto steady_clock once, at construction.
class ReplyTimes {
 public:
  explicit ReplyTimes(const client::Session& session)
      : reader_(dds::create_reader<nanoloop_msg_Reply>(session.participant())),
        client_(session.client_id()) {
    const std::int64_t a = ns_of(Clock::now());
    timespec rt{};
    clock_gettime(CLOCK_REALTIME, &rt);
    const std::int64_t b = ns_of(Clock::now());
    offset_ns_ = static_cast<std::int64_t>(rt.tv_sec) * 1'000'000'000 + rt.tv_nsec - (a + b) / 2;
    (void)reader_.wait_for_writers(1, std::chrono::seconds(2));  // replies before it are missed
  }
  /// Takes every Reply to this client (keep-all: they wait in the reader); request id -> the
  /// daemon's write time on steady_clock (ns).
  void take(std::map<std::uint64_t, std::int64_t>& written) {
    (void)reader_.take(
        [&](const nanoloop_msg_Reply& r, const dds_sample_info_t& info) {
          if (dds::from(r.client) == client_)
            written[r.request_id] = info.source_timestamp - offset_ns_;
        },
        std::size_t{1} << 20);
  }

 private:
  dds::Reader<nanoloop_msg_Reply> reader_;
  std::string client_;
  std::int64_t offset_ns_ = 0;
};

// For each accepted set-point in order: the first recorded sample after the previous one's
// applying sample whose reference is the new value. Alternating values make "after the previous
// one's" the condition that tells this set-point's stretch from the one two back. The applying
// cycle is known only when the sample just before (seq - 1) was received too.
void match(std::vector<Shot>& shots, std::vector<TapSample> rec) {
  std::sort(rec.begin(), rec.end(),
            [](const TapSample& a, const TapSample& b) { return a.seq < b.seq; });
  rec.erase(std::unique(rec.begin(), rec.end(),
                        [](const TapSample& a, const TapSample& b) { return a.seq == b.seq; }),
            rec.end());
  std::size_t from = 0;  // first index after the previous set-point's applying sample
  for (Shot& s : shots) {
    if (s.code != 0) continue;
    std::size_t k = from;
    while (k < rec.size() && rec[k].reference != s.value) ++k;
    if (k == rec.size()) continue;  // not seen at all; the next search starts where this one did
    s.applied_seq = rec[k].seq;
    if (k > 0 && rec[k - 1].seq + 1 == rec[k].seq)
      s.applied_due_ns = static_cast<std::int64_t>(rec[k].due_ns);
    from = k + 1;
  }
}

struct Options {
  std::string daemon;
  std::uint32_t domain = 0;
  std::string axis = "x";
  int setpoints = 400;
  double rate_hz = 40.0;
  double step = 1e-6;
  double duration_s = 10.0;
  double timeout_s = 2.0;
  std::string json_file;
  std::string security;  ///< an identity directory (DDS Security), "" none
};

const client::AxisStatus* axis_status(const client::Session& s, const std::string& axis) {
  const auto it = s.daemons().find(s.daemon());
  return it == s.daemons().end() ? nullptr : it->second.find_axis(axis);
}

int run(const Options& o) {
  client::Session session(client::Endpoint{o.daemon, o.domain, o.timeout_s, {}, true, o.security});
  const client::DaemonStatus& d0 = session.wait_for_daemon(session.deadline());
  const std::string daemon = d0.name;
  const double rate_hz = d0.rate_hz;
  // Arming takes 100 cycles; give it the timeout.
  for (const Clock::time_point until = session.deadline();;) {
    session.poll_status();
    const client::AxisStatus* a = axis_status(session, o.axis);
    if (a == nullptr)
      throw client::ClientError(client::kExitUsage,
                                fmt::format("daemon '{}' has no axis '{}'", daemon, o.axis));
    if (a->state == nanoloop_msg_RUNNING) break;
    if (Clock::now() >= until)
      throw client::ClientError(
          client::kExitRejected,
          fmt::format("axis {} of '{}' is not RUNNING (state {}, fault {}): arm it first "
                      "(nanoloop arm --domain {} --daemon {})",
                      o.axis, daemon, a->state, a->fault, o.domain, daemon));
    session.wait_status(std::min(until, Clock::now() + std::chrono::milliseconds(50)));
  }

  TelemetryTap tap(session, daemon, o.axis);
  ReplyTimes reply_times(session);
  const std::optional<TapSample> first = tap.wait_latest(session.deadline());
  if (!tap.error().empty()) throw client::ClientError(client::kExitUsage, tap.error());
  if (!first)
    throw client::ClientError(client::kExitNoReply,
                              fmt::format("no telemetry from '{}' on domain {} within {:g} s",
                                          daemon, o.domain, o.timeout_s));
  // The reference the set-points alternate about: where the loop holds it now.
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  const TapSample held = *tap.wait_latest(session.deadline());
  const bool moving = held.reference != first->reference;

  std::printf("bench_dds: daemon '%s' on domain %u at %g Hz, axis %s (telemetry axes",
              daemon.c_str(), o.domain, rate_hz, o.axis.c_str());
  for (const std::string& n : tap.axis_names()) std::printf(" %s", n.c_str());
  std::printf(")\n");
  if (moving)
    std::printf(
        "  warning: the reference of %s moved (%.9g -> %.9g rad) before the run: a "
        "trajectory is running; set-points interrupt it\n",
        o.axis.c_str(), first->reference, held.reference);

  // ---- 1. set-points ----
  const double lo = held.reference - o.step / 2, hi = held.reference + o.step / 2;
  std::printf("set-points: %d at %g /s on %s, alternating %.9g / %.9g (reference %.9g +- %g)\n",
              o.setpoints, o.rate_hz, o.axis.c_str(), hi, lo, held.reference, o.step / 2);
  std::fflush(stdout);
  std::vector<Shot> shots(static_cast<std::size_t>(o.setpoints));
  const auto period =
      std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / o.rate_hz));
  const auto expected =
      static_cast<std::size_t>((static_cast<double>(o.setpoints) / o.rate_hz + 1.0) * rate_hz);
  tap.start_recording(expected);
  std::size_t late_sends = 0;
  Clock::time_point at = Clock::now() + std::chrono::milliseconds(20);
  for (std::size_t i = 0; i < shots.size(); ++i, at += period) {
    Shot& s = shots[i];
    s.value = i % 2 == 0 ? hi : lo;
    // A reply slower than the period makes this one late: send it now and go on from here,
    // rather than sending the missed ones back to back (that would measure a burst).
    if (const Clock::time_point t = Clock::now(); t > at) {
      ++late_sends;
      at = t;
    }
    std::this_thread::sleep_until(at);
    try {
      const client::Reply r = session.setpoint(o.axis, s.value);
      s.reply_ns = ns_of(Clock::now());
      s.request_id = r.request_id;
      s.code = r.code;
      s.message = r.message;
    } catch (const client::ClientError& e) {
      if (e.exit_code() != client::kExitNoReply) throw;
      s.message = e.what();
    }
    s.write_ns = ns_of(session.last_sent());
  }
  // Back where it was (not measured), once the last set-point's telemetry is in.
  (void)tap.wait_due(static_cast<std::uint64_t>(shots.back().write_ns) + 50'000'000,
                     Clock::now() + std::chrono::seconds(1));
  std::vector<TapSample> rec = tap.stop_recording();
  try {
    (void)session.setpoint(o.axis, held.reference);
  } catch (const client::ClientError&) {
  }
  match(shots, std::move(rec));
  std::map<std::uint64_t, std::int64_t> written;
  reply_times.take(written);
  for (Shot& s : shots)
    if (const auto it = written.find(s.request_id); s.reply_ns && it != written.end())
      s.reply_written_ns = it->second;

  std::vector<double> applied_us, reply_us, there_us, back_us;
  std::size_t rejected = 0, no_reply = 0, not_observed = 0, applied_late = 0;
  std::string first_rejection;
  for (const Shot& s : shots) {
    if (!s.reply_ns) {
      ++no_reply;
    } else {
      reply_us.push_back(static_cast<double>(*s.reply_ns - s.write_ns) * 1e-3);
      if (s.reply_written_ns) {
        there_us.push_back(static_cast<double>(*s.reply_written_ns - s.write_ns) * 1e-3);
        back_us.push_back(static_cast<double>(*s.reply_ns - *s.reply_written_ns) * 1e-3);
      }
      if (s.code != 0) {
        if (rejected++ == 0) first_rejection = s.message;
        continue;
      }
    }
    if (s.applied_due_ns) {
      applied_us.push_back(static_cast<double>(*s.applied_due_ns - s.write_ns) * 1e-3);
      if (*s.applied_due_ns < s.write_ns) ++applied_late;
    } else {
      ++not_observed;
    }
  }
  if (rejected == shots.size())
    throw client::ClientError(client::kExitRejected,
                              fmt::format("every set-point was rejected: {}", first_rejection));
  const Summary applied = summarize(applied_us), reply = summarize(reply_us);
  const Summary there = summarize(there_us), back = summarize(back_us);

  // ---- 2. telemetry throughput ----
  session.poll_status();
  const std::uint64_t dropped0 = session.daemons().at(daemon).telemetry_dropped;
  std::printf("telemetry: %g s ...\n", o.duration_s);
  std::fflush(stdout);
  tap.start_window();
  std::this_thread::sleep_for(std::chrono::duration<double>(o.duration_s));
  const Window w = tap.window();
  session.wait_status(Clock::now() + std::chrono::milliseconds(200));
  const std::uint64_t dropped = session.daemons().at(daemon).telemetry_dropped - dropped0;
  const double wall_s = std::chrono::duration<double>(w.end - w.start).count();
  const std::string repr = tap.representation();
  const bool xcdr2 = repr.rfind("XCDR2", 0) == 0;
  std::vector<std::size_t> name_lengths;
  for (const std::string& n : tap.axis_names()) name_lengths.push_back(n.size());
  const std::size_t batch_nominal = w.batch_max;
  const std::size_t batch_bytes =
      telemetry_cdr_bytes(tap.daemon_name_length(), name_lengths, batch_nominal, xcdr2);
  const std::size_t empty_bytes =
      telemetry_cdr_bytes(tap.daemon_name_length(), name_lengths, 0, xcdr2);
  const double bytes_per_sample =
      batch_nominal > 0
          ? static_cast<double>(batch_bytes - empty_bytes) / static_cast<double>(batch_nominal)
          : NAN;
  const double samples_s = static_cast<double>(w.samples) / wall_s;
  const double batches_s = static_cast<double>(w.batches) / wall_s;
  const double mb_s = static_cast<double>(w.bytes) / wall_s * 1e-6;
  const double max_interval_ms =
      std::chrono::duration<double, std::milli>(w.max_batch_interval).count();
  const double batch_mean =
      w.batches > 0 ? static_cast<double>(w.samples) / static_cast<double>(w.batches) : NAN;

  // ---- report ----
  std::printf(
      "\nset-point latency, us (nearest rank)     n       min       p50       p99       max   > 1 "
      "ms\n");
  const auto row = [](const char* name, const Summary& s) {
    std::printf("  %-36s %5zu %9.1f %9.1f %9.1f %9.1f %7zu\n", name, s.n, s.min_us, s.p50_us,
                s.p99_us, s.max_us, s.over_1ms);
  };
  row("write -> applying cycle's deadline", applied);
  row("write -> Reply received (round trip)", reply);
  row("  write -> daemon writes the Reply", there);
  row("  daemon writes the Reply -> received", back);
  std::printf(
      "  of %zu: not observed %zu (telemetry of the applying cycle lost), rejected %zu%s%s, "
      "no reply %zu, sent late %zu\n",
      shots.size(), not_observed, rejected, rejected ? ": " : "", first_rejection.c_str(), no_reply,
      late_sends);
  if (applied_late > 0)
    std::printf(
        "  %zu applied in a cycle due before the write (negative latency): that cycle ran late "
        "(an overrun) and took the set-point from the ring when it finally ran\n",
        applied_late);
  std::printf("\ntelemetry over %.2f s (no set-points)\n", wall_s);
  std::printf(
      "  samples/s %.0f (loop %g Hz), batches/s %.2f, samples per batch %.1f (min %u, max %u)\n",
      samples_s, rate_hz, batches_s, batch_mean, w.batch_min, w.batch_max);
  std::printf("  longest interval between two batches %.1f ms\n", max_interval_ms);
  std::printf("  lost %llu samples in %llu gaps (seq), %llu backwards; daemon ring drops %llu\n",
              static_cast<unsigned long long>(w.sequence.lost()),
              static_cast<unsigned long long>(w.sequence.gaps()),
              static_cast<unsigned long long>(w.sequence.backwards()),
              static_cast<unsigned long long>(dropped));
  std::printf(
      "  payload %.2f MB/s: CDR estimate, %s, %.1f B per sample with %zu axes, %zu B per "
      "batch of %zu (RTPS/UDP headers not included)\n",
      mb_s, repr.c_str(), bytes_per_sample, name_lengths.size(), batch_bytes, batch_nominal);

  if (!o.json_file.empty()) {
    json per = json::array();
    for (const Shot& s : shots)
      per.push_back(
          {{"value", s.value},
           {"code", s.code},
           {"reply_us", s.reply_ns ? json(static_cast<double>(*s.reply_ns - s.write_ns) * 1e-3)
                                   : json(nullptr)},
           {"reply_written_us",
            s.reply_written_ns ? json(static_cast<double>(*s.reply_written_ns - s.write_ns) * 1e-3)
                               : json(nullptr)},
           {"applied_seq", s.applied_seq ? json(*s.applied_seq) : json(nullptr)},
           {"applied_us", s.applied_due_ns
                              ? json(static_cast<double>(*s.applied_due_ns - s.write_ns) * 1e-3)
                              : json(nullptr)}});
    const json doc = {
        {"daemon", daemon},
        {"domain", o.domain},
        {"rate_hz", rate_hz},
        {"axis", o.axis},
        {"setpoint",
         {{"count", shots.size()},
          {"rate_hz", o.rate_hz},
          {"step", o.step},
          {"reference", held.reference},
          {"reference_moving", moving},
          {"applied", to_json(applied)},
          {"reply_round_trip", to_json(reply)},
          {"reply_written", to_json(there)},
          {"reply_way_back", to_json(back)},
          {"reply_split_note",
           "by the Reply's source timestamp (CLOCK_REALTIME at the daemon's "
           "dds_write) mapped onto steady_clock once at the start"},
          {"not_observed", not_observed},
          {"applied_in_late_cycle", applied_late},
          {"rejected", rejected},
          {"first_rejection", first_rejection},
          {"no_reply", no_reply},
          {"late_sends", late_sends},
          {"percentiles", "nearest rank"},
          {"applied_definition", "due_ns of the first sample with the new reference - last_sent()"},
          {"shots", per}}},
        {"telemetry",
         {{"duration_s", wall_s},
          {"samples", w.samples},
          {"batches", w.batches},
          {"samples_per_s", samples_s},
          {"batches_per_s", batches_s},
          {"batch_samples_mean", batch_mean},
          {"batch_samples_min", w.batch_min},
          {"batch_samples_max", w.batch_max},
          {"max_batch_interval_ms", max_interval_ms},
          {"lost", w.sequence.lost()},
          {"gaps", w.sequence.gaps()},
          {"backwards", w.sequence.backwards()},
          {"daemon_dropped", dropped},
          {"data_representation", repr},
          {"bytes_per_sample", bytes_per_sample},
          {"batch_bytes", batch_bytes},
          {"payload_mb_s", mb_s},
          {"bytes_note",
           "CDR layout of the IDL (estimate), encapsulation header included; "
           "no RTPS/UDP/IP headers; MB = 1e6 bytes"}}}};
    std::ofstream f(o.json_file);
    f << doc.dump(2) << "\n";
    if (!f)
      throw client::ClientError(client::kExitUsage,
                                fmt::format("cannot write --json {}", o.json_file));
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"set-point latency and telemetry throughput of a running nanoloopd over DDS"};
  Options o;
  app.add_option("--daemon", o.daemon, "daemon name (default: the only one on the domain)");
  app.add_option("--domain", o.domain, "DDS domain id")->check(CLI::Range(0, 230));
  app.add_option("--axis", o.axis, "axis for the set-points")->capture_default_str();
  app.add_option("--setpoints", o.setpoints, "number of set-points")
      ->check(CLI::Range(1, 1000000))
      ->capture_default_str();
  app.add_option("--rate-hz", o.rate_hz, "set-points per second")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--step", o.step,
                 "distance between the two set-point values (within one cycle's slew)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--duration", o.duration_s, "telemetry window, s")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--timeout", o.timeout_s, "discovery and reply timeout, s")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--json", o.json_file, "write the results here");
  app.add_option(
      "--security", o.security,
      "DDS Security: an operator's identity directory (README \"Securing the lab network\")");
  CLI11_PARSE(app, argc, argv);
  try {
    return run(o);
  } catch (const client::ClientError& e) {
    std::fprintf(stderr, "bench_dds: %s\n", e.what());
    return e.exit_code();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_dds: %s\n", e.what());
    return client::kExitUsage;
  }
}
