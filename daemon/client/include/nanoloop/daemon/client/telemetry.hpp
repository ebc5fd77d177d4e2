#pragma once
// Telemetry as the `nanoloop` client keeps it: the samples of one daemon in arrival order, the
// loss count from their sequence numbers, and the CSV that `nanoloop record` writes. No Cyclone
// calls here (the DDS side is TelemetryRecorder in session.hpp), so the bookkeeping is testable
// without a daemon.
//
// Sample.seq is consecutive per daemon (nanoloop.idl), so every missing number is a lost sample:
// a best-effort batch that did not arrive, or a sample the daemon dropped from its telemetry ring
// (that one is also counted in Status.telemetry_dropped). A seq lower than the one expected
// means the daemon restarted (or the network reordered): counted apart, and counting restarts
// from it.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "nanoloop.h"  // nanoloop_msg_AxisState
#include "nanoloop/daemon/identify.hpp"

namespace nanoloop::daemon::client {

/// Counts what a stream of sequence numbers says about loss.
class SequenceTracker {
 public:
  void observe(std::uint64_t seq) noexcept;

  [[nodiscard]] std::uint64_t received() const noexcept { return received_; }
  /// Samples missing between the first and the newest seen.
  [[nodiscard]] std::uint64_t lost() const noexcept { return lost_; }
  /// Runs of missing samples (one lost batch is one gap).
  [[nodiscard]] std::uint64_t gaps() const noexcept { return gaps_; }
  /// Samples whose seq went backwards (a restarted daemon, or reordering).
  [[nodiscard]] std::uint64_t backwards() const noexcept { return backwards_; }
  [[nodiscard]] std::optional<std::uint64_t> first() const noexcept { return first_; }
  [[nodiscard]] std::optional<std::uint64_t> last() const noexcept { return last_; }

 private:
  std::optional<std::uint64_t> first_, last_;
  std::uint64_t received_ = 0;
  std::uint64_t lost_ = 0;
  std::uint64_t gaps_ = 0;
  std::uint64_t backwards_ = 0;
};

/// Per-axis values of one sample, in the order of Telemetry.samples[].axes.
struct AxisValues {
  double reference = 0.0;
  double measurement = 0.0;
  double error = 0.0;
  double output = 0.0;
  nanoloop_msg_AxisState state = nanoloop_msg_DISABLED;
  double excitation = 0.0;         ///< the identification excitation d injected (0: none)
  bool excitation_active = false;  ///< a sample of an excitation run (not its fade-out)
};

/// Samples of one daemon, column-wise (a 10 s record at 50 kHz is 500 000 samples).
class TelemetryRecord {
 public:
  TelemetryRecord() = default;
  explicit TelemetryRecord(std::vector<std::string> axis_names)
      : axis_names_(std::move(axis_names)) {}

  [[nodiscard]] const std::vector<std::string>& axis_names() const noexcept { return axis_names_; }
  [[nodiscard]] std::size_t axis_count() const noexcept { return axis_names_.size(); }
  [[nodiscard]] std::size_t size() const noexcept { return t_s_.size(); }
  [[nodiscard]] bool empty() const noexcept { return t_s_.empty(); }
  /// Index of the axis called name in axis_names(), if any.
  [[nodiscard]] std::optional<std::size_t> axis_index(const std::string& name) const;

  /// Appends one sample; axes.size() must be axis_count() (returns false, appending nothing,
  /// otherwise). due_ns: the cycle's deadline (Sample.due_ns; 0 where unknown).
  bool push(std::uint64_t seq, double t_s, const AxisValues* axes, std::size_t n_axes,
            std::uint64_t due_ns = 0);
  /// Appends all of other's samples (same axes; an empty this takes other's axes).
  void append(TelemetryRecord&& other);
  /// Drops samples [0, k).
  void drop_front(std::size_t k);
  /// Keeps samples [0, n).
  void truncate(std::size_t n);

  [[nodiscard]] std::uint64_t seq(std::size_t k) const noexcept { return seq_[k]; }
  [[nodiscard]] double t_s(std::size_t k) const noexcept { return t_s_[k]; }
  /// CLOCK_MONOTONIC of the daemon's host when cycle k was due [ns].
  [[nodiscard]] std::uint64_t due_ns(std::size_t k) const noexcept { return due_ns_[k]; }
  [[nodiscard]] AxisValues axis(std::size_t k, std::size_t a) const noexcept;
  [[nodiscard]] double reference(std::size_t k, std::size_t a) const noexcept { return v(k, a, 0); }
  [[nodiscard]] double measurement(std::size_t k, std::size_t a) const noexcept {
    return v(k, a, 1);
  }
  [[nodiscard]] double error(std::size_t k, std::size_t a) const noexcept { return v(k, a, 2); }
  [[nodiscard]] double output(std::size_t k, std::size_t a) const noexcept { return v(k, a, 3); }
  [[nodiscard]] std::uint8_t state(std::size_t k, std::size_t a) const noexcept {
    return state_[k * axis_count() + a];
  }
  [[nodiscard]] double excitation(std::size_t k, std::size_t a) const noexcept {
    return v(k, a, 4);
  }
  [[nodiscard]] bool excitation_active(std::size_t k, std::size_t a) const noexcept {
    return active_[k * axis_count() + a] != 0;
  }

  /// Loss within this record, from its sequence numbers.
  [[nodiscard]] SequenceTracker sequence() const noexcept;

 private:
  [[nodiscard]] double v(std::size_t k, std::size_t a, std::size_t field) const noexcept {
    return values_[(k * axis_count() + a) * kFields + field];
  }
  std::vector<std::string> axis_names_;
  std::vector<std::uint64_t> seq_;
  std::vector<double> t_s_;
  std::vector<std::uint64_t> due_ns_;
  static constexpr std::size_t kFields = 5;
  std::vector<double>
      values_;  // per sample, per axis: reference, measurement, error, output, excitation
  std::vector<std::uint8_t> state_;   // per sample, per axis
  std::vector<std::uint8_t> active_;  // per sample, per axis: excitation_active
};

/// The CSV of `nanoloop record`: the column names "seq,t_s,x_reference,x_measurement,x_error,
/// x_output,x_state,..." for the given axes (all when empty), then `comments` as '#' lines
/// (source, units, legend), then one line per sample, doubles printed shortest-exact (they read
/// back bit for bit). path "-": standard output. Throws std::runtime_error naming the file.
void write_csv(const TelemetryRecord& r, const std::string& path,
               const std::vector<std::string>& axes = {},
               const std::vector<std::string>& comments = {});

/// One excitation run on one axis, out of the daemon's telemetry: the IdentRecord
/// `nanoloop identify` analyses, as the offline runner records it from the loop.
///
/// Sample.seq counts the loop's cycles (telemetry-decimation 1), so the run's sample n is seq
/// s0 + n, s0 the cycle of its sample 0. s0 is the first excitation_active sample's seq when the
/// sample before it arrived (and was not active). When the telemetry lost the run's first samples,
/// s0 is the offset that makes the d received equal the run's own d (`expected`: the plan played
/// as the loop plays it); more than one such offset (a periodic signal lost for a whole period)
/// cannot be told apart: ambiguous(). A sample lost inside the run is a slot with valid 0, so its
/// period is left out and reported, exactly as the offline runner does for a bad sensor sample.
/// The run ends at sample expected.size() - 1, or early: a sample in its window that is not
/// active (a stop: the fade) or in FAULT (a trip).
class ExcitationCapture {
 public:
  ExcitationCapture(std::size_t axis, std::vector<double> expected);

  /// Samples in arrival order (the recorder's drains, one after the other).
  void add(const TelemetryRecord& r);
  /// The run's first sample is placed.
  [[nodiscard]] bool started() const noexcept { return s0_.has_value(); }
  /// Every sample of the run is decided (received or lost), or it ended early.
  [[nodiscard]] bool done() const noexcept { return done_; }
  [[nodiscard]] bool ended_early() const noexcept { return ended_early_; }
  /// The axis was in FAULT inside the run's window (then ended_early()).
  [[nodiscard]] bool tripped() const noexcept { return tripped_; }
  [[nodiscard]] bool ambiguous() const noexcept { return ambiguous_; }
  /// Samples of the run decided so far (for a progress line), and the lost ones among them.
  [[nodiscard]] std::uint64_t samples() const noexcept { return length_; }
  [[nodiscard]] std::uint64_t lost() const noexcept;
  /// The seq of the run's sample 0 (started() only).
  [[nodiscard]] std::uint64_t first_seq() const noexcept { return s0_.value_or(0); }
  /// Loop time of the sample where the run ended early (or of the last one placed).
  [[nodiscard]] double end_t_s() const noexcept { return end_t_s_; }
  /// samples() samples: d, u = output, y = measurement, valid (received and RUNNING).
  [[nodiscard]] IdentRecord record(double rate_hz) const;

 private:
  struct Pending {
    std::uint64_t seq;
    double t_s;
    AxisValues v;
  };
  void place(std::uint64_t seq, double t_s, const AxisValues& v);
  void align();

  std::size_t axis_;
  std::vector<double> expected_;
  std::optional<std::uint64_t> s0_;
  std::optional<std::uint64_t> prev_;  ///< the newest seq seen before the run's first active one
  bool prev_inactive_ = false;
  std::vector<Pending> pending_;  ///< active samples waiting for the alignment
  std::vector<double> d_, u_, y_;
  std::vector<std::uint8_t> valid_;
  std::uint64_t length_ = 0;  ///< slots decided: [0, length_)
  bool done_ = false, ended_early_ = false, tripped_ = false, ambiguous_ = false;
  double end_t_s_ = 0.0;
};

}  // namespace nanoloop::daemon::client
