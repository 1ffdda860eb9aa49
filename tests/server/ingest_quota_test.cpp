// The per-robot quota (server_config.hpp, quota.*): a robot that floods is metered by its own token
// buckets, submaps and points, while another robot is served in full; submaps over the quota are not
// answered (the robot re-sends them); robot ids beyond quota.max_robots and invalid ones are not answered
// either, and the per-robot state stays bounded.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "dnmap/server/ingest.hpp"
#include "dnmap/server/server_config.hpp"

namespace dnmap::server {
namespace {

struct Fixture {
  Fixture()
      : dir(std::filesystem::temp_directory_path() / ("dnmap_quota_" + std::to_string(::getpid()))),
        store((std::filesystem::remove_all(dir), dir / "map.db")) {}
  ~Fixture() { std::filesystem::remove_all(dir); }
  std::filesystem::path dir;
  Store store;
};

Submap submap(const std::string& robot, uint64_t seq, size_t points = 10) {
  Submap s;
  s.robot_id = robot;
  s.sequence = seq;
  for (size_t i = 0; i < points; ++i) s.points.push_back(Vec3f(1.0f + 0.01f * static_cast<float>(i), 0, 0));
  return s;
}

TEST(IngestQuota, AFloodingRobotIsMeteredAndAnotherIsServed) {
  Fixture f;
  double now = 100.0;
  IngestQuota q;
  q.submaps_per_s = 10.0;
  q.points_per_s = 1e6;
  q.burst_s = 2.0;  // 20 submaps at once
  Ingest ingest(f.store, RegionGrid(50.0, 5.0), SubmapLimits{}, q, [&] { return now; });
  size_t answered = 0;
  for (uint64_t i = 0; i < 100; ++i) answered += ingest.handle(submap("flooder", i)).has_value();
  EXPECT_EQ(answered, 20u);
  // Another robot has its own buckets.
  for (uint64_t i = 0; i < 20; ++i) EXPECT_EQ(ingest.handle(submap("honest", i))->status, msg::AckStatus::accepted);
  EXPECT_EQ(ingest.tallies().at("flooder").throttled, 80u);
  EXPECT_EQ(ingest.tallies().at("flooder").accepted, 20u);
  // One second later the flooder has ten more, the unanswered ones are accepted when re-sent.
  now += 1.0;
  answered = 0;
  for (uint64_t i = 20; i < 100; ++i) answered += ingest.handle(submap("flooder", i)).has_value();
  EXPECT_EQ(answered, 10u);
  EXPECT_EQ(f.store.submap_count(), 50u);
  // Duplicates and rejected submaps count too (a robot re-sending in a loop is metered).
  now += 100.0;
  for (int i = 0; i < 19; ++i) EXPECT_EQ(ingest.handle(submap("flooder", 0))->status, msg::AckStatus::duplicate);
  Submap bad = submap("flooder", 500);
  bad.points[0].x() = std::nanf("");
  EXPECT_EQ(ingest.handle(bad)->status, msg::AckStatus::rejected);
  EXPECT_FALSE(ingest.handle(submap("flooder", 501)).has_value());
}

TEST(IngestQuota, PointsAreMeteredToo) {
  Fixture f;
  double now = 0.0;
  IngestQuota q;
  q.submaps_per_s = 1000.0;
  q.points_per_s = 1000.0;
  q.burst_s = 1.0;
  SubmapLimits limits;
  limits.max_points = 1000;
  Ingest ingest(f.store, RegionGrid(50.0, 5.0), limits, q, [&] { return now; });
  EXPECT_TRUE(ingest.handle(submap("big", 0, 600)).has_value());
  EXPECT_FALSE(ingest.handle(submap("big", 1, 600)).has_value());
  EXPECT_TRUE(ingest.handle(submap("big", 2, 400)).has_value());
  now += 0.6;
  EXPECT_TRUE(ingest.handle(submap("big", 1, 600)).has_value());
  // A submap above limits.max_points costs what the largest acceptable one does, and is rejected.
  now += 10.0;
  const auto ack = ingest.handle(submap("big", 3, 5000));
  ASSERT_TRUE(ack.has_value());
  EXPECT_EQ(ack->status, msg::AckStatus::rejected);
}

TEST(IngestQuota, RobotsAreBoundedAndInvalidIdsAreNotAnswered) {
  Fixture f;
  IngestQuota q;
  q.max_robots = 3;
  Ingest ingest(f.store, RegionGrid(50.0, 5.0), SubmapLimits{}, q);
  for (int r = 0; r < 3; ++r) EXPECT_TRUE(ingest.handle(submap("robot_" + std::to_string(r), 0)).has_value());
  for (int r = 3; r < 50; ++r) EXPECT_FALSE(ingest.handle(submap("robot_" + std::to_string(r), 0)).has_value());
  EXPECT_TRUE(ingest.handle(submap("robot_1", 1)).has_value());  // a known robot is still served
  EXPECT_FALSE(ingest.handle(submap(std::string(100, 'x'), 0)).has_value());
  EXPECT_FALSE(ingest.handle(submap("bad\x01id", 0)).has_value());
  EXPECT_FALSE(ingest.handle(submap("", 0)).has_value());
  const auto t = ingest.tallies();
  EXPECT_EQ(t.size(), 5u);  // three robots, <invalid> and <other>
  EXPECT_EQ(t.at(kOtherRobots).rejected, 47u);
  EXPECT_EQ(t.at(kInvalidRobot).rejected, 3u);
}

TEST(IngestQuota, ConfigKeysAreValidated) {
  ServerConfig c;
  set_server_value(c, "quota.submaps_per_s", "5");
  set_server_value(c, "quota.points_per_s", "2e6");
  set_server_value(c, "quota.burst_s", "3");
  set_server_value(c, "quota.max_robots", "12");
  set_server_value(c, "update.max_failures", "4");
  EXPECT_EQ(c.quota.submaps_per_s, 5.0);
  EXPECT_EQ(c.quota.max_robots, 12);
  EXPECT_EQ(c.max_failures, 4);
  c.validate();
  EXPECT_THROW(set_server_value(c, "quota.submaps_per_s", "0"), Error);
  EXPECT_THROW(set_server_value(c, "quota.max_robots", "0"), Error);
  EXPECT_THROW(set_server_value(c, "update.max_failures", "0"), Error);
  ServerConfig small;
  set_server_value(small, "quota.points_per_s", "1000");
  set_server_value(small, "quota.burst_s", "1");
  EXPECT_THROW(small.validate(), Error);  // a burst must hold one submap of limits.max_points
}

}  // namespace
}  // namespace dnmap::server
