// Training converges on analytic scenes (the learned zero level set lies near the true surface) and is
// deterministic for a seed, whatever the thread count.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <random>
#include <span>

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

// The plane map several tests train: allocated from the plane's ray samples, with a trainer over them.
struct PlaneTraining {
  NeuralMap map{ModelConfig{}};
  SampleSet samples = synthetic::ray_samples(plane_hits(), {}, 4);
  Trainer trainer;
  explicit PlaneTraining(const TrainConfig& tc) : trainer(map, tc) {
    map.allocate(synthetic::near_points(samples));
    trainer.set_samples(samples);
  }
};

// Every parameter group's values, copied.
std::vector<std::vector<float>> parameter_values(NeuralMap& map) {
  std::vector<std::vector<float>> out;
  for (auto& g : map.parameters()) out.emplace_back(g.values.begin(), g.values.end());
  return out;
}

std::vector<std::vector<float>> train_snapshot(int threads, uint64_t seed) {
  TrainConfig tc;
  tc.batch = 2048;
  tc.threads = threads;
  tc.seed = seed;
  PlaneTraining run(tc);
  run.trainer.train(15);
  return parameter_values(run.map);
}

TEST(Training, DeterministicForSeedAndThreads) {
  const auto a = train_snapshot(2, 7), b = train_snapshot(2, 7), c = train_snapshot(1, 7),
             d = train_snapshot(2, 8);
  EXPECT_EQ(a, b);  // bit-identical
  EXPECT_EQ(a, c);  // the thread count does not change the result either
  EXPECT_NE(a, d);
}

// use_samples trains on the caller's samples in place: the same steps as on set_samples' copy, and a
// non-finite sample is refused with the previous samples still in use.
TEST(Training, SamplesUsedInPlaceTrainAsACopyDoes) {
  TrainConfig tc;
  tc.batch = 1024;
  tc.seed = 3;
  PlaneTraining copied(tc), in_place(tc);
  const SampleSet& samples = in_place.samples;
  in_place.trainer.use_samples(samples);
  copied.trainer.train(6);
  in_place.trainer.train(6);
  EXPECT_EQ(parameter_values(copied.map), parameter_values(in_place.map));

  SampleSet bad = samples;
  bad[17].sdf = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(in_place.trainer.use_samples(bad), Error);
  EXPECT_THROW(in_place.trainer.set_samples(bad), Error);
  EXPECT_THROW(in_place.trainer.use_samples({}), Error);
  copied.trainer.train(3);
  in_place.trainer.train(3);  // still on `samples`
  EXPECT_EQ(parameter_values(copied.map), parameter_values(in_place.map));
}

TEST(Training, FrozenSharedModelStaysFixedAndEveryGroupTrainsOtherwise) {
  for (bool freeze : {false, true}) {
    TrainConfig tc;
    tc.batch = 1024;
    tc.freeze_shared = freeze;
    PlaneTraining run(tc);
    const auto before = parameter_values(run.map);
    run.trainer.train(5);
    auto groups = run.map.parameters();
    for (size_t g = 0; g < groups.size(); ++g) {
      const bool same = std::equal(before[g].begin(), before[g].end(), groups[g].values.begin());
      if (freeze && groups[g].shared)
        EXPECT_TRUE(same) << groups[g].name;
      else
        EXPECT_FALSE(same) << groups[g].name << " did not train";
    }
  }
}

// Dense Adam (torch.optim.Adam) applied by the test to every parameter from Trainer::loss_and_gradient:
// the oracle for the trainer's lazily caught-up table rows. Batches alternate between the two halves of the
// plane, so most fine rows go several steps without a gradient (and must keep moving by their momentum).
// Steps in [frozen_from, frozen_to) run with the codes frozen (Trainer::set_codes_frozen): there the
// oracle leaves every level table and its Adam state alone (they neither move nor age) and goes on with
// the rest; the steps after take up the tables' momentum where it stood.
void expect_matches_dense_adam(FeatureMode mode, size_t frozen_from = 0, size_t frozen_to = 0) {
  ModelConfig mc;
  mc.mode = mode;
  const SampleSet samples = synthetic::ray_samples(plane_hits(), {}, 4);
  NeuralMap lazy(mc), dense(mc);
  lazy.allocate(synthetic::near_points(samples));
  dense.allocate(synthetic::near_points(samples));
  std::vector<RaySample> left, right;
  for (const RaySample& r : samples) (r.x < 0 ? left : right).push_back(r);
  std::mt19937 rng(3);
  std::vector<std::vector<RaySample>> batches;
  for (int i = 0; i < 14; ++i) {
    auto& half = (i / 3) % 2 == 0 ? left : right;  // three steps on one half, then three on the other
    std::shuffle(half.begin(), half.end(), rng);
    batches.emplace_back(half.begin(), half.begin() + 512);
  }
  TrainConfig tc;
  tc.threads = 2;
  Trainer trainer(lazy, tc);
  const std::span<const std::vector<RaySample>> all(batches);
  trainer.train_on(all.subspan(0, frozen_from));
  trainer.set_codes_frozen(true);
  trainer.train_on(all.subspan(frozen_from, frozen_to - frozen_from));
  trainer.set_codes_frozen(false);
  trainer.train_on(all.subspan(frozen_to));

  Trainer oracle(dense, tc);
  auto params = dense.parameters();
  std::vector<std::vector<double>> m(params.size()), v(params.size());
  for (size_t g = 0; g < params.size(); ++g) {
    m[g].assign(params[g].values.size(), 0.0);
    v[g].assign(params[g].values.size(), 0.0);
  }
  for (size_t t = 1; t <= batches.size(); ++t) {
    std::vector<std::vector<float>> grad;
    oracle.loss_and_gradient(batches[t - 1], grad);
    const bool frozen = t - 1 >= frozen_from && t - 1 < frozen_to;
    for (size_t g = 0; g < params.size(); ++g)
      for (size_t i = 0; i < params[g].values.size() && !(frozen && params[g].name.rfind("table.", 0) == 0); ++i) {
        float& p = params[g].values[i];
        const double gi = grad[g][i] + (params[g].name == "decoder" ? tc.weight_decay * p : 0.0);
        m[g][i] = tc.beta1 * m[g][i] + (1.0 - tc.beta1) * gi;
        v[g][i] = tc.beta2 * v[g][i] + (1.0 - tc.beta2) * gi * gi;
        const double mh = m[g][i] / (1.0 - std::pow(double{tc.beta1}, t));
        const double vh = v[g][i] / (1.0 - std::pow(double{tc.beta2}, t));
        p = static_cast<float>(p - tc.lr * mh / (std::sqrt(vh) + tc.eps));
      }
  }
  const auto got = lazy.parameters();
  for (size_t g = 0; g < params.size(); ++g) {
    double worst = 0.0, moved = 0.0;
    for (size_t i = 0; i < params[g].values.size(); ++i) {
      worst = std::max(worst, static_cast<double>(std::fabs(got[g].values[i] - params[g].values[i])));
      moved = std::max(moved, static_cast<double>(std::fabs(params[g].values[i])));
    }
    EXPECT_LT(worst, 5e-5 * std::max(1.0, moved)) << feature_mode_name(mode) << " " << params[g].name;
  }
}

TEST(Training, AdamMatchesDenseReferenceShine) {
  expect_matches_dense_adam(FeatureMode::kShine);
}

TEST(Training, AdamMatchesDenseReferenceDnmap) {
  expect_matches_dense_adam(FeatureMode::kDnmap);
}

// A tile server's draft: steps 4..9 with the codes frozen, the rest as usual.
TEST(Training, FrozenCodesMatchDenseReferenceWithTheTablesLeftAlone) {
  expect_matches_dense_adam(FeatureMode::kDnmap, 4, 10);
  expect_matches_dense_adam(FeatureMode::kShine, 4, 10);
}

// While frozen, no code (and no logit) changes, the continuous rows and the shared model still train, and
// the result does not depend on the thread count.
TEST(Training, FrozenCodesKeepEveryLogitAndTrainTheRest) {
  std::vector<std::vector<float>> runs[2];
  for (int threads : {1, 2}) {
    TrainConfig tc;
    tc.batch = 1024;
    tc.threads = threads;
    PlaneTraining run(tc);
    run.trainer.train(3);
    const auto before = parameter_values(run.map);
    run.trainer.set_codes_frozen(true);
    EXPECT_TRUE(run.trainer.codes_frozen());
    run.trainer.train(6);
    const auto groups = run.map.parameters();
    for (size_t g = 0; g < groups.size(); ++g) {
      const bool same = std::equal(before[g].begin(), before[g].end(), groups[g].values.begin());
      EXPECT_EQ(same, groups[g].name.rfind("table.", 0) == 0) << groups[g].name;
      runs[threads - 1].emplace_back(groups[g].values.begin(), groups[g].values.end());
    }
  }
  EXPECT_EQ(runs[0], runs[1]);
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

namespace dnmap {
namespace {

// The server grows maps: new points add voxels and rows, existing parameters stay, training continues.
TEST(Training, IncrementalAllocationKeepsTrainedRows) {
  ModelConfig mc;
  NeuralMap map(mc);
  auto hits = plane_hits();
  const std::vector<synthetic::Hit> first(hits.begin(), hits.begin() + 4000),
      second(hits.begin() + 4000, hits.end());
  const SampleSet a = synthetic::ray_samples(first, {}, 1), b = synthetic::ray_samples(second, {}, 2);
  map.allocate(synthetic::near_points(a));
  TrainConfig tc;
  tc.batch = 1024;
  tc.threads = 1;
  Trainer trainer(map, tc);
  trainer.set_samples(a);
  trainer.train(5);
  std::vector<size_t> rows_before;
  std::vector<std::vector<float>> before;
  for (int l = 0; l < mc.feature_levels; ++l) {
    rows_before.push_back(map.num_corners(l));
    before.emplace_back(map.table(l).begin(), map.table(l).end());
  }
  const std::vector<float> cont(map.continuous().begin(), map.continuous().end());
  map.allocate(synthetic::near_points(b));
  EXPECT_GT(map.num_corners(mc.feature_levels - 1), rows_before.back());
  for (int l = 0; l < mc.feature_levels; ++l) {
    EXPECT_GE(map.num_corners(l), rows_before[l]);
    EXPECT_TRUE(std::equal(before[l].begin(), before[l].end(), map.table(l).begin())) << "level " << l;
  }
  EXPECT_TRUE(std::equal(cont.begin(), cont.end(), map.continuous().begin()));
  SampleSet all = a;
  all.insert(all.end(), b.begin(), b.end());
  trainer.set_samples(all);
  const TrainStats s = trainer.train(5);
  EXPECT_TRUE(std::isfinite(s.loss));
  EXPECT_EQ(s.iteration, 10);
  // Queries of any length, including empty and not a multiple of the chunk size.
  const std::vector<Vec3f> near_b = synthetic::near_points(b);
  const std::vector<Vec3f> pts(near_b.begin(), near_b.begin() + 131);
  std::vector<float> sdf(pts.size());
  std::vector<uint8_t> obs(pts.size());
  map.query(pts, sdf, obs);
  for (size_t i = 0; i < pts.size(); ++i) EXPECT_EQ(obs[i], 1) << i;
  map.query({}, {}, {});
  std::vector<float> short_sdf(3);
  EXPECT_THROW(map.query(pts, short_sdf, obs), Error);
}

}  // namespace
}  // namespace dnmap
