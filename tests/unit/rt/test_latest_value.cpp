// LatestValue (seqlock): newest value wins, versions count stores, and a reader racing a writer
// that never pauses only ever accepts whole values.

#include <gtest/gtest.h>

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <thread>

#include "nanoloop/daemon/rt/latest_value.hpp"

namespace nanoloop::daemon::rt {
namespace {

// 40 bytes (5 words, the last one partly padding): several words so a torn copy is possible.
struct Setpoint {
  std::uint64_t seq = 0;
  double position_m = 0.0;
  double velocity_m_s = 0.0;
  std::uint64_t not_seq = ~std::uint64_t{0};
  std::uint32_t axis = 0;
};
Setpoint make(std::uint64_t seq) {
  return {seq, static_cast<double>(seq) * 1e-6, -static_cast<double>(seq), ~seq,
          static_cast<std::uint32_t>(seq % 7)};
}
bool whole(const Setpoint& s) {
  return s.not_seq == ~s.seq && s.position_m == static_cast<double>(s.seq) * 1e-6 &&
         s.velocity_m_s == -static_cast<double>(s.seq) && s.axis == s.seq % 7;
}

static_assert(noexcept(std::declval<LatestValue<Setpoint>&>().store(Setpoint{})));
static_assert(noexcept(std::declval<const LatestValue<Setpoint>&>().load()));

TEST(LatestValue, StartsWithInitialValueAtVersionZero) {
  const LatestValue<Setpoint> v(make(41));
  EXPECT_EQ(v.version(), 0U);
  Setpoint s;
  std::uint64_t version = 99;
  ASSERT_TRUE(v.try_load(s, version));
  EXPECT_EQ(s.seq, 41U);
  EXPECT_EQ(version, 0U);
  EXPECT_EQ(LatestValue<Setpoint>{}.load().seq, 0U);
}

TEST(LatestValue, ReaderSeesTheNewestStoreAndItsVersion) {
  LatestValue<Setpoint> v;
  for (std::uint64_t i = 1; i <= 3; ++i) v.store(make(i));
  EXPECT_EQ(v.version(), 3U);
  const Setpoint s = v.load();
  EXPECT_EQ(s.seq, 3U);
  EXPECT_TRUE(whole(s));
  std::uint64_t version = 0;
  Setpoint t;
  ASSERT_TRUE(v.try_load(t, version, 1));
  EXPECT_EQ(version, 3U);
}

// The writer stores back to back and never waits on the reader inside a burst; the reader must
// never accept a torn value and must see sequence numbers and versions that never go back.
// (Between bursts of 1000 stores the writer waits for one more successful read, so the two
// really overlap even on a loaded machine.)
TEST(LatestValue, ConcurrentReaderNeverAcceptsATornValue) {
  constexpr std::uint64_t kStores = 3'000'000;
  LatestValue<Setpoint> v;
  std::atomic<bool> done{false};
  std::atomic<std::uint64_t> progress{0};
  std::thread writer([&] {
    std::uint64_t seen = 0;
    for (std::uint64_t i = 1; i <= kStores; ++i) {
      if (i % 1000 == 0) {
        while (progress.load(std::memory_order_relaxed) == seen) std::this_thread::yield();
        seen = progress.load(std::memory_order_relaxed);
      }
      v.store(make(i));
    }
    done.store(true, std::memory_order_release);
  });
  std::uint64_t reads = 0;
  std::uint64_t failed_tries = 0;
  std::uint64_t torn = 0;
  std::uint64_t went_back = 0;
  std::uint64_t version_mismatch = 0;
  std::uint64_t last_seq = 0;
  while (!done.load(std::memory_order_acquire)) {
    Setpoint s;
    std::uint64_t version = 0;
    if (!v.try_load(s, version, 1)) {
      ++failed_tries;
      continue;
    }
    ++reads;
    if (!whole(s)) ++torn;
    if (s.seq < last_seq) ++went_back;
    if (version != s.seq) ++version_mismatch;  // store i is version i
    last_seq = s.seq;
    progress.store(reads, std::memory_order_relaxed);
  }
  writer.join();
  EXPECT_EQ(torn, 0U);
  EXPECT_EQ(went_back, 0U);
  EXPECT_EQ(version_mismatch, 0U);
  EXPECT_GE(reads, kStores / 1000 - 1);
  EXPECT_EQ(v.load().seq, kStores);
  std::printf("%llu consistent reads, %llu single attempts lost to the writer\n",
              static_cast<unsigned long long>(reads),
              static_cast<unsigned long long>(failed_tries));
}

}  // namespace
}  // namespace nanoloop::daemon::rt
