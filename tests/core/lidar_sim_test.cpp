#include "dnmap/sim/lidar_sim.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <numbers>

namespace dnmap {
namespace {

// A closed room [0, 20] x [0, 14] x [0, 6], walls wound to face the inside, written out by hand.
TriangleMesh room() {
  TriangleMesh m;
  for (int i = 0; i < 8; ++i)
    m.vertices.emplace_back(i & 1 ? 20.0f : 0.0f, i & 2 ? 14.0f : 0.0f, i & 4 ? 6.0f : 0.0f);
  const int faces[6][4] = {{0, 1, 3, 2}, {4, 6, 7, 5}, {0, 4, 5, 1},
                           {2, 3, 7, 6}, {0, 2, 6, 4}, {1, 5, 7, 3}};
  for (const auto& f : faces) {
    m.triangles.emplace_back(f[0], f[1], f[2]);
    m.triangles.emplace_back(f[0], f[2], f[3]);
  }
  return m;
}

// Exact distance from `o` along unit `d` to the inside of the room: the nearest of its six planes.
double room_range(const Vec3d& o, const Vec3d& d) {
  const Vec3d hi(20, 14, 6);
  double best = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (d[a] > 0) best = std::min(best, (hi[a] - o[a]) / d[a]);
    if (d[a] < 0) best = std::min(best, -o[a] / d[a]);
  }
  return best;
}

Pose pose(double x, double y, double z, double yaw) {
  Pose p = Pose::Identity();
  p.translation() = Vec3d(x, y, z);
  p.linear() =
      (Eigen::AngleAxisd(yaw, Vec3d::UnitZ()) * Eigen::AngleAxisd(0.05, Vec3d::UnitX())).toRotationMatrix();
  return p;
}

TEST(LidarSim, Hdl64Elevations) {
  const auto el = beam_elevations_deg(LidarConfig{});
  ASSERT_EQ(el.size(), 64u);
  EXPECT_DOUBLE_EQ(el.front(), 2.0);
  EXPECT_NEAR(el.back(), -24.9, 1e-9);
  EXPECT_NEAR(el[31], -8.33, 1e-9);
  EXPECT_NEAR(el[32], -8.83, 1e-9);
  for (size_t i = 1; i < el.size(); ++i) EXPECT_LT(el[i], el[i - 1]);
  EXPECT_LT(el[0] - el[1], el[40] - el[41]);  // upper block denser than lower
  LidarConfig c;
  c.beams = 16;
  c.fov_up_deg = 15;
  c.fov_down_deg = -15;
  const auto vlp = beam_elevations_deg(c);
  ASSERT_EQ(vlp.size(), 16u);
  EXPECT_DOUBLE_EQ(vlp[0], 15.0);
  EXPECT_DOUBLE_EQ(vlp[15], -15.0);
  EXPECT_NEAR(vlp[1] - vlp[2], 2.0, 1e-12);
}

TEST(LidarSim, RoomRangesMatchExactGeometry) {
  const TriangleMesh mesh = room();
  const Bvh bvh(mesh);
  LidarConfig cfg;
  cfg.columns = 512;
  const LidarSimulator sim(bvh, cfg);
  const Pose p = pose(7.0, 5.0, 1.7, 0.6);
  const LidarScan scan = sim.scan(p, 0);
  ASSERT_EQ(scan.points.size(), 64u * 512u);  // a closed room returns every beam
  const auto el = beam_elevations_deg(cfg);
  double worst = 0.0;
  for (size_t i = 0; i < scan.points.size(); ++i) {
    const LidarPoint& q = scan.points[i];
    const Vec3d local(q.x, q.y, q.z);
    const double r = local.norm();
    const Vec3d world_dir = p.linear() * (local / r);
    worst = std::max(worst, std::abs(r - room_range(p.translation(), world_dir)));
    // The point lies on the beam's cone and in the column's firing direction.
    EXPECT_NEAR(std::asin(q.z / r) * 180.0 / std::numbers::pi, el[scan.beam[i]], 1e-3);
    const double az = std::atan2(q.y, q.x);
    const double expect_az = std::numbers::pi - 2.0 * std::numbers::pi * (scan.column[i] + 0.5) / 512.0;
    EXPECT_NEAR(std::remainder(az - expect_az, 2 * std::numbers::pi), 0.0, 1e-4);
    EXPECT_GE(q.reflectance, 0.0f);
    EXPECT_LE(q.reflectance, 1.0f);
  }
  EXPECT_LT(worst, 2e-4);
}

TEST(LidarSim, GroundPlaneRangeLimitsAndIncidence) {
  TriangleMesh plane;
  plane.vertices = {{-500, -500, 0}, {500, -500, 0}, {500, 500, 0}, {-500, 500, 0}};
  plane.triangles = {{0, 1, 2}, {0, 2, 3}};
  const Bvh bvh(plane);
  LidarConfig cfg;
  cfg.columns = 360;
  cfg.max_range = 40.0;
  const LidarSimulator sim(bvh, cfg);
  const double h = 1.7;
  const LidarScan scan = sim.scan(pose(0, 0, h, 0.0) * Pose(Eigen::AngleAxisd(-0.05, Vec3d::UnitX())), 3);
  // Beam b reaches the ground at h / sin(-elevation); only those within max_range return.
  const auto el = beam_elevations_deg(cfg);
  size_t expected = 0;
  for (double e : el)
    if (e < 0 && h / std::sin(-e * std::numbers::pi / 180.0) < cfg.max_range) expected += cfg.columns;
  EXPECT_EQ(scan.points.size(), expected);
  for (size_t i = 0; i < scan.points.size(); ++i) {
    const LidarPoint& q = scan.points[i];
    EXPECT_NEAR(q.z, -h, 1e-4);
    // Reflectance is the cosine of incidence: sin(-elevation) on a level ground plane.
    EXPECT_NEAR(q.reflectance, std::sin(-el[scan.beam[i]] * std::numbers::pi / 180.0), 1e-4);
  }
}

TEST(LidarSim, RangeNoiseAndDropoutStatistics) {
  const TriangleMesh mesh = room();
  const Bvh bvh(mesh);
  LidarConfig clean_cfg;
  clean_cfg.columns = 600;
  LidarConfig noisy_cfg = clean_cfg;
  noisy_cfg.range_noise_sigma = 0.05;
  noisy_cfg.seed = 42;
  const Pose p = pose(10, 7, 1.7, 0.0);
  const LidarScan clean = LidarSimulator(bvh, clean_cfg).scan(p, 5);
  const LidarScan noisy = LidarSimulator(bvh, noisy_cfg).scan(p, 5);
  ASSERT_EQ(clean.points.size(), noisy.points.size());
  double sum = 0, sum2 = 0;
  const size_t n = clean.points.size();
  int beyond3 = 0;
  for (size_t i = 0; i < n; ++i) {
    const auto& a = clean.points[i];
    const auto& b = noisy.points[i];
    const double ra = std::sqrt(double(a.x) * a.x + double(a.y) * a.y + double(a.z) * a.z);
    const double rb = std::sqrt(double(b.x) * b.x + double(b.y) * b.y + double(b.z) * b.z);
    const double e = rb - ra;
    sum += e;
    sum2 += e * e;
    beyond3 += std::abs(e) > 3 * 0.05;
    // Noise is along the beam: the direction is unchanged.
    EXPECT_NEAR(a.x / ra, b.x / rb, 1e-5);
  }
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_LT(std::abs(mean), 4 * 0.05 / std::sqrt(double(n)));
  EXPECT_NEAR(sd, 0.05, 0.05 * 0.02);
  EXPECT_NEAR(double(beyond3) / n, 0.0027, 0.0015);  // Gaussian tails

  // Same seed and scan: identical. Another scan index: different noise.
  const LidarScan again = LidarSimulator(bvh, noisy_cfg).scan(p, 5);
  const LidarScan other = LidarSimulator(bvh, noisy_cfg).scan(p, 6);
  EXPECT_EQ(0, std::memcmp(again.points.data(), noisy.points.data(), n * sizeof(LidarPoint)));
  EXPECT_NE(0, std::memcmp(other.points.data(), noisy.points.data(), n * sizeof(LidarPoint)));

  LidarConfig drop_cfg = clean_cfg;
  drop_cfg.dropout = 0.2;
  const LidarScan dropped = LidarSimulator(bvh, drop_cfg).scan(p, 5);
  const double kept = double(dropped.points.size()) / n;
  EXPECT_NEAR(kept, 0.8, 4 * std::sqrt(0.2 * 0.8 / n));
}

TEST(LidarSim, MotionDistortionFiresFromTheInterpolatedPose) {
  const TriangleMesh mesh = room();
  const Bvh bvh(mesh);
  LidarConfig cfg;
  cfg.columns = 256;
  cfg.motion_distortion = true;
  const LidarSimulator sim(bvh, cfg);
  const Pose a = pose(6, 5, 1.7, 0.2), b = pose(7, 5.5, 1.7, 0.35);  // 1.1 m and 8.6 deg in one sweep
  const LidarScan scan = sim.scan(a, b, 0);
  ASSERT_EQ(scan.points.size(), 64u * 256u);
  double worst_moving = 0.0, worst_static = 0.0;
  for (size_t i = 0; i < scan.points.size(); ++i) {
    const LidarPoint& q = scan.points[i];
    const Vec3d local(q.x, q.y, q.z);
    const double r = local.norm();
    const Pose at = interpolate_pose(a, b, sim.column_time_fraction(scan.column[i]));
    worst_moving =
        std::max(worst_moving, std::abs(r - room_range(at.translation(), at.linear() * local / r)));
    worst_static = std::max(worst_static, std::abs(r - room_range(a.translation(), a.linear() * local / r)));
    // The recorded surface point is where the beam really met the room: the firing pose applied to the
    // point, however distorted the sweep.
    EXPECT_LT((scan.surface[i].cast<double>() - at * local).norm(), 1e-3);
  }
  ASSERT_EQ(scan.surface.size(), scan.points.size());
  EXPECT_LT(worst_moving, 2e-4);
  EXPECT_GT(worst_static, 0.5);  // read with the start pose, the sweep is visibly distorted
}

TEST(LidarSim, InterpolatePoseEnds) {
  const Pose a = pose(1, 2, 3, 0.1), b = pose(4, -2, 3, 2.0);
  EXPECT_TRUE(interpolate_pose(a, b, 0.0).isApprox(a, 1e-12));
  EXPECT_TRUE(interpolate_pose(a, b, 1.0).isApprox(b, 1e-12));
  const Pose m = interpolate_pose(a, b, 0.5);
  EXPECT_TRUE(m.translation().isApprox(Vec3d(2.5, 0, 3)));
  EXPECT_NEAR(Eigen::AngleAxisd(a.linear().transpose() * m.linear()).angle(),
              Eigen::AngleAxisd(m.linear().transpose() * b.linear()).angle(), 1e-9);
}

TEST(LidarSim, ConfigErrorsNameTheField) {
  const TriangleMesh mesh = room();
  const Bvh bvh(mesh);
  auto message = [&](auto edit) {
    LidarConfig c;
    edit(c);
    try {
      LidarSimulator sim(bvh, c);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message([](LidarConfig& c) { c.beams = 0; }).find("beams"), std::string::npos);
  EXPECT_NE(message([](LidarConfig& c) { c.dropout = 1.5; }).find("dropout"), std::string::npos);
  EXPECT_NE(message([](LidarConfig& c) { c.range_noise_sigma = -1; }).find("range_noise_sigma"),
            std::string::npos);
  EXPECT_NE(message([](LidarConfig& c) { c.min_range = 200; }).find("min_range"), std::string::npos);
  EXPECT_NE(message([](LidarConfig& c) { c.elevations_deg = {1.0}; }).find("elevations_deg"),
            std::string::npos);
  EXPECT_EQ(message([](LidarConfig&) {}), "");
}

}  // namespace
}  // namespace dnmap
