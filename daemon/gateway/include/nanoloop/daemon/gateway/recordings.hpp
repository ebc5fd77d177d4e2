#pragma once
// HDF5 recordings started from the page (README "HTTP API": POST .../record, GET
// .../record/{id}): the gateway records a daemon's telemetry for a number of seconds, every
// decimate-th sample, into a file written by the writer of `nanoloop record --h5` (h5_writer.hpp),
// with the coefficients of its AxisInfo. Bounded: at most max_seconds, at most max_bytes per
// file (estimated before it starts), one recording per daemon at a time (a finished file not yet
// downloaded is replaced by the daemon's next recording). Files live in a private directory
// (mkdtemp, mode 0700) and are removed once downloaded, and with the directory when the gateway
// stops.

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "nanoloop/daemon/client/session.hpp"

namespace nanoloop::daemon::gateway {

struct RecordLimits {
  double max_seconds = 10.0;
  std::uint32_t max_decimate = 1000;
  std::uint64_t max_bytes = std::uint64_t{64} << 20;
};

class Recordings {
 public:
  /// endpoint: the gateway's (domain, timeout, security); its daemon is set per recording.
  /// Creates the private directory (std::runtime_error when it cannot).
  Recordings(client::Endpoint endpoint, RecordLimits limits = {});
  /// Stops the recordings in progress, joins them, removes the directory.
  ~Recordings();
  Recordings(const Recordings&) = delete;
  Recordings& operator=(const Recordings&) = delete;

  /// Starts a recording of daemon (rate_hz, n_axes: from its Status) from body {seconds,
  /// decimate}: {id, seconds, decimate, samples, estimated_bytes, url}. HttpError 400 naming
  /// the field, its value and what is allowed; 409 while the daemon is being recorded.
  [[nodiscard]] nlohmann::json start(const std::string& daemon, double rate_hz, std::size_t n_axes,
                                     const std::string& body);

  struct Fetch {
    enum class State { kRecording, kDone, kFailed } state = State::kRecording;
    nlohmann::json status;  ///< kRecording, kFailed: what to answer
    std::string bytes;      ///< kDone: the file, now removed from the disk
    std::string file_name;  ///< kDone: for Content-Disposition
  };
  /// The recording id of daemon: HttpError 404 when there is none (or it was downloaded).
  [[nodiscard]] Fetch fetch(const std::string& daemon, const std::string& id);

  [[nodiscard]] const std::string& directory() const noexcept { return dir_; }

 private:
  struct Recording;
  void run(Recording& r);

  client::Endpoint endpoint_;
  RecordLimits limits_;
  std::string dir_;
  std::atomic<bool> quit_{false};
  std::mutex mu_;
  std::map<std::string, std::shared_ptr<Recording>> by_daemon_;  // the newest of each daemon
  std::uint64_t next_ = 0;
};

}  // namespace nanoloop::daemon::gateway
