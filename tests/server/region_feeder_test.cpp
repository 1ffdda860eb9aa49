// The region feeder: each region's work runs in posting order and never two items of one region at once
// (the oracle: a per-region log, and a per-region "inside" flag that two concurrent items would trip),
// different regions run in parallel, a claim waits for the region's running item and hands back the rest
// in order, the bound refuses what does not fit, and discard / drain / the destructor end cleanly.
#include "dnmap/server/region_feeder.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <future>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

namespace dnmap::server {
namespace {

using namespace std::chrono_literals;

TEST(RegionFeeder, EachRegionInOrderAndNeverTwiceAtOnce) {
  constexpr int kRegions = 5, kItems = 200;
  std::mutex log_mutex;
  std::map<int, std::vector<int>> log;
  std::atomic<int> inside[kRegions] = {};
  std::atomic<int> overlaps{0}, parallel{0}, busy{0};
  {
    RegionFeeder feeder(3, 1'000'000);
    for (int i = 0; i < kItems; ++i) {
      const int r = i % kRegions;
      ASSERT_TRUE(feeder.try_post({r, 0}, [&, r, i] {
        if (inside[r]++ != 0) ++overlaps;
        if (++busy > 1) ++parallel;
        std::this_thread::sleep_for(100us);
        {
          std::lock_guard lock(log_mutex);
          log[r].push_back(i);
        }
        --busy;
        --inside[r];
      }, 1));
    }
    feeder.drain();
    EXPECT_EQ(feeder.queued(), 0u);
    EXPECT_EQ(feeder.failures(), 0u);
  }
  EXPECT_EQ(overlaps.load(), 0);
  EXPECT_GT(parallel.load(), 0) << "three threads never ran two regions at once";
  for (int r = 0; r < kRegions; ++r) {
    ASSERT_EQ(log[r].size(), static_cast<size_t>(kItems / kRegions));
    for (size_t k = 0; k < log[r].size(); ++k) EXPECT_EQ(log[r][k], static_cast<int>(k) * kRegions + r);
  }
}

TEST(RegionFeeder, AClaimWaitsForTheRunningItemAndReturnsTheQueuedOnesInOrder) {
  RegionFeeder feeder(1, 100);
  std::promise<void> started, release;
  auto released = release.get_future().share();
  std::atomic<bool> first_done{false};
  std::vector<int> ran;
  ASSERT_TRUE(feeder.try_post({1, 1}, [&] {
    started.set_value();
    released.wait();
    first_done = true;
  }, 1));
  started.get_future().wait();
  // Queued behind the running item (one thread): two of region (1,1), one of (2,2).
  ASSERT_TRUE(feeder.try_post({1, 1}, [&] { ran.push_back(2); }, 1));
  ASSERT_TRUE(feeder.try_post({2, 2}, [&] { ran.push_back(99); }, 1));
  ASSERT_TRUE(feeder.try_post({1, 1}, [&] { ran.push_back(3); }, 1));
  auto claimed = std::async(std::launch::async, [&] { return feeder.claim({1, 1}); });
  EXPECT_EQ(claimed.wait_for(50ms), std::future_status::timeout) << "the claim did not wait for the running item";
  release.set_value();
  auto mine = claimed.get();
  EXPECT_TRUE(first_done);
  ASSERT_EQ(mine.size(), 2u);
  feeder.drain();  // (2,2) ran on the feeder
  std::vector<int> after_drain = ran;
  for (auto& w : mine) w();
  ASSERT_EQ(after_drain, std::vector<int>{99});
  EXPECT_EQ(ran, (std::vector<int>{99, 2, 3}));
  EXPECT_TRUE(feeder.claim({1, 1}).empty());
}

TEST(RegionFeeder, TheBoundRefusesWhatDoesNotFit) {
  RegionFeeder feeder(1, 10);
  std::promise<void> started, release;
  auto released = release.get_future().share();
  ASSERT_TRUE(feeder.try_post({0, 0}, [&] {
    started.set_value();
    released.wait();
  }, 50));  // heavier than the bound, alone: taken
  started.get_future().wait();
  EXPECT_TRUE(feeder.try_post({0, 1}, [] {}, 6));
  EXPECT_FALSE(feeder.try_post({0, 2}, [] {}, 5)) << "6 + 5 > 10";
  EXPECT_TRUE(feeder.try_post({0, 2}, [] {}, 4));
  EXPECT_EQ(feeder.queued(), 2u);
  release.set_value();
  feeder.drain();
  EXPECT_TRUE(feeder.try_post({0, 3}, [] {}, 10));
  feeder.drain();
}

TEST(RegionFeeder, DiscardDropsTheQueueAndTheDestructorEndsWithWorkQueued) {
  std::atomic<int> ran{0};
  std::promise<void> started, release;
  auto released = release.get_future().share();
  std::promise<void> hold;  // never set: it outlives the feeder, whose last running item waits on it
  auto held = hold.get_future().share();
  {
    RegionFeeder feeder(1, 100);
    ASSERT_TRUE(feeder.try_post({0, 0}, [&] {
      started.set_value();
      released.wait();
      ++ran;
    }, 1));
    started.get_future().wait();
    for (int i = 0; i < 5; ++i) ASSERT_TRUE(feeder.try_post({1, 0}, [&] { ++ran; }, 1));
    auto discarded = std::async(std::launch::async, [&] { feeder.discard(); });
    EXPECT_EQ(discarded.wait_for(50ms), std::future_status::timeout) << "discard did not wait for the running item";
    release.set_value();
    discarded.get();
    EXPECT_EQ(ran.load(), 1);
    EXPECT_EQ(feeder.queued(), 0u);
    // Work that throws is counted, not fatal; the destructor drops what is still queued.
    ASSERT_TRUE(feeder.try_post({2, 0}, [] { throw std::runtime_error("bad share"); }, 1));
    feeder.drain();
    EXPECT_EQ(feeder.failures(), 1u);
    ASSERT_TRUE(feeder.try_post({3, 0}, [held] { held.wait_for(200ms); }, 1));
    for (int i = 0; i < 5; ++i) ASSERT_TRUE(feeder.try_post({3, 0}, [&] { ++ran; }, 1));
  }
  EXPECT_EQ(ran.load(), 1) << "queued work ran after the feeder was destroyed";
}

// The threads run at the nice value asked for (below the training thread), and the caller's stays as it was.
TEST(RegionFeeder, ThreadsRunAtTheirNiceValue) {
  auto nice_of_this_thread = [] { return getpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid))); };
  const int caller = nice_of_this_thread();
  std::atomic<int> seen{-100};
  {
    RegionFeeder feeder(1, 10, 10);
    ASSERT_TRUE(feeder.try_post({0, 0}, [&] { seen = nice_of_this_thread(); }, 1));
    feeder.drain();
  }
  if (caller <= 10)
    EXPECT_EQ(seen.load(), 10);
  else  // a caller already above 10 (run under nice) may not be allowed to go back to 10
    EXPECT_GE(seen.load(), 10);
  EXPECT_EQ(nice_of_this_thread(), caller);
}

}  // namespace
}  // namespace dnmap::server
