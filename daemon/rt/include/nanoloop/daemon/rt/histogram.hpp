#pragma once
// Fixed-bin latency histogram in nanoseconds: the RT thread records, anyone reads.
//
// Bins (log-linear, HdrHistogram's layout with 2^7 sub-buckets per octave):
//   v <  256 ns          one bin per nanosecond (exact);
//   256 ns <= v < 2^32   each octave [2^e, 2^(e+1)) split into 128 equal bins of width 2^(e-7),
//                        so a bin is narrower than 1/128 (0.78 %) of any value in it:
//                        20 us -> 128 ns bins, 100 us -> 512 ns, 1 ms -> 4.1 us, 1 s -> 4.2 ms;
//   v >= 2^32 ns (4.29 s) one overflow bin (min/max/mean still exact).
// 3329 bins of 8 bytes: 26 KiB. Negative values (a clock that stepped back) count as 0 and are
// counted apart in negative().
//
// percentile(p) is the nearest-rank percentile: the smallest recorded value v such that at least
// p % of the records are <= v, reported as the top of v's bin, clamped to [min, max]. So it never
// under-reports: true <= reported < true + bin width, and percentile(100) == max exactly.
//
// Threads: one writer (record, reset), any number of readers, no locks. Every field is a
// std::atomic written with relaxed plain stores (single writer: no read-modify-write, so a record
// costs about what it would without atomics). What a reader gets:
//   - each field it reads is a value the writer actually stored (never torn), and counts only
//     grow between resets;
//   - snapshot() copies the bins once and takes count as the sum of the copied bins, so its
//     percentiles are consistent with its own count; records made while the copy runs may be
//     partly in it. min/max/sum are read separately and may include one or more of those
//     in-flight records (mean can be off by them); the sum over bins never exceeds what the
//     writer has recorded.
//   - reset() racing a reader gives the reader a mix of old and new; reset when readers are idle.

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "nanoloop/daemon/rt/cache_line.hpp"

namespace nanoloop::daemon::rt {

/// The figures a report prints (cyclictest's, plus the mean).
struct LatencySummary {
  std::uint64_t count = 0;
  std::uint64_t min_ns = 0;
  std::uint64_t p50_ns = 0;
  std::uint64_t p99_ns = 0;
  std::uint64_t p999_ns = 0;
  std::uint64_t max_ns = 0;
  double mean_ns = 0.0;
};

struct HistogramBins {
  static constexpr unsigned kSubBucketBits = 7;
  static constexpr std::uint64_t kSubBuckets = std::uint64_t{1} << kSubBucketBits;  // 128
  static constexpr unsigned kTopBits = 32;  // values below 2^32 ns are binned
  static constexpr std::uint64_t kOverflowFrom = std::uint64_t{1} << kTopBits;
  static constexpr std::size_t kBinned = (kTopBits - kSubBucketBits + 1) * kSubBuckets;  // 3328
  static constexpr std::size_t kOverflowBin = kBinned;
  static constexpr std::size_t kCount = kBinned + 1;

  /// Bin of a value in ns.
  [[nodiscard]] static constexpr std::size_t index(std::uint64_t v) noexcept {
    if (v < kSubBuckets) return static_cast<std::size_t>(v);
    if (v >= kOverflowFrom) return kOverflowBin;
    const unsigned e = 63U - static_cast<unsigned>(__builtin_clzll(v));  // floor(log2 v) >= 7
    const unsigned shift = e - kSubBucketBits;
    return static_cast<std::size_t>(shift * kSubBuckets + (v >> shift));
  }
  /// Smallest value in bin b.
  [[nodiscard]] static constexpr std::uint64_t lowest(std::size_t b) noexcept {
    if (b < kSubBuckets) return b;
    if (b >= kOverflowBin) return kOverflowFrom;
    const std::uint64_t shift = b / kSubBuckets - 1;
    return (b - shift * kSubBuckets) << shift;
  }
  /// Width of bin b (1 for the exact bins; 0 for the open-ended overflow bin).
  [[nodiscard]] static constexpr std::uint64_t width(std::size_t b) noexcept {
    if (b < kSubBuckets) return 1;
    if (b >= kOverflowBin) return 0;
    return std::uint64_t{1} << (b / kSubBuckets - 1);
  }
};

/// A plain copy of a Histogram, for reports and for arithmetic outside the RT thread.
struct HistogramSnapshot {
  std::array<std::uint64_t, HistogramBins::kCount> bins{};
  std::uint64_t count = 0;  ///< sum of bins
  std::uint64_t sum_ns = 0;
  std::uint64_t min_ns = 0;  ///< 0 when empty
  std::uint64_t max_ns = 0;
  std::uint64_t negative = 0;

  /// Nearest-rank percentile, p in [0, 100] (clamped), 0 when empty. See the header comment.
  [[nodiscard]] std::uint64_t percentile(double p) const noexcept;
  [[nodiscard]] double mean() const noexcept {
    return count == 0 ? 0.0 : static_cast<double>(sum_ns) / static_cast<double>(count);
  }
  [[nodiscard]] LatencySummary summary() const noexcept;
};

/// One bin of coarse_bins(): values in [lo_ns, lo_ns + width_ns); width_ns 0 is the open
/// overflow bin (>= 2^32 ns).
struct CoarseBin {
  std::uint64_t lo_ns = 0;
  std::uint64_t width_ns = 0;
  std::uint64_t count = 0;
};

/// The snapshot's bins merged to 2^kCoarseBits per octave (exact below 2^(kCoarseBits + 1) ns:
/// 8 bins per octave, 9 % wide, at most 241 bins), non-empty ones only, in ascending order. Each
/// fine bin lies wholly inside one coarse bin, so the nearest-rank percentile of the coarse bins
/// is the coarse bin that holds the fine percentile: what Status and the dashboard's histograms
/// show agrees with the p50/p99 beside them. Allocates: not for the RT thread.
inline constexpr unsigned kCoarseBits = 3;
[[nodiscard]] std::vector<CoarseBin> coarse_bins(const HistogramSnapshot& s);

class Histogram {
 public:
  Histogram() noexcept = default;
  Histogram(const Histogram&) = delete;
  Histogram& operator=(const Histogram&) = delete;

  /// Writer only. noexcept, no allocation, no system call: one bin increment and four fields.
  void record(std::int64_t value_ns) noexcept {
    std::uint64_t v = 0;
    if (value_ns < 0) {
      bump(negative_);
    } else {
      v = static_cast<std::uint64_t>(value_ns);
    }
    bump(bins_[HistogramBins::index(v)]);
    count_.store(count_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
    sum_.store(sum_.load(std::memory_order_relaxed) + v, std::memory_order_relaxed);
    if (v < min_.load(std::memory_order_relaxed)) min_.store(v, std::memory_order_relaxed);
    if (v > max_.load(std::memory_order_relaxed)) max_.store(v, std::memory_order_relaxed);
  }

  /// Writer only (or with the writer stopped); see the header comment for readers.
  void reset() noexcept;

  // Readers, any thread.
  [[nodiscard]] std::uint64_t count() const noexcept {
    return count_.load(std::memory_order_relaxed);
  }
  [[nodiscard]] std::uint64_t min() const noexcept {
    const std::uint64_t m = min_.load(std::memory_order_relaxed);
    return m == kEmptyMin ? 0 : m;
  }
  [[nodiscard]] std::uint64_t max() const noexcept { return max_.load(std::memory_order_relaxed); }
  [[nodiscard]] double mean() const noexcept;
  [[nodiscard]] std::uint64_t negative() const noexcept {
    return negative_.load(std::memory_order_relaxed);
  }
  /// Copies the bins (26 KiB) and computes from the copy. Not for the RT thread.
  [[nodiscard]] std::uint64_t percentile(double p) const noexcept;
  [[nodiscard]] HistogramSnapshot snapshot() const noexcept;
  void snapshot_into(HistogramSnapshot& out) const noexcept;
  [[nodiscard]] LatencySummary summary() const noexcept;

 private:
  static constexpr std::uint64_t kEmptyMin = std::numeric_limits<std::uint64_t>::max();

  static void bump(std::atomic<std::uint64_t>& a) noexcept {
    a.store(a.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
  }

  alignas(kCacheLineBytes) std::atomic<std::uint64_t> count_{0};
  std::atomic<std::uint64_t> sum_{0};
  std::atomic<std::uint64_t> min_{kEmptyMin};
  std::atomic<std::uint64_t> max_{0};
  std::atomic<std::uint64_t> negative_{0};
  std::array<std::atomic<std::uint64_t>, HistogramBins::kCount> bins_{};
};

}  // namespace nanoloop::daemon::rt
