#pragma once
// Reconstruction quality as in SHINE-Mapping's evaluation (the protocol of the paper's tables).
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "dnmap/mesh.hpp"

namespace dnmap {

struct EvalConfig {
  std::size_t sample_count = 10'000'000;  // points sampled uniformly on each mesh (SHINE: 10M)
  float downsample = 0.02f;               // m, voxel down-sampling of both clouds
  float trunc_acc = 0.2f;                 // m, prediction-to-GT distances above are dropped (accuracy)
  float trunc_com = 2.0f;                 // m, GT-to-prediction distances are clamped (completion)
  float threshold = 0.1f;                 // m, precision / recall / F-score threshold
  float crop_z_margin = 0.02f;            // m, the GT box is widened by this in z before cropping
  std::uint64_t seed = 42;
  void validate() const;  // throws dnmap::Error naming the field
};

struct Metrics {
  double accuracy = 0.0;                       // m, mean prediction-to-GT distance (<= trunc_acc)
  double completion = 0.0;                     // m, mean GT-to-prediction distance (clamped at trunc_com)
  double chamfer_l1 = 0.0;                     // m, (accuracy + completion) / 2
  double precision = 0.0;                      // share of prediction points within threshold of the GT
  double recall = 0.0;                         // share of GT points within threshold of the prediction
  double f_score = 0.0;                        // 2 P R / (P + R)
  std::size_t pred_points = 0, gt_points = 0;  // after down-sampling
};

// Area-weighted uniform points on the triangles, deterministic for a seed.
std::vector<Vec3f> sample_surface(const TriangleMesh& mesh, std::size_t count, std::uint64_t seed);
// Triangles with all three vertices in the box (unused vertices dropped).
TriangleMesh crop_mesh(const TriangleMesh& mesh, const Aabb& box);
// For each query point, the distance to its nearest reference point (PCL kd-tree). Empty reference:
// +infinity.
std::vector<float> nearest_distances(std::span<const Vec3f> query, std::span<const Vec3f> reference);

// Down-samples both clouds at config.downsample, then computes the metrics. With no prediction points
// accuracy is trunc_acc and completion trunc_com (the worst values), precision and recall 0.
Metrics compare_point_clouds(std::span<const Vec3f> pred, std::span<const Vec3f> gt,
                             const EvalConfig& config);
// Mesh against mesh: crop the prediction to the GT bounds, sample both, compare.
Metrics evaluate_mesh(const TriangleMesh& pred, const TriangleMesh& gt, const EvalConfig& config);
// Mesh against GT points (e.g. held-out scans): crop to the points' bounds, sample the mesh, compare.
Metrics evaluate_mesh_against_points(const TriangleMesh& pred, std::span<const Vec3f> gt,
                                     const EvalConfig& config);

// One JSON object, distances in metres and in centimetres (the paper's unit).
std::string to_json(const Metrics& m);
// A small aligned table for terminals.
std::string to_table(const Metrics& m);

}  // namespace dnmap
