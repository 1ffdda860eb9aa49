#include "dnmap/metrics.hpp"

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "dnmap/mesher.hpp"
#include "dnmap/random.hpp"
#include "dnmap/voxel_filter.hpp"

namespace dnmap {

void EvalConfig::validate() const {
  auto positive = [](float v, const char* key) {
    if (!(v > 0.0f && v < 1e4f))
      throw Error(std::string(key) + " must be in (0, 1e4) m (got " + std::to_string(v) + ")");
  };
  if (sample_count < 1 || sample_count > 1'000'000'000)
    throw Error("eval.sample_count must be in [1, 1e9] (got " + std::to_string(sample_count) + ")");
  positive(downsample, "eval.downsample");
  positive(trunc_acc, "eval.trunc_acc");
  positive(trunc_com, "eval.trunc_com");
  positive(threshold, "eval.threshold");
  if (!(crop_z_margin >= 0.0f && crop_z_margin < 1e4f))
    throw Error("eval.crop_z_margin must be in [0, 1e4) m");
}

std::vector<Vec3f> sample_surface(const TriangleMesh& mesh, std::size_t count, std::uint64_t seed) {
  std::vector<Vec3f> out;
  if (mesh.triangles.empty() || count == 0) return out;
  std::vector<double> cumulative(mesh.triangles.size());
  double total = 0.0;
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    const auto& tri = mesh.triangles[t];
    const Vec3d a = mesh.vertices[static_cast<std::size_t>(tri[0])].cast<double>();
    const Vec3d b = mesh.vertices[static_cast<std::size_t>(tri[1])].cast<double>();
    const Vec3d c = mesh.vertices[static_cast<std::size_t>(tri[2])].cast<double>();
    total += 0.5 * (b - a).cross(c - a).norm();
    cumulative[t] = total;
  }
  if (!(total > 0.0)) return out;
  out.resize(count);
#pragma omp parallel for schedule(static)
  for (std::ptrdiff_t ii = 0; ii < static_cast<std::ptrdiff_t>(count); ++ii) {
    auto rng = SplitMix64::stream(seed, static_cast<std::uint64_t>(ii));
    const double pick = rng.uniform_double() * total;
    const auto t = static_cast<std::size_t>(std::upper_bound(cumulative.begin(), cumulative.end(), pick) -
                                            cumulative.begin());
    const auto& tri = mesh.triangles[std::min(t, cumulative.size() - 1)];
    // Uniform on a triangle: reflect the unit square's upper half onto the lower one.
    double u = rng.uniform_double(), v = rng.uniform_double();
    if (u + v > 1.0) {
      u = 1.0 - u;
      v = 1.0 - v;
    }
    const Vec3d a = mesh.vertices[static_cast<std::size_t>(tri[0])].cast<double>();
    const Vec3d b = mesh.vertices[static_cast<std::size_t>(tri[1])].cast<double>();
    const Vec3d c = mesh.vertices[static_cast<std::size_t>(tri[2])].cast<double>();
    out[static_cast<std::size_t>(ii)] = (a + u * (b - a) + v * (c - a)).cast<float>();
  }
  return out;
}

TriangleMesh crop_mesh(const TriangleMesh& mesh, const Aabb& box) {
  std::vector<bool> keep(mesh.triangles.size());
  for (std::size_t t = 0; t < keep.size(); ++t) {
    const auto& tri = mesh.triangles[t];
    keep[t] = box.contains(mesh.vertices[static_cast<std::size_t>(tri[0])]) &&
              box.contains(mesh.vertices[static_cast<std::size_t>(tri[1])]) &&
              box.contains(mesh.vertices[static_cast<std::size_t>(tri[2])]);
  }
  return select_triangles(mesh, keep);
}

std::vector<float> nearest_distances(std::span<const Vec3f> query, std::span<const Vec3f> reference) {
  std::vector<float> dist(query.size(), std::numeric_limits<float>::infinity());
  if (reference.empty() || query.empty()) return dist;
  auto cloud = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  cloud->points.reserve(reference.size());
  for (const Vec3f& p : reference) cloud->points.emplace_back(p.x(), p.y(), p.z());
  cloud->width = static_cast<std::uint32_t>(cloud->points.size());
  cloud->height = 1;
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setSortedResults(false);
  tree.setInputCloud(cloud);
  // Read-only searches on a built FLANN index may run concurrently (as PCL's own *OMP filters do).
#pragma omp parallel
  {
    pcl::Indices index(1);
    std::vector<float> sq(1);
#pragma omp for schedule(static)
    for (std::ptrdiff_t i = 0; i < static_cast<std::ptrdiff_t>(query.size()); ++i) {
      const Vec3f& q = query[static_cast<std::size_t>(i)];
      if (tree.nearestKSearch(pcl::PointXYZ(q.x(), q.y(), q.z()), 1, index, sq) == 1)
        dist[static_cast<std::size_t>(i)] = std::sqrt(sq[0]);
    }
  }
  return dist;
}

Metrics compare_point_clouds(std::span<const Vec3f> pred_in, std::span<const Vec3f> gt_in,
                             const EvalConfig& config) {
  config.validate();
  const std::vector<Vec3f> pred = voxel_downsample(pred_in, config.downsample);
  const std::vector<Vec3f> gt = voxel_downsample(gt_in, config.downsample);
  if (gt.empty()) throw Error("evaluation: the ground truth has no points");
  Metrics m;
  m.pred_points = pred.size();
  m.gt_points = gt.size();
  const std::vector<float> d_pred = nearest_distances(pred, gt);  // accuracy side
  const std::vector<float> d_gt = nearest_distances(gt, pred);    // completion side
  double acc_sum = 0.0;
  std::size_t acc_n = 0, precise = 0, recalled = 0;
  for (float d : d_pred) {
    if (d <= config.trunc_acc) {
      acc_sum += d;
      ++acc_n;
    }
    if (d < config.threshold) ++precise;
  }
  double com_sum = 0.0;
  for (float d : d_gt) {
    com_sum += std::min(d, config.trunc_com);
    if (d < config.threshold) ++recalled;
  }
  m.accuracy = acc_n ? acc_sum / static_cast<double>(acc_n) : config.trunc_acc;
  m.completion = com_sum / static_cast<double>(gt.size());
  m.chamfer_l1 = 0.5 * (m.accuracy + m.completion);
  m.precision = pred.empty() ? 0.0 : static_cast<double>(precise) / static_cast<double>(pred.size());
  m.recall = static_cast<double>(recalled) / static_cast<double>(gt.size());
  m.f_score = m.precision + m.recall > 0.0 ? 2.0 * m.precision * m.recall / (m.precision + m.recall) : 0.0;
  return m;
}

namespace {

Aabb widened(Aabb box, float z_margin) {
  box.min.z() -= z_margin;
  box.max.z() += z_margin;
  return box;
}

}  // namespace

Metrics evaluate_mesh(const TriangleMesh& pred, const TriangleMesh& gt, const EvalConfig& config) {
  config.validate();
  if (gt.empty()) throw Error("evaluation: the ground-truth mesh has no triangles");
  const TriangleMesh cropped = crop_mesh(pred, widened(gt.bounds(), config.crop_z_margin));
  const std::vector<Vec3f> p = sample_surface(cropped, config.sample_count, config.seed);
  const std::vector<Vec3f> g = sample_surface(gt, config.sample_count, config.seed + 1);
  return compare_point_clouds(p, g, config);
}

Metrics evaluate_mesh_against_points(const TriangleMesh& pred, std::span<const Vec3f> gt,
                                     const EvalConfig& config) {
  config.validate();
  Aabb box;
  for (const Vec3f& q : gt) box.extend(q);
  if (box.empty()) throw Error("evaluation: the ground truth has no points");
  const TriangleMesh cropped = crop_mesh(pred, widened(box, config.crop_z_margin));
  const std::vector<Vec3f> p = sample_surface(cropped, config.sample_count, config.seed);
  return compare_point_clouds(p, gt, config);
}

std::string to_json(const Metrics& m) {
  char buf[512];
  std::snprintf(
      buf, sizeof(buf),
      "{\"accuracy_m\": %.6f, \"completion_m\": %.6f, \"chamfer_l1_m\": %.6f, \"accuracy_cm\": %.3f, "
      "\"completion_cm\": %.3f, \"chamfer_l1_cm\": %.3f, \"precision\": %.6f, \"recall\": %.6f, "
      "\"f_score\": %.6f, \"pred_points\": %zu, \"gt_points\": %zu}",
      m.accuracy, m.completion, m.chamfer_l1, 100 * m.accuracy, 100 * m.completion, 100 * m.chamfer_l1,
      m.precision, m.recall, m.f_score, m.pred_points, m.gt_points);
  return buf;
}

std::string to_table(const Metrics& m) {
  char buf[512];
  std::snprintf(
      buf, sizeof(buf),
      "  accuracy    %8.3f cm\n  completion  %8.3f cm\n  chamfer-l1  %8.3f cm\n  precision   %8.2f %%\n"
      "  recall      %8.2f %%\n  f-score     %8.2f %%\n  points      %zu predicted, %zu ground truth\n",
      100 * m.accuracy, 100 * m.completion, 100 * m.chamfer_l1, 100 * m.precision, 100 * m.recall,
      100 * m.f_score, m.pred_points, m.gt_points);
  return buf;
}

}  // namespace dnmap
