// Continuity of the client's SDF across a region border with tiles trained as the server trains them:
// a shared model bootstrapped jointly, then one tile per region over its region plus margin, frozen shared
// model, blended by the TileSet over +-margin/2.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "dnmap/client/tile_set.hpp"
#include "dnmap/server/region_trainer.hpp"
#include "synthetic_scene.hpp"

namespace dnmap::client {
namespace {

TEST(TileBorder, TrainedTilesBlendContinuouslyAndStayOnTheSurface) {
  // A street along x (ground z = 0, walls at y = +-4 m) crossing the border x = 0 of two 10 m regions;
  // the lines below stay at y > 0, in the regions (-1, 0) and (0, 0) whose tiles are trained.
  const RegionGrid grid(10.0, 2.0);
  const auto hits = synthetic::street_hits(9.0f, 4.0f, 3.0f, 60000, 11);
  const SampleSet samples = synthetic::ray_samples(hits, {}, 12);

  server::RegionTrainingConfig cfg;
  cfg.train.batch = 2048;
  server::RegionTrainer bootstrap({0, 0}, Aabb{Vec3f(-20, -20, -20), Vec3f(20, 20, 20)}, cfg, nullptr);
  bootstrap.add_samples(samples);
  bootstrap.train(1000);
  const SharedModel shared = bootstrap.map().shared_model();

  TileSet set(grid);
  for (const RegionKey key : {RegionKey{-1, 0}, RegionKey{0, 0}}) {
    server::RegionTrainer tile(key, grid.bounds_with_margin(key), cfg, &shared);
    tile.add_samples(samples);
    tile.train(600);
    ASSERT_TRUE(set.put(key, {std::make_shared<BakedMap>(tile.bake()), 1, 1}));
  }
  const auto snap = set.snapshot();
  const SdfField& left = *snap->at({-1, 0}).field;
  const SdfField& right = *snap->at({0, 0}).field;

  // Lines across the border, 1 mm steps over +-2 m: on the ground, just above and below it, on a wall
  // and in front of it. The trained field is a projective distance along the rays (SHINE's labels), larger
  // than the Euclidean one off the surface, so the true surface is checked where the SDF must vanish.
  struct Line {
    float y, z;
    bool on_surface;
  };
  float worst_step = 0.0f, worst_disagreement = 0.0f, worst_surface = 0.0f;
  double sum_disagreement = 0.0, sum_surface = 0.0;
  size_t n_disagreement = 0, n_surface = 0;
  for (const Line line : {Line{0.5f, 0.0f, true}, Line{1.5f, 0.05f, false}, Line{2.5f, -0.05f, false},
                          Line{4.0f, 1.5f, true}, Line{3.9f, 1.0f, false}}) {
    std::vector<Vec3f> pts;
    for (int k = -2000; k <= 2000; ++k) pts.emplace_back(k * 1e-3f, line.y, line.z);
    std::vector<float> d(pts.size()), dl(pts.size()), dr(pts.size());
    std::vector<uint8_t> o(pts.size()), ol(pts.size()), orr(pts.size());
    set.query(pts, d, o);
    left.query(pts, dl, ol);
    right.query(pts, dr, orr);
    for (size_t i = 0; i < pts.size(); ++i) {
      ASSERT_EQ(o[i], 1) << "x " << pts[i].x() << " y " << line.y << " z " << line.z;
      if (i > 0) worst_step = std::max(worst_step, std::abs(d[i] - d[i - 1]));
      if (std::abs(pts[i].x()) <= 1.0f && ol[i] && orr[i]) {  // the blend band
        worst_disagreement = std::max(worst_disagreement, std::abs(dl[i] - dr[i]));
        sum_disagreement += std::abs(dl[i] - dr[i]);
        ++n_disagreement;
      }
      if (line.on_surface) {
        worst_surface = std::max(worst_surface, std::abs(d[i]));
        sum_surface += std::abs(d[i]);
        ++n_surface;
      }
    }
  }
  const double mean_disagreement = sum_disagreement / static_cast<double>(n_disagreement);
  const double mean_surface = sum_surface / static_cast<double>(n_surface);
  std::printf(
      "worst 1 mm step %.2f mm; tiles disagree by %.2f cm on average, %.2f cm at most; |SDF| on the "
      "surface %.2f cm on average, %.2f cm at most\n",
      worst_step * 1e3, mean_disagreement * 1e2, worst_disagreement * 1e2, mean_surface * 1e2,
      worst_surface * 1e2);
  // Stated tolerances: a 1 mm step moves the blended SDF by at most 2 mm (|grad| <= ~1 plus the blend's
  // slope of 0.75 / m times the tiles' disagreement; without the blend the step at the border is the
  // disagreement itself, centimetres); at this short training (1000 + 600 steps of 2048 samples; measured
  // 1.7 and 5.8 cm, 1.5 and 7.3 cm) two tiles trained on the same samples disagree by under 3 cm on
  // average (10 cm at most) where they are blended, and on the true surface the blend is within 2.5 cm of
  // zero on average (10 cm at most).
  EXPECT_LT(worst_step, 2e-3f);
  EXPECT_LT(mean_disagreement, 0.03);
  EXPECT_LT(worst_disagreement, 0.10f);
  EXPECT_LT(mean_surface, 0.025);
  EXPECT_LT(worst_surface, 0.10f);
}

}  // namespace
}  // namespace dnmap::client
