#include "nanoloop/daemon/rt/histogram.hpp"

#include <algorithm>
#include <cmath>

namespace nanoloop::daemon::rt {

std::uint64_t HistogramSnapshot::percentile(double p) const noexcept {
  if (count == 0) return 0;
  if (!(p > 0.0)) return min_ns;  // also catches NaN
  if (p >= 100.0) return max_ns;
  // Nearest rank, 1-based. The small offset keeps p * count / 100 that is an integer in exact
  // arithmetic (99.9 % of 1000) from rounding up to the next rank through binary fractions.
  const double exact = p * static_cast<double>(count) / 100.0;
  auto rank = static_cast<std::uint64_t>(std::ceil(exact - 1e-7));
  rank = std::clamp<std::uint64_t>(rank, 1, count);
  std::uint64_t seen = 0;
  for (std::size_t b = 0; b < bins.size(); ++b) {
    seen += bins[b];
    if (seen >= rank) {
      if (b == HistogramBins::kOverflowBin) return max_ns;
      const std::uint64_t top = HistogramBins::lowest(b) + HistogramBins::width(b) - 1;
      return std::clamp(top, min_ns, std::max(min_ns, max_ns));
    }
  }
  return max_ns;  // unreachable while count is the sum of bins
}

LatencySummary HistogramSnapshot::summary() const noexcept {
  LatencySummary s;
  s.count = count;
  s.min_ns = min_ns;
  s.p50_ns = percentile(50.0);
  s.p99_ns = percentile(99.0);
  s.p999_ns = percentile(99.9);
  s.max_ns = max_ns;
  s.mean_ns = mean();
  return s;
}

std::vector<CoarseBin> coarse_bins(const HistogramSnapshot& s) {
  constexpr std::uint64_t kExact = std::uint64_t{1} << (kCoarseBits + 1);  // 16: one per ns
  std::vector<CoarseBin> out;
  for (std::size_t b = 0; b < s.bins.size(); ++b) {
    if (s.bins[b] == 0) continue;
    CoarseBin c;
    if (b == HistogramBins::kOverflowBin) {
      c = {HistogramBins::kOverflowFrom, 0, 0};
    } else {
      const std::uint64_t v = HistogramBins::lowest(b);
      if (v < kExact) {
        c = {v, 1, 0};
      } else {
        const unsigned e = 63U - static_cast<unsigned>(__builtin_clzll(v));
        const unsigned shift = e - kCoarseBits;
        c = {(v >> shift) << shift, std::uint64_t{1} << shift, 0};
      }
    }
    if (out.empty() || out.back().lo_ns != c.lo_ns) out.push_back(c);
    out.back().count += s.bins[b];
  }
  return out;
}

void Histogram::reset() noexcept {
  for (auto& b : bins_) b.store(0, std::memory_order_relaxed);
  count_.store(0, std::memory_order_relaxed);
  sum_.store(0, std::memory_order_relaxed);
  min_.store(kEmptyMin, std::memory_order_relaxed);
  max_.store(0, std::memory_order_relaxed);
  negative_.store(0, std::memory_order_relaxed);
}

double Histogram::mean() const noexcept {
  const std::uint64_t n = count();
  return n == 0
             ? 0.0
             : static_cast<double>(sum_.load(std::memory_order_relaxed)) / static_cast<double>(n);
}

void Histogram::snapshot_into(HistogramSnapshot& out) const noexcept {
  std::uint64_t n = 0;
  for (std::size_t b = 0; b < bins_.size(); ++b) {
    out.bins[b] = bins_[b].load(std::memory_order_relaxed);
    n += out.bins[b];
  }
  out.count = n;
  out.sum_ns = sum_.load(std::memory_order_relaxed);
  out.min_ns = min();
  out.max_ns = max();
  out.negative = negative();
}

HistogramSnapshot Histogram::snapshot() const noexcept {
  HistogramSnapshot s;
  snapshot_into(s);
  return s;
}

std::uint64_t Histogram::percentile(double p) const noexcept { return snapshot().percentile(p); }

LatencySummary Histogram::summary() const noexcept { return snapshot().summary(); }

}  // namespace nanoloop::daemon::rt
