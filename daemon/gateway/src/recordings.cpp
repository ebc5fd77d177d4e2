#include "nanoloop/daemon/gateway/recordings.hpp"

#include <fmt/format.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <vector>

#include "nanoloop/daemon/client/axis_info.hpp"
#include "nanoloop/daemon/client/h5_writer.hpp"
#include "nanoloop/daemon/gateway/http_util.hpp"
#include "nanoloop/daemon/version.hpp"

namespace nanoloop::daemon::gateway {

using client::Clock;
using nlohmann::json;

struct Recordings::Recording {
  std::string id, daemon, path;
  double seconds = 0.0;
  std::uint32_t decimate = 1;
  std::atomic<bool> running{true};
  std::atomic<std::uint64_t> samples{0};  ///< kept so far
  std::mutex mu;
  std::string error;  ///< under mu; set when it failed
  std::thread thread;
};

namespace {

/// Bytes per kept sample in the file: seq, and per axis t, due_ns, four doubles and the state.
std::uint64_t bytes_per_sample(std::size_t n_axes) { return 8 + n_axes * (8 + 8 + 4 * 8 + 1); }

std::string make_private_dir() {
  const char* tmp = std::getenv("TMPDIR");
  std::string templ =
      std::string(tmp != nullptr && *tmp != '\0' ? tmp : "/tmp") + "/nanoloop-serve-XXXXXX";
  std::vector<char> buf(templ.begin(), templ.end());
  buf.push_back('\0');
  if (mkdtemp(buf.data()) == nullptr)
    throw std::runtime_error(
        fmt::format("cannot create the recordings directory {}: {}", templ, std::strerror(errno)));
  return buf.data();
}

}  // namespace

Recordings::Recordings(client::Endpoint endpoint, RecordLimits limits)
    : endpoint_(std::move(endpoint)), limits_(limits), dir_(make_private_dir()) {}

Recordings::~Recordings() {
  quit_ = true;
  std::map<std::string, std::shared_ptr<Recording>> all;
  {
    std::lock_guard lock(mu_);
    all.swap(by_daemon_);
  }
  for (auto& [d, r] : all)
    if (r->thread.joinable()) r->thread.join();
  std::error_code ec;
  std::filesystem::remove_all(dir_, ec);
}

json Recordings::start(const std::string& daemon, double rate_hz, std::size_t n_axes,
                       const std::string& body_text) {
  const json body = parse_body(body_text, {"seconds", "decimate"});
  const auto seconds = number_field(body, "seconds");
  if (!seconds)
    throw HttpError(
        400, fmt::format("seconds: missing; allowed: 0 < seconds <= {:g}", limits_.max_seconds));
  if (!(*seconds > 0 && *seconds <= limits_.max_seconds))
    throw HttpError(400, fmt::format("seconds: {} is not allowed (0 < seconds <= {:g})", *seconds,
                                     limits_.max_seconds));
  const double dec = number_field(body, "decimate").value_or(1.0);
  if (!(dec >= 1 && dec <= limits_.max_decimate && std::floor(dec) == dec))
    throw HttpError(400, fmt::format("decimate: {} is not allowed (an integer 1..{}; 1: every "
                                     "sample of the telemetry)",
                                     dec, limits_.max_decimate));
  const auto decimate = static_cast<std::uint32_t>(dec);
  const auto samples = static_cast<std::uint64_t>(std::ceil(*seconds * rate_hz / decimate));
  const std::uint64_t bytes = samples * bytes_per_sample(n_axes);
  if (bytes > limits_.max_bytes)
    throw HttpError(400, fmt::format("seconds: {} at decimate {} is {} samples of {} axes, about "
                                     "{:.1f} MiB; allowed: at most {:.0f} MiB per file (fewer "
                                     "seconds or a larger decimate)",
                                     *seconds, decimate, samples, n_axes,
                                     static_cast<double>(bytes) / (1 << 20),
                                     static_cast<double>(limits_.max_bytes) / (1 << 20)));
  std::lock_guard lock(mu_);
  auto& slot = by_daemon_[daemon];
  if (slot && slot->running)
    throw HttpError(409, fmt::format("record: daemon '{}' is being recorded (id {}, {:g} s); "
                                     "allowed: one recording per daemon at a time",
                                     daemon, slot->id, slot->seconds));
  if (slot) {  // the previous one, finished and not downloaded: replaced
    if (slot->thread.joinable()) slot->thread.join();
    std::error_code ec;
    std::filesystem::remove(slot->path, ec);
  }
  auto r = std::make_shared<Recording>();
  static thread_local std::mt19937_64 rng{std::random_device{}()};
  r->id = fmt::format("{}-{:08x}", ++next_, static_cast<std::uint32_t>(rng()));
  r->daemon = daemon;
  r->path = fmt::format("{}/{}.h5", dir_, r->id);
  r->seconds = *seconds;
  r->decimate = decimate;
  slot = r;
  r->thread = std::thread([this, r] { run(*r); });
  return {{"id", r->id},
          {"daemon", daemon},
          {"seconds", *seconds},
          {"decimate", decimate},
          {"samples", samples},
          {"estimated_bytes", bytes},
          {"url", fmt::format("/api/setups/{}/record/{}", daemon, r->id)}};
}

void Recordings::run(Recording& r) {
  try {
    client::Endpoint e = endpoint_;
    e.daemon = r.daemon;
    e.telemetry = true;
    client::Session s(e);
    const client::DaemonStatus d0 = s.wait_for_daemon(s.deadline());
    client::AxisInfoCache infos(s.participant());
    client::TelemetryRecorder rec(s, r.daemon);
    if (!rec.wait_first(s.deadline()))
      throw std::runtime_error(
          fmt::format("no telemetry from daemon '{}' within {:g} s", r.daemon, e.timeout_s));
    const double dt = d0.rate_hz > 0 ? 1.0 / d0.rate_hz : 0.0;
    client::TelemetryRecord kept;
    client::SequenceTracker seq;  // of every sample received, before decimation
    std::optional<double> t0;
    bool complete = false;
    Clock::time_point last_data = Clock::now();
    std::vector<client::AxisValues> v;
    while (!quit_) {
      client::TelemetryRecord more = rec.drain();
      if (!more.empty()) last_data = Clock::now();
      if (kept.axis_count() == 0 && more.axis_count() > 0)
        kept = client::TelemetryRecord(more.axis_names());
      v.resize(more.axis_count());
      for (std::size_t k = 0; k < more.size(); ++k) {
        if (!t0) t0 = more.t_s(k);
        // Observed first: samples lost just before the end show as the gap to this one.
        seq.observe(more.seq(k));
        if (more.t_s(k) - *t0 > r.seconds - 0.5 * dt) {
          complete = true;
          break;
        }
        if (more.seq(k) % r.decimate != 0) continue;
        for (std::size_t a = 0; a < v.size(); ++a) v[a] = more.axis(k, a);
        (void)kept.push(more.seq(k), more.t_s(k), v.data(), v.size(), more.due_ns(k));
      }
      r.samples = kept.size();
      if (complete) break;
      if (Clock::now() - last_data > std::chrono::duration<double>(e.timeout_s)) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    rec.stop();
    s.poll_status();
    client::H5Metadata meta;
    meta.daemon = r.daemon;
    meta.domain = e.domain;
    meta.rate_hz = d0.rate_hz;
    meta.decimate = r.decimate;
    meta.created_by = "nanoloop serve";
    (void)infos.wait(r.daemon, kept.axis_names().empty() ? "" : kept.axis_names().front(),
                     std::min(s.deadline(), Clock::now() + std::chrono::milliseconds(500)));
    meta.axes = client::h5_axes(kept.axis_names(), r.daemon, d0, s.daemons().at(r.daemon), &infos);
    meta.lost_samples = seq.lost();
    meta.gaps = seq.gaps();
    meta.daemon_telemetry_dropped =
        s.daemons().at(r.daemon).telemetry_dropped - d0.telemetry_dropped;
    meta.complete = complete;
    meta.version = kVersion;
    meta.revision = kGitRevision;
    client::write_h5(kept, r.path, meta);
  } catch (const std::exception& ex) {
    std::lock_guard lock(r.mu);
    r.error = ex.what();
  }
  r.running = false;
}

Recordings::Fetch Recordings::fetch(const std::string& daemon, const std::string& id) {
  std::shared_ptr<Recording> r;
  {
    std::lock_guard lock(mu_);
    const auto it = by_daemon_.find(daemon);
    if (it == by_daemon_.end() || it->second->id != id)
      throw HttpError(404,
                      fmt::format("record: no recording '{}' of daemon '{}' (a finished one "
                                  "is removed once downloaded); allowed: {}",
                                  shown(id), daemon,
                                  it == by_daemon_.end() ? std::string("none") : it->second->id));
    r = it->second;
  }
  Fetch f;
  if (r->running) {
    f.status = {{"id", r->id},
                {"state", "recording"},
                {"seconds", r->seconds},
                {"decimate", r->decimate},
                {"samples", r->samples.load()}};
    return f;
  }
  {
    std::lock_guard lock(r->mu);
    if (!r->error.empty()) {
      f.state = Fetch::State::kFailed;
      f.status = {{"id", r->id}, {"state", "failed"}, {"error", "record: " + r->error}};
    }
  }
  std::lock_guard lock(mu_);
  if (r->thread.joinable()) r->thread.join();
  if (f.state != Fetch::State::kFailed) {
    std::ifstream in(r->path, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    f.bytes = ss.str();
    f.state = Fetch::State::kDone;
    f.file_name = fmt::format("nanoloop-{}-{}.h5", daemon, r->id);
  }
  std::error_code ec;
  std::filesystem::remove(r->path, ec);
  const auto it = by_daemon_.find(daemon);
  if (it != by_daemon_.end() && it->second == r) by_daemon_.erase(it);
  return f;
}

}  // namespace nanoloop::daemon::gateway
