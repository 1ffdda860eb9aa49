#include "dnmap/server/ingest.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>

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
