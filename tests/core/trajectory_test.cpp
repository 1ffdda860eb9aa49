#include "dnmap/sim/trajectory.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "dnmap/sim/mesh_builder.hpp"

namespace dnmap {
namespace {

StreetGrid grid() {
  StreetGrid g;
  g.x_streets = {-75, -25, 25, 75};
  g.y_streets = {-75, -25, 25, 75};
  g.road_width = 12;
  return g;
}

// Distance from a point to the nearest street centreline, and whether it is inside the road.
double centreline_distance(const StreetGrid& g, const Vec3d& p) {
  double best = std::numeric_limits<double>::infinity();
  for (double x : g.x_streets) best = std::min(best, std::abs(p.x() - x));
  for (double y : g.y_streets) best = std::min(best, std::abs(p.y() - y));
  return best;
}

TEST(Trajectory, StreetDrivesKeepRightAtSensorHeightAndSpacing) {
  const StreetGrid g = grid();
  TrajectoryConfig cfg;
  cfg.robots = 3;
  cfg.scans = 400;
  const auto drives = street_trajectories(g, cfg);
  ASSERT_EQ(drives.size(), 3u);
  for (const auto& d : drives) {
    ASSERT_EQ(d.poses().size(), 400u);
    ASSERT_EQ(d.times().size(), 400u);
    for (size_t i = 0; i < d.poses().size(); ++i) {
      const Pose& p = d.poses()[i];
      EXPECT_NEAR(p.translation().z(), 1.7, 1e-12);
      EXPECT_NEAR(d.times()[i], i * cfg.spacing / cfg.speed, 1e-12);
      // Level sensor.
      EXPECT_NEAR(p.linear()(2, 2), 1.0, 1e-12);
      // In the right lane, never outside the road.
      const double off = centreline_distance(g, p.translation());
      EXPECT_LT(off, 6.0 - 1.5);
      if (i == 0) continue;
      const Vec3d step = p.translation() - d.poses()[i - 1].translation();
      // Chords of 1 m of path: exactly 1 m on straights, a little less on the 4 m turning arcs.
      EXPECT_LE(step.norm(), cfg.spacing + 1e-6);
      EXPECT_GT(step.norm(), 0.99 * cfg.spacing);
      // Heading follows the motion.
      const Vec3d fwd = p.linear().col(0);
      EXPECT_GT(fwd.dot(step.normalized()), 0.98);
    }
  }
  // Keeping right: robot 0 enters eastwards along the street y = 25; its lane is a sixth of the road
  // width (the middle of the driving lane beside the parking lane) south of it.
  const Pose& p = drives[0].poses()[10];
  EXPECT_NEAR(p.translation().y(), 25.0 - 2.0, 1e-9);
  EXPECT_NEAR(p.translation().x(), -75.0 + 0.5 * cfg.speed + 10.0, 1e-9);  // after the lead-in
  EXPECT_GT(p.linear().col(0).x(), 0.999);
}

TEST(Trajectory, RobotsTakeDifferentRoutesThatOverlap) {
  TrajectoryConfig cfg;
  cfg.robots = 4;
  cfg.scans = 300;
  const auto drives = street_trajectories(grid(), cfg);
  for (size_t a = 0; a < drives.size(); ++a) {
    for (size_t b = a + 1; b < drives.size(); ++b) {
      double nearest = std::numeric_limits<double>::infinity(), farthest_start = 0;
      for (const Pose& p : drives[a].poses())
        for (const Pose& q : drives[b].poses())
          nearest = std::min(nearest, (p.translation() - q.translation()).norm());
      farthest_start = (drives[a].poses()[0].translation() - drives[b].poses()[0].translation()).norm();
      EXPECT_LT(nearest, 8.0) << a << " and " << b << " never come close";  // shared streets
      EXPECT_GT(farthest_start, 20.0) << a << " and " << b << " start together";
    }
  }
  // Same seed, same routes; another seed, other turns.
  const auto again = street_trajectories(grid(), cfg);
  for (size_t k = 0; k < drives.size(); ++k)
    EXPECT_TRUE(again[k].poses().back().isApprox(drives[k].poses().back()));
  cfg.seed = 99;
  cfg.scans = 600;
  const auto other = street_trajectories(grid(), cfg);
  cfg.seed = 1;
  const auto base = street_trajectories(grid(), cfg);
  int differ = 0;
  for (size_t k = 0; k < drives.size(); ++k)
    differ += !other[k].poses().back().isApprox(base[k].poses().back(), 1e-6);
  EXPECT_GT(differ, 0);
}

// Long drives with many turns still reach their last scan (the planner does not run short).
TEST(Trajectory, LongDrivesAreNeverCutShort) {
  TrajectoryConfig cfg;
  cfg.robots = 4;
  cfg.scans = 2000;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    cfg.seed = seed;
    for (const auto& d : street_trajectories(grid(), cfg)) {
      const auto& p = d.poses();
      EXPECT_GT((p[p.size() - 1].translation() - p[p.size() - 2].translation()).norm(), 0.99)
          << "seed " << seed;
      EXPECT_GE(d.length(), (cfg.scans - 1) * cfg.spacing);
    }
  }
}

TEST(Trajectory, ContinuousPoseMatchesScansAndMoves) {
  TrajectoryConfig cfg;
  cfg.scans = 50;
  cfg.speed = 5.0;
  const auto d = street_trajectories(grid(), cfg).front();
  for (size_t i = 0; i < d.poses().size(); ++i)
    EXPECT_TRUE(d.pose_at(d.times()[i]).isApprox(d.poses()[i], 1e-9));
  // Half a sweep at 5 m/s over 0.05 s is 0.25 m, also before the first scan; the path extends half a
  // second of driving beyond both ends.
  EXPECT_NEAR((d.pose_at(0.05).translation() - d.pose_at(0.0).translation()).norm(), 0.25, 1e-6);
  EXPECT_NEAR((d.pose_at(-0.05).translation() - d.pose_at(0.0).translation()).norm(), 0.25, 1e-6);
  EXPECT_NEAR((d.pose_at(-0.5).translation() - d.pose_at(0.0).translation()).norm(), 2.5, 1e-6);
  const double end = d.times().back();
  const double tail = (d.pose_at(end + 0.5).translation() - d.pose_at(end).translation()).norm();
  EXPECT_GT(tail, 2.4);  // a chord: a little shorter than 2.5 m if the path is turning there
  EXPECT_LE(tail, 2.5 + 1e-6);
  EXPECT_GE(d.length(), 49.0);
}

TEST(Trajectory, OrbitFollowsTheGroundAroundAMesh) {
  TriangleMesh m;
  MeshBuilder mb(m);
  // A 30 x 30 m ground with a 2 m step up on the east half, and a house in the middle.
  mb.quad({-15, -15, 0}, {0, -15, 0}, {0, 15, 0}, {-15, 15, 0}, Vec3f::UnitZ());
  mb.box({0, -15, 0}, {15, 15, 2}, kAllFaces & ~kFaceMinZ);
  mb.box({-3, -3, 0}, {3, 3, 8});
  const Bvh bvh(m);
  TrajectoryConfig cfg;
  cfg.robots = 2;
  cfg.scans = 80;
  cfg.orbit_scale = 0.7;  // inside the ground's extent
  const auto drives = orbit_trajectories(bvh, cfg);
  ASSERT_EQ(drives.size(), 2u);
  for (const auto& d : drives) {
    for (const Pose& p : d.poses()) {
      const Vec3d t = p.translation();
      const double rx = t.x() / 10.5, ry = t.y() / 10.5;  // semi-axes 0.7 * 15
      EXPECT_NEAR(rx * rx + ry * ry, 1.0, 0.01);
      // Away from the step the sensor is 1.7 m above the local ground.
      if (t.x() < -2.5) {
        EXPECT_NEAR(t.z(), 1.7, 1e-6);
      }
      if (t.x() > 2.5) {
        EXPECT_NEAR(t.z(), 3.7, 1e-6);
      }
    }
  }
  EXPECT_GT((drives[0].poses()[0].translation() - drives[1].poses()[0].translation()).norm(), 15.0);
}

TEST(Trajectory, ConfigErrorsNameTheField) {
  TrajectoryConfig cfg;
  cfg.spacing = 0;
  try {
    street_trajectories(grid(), cfg);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("spacing"), std::string::npos);
  }
  StreetGrid one = grid();
  one.x_streets = {0};
  EXPECT_THROW(street_trajectories(one, TrajectoryConfig{}), Error);
}

}  // namespace
}  // namespace dnmap
