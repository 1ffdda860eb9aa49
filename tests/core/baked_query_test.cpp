// The baked map's dedicated query kernel against the generic engine path (BakedMap::query_reference) and
// against central finite differences of its own SDF.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "../../core/bench/synthetic_scene.hpp"
#include "dnmap/baked_map.hpp"
#include "dnmap/trainer.hpp"

namespace dnmap {
namespace {

struct Case {
  FeatureMode mode;
  int bits;
  bool fast;  // expected to run the dedicated kernel
};

BakedMap trained_baked(const Case& c, std::vector<Vec3f>& probes) {
  ModelConfig mc;
  mc.mode = c.mode;
  mc.bits = c.bits;
  NeuralMap map(mc);
  const auto hits = synthetic::sphere_hits(Vec3f(0.1f, 0.2f, -0.3f), 1.0f, 3.0f, 3000, 5);
  const SampleSet samples = synthetic::ray_samples(hits, {}, 2);
  map.allocate(synthetic::near_points(samples));
  TrainConfig tc;
  tc.batch = 1024;
  Trainer trainer(map, tc);
  trainer.set_samples(samples);
  trainer.train(20);
  // Ray samples in their natural order (coherent runs), near and far from the surface.
  for (size_t i = 0; i < samples.size(); i += 3) probes.push_back(samples[i].position());
  return bake(map);
}

// Points on voxel faces, edges and corners of every level (t = 0 exactly), just inside them, outside
// every voxel, beyond the Morton range and not finite, interleaved with surface points.
std::vector<Vec3f> hard_points(const BakedMap& baked, const std::vector<Vec3f>& probes) {
  std::vector<Vec3f> pts;
  const float leaf = baked.config().leaf_size;
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  std::mt19937 rng(4);
  for (size_t i = 0; i < probes.size(); i += 7) {
    const Vec3f& p = probes[i];
    for (int scale : {1, 2, 4}) {
      const float size = leaf * static_cast<float>(scale);
      const Vec3f snapped = (p / size).array().round().matrix() * size;
      pts.push_back(snapped);
      pts.push_back(Vec3f(snapped.x(), p.y(), p.z()));
      pts.push_back(Vec3f(snapped.x(), snapped.y(), p.z()));
      pts.push_back(snapped + Vec3f::Constant(1e-6f));
      pts.push_back(snapped - Vec3f::Constant(1e-6f));
    }
    pts.push_back(p);
    if (rng() % 4 == 0) pts.push_back(p + Vec3f(50.0f, 0.0f, 0.0f));  // outside any voxel
  }
  for (const Vec3f& q :
       {Vec3f(1e9f, 0.0f, 0.0f), Vec3f(-1e9f, 0.0f, 0.0f), Vec3f(nan, 0.0f, 0.0f), Vec3f(0.0f, inf, 0.0f),
        Vec3f(0.0f, 0.0f, -inf), Vec3f(3e5f, 3e5f, 3e5f), Vec3f::Zero().eval()})
    pts.push_back(q);
  return pts;
}

void expect_matches_reference(const BakedMap& baked, const std::vector<Vec3f>& pts) {
  const size_t n = pts.size();
  std::vector<float> fast(n), fast_g_sdf(n), ref(n);
  std::vector<Vec3f> fast_g(n), ref_g(n);
  std::vector<uint8_t> fast_obs(n), fast_g_obs(n), ref_obs(n);
  baked.query(pts, fast, fast_obs);
  baked.query_gradient(pts, fast_g_sdf, fast_g, fast_g_obs);
  baked.query_reference(pts, ref, ref_g, ref_obs, true);
  size_t observed = 0, one_sided = 0;
  for (size_t i = 0; i < n; ++i) {
    ASSERT_EQ(fast_obs[i], ref_obs[i]) << "point " << i << ": " << pts[i].transpose();
    ASSERT_EQ(fast_g_obs[i], ref_obs[i]) << "point " << i;
    observed += ref_obs[i];
    const float tol = 1e-5f * (1.0f + std::fabs(ref[i]));
    ASSERT_NEAR(fast[i], ref[i], tol) << "point " << i << ": " << pts[i].transpose();
    ASSERT_EQ(fast_g_sdf[i], fast[i]) << "point " << i;
    const float gtol = 1e-4f * (1.0f + ref_g[i].norm());
    if ((fast_g[i] - ref_g[i]).norm() <= gtol) continue;
    // The gradient jumps across a voxel face (trilinear weights) and a ReLU kink of the decoder; exactly
    // there the two paths' float rounding may pick different sides. Such a point must show one of the
    // generic path's one-sided gradients, 10 um away along a direction that crosses faces and kinks.
    ++one_sided;
    bool matches_a_side = false;
    for (const float sign : {1.0f, -1.0f}) {
      const std::vector<Vec3f> q = {pts[i] + sign * 1e-5f * Vec3f(1.0f, 0.7f, 0.3f)};
      std::vector<float> qs(1);
      std::vector<Vec3f> qg(1);
      std::vector<uint8_t> qo(1);
      baked.query_reference(q, qs, qg, qo, true);
      matches_a_side |= qo[0] && (fast_g[i] - qg[0]).norm() <= 1e-3f * (1.0f + qg[0].norm());
    }
    EXPECT_TRUE(matches_a_side) << "point " << i << " (" << pts[i].transpose() / baked.config().leaf_size
                                << " leaves): " << fast_g[i].transpose() << " vs " << ref_g[i].transpose();
  }
  EXPECT_LE(one_sided, n / 100 + 1) << "gradients differ at more points than lie on faces and kinks";
  EXPECT_GT(observed, n / 4);
  EXPECT_LT(observed, n);
}

class BakedQueryTest : public ::testing::TestWithParam<Case> {};

TEST_P(BakedQueryTest, FastKernelEqualsGenericPath) {
  std::vector<Vec3f> probes;
  const BakedMap baked = trained_baked(GetParam(), probes);
  ASSERT_EQ(baked.has_fast_query(), GetParam().fast);
  expect_matches_reference(baked, probes);
  expect_matches_reference(baked, hard_points(baked, probes));
  // Fewer points than the parallel threshold, and a partial chunk.
  expect_matches_reference(baked, std::vector<Vec3f>(probes.begin(), probes.begin() + 131));
  // The kernel's tables are built by the first query: copies made before it, queried first from several
  // threads at once, answer as the original does.
  const BakedMap fresh = trained_baked(GetParam(), probes), fresh_copy = fresh;
  std::vector<std::vector<float>> first(4, std::vector<float>(probes.size()));
  std::vector<std::vector<uint8_t>> first_obs(4, std::vector<uint8_t>(probes.size()));
  {
    std::vector<std::thread> threads;
    for (int t = 0; t < 4; ++t)
      threads.emplace_back([&, t] { (t % 2 ? fresh_copy : fresh).query(probes, first[t], first_obs[t]); });
    for (auto& th : threads) th.join();
  }
  // A copy shares the kernel's tables and answers the same.
  const BakedMap copy = baked;
  std::vector<float> a(probes.size()), b(probes.size());
  std::vector<uint8_t> oa(probes.size()), ob(probes.size());
  baked.query(probes, a, oa);
  copy.query(probes, b, ob);
  EXPECT_EQ(a, b);
  EXPECT_EQ(oa, ob);
  for (int t = 0; t < 4; ++t) {
    EXPECT_EQ(first[t], a) << "thread " << t;
    EXPECT_EQ(first_obs[t], oa) << "thread " << t;
  }
}

TEST_P(BakedQueryTest, GradientMatchesFiniteDifferences) {
  std::vector<Vec3f> probes;
  const BakedMap baked = trained_baked(GetParam(), probes);
  // Points well inside observed voxels of every level, away from faces where the gradient jumps (trilinear)
  // or bends (smoothstep) and the ReLU kinks make differences noisy: take those whose difference stencil
  // keeps every level's voxel, and compare in the aggregate.
  const float h = 1e-3f, leaf = baked.config().leaf_size;
  std::vector<Vec3f> pts;
  for (size_t i = 0; i < probes.size() && pts.size() < 300; i += 5) {
    const Vec3f t = (probes[i] / leaf).array() - (probes[i] / leaf).array().floor();
    if ((t.array() > 0.1f).all() && (t.array() < 0.9f).all()) pts.push_back(probes[i]);
  }
  ASSERT_GT(pts.size(), 100u);
  std::vector<float> sdf(pts.size());
  std::vector<Vec3f> grad(pts.size());
  std::vector<uint8_t> obs(pts.size());
  baked.query_gradient(pts, sdf, grad, obs);
  std::vector<Vec3f> stencil;
  for (const Vec3f& p : pts)
    for (int a = 0; a < 3; ++a)
      for (float sign : {1.0f, -1.0f}) {
        Vec3f q = p;
        q[a] += sign * h;
        stencil.push_back(q);
      }
  std::vector<float> s(stencil.size());
  std::vector<uint8_t> so(stencil.size());
  baked.query(stencil, s, so);
  int good = 0, checked = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    if (!obs[i]) continue;
    ++checked;
    Vec3f fd;
    for (int a = 0; a < 3; ++a) fd[a] = (s[6 * i + 2 * a] - s[6 * i + 2 * a + 1]) / (2 * h);
    if ((fd - grad[i]).norm() <= 2e-2f * (1.0f + grad[i].norm())) ++good;
  }
  ASSERT_GT(checked, 100);
  EXPECT_GE(good, checked * 95 / 100) << good << " of " << checked;
}

// Points on the outer faces, edges and corners of the allocated leaves (the neighbour beyond absent):
// observed on both paths, with the SDF of the leaf's own interpolation (continuous with the inside).
TEST_P(BakedQueryTest, OuterLeafFacesAreObservedAndContinuous) {
  std::vector<Vec3f> probes;
  const BakedMap baked = trained_baked(GetParam(), probes);
  const float leaf = baked.config().leaf_size;
  std::vector<Vec3i> leaves;
  baked.for_each_leaf([&](const Vec3i& v) { leaves.push_back(v); });
  auto allocated = [&](const Vec3i& v) { return baked.octree().find_voxel(baked.config().feature_levels - 1, v) != FlatHashMap::kMissing; };
  std::vector<Vec3f> boundary, inside;
  for (size_t i = 0; i < leaves.size(); i += 3) {
    const Vec3i& v = leaves[i];
    // The 26 face centres, edge midpoints and corners of the box (offsets 0, 0.5, 1 per axis).
    for (int c = 0; c < 27; ++c) {
      const Vec3i o(c % 3, (c / 3) % 3, c / 9);
      if (o == Vec3i(1, 1, 1)) continue;
      Vec3i beyond = v;  // the leaf across the outermost face, edge or corner
      for (int a = 0; a < 3; ++a) beyond[a] += o[a] == 0 ? -1 : (o[a] == 2 ? 1 : 0);
      if (allocated(beyond)) continue;
      const Vec3f p = (v.cast<float>() + o.cast<float>() * 0.5f) * leaf;
      boundary.push_back(p);
      const Vec3f centre = (v.cast<float>() + Vec3f::Constant(0.5f)) * leaf;
      inside.push_back(p + (centre - p) * 1e-3f);  // 0.1 mm towards the centre
    }
  }
  ASSERT_GT(boundary.size(), 100u);
  const size_t n = boundary.size();
  std::vector<float> a(n), b(n), ref(n);
  std::vector<uint8_t> oa(n), ob(n), oref(n);
  std::vector<Vec3f> gref(n);
  baked.query(boundary, a, oa);
  baked.query(inside, b, ob);
  baked.query_reference(boundary, ref, gref, oref, true);
  for (size_t i = 0; i < n; ++i) {
    ASSERT_EQ(oa[i], 1) << boundary[i].transpose();
    ASSERT_EQ(oref[i], 1) << boundary[i].transpose();
    ASSERT_NEAR(a[i], ref[i], 1e-5f * (1.0f + std::fabs(ref[i]))) << boundary[i].transpose();
    ASSERT_EQ(ob[i], 1) << inside[i].transpose();
    ASSERT_NEAR(a[i], b[i], 2e-3f) << boundary[i].transpose();  // |grad| of a few units over 0.2 mm
  }
}

INSTANTIATE_TEST_SUITE_P(
    Modes, BakedQueryTest,
    ::testing::Values(Case{FeatureMode::kDnmap, 8, true}, Case{FeatureMode::kDnmap, 4, true},
                      Case{FeatureMode::kDnmapDiscrete, 8, true}, Case{FeatureMode::kDnmapDiscrete, 6, true},
                      Case{FeatureMode::kDecompositionNaive, 6, true}, Case{FeatureMode::kVq, 4, true},
                      Case{FeatureMode::kVq, 8, true}, Case{FeatureMode::kShine, 8, false},
                      Case{FeatureMode::kDnmap, 12, false}),
    [](const ::testing::TestParamInfo<Case>& param_info) {
      std::string name = feature_mode_name(param_info.param.mode);
      for (char& ch : name)
        if (ch == '-') ch = '_';
      return name + "_" + std::to_string(param_info.param.bits);
    });

}  // namespace
}  // namespace dnmap
