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
  std::uint8_t state = 0;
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
  [[nodiscard]] double excitation(std::size_t k, std::size_t a) const noexcept { return v(k, a, 4); }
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
  std::vector<double> values_;  // per sample, per axis: reference, measurement, error, output, excitation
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

}  // namespace nanoloop::daemon::client
