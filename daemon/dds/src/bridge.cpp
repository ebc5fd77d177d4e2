#include "nanoloop/daemon/dds/bridge.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <ctime>
#include <vector>

#include "nanoloop/daemon/dds/axis_info.hpp"
#include "nanoloop/daemon/rt/thread_setup.hpp"

namespace nanoloop::daemon::dds {

using Clock = std::chrono::steady_clock;

CommandProducer::CommandProducer(RtLoop& loop)
    : push_([&loop](const Command& c) { return loop.push(c); }) {}

int default_telemetry_batch(double rate_hz, int decimation) noexcept {
  const double published_hz = rate_hz / std::max(1, decimation);
  return std::max(1, static_cast<int>(std::lround(published_hz * 0.010)));
}

int default_decimated_every(double rate_hz, int decimation) noexcept {
  const double published_hz = rate_hz / std::max(1, decimation);
  return std::max(1, static_cast<int>(std::ceil(published_hz / kDecimatedSamplesPerS - 1e-9)));
}

namespace {

std::int64_t thread_cpu_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

// The wire's AxisState (nanoloop.idl) is the loop's, value for value.
constexpr nanoloop_msg_AxisState to_wire(AxisState s) noexcept {
  return static_cast<nanoloop_msg_AxisState>(s);
}
static_assert(
    to_wire(AxisState::kDisabled) == nanoloop_msg_DISABLED &&
        to_wire(AxisState::kArmed) == nanoloop_msg_ARMED &&
        to_wire(AxisState::kRunning) == nanoloop_msg_RUNNING &&
        to_wire(AxisState::kFault) == nanoloop_msg_FAULT,
    "nanoloop.idl's AxisState and the loop's AxisState must list the states in one order");

// One axis of a cycle record as both telemetry topics carry it.
nanoloop_msg_AxisValues wire_values(const AxisRecord& a) noexcept {
  return {a.sample.reference, a.sample.measurement, a.sample.error,     a.sample.output,
          to_wire(a.state),   a.sample.excitation,  a.excitation_active};
}

nanoloop_msg_Latency latency(const rt::LatencySummary& s) noexcept {
  return {s.min_ns, s.p50_ns, s.p99_ns, s.p999_ns, s.max_ns};
}

}  // namespace

// The Telemetry message and its buffers, sized once: a batch is filled in place, no allocation.
struct Bridge::Telemetry {
  std::vector<std::array<char, kMaxName + 1>> names;
  std::vector<nanoloop_msg_Sample> samples;
  std::vector<nanoloop_msg_AxisValues> values;
  std::size_t axes = 0;
  std::size_t count = 0;
  Clock::time_point first{};
  nanoloop_msg_Telemetry msg{};

  Telemetry(const Config& config, std::size_t batch) : axes(config.axes.size()) {
    names.resize(config.axes.size());
    for (std::size_t i = 0; i < names.size(); ++i)
      put_cut(names[i].data(), names[i].size(), config.axes[i].name);
    samples.resize(batch);
    values.resize(batch * axes);
    for (std::size_t k = 0; k < batch; ++k) {
      samples[k].axes._maximum = static_cast<std::uint32_t>(axes);
      samples[k].axes._length = static_cast<std::uint32_t>(axes);
      samples[k].axes._buffer = values.data() + k * axes;
      samples[k].axes._release = false;
    }
    put_cut(msg.daemon, config.name);
    msg.axis_names._maximum = msg.axis_names._length = static_cast<std::uint32_t>(names.size());
    static_assert(sizeof(names[0]) == sizeof(*msg.axis_names._buffer));
    msg.axis_names._buffer = reinterpret_cast<decltype(msg.axis_names._buffer)>(names.data());
    msg.axis_names._release = false;
    msg.samples._maximum = static_cast<std::uint32_t>(batch);
    msg.samples._buffer = samples.data();
    msg.samples._release = false;
  }
  [[nodiscard]] bool full() const noexcept { return count == samples.size(); }
  void add(const CycleRecord& r, std::uint64_t seq) noexcept {
    if (count == 0) first = Clock::now();
    nanoloop_msg_Sample& s = samples[count++];
    s.seq = seq;
    s.t = r.t_s;
    s.due_ns = static_cast<std::uint64_t>(r.due_ns);
    for (std::size_t i = 0; i < axes; ++i) {
      const AxisRecord& a = r.axes[i];
      s.axes._buffer[i] = wire_values(a);
    }
  }
};

// The TelemetryDecimated message, sized once like Telemetry. Every published sample widens the
// envelope; the D-th (seq % D == 0) is added with it, and the envelope starts again.
struct Bridge::Decimated {
  static constexpr std::size_t kCapacity = 256;  // > decimated_max_age at any D >= 1 we publish
  std::vector<std::array<char, kMaxName + 1>> names;
  std::vector<nanoloop_msg_DecimatedSample> samples;
  std::vector<nanoloop_msg_AxisValues> values;
  std::vector<nanoloop_msg_AxisEnvelope> envelopes;
  std::vector<nanoloop_msg_AxisEnvelope> running;  // per axis, since the last one added
  std::size_t axes = 0;
  std::size_t count = 0;
  bool empty_envelope = true;
  std::uint64_t every = 1;
  Clock::time_point first{};
  nanoloop_msg_TelemetryDecimated msg{};

  Decimated(const Config& config, std::uint64_t d) : axes(config.axes.size()), every(d) {
    names.resize(axes);
    for (std::size_t i = 0; i < axes; ++i)
      put_cut(names[i].data(), names[i].size(), config.axes[i].name);
    samples.resize(kCapacity);
    values.resize(kCapacity * axes);
    envelopes.resize(kCapacity * axes);
    running.resize(axes);
    for (std::size_t k = 0; k < kCapacity; ++k) {
      auto& s = samples[k];
      s.axes._maximum = s.axes._length = static_cast<std::uint32_t>(axes);
      s.axes._buffer = values.data() + k * axes;
      s.axes._release = false;
      s.envelope._maximum = s.envelope._length = static_cast<std::uint32_t>(axes);
      s.envelope._buffer = envelopes.data() + k * axes;
      s.envelope._release = false;
    }
    put_cut(msg.daemon, config.name);
    msg.axis_names._maximum = msg.axis_names._length = static_cast<std::uint32_t>(axes);
    static_assert(sizeof(names[0]) == sizeof(*msg.axis_names._buffer));
    msg.axis_names._buffer = reinterpret_cast<decltype(msg.axis_names._buffer)>(names.data());
    msg.axis_names._release = false;
    msg.decimation = static_cast<std::uint32_t>(d);
    msg.samples._maximum = static_cast<std::uint32_t>(kCapacity);
    msg.samples._buffer = samples.data();
    msg.samples._release = false;
  }
  [[nodiscard]] bool full() const noexcept { return count == samples.size(); }
  /// Every published sample; true when it was added (seq % D == 0).
  bool observe(const CycleRecord& r, std::uint64_t seq) noexcept {
    for (std::size_t i = 0; i < axes; ++i) {
      const auto& a = r.axes[i].sample;
      const double v[4] = {a.reference, a.measurement, a.error, a.output};
      nanoloop_msg_AxisEnvelope& e = running[i];
      for (std::size_t c = 0; c < 4; ++c) {
        if (empty_envelope || v[c] < e.lo[c]) e.lo[c] = v[c];
        if (empty_envelope || v[c] > e.hi[c]) e.hi[c] = v[c];
      }
    }
    empty_envelope = false;
    if (seq % every != 0) return false;
    if (count == 0) first = Clock::now();
    nanoloop_msg_DecimatedSample& s = samples[count];
    s.seq = seq;
    s.t = r.t_s;
    s.due_ns = static_cast<std::uint64_t>(r.due_ns);
    for (std::size_t i = 0; i < axes; ++i) {
      const AxisRecord& a = r.axes[i];
      s.axes._buffer[i] = wire_values(a);
      s.envelope._buffer[i] = running[i];
    }
    ++count;
    empty_envelope = true;
    return true;
  }
};

Bridge::Bridge(const Config& config, RtLoop& loop, CommandProducer& producer, BridgeOptions options,
               RecordSink sink)
    : loop_(&loop),
      config_(config),
      options_(std::move(options)),
      sink_(std::move(sink)),
      handler_(
          config, [&loop] { return loop.latest(); }, producer) {
  if (options_.telemetry_decimation < 1)
    throw std::invalid_argument(fmt::format("telemetry decimation {} is not allowed (>= 1)",
                                            options_.telemetry_decimation));
  if (options_.telemetry_batch < 0 ||
      static_cast<std::size_t>(options_.telemetry_batch) > kMaxBatch)
    throw std::invalid_argument(fmt::format("telemetry batch {} is not allowed (0..{}, 0: 10 ms)",
                                            options_.telemetry_batch, kMaxBatch));
  batch_ = options_.telemetry_batch > 0
               ? options_.telemetry_batch
               : std::min(static_cast<int>(kMaxBatch),
                          default_telemetry_batch(config.rate_hz, options_.telemetry_decimation));
  participant_ = make_participant(options_.domain, options_.config_uri);
  setpoints_ = create_request_reader<nanoloop_msg_Setpoint>(participant_, config_.name);
  trajectories_ = create_request_reader<nanoloop_msg_Trajectory>(participant_, config_.name);
  commands_ = create_request_reader<nanoloop_msg_Command>(participant_, config_.name);
  replies_ = create_writer<nanoloop_msg_Reply>(participant_);
  telemetry_writer_ = create_writer<nanoloop_msg_Telemetry>(participant_);
  status_writer_ = create_writer<nanoloop_msg_Status>(participant_);
  info_writer_ = create_writer<nanoloop_msg_AxisInfo>(participant_);
  revision_.assign(config_.axes.size(), 0);
  waitset_ = std::make_unique<Waitset>(participant_);
  waitset_->attach(setpoints_.get());
  waitset_->attach(trajectories_.get());
  waitset_->attach(commands_.get());
  telemetry_ = std::make_unique<Telemetry>(config, static_cast<std::size_t>(batch_));
  if (options_.decimated_every < -1)
    throw std::invalid_argument(fmt::format(
        "decimated telemetry every {} is not allowed (>= 1, 0: off, -1: about {:g} samples/s)",
        options_.decimated_every, kDecimatedSamplesPerS));
  decimated_every_ = options_.decimated_every >= 0
                         ? options_.decimated_every
                         : default_decimated_every(config.rate_hz, options_.telemetry_decimation);
  if (decimated_every_ > 0) {
    decimated_writer_ = create_writer<nanoloop_msg_TelemetryDecimated>(participant_);
    decimated_ = std::make_unique<Decimated>(config, static_cast<std::uint64_t>(decimated_every_));
  }
  wake_snapshot_ = std::make_unique<rt::HistogramSnapshot>();
  exec_snapshot_ = std::make_unique<rt::HistogramSnapshot>();
  if (options_.lease_log) handler_.set_lease_log(options_.lease_log);
  handler_.learner().set_dir(options_.feedforward_dir);
  if (options_.warn) handler_.learner().set_log(options_.warn);
}

Bridge::~Bridge() { stop(); }

void Bridge::start() {
  quit_ = false;
  publish_status();  // at once: a client that waits for the daemon sees it without 100 ms delay
  for (std::size_t i = 0; i < config_.axes.size(); ++i) publish_info(i);
  const auto prioritize = [this](const char* which) {
    if (options_.thread_priority <= 0) return;
    const rt::SetupResult r = rt::set_fifo_priority(options_.thread_priority);
    if (!r.ok())
      warn(fmt::format("DDS {} thread: {} (runs with normal scheduling)", which, r.describe()));
  };
  reader_ = std::thread([this, prioritize] {
    pthread_setname_np(pthread_self(), "nanoloop-dds-rx");
    prioritize("reader");
    reader_main();
  });
  publisher_ = std::thread([this, prioritize] {
    pthread_setname_np(pthread_self(), "nanoloop-dds-tx");
    prioritize("publisher");
    publisher_main();
  });
  // Normal scheduling: a design may take a while and must never hold the reader off its CPU.
  worker_ = std::thread([this] {
    pthread_setname_np(pthread_self(), "nanoloop-design");
    worker_main();
  });
}

void Bridge::stop() {
  handler_.stop();
  quit_ = true;
  if (waitset_) waitset_->wake();
  if (reader_.joinable()) reader_.join();
  {
    const std::lock_guard lock(work_mu_);  // the worker is waiting, or sees quit_ before it does
    work_cv_.notify_all();
  }
  if (worker_.joinable()) worker_.join();
  if (publisher_.joinable()) publisher_.join();
}

Bridge::Counters Bridge::counters() const noexcept {
  return {telemetry_messages_.load(),
          telemetry_samples_.load(),
          decimated_messages_.load(),
          decimated_samples_.load(),
          status_messages_.load(),
          info_messages_.load(),
          replies_sent_.load(),
          write_errors_.load(),
          static_cast<double>(publisher_cpu_ns_.load()) * 1e-9,
          static_cast<double>(reader_cpu_ns_.load()) * 1e-9,
          clients_remembered(),
          clients_evicted_.load()};
}

std::uint64_t Bridge::clients_remembered() const {
  const std::lock_guard lock(clients_mu_);
  return clients_.size();
}

void Bridge::warn(std::string_view what) const {
  if (options_.warn) options_.warn(what);
}

void Bridge::reply(const char* client, std::uint64_t request_id, const Outcome& o) {
  // ~4 KB: one per reader thread, not on its stack
  static thread_local nanoloop_msg_Reply r;
  r = {};
  put_cut(r.daemon, handler_.name());
  const std::string c = from(client);
  put_cut(r.client, c);
  r.request_id = request_id;
  r.code = static_cast<std::int32_t>(o.code);
  // The handler sanitized what it repeats; this is the net under it (and the bound).
  put_cut(r.message, sanitize(o.message, kMaxMessage - 64));
  remember_client(c);
  try {
    replies_.write(r);
    ++replies_sent_;
  } catch (const DdsError& e) {
    ++write_errors_;
    warn(fmt::format("reply {} to '{}': {}", request_id, sanitize(c, kMaxName), e.what()));
  }
}

// The Reply writer keeps an instance per (daemon, client) registered, and so does every reader
// of it: bounded here, the client that asked longest ago is unregistered (forgotten) first.
void Bridge::remember_client(const std::string& client) {
  const std::lock_guard lock(clients_mu_);
  const auto it = std::find(clients_.begin(), clients_.end(), client);
  if (it != clients_.end()) {
    clients_.erase(it);
    clients_.push_back(client);
    return;
  }
  clients_.push_back(client);
  while (clients_.size() > kMaxRememberedClients) {
    nanoloop_msg_Reply key{};
    put_cut(key.daemon, handler_.name());
    put_cut(key.client, clients_.front());
    (void)dds_unregister_instance(replies_.get(), &key);
    clients_.pop_front();
    ++clients_evicted_;
  }
}

bool Bridge::to_worker(DeferredCommand&& d) {
  const std::lock_guard lock(work_mu_);
  if (work_.size() >= options_.worker_queue) return false;
  work_.push_back(std::move(d));
  work_cv_.notify_one();
  return true;
}

void Bridge::judged(const JudgedRequest& r) const {
  if (!options_.on_request) return;
  const std::lock_guard lock(judged_mu_);  // the reader and the worker
  try {
    options_.on_request(r);
  } catch (const std::exception& e) {
    warn(fmt::format("request log: {}", e.what()));
  }
}

void Bridge::reader_main() {
  std::uint64_t rejected_setpoints = 0;
  std::string last_rejection;
  auto last_warn = Clock::now() - std::chrono::seconds(2);
  while (!quit_.load()) {
    dds_entity_t ready[3];
    try {
      (void)waitset_->wait(std::chrono::milliseconds(100), ready, 3);
      // Take from all three whatever woke us: cheap, and no sample waits for the next wake-up.
      setpoints_.take([&](const nanoloop_msg_Setpoint& s) {
        const std::optional<Outcome> o = handler_.on_setpoint(s);
        if (!o) return;
        if (s.client[0] != '\0') reply(s.client, s.request_id, *o);
        if (!o->ok()) {  // in the log too (a streaming program asks no reply): once a second
          ++rejected_setpoints;
          last_rejection = o->message;
        }
      });
      trajectories_.take([&](const nanoloop_msg_Trajectory& t) {
        std::optional<DeferredCommand> d;
        std::optional<Outcome> o = handler_.on_trajectory(t, &d);
        if (d) {  // a move with model-inversion feedforward: its table is designed on the worker
          if (to_worker(std::move(*d))) return;
          o = handler_.refuse(ReplyCode::kBusy,
                              fmt::format("trajectory {}: busy, {} requests are waiting for the "
                                          "design worker: try again",
                                          from(t.axes), options_.worker_queue));
        }
        if (o) {
          reply(t.client, t.request_id, *o);
          judged({"trajectory", from(t.client), t.request_id, from(t.axes), from(t.spec), *o});
        }
      });
      commands_.take([&](const nanoloop_msg_Command& c) {
        std::optional<DeferredCommand> d;
        std::optional<Outcome> o = handler_.on_command(c, &d);
        if (d) {  // tune / select-controller: to the worker, or refused at once
          if (to_worker(std::move(*d))) return;
          o = handler_.refuse(ReplyCode::kBusy,
                              fmt::format("{} {}: busy, {} tune/select requests are waiting for "
                                          "the design worker: try again",
                                          to_string(c.kind), from(c.axis), options_.worker_queue));
        }
        if (o) {
          if (o->ok() && c.kind == nanoloop_msg_SET_LIMITS)
            for (std::size_t i = 0; i < config_.axes.size(); ++i)
              if (config_.axes[i].name == from(c.axis)) publish_info(i);
          reply(c.client, c.request_id, *o);
          const int k = static_cast<int>(c.kind);
          const bool known =
              k >= static_cast<int>(nanoloop_msg_ARM) && k <= static_cast<int>(kLastCommandKind);
          judged({known ? to_string(c.kind) : fmt::format("kind {}", k), from(c.client),
                  c.request_id, from(c.axis), from(c.args), *o});
        }
      });
    } catch (const std::exception& e) {
      warn(fmt::format("DDS reader: {}", e.what()));
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    handler_.expire_lease();
    if (rejected_setpoints > 0 && Clock::now() - last_warn > std::chrono::seconds(1)) {
      warn(
          fmt::format("{} setpoint(s) rejected, the last: {}", rejected_setpoints, last_rejection));
      rejected_setpoints = 0;
      last_warn = Clock::now();
    }
    reader_cpu_ns_.store(thread_cpu_ns(), std::memory_order_relaxed);
  }
}

void Bridge::worker_main() {
  for (;;) {
    DeferredCommand d;
    {
      std::unique_lock lock(work_mu_);
      work_cv_.wait(lock, [&] { return quit_.load() || !work_.empty(); });
      if (work_.empty()) return;  // quit with nothing left: done
      d = std::move(work_.front());
      work_.pop_front();
    }
    if (options_.before_deferred) options_.before_deferred();
    try {
      const Outcome o = handler_.run_deferred(d);  // kStopping once stop() began
      if (o.ok()) publish_info(d.axis);            // before the reply: who reads the reply finds it
      reply(d.client.c_str(), d.request_id, o);
      judged({d.move ? std::string("trajectory") : to_string(d.kind), d.client, d.request_id,
              d.move ? d.axes : config_.axes[d.axis].name, d.args, o});
    } catch (const std::exception& e) {
      warn(fmt::format("design worker: {}", e.what()));
    }
  }
}

void Bridge::publish_info(std::size_t axis) {
  try {
    const std::lock_guard lock(info_mu_);
    const auto m = make_axis_info(config_.name, config_.axes[axis].name, ++revision_[axis],
                                  handler_.info(axis));
    info_writer_.write(m->msg);
    ++info_messages_;
  } catch (const std::exception& e) {
    ++write_errors_;
    warn(fmt::format("axis info {}: {}", config_.axes[axis].name, e.what()));
  }
}

void Bridge::publish_status() {
  const RtStats s = loop_->stats();
  const CycleRecord r = loop_->latest();
  const Config& cfg = config_;
  std::vector<nanoloop_msg_AxisStatus> axes(cfg.axes.size());
  std::string method;
  const hal::Backend& backend = loop_->backend();
  static const std::string kNoUnit;
  const auto unit_of = [](std::span<const hal::ChannelInfo> channels,
                          const std::string& name) -> const std::string& {
    const auto i = hal::find_channel(channels, name);
    return i ? channels[*i].unit : kNoUnit;
  };
  for (std::size_t i = 0; i < cfg.axes.size(); ++i) {
    put_cut(axes[i].name, cfg.axes[i].name);
    axes[i].state = to_wire(r.axes[i].state);
    put_cut(axes[i].fault, to_string(r.axes[i].cause));
    method = handler_.method(i);
    put_cut(axes[i].controller, method);
    put_cut(axes[i].sensor, cfg.axes[i].sensor);
    put_cut(axes[i].sensor_unit, unit_of(backend.inputs(), cfg.axes[i].sensor));
    put_cut(axes[i].actuator, cfg.axes[i].actuator);
    put_cut(axes[i].actuator_unit, unit_of(backend.outputs(), cfg.axes[i].actuator));
    axes[i].reference = r.axes[i].sample.reference;
    axes[i].measurement = r.axes[i].sample.measurement;
    axes[i].output = r.axes[i].sample.output;
  }
  // Learning feedforward (learner.hpp): the buffers the sequences point into live until the
  // write below.
  std::vector<LearningStatus> learning(cfg.axes.size());
  std::vector<std::vector<nanoloop_msg_LearningIteration>> iterations(cfg.axes.size());
  std::vector<std::vector<double>> err_start(cfg.axes.size()), err_kept(cfg.axes.size());
  const auto decimated = [](const std::vector<double>& e, std::vector<double>& out) {
    const std::size_t k = std::max<std::size_t>(1, (e.size() + 1023) / 1024);
    for (std::size_t j = 0; j < e.size(); j += k) out.push_back(e[j]);
  };
  const auto sequence = [](auto& seq, auto& buf) {
    seq._maximum = seq._length = static_cast<std::uint32_t>(buf.size());
    seq._buffer = buf.empty() ? nullptr : buf.data();
    seq._release = false;
  };
  for (std::size_t i = 0; i < cfg.axes.size(); ++i) {
    const LearningStatus& l = learning[i] = handler_.learner().status(i);
    nanoloop_msg_AxisStatus& x = axes[i];
    put_cut(x.learning, l.state);
    put_cut(x.learning_detail, sanitize(l.detail, sizeof(x.learning_detail) - 1));
    put_cut(x.learning_trajectory, sanitize(l.spec, sizeof(x.learning_trajectory) - 1));
    x.learning_freq_hz = l.freq_hz;
    x.learning_period_samples = l.period_samples;
    x.learning_cutoff_hz = l.cutoff_hz;
    x.learning_gain = l.gain;
    x.learning_rho = l.rho;
    x.learning_worst_hz = l.worst_hz;
    x.learning_iteration = l.iterations.empty() ? -1 : l.iterations.back().iteration;
    x.learning_rms_error = l.iterations.empty() ? 0.0 : l.iterations.back().rms_error;
    x.learning_kept_iteration = static_cast<std::int32_t>(l.kept_iteration);
    x.learning_from_kept = l.from_kept;
    const std::size_t first = l.iterations.size() > 201 ? l.iterations.size() - 201 : 0;
    for (std::size_t j = first; j < l.iterations.size(); ++j) {
      const auto& t = l.iterations[j];
      iterations[i].push_back({t.iteration, t.rms_error, t.max_error, t.feedforward_peak,
                               static_cast<std::uint32_t>(t.clipped)});
    }
    decimated(l.error_start, err_start[i]);
    decimated(l.error_kept, err_kept[i]);
    sequence(x.learning_iterations, iterations[i]);
    sequence(x.learning_error_start, err_start[i]);
    sequence(x.learning_error_kept, err_kept[i]);
  }
  nanoloop_msg_Status m{};
  put_cut(m.daemon, cfg.name);
  m.rate_hz = cfg.rate_hz;
  m.realtime = s.realtime;
  m.axes._maximum = m.axes._length = static_cast<std::uint32_t>(axes.size());
  m.axes._buffer = axes.data();
  m.axes._release = false;
  m.cycles = s.cycles;
  m.overruns = s.overruns;
  for (std::size_t c = 1; c < kFaultCauses; ++c) m.trips += s.loop.trips[c];
  m.commands_rejected = handler_.rejected();
  m.telemetry_dropped = s.telemetry_dropped;
  // Percentiles and bins from one snapshot each, so that they agree (histogram.hpp).
  loop_->timing().wake_latency.snapshot_into(*wake_snapshot_);
  loop_->timing().exec_time.snapshot_into(*exec_snapshot_);
  m.wake_latency = latency(wake_snapshot_->summary());
  m.exec_time = latency(exec_snapshot_->summary());
  std::vector<nanoloop_msg_HistogramBin> wake_bins, exec_bins;
  const auto bins = [](const rt::HistogramSnapshot& h, std::vector<nanoloop_msg_HistogramBin>& out,
                       nanoloop_msg_LatencyHistogram& msg) {
    for (const rt::CoarseBin& b : rt::coarse_bins(h)) out.push_back({b.lo_ns, b.width_ns, b.count});
    msg.count = h.count;
    msg.bins._maximum = msg.bins._length = static_cast<std::uint32_t>(out.size());
    msg.bins._buffer = out.data();
    msg.bins._release = false;
  };
  bins(*wake_snapshot_, wake_bins, m.wake_latency_histogram);
  bins(*exec_snapshot_, exec_bins, m.exec_time_histogram);
  m.telemetry_decimated_every = static_cast<std::uint32_t>(decimated_every_);
  try {
    status_writer_.write(m);
    ++status_messages_;
  } catch (const DdsError& e) {
    ++write_errors_;
    warn(fmt::format("status: {}", e.what()));
  }
}

void Bridge::publisher_main() {
  Telemetry& tm = *telemetry_;
  const auto decimation = static_cast<std::uint64_t>(options_.telemetry_decimation);
  auto next_status = Clock::now() + options_.status_period;
  const auto flush = [&] {
    if (tm.count == 0) return;
    tm.msg.samples._length = static_cast<std::uint32_t>(tm.count);
    const dds_return_t rc = telemetry_writer_.try_write(tm.msg);
    if (rc < 0) {
      ++write_errors_;
      warn(fmt::format("telemetry: dds_write: {}", dds_strretcode(rc)));
    } else {
      ++telemetry_messages_;
      telemetry_samples_ += tm.count;
    }
    tm.count = 0;
  };
  Decimated* dm = decimated_.get();
  const auto flush_decimated = [&] {
    if (dm == nullptr || dm->count == 0) return;
    dm->msg.samples._length = static_cast<std::uint32_t>(dm->count);
    const dds_return_t rc = decimated_writer_.try_write(dm->msg);
    if (rc < 0) {
      ++write_errors_;
      warn(fmt::format("decimated telemetry: dds_write: {}", dds_strretcode(rc)));
    } else {
      ++decimated_messages_;
      decimated_samples_ += dm->count;
    }
    dm->count = 0;
  };
  const auto drain = [&] {
    bool any = false;
    CycleRecord r;
    while (loop_->pop(r)) {
      any = true;
      if (sink_) sink_(r);
      handler_.learner().on_record(r);
      if (r.cycle % decimation != 0) continue;
      tm.add(r, r.cycle / decimation);
      if (tm.full()) flush();
      if (dm != nullptr && dm->observe(r, r.cycle / decimation) && dm->full()) flush_decimated();
    }
    return any;
  };
  while (!quit_.load()) {
    const bool any = drain();
    const auto now = Clock::now();
    if (tm.count > 0 && now - tm.first > options_.batch_max_age) flush();
    if (dm != nullptr && dm->count > 0 && now - dm->first >= options_.decimated_max_age)
      flush_decimated();
    if (now >= next_status) {
      publish_status();
      next_status += options_.status_period;
      if (next_status < now) next_status = now + options_.status_period;
    }
    publisher_cpu_ns_.store(thread_cpu_ns(), std::memory_order_relaxed);
    if (!any) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  drain();
  flush();
  flush_decimated();
  publish_status();
  publisher_cpu_ns_.store(thread_cpu_ns(), std::memory_order_relaxed);
}

}  // namespace nanoloop::daemon::dds
