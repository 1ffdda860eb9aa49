// The prefetch worker: what it hands back is what the training thread would have sampled itself (the
// oracle is a direct call of the same sampler), it stays within its bound, a take of a submap still in the
// queue does not wait, and a take of the one being sampled waits for it.
#include "dnmap/server/sample_prefetch.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <future>

#include "dnmap/server/region_trainer.hpp"

namespace dnmap::server {
namespace {

using namespace std::chrono_literals;

std::shared_ptr<const Submap> make_submap(uint64_t seq) {
  auto s = std::make_shared<Submap>();
  s->robot_id = "robot_a";
  s->sequence = seq;
  s->stamp = 100.0 + static_cast<double>(seq);
  // A ring of returns on a wall 8 m around the sensor, a little different per submap.
  for (int i = 0; i < 2000; ++i) {
    const float a = 6.2831853f * static_cast<float>(i) / 2000.0f;
    s->points.emplace_back(8.0f * std::cos(a), 8.0f * std::sin(a), -1.0f + 0.001f * static_cast<float>(i % 7 + seq));
  }
  return s;
}

SampleSet sample(const Submap& s) {
  return sample_submap(s, PreprocessConfig{}, SamplingConfig{});
}

// The worker's job as the server gives it: sample, then split over one region.
RegionSamples sample_one_region(const SubmapKey&, const Submap& s) {
  return {{RegionKey{0, 0}, sample(s)}};
}

bool same_samples(const SampleSet& a, const SampleSet& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(RaySample)) == 0;
}

TEST(SamplePrefetch, HandsBackWhatTheTrainingThreadWouldSample) {
  SamplePrefetch prefetch(sample_one_region, 8);
  std::vector<std::shared_ptr<const Submap>> submaps;
  for (uint64_t k = 0; k < 4; ++k) {
    submaps.push_back(make_submap(k));
    prefetch.offer({"robot_a", k}, submaps.back());
  }
  // Wait until the worker has done them all (the queue drains in order); the bound is generous for slow
  // builds (a sanitizer's), the wait ends as soon as they are done.
  for (int i = 0; i < 6000 && prefetch.stats().sampled < 4; ++i) std::this_thread::sleep_for(10ms);
  ASSERT_EQ(prefetch.stats().sampled, 4u);
  for (uint64_t k = 0; k < 4; ++k) {
    const auto got = prefetch.take({"robot_a", k});
    ASSERT_NE(got, nullptr) << k;
    EXPECT_EQ(got->stamp, submaps[k]->stamp);
    ASSERT_EQ(got->regions.size(), 1u);
    EXPECT_TRUE(same_samples(got->regions[0].second, sample(*submaps[k]))) << k;
    EXPECT_EQ(prefetch.take({"robot_a", k}), nullptr) << "taken once";
  }
  EXPECT_EQ(prefetch.take({"robot_b", 0}), nullptr) << "never offered";
  const auto st = prefetch.stats();
  EXPECT_EQ(st.hits, 4u);
  EXPECT_EQ(st.misses, 5u);
  EXPECT_EQ(st.dropped, 0u);
}

TEST(SamplePrefetch, StaysWithinItsBoundAndNeverWaitsForAQueuedSubmap) {
  std::promise<void> release;
  std::shared_future<void> gate = release.get_future().share();
  std::atomic<int> started{0};
  // The first sampling blocks until released, so the rest stay queued.
  SamplePrefetch prefetch(
      [&](const SubmapKey& key, const Submap& s) {
        if (started++ == 0) gate.wait();
        return sample_one_region(key, s);
      },
      3);
  prefetch.offer({"robot_a", 0}, make_submap(0));
  for (int i = 0; i < 6000 && started == 0; ++i) std::this_thread::sleep_for(5ms);
  ASSERT_EQ(started.load(), 1);
  for (uint64_t k = 1; k < 10; ++k) prefetch.offer({"robot_a", k}, make_submap(k));
  // One busy and at most its capacity of the rest held: the oldest queued were dropped.
  EXPECT_GE(prefetch.stats().dropped, 6u);
  // Submap 9 is queued behind the blocked one: take() returns at once, and it leaves the queue.
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(prefetch.take({"robot_a", 9}), nullptr);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 1s);
  // Submap 0 is being sampled: take() waits for it and gets it.
  auto waiting = std::async(std::launch::async, [&] { return prefetch.take({"robot_a", 0}); });
  EXPECT_EQ(waiting.wait_for(200ms), std::future_status::timeout);
  release.set_value();
  const auto got = waiting.get();
  ASSERT_NE(got, nullptr);
  ASSERT_EQ(got->regions.size(), 1u);
  EXPECT_TRUE(same_samples(got->regions[0].second, sample(*make_submap(0))));
}

// The split the worker hands the training thread: each region gets exactly the samples inside its square
// grown by the margin (oracle: the inequalities written out from the grid's numbers), in order, so a
// sample near a border feeds both regions; and a region trainer keeps the same samples from its part as
// from the whole submap.
TEST(SplitByRegion, EachRegionGetsTheSamplesInItsSquareWithMargin) {
  const double size = 10.0, margin = 1.5;
  const RegionGrid grid(size, margin);
  SampleSet all;
  for (int i = 0; i < 5000; ++i) {
    RaySample s{};
    s.x = -12.0f + 0.0061f * static_cast<float>(i);  // x from -12 to 18.5: four regions, every border
    s.y = static_cast<float>((i * 7919) % 3000) * 0.01f - 11.0f;
    s.z = 0.1f * static_cast<float>(i % 13);
    s.sdf = 0.01f * static_cast<float>(i % 5);
    s.near_surface = static_cast<uint8_t>(i % 2);
    all.push_back(s);
  }
  const std::vector<RegionKey> regions = {{-2, -2}, {-1, -1}, {-1, 0}, {0, 0}, {1, 0}, {1, 1}};
  const RegionSamples split = split_by_region(all, regions, grid);
  ASSERT_EQ(split.size(), regions.size());
  size_t total = 0;
  for (size_t k = 0; k < regions.size(); ++k) {
    const RegionKey& r = regions[k];
    EXPECT_EQ(split[k].first, r);
    SampleSet expected;
    for (const auto& s : all) {
      const double x0 = r.x * size - margin, x1 = (r.x + 1) * size + margin;
      const double y0 = r.y * size - margin, y1 = (r.y + 1) * size + margin;
      if (s.x >= x0 && s.x < x1 && s.y >= y0 && s.y < y1) expected.push_back(s);
    }
    EXPECT_TRUE(same_samples(split[k].second, expected)) << r.x << "," << r.y;
    total += split[k].second.size();

    RegionTrainingConfig config;
    RegionTrainer whole(r, grid.bounds_with_margin(r), config, nullptr);
    RegionTrainer part(r, grid.bounds_with_margin(r), config, nullptr);
    EXPECT_EQ(whole.add_samples(all), part.add_samples(split[k].second));
    EXPECT_EQ(whole.num_samples(), expected.size());
  }
  EXPECT_GT(total, all.size() / 2) << "the regions cover most samples, some twice (margins)";
  EXPECT_TRUE(split_by_region(all, {}, grid).empty());
}

TEST(SamplePrefetch, CapacityZeroSamplesNothing) {
  SamplePrefetch prefetch(sample_one_region, 0);
  prefetch.offer({"robot_a", 0}, make_submap(0));
  EXPECT_EQ(prefetch.take({"robot_a", 0}), nullptr);
  EXPECT_EQ(prefetch.stats().offered, 0u);
}

}  // namespace
}  // namespace dnmap::server
