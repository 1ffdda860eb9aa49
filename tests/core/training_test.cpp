// Training converges on analytic scenes (the learned zero level set lies near the true surface) and is
// deterministic for a seed, whatever the thread count.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <functional>

#include "../../core/bench/synthetic_scene.hpp"
#include "dnmap/trainer.hpp"

namespace dnmap {
namespace {

struct SurfaceError {
  double mean = 0, p95 = 0;
  int sign_errors = 0;
};

// Distance from true surface points to the learned zero level set, searched along the true normal within
// +-kSearch (no crossing counts as kSearch), and sign checks 8 cm to either side.
constexpr float kSearch = 0.2f;
SurfaceError surface_error(const NeuralMap& map, const std::vector<Vec3f>& surface,
                           const std::vector<Vec3f>& normals) {
  const int steps = 100;
  std::vector<Vec3f> line;
  for (size_t i = 0; i < surface.size(); ++i)
    for (int k = 0; k <= steps; ++k)
      line.push_back(surface[i] + normals[i] * (kSearch * (2.0f * k / steps - 1.0f)));
  std::vector<float> sdf(line.size());
  std::vector<uint8_t> obs(line.size());
  map.query(line, sdf, obs);
  std::vector<double> d;
  SurfaceError e;
  for (size_t i = 0; i < surface.size(); ++i) {
    const float* f = sdf.data() + i * (steps + 1);
    if (!obs[i * (steps + 1) + steps / 2]) continue;
    double best = kSearch;
    for (int k = 0; k < steps; ++k)
      if ((f[k] <= 0) != (f[k + 1] <= 0)) {
        const double t0 = kSearch * (2.0 * k / steps - 1.0), t1 = kSearch * (2.0 * (k + 1) / steps - 1.0);
        const double t = t0 + (t1 - t0) * f[k] / (f[k] - f[k + 1]);
        best = std::min(best, std::fabs(t));
      }
    d.push_back(best);
    const uint8_t* o = obs.data() + i * (steps + 1);
    if (o[steps / 2 + 40] && f[steps / 2 + 40] <= 0) ++e.sign_errors;  // 8 cm outside must be free space
    if (o[steps / 2 - 40] && f[steps / 2 - 40] >= 0) ++e.sign_errors;  // 8 cm behind must be inside
  }
  for (double v : d) e.mean += v / d.size();
  std::sort(d.begin(), d.end());
  e.p95 = d[d.size() * 95 / 100];
  return e;
}

// Trains on the scene's ray samples and measures at hits seen within 60 degrees of their normal and away
// from the scene's border (where one side has no data).
SurfaceError train_and_measure(FeatureMode mode, const std::vector<synthetic::Hit>& hits,
                               const std::function<Vec3f(const Vec3f&)>& normal_at,
                               const std::function<bool(const Vec3f&)>& interior, int iterations) {
  ModelConfig mc;
  mc.mode = mode;
  NeuralMap map(mc);
  const SampleSet samples = synthetic::ray_samples(hits, {}, 4);
  map.allocate(synthetic::near_points(samples));
  TrainConfig tc;
  tc.batch = 2048;
  tc.lr_drop_iteration = iterations * 3 / 4;
  tc.threads = 1;  // the multi-threaded path is covered by the determinism test
  Trainer trainer(map, tc);
  trainer.set_samples(samples);
  trainer.train(iterations);
  std::vector<Vec3f> surface, normals;
  for (size_t i = 0; i < hits.size(); i += 5) {
    const Vec3f n = normal_at(hits[i].point);
    if (n.dot((hits[i].origin - hits[i].point).normalized()) < 0.5f || !interior(hits[i].point)) continue;
    surface.push_back(hits[i].point);
    normals.push_back(n);
  }
  const SurfaceError e = surface_error(map, surface, normals);
  std::printf("%s: zero level set mean %.4f m, p95 %.4f m, sign errors %d\n", feature_mode_name(mode), e.mean,
              e.p95, e.sign_errors);
  return e;
}

std::vector<synthetic::Hit> plane_hits() {
  // A 4 m x 4 m patch of the tilted plane z = 0.07 + 0.1 x (off the voxel grid) from 1.8 m above its centre.
  std::mt19937 rng(2);
  std::uniform_real_distribution<float> u(-2.0f, 2.0f);
  std::vector<synthetic::Hit> hits;
  for (int i = 0; i < 12000; ++i) {
    const float x = u(rng), y = u(rng);
    hits.push_back({Vec3f(0, 0, 1.8f), Vec3f(x, y, 0.07f + 0.1f * x)});
  }
  return hits;
}

// Tolerances: the zero level set lies within 2 cm (plane) / 2.5 cm (sphere) of the true surface on average
// and 95% of the points within 5 / 6 cm, after 400 iterations at batch 2048 (the paper trains 20000 x 8192).
TEST(Training, DnmapPlaneConverges) {
  const auto e = train_and_measure(
      FeatureMode::kDnmap, plane_hits(), [](const Vec3f&) { return Vec3f(-0.1f, 0, 1).normalized(); },
      [](const Vec3f& p) { return std::fabs(p.x()) < 1.6f && std::fabs(p.y()) < 1.6f; }, 400);
  EXPECT_LT(e.mean, 0.02) << "mean distance to the zero level set (m)";
  EXPECT_LT(e.p95, 0.05);
  EXPECT_EQ(e.sign_errors, 0);
}

const Vec3f kSphereCentre(0.3f, -0.2f, 0.1f);
Vec3f sphere_normal(const Vec3f& p) {
  return (p - kSphereCentre).normalized();
}
bool sphere_interior(const Vec3f&) {
  return true;
}

TEST(Training, DnmapSphereConverges) {
  const auto hits = synthetic::sphere_hits(kSphereCentre, 1.0f, 3.0f, 12000, 5);
  const auto e = train_and_measure(FeatureMode::kDnmap, hits, sphere_normal, sphere_interior, 400);
  EXPECT_LT(e.mean, 0.025) << "mean distance to the zero level set (m)";
  EXPECT_LT(e.p95, 0.06);
  EXPECT_LE(e.sign_errors, 5);
}

TEST(Training, ShineSphereConverges) {
  const auto hits = synthetic::sphere_hits(kSphereCentre, 1.0f, 3.0f, 12000, 6);
  const auto e = train_and_measure(FeatureMode::kShine, hits, sphere_normal, sphere_interior, 400);
  EXPECT_LT(e.mean, 0.025);
  EXPECT_LT(e.p95, 0.06);
  EXPECT_LE(e.sign_errors, 5);
}

std::vector<std::vector<float>> train_snapshot(int threads, uint64_t seed) {
  ModelConfig mc;
  NeuralMap map(mc);
  const SampleSet samples = synthetic::ray_samples(plane_hits(), {}, 4);
  map.allocate(synthetic::near_points(samples));
  TrainConfig tc;
  tc.batch = 2048;
  tc.threads = threads;
  tc.seed = seed;
  Trainer trainer(map, tc);
  trainer.set_samples(samples);
  trainer.train(15);
  std::vector<std::vector<float>> params;
  for (auto& g : map.parameters()) params.emplace_back(g.values.begin(), g.values.end());
  return params;
}

TEST(Training, DeterministicForSeedAndThreads) {
  const auto a = train_snapshot(2, 7), b = train_snapshot(2, 7), c = train_snapshot(1, 7),
             d = train_snapshot(2, 8);
  EXPECT_EQ(a, b);  // bit-identical
  EXPECT_EQ(a, c);  // the thread count does not change the result either
  EXPECT_NE(a, d);
}

TEST(Training, FrozenSharedModelStaysFixedAndEveryGroupTrainsOtherwise) {
  for (bool freeze : {false, true}) {
    ModelConfig mc;
    NeuralMap map(mc);
    const SampleSet samples = synthetic::ray_samples(plane_hits(), {}, 4);
    map.allocate(synthetic::near_points(samples));
    std::vector<std::vector<float>> before;
    for (auto& g : map.parameters()) before.emplace_back(g.values.begin(), g.values.end());
    TrainConfig tc;
    tc.batch = 1024;
    tc.freeze_shared = freeze;
    Trainer trainer(map, tc);
    trainer.set_samples(samples);
    trainer.train(5);
    auto groups = map.parameters();
    for (size_t g = 0; g < groups.size(); ++g) {
      const bool same = std::equal(before[g].begin(), before[g].end(), groups[g].values.begin());
      if (freeze && groups[g].shared)
        EXPECT_TRUE(same) << groups[g].name;
      else
        EXPECT_FALSE(same) << groups[g].name << " did not train";
    }
  }
}

TEST(TrainConfig, ValidateNamesTheField) {
  TrainConfig tc;
  tc.batch = 0;
  try {
    tc.validate();
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("batch"), std::string::npos);
  }
  ModelConfig mc;
  mc.bits = 17;
  EXPECT_THROW(mc.validate(), Error);
  EXPECT_THROW(parse_feature_mode("dnmapp"), Error);
  EXPECT_EQ(parse_feature_mode("decomposition-naive"), FeatureMode::kDecompositionNaive);
}

}  // namespace
}  // namespace dnmap
