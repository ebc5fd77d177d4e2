// `nanoloop serve`: the server (Boost.Beast), the routes and the DDS side (gateway.hpp).
#include "nanoloop/daemon/gateway/gateway.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <sched.h>

#include <algorithm>
#include <atomic>
#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <system_error>
#include <thread>
#include <vector>

#include "nanoloop/daemon/client/axis_info.hpp"
#include "nanoloop/daemon/client/commands.hpp"
#include "nanoloop/daemon/client/detail.hpp"
#include "nanoloop/daemon/dds/protocol.hpp"
#include "nanoloop/daemon/gateway/controller_view.hpp"
#include "nanoloop/daemon/gateway/frame.hpp"
#include "nanoloop/daemon/gateway/http_util.hpp"
#include "nanoloop/daemon/gateway/recordings.hpp"
#include "nanoloop/daemon/trajectory.hpp"

namespace nanoloop::daemon::gateway {

namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
using client::ClientError;
using client::Clock;
using nlohmann::json;
using Request = http::request<http::string_body>;
using Response = http::response<http::string_body>;

constexpr int kMaxConnections = 64;
constexpr std::size_t kQueueFrames = 64;           // per WebSocket connection
constexpr double kMaxBrowserSamplesPerS = 2000.0;  // the default decimation's goal
constexpr std::size_t kMaxSamplesPerFrame = 4096;
constexpr std::uint32_t kMaxDecimate = 1000000;

std::string_view sv(beast::string_view s) { return {s.data(), s.size()}; }

Clock::duration seconds(double s) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

// ---- WebSocket connections -----------------------------------------------------------------

struct Frame {
  std::shared_ptr<const std::string> data;
  bool text = false;
};

/// One WebSocket: frames pushed from any thread wait in a bounded queue (oldest dropped when
/// full) and are written one at a time on the connection's strand.
class WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  /// connections: the gateway's count of open connections, which this one is part of.
  WsSession(tcp::socket&& socket, std::shared_ptr<std::atomic<int>> connections)
      : ws_(std::move(socket)), connections_(std::move(connections)) {
    ++*connections_;
    // A frame goes out when written, not when the previous one is acknowledged (Nagle).
    beast::error_code ec;
    beast::get_lowest_layer(ws_).socket().set_option(tcp::no_delay(true), ec);
  }
  ~WsSession() { --*connections_; }
  WsSession(const WsSession&) = delete;
  WsSession& operator=(const WsSession&) = delete;

  template <class OnOpen>
  void accept(Request req, OnOpen on_open) {
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws_.read_message_max(4096);
    ws_.binary(true);
    ws_.auto_fragment(false);  // a frame is one WebSocket message of one frame
    req_ = std::move(req);
    ws_.async_accept(req_, [self = shared_from_this(), on_open](beast::error_code ec) {
      if (ec) return;
      on_open(self);
      self->read();
    });
  }

  /// Any thread; never blocks on the socket.
  void push(Frame f) {
    std::lock_guard lock(mu_);
    if (closed_) return;
    if (queue_.size() >= kQueueFrames) {
      queue_.pop_front();
      ++dropped_;
    }
    queue_.push_back(std::move(f));
    if (!writing_) {
      writing_ = true;
      asio::post(ws_.get_executor(), [self = shared_from_this()] { self->write_next(); });
    }
  }
  [[nodiscard]] std::uint64_t dropped() const {
    std::lock_guard lock(mu_);
    return dropped_;
  }
  [[nodiscard]] bool closed() const {
    std::lock_guard lock(mu_);
    return closed_;
  }

 private:
  void read() {
    ws_.async_read(in_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) {
        self->close();
        return;
      }
      self->in_.consume(self->in_.size());  // what a viewer sends is not listened to
      self->read();
    });
  }
  void write_next() {
    {
      std::lock_guard lock(mu_);
      if (queue_.empty() || closed_) {
        writing_ = false;
        return;
      }
      current_ = std::move(queue_.front());
      queue_.pop_front();
    }
    ws_.text(current_.text);
    ws_.async_write(asio::buffer(*current_.data),
                    [self = shared_from_this()](beast::error_code ec, std::size_t) {
                      if (ec) {
                        self->close();
                        return;
                      }
                      self->write_next();
                    });
  }
  void close() {
    std::lock_guard lock(mu_);
    closed_ = true;
    queue_.clear();
  }

  websocket::stream<beast::tcp_stream> ws_;
  std::shared_ptr<std::atomic<int>> connections_;
  Request req_;
  beast::flat_buffer in_;
  mutable std::mutex mu_;
  std::deque<Frame> queue_;
  Frame current_;
  bool writing_ = false;
  bool closed_ = false;
  std::uint64_t dropped_ = 0;
};

// ---- the daemons ---------------------------------------------------------------------------

/// What the gateway knows of a daemon from its Status.
struct Setup {
  std::string name;
  double rate_hz = 0.0;
  bool realtime = false;
  bool alive = false;
  std::vector<std::string> axes;
  std::map<std::string, std::pair<std::string, std::string>> units;  // axis: sensor, actuator
  std::vector<nanoloop_msg_AxisState> states;
  std::uint32_t decimated_every = 0;  ///< D of its nanoloop/telemetry_decimated (0: none)
  json status;                        ///< the contract's status object
};

/// One daemon's Telemetry, taken on its own thread and fanned out to its viewers.
///
/// A viewer whose decimation is a multiple of the daemon's D (Status.telemetry_decimated_every)
/// is fed from nanoloop/telemetry_decimated: 1/D of the samples to deserialize, in batches a few
/// ms old. Only while a viewer asks for anything else (full rate, a decimation D does not
/// divide) does the hub hold a reader of the full-rate topic: made when such a viewer comes,
/// deleted when the last one goes. Sequence numbers are the daemon's either way.
class TelemetryHub {
 public:
  struct Viewer {
    std::weak_ptr<WsSession> ws;
    std::uint32_t decimate = 1;
    bool from_decimated = false;  ///< fed from the decimated topic
    bool envelope = false;        ///< frame version 2
    std::string body;
    std::uint32_t n = 0;
    std::vector<FrameEnvelope> env;  ///< per axis, since the last record
    bool env_empty = true;
  };

  /// At most one frame per viewer this often (50 a second, what a browser draws), with every
  /// sample that came in between: the hub wakes once per frame for all its viewers, not once
  /// per DDS message, and a sample waits at most this long in the gateway (not at all when
  /// none came for a period).
  static constexpr auto kFramePeriod = std::chrono::milliseconds(20);

  TelemetryHub(const dds::Participant& p, std::string daemon, std::uint32_t decimated_every)
      : participant_(&p), daemon_(std::move(daemon)), d_(decimated_every) {
    if (d_ > 0) {
      // Made here, so that a DDS error reaches the first viewer; dropped with the last one.
      decimated_ = decimated_reader(p, client::TelemetryRecorder::kClientTelemetryDepth);
    }
    rebuild_waitset();
  }
  ~TelemetryHub() {
    {
      std::lock_guard lock(mu_);
      quit_ = true;
      if (waitset_) waitset_->wake();
    }
    wake_.notify_all();
    if (thread_.joinable()) thread_.join();
  }
  TelemetryHub(const TelemetryHub&) = delete;
  TelemetryHub& operator=(const TelemetryHub&) = delete;

  void add(const std::shared_ptr<WsSession>& ws, std::uint32_t decimate, bool envelope) {
    {
      std::lock_guard lock(mu_);
      Viewer v;
      v.ws = ws;
      v.decimate = decimate;
      v.from_decimated = d_ > 0 && decimate % d_ == 0;
      v.envelope = envelope;
      viewers_.push_back(std::move(v));
      changed_ = true;
      if (waitset_) waitset_->wake();  // the reader this one needs, at once
      // From the first viewer on (before it, the readers would go for want of viewers).
      if (!thread_.joinable()) thread_ = std::thread([this] { run(); });
    }
    wake_.notify_all();
  }
  [[nodiscard]] std::size_t viewers() const {
    std::lock_guard lock(mu_);
    return viewers_.size();
  }

 private:
  static constexpr auto kIdleWait = std::chrono::milliseconds(250);  // closed viewers, readers

  static dds::Reader<nanoloop_msg_TelemetryDecimated> decimated_reader(const dds::Participant& p,
                                                                       std::int32_t depth) {
    dds::Entity topic = dds::create_topic(p, &nanoloop_msg_TelemetryDecimated_desc,
                                          dds::topic::kTelemetryDecimated);
    dds::Qos q = dds::make_qos(dds::QosKind::kTelemetry);
    dds_qset_history(q.get(), DDS_HISTORY_KEEP_LAST, depth);
    const dds::ReaderLimits l = dds::reader_limits(dds::QosKind::kTelemetry);
    dds_qset_resource_limits(q.get(), 4 * depth, l.max_instances, depth);
    dds::Entity r(dds::check(dds_create_reader(p.get(), topic.get(), q.get(), nullptr),
                             "dds_create_reader (decimated telemetry)"));
    return dds::Reader<nanoloop_msg_TelemetryDecimated>(std::move(topic), std::move(r),
                                                        dds::topic::kTelemetryDecimated);
  }

  // Under mu_. The waitset cannot detach: a new one whenever the readers change.
  void rebuild_waitset() {
    waitset_.reset();
    waitset_ = std::make_unique<dds::Waitset>(*participant_);
    if (decimated_.get() != 0) waitset_->attach(decimated_.get());
    if (full_.get() != 0) waitset_->attach(full_.get());
  }
  // Under mu_: each reader exists exactly while a viewer needs it (nobody watching: nothing
  // taken from DDS). A new reader starts its sequence tracking afresh.
  void update_readers() {
    const bool need_full = std::any_of(viewers_.begin(), viewers_.end(),
                                       [](const Viewer& w) { return !w.from_decimated; });
    const bool need_decimated = std::any_of(viewers_.begin(), viewers_.end(),
                                            [](const Viewer& w) { return w.from_decimated; });
    if (!waitset_) rebuild_waitset();
    if (need_full == (full_.get() != 0) && need_decimated == (decimated_.get() != 0)) return;
    waitset_.reset();  // its read conditions before their readers
    if (!need_full) full_ = {};
    if (!need_decimated) decimated_ = {};
    if (need_full && full_.get() == 0) {
      full_ = client::deep_telemetry_reader(*participant_,
                                            client::TelemetryRecorder::kClientTelemetryDepth);
      full_seq_ = {};
    }
    if (need_decimated && decimated_.get() == 0) {
      decimated_ =
          decimated_reader(*participant_, client::TelemetryRecorder::kClientTelemetryDepth);
      decimated_seq_ = {};
    }
    rebuild_waitset();
  }

  // One sample of either source for the viewers of that source; env: its envelope (decimated
  // source) or null (the sample stands for itself).
  void deliver(bool from_decimated, std::uint64_t seq, double t, std::uint64_t due_ns,
               const std::vector<FrameAxis>& axes, const nanoloop_msg_AxisEnvelope* env) {
    for (Viewer& w : viewers_) {
      if (w.from_decimated != from_decimated) continue;
      if (w.envelope) {
        if (w.env.size() != axes.size()) {
          w.env.assign(axes.size(), {});
          w.env_empty = true;
        }
        for (std::size_t a = 0; a < axes.size(); ++a) {
          const FrameAxis& v = axes[a];
          const double own[4] = {v.reference, v.measurement, v.error, v.output};
          for (std::size_t c = 0; c < 4; ++c) {
            const double lo = env ? env[a].lo[c] : own[c], hi = env ? env[a].hi[c] : own[c];
            if (w.env_empty || lo < w.env[a].lo[c]) w.env[a].lo[c] = lo;
            if (w.env_empty || hi > w.env[a].hi[c]) w.env[a].hi[c] = hi;
          }
        }
        w.env_empty = false;
      }
      if (seq % w.decimate != 0) continue;
      append_record(w.body, seq, t, due_ns, axes.data(), axes.size());
      if (w.envelope) {
        append_envelopes(w.body, w.env.data(), w.env.size());
        w.env_empty = true;
      }
      ++w.n;
      if (w.n >= kMaxSamplesPerFrame) flush(w);
    }
  }

  void run() {
    std::vector<FrameAxis> axes;
    const auto values = [&](const auto& seq) {
      axes.clear();
      for (std::uint32_t a = 0; a < seq._length; ++a) {
        const nanoloop_msg_AxisValues& v = seq._buffer[a];
        axes.push_back({v.reference, v.measurement, v.error, v.output, v.excitation,
                        static_cast<std::uint8_t>(v.state),  // the frame's u8
                        v.excitation_active});
      }
    };
    for (;;) {
      dds::Waitset* ws = nullptr;
      {
        std::unique_lock lock(mu_);
        if (quit_) return;
        std::erase_if(viewers_, [](const Viewer& w) {
          const auto v = w.ws.lock();
          return !v || v->closed();
        });
        changed_ = false;
        try {
          update_readers();
        } catch (const dds::DdsError&) {
          // the domain is going away, or no reader now: the viewers wait, tried again below
        }
        // A frame went out less than a period ago: the samples wait in the readers' caches
        // (KEEP_LAST 1024 messages: seconds) until the next one may go.
        if (!viewers_.empty() && Clock::now() < next_frame_) {
          wake_.wait_until(lock, next_frame_, [&] { return quit_ || changed_; });
          continue;
        }
        ws = waitset_.get();
      }
      if (ws == nullptr) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
        continue;
      }
      dds_entity_t ready[2];
      try {
        (void)ws->wait(kIdleWait, ready, 2);
        std::lock_guard lock(mu_);
        if (quit_) return;
        if (decimated_.get() != 0)
          (void)decimated_.take(
              [&](const nanoloop_msg_TelemetryDecimated& t) {
                if (dds::from(t.daemon) != daemon_ || t.decimation != d_) return;
                n_axes_ = t.axis_names._length;
                for (std::uint32_t k = 0; k < t.samples._length; ++k) {
                  const nanoloop_msg_DecimatedSample& s = t.samples._buffer[k];
                  if (s.axes._length != n_axes_ || s.envelope._length != n_axes_ || s.seq % d_ != 0)
                    continue;
                  decimated_seq_.observe(s.seq / d_);
                  values(s.axes);
                  deliver(true, s.seq, s.t, s.due_ns, axes, s.envelope._buffer);
                }
              },
              std::size_t{1} << 20);
        if (full_.get() != 0)
          (void)full_.take(
              [&](const nanoloop_msg_Telemetry& t) {
                if (dds::from(t.daemon) != daemon_) return;
                n_axes_ = t.axis_names._length;
                for (std::uint32_t k = 0; k < t.samples._length; ++k) {
                  const nanoloop_msg_Sample& s = t.samples._buffer[k];
                  if (s.axes._length != n_axes_) continue;
                  full_seq_.observe(s.seq);
                  values(s.axes);
                  deliver(false, s.seq, s.t, s.due_ns, axes, nullptr);
                }
              },
              std::size_t{1} << 20);
        // Every viewer's samples in one frame each, then none for a period: one wake-up per
        // frame for all the viewers.
        bool sent = false;
        for (Viewer& w : viewers_)
          if (w.n > 0) {
            flush(w);
            sent = true;
          }
        if (sent) next_frame_ = Clock::now() + kFramePeriod;
      } catch (const dds::DdsError&) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));  // the domain is going away
      }
    }
  }
  void flush(Viewer& w) {
    const auto ws = w.ws.lock();
    if (ws) {
      FrameHeader h;
      h.n_axes = static_cast<std::uint16_t>(n_axes_);
      h.n_samples = w.n;
      h.decimate = w.decimate;
      h.frames_dropped = ws->dropped();
      h.samples_lost = w.from_decimated ? decimated_seq_.lost() * d_ : full_seq_.lost();
      h.version = w.envelope ? kFrameVersionEnvelope : kFrameVersion;
      ws->push({std::make_shared<const std::string>(make_frame(h, w.body)), false});
    }
    w.body.clear();
    w.n = 0;
  }

  const dds::Participant* participant_;
  std::string daemon_;
  std::uint32_t d_ = 0;  // the daemon's D; 0: it publishes no decimated topic
  dds::Reader<nanoloop_msg_TelemetryDecimated> decimated_;
  dds::Reader<nanoloop_msg_Telemetry> full_;
  std::unique_ptr<dds::Waitset> waitset_;
  bool quit_ = false;
  bool changed_ = false;            ///< a viewer came: its reader now
  Clock::time_point next_frame_{};  ///< no frame before this (kFramePeriod after the last)
  mutable std::mutex mu_;
  std::condition_variable wake_;
  std::vector<Viewer> viewers_;
  client::SequenceTracker decimated_seq_, full_seq_;
  std::uint32_t n_axes_ = 0;
  std::thread thread_;
};

/// The Session that commands one daemon (its lease, request ids, timeouts as the CLI's), shared
/// by every request to it under mu.
struct Control {
  std::mutex mu;
  std::unique_ptr<client::Session> session;
  Clock::time_point last_used{};
};

/// A control session idle this long is closed, which releases the daemon's control lease: the
/// gateway is an operator while it is used, not for as long as it runs.
constexpr auto kControlIdle = std::chrono::seconds(5);

json reply_json(const client::Reply& r) {
  return {{"code", r.code},
          {"result", client::detail::code_name(r.code)},
          {"message", r.message},
          {"request_id", r.request_id}};
}

// The contract's status object from one entry of `nanoloop status --json` (status_json).
json contract_status(const json& d) {
  const auto lat = [](const json& l) {
    return json{{"min_ns", l["min"]},
                {"p50_ns", l["p50"]},
                {"p99_ns", l["p99"]},
                {"p999_ns", l["p999"]},
                {"max_ns", l["max"]}};
  };
  json j = {{"daemon", d["name"]},
            {"rate_hz", d["rate_hz"]},
            {"realtime", d["realtime"]},
            {"alive", d["alive"]},
            {"status_age_s", d["status_age_s"]},
            {"cycles", d["cycles"]},
            {"overruns", d["overruns"]},
            {"trips", d["trips"]},
            {"commands_rejected", d["commands_rejected"]},
            {"telemetry_dropped", d["telemetry_dropped"]},
            {"wake_latency", lat(d["wake_latency_ns"])},
            {"exec_time", lat(d["exec_time_ns"])},
            {"axes", d["axes"]}};
  // The loop-health histograms (README "Status"), as `nanoloop status --json` has them.
  for (const char* k :
       {"wake_latency_histogram", "exec_time_histogram", "telemetry_decimated_every"})
    if (d.contains(k)) j[k] = d[k];
  if (d.contains("lost_reason")) j["lost_reason"] = d["lost_reason"];
  return j;
}

Response make_response(unsigned status, std::string body, const char* type = "application/json") {
  Response res{static_cast<http::status>(status), 11};
  res.set(http::field::server, "nanoloop-serve");
  res.set(http::field::content_type, type);
  res.set(http::field::cache_control, "no-store");
  res.body() = std::move(body);
  res.prepare_payload();
  return res;
}

Response error_response(unsigned status, const std::string& message) {
  return make_response(status, error_body(message));
}

const char* content_type(const std::filesystem::path& p) {
  const std::string e = p.extension().string();
  if (e == ".html") return "text/html; charset=utf-8";
  if (e == ".js" || e == ".mjs") return "text/javascript; charset=utf-8";
  if (e == ".css") return "text/css; charset=utf-8";
  if (e == ".json" || e == ".map") return "application/json";
  if (e == ".svg") return "image/svg+xml";
  if (e == ".png") return "image/png";
  if (e == ".ico") return "image/x-icon";
  return "application/octet-stream";
}

// ---- the gateway ---------------------------------------------------------------------------

class Gateway {
 public:
  Gateway(ServeOptions o, std::string token)
      : o_(std::move(o)), token_(std::move(token)), workers_(4) {
    client::Endpoint watch = o_.endpoint;
    watch.daemon.clear();
    watch.telemetry = true;
    watch_ = std::make_unique<client::Session>(watch);
    info_cache_ = std::make_unique<client::AxisInfoCache>(watch_->participant());
    recordings_ = std::make_unique<Recordings>(o_.endpoint);
    status_thread_ = std::thread([this] { follow_status(); });
  }
  ~Gateway() { shutdown(); }
  /// Ends the requests in progress (a move stops its trajectory), the status thread and the
  /// hubs: before the io_context goes (they post to its connections).
  void shutdown() {
    if (quit_.exchange(true)) return;
    status_thread_.join();
    workers_.join();
    recordings_.reset();  // stops them, removes their files
    std::lock_guard lock(mu_);
    hubs_.clear();
    controls_.clear();
  }
  Gateway(const Gateway&) = delete;
  Gateway& operator=(const Gateway&) = delete;

  /// Answers req; send is called once with the response (maybe from a worker thread).
  void handle(Request&& req, std::function<void(Response)> send);
  /// A WebSocket upgrade: nullopt when accepted (the socket taken), else the refusal.
  /// take_socket is called only when the upgrade is accepted.
  std::optional<Response> upgrade(Request&& req, const std::function<tcp::socket()>& take_socket);

  /// Open HTTP and WebSocket connections (shared: one may outlive the gateway in the io_context).
  std::shared_ptr<std::atomic<int>> connections = std::make_shared<std::atomic<int>>(0);

 private:
  void follow_status();
  [[nodiscard]] std::optional<Response> refuse_unauthorized(const Request& req,
                                                            const Target& t) const;
  Response static_file(const std::vector<std::string>& seg) const;
  [[nodiscard]] Setup setup_of(const std::string& daemon) const;  // HttpError 404
  void check_axis(const Setup& s, const std::string& axis, bool all_allowed) const;
  Control& control(const std::string& daemon);
  Response command(const std::string& daemon, const std::string& axis, const std::string& verb,
                   const std::string& body);
  void wait_for_state(const std::string& daemon, const std::string& axis,
                      nanoloop_msg_CommandKind kind);
  Response move(const std::string& daemon, const std::string& axis, const json& body);
  /// GET .../axes/{a}/controller: the axis's AxisInfo and the design view computed from it.
  Response controller(const std::string& daemon, const std::string& axis);

  ServeOptions o_;
  std::string token_;
  asio::thread_pool workers_;
  std::unique_ptr<client::Session> watch_;  // the status thread's, and the hubs' participant
  std::unique_ptr<client::AxisInfoCache> info_cache_;  // the status thread's; copied to infos_
  std::unique_ptr<Recordings> recordings_;             // POST/GET .../record
  std::thread status_thread_;
  std::atomic<bool> quit_{false};

  mutable std::mutex mu_;
  std::map<std::string, Setup> setups_;
  std::vector<std::weak_ptr<WsSession>> status_viewers_;
  std::map<std::string, std::unique_ptr<TelemetryHub>> hubs_;
  std::map<std::string, std::unique_ptr<Control>> controls_;
  std::map<client::AxisInfoCache::Key, client::AxisInfoCache::Entry> infos_;  // under mu_
};

void Gateway::follow_status() {
  std::map<std::string, std::uint64_t> seen;
  std::map<std::string, bool> lost;
  while (!quit_.load()) {
    try {
      watch_->wait_status(Clock::now() + std::chrono::milliseconds(50));
    } catch (const std::exception&) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    std::vector<std::shared_ptr<const std::string>> info_frames;  // to the status viewers
    try {
      if (info_cache_->poll()) {
        std::lock_guard lock(mu_);
        for (const auto& [key, e] : info_cache_->entries()) {
          const auto it = infos_.find(key);
          if (it == infos_.end() || it->second.revision != e.revision)
            info_frames.push_back(
                std::make_shared<const std::string>(dump(json{{"type", "axis_info"},
                                                              {"daemon", key.first},
                                                              {"axis", key.second},
                                                              {"revision", e.revision},
                                                              {"method", e.info.method}})));
        }
        infos_ = info_cache_->entries();
      }
    } catch (const std::exception&) {
      // the domain is going away
    }
    const Clock::time_point now = Clock::now();
    const json all = client::status_json(*watch_, now);
    std::vector<std::shared_ptr<const std::string>> frames;
    std::map<std::string, Setup> next;
    for (const json& d : all["daemons"]) {
      const std::string name = d["name"];
      const client::DaemonStatus& ds = watch_->daemons().at(name);
      Setup s;
      s.name = name;
      s.rate_hz = ds.rate_hz;
      s.realtime = ds.realtime;
      s.alive = !ds.lost(now);
      s.decimated_every = ds.telemetry_decimated_every;
      for (const client::AxisStatus& a : ds.axes) {
        s.axes.push_back(a.name);
        s.states.push_back(a.state);
        s.units[a.name] = {a.sensor_unit, a.actuator_unit};
      }
      s.status = contract_status(d);
      if (seen[name] != ds.samples) {
        seen[name] = ds.samples;
        json f = s.status;
        f["type"] = "status";
        frames.push_back(std::make_shared<const std::string>(dump(f)));
      }
      if (!s.alive && !lost[name])
        frames.push_back(
            std::make_shared<const std::string>(dump(json{{"type", "lost"}, {"daemon", name}})));
      lost[name] = !s.alive;
      next[name] = std::move(s);
    }
    std::vector<std::shared_ptr<WsSession>> viewers;
    {
      std::lock_guard lock(mu_);
      setups_ = std::move(next);
      std::erase_if(status_viewers_, [&](const std::weak_ptr<WsSession>& w) {
        const auto ws = w.lock();
        if (!ws || ws->closed()) return true;
        viewers.push_back(ws);
        return false;
      });
    }
    frames.insert(frames.end(), info_frames.begin(), info_frames.end());
    for (const auto& ws : viewers)
      for (const auto& f : frames) ws->push({f, true});
    std::lock_guard lock(mu_);
    for (auto& [name, c] : controls_) {
      std::unique_lock busy(c->mu, std::try_to_lock);
      if (busy && c->session && now - c->last_used > kControlIdle) c->session.reset();
    }
  }
}

std::optional<Response> Gateway::refuse_unauthorized(const Request& req, const Target& t) const {
  if (token_.empty()) return std::nullopt;
  std::string given;
  const auto auth = req[http::field::authorization];
  if (sv(auth).starts_with("Bearer "))
    given = std::string(sv(auth).substr(7));
  else if (const auto q = t.query.find("token"); q != t.query.end())
    given = q->second;
  if (!given.empty() && same_secret(given, token_)) return std::nullopt;
  Response r = error_response(
      401, given.empty() ? "token: missing; allowed: Authorization: Bearer TOKEN or ?token=TOKEN "
                           "(the token of nanoloop serve --token-file)"
                         : "token: wrong token; allowed: the token of nanoloop serve --token-file");
  r.set(http::field::www_authenticate, "Bearer");
  return r;
}

Response Gateway::static_file(const std::vector<std::string>& seg) const {
  std::filesystem::path file;
  if (seg.empty()) {
    file = std::filesystem::path(o_.www_dir) / "index.html";
  } else if (seg.size() == 2 && seg[0] == "static") {
    if (!safe_file_name(seg[1]))
      return error_response(404, fmt::format("/static/{}: not a file name ([A-Za-z0-9._-], not "
                                             "starting with '.')",
                                             shown(seg[1])));
    file = std::filesystem::path(o_.www_dir) / seg[1];
  } else if (seg.size() == 3 && seg[0] == "lib" && seg[1] == "dygraphs" &&
             (seg[2] == "dygraph.min.js" || seg[2] == "dygraph.min.css")) {
    file = std::filesystem::path(NANOLOOP_DYGRAPHS_DIR) / seg[2];
  } else {
    return error_response(404, "no such page");
  }
  std::ifstream f(file, std::ios::binary);
  if (!f)
    return error_response(404, fmt::format("{}: not found (the page's directory: {})",
                                           file.filename().string(), o_.www_dir));
  std::stringstream ss;
  ss << f.rdbuf();
  return make_response(200, ss.str(), content_type(file));
}

Setup Gateway::setup_of(const std::string& daemon) const {
  std::lock_guard lock(mu_);
  const auto it = setups_.find(daemon);
  if (it == setups_.end()) {
    std::vector<std::string> names;
    for (const auto& [n, s] : setups_) names.push_back(n);
    throw HttpError(404, fmt::format("daemon: '{}' is not on domain {}; allowed: {}", shown(daemon),
                                     o_.endpoint.domain,
                                     names.empty() ? std::string("(no daemon seen)")
                                                   : fmt::format("{}", fmt::join(names, ", "))));
  }
  return it->second;
}

void Gateway::check_axis(const Setup& s, const std::string& axis, bool all_allowed) const {
  if (all_allowed && axis == dds::kAllAxes) return;
  for (const std::string& a : s.axes)
    if (a == axis) return;
  throw HttpError(
      404, fmt::format("axis: '{}' is not an axis of daemon '{}'; allowed: {}{}", shown(axis),
                       s.name, fmt::join(s.axes, ", "), all_allowed ? ", all" : ""));
}

Control& Gateway::control(const std::string& daemon) {
  std::lock_guard lock(mu_);
  auto& c = controls_[daemon];
  if (!c) c = std::make_unique<Control>();
  return *c;
}

void Gateway::handle(Request&& req, std::function<void(Response)> send) {
  const Target t = parse_target(sv(req.target()));
  const auto& seg = t.segments;
  const auto method = req.method();
  const auto wrong_method = [&](const char* allowed) {
    Response r = error_response(405, fmt::format("method: {} is not allowed here; allowed: {}",
                                                 shown(sv(req.method_string())), allowed));
    r.set(http::field::allow, allowed);
    return r;
  };
  try {
    if (seg.empty() || seg[0] == "static" || seg[0] == "lib") {
      if (method != http::verb::get && method != http::verb::head) return send(wrong_method("GET"));
      return send(static_file(seg));
    }
    if (seg[0] == "ws")
      return send(error_response(400, "a WebSocket endpoint: connect with Upgrade: websocket"));
    if (seg[0] != "api")
      return send(error_response(404, "no such route (README \"Dashboard and HTTP API\")"));
    if (auto r = refuse_unauthorized(req, t)) return send(std::move(*r));
    if (seg.size() < 2 || seg[1] != "setups")
      return send(error_response(404, "no such route: /api/setups is"));
    if (seg.size() == 2) {
      if (method != http::verb::get) return send(wrong_method("GET"));
      json list = json::array();
      std::lock_guard lock(mu_);
      for (const auto& [n, s] : setups_)
        list.push_back({{"daemon", n},
                        {"rate_hz", s.rate_hz},
                        {"realtime", s.realtime},
                        {"alive", s.alive},
                        {"axes", s.axes}});
      return send(make_response(200, dump(json{{"setups", list}, {"domain", o_.endpoint.domain}})));
    }
    const std::string daemon = seg[2];
    if (seg.size() == 4 && seg[3] == "status") {
      if (method != http::verb::get) return send(wrong_method("GET"));
      return send(make_response(200, dump(setup_of(daemon).status)));
    }
    if (seg.size() >= 4 && seg.size() <= 5 && seg[3] == "record") {
      if (seg.size() == 4) {
        if (method != http::verb::post) return send(wrong_method("POST"));
        const Setup s = setup_of(daemon);
        return send(make_response(
            202, dump(recordings_->start(daemon, s.rate_hz, s.axes.size(), req.body()))));
      }
      if (method != http::verb::get) return send(wrong_method("GET"));
      Recordings::Fetch f = recordings_->fetch(daemon, seg[4]);
      if (f.state == Recordings::Fetch::State::kRecording)
        return send(make_response(202, dump(f.status)));
      if (f.state == Recordings::Fetch::State::kFailed)
        return send(make_response(502, dump(f.status)));
      Response r = make_response(200, std::move(f.bytes), "application/x-hdf5");
      r.set(http::field::content_disposition,
            fmt::format("attachment; filename=\"{}\"", f.file_name));
      return send(std::move(r));
    }
    if (seg.size() != 6 || seg[3] != "axes") return send(error_response(404, "no such route"));
    const std::string axis = seg[4], verb = seg[5];
    static const std::vector<std::string> kVerbs = {"arm",  "disarm", "reset",  "stop",  "setpoint",
                                                    "move", "tune",   "select", "limits"};
    if (verb == "controller") {
      if (method != http::verb::get) return send(wrong_method("GET"));
      check_axis(setup_of(daemon), axis, false);
      // The analysis takes milliseconds: off the socket threads.
      asio::post(workers_, [this, daemon, axis, send] {
        try {
          send(controller(daemon, axis));
        } catch (const HttpError& e) {
          send(error_response(e.status(), e.what()));
        } catch (const std::exception& e) {
          send(error_response(500, e.what()));
        }
      });
      return;
    }
    if (std::find(kVerbs.begin(), kVerbs.end(), verb) == kVerbs.end())
      return send(error_response(404, fmt::format("{}: no such action; allowed: controller, {}",
                                                  shown(verb), fmt::join(kVerbs, ", "))));
    if (method != http::verb::post) return send(wrong_method("POST"));
    const Setup s = setup_of(daemon);
    check_axis(s, axis, verb == "arm" || verb == "disarm" || verb == "reset" || verb == "stop");
    // The daemon answers within --timeout (a move: its window): off the socket threads.
    asio::post(workers_, [this, daemon, axis, verb, body = std::move(req.body()), send] {
      try {
        send(command(daemon, axis, verb, body));
      } catch (const HttpError& e) {
        send(error_response(e.status(), e.what()));
      } catch (const ClientError& e) {
        send(error_response(e.exit_code() == client::kExitNoReply ? 504
                            : e.exit_code() == client::kExitUsage ? 400
                                                                  : 502,
                            e.what()));
      } catch (const std::exception& e) {
        send(error_response(500, e.what()));
      }
    });
  } catch (const HttpError& e) {
    send(error_response(e.status(), e.what()));
  }
}

Response Gateway::command(const std::string& daemon, const std::string& axis,
                          const std::string& verb, const std::string& body_text) {
  json body;
  if (verb == "setpoint")
    body = parse_body(body_text, {"value", "velocity"});
  else if (verb == "move")
    body = parse_body(body_text, {"spec", "seconds"});
  else if (verb == "tune")
    body = parse_body(body_text, {"args", "force"});
  else if (verb == "select")
    body = parse_body(body_text, {"yaml", "force"});
  else if (verb == "limits")
    body = parse_body(body_text, {"args"});
  else
    body = parse_body(body_text, {});
  if (verb == "move") return move(daemon, axis, body);

  const auto required_string = [&](const char* key, const char* what) {
    const auto v = string_field(body, key);
    if (!v) throw HttpError(400, fmt::format("{}: missing; allowed: {}", key, what));
    return *v;
  };
  Control& c = control(daemon);
  client::Reply r;
  nanoloop_msg_CommandKind kind = nanoloop_msg_ARM;
  bool wait = false;
  {
    std::lock_guard lock(c.mu);
    if (!c.session) {
      client::Endpoint e = o_.endpoint;
      e.daemon = daemon;
      e.telemetry = true;  // a move's recorder reads on its participant
      c.session = std::make_unique<client::Session>(e);
    }
    c.last_used = Clock::now();
    client::Session& s = *c.session;
    if (verb == "arm" || verb == "disarm" || verb == "reset" || verb == "stop") {
      kind = verb == "arm"      ? nanoloop_msg_ARM
             : verb == "disarm" ? nanoloop_msg_DISARM
             : verb == "reset"  ? nanoloop_msg_RESET_FAULT
                                : nanoloop_msg_STOP_TRAJECTORY;
      r = s.command(kind, axis);
      wait = kind != nanoloop_msg_STOP_TRAJECTORY;
    } else if (verb == "setpoint") {
      const auto value = number_field(body, "value");
      if (!value)
        throw HttpError(400, "value: missing; allowed: a number (the reference, SI units)");
      const auto velocity = number_field(body, "velocity");
      if (velocity && !(*velocity > 0))
        throw HttpError(
            400, fmt::format("velocity: {} is not allowed (> 0, SI units per second)", *velocity));
      r = s.setpoint(axis, *value, velocity);
    } else if (verb == "tune") {
      r = s.command(nanoloop_msg_TUNE, axis,
                    required_string("args", "\"key=value ...\" as `nanoloop tune`"),
                    bool_field(body, "force").value_or(false));
    } else if (verb == "select") {
      r = s.command(nanoloop_msg_SELECT_CONTROLLER, axis,
                    required_string("yaml", "the controller mapping as YAML text (method: ...)"),
                    bool_field(body, "force").value_or(false));
    } else {
      r = s.command(nanoloop_msg_SET_LIMITS, axis,
                    required_string("args", "\"reference=MIN,MAX slew=V\" as `nanoloop limits`"));
    }
  }
  json j = reply_json(r);
  if (r.code != 0) {
    j["error"] = fmt::format("daemon '{}' refused {} {}: {}", daemon, verb, axis, r.message);
    return make_response(409, dump(j));
  }
  // As the CLI: an accepted arm/disarm/reset answers once the Status shows its effect, so that
  // a script's next request finds the axes where this one left them.
  if (wait) {
    wait_for_state(daemon, axis, kind);
  }
  return make_response(200, dump(j));
}

void Gateway::wait_for_state(const std::string& daemon, const std::string& axis,
                             nanoloop_msg_CommandKind kind) {
  const Clock::time_point until = Clock::now() + seconds(o_.endpoint.timeout_s);
  for (;;) {
    const Setup s = setup_of(daemon);
    bool done = true;
    for (std::size_t i = 0; i < s.axes.size(); ++i) {
      if (axis != dds::kAllAxes && s.axes[i] != axis) continue;
      const nanoloop_msg_AxisState st = s.states[i];
      if (kind == nanoloop_msg_ARM) {
        if (st == nanoloop_msg_FAULT)
          throw HttpError(409, fmt::format("daemon '{}': axis {} went to FAULT while arming",
                                           daemon, s.axes[i]));
        done = done && st == nanoloop_msg_RUNNING;
      } else if (kind == nanoloop_msg_DISARM) {
        done = done && (st == nanoloop_msg_DISABLED || st == nanoloop_msg_FAULT);
      } else {
        done = done && st != nanoloop_msg_FAULT;
      }
    }
    if (done) return;
    if (Clock::now() >= until)
      throw HttpError(
          504,
          fmt::format("daemon '{}' accepted {} {}, but its status did not show it within {:g} s",
                      daemon, dds::to_string(kind), axis, o_.endpoint.timeout_s));
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

Response Gateway::move(const std::string& daemon, const std::string& axis, const json& body) {
  const auto spec = string_field(body, "spec");
  if (!spec)
    throw HttpError(
        400,
        "spec: missing; allowed: a trajectory as `nanoloop move` takes (step:amplitude=1e-4, ...)");
  const auto secs = number_field(body, "seconds");
  if (secs && !(*secs > 0 && *secs <= 60))
    throw HttpError(400, fmt::format("seconds: {} is not allowed (0 < seconds <= 60)", *secs));
  const Setup setup = setup_of(daemon);
  Control& c = control(daemon);
  client::Session* s = nullptr;
  {
    std::lock_guard lock(c.mu);
    if (!c.session) {
      client::Endpoint e = o_.endpoint;
      e.daemon = daemon;
      e.telemetry = true;
      c.session = std::make_unique<client::Session>(e);
    }
    s = c.session.get();
    c.last_used = Clock::time_point::max() - kControlIdle;  // not idle while the move runs
    (void)s->wait_for_daemon(s->deadline());
  }
  client::TelemetryRecorder rec(*s, daemon);
  client::MoveRequest m{axis, *spec};
  bool periodic = false;
  try {
    periodic = parse_trajectory(*spec).periodic();
  } catch (const std::exception&) {
    // the daemon refuses it with its own message
  }
  if (secs) (periodic ? m.for_s : m.settle_s) = *secs;
  struct Used {  // idle again from when the move ends, however it ends
    Control& c;
    ~Used() {
      std::lock_guard lock(c.mu);
      c.last_used = Clock::now();
    }
  };
  client::MoveOutcome o;
  {
    const Used used{c};
    o = client::run_move(*s, c.mu, rec, setup.rate_hz, m, {}, [this] { return quit_.load(); });
  }
  json j = {{"reply", reply_json(o.reply)}};
  if (o.reply.code != 0) {
    j["error"] = fmt::format("daemon '{}' refused move {} {}: {}", daemon, axis, shown(*spec),
                             o.reply.message);
    return make_response(409, dump(j));
  }
  j["metrics"] = o.metrics;
  if (!o.result.trips.empty()) j["trips"] = trip_lines(o.result);
  return make_response(200, dump(j));
}

Response Gateway::controller(const std::string& daemon, const std::string& axis) {
  const Setup s = setup_of(daemon);
  check_axis(s, axis, false);
  client::AxisInfoCache::Entry e;
  {
    std::lock_guard lock(mu_);
    const auto it = infos_.find({daemon, axis});
    if (it == infos_.end())
      throw HttpError(503, fmt::format("daemon '{}' has published no AxisInfo for axis {} (yet): "
                                       "a nanoloopd older than that topic, or just started",
                                       daemon, axis));
    e = it->second;
  }
  json j = client::info_json(daemon, axis, e);
  const auto u = s.units.find(axis);
  if (u != s.units.end()) {
    j["sensor_unit"] = u->second.first;
    j["actuator_unit"] = u->second.second;
  }
  try {
    j.update(controller_view(e.info));
  } catch (const std::exception& ex) {
    j["analysis_error"] = ex.what();  // the info stands on its own
  }
  return make_response(200, dump(j));
}

std::optional<Response> Gateway::upgrade(Request&& req,
                                         const std::function<tcp::socket()>& take_socket) {
  const Target t = parse_target(sv(req.target()));
  try {
    if (t.segments.size() != 2 || t.segments[0] != "ws" ||
        (t.segments[1] != "telemetry" && t.segments[1] != "status"))
      return error_response(404, "no such WebSocket: allowed: /ws/telemetry, /ws/status");
    if (auto r = refuse_unauthorized(req, t)) return r;
    if (t.segments[1] == "status") {
      auto ws = std::make_shared<WsSession>(take_socket(), connections);
      ws->accept(std::move(req), [this](const std::shared_ptr<WsSession>& w) {
        std::vector<std::shared_ptr<const std::string>> now;
        {
          std::lock_guard lock(mu_);
          status_viewers_.push_back(w);
          for (const auto& [n, s] : setups_) {
            json f = s.status;
            f["type"] = "status";
            now.push_back(std::make_shared<const std::string>(dump(f)));
          }
        }
        for (const auto& f : now) w->push({f, true});
      });
      return std::nullopt;
    }
    const auto d = t.query.find("daemon");
    if (d == t.query.end()) {
      std::vector<std::string> names;
      std::lock_guard lock(mu_);
      for (const auto& [n, s] : setups_) names.push_back(n);
      throw HttpError(
          400, fmt::format("daemon: missing (?daemon=NAME); allowed: {}", fmt::join(names, ", ")));
    }
    const Setup s = setup_of(d->second);
    std::uint32_t decimate =
        s.rate_hz > kMaxBrowserSamplesPerS
            ? static_cast<std::uint32_t>(std::ceil(s.rate_hz / kMaxBrowserSamplesPerS))
            : 1;
    // The daemon's decimated topic is made for this default: use its D (same goal, 2000/s).
    if (s.decimated_every > 0) decimate = s.decimated_every;
    if (const auto q = t.query.find("decimate"); q != t.query.end()) {
      std::uint64_t v = 0;
      const auto [p, ec] =
          std::from_chars(q->second.data(), q->second.data() + q->second.size(), v);
      if (ec != std::errc() || p != q->second.data() + q->second.size() || v < 1 ||
          v > kMaxDecimate)
        throw HttpError(
            400, fmt::format("decimate: '{}' is not allowed (an integer 1..{}; 1: full rate)",
                             shown(q->second), kMaxDecimate));
      decimate = static_cast<std::uint32_t>(v);
    }
    bool envelope = false;
    if (const auto q = t.query.find("envelope"); q != t.query.end()) {
      if (q->second != "0" && q->second != "1")
        throw HttpError(400, fmt::format("envelope: '{}' is not allowed (0 or 1; 1: frames of "
                                         "version 2 with each record's min/max envelope)",
                                         shown(q->second)));
      envelope = q->second == "1";
    }
    json units = json::object();
    for (const auto& [a, u] : s.units)
      units[a] = {{"sensor_unit", u.first}, {"actuator_unit", u.second}};
    const auto hello = std::make_shared<const std::string>(
        dump(json{{"type", "hello"},
                  {"daemon", s.name},
                  {"axes", s.axes},
                  {"rate_hz", s.rate_hz},
                  {"decimate", decimate},
                  {"units", units},
                  {"frame_version", envelope ? kFrameVersionEnvelope : kFrameVersion}}));
    auto ws = std::make_shared<WsSession>(take_socket(), connections);
    ws->accept(std::move(req), [this, hello, decimate, envelope, name = s.name,
                                d = s.decimated_every](const std::shared_ptr<WsSession>& w) {
      w->push({hello, true});
      std::lock_guard lock(mu_);
      auto& hub = hubs_[name];
      try {
        if (!hub) hub = std::make_unique<TelemetryHub>(watch_->participant(), name, d);
        hub->add(w, decimate, envelope);
      } catch (const dds::DdsError& e) {
        w->push({std::make_shared<const std::string>(
                     dump(json{{"type", "error"}, {"error", e.what()}})),
                 true});
      }
    });
    return std::nullopt;
  } catch (const HttpError& e) {
    return error_response(e.status(), e.what());
  }
}

// ---- HTTP connections ----------------------------------------------------------------------

class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(tcp::socket&& socket, Gateway& gw)
      : stream_(std::move(socket)), gw_(gw), connections_(gw.connections) {
    ++*connections_;
  }
  ~HttpSession() { --*connections_; }
  HttpSession(const HttpSession&) = delete;
  HttpSession& operator=(const HttpSession&) = delete;

  void start() {
    asio::dispatch(stream_.get_executor(), [self = shared_from_this()] { self->read(); });
  }

 private:
  void read() {
    parser_.emplace();
    parser_->body_limit(kMaxBodyBytes);
    parser_->header_limit(static_cast<std::uint32_t>(kMaxHeaderBytes));
    stream_.expires_after(std::chrono::seconds(60));
    http::async_read(
        stream_, buffer_, *parser_,
        [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_read(ec); });
  }
  void on_read(beast::error_code ec) {
    if (ec == http::error::end_of_stream || ec == beast::error::timeout || ec == asio::error::eof) {
      close();
      return;
    }
    if (ec == http::error::body_limit) {
      write(error_response(413, fmt::format("body: larger than {} bytes; allowed: at most {}",
                                            kMaxBodyBytes, kMaxBodyBytes)),
            false);
      return;
    }
    if (ec == http::error::header_limit) {
      write(error_response(431, fmt::format("header: larger than {} bytes; allowed: at most {}",
                                            kMaxHeaderBytes, kMaxHeaderBytes)),
            false);
      return;
    }
    if (ec) {
      if (ec.category() == http::make_error_code(http::error::bad_target).category())
        write(error_response(400, fmt::format("request: not HTTP/1.1 ({})", ec.message())), false);
      else
        close();
      return;
    }
    Request req = parser_->release();
    if (websocket::is_upgrade(req)) {
      stream_.expires_never();
      if (auto refusal = gw_.upgrade(std::move(req), [this] { return stream_.release_socket(); }))
        write(std::move(*refusal), false);
      return;
    }
    const bool keep = req.keep_alive();
    const auto version = req.version();
    gw_.handle(std::move(req), [self = shared_from_this(), keep, version](Response res) {
      res.version(version);
      asio::post(self->stream_.get_executor(),
                 [self, keep, r = std::make_shared<Response>(std::move(res))]() mutable {
                   self->write(std::move(*r), keep);
                 });
    });
  }
  void write(Response res, bool keep) {
    res.keep_alive(keep);
    auto sp = std::make_shared<Response>(std::move(res));
    stream_.expires_after(std::chrono::seconds(30));
    http::async_write(stream_, *sp,
                      [self = shared_from_this(), sp, keep](beast::error_code ec, std::size_t) {
                        if (ec || !keep) {
                          self->close();
                          return;
                        }
                        self->read();
                      });
  }
  void close() {
    beast::error_code ec;
    stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
  }

  beast::tcp_stream stream_;
  Gateway& gw_;
  std::shared_ptr<std::atomic<int>> connections_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

void accept_loop(tcp::acceptor& acceptor, asio::io_context& ioc, Gateway& gw) {
  acceptor.async_accept(asio::make_strand(ioc), [&acceptor, &ioc, &gw](beast::error_code ec,
                                                                       tcp::socket socket) {
    if (ec == asio::error::operation_aborted) return;
    if (!ec) {
      if (gw.connections->load() >= kMaxConnections) {
        // Over the bound: told so at once, and closed (never queued).
        static const std::string body =
            error_body(fmt::format("connections: {0} open; allowed: at most {0}", kMaxConnections));
        static const std::string busy = fmt::format(
            "HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\nConnection: "
            "close\r\nContent-Length: {}\r\n\r\n{}",
            body.size(), body);
        beast::error_code ignored;
        socket.non_blocking(true, ignored);
        (void)socket.write_some(asio::buffer(busy), ignored);
        socket.close(ignored);
      } else {
        std::make_shared<HttpSession>(std::move(socket), gw)->start();
      }
    }
    accept_loop(acceptor, ioc, gw);
  });
}

std::string default_www() {
  if (std::filesystem::exists(NANOLOOP_WWW_SOURCE_DIR)) return NANOLOOP_WWW_SOURCE_DIR;
  return NANOLOOP_WWW_INSTALL_DIR;
}

// Before any thread is made: every later one (Cyclone's, Asio's, the hubs') inherits it.
void keep_off_cpu(int cpu) {
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  if (sched_getaffinity(0, sizeof(allowed), &allowed) != 0)
    throw ClientError(kExitRefusedStart, fmt::format("--keep-off-cpu {}: sched_getaffinity: {}",
                                                     cpu, std::generic_category().message(errno)));
  std::vector<int> cpus;
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(static_cast<std::size_t>(c), &allowed)) cpus.push_back(c);
  if (cpu < 0 || cpu >= CPU_SETSIZE || !CPU_ISSET(static_cast<std::size_t>(cpu), &allowed) ||
      cpus.size() < 2)
    throw ClientError(
        client::kExitUsage,
        fmt::format("--keep-off-cpu {}: not allowed (a CPU this process may use, not the only "
                    "one; allowed: {})",
                    cpu, fmt::join(cpus, ", ")));
  CPU_CLR(static_cast<std::size_t>(cpu), &allowed);
  if (sched_setaffinity(0, sizeof(allowed), &allowed) != 0)
    throw ClientError(kExitRefusedStart, fmt::format("--keep-off-cpu {}: sched_setaffinity: {}",
                                                     cpu, std::generic_category().message(errno)));
}

}  // namespace

void serve(const ServeOptions& options) {
  ServeOptions o = options;
  if (o.keep_off_cpu < -1)
    throw ClientError(
        client::kExitUsage,
        fmt::format("--keep-off-cpu {}: not allowed (a CPU number >= 0)", o.keep_off_cpu));
  if (o.keep_off_cpu >= 0) keep_off_cpu(o.keep_off_cpu);
  if (o.www_dir.empty()) o.www_dir = default_www();
  ListenAddress listen;
  asio::ip::address address;
  try {
    listen = parse_listen(o.listen);
    address = asio::ip::make_address(listen.host);
  } catch (const std::invalid_argument& e) {
    throw ClientError(client::kExitUsage, e.what());
  } catch (const boost::system::system_error&) {
    throw ClientError(
        client::kExitUsage,
        fmt::format("--listen '{}': '{}' is not an IP address; allowed: HOST:PORT with "
                    "a numeric address (127.0.0.1, ::1, 0.0.0.0)",
                    shown(o.listen), shown(listen.host)));
  }
  std::string token;
  if (!o.token_file.empty()) {
    try {
      token = read_token_file(o.token_file);
    } catch (const std::runtime_error& e) {
      throw ClientError(kExitRefusedStart, e.what());
    }
  }
  if (!address.is_loopback() && token.empty())
    throw ClientError(
        kExitRefusedStart,
        fmt::format("--listen {}: not a loopback address, so a token is required; "
                    "refused to start (give --token-file FILE, or listen on 127.0.0.1)",
                    shown(o.listen)));
  asio::io_context ioc{2};
  tcp::acceptor acceptor(ioc);
  try {
    const tcp::endpoint ep(address, listen.port);
    acceptor.open(ep.protocol());
    acceptor.set_option(asio::socket_base::reuse_address(true));
    acceptor.bind(ep);
    acceptor.listen(asio::socket_base::max_listen_connections);
  } catch (const boost::system::system_error& e) {
    throw ClientError(client::kExitUsage,
                      fmt::format("--listen {}: {}", shown(o.listen), e.code().message()));
  }
  Gateway gw(o, token);
  const tcp::endpoint bound = acceptor.local_endpoint();
  const std::string url =
      address.is_v6() ? fmt::format("http://[{}]:{}", bound.address().to_string(), bound.port())
                      : fmt::format("http://{}:{}", bound.address().to_string(), bound.port());
  std::cout << fmt::format("nanoloop serve: listening on {} (DDS domain {}, page from {}); {}\n",
                           url, o.endpoint.domain, o.www_dir,
                           token.empty()
                               ? "loopback: no token required, only this host can connect"
                               : fmt::format("{}: every /api and /ws request needs the token "
                                             "of {} (Authorization: Bearer TOKEN or ?token=TOKEN)",
                                             address.is_loopback() ? "loopback" : "not loopback",
                                             o.token_file))
            << std::flush;
  accept_loop(acceptor, ioc, gw);
  asio::signal_set signals(ioc, SIGINT, SIGTERM);
  signals.async_wait([&](beast::error_code, int) {
    beast::error_code ec;
    acceptor.close(ec);
    ioc.stop();
  });
  std::thread second([&] { ioc.run(); });
  ioc.run();
  second.join();
  gw.shutdown();
  std::cout << "nanoloop serve: stopped\n" << std::flush;
}

}  // namespace nanoloop::daemon::gateway
