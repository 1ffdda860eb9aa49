// Analytic loss gradients of every parameter group and the spatial gradient, checked against central
// finite differences of an independent double-precision reference (reference_model.hpp).
#include <gtest/gtest.h>

#include <random>
#include <utility>

#include "dnmap/trainer.hpp"
#include "reference_model.hpp"

namespace dnmap {
namespace {

using testing::ReferenceModel;

struct Scene {
  std::vector<Vec3f> surface;
  std::vector<RaySample> batch;
};

// Points on a tilted plane patch; half the batch near it (in allocated voxels), half scattered (some
// outside).
Scene make_scene(uint32_t seed, int n_batch) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  Scene s;
  for (int i = 0; i < 300; ++i) {
    const float x = u(rng), y = u(rng);
    s.surface.emplace_back(x, y, 0.2f * x - 0.1f * y + 0.05f * u(rng));
  }
  for (int i = 0; i < n_batch; ++i) {
    RaySample r;
    const Vec3f p = s.surface[rng() % s.surface.size()];
    const bool near = i % 2 == 0;
    const Vec3f q = near ? p + Vec3f(0.02f * u(rng), 0.02f * u(rng), 0.1f * u(rng))
                         : p + Vec3f(0.8f * u(rng), 0.8f * u(rng), 0.8f * u(rng));
    r.x = q.x();
    r.y = q.y();
    r.z = q.z();
    r.sdf = q.z() - p.z();
    r.near_surface = near;
    s.batch.push_back(r);
  }
  return s;
}

// Spreads the parameters so that bits, ReLUs and features take varied values (init is nearly zero).
void randomise(NeuralMap& map, uint32_t seed) {
  std::mt19937 rng(seed);
  for (auto& g : map.parameters()) {
    if (g.name == "decoder") continue;
    const float scale = g.name.rfind("table", 0) == 0 ? 1.0f : 0.3f;
    std::normal_distribution<float> n(0.0f, scale);
    for (float& v : g.values) v = n(rng);
  }
}

double sigmoid_prime(double v) {
  const double p = 1 / (1 + std::exp(-v));
  return p * (1 - p);
}

void check_gradients(const ModelConfig& mc, bool efficient) {
  ModelConfig config = mc;
  config.efficient = efficient;
  NeuralMap map(config);
  Scene scene = make_scene(11, 96);
  map.allocate(scene.surface);
  randomise(map, 5);
  TrainConfig tc;
  tc.threads = 2;
  Trainer trainer(map, tc);
  std::vector<std::vector<float>> grad;
  const TrainStats stats = trainer.loss_and_gradient(scene.batch, grad);

  ReferenceModel ref(map);
  const double loss = ref.loss(scene.batch, tc.eikonal_weight);
  ASSERT_NEAR(stats.loss, loss, 1e-5 * std::max(1.0, std::fabs(loss)));
  ASSERT_GT(stats.eikonal_loss, 0.0);

  const bool bit_tables = config.mode != FeatureMode::kShine && config.mode != FeatureMode::kVq;
  std::mt19937 rng(17);
  auto groups = map.parameters();
  for (size_t g = 0; g < groups.size(); ++g) {
    const std::string& name = groups[g].name;
    const bool surrogate = bit_tables && name.rfind("table", 0) == 0;
    ReferenceModel r = ref;
    if (surrogate) {
      // Straight-through check (Eq. 12): FD of the loss w.r.t. the bit value at b = 1(v > 0), times
      // sigmoid'(v).
      r.bits_as_values = true;
      for (size_t t = 0; t < r.groups.size(); ++t)
        if (r.names[t].rfind("table", 0) == 0)
          for (auto& v : r.groups[t]) v = v > 0 ? 1.0 : 0.0;
    }
    std::vector<size_t> picks;
    for (size_t i = 0; i < grad[g].size(); ++i)
      if (grad[g][i] != 0.0f) picks.push_back(i);
    ASSERT_FALSE(picks.empty()) << name << ": no gradient at all";
    std::shuffle(picks.begin(), picks.end(), rng);
    picks.resize(std::min<size_t>(picks.size(), 16));
    picks.push_back(rng() % grad[g].size());  // also a random entry (often untouched: gradient 0)
    std::vector<double> fd(picks.size());
    double scale = 0;
    for (size_t i = 0; i < picks.size(); ++i) {
      const double h = 1e-5;
      double& p = r.groups[g][picks[i]];
      const double saved = p;
      p = saved + h;
      const double lp = r.loss(scene.batch, tc.eikonal_weight);
      p = saved - h;
      const double lm = r.loss(scene.batch, tc.eikonal_weight);
      p = saved;
      fd[i] = (lp - lm) / (2 * h);
      if (surrogate) fd[i] *= sigmoid_prime(groups[g].values[picks[i]]);
      scale = std::max(scale, std::fabs(fd[i]));
    }
    for (size_t i = 0; i < picks.size(); ++i)
      EXPECT_NEAR(grad[g][picks[i]], fd[i], 2e-3 * std::fabs(fd[i]) + 2e-4 * scale + 1e-9)
          << feature_mode_name(config.mode) << " " << name << "[" << picks[i] << "]";
  }
}

ModelConfig config_for(FeatureMode mode, int bits) {
  ModelConfig c;
  c.mode = mode;
  c.bits = bits;
  return c;
}

TEST(Gradient, DnmapAllGroups) {
  check_gradients(config_for(FeatureMode::kDnmap, 6), true);
}
TEST(Gradient, DnmapBasicPath) {
  check_gradients(config_for(FeatureMode::kDnmap, 4), false);
}
TEST(Gradient, DnmapDiscrete) {
  check_gradients(config_for(FeatureMode::kDnmapDiscrete, 8), true);
}
TEST(Gradient, Shine) {
  check_gradients(config_for(FeatureMode::kShine, 8), true);
}
TEST(Gradient, VqLogitsAndCodebook) {
  check_gradients(config_for(FeatureMode::kVq, 4), true);
}
TEST(Gradient, DecompositionNaive) {
  check_gradients(config_for(FeatureMode::kDecompositionNaive, 6), true);
}
TEST(Gradient, DnmapSmoothstep) {
  ModelConfig c = config_for(FeatureMode::kDnmap, 6);
  c.interpolation = Interpolation::kSmoothstep;
  check_gradients(c, true);
}

TEST(Gradient, SpatialGradientMatchesFiniteDifferences) {
  for (const auto& [mode, interp] : {std::pair{FeatureMode::kDnmap, Interpolation::kTrilinear},
                                     std::pair{FeatureMode::kShine, Interpolation::kTrilinear},
                                     std::pair{FeatureMode::kVq, Interpolation::kTrilinear},
                                     std::pair{FeatureMode::kDnmap, Interpolation::kSmoothstep}}) {
    ModelConfig config = config_for(mode, 4);
    config.interpolation = interp;
    NeuralMap map(config);
    Scene scene = make_scene(3, 64);
    map.allocate(scene.surface);
    randomise(map, 9);
    ReferenceModel ref(map);
    std::vector<Vec3f> pts;
    for (const auto& r : scene.batch)
      if (r.near_surface) pts.push_back(r.position());
    std::vector<float> sdf(pts.size());
    std::vector<Vec3f> grad(pts.size());
    std::vector<uint8_t> obs(pts.size());
    map.query_gradient(pts, sdf, grad, obs);
    int observed = 0;
    for (size_t i = 0; i < pts.size(); ++i) {
      const Vec3d x = pts[i].cast<double>();
      const double s = map.config().sigma;
      ASSERT_NEAR(sdf[i], s * ref.output(x), 1e-5);
      ASSERT_EQ(obs[i], map.octree().observed(pts[i]) ? 1 : 0);
      observed += obs[i];
      for (int a = 0; a < 3; ++a) {
        const double h = 1e-6;
        Vec3d xp = x, xm = x;
        xp[a] += h;
        xm[a] -= h;
        const double fd = s * (ref.output(xp) - ref.output(xm)) / (2 * h);
        EXPECT_NEAR(grad[i][a], fd, 1e-3 * std::fabs(fd) + 1e-4)
            << feature_mode_name(mode) << " " << interpolation_name(interp) << " point " << i;
      }
    }
    EXPECT_GT(observed, 10);
  }
}

TEST(Features, EfficientAndBasicCompositionAgree) {
  for (FeatureMode mode : {FeatureMode::kDnmap, FeatureMode::kDnmapDiscrete, FeatureMode::kVq,
                           FeatureMode::kDecompositionNaive, FeatureMode::kShine}) {
    NeuralMap map(config_for(mode, 6));
    Scene scene = make_scene(21, 128);
    map.allocate(scene.surface);
    randomise(map, 2);
    std::vector<Vec3f> pts;
    for (const auto& r : scene.batch) pts.push_back(r.position());
    const int D = map.config().feature_dim;
    std::vector<float> fast(pts.size() * D), basic(pts.size() * D);
    map.features(pts, fast, true);
    map.features(pts, basic, false);
    double max_abs = 0;
    for (size_t i = 0; i < fast.size(); ++i) {
      ASSERT_NEAR(fast[i], basic[i], 1e-5 * (1 + std::fabs(basic[i]))) << feature_mode_name(mode);
      max_abs = std::max(max_abs, std::fabs(static_cast<double>(basic[i])));
    }
    EXPECT_GT(max_abs, 0.01);  // the features are not trivially zero
  }
}

TEST(Features, UnallocatedPointsGetZeroFeatureAndAreUnobserved) {
  NeuralMap map(config_for(FeatureMode::kDnmap, 8));
  Scene scene = make_scene(1, 8);
  map.allocate(scene.surface);
  randomise(map, 1);
  std::vector<Vec3f> far = {Vec3f(40, 40, 40)};
  std::vector<float> z(8, 1.0f), sdf(1);
  std::vector<uint8_t> obs(1, 1);
  map.features(far, z, true);
  for (float v : z) EXPECT_EQ(v, 0.0f);
  map.query(far, sdf, obs);
  EXPECT_EQ(obs[0], 0);
}

}  // namespace
}  // namespace dnmap
