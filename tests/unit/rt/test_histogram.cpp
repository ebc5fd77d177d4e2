// Histogram: the bin layout the header documents, then percentiles of distributions whose exact
// nearest-rank percentiles are known, each checked against "true <= reported < true + width of
// the true value's bin" (the documented resolution), and a reader racing the writer.

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <memory>
#include <random>
#include <thread>
#include <vector>

#include "nanoloop/daemon/rt/histogram.hpp"

namespace nanoloop::daemon::rt {
namespace {

using B = HistogramBins;

static_assert(noexcept(std::declval<Histogram&>().record(1)));
static_assert(B::kCount == 3329);

// Exact nearest-rank percentile of a sample: the smallest v with at least p % of values <= v.
std::uint64_t exact_percentile(std::vector<std::uint64_t> v, double p) {
  std::sort(v.begin(), v.end());
  const auto n = static_cast<double>(v.size());
  auto rank = static_cast<std::size_t>(std::ceil(p / 100.0 * n - 1e-7));
  rank = std::clamp<std::size_t>(rank, 1, v.size());
  return v[rank - 1];
}

// The documented resolution: the reported value lies in the true value's bin, at its top.
void expect_within_bin(std::uint64_t reported, std::uint64_t truth, const char* what) {
  const std::size_t b = B::index(truth);
  EXPECT_GE(reported, truth) << what;
  EXPECT_LT(reported, truth + std::max<std::uint64_t>(B::width(b), 1)) << what;
}

TEST(HistogramBins, ExactBelow256NanosecondsThenNarrowerThanOnePart128) {
  for (std::uint64_t v = 0; v < 256; ++v) {
    EXPECT_EQ(B::width(B::index(v)), 1U) << v;
    EXPECT_EQ(B::lowest(B::index(v)), v) << v;
  }
  std::size_t prev = 0;
  for (std::uint64_t v = 1; v < (std::uint64_t{1} << 22); v += 1 + v / 997) {
    const std::size_t b = B::index(v);
    ASSERT_GE(b, prev) << v;  // monotone
    prev = b;
    ASSERT_LE(B::lowest(b), v) << v;
    ASSERT_LT(v, B::lowest(b) + B::width(b)) << v;
    if (v >= 256) {
      ASSERT_LE(B::width(b) * 128, v) << v;  // width <= v / 128
    }
  }
  // Bins tile the range with no gap: each bin starts where the previous ends.
  for (std::size_t b = 1; b < B::kBinned; ++b)
    ASSERT_EQ(B::lowest(b), B::lowest(b - 1) + B::width(b - 1)) << b;
  // The examples the header gives.
  EXPECT_EQ(B::width(B::index(20'000)), 128U);
  EXPECT_EQ(B::width(B::index(100'000)), 512U);
  EXPECT_EQ(B::width(B::index(1'000'000)), 4096U);
  EXPECT_EQ(B::index((std::uint64_t{1} << 32) - 1), B::kBinned - 1);
  EXPECT_EQ(B::index(std::uint64_t{1} << 32), B::kOverflowBin);
}

TEST(Histogram, EmptyReportsZeros) {
  const auto h = std::make_unique<Histogram>();
  EXPECT_EQ(h->count(), 0U);
  EXPECT_EQ(h->min(), 0U);
  EXPECT_EQ(h->max(), 0U);
  EXPECT_EQ(h->mean(), 0.0);
  EXPECT_EQ(h->percentile(50), 0U);
  EXPECT_EQ(h->summary().p999_ns, 0U);
}

TEST(Histogram, SingleValueIsReportedExactlyAtEveryPercentile) {
  const auto h = std::make_unique<Histogram>();
  for (int i = 0; i < 10; ++i) h->record(28'123);  // inside a 128 ns bin
  for (const double p : {0.0, 1.0, 50.0, 99.0, 99.9, 100.0}) EXPECT_EQ(h->percentile(p), 28'123U);
  EXPECT_EQ(h->min(), 28'123U);
  EXPECT_EQ(h->max(), 28'123U);
  EXPECT_DOUBLE_EQ(h->mean(), 28'123.0);
}

// Uniform integers 1..100000 ns, each once: the p-th percentile is exactly p * 1000 ns.
TEST(Histogram, UniformOneTo100000NsPercentilesWithinBinWidth) {
  const auto h = std::make_unique<Histogram>();
  for (std::int64_t v = 1; v <= 100'000; ++v) h->record(v);
  EXPECT_EQ(h->count(), 100'000U);
  EXPECT_EQ(h->min(), 1U);
  EXPECT_EQ(h->max(), 100'000U);
  EXPECT_DOUBLE_EQ(h->mean(), 50'000.5);
  const HistogramSnapshot s = h->snapshot();
  expect_within_bin(s.percentile(50), 50'000, "p50");
  expect_within_bin(s.percentile(99), 99'000, "p99");
  expect_within_bin(s.percentile(99.9), 99'900, "p99.9");
  expect_within_bin(s.percentile(1), 1'000, "p1");
  expect_within_bin(s.percentile(0.1), 100, "p0.1");  // exact region: 100 ns
  EXPECT_EQ(s.percentile(0.1), 100U);
  EXPECT_EQ(s.percentile(100), 100'000U);
}

// 99 % of cycles at 1 us and 1 % at 1 ms: p50 and p99 are the fast value, p99.9 the slow one
// (nearest rank 999 of 1000 lands in the slow group), max exact.
TEST(Histogram, TwoPointDistributionSeparatesAtTheRightRank) {
  const auto h = std::make_unique<Histogram>();
  for (int i = 0; i < 990; ++i) h->record(1'000);
  for (int i = 0; i < 10; ++i) h->record(1'000'000);
  const LatencySummary s = h->summary();
  EXPECT_EQ(s.count, 1000U);
  expect_within_bin(s.p50_ns, 1'000, "p50");
  expect_within_bin(s.p99_ns, 1'000, "p99");
  EXPECT_EQ(s.p999_ns, 1'000'000U);  // the slow bin's top clamps to the max
  EXPECT_EQ(s.max_ns, 1'000'000U);
  EXPECT_EQ(s.min_ns, 1'000U);
  EXPECT_DOUBLE_EQ(s.mean_ns, 0.99 * 1'000 + 0.01 * 1'000'000);
  // A 1001st record, fast: p99 is rank ceil(0.99 * 1001) = 991, and 991 values are now fast.
  h->record(1'000);
  expect_within_bin(h->percentile(99), 1'000, "p99 of 1001");
}

// Random latencies shaped like a wake-up distribution (bulk 15-30 us, a tail to 200 us) against
// the exact percentiles of the same sample.
TEST(Histogram, RandomSampleMatchesExactPercentilesWithinBinWidth) {
  std::mt19937_64 rng(12345);  // fixed seed: the test is deterministic
  std::uniform_int_distribution<std::uint64_t> bulk(15'000, 30'000);
  std::uniform_int_distribution<std::uint64_t> tail(30'000, 200'000);
  std::vector<std::uint64_t> sample;
  const auto h = std::make_unique<Histogram>();
  for (int i = 0; i < 200'000; ++i) {
    const std::uint64_t v = (i % 100 == 0) ? tail(rng) : bulk(rng);
    sample.push_back(v);
    h->record(static_cast<std::int64_t>(v));
  }
  const HistogramSnapshot s = h->snapshot();
  for (const double p : {50.0, 90.0, 99.0, 99.5, 99.9, 99.99}) {
    const std::uint64_t truth = exact_percentile(sample, p);
    SCOPED_TRACE(p);
    expect_within_bin(s.percentile(p), truth, "random");
  }
  EXPECT_EQ(s.percentile(100), *std::max_element(sample.begin(), sample.end()));
  EXPECT_EQ(s.min_ns, *std::min_element(sample.begin(), sample.end()));
}

TEST(Histogram, OverflowAndNegativeValuesAreKeptApart) {
  const auto h = std::make_unique<Histogram>();
  h->record(-5);  // a clock that went back: counted as 0 and as negative
  h->record(10);
  h->record(6'000'000'000);  // 6 s: past the binned range
  EXPECT_EQ(h->negative(), 1U);
  EXPECT_EQ(h->count(), 3U);
  EXPECT_EQ(h->min(), 0U);
  EXPECT_EQ(h->max(), 6'000'000'000U);
  EXPECT_EQ(h->percentile(100), 6'000'000'000U);  // overflow bin reports the exact max
  EXPECT_EQ(h->percentile(50), 10U);
  EXPECT_EQ(h->snapshot().bins[B::kOverflowBin], 1U);
}

TEST(Histogram, ResetForgetsEverything) {
  const auto h = std::make_unique<Histogram>();
  h->record(123);
  h->record(-1);
  h->reset();
  EXPECT_EQ(h->count(), 0U);
  EXPECT_EQ(h->negative(), 0U);
  EXPECT_EQ(h->max(), 0U);
  EXPECT_EQ(h->min(), 0U);
  h->record(77);
  EXPECT_EQ(h->min(), 77U);
  EXPECT_EQ(h->percentile(50), 77U);
}

// A reader snapshotting while the writer records: each snapshot holds every record completed
// before it began (the writer publishes "completed" with release, the reader acquires it first),
// counts only grow from one snapshot to the next, percentiles stay inside the recorded range, and
// the final snapshot is exact.
TEST(Histogram, ReaderRacingTheWriterSeesGrowingSelfConsistentSnapshots) {
  constexpr std::int64_t kRecords = 2'000'000;
  const auto h = std::make_unique<Histogram>();
  std::atomic<std::int64_t> recorded{0};
  std::thread writer([&] {
    for (std::int64_t i = 0; i < kRecords; ++i) {
      h->record(1'000 + (i % 50'000));
      recorded.store(i + 1, std::memory_order_release);
    }
  });
  auto snap = std::make_unique<HistogramSnapshot>();
  std::uint64_t last_count = 0;
  int snapshots = 0;
  int shrank = 0;
  int missing = 0;
  int out_of_range = 0;
  while (recorded.load(std::memory_order_acquire) < kRecords) {
    const auto completed = static_cast<std::uint64_t>(recorded.load(std::memory_order_acquire));
    h->snapshot_into(*snap);
    if (snap->count < last_count) ++shrank;
    if (snap->count < completed) ++missing;
    const std::uint64_t p99 = snap->percentile(99);
    if (snap->count > 0 && (p99 < 1'000 || p99 > 51'000)) ++out_of_range;
    last_count = snap->count;
    ++snapshots;
  }
  writer.join();
  EXPECT_EQ(shrank, 0);
  EXPECT_EQ(missing, 0);
  EXPECT_EQ(out_of_range, 0);
  EXPECT_GT(snapshots, 0);
  h->snapshot_into(*snap);
  EXPECT_EQ(snap->count, static_cast<std::uint64_t>(kRecords));
  EXPECT_EQ(snap->min_ns, 1'000U);
  EXPECT_EQ(snap->max_ns, 50'999U);
}

TEST(CoarseBins, EightPerOctaveExactBelowSixteenAndEveryRecordCountedOnce) {
  // Every value 0..4095 ns once: exact bins of 1 ns below 16, then per octave [2^e, 2^(e+1))
  // eight bins of 2^(e-3) ns, each holding exactly its width of values.
  auto h = std::make_unique<Histogram>();
  for (int v = 0; v < 4096; ++v) h->record(v);
  const std::vector<CoarseBin> bins = coarse_bins(h->snapshot());
  ASSERT_EQ(bins.size(), 16U + 8U * 8U);  // 0..15, then octaves 4..11 (16 ns .. 4095 ns)
  std::uint64_t next = 0, sum = 0;
  for (const CoarseBin& b : bins) {
    EXPECT_EQ(b.lo_ns, next);  // contiguous: every value is in a bin
    const std::uint64_t expect_width =
        b.lo_ns < 16 ? 1 : (std::uint64_t{1} << (63 - __builtin_clzll(b.lo_ns))) / 8;
    EXPECT_EQ(b.width_ns, expect_width) << "bin at " << b.lo_ns;
    EXPECT_EQ(b.count, b.width_ns) << "bin at " << b.lo_ns;
    next = b.lo_ns + b.width_ns;
    sum += b.count;
  }
  EXPECT_EQ(sum, 4096U);
}

TEST(CoarseBins, KeepOnlyNonEmptyBinsAndTheOverflowApart) {
  auto h = std::make_unique<Histogram>();
  h->record(20'000);  // 20 us: octave 14, bins of 2048 ns: [18432, 20480)
  h->record(20'400);
  h->record(std::int64_t{5'000'000'000});  // 5 s: the overflow bin
  const std::vector<CoarseBin> bins = coarse_bins(h->snapshot());
  ASSERT_EQ(bins.size(), 2U);
  EXPECT_EQ(bins[0].lo_ns, 18432U);
  EXPECT_EQ(bins[0].width_ns, 2048U);
  EXPECT_EQ(bins[0].count, 2U);
  EXPECT_EQ(bins[1].lo_ns, HistogramBins::kOverflowFrom);
  EXPECT_EQ(bins[1].width_ns, 0U);
  EXPECT_EQ(bins[1].count, 1U);
}

}  // namespace
}  // namespace nanoloop::daemon::rt
