#include "dnmap/mapping.hpp"

#include <gtest/gtest.h>

#include "pipeline_test_util.hpp"

#include <cstdio>
#include <cstdlib>

namespace dnmap {
namespace {
using test_util::kitti_dir;
namespace fs = std::filesystem;

TEST(Mapping, HoldoutFrames) {
  EXPECT_FALSE(is_holdout_frame(3, 0));
  EXPECT_FALSE(is_holdout_frame(0, 5));
  EXPECT_TRUE(is_holdout_frame(4, 5));
  EXPECT_TRUE(is_holdout_frame(9, 5));
  EXPECT_TRUE(is_holdout_frame(1, 2));
}

TEST(Mapping, KittiEndToEndShortSchedule) {
  const fs::path dir = kitti_dir();
  if (!fs::exists(dir / "poses.txt"))
    GTEST_SKIP() << "KITTI frames not found at " << dir << " (set DNMAP_KITTI_DIR)";
  PipelineConfig cfg;
  cfg.data.holdout = 5;
  cfg.data.preprocess.max_range = 20.0f;
  cfg.train.iterations = std::getenv("DNMAP_E2E_ITERS") ? std::atoi(std::getenv("DNMAP_E2E_ITERS")) : 300;
  cfg.eval.sample_count = 1'000'000;
  const Dataset ds = Dataset::open(dir, cfg.dataset_options());
  const MappingResult r = run_mapping(ds, cfg);
  ASSERT_TRUE(r.holdout.has_value());
  EXPECT_EQ(r.data.training_frames, 9u);
  EXPECT_EQ(r.data.holdout_frames, 2u);  // frames 4 and 9
  EXPECT_GT(r.mesh.triangles.size(), 100000u);
  // Thresholds for 300 steps on 9 frames (measured: accuracy 9.4 cm, completion 8.7 cm, recall 0.76).
  // Held-out LiDAR rings are sparse, so the mesh-to-scan direction (accuracy, precision) also counts
  // true surface between rings as error: completion and recall are the sharper checks.
  EXPECT_LT(r.holdout->completion, 0.13);
  EXPECT_GT(r.holdout->recall, 0.65);
  EXPECT_LT(r.holdout->accuracy, 0.13);
  EXPECT_GT(r.holdout->f_score, 0.45);
  std::printf(
      "frames %zu+%zu rays %zu prepare %.1fs train %.1fs mesh %.1fs eval %.1fs loss %.4f tris %zu\n%s\n",
      r.data.training_frames, r.data.holdout_frames, r.data.rays, r.prepare_seconds, r.train_seconds,
      r.mesh_seconds, r.eval_seconds, r.last.loss, r.mesh.triangles.size(), to_json(*r.holdout).c_str());
}

}  // namespace
}  // namespace dnmap
