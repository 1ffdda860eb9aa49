#include "dnmap/server/ingest.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <set>

namespace dnmap::server {
namespace {

TEST(RegionGrid, KeysAndMarginsAgainstBruteForce) {
  const RegionGrid grid(50.0, 5.0);
  EXPECT_EQ(grid.key_of(0.0, 0.0), (RegionKey{0, 0}));
  EXPECT_EQ(grid.key_of(-0.001, 49.999), (RegionKey{-1, 0}));
  EXPECT_EQ(grid.key_of(50.0, -50.0), (RegionKey{1, -1}));
  // Brute force: a region covers a point when the point lies in the region's square grown by the margin.
  for (double x = -60; x <= 60; x += 3.7) {
    for (double y = -60; y <= 60; y += 4.1) {
      std::vector<RegionKey> got;
      grid.regions_covering(x, y, got);
      std::vector<RegionKey> want;
      for (int i = -3; i <= 3; ++i)
        for (int j = -3; j <= 3; ++j) {
          const Aabb b = grid.bounds_with_margin({i, j});
          if (x >= b.min.x() && x < b.max.x() && y >= b.min.y() && y < b.max.y()) want.push_back({i, j});
        }
      std::sort(got.begin(), got.end());
      EXPECT_EQ(got, want) << x << " " << y;
    }
  }
  EXPECT_THROW(RegionGrid(0.0, 1.0), Error);
  EXPECT_THROW(RegionGrid(10.0, 5.0), Error);
}

// A restarted server starts each robot's tally from the store: the status tells a restarting robot where
// to continue (docs/protocol.md), a re-sent submap is a duplicate and the robot's next one is accepted.
TEST(Ingest, ARestartedServerKnowsEachRobotsLastSequence) {
  const auto dir = std::filesystem::temp_directory_path() / ("dnmap_ingest_restart_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  Submap s;
  s.robot_id = "r1";
  s.points = {{0, 0, 0}, {1, 0, 0}, {2, 1, 0}};
  {
    Store store(dir / "map.db");
    Ingest ingest(store, RegionGrid(50.0, 5.0), SubmapLimits{});
    for (uint64_t seq : {0u, 1u, 2u, 6u, 3u}) {
      s.sequence = seq;
      s.position = Vec3d(static_cast<double>(seq), 1.0, 0.0);
      ASSERT_EQ(ingest.handle(s)->status, msg::AckStatus::accepted);
    }
  }
  Store store(dir / "map.db");
  Ingest ingest(store, RegionGrid(50.0, 5.0), SubmapLimits{});
  const auto before = ingest.tallies();
  ASSERT_TRUE(before.count("r1"));
  EXPECT_EQ(before.at("r1").last_seq, 6u);
  EXPECT_EQ(before.at("r1").accepted, 5u);
  EXPECT_EQ(before.at("r1").points, 15u);
  EXPECT_EQ(before.at("r1").last_position, Vec3d(6.0, 1.0, 0.0));
  s.sequence = 6;
  s.position = Vec3d(6.0, 1.0, 0.0);
  EXPECT_EQ(ingest.handle(s)->status, msg::AckStatus::duplicate);
  s.sequence = before.at("r1").last_seq + 1;
  EXPECT_EQ(ingest.handle(s)->status, msg::AckStatus::accepted);
  EXPECT_EQ(ingest.tallies().at("r1").last_seq, 7u);
  EXPECT_EQ(ingest.tallies().at("r1").accepted, 6u);
  std::filesystem::remove_all(dir);
}

TEST(Ingest, AcceptsOnceAnswersDuplicatesAndRejectsWithReasons) {
  const auto dir = std::filesystem::temp_directory_path() / ("dnmap_ingest_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  Store store(dir / "map.db");
  Ingest ingest(store, RegionGrid(50.0, 5.0), SubmapLimits{});
  Submap s;
  s.robot_id = "r1";
  s.sequence = 4;
  s.position = Vec3d(48.0, 10.0, 0.0);  // near the x border: points feed regions (0,0) and (1,0)
  s.points = {{0, 0, 0}, {1, 0, 0}, {-30, 0, 0}};
  EXPECT_EQ(ingest.handle(s)->status, msg::AckStatus::accepted);
  const msg::SubmapAck dup = *ingest.handle(s);
  EXPECT_EQ(dup.status, msg::AckStatus::duplicate);
  EXPECT_EQ(store.submap_count(), 1u);
  EXPECT_EQ(store.submaps_in_region({0, 0}).size(), 1u);
  EXPECT_EQ(store.submaps_in_region({1, 0}).size(), 1u);

  Submap bad = s;
  bad.sequence = 5;
  bad.orientation.coeffs() << 0.5, 0, 0, 0.5;
  const msg::SubmapAck rej = *ingest.handle(bad);
  EXPECT_EQ(rej.status, msg::AckStatus::rejected);
  EXPECT_NE(rej.reason.find("unit quaternion"), std::string::npos);
  EXPECT_FALSE(store.has_submap("r1", 5));
  const auto t = ingest.tallies().at("r1");
  EXPECT_EQ(t.accepted, 1u);
  EXPECT_EQ(t.duplicate, 1u);
  EXPECT_EQ(t.rejected, 1u);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace dnmap::server

namespace dnmap::server {
namespace {

// Shards (docs/scaling.md): each shard stores a submap with the regions it owns of those the submap feeds,
// answers naming every owner, and neither stores nor answers a submap that feeds none of its regions. The
// oracle is the shard map's owner of each region and the store's own region list.
TEST(Ingest, EachShardStoresItsRegionsOfASubmapAndNamesEveryOwner) {
  const auto dir = std::filesystem::temp_directory_path() / ("dnmap_ingest_shards_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const RegionGrid grid(10.0, 1.0);
  const ShardMap shards({"a", "b"});
  // A row of points across 12 regions along x: both shards own some of them.
  Submap wide;
  wide.robot_id = "r";
  wide.sequence = 0;
  for (int i = 0; i < 120; ++i) wide.points.push_back({static_cast<float>(i) + 0.5f, 5.0f, 0.0f});
  const auto regions = grid.regions_covering(world_points(wide));
  std::set<std::string> owners_of_wide;
  for (const auto& r : regions) owners_of_wide.insert(shards.owner(r));
  ASSERT_EQ(owners_of_wide.size(), 2u) << "the row must reach regions of both shards";
  // A submap inside one region of shard b only (no margin reaches a neighbour).
  RegionKey b_region{};
  bool found = false;
  for (const auto& r : regions)
    if (shards.owner(r) == "b") {
      b_region = r;
      found = true;
      break;
    }
  ASSERT_TRUE(found);
  Submap narrow;
  narrow.robot_id = "r";
  narrow.sequence = 1;
  narrow.points = {{b_region.x * 10.0f + 5.0f, b_region.y * 10.0f + 5.0f, 0.0f}};

  for (const std::string self : {"a", "b"}) {
    Store store(dir / (self + ".db"));
    Ingest ingest(store, grid, SubmapLimits{});
    ingest.set_sharding(std::make_shared<ShardPeers>(self, shards, 1, 3.0));
    const auto ack = ingest.handle(wide);
    ASSERT_TRUE(ack);
    EXPECT_EQ(ack->status, msg::AckStatus::accepted);
    EXPECT_EQ(ack->server_id, self);
    EXPECT_EQ(ack->owners, "a,b");
    std::vector<RegionKey> mine;
    for (const auto& r : regions)
      if (shards.owner(r) == self) mine.push_back(r);
    EXPECT_EQ(store.regions_of("r", 0), mine) << self;
    const auto answer = ingest.handle(narrow);
    if (self == "b") {
      ASSERT_TRUE(answer);
      EXPECT_EQ(answer->status, msg::AckStatus::accepted);
      EXPECT_EQ(answer->owners, "b");
      EXPECT_TRUE(store.has_submap("r", 1));
    } else {
      EXPECT_FALSE(answer) << "a shard owning none of its regions stays silent";
      EXPECT_FALSE(store.has_submap("r", 1));
      EXPECT_EQ(ingest.tallies().at("r").not_owned, 1u);
    }
    // Invalid input is refused by every shard alike, naming the shard.
    Submap bad = wide;
    bad.sequence = 2;
    bad.points[3].x() = std::nanf("");
    const auto refused = ingest.handle(bad);
    ASSERT_TRUE(refused);
    EXPECT_EQ(refused->status, msg::AckStatus::rejected);
    EXPECT_EQ(refused->server_id, self);
  }
  {
    Store store(dir / "c.db");
    Ingest ingest(store, grid, SubmapLimits{});
    EXPECT_THROW(ingest.set_sharding(std::make_shared<ShardPeers>("c", shards, 1, 3.0)), Error);
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace dnmap::server
