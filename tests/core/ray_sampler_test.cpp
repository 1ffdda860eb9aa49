#include "dnmap/ray_sampler.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstring>
#include <map>
#include <random>

#include "dnmap/voxel_filter.hpp"

namespace dnmap {
namespace {

TEST(VoxelFilter, CentroidPerVoxelAgainstBruteForce) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-2.0f, 2.0f);
  std::vector<Vec3f> pts(5000);
  for (auto& p : pts) p = {u(rng), u(rng), u(rng)};
  pts.push_back(Vec3f(std::nanf(""), 0, 0));
  const float voxel = 0.3f;
  const auto out = voxel_downsample(pts, voxel);
  std::map<std::array<int, 3>, std::pair<Vec3d, int>> groups;
  for (const auto& p : pts) {
    if (!p.allFinite()) continue;
    const std::array<int, 3> k = {int(std::floor(p.x() / voxel)), int(std::floor(p.y() / voxel)),
                                  int(std::floor(p.z() / voxel))};
    auto& g = groups.try_emplace(k, Vec3d::Zero(), 0).first->second;  // Eigen does not zero-initialise
    g.first += p.cast<double>();
    ++g.second;
  }
  ASSERT_EQ(out.size(), groups.size());
  for (const auto& q : out) {
    const std::array<int, 3> k = {int(std::floor(q.x() / voxel)), int(std::floor(q.y() / voxel)),
                                  int(std::floor(q.z() / voxel))};
    const auto it = groups.find(k);
    ASSERT_NE(it, groups.end());
    EXPECT_LT((q.cast<double>() - it->second.first / it->second.second).norm(), 1e-5);
  }
  EXPECT_THROW(voxel_downsample(pts, 0.0f), Error);
}

TEST(RaySampler, PreprocessCropsDownsamplesAndTransforms) {
  Scan scan;
  scan.points = {{1.0f, 0, 0},                              // closer than min_range
                 {60.0f, 0, 0},                             // beyond max_range
                 {5.0f, 0, -3.5f},                          // below min_z
                 {5.02f, 0, 0.01f}, {5.03f, 0.01f, 0.02f},  // one 5 cm voxel
                 {0, 7.0f, 0}};
  scan.pose = Pose::Identity();
  scan.pose.translation() << 10, 0, 1;
  scan.frame = 4;
  const PreparedScan p = preprocess(scan, PreprocessConfig{});
  ASSERT_EQ(p.points.size(), 2u);
  EXPECT_EQ(p.frame, 4);
  EXPECT_LT((p.origin - Vec3f(10, 0, 1)).norm(), 1e-6);
  EXPECT_LT((p.points[0] - Vec3f(15.025f, 0.005f, 1.015f)).norm(), 1e-4);
  EXPECT_LT((p.points[1] - Vec3f(10, 7, 1)).norm(), 1e-5);
}

PreparedScan wall_scan() {
  // End points on the plane x = 10 seen from (0, 0, 0.5).
  PreparedScan s;
  s.origin = Vec3f(0, 0, 0.5f);
  for (int i = -20; i <= 20; ++i)
    for (int j = -5; j <= 5; ++j) s.points.emplace_back(10.0f, 0.4f * i, 0.5f + 0.3f * j);
  s.frame = 2;
  return s;
}

TEST(RaySampler, LabelsAreSignedDisplacementAlongTheRay) {
  const PreparedScan scan = wall_scan();
  SamplingConfig cfg;
  cfg.free_mode = FreeSpaceMode::kUniform;  // free samples between the sensor and the end point only
  const RaySampler sampler(cfg);
  SampleSet out;
  ASSERT_EQ(sampler.sample(scan, out), scan.points.size() * 9);
  const float band = 3.0f * cfg.sigma;
  for (std::size_t r = 0; r < scan.points.size(); ++r) {
    const Vec3f end = scan.points[r], dir = (end - scan.origin).normalized();
    const float range = (end - scan.origin).norm();
    for (int k = 0; k < 9; ++k) {
      const RaySample& s = out[r * 9 + static_cast<std::size_t>(k)];
      const Vec3f d = s.position() - end;
      // On the ray, at signed distance = label from the end point (positive behind the wall).
      EXPECT_LT((d - dir * d.dot(dir)).norm(), 1e-4f);
      EXPECT_NEAR(d.dot(dir), s.sdf, 1e-4f);
      if (k < 3) {
        EXPECT_EQ(s.near_surface, 1);
        EXPECT_LE(std::abs(s.sdf), band + 1e-6f);
        // Behind the wall iff the label is positive: the geometry agrees with the sign.
        EXPECT_EQ(s.x > 10.0f, s.sdf > 0.0f);
      } else {
        EXPECT_EQ(s.near_surface, 0);
        EXPECT_LE(s.sdf, 0.0f);
        EXPECT_GE(s.sdf, -range - 1e-4f);
        EXPECT_LE(s.x, 10.0f + 1e-4f);
      }
    }
  }
  // A ray perpendicular to the wall: the label is the true signed distance to the plane, sign flipped.
  PreparedScan one;
  one.origin = Vec3f(0, 0, 0);
  one.points = {Vec3f(10, 0, 0)};
  out.clear();
  sampler.sample(one, out);
  for (const auto& s : out) EXPECT_NEAR(s.sdf, s.x - 10.0f, 1e-5f);
}

TEST(RaySampler, SurfaceSamplesCoverTheBandUniformly) {
  PreparedScan scan;
  scan.origin = Vec3f::Zero();
  for (int i = 0; i < 20000; ++i) scan.points.emplace_back(5.0f, 0.001f * i, 0);
  SamplingConfig cfg;
  cfg.free_samples = 0;
  cfg.surface_samples = 1;
  SampleSet out;
  RaySampler(cfg).sample(scan, out);
  double mean = 0.0, sq = 0.0;
  for (const auto& s : out) {
    mean += s.sdf;
    sq += s.sdf * s.sdf;
  }
  mean /= out.size();
  sq /= out.size();
  const double band = 0.15;  // uniform on [-b, b]: mean 0, variance b^2 / 3
  EXPECT_NEAR(mean, 0.0, 0.005);
  EXPECT_NEAR(sq, band * band / 3.0, 0.0005);
}

TEST(RaySampler, DepthRatioReachesBehindTheSurface) {
  const PreparedScan scan = wall_scan();
  SamplingConfig cfg;
  cfg.free_mode = FreeSpaceMode::kDepthRatio;
  cfg.begin_ratio = 0.5f;
  cfg.end_dist = 1.0f;
  SampleSet out;
  RaySampler(cfg).sample(scan, out);
  bool behind = false;
  for (std::size_t r = 0; r < scan.points.size(); ++r) {
    const float range = (scan.points[r] - scan.origin).norm();
    for (int k = 3; k < 9; ++k) {
      const float label = out[r * 9 + static_cast<std::size_t>(k)].sdf;
      EXPECT_GE(label, -0.5f * range - 1e-4f);
      EXPECT_LE(label, 1.0f + 1e-4f);
      behind = behind || label > 0.0f;
    }
  }
  EXPECT_TRUE(behind);
}

TEST(RaySampler, DeterministicForASeedWhateverTheThreads) {
  const PreparedScan scan = wall_scan();
  SamplingConfig cfg;
  SampleSet a, b, c;
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  RaySampler(cfg).sample(scan, a);
  omp_set_num_threads(std::max(2, threads));
  RaySampler(cfg).sample(scan, b);
  omp_set_num_threads(threads);
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size() * sizeof(RaySample)), 0);
  cfg.seed = 7;
  RaySampler(cfg).sample(scan, c);
  EXPECT_NE(std::memcmp(a.data(), c.data(), a.size() * sizeof(RaySample)), 0);
}

TEST(RaySampler, RejectsBadConfig) {
  SamplingConfig cfg;
  cfg.sigma = 0.0f;
  EXPECT_THROW(RaySampler{cfg}, Error);
  EXPECT_THROW(parse_free_space_mode("gaussian"), Error);
}

}  // namespace
}  // namespace dnmap
