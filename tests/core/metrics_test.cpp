#include "dnmap/metrics.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

namespace dnmap {
namespace {

std::vector<Vec3f> random_cloud(std::size_t n, unsigned seed, float extent = 1.0f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, extent);
  std::vector<Vec3f> out(n);
  for (auto& p : out) p = {u(rng), u(rng), u(rng)};
  return out;
}

std::vector<float> brute_nearest(const std::vector<Vec3f>& q, const std::vector<Vec3f>& ref) {
  std::vector<float> d(q.size(), std::numeric_limits<float>::infinity());
  for (std::size_t i = 0; i < q.size(); ++i)
    for (const auto& r : ref) d[i] = std::min(d[i], (q[i] - r).norm());
  return d;
}

TEST(Metrics, KdTreeMatchesBruteForce) {
  const auto a = random_cloud(1500, 1), b = random_cloud(2000, 2);
  const auto fast = nearest_distances(a, b), slow = brute_nearest(a, b);
  ASSERT_EQ(fast.size(), slow.size());
  for (std::size_t i = 0; i < fast.size(); ++i) EXPECT_NEAR(fast[i], slow[i], 1e-5f);
  EXPECT_TRUE(std::isinf(nearest_distances(a, {})[0]));
}

TEST(Metrics, CloudMetricsMatchBruteForce) {
  // Clouds of different extents so that every branch (dropped, clamped, within threshold) is hit.
  auto pred = random_cloud(1200, 3, 1.0f), gt = random_cloud(900, 4, 1.4f);
  for (int i = 0; i < 50; ++i) pred.emplace_back(5.0f + i * 0.01f, 0.0f, 0.0f);  // dropped from accuracy
  for (int i = 0; i < 20; ++i) gt.emplace_back(0.0f, 10.0f + i * 0.01f, 0.0f);   // clamped in completion
  EvalConfig cfg;
  cfg.downsample = 1e-5f;  // below the clouds' spacing: no two points share a voxel
  cfg.threshold = 0.08f;
  const Metrics m = compare_point_clouds(pred, gt, cfg);
  ASSERT_EQ(m.pred_points, pred.size());
  ASSERT_EQ(m.gt_points, gt.size());
  const auto dp = brute_nearest(pred, gt), dg = brute_nearest(gt, pred);
  double acc = 0, com = 0;
  int acc_n = 0, p_in = 0, r_in = 0;
  for (float d : dp) {
    if (d <= 0.2f) acc += d, ++acc_n;
    p_in += d < 0.08f;
  }
  bool clamped = false;
  for (float d : dg) {
    clamped = clamped || d > 2.0f;
    com += std::min(d, 2.0f);
    r_in += d < 0.08f;
  }
  const double P = double(p_in) / dp.size(), R = double(r_in) / dg.size();
  EXPECT_NEAR(m.accuracy, acc / acc_n, 1e-6);
  EXPECT_NEAR(m.completion, com / dg.size(), 1e-6);
  EXPECT_NEAR(m.chamfer_l1, 0.5 * (acc / acc_n + com / dg.size()), 1e-6);
  EXPECT_NEAR(m.precision, P, 1e-9);
  EXPECT_NEAR(m.recall, R, 1e-9);
  EXPECT_NEAR(m.f_score, 2 * P * R / (P + R), 1e-9);
  EXPECT_LT(m.precision, 1.0);
  EXPECT_TRUE(clamped);
  EXPECT_LT(acc_n, static_cast<int>(dp.size()));  // the far points were dropped from the accuracy
}

TEST(Metrics, SurfaceSamplesAreOnTheMeshAndAreaWeighted) {
  TriangleMesh m;  // two triangles in z = 0 (area 0.5) and x = 3 (area 1.5)
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {3, 0, 0}, {3, 1, 0}, {3, 0, 3}};
  m.triangles = {{0, 1, 2}, {3, 4, 5}};
  const auto pts = sample_surface(m, 40000, 9);
  ASSERT_EQ(pts.size(), 40000u);
  int first = 0;
  for (const auto& p : pts) {
    if (std::abs(p.z()) < 1e-6f) {
      ++first;
      EXPECT_LE(p.x() + p.y(), 1.0f + 1e-5f);
      EXPECT_GE(p.x(), -1e-6f);
      EXPECT_GE(p.y(), -1e-6f);
    } else {
      EXPECT_NEAR(p.x(), 3.0f, 1e-5f);
      EXPECT_LE(p.y() / 1.0f + p.z() / 3.0f, 1.0f + 1e-5f);
    }
  }
  EXPECT_NEAR(first / 40000.0, 0.25, 0.01);
  EXPECT_EQ(sample_surface(m, 100, 9), sample_surface(m, 100, 9));
  EXPECT_NE(sample_surface(m, 100, 9), sample_surface(m, 100, 10));
}

TriangleMesh plane(float z, float size, int n) {
  TriangleMesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) m.vertices.emplace_back(size * i / n, size * j / n, z);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int a = j * (n + 1) + i;
      m.triangles.emplace_back(a, a + 1, a + n + 2);
      m.triangles.emplace_back(a, a + n + 2, a + n + 1);
    }
  return m;
}

TEST(Metrics, MeshProtocolOnShiftedPlanes) {
  EvalConfig cfg;
  cfg.sample_count = 200000;
  const TriangleMesh gt = plane(0.0f, 2.0f, 4);
  const Metrics same = evaluate_mesh(gt, gt, cfg);
  EXPECT_LT(same.accuracy, 0.01);  // only the 2 cm down-sampling separates the clouds
  EXPECT_LT(same.completion, 0.01);
  EXPECT_GT(same.f_score, 0.99);
  // Shifted 5 cm: but the GT box only widens 2 cm in z, so the crop removes everything.
  const Metrics shifted = evaluate_mesh(plane(0.05f, 2.0f, 4), gt, cfg);
  EXPECT_EQ(shifted.pred_points, 0u);
  EXPECT_NEAR(shifted.completion, cfg.trunc_com, 1e-9);
  EXPECT_EQ(shifted.f_score, 0.0);
  cfg.crop_z_margin = 0.1f;
  const Metrics near = evaluate_mesh(plane(0.05f, 2.0f, 4), gt, cfg);
  EXPECT_NEAR(near.accuracy, 0.05, 0.005);
  EXPECT_NEAR(near.completion, 0.05, 0.005);
  EXPECT_GT(near.f_score, 0.99);  // within the 10 cm threshold
  // A larger prediction is cropped to the GT box before sampling.
  const Metrics big = evaluate_mesh(plane(0.0f, 6.0f, 12), gt, cfg);
  EXPECT_GT(big.precision, 0.99);
  // Against points: the same numbers as against the sampled GT mesh.
  auto gt_pts = sample_surface(gt, 200000, 5);
  for (float x : {0.0f, 2.0f})
    for (float y : {0.0f, 2.0f}) gt_pts.emplace_back(x, y, 0.0f);  // the GT bounds are the plane's
  const Metrics pts = evaluate_mesh_against_points(plane(0.05f, 2.0f, 4), gt_pts, cfg);
  EXPECT_NEAR(pts.accuracy, near.accuracy, 0.002);
  EXPECT_NEAR(pts.completion, near.completion, 0.002);
}

TEST(Metrics, CropKeepsWholeTrianglesInside) {
  const TriangleMesh m = plane(0.0f, 2.0f, 2);  // 8 triangles on a 1 m grid
  Aabb box;
  box.extend(Vec3f(-0.1f, -0.1f, -0.1f));
  box.extend(Vec3f(1.05f, 1.05f, 0.1f));
  const TriangleMesh c = crop_mesh(m, box);
  EXPECT_EQ(c.triangles.size(), 2u);
  EXPECT_EQ(c.vertices.size(), 4u);
  EXPECT_NEAR(c.surface_area(), 1.0, 1e-6);
}

TEST(Metrics, JsonAndBadConfig) {
  Metrics m;
  m.accuracy = 0.0123;
  m.f_score = 0.5;
  const std::string j = to_json(m);
  EXPECT_NE(j.find("\"accuracy_cm\": 1.230"), std::string::npos) << j;
  EXPECT_NE(j.find("\"f_score\": 0.500000"), std::string::npos) << j;
  EvalConfig cfg;
  cfg.threshold = -1.0f;
  EXPECT_THROW(cfg.validate(), Error);
  EXPECT_THROW(compare_point_clouds(random_cloud(3, 1), {}, EvalConfig{}), Error);
}

}  // namespace
}  // namespace dnmap

namespace dnmap {
namespace {

void quad(TriangleMesh& m, const Vec3f& a, const Vec3f& b, const Vec3f& c, const Vec3f& d) {
  const int base = static_cast<int>(m.vertices.size());
  for (const Vec3f& v : {a, b, c, d}) m.vertices.push_back(v);
  m.triangles.emplace_back(base, base + 1, base + 2);
  m.triangles.emplace_back(base, base + 2, base + 3);
}

// A loss of one kind of surface shows in its slice: the ground truth is a 10 x 10 m floor, a 10 x 5 m
// wall and a 45-degree ramp; the prediction has the ramp and the near half of the floor (x < 20), not the
// wall.
TEST(Metrics, SlicesByOrientationAndRangeShowWhatIsMissing) {
  TriangleMesh gt, pred;
  quad(gt, {15, 0, 0}, {25, 0, 0}, {25, 10, 0}, {15, 10, 0});    // floor, x 15..25
  quad(gt, {15, 12, 0}, {25, 12, 0}, {25, 12, 5}, {15, 12, 5});  // wall at y = 12
  quad(gt, {15, -5, 0}, {25, -5, 0}, {25, -1, 4}, {15, -1, 4});  // ramp, 45 degrees
  quad(pred, {15, 0, 0}, {20, 0, 0}, {20, 10, 0}, {15, 10, 0});  // the near half of the floor
  quad(pred, {15, -5, 0}, {25, -5, 0}, {25, -1, 4}, {15, -1, 4});
  EvalConfig cfg;
  cfg.sample_count = 100000;
  const std::vector<Vec3f> sensors = {Vec3f(0, 5, 0)};
  const Metrics m = evaluate_mesh(pred, gt, cfg, sensors);
  ASSERT_EQ(m.by_orientation.size(), 3u);
  EXPECT_EQ(m.by_orientation[0].name, "horizontal");
  // Areas 100, 50, 56.6 m^2: shares close to the areas' (they count 2 cm voxels, fewer per square metre on
  // the 45-degree ramp); the floor half recalled, the wall not at all, the ramp whole.
  const double total = 100 + 50 + 40 * std::sqrt(2.0);
  EXPECT_NEAR(m.by_orientation[0].share, 100 / total, 0.05);
  EXPECT_NEAR(m.by_orientation[1].share, 50 / total, 0.05);
  EXPECT_NEAR(m.by_orientation[2].share, 40 * std::sqrt(2.0) / total, 0.05);
  EXPECT_NEAR(m.by_orientation[0].recall, 0.5, 0.03);
  EXPECT_LT(m.by_orientation[1].recall, 0.01);
  EXPECT_GT(m.by_orientation[2].recall, 0.99);
  // The wall is 2 m from the floor's edge and the ramp: its completion is the distance to them.
  EXPECT_GT(m.by_orientation[1].completion, 1.5);
  double shares = 0;
  for (const MetricsSlice& s : m.by_orientation) shares += s.share;
  EXPECT_NEAR(shares, 1.0, 1e-9);
  // By range from (0, 5, 0): everything lies 15 to ~28 m away; the 10-20 m slice is the near floor, part
  // of the wall and ramp, the 20-30 m slice the rest.
  ASSERT_EQ(m.by_range.size(), 5u);
  EXPECT_EQ(m.by_range[0].gt_points, 0u);
  EXPECT_EQ(m.by_range[3].gt_points, 0u);
  EXPECT_GT(m.by_range[1].recall, m.by_range[2].recall);
  // Without sensors there is no range slice; the JSON names every slice.
  EXPECT_TRUE(evaluate_mesh(pred, gt, cfg).by_range.empty());
  const std::string js = to_json(m);
  EXPECT_NE(js.find("\"by_orientation\": [{\"name\": \"horizontal\""), std::string::npos) << js;
  EXPECT_NE(js.find("\"name\": \"20-30 m\""), std::string::npos) << js;
}

}  // namespace
}  // namespace dnmap
