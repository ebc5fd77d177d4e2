// SpscRing: FIFO semantics on one thread, then two threads moving millions of sequence-numbered
// items: in order and none lost under back-pressure, and, when the producer never waits, every
// item either arrives (in order) or is counted as dropped, exactly.

#include <gtest/gtest.h>

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <thread>
#include <vector>

#include "nanoloop/daemon/rt/spsc_ring.hpp"

namespace nanoloop::daemon::rt {
namespace {

// A telemetry-like record: the check field catches a slot read while it was being written.
struct Item {
  std::uint64_t seq;
  std::uint64_t check;
  double value;
};
constexpr std::uint64_t check_of(std::uint64_t seq) { return ~seq * 0x9E3779B97F4A7C15ULL; }
Item make_item(std::uint64_t seq) { return {seq, check_of(seq), static_cast<double>(seq) * 0.5}; }

static_assert(std::atomic<std::uint64_t>::is_always_lock_free);
static_assert(SpscRing<Item, 8>::capacity() == 8);
static_assert(noexcept(std::declval<SpscRing<Item, 8>&>().try_push(std::declval<const Item&>())));
static_assert(noexcept(std::declval<SpscRing<Item, 8>&>().try_pop(std::declval<Item&>())));
// Producer's and consumer's indices on different cache lines, slots after both.
static_assert(alignof(SpscRing<Item, 8>) >= kCacheLineBytes);
static_assert(sizeof(SpscRing<Item, 8>) >= 2 * kCacheLineBytes + 8 * sizeof(Item));

TEST(SpscRing, PopFromEmptyFailsAndLeavesOutputUntouched) {
  SpscRing<Item, 4> ring;
  Item out{7, 7, 7.0};
  EXPECT_FALSE(ring.try_pop(out));
  EXPECT_EQ(out.seq, 7U);
  EXPECT_TRUE(ring.empty_approx());
}

TEST(SpscRing, ItemsComeOutInTheOrderTheyWentIn) {
  SpscRing<Item, 8> ring;
  for (std::uint64_t i = 0; i < 5; ++i) EXPECT_TRUE(ring.try_push(make_item(i)));
  EXPECT_EQ(ring.size_approx(), 5U);
  for (std::uint64_t i = 0; i < 5; ++i) {
    Item out{};
    ASSERT_TRUE(ring.try_pop(out));
    EXPECT_EQ(out.seq, i);
    EXPECT_EQ(out.check, check_of(i));
  }
  Item out{};
  EXPECT_FALSE(ring.try_pop(out));
}

TEST(SpscRing, AllSlotsUsableThenFullPushIsDroppedAndCounted) {
  SpscRing<Item, 4> ring;
  for (std::uint64_t i = 0; i < 4; ++i) EXPECT_TRUE(ring.try_push(make_item(i)));
  EXPECT_EQ(ring.size_approx(), 4U);
  EXPECT_FALSE(ring.try_push(make_item(100)));
  EXPECT_FALSE(ring.try_push(make_item(101)));
  EXPECT_EQ(ring.dropped(), 2U);
  EXPECT_EQ(ring.pushed(), 4U);
  // The queued items are intact; the dropped ones are the newest.
  Item out{};
  ASSERT_TRUE(ring.try_pop(out));
  EXPECT_EQ(out.seq, 0U);
  EXPECT_TRUE(ring.try_push(make_item(4)));  // one slot free again
  for (std::uint64_t i = 1; i <= 4; ++i) {
    ASSERT_TRUE(ring.try_pop(out));
    EXPECT_EQ(out.seq, i);
  }
  EXPECT_EQ(ring.dropped(), 2U);
}

TEST(SpscRing, WrapsAroundManyTimesKeepingOrder) {
  SpscRing<Item, 4> ring;
  std::uint64_t next_in = 0;
  std::uint64_t next_out = 0;
  for (int round = 0; round < 10000; ++round) {
    const int n = 1 + round % 4;  // fill levels 1..4 shift the slot phase every round
    for (int k = 0; k < n; ++k) ASSERT_TRUE(ring.try_push(make_item(next_in++)));
    for (int k = 0; k < n; ++k) {
      Item out{};
      ASSERT_TRUE(ring.try_pop(out));
      ASSERT_EQ(out.seq, next_out++);
    }
  }
  EXPECT_EQ(ring.dropped(), 0U);
}

// Back-pressure: the producer retries a refused push, so nothing may be lost or reordered, and
// dropped() must equal the refusals the producer saw.
TEST(SpscRing, TwoThreadsRetryingProducerLosesNothingAndKeepsOrder) {
  constexpr std::uint64_t kItems = 4'000'000;
  SpscRing<Item, 1024> ring;
  std::uint64_t refusals = 0;
  std::thread producer([&] {
    for (std::uint64_t i = 0; i < kItems; ++i) {
      const Item it = make_item(i);
      while (!ring.try_push(it)) ++refusals;
    }
  });
  std::uint64_t expected = 0;
  std::uint64_t bad_check = 0;
  std::uint64_t out_of_order = 0;
  while (expected < kItems) {
    Item out{};
    if (!ring.try_pop(out)) continue;
    if (out.check != check_of(out.seq)) ++bad_check;
    if (out.seq != expected) ++out_of_order;
    expected = out.seq + 1;
  }
  producer.join();
  EXPECT_EQ(expected, kItems);
  EXPECT_EQ(bad_check, 0U);
  EXPECT_EQ(out_of_order, 0U);
  EXPECT_EQ(ring.pushed(), kItems);
  EXPECT_EQ(ring.dropped(), refusals);
  Item out{};
  EXPECT_FALSE(ring.try_pop(out));
}

// Fire and forget (telemetry): the producer never waits on a full ring; it pushes bursts of 1024
// into 256 slots while the consumer is slowed down, so the ring overflows. (Between bursts it
// only waits until the consumer has popped something, so both really run at once.) Every
// sequence number is then either received, in increasing order, or dropped:
// received + dropped == sent, and dropped() == the refusals the producer saw.
TEST(SpscRing, TwoThreadsSlowConsumerDropsAreCountedExactly) {
  constexpr std::uint64_t kItems = 2'000'000;
  constexpr std::uint64_t kBurst = 1024;
  SpscRing<Item, 256> ring;
  std::atomic<bool> done{false};
  std::atomic<std::uint64_t> progress{0};  // items the consumer has taken
  std::uint64_t refusals = 0;
  std::thread producer([&] {
    std::uint64_t seen = 0;
    for (std::uint64_t i = 0; i < kItems; ++i) {
      if (i % kBurst == 0) {
        while (i > 0 && progress.load(std::memory_order_relaxed) == seen) std::this_thread::yield();
        seen = progress.load(std::memory_order_relaxed);
      }
      if (!ring.try_push(make_item(i))) ++refusals;
    }
    done.store(true, std::memory_order_release);
  });
  std::uint64_t received = 0;
  std::uint64_t last = 0;
  std::uint64_t bad_check = 0;
  std::uint64_t not_increasing = 0;
  std::uint64_t gaps = 0;  // where drops happened: a received seq jumping past last + 1
  const auto take = [&](const Item& it) {
    if (it.check != check_of(it.seq)) ++bad_check;
    if (received > 0 && it.seq <= last) ++not_increasing;
    if (received > 0 ? it.seq != last + 1 : it.seq != 0) ++gaps;
    last = it.seq;
    ++received;
    progress.store(received, std::memory_order_relaxed);
  };
  Item out{};
  for (;;) {
    if (ring.try_pop(out)) {
      take(out);
      if (received % 64 == 0) std::this_thread::yield();  // slower than the producer
    } else if (done.load(std::memory_order_acquire)) {
      while (ring.try_pop(out)) take(out);  // whatever the last pushes left
      break;
    }
  }
  producer.join();
  EXPECT_EQ(bad_check, 0U);
  EXPECT_EQ(not_increasing, 0U);
  EXPECT_EQ(ring.dropped(), refusals);
  EXPECT_EQ(received + ring.dropped(), kItems);
  EXPECT_EQ(ring.pushed(), received);
  // The test is only meaningful if the ring did overflow.
  EXPECT_GT(ring.dropped(), 0U) << "consumer kept up; the overflow path was not exercised";
  EXPECT_GT(gaps, 0U);
  std::printf("slow consumer: %llu received, %llu dropped\n",
              static_cast<unsigned long long>(received),
              static_cast<unsigned long long>(ring.dropped()));
}

}  // namespace
}  // namespace nanoloop::daemon::rt
