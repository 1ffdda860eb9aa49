// Soak: the trainer cache (least recently used evicted), the replay bound (reservoir), the store's
// retention (replays absorb submaps, pruned once every region they touch has absorbed them) and its quota.
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <unistd.h>

#include <filesystem>
#include <map>
#include <random>

#include "dnmap/server/ingest.hpp"
#include "dnmap/server/lru_cache.hpp"
#include "dnmap/server/region_trainer.hpp"
#include "dnmap/server/store.hpp"

namespace dnmap::server {
namespace {

std::filesystem::path fresh_dir(const std::string& name) {
  auto dir =
      std::filesystem::temp_directory_path() / ("dnmap_retention_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

TEST(LruCache, EvictsTheLeastRecentlyUsedAndNeverTheOneAskedFor) {
  std::vector<std::pair<int, std::string>> evicted;
  LruCache<int, std::string> cache(2, [&](const int& k, std::string& v) { evicted.emplace_back(k, v); });
  cache[1] = "a";
  cache[2] = "b";
  EXPECT_EQ(cache.keys(), (std::vector<int>{2, 1}));
  cache[1];                           // a use: 2 is now the oldest
  ASSERT_NE(cache.find(2), nullptr);  // find is not a use
  cache[3] = "c";
  ASSERT_EQ(evicted.size(), 1u);
  EXPECT_EQ(evicted[0], (std::pair<int, std::string>{2, "b"}));
  EXPECT_EQ(cache.find(2), nullptr);
  EXPECT_EQ(cache.size(), 2u);
  EXPECT_EQ(*cache.find(1), "a");
  // Five keys through a cache of two, against a plain list model of least-recently-used.
  std::vector<int> model = {3, 1};  // most recent first
  std::mt19937 rng(5);
  for (int i = 0; i < 200; ++i) {
    const int k = static_cast<int>(rng() % 5);
    const size_t before = evicted.size();
    cache[k] = std::to_string(k);
    auto it = std::find(model.begin(), model.end(), k);
    if (it != model.end()) {
      model.erase(it);
      EXPECT_EQ(evicted.size(), before);
    } else {
      ASSERT_EQ(evicted.size(), before + 1);
      EXPECT_EQ(evicted.back().first, model.back());
      model.pop_back();
    }
    model.insert(model.begin(), k);
    ASSERT_EQ(cache.keys(), model);
  }
  EXPECT_EQ(cache.evictions(), evicted.size());
  const size_t n = evicted.size();
  cache.clear();
  EXPECT_EQ(cache.size(), 0u);
  EXPECT_EQ(evicted.size(), n);  // clearing is not evicting
  EXPECT_THROW((LruCache<int, int>(0, {})), std::invalid_argument);
}

RegionTrainingConfig small_replay(size_t max_samples) {
  RegionTrainingConfig c;
  c.max_samples = max_samples;
  return c;
}

// Batches of samples, each batch's label its index: free-space samples (no voxels allocated).
SampleSet batch(int index, size_t n, float x0 = 1.f) {
  SampleSet out(n);
  for (size_t i = 0; i < n; ++i)
    out[i] = RaySample{x0 + 0.001f * static_cast<float>(i), 2.f, 0.5f, static_cast<float>(index), 0};
  return out;
}

// The replay never holds more than update.replay_samples, and what it holds is a uniform sample of
// everything offered (reservoir): each of 20 equal batches keeps about a twentieth, the first as the last.
TEST(RegionReplay, BoundedAndUniformOverEverythingOffered) {
  const RegionGrid grid(50.0, 3.0);
  RegionTrainer trainer({0, 0}, grid.bounds_with_margin({0, 0}), small_replay(1000), nullptr);
  for (int b = 0; b < 20; ++b) {
    EXPECT_EQ(trainer.add_samples(batch(b, 1000)), 1000u);
    EXPECT_EQ(trainer.num_samples(), std::min<size_t>(1000, 1000 * static_cast<size_t>(b + 1)));
  }
  const RegionReplay replay = trainer.replay();
  ASSERT_EQ(replay.samples.size(), 1000u);
  EXPECT_EQ(replay.seen, 20000u);
  std::vector<int> per_batch(20, 0);
  for (const auto& s : replay.samples) ++per_batch.at(static_cast<size_t>(s.sdf));
  // Binomial(1000, 1/20): mean 50, sd 6.9; [25, 80] is beyond 3.6 sd either side.
  for (int b = 0; b < 20; ++b) {
    EXPECT_GE(per_batch[b], 25) << "batch " << b;
    EXPECT_LE(per_batch[b], 80) << "batch " << b;
  }
  // Samples outside the region's box (with margin) are not offered.
  EXPECT_EQ(trainer.add_samples(batch(0, 10, 500.f)), 0u);
  EXPECT_EQ(trainer.replay().seen, 20000u);
}

TEST(RegionReplay, ARestoredTrainerHoldsTheSameReplayAndContinuesIt) {
  const RegionGrid grid(50.0, 3.0);
  const Aabb box = grid.bounds_with_margin({0, 0});
  RegionTrainer a({0, 0}, box, small_replay(500), nullptr);
  for (int b = 0; b < 3; ++b) a.add_samples(batch(b, 400));
  const RegionReplay saved = a.replay();
  RegionTrainer b({0, 0}, box, small_replay(500), nullptr);
  b.restore(saved);
  EXPECT_EQ(b.num_samples(), 500u);
  const RegionReplay again = b.replay();
  EXPECT_EQ(again.seen, 1200u);
  ASSERT_EQ(again.samples.size(), saved.samples.size());
  for (size_t i = 0; i < saved.samples.size(); ++i) EXPECT_EQ(again.samples[i].sdf, saved.samples[i].sdf);
  b.add_samples(batch(7, 1200));
  EXPECT_EQ(b.num_samples(), 500u);
  EXPECT_EQ(b.replay().seen, 2400u);
  EXPECT_THROW(b.restore(saved), Error);  // only into a fresh trainer
  // A smaller bound keeps the first max_samples of the stored replay.
  RegionTrainer c({0, 0}, box, small_replay(100), nullptr);
  c.restore(saved);
  EXPECT_EQ(c.num_samples(), 100u);
}

Submap submap_at(const std::string& robot, uint64_t seq, double x) {
  Submap s;
  s.robot_id = robot;
  s.sequence = seq;
  s.frame_id = "lidar";
  s.position = Vec3d(x, 1.0, 0.0);
  s.points = {{0, 0, 0}, {1, 0, 0}, {2, 1, 0}};
  return s;
}

// A submap is pruned (its points go, its row stays: a re-sent copy is a duplicate) once every region it
// touches has stored a replay that absorbed it; until then the others still list and read it.
TEST(StoreRetention, ASubmapIsPrunedOnceEveryRegionItTouchesAbsorbedIt) {
  const auto dir = fresh_dir("prune");
  Store store(dir / "map.db");
  const RegionKey a{0, 0}, b{1, 0};
  ASSERT_EQ(store.put_submap(submap_at("r", 1, 1.0), {a, b}), Store::PutResult::kInserted);
  ASSERT_EQ(store.put_submap(submap_at("r", 2, 2.0), {a}), Store::PutResult::kInserted);
  ReplayRecord replay{batch(3, 10), 25, 700};
  EXPECT_EQ(store.put_replay(a, replay, {{"r", 1}, {"r", 2}}), 1u);  // 2 touched only a
  EXPECT_TRUE(store.submaps_in_region(a).empty());
  EXPECT_EQ(store.submaps_in_region(b), (std::vector<SubmapKey>{{"r", 1}}));
  EXPECT_TRUE(store.get_submap("r", 1).has_value());  // b still trains on it
  EXPECT_FALSE(store.get_submap("r", 2).has_value());
  EXPECT_TRUE(store.has_submap("r", 2));
  EXPECT_EQ(store.put_submap(submap_at("r", 2, 2.0), {a}), Store::PutResult::kDuplicate);
  EXPECT_EQ(store.put_replay(b, ReplayRecord{batch(4, 5), 5, 10}, {{"r", 1}}), 1u);
  EXPECT_FALSE(store.get_submap("r", 1).has_value());
  EXPECT_EQ(store.submap_count(), 2u);
  EXPECT_EQ(store.pruned_count(), 2u);
  const auto robots = store.robot_counts();
  ASSERT_EQ(robots.size(), 1u);
  EXPECT_EQ(robots[0].accepted, 2u);
  EXPECT_EQ(robots[0].max_sequence, 2u);
  const auto got = store.replay(a);
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->seen, 25u);
  EXPECT_EQ(got->iterations, 700u);
  ASSERT_EQ(got->samples.size(), 10u);
  for (size_t i = 0; i < 10; ++i) EXPECT_EQ(got->samples[i].x, replay.samples[i].x);
  EXPECT_FALSE(store.replay({5, 5}).has_value());
  EXPECT_EQ(store.replay_iterations(), (std::vector<std::pair<RegionKey, uint64_t>>{{a, 700}, {b, 10}}));
  std::filesystem::remove_all(dir);
}

// Hand-offs (docs/scaling.md, "A standby per region"): recorded with the submap in one transaction (a
// duplicate's too, unless its points were pruned), listed and removed per shard, and a submap with one
// pending keeps its points when its regions have absorbed it; a schema-2 store gains the table.
TEST(StoreRetention, HandOffsAreKeptWithTheSubmapAndHoldOffItsPruning) {
  const auto dir = fresh_dir("handoff");
  {
    Store store(dir / "map.db");
    const RegionKey a{0, 0};
    ASSERT_EQ(store.put_submap(submap_at("r", 1, 1.0), {a}, {"x", "y"}), Store::PutResult::kInserted);
    ASSERT_EQ(store.put_submap(submap_at("r", 2, 2.0), {a}), Store::PutResult::kInserted);
    // Taken again while x is down: a duplicate that now owes x a hand-off.
    ASSERT_EQ(store.put_submap(submap_at("r", 2, 2.0), {a}, {"x"}), Store::PutResult::kDuplicate);
    EXPECT_EQ(store.handoff_counts(), (std::map<std::string, uint64_t>{{"x", 2}, {"y", 1}}));
    EXPECT_EQ(store.handoffs("x", 10), (std::vector<SubmapKey>{{"r", 1}, {"r", 2}}));
    EXPECT_EQ(store.handoffs("x", 1), (std::vector<SubmapKey>{{"r", 1}}));
    store.remove_handoff("y", {"r", 1});
    store.remove_handoff("x", {"r", 2});
    EXPECT_EQ(store.handoff_counts(), (std::map<std::string, uint64_t>{{"x", 1}}));
    // r/1 still owes x: absorbed, but not pruned; r/2 owes nobody: pruned.
    EXPECT_EQ(store.put_replay(a, ReplayRecord{batch(0, 3), 3, 1}, {{"r", 1}, {"r", 2}}), 1u);
    EXPECT_TRUE(store.get_submap("r", 1).has_value());
    EXPECT_FALSE(store.get_submap("r", 2).has_value());
    // A pruned submap taken again records nothing: there are no points left to hand over.
    ASSERT_EQ(store.put_submap(submap_at("r", 2, 2.0), {a}, {"z"}), Store::PutResult::kDuplicate);
    EXPECT_EQ(store.handoffs("z", 10), std::vector<SubmapKey>{});
  }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir / "map.db").c_str(), &db), SQLITE_OK);
  for (const char* sql : {"DROP TABLE handoffs", "UPDATE meta SET value = 2 WHERE name = 'schema'"})
    ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, nullptr), SQLITE_OK) << sql << ": " << sqlite3_errmsg(db);
  sqlite3_close(db);
  Store store(dir / "map.db");
  EXPECT_TRUE(store.handoff_counts().empty());
  ASSERT_EQ(store.put_submap(submap_at("r", 3, 3.0), {{0, 0}}, {"x"}), Store::PutResult::kInserted);
  EXPECT_EQ(store.handoffs("x", 10), (std::vector<SubmapKey>{{"r", 3}}));
  std::filesystem::remove_all(dir);
}

// Pruning frees pages the store reuses: the same stream of submaps written again and again, pruned after
// each round, leaves the store at the size of one round (an unpruned store grows with every round).
TEST(StoreRetention, PrunedPagesAreReusedSoTheStoreStopsGrowing) {
  const auto dir = fresh_dir("reuse");
  Store store(dir / "map.db");
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-20.f, 20.f);
  std::vector<uint64_t> used;
  uint64_t seq = 0;
  for (int round = 0; round < 6; ++round) {
    std::vector<SubmapKey> keys;
    for (int i = 0; i < 20; ++i, ++seq) {
      Submap s = submap_at("r", seq, 1.0);
      s.points.resize(5000);
      for (auto& p : s.points) p = Vec3f(u(rng), u(rng), u(rng));  // incompressible: 60 kB a submap
      store.put_submap(s, {{0, 0}});
      keys.push_back({"r", seq});
    }
    used.push_back(store.used_bytes());
    store.put_replay({0, 0}, ReplayRecord{batch(0, 100), 100, 1}, keys);
  }
  EXPECT_GT(used[0], 20u * 50'000u);
  EXPECT_LT(used[5], used[0] + used[0] / 5) << "pruned pages are not reused";
  std::filesystem::remove_all(dir);
}

// A store of schema version 1 (no absorbed, pruned or replays) is upgraded in place and keeps its submaps.
TEST(StoreRetention, ASchemaOneStoreIsUpgraded) {
  const auto dir = fresh_dir("upgrade");
  {
    Store store(dir / "map.db");
    store.put_submap(submap_at("r", 1, 1.0), {{0, 0}});
  }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir / "map.db").c_str(), &db), SQLITE_OK);
  for (const char* sql :
       {"ALTER TABLE submap_regions DROP COLUMN absorbed", "ALTER TABLE submaps DROP COLUMN pruned",
        "DROP TABLE replays", "UPDATE meta SET value = 1 WHERE name = 'schema'",
        "DELETE FROM meta WHERE name = 'pruned'"})
    ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, nullptr), SQLITE_OK)
        << sql << ": " << sqlite3_errmsg(db);
  sqlite3_close(db);
  Store store(dir / "map.db");
  EXPECT_TRUE(store.get_submap("r", 1).has_value());
  EXPECT_EQ(store.submaps_in_region({0, 0}).size(), 1u);
  EXPECT_EQ(store.put_replay({0, 0}, ReplayRecord{batch(0, 3), 3, 1}, {{"r", 1}}), 1u);
  EXPECT_EQ(store.pruned_count(), 1u);
  std::filesystem::remove_all(dir);
}

TEST(StoreRetention, ACorruptReplayIsRefusedNamingTheRegion) {
  const auto dir = fresh_dir("corrupt");
  {
    Store store(dir / "map.db");
    store.put_replay({2, -1}, ReplayRecord{batch(0, 50), 50, 1}, {});
  }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir / "map.db").c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "UPDATE replays SET num_samples = 51", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  Store store(dir / "map.db");
  try {
    store.replay({2, -1});
    FAIL() << "a replay with the wrong sample count was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("replay of region (2,-1) is corrupt"), std::string::npos)
        << e.what();
  }
  std::filesystem::remove_all(dir);
}

// At the store quota a new submap is refused with a reason robots see (and never stored); a copy of one
// already stored is still a duplicate; below the quota submaps are accepted again.
TEST(StoreQuota, NewSubmapsAreRefusedWithAReasonAndNotStored) {
  const auto dir = fresh_dir("quota");
  Store store(dir / "map.db");
  IngestQuota quota;
  quota.max_store_bytes = store.used_bytes() + 3 * 4096;
  Ingest ingest(store, RegionGrid(50.0, 5.0), SubmapLimits{}, quota);
  uint64_t seq = 0;
  std::optional<msg::SubmapAck> ack;
  std::mt19937 rng(2);
  std::uniform_real_distribution<float> u(-20.f, 20.f);
  for (; seq < 50; ++seq) {
    Submap s = submap_at("r", seq, 1.0);
    s.points.resize(2000);
    for (auto& p : s.points) p = Vec3f(u(rng), u(rng), u(rng));
    ack = ingest.handle(s);
    ASSERT_TRUE(ack.has_value());
    if (ack->status != msg::AckStatus::accepted) break;
  }
  ASSERT_LT(seq, 50u) << "the quota never refused";
  EXPECT_GT(seq, 0u);
  EXPECT_EQ(ack->status, msg::AckStatus::rejected);
  EXPECT_EQ(ack->reason.rfind(kStoreQuotaReason, 0), 0u) << ack->reason;
  EXPECT_NE(ack->reason.find("store.quota_gb"), std::string::npos) << ack->reason;
  EXPECT_FALSE(store.has_submap("r", seq));
  EXPECT_EQ(store.submap_count(), seq);
  EXPECT_EQ(ingest.handle(submap_at("r", 0, 1.0))->status, msg::AckStatus::duplicate);
  EXPECT_EQ(ingest.tallies().at("r").over_store_quota, 1u);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace dnmap::server
