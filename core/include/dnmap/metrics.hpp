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

// Recall and completion over one part of the ground truth, so that a loss of one kind of surface (a third
// of the map going missing) cannot hide in the average.
struct MetricsSlice {
  std::string name;            // "horizontal", "vertical", "other"; "0-10 m", ..., "50+ m"
  std::size_t gt_points = 0;   // ground-truth points in the slice (after down-sampling)
  double share = 0.0;          // of all ground-truth points
  double recall = 0.0;         // share of the slice's points within threshold of the prediction
  double completion = 0.0;     // m, mean distance to the prediction (clamped at trunc_com)
};

// Orientation of a ground-truth point from its surface normal: horizontal within 15 degrees of level
// (|n_z| >= cos 15), vertical within 15 degrees of plumb (|n_z| <= sin 15), else other.
enum class SurfaceOrientation : std::uint8_t { kHorizontal = 0, kVertical = 1, kOther = 2 };
SurfaceOrientation orientation_of(const Vec3f& unit_normal);
// Range slices by distance to the nearest sensor position: [0, 10), [10, 20), [20, 30), [30, 50), 50+ m.
inline constexpr float kRangeEdges[] = {10.0f, 20.0f, 30.0f, 50.0f};

struct Metrics {
  double accuracy = 0.0;                       // m, mean prediction-to-GT distance (<= trunc_acc)
  double completion = 0.0;                     // m, mean GT-to-prediction distance (clamped at trunc_com)
  double chamfer_l1 = 0.0;                     // m, (accuracy + completion) / 2
  double precision = 0.0;                      // share of prediction points within threshold of the GT
  double recall = 0.0;                         // share of GT points within threshold of the prediction
  double f_score = 0.0;                        // 2 P R / (P + R)
  std::size_t pred_points = 0, gt_points = 0;  // after down-sampling
  std::vector<MetricsSlice> by_orientation;    // when the ground truth is a mesh (its normals)
  std::vector<MetricsSlice> by_range;          // when sensor positions are given
};

// What is known of each ground-truth point besides its position (either may be empty).
struct GroundTruthInfo {
  std::vector<SurfaceOrientation> orientation;  // one per ground-truth point, or empty
  std::span<const Vec3f> sensors;               // sensor positions (world frame), or empty
};

// Area-weighted uniform points on the triangles, deterministic for a seed; with `normals`, each point's
// triangle's unit normal.
std::vector<Vec3f> sample_surface(const TriangleMesh& mesh, std::size_t count, std::uint64_t seed,
                                  std::vector<Vec3f>* normals = nullptr);
// Triangles with all three vertices in the box (unused vertices dropped).
TriangleMesh crop_mesh(const TriangleMesh& mesh, const Aabb& box);
// For each query point, the distance to its nearest reference point (PCL kd-tree). Empty reference:
// +infinity.
std::vector<float> nearest_distances(std::span<const Vec3f> query, std::span<const Vec3f> reference);

// Down-samples both clouds at config.downsample, then computes the metrics. With no prediction points
// accuracy is trunc_acc and completion trunc_com (the worst values), precision and recall 0.
// `info` (optional) adds the slices its fields allow.
Metrics compare_point_clouds(std::span<const Vec3f> pred, std::span<const Vec3f> gt,
                             const EvalConfig& config, const GroundTruthInfo& info = {});
// Mesh against mesh: crop the prediction to the GT bounds, sample both, compare; sliced by the GT's
// orientation, and by range when `sensors` are given.
Metrics evaluate_mesh(const TriangleMesh& pred, const TriangleMesh& gt, const EvalConfig& config,
                      std::span<const Vec3f> sensors = {});
// Mesh against GT points (e.g. held-out scans): crop to the points' bounds, sample the mesh, compare;
// sliced by range when `sensors` are given.
Metrics evaluate_mesh_against_points(const TriangleMesh& pred, std::span<const Vec3f> gt,
                                     const EvalConfig& config, std::span<const Vec3f> sensors = {});

// One JSON object, distances in metres and in centimetres (the paper's unit), with the slices.
std::string to_json(const Metrics& m);
// A small aligned table for terminals.
std::string to_table(const Metrics& m);

}  // namespace dnmap
