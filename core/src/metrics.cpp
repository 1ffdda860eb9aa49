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

SurfaceOrientation orientation_of(const Vec3f& n) {
  const float nz = std::abs(n.z());
  if (nz >= 0.96592583f) return SurfaceOrientation::kHorizontal;  // cos 15 deg
  if (nz <= 0.25881905f) return SurfaceOrientation::kVertical;    // sin 15 deg
  return SurfaceOrientation::kOther;
}

std::vector<Vec3f> sample_surface(const TriangleMesh& mesh, std::size_t count, std::uint64_t seed,
                                  std::vector<Vec3f>* normals) {
  std::vector<Vec3f> out;
  if (normals) normals->clear();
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
  if (normals) normals->resize(count);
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
    if (normals) (*normals)[static_cast<std::size_t>(ii)] = (b - a).cross(c - a).normalized().cast<float>();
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

namespace {

// Recall and completion of the ground-truth points whose slice index is s, for every slice.
std::vector<MetricsSlice> slices(const std::vector<std::string>& names, const std::vector<int>& slice_of,
                                 const std::vector<float>& d_gt, const EvalConfig& config) {
  std::vector<MetricsSlice> out(names.size());
  std::vector<double> com(names.size(), 0.0);
  std::vector<std::size_t> hit(names.size(), 0);
  for (std::size_t i = 0; i < d_gt.size(); ++i) {
    const auto s = static_cast<std::size_t>(slice_of[i]);
    ++out[s].gt_points;
    com[s] += std::min(d_gt[i], config.trunc_com);
    if (d_gt[i] < config.threshold) ++hit[s];
  }
  for (std::size_t s = 0; s < out.size(); ++s) {
    out[s].name = names[s];
    const double n = static_cast<double>(out[s].gt_points);
    out[s].share = d_gt.empty() ? 0.0 : n / static_cast<double>(d_gt.size());
    out[s].recall = n > 0 ? static_cast<double>(hit[s]) / n : 0.0;
    out[s].completion = n > 0 ? com[s] / n : 0.0;
  }
  return out;
}

}  // namespace

Metrics compare_point_clouds(std::span<const Vec3f> pred_in, std::span<const Vec3f> gt_in,
                             const EvalConfig& config, const GroundTruthInfo& info) {
  config.validate();
  if (!info.orientation.empty() && info.orientation.size() != gt_in.size())
    throw Error("evaluation: one orientation per ground-truth point expected");
  const std::vector<Vec3f> pred = voxel_downsample(pred_in, config.downsample);
  std::vector<std::size_t> first;
  const std::vector<Vec3f> gt = voxel_downsample(gt_in, config.downsample, &first);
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
  if (!info.orientation.empty()) {
    std::vector<int> slice_of(gt.size());
    for (std::size_t i = 0; i < gt.size(); ++i) slice_of[i] = static_cast<int>(info.orientation[first[i]]);
    m.by_orientation = slices({"horizontal", "vertical", "other"}, slice_of, d_gt, config);
  }
  if (!info.sensors.empty()) {
    const std::vector<float> range = nearest_distances(gt, info.sensors);
    std::vector<int> slice_of(gt.size());
    for (std::size_t i = 0; i < gt.size(); ++i)
      slice_of[i] = static_cast<int>(std::upper_bound(std::begin(kRangeEdges), std::end(kRangeEdges), range[i]) -
                                     std::begin(kRangeEdges));
    m.by_range = slices({"0-10 m", "10-20 m", "20-30 m", "30-50 m", "50+ m"}, slice_of, d_gt, config);
  }
  return m;
}

namespace {

Aabb widened(Aabb box, float z_margin) {
  box.min.z() -= z_margin;
  box.max.z() += z_margin;
  return box;
}

}  // namespace

Metrics evaluate_mesh(const TriangleMesh& pred, const TriangleMesh& gt, const EvalConfig& config,
                      std::span<const Vec3f> sensors) {
  config.validate();
  if (gt.empty()) throw Error("evaluation: the ground-truth mesh has no triangles");
  const TriangleMesh cropped = crop_mesh(pred, widened(gt.bounds(), config.crop_z_margin));
  const std::vector<Vec3f> p = sample_surface(cropped, config.sample_count, config.seed);
  std::vector<Vec3f> normals;
  const std::vector<Vec3f> g = sample_surface(gt, config.sample_count, config.seed + 1, &normals);
  GroundTruthInfo info;
  info.orientation.resize(normals.size());
  for (std::size_t i = 0; i < normals.size(); ++i) info.orientation[i] = orientation_of(normals[i]);
  info.sensors = sensors;
  return compare_point_clouds(p, g, config, info);
}

Metrics evaluate_mesh_against_points(const TriangleMesh& pred, std::span<const Vec3f> gt,
                                     const EvalConfig& config, std::span<const Vec3f> sensors) {
  config.validate();
  Aabb box;
  for (const Vec3f& q : gt) box.extend(q);
  if (box.empty()) throw Error("evaluation: the ground truth has no points");
  const TriangleMesh cropped = crop_mesh(pred, widened(box, config.crop_z_margin));
  const std::vector<Vec3f> p = sample_surface(cropped, config.sample_count, config.seed);
  GroundTruthInfo info;
  info.sensors = sensors;
  return compare_point_clouds(p, gt, config, info);
}

namespace {

std::string slices_json(const std::vector<MetricsSlice>& slices) {
  std::string out = "[";
  for (std::size_t i = 0; i < slices.size(); ++i) {
    const MetricsSlice& s = slices[i];
    char buf[256];
    std::snprintf(buf, sizeof(buf),
                  "%s{\"name\": \"%s\", \"gt_points\": %zu, \"share\": %.6f, \"recall\": %.6f, "
                  "\"completion_m\": %.6f, \"completion_cm\": %.3f}",
                  i ? ", " : "", s.name.c_str(), s.gt_points, s.share, s.recall, s.completion,
                  100 * s.completion);
    out += buf;
  }
  return out + "]";
}

std::string slices_table(const char* title, const std::vector<MetricsSlice>& slices) {
  std::string out;
  if (slices.empty()) return out;
  out += std::string("  by ") + title + ":\n";
  for (const MetricsSlice& s : slices) {
    char buf[160];
    std::snprintf(buf, sizeof(buf), "    %-11s %5.1f %% of GT   recall %6.2f %%   completion %7.2f cm\n",
                  s.name.c_str(), 100 * s.share, 100 * s.recall, 100 * s.completion);
    out += buf;
  }
  return out;
}

}  // namespace

std::string to_json(const Metrics& m) {
  char buf[512];
  std::snprintf(
      buf, sizeof(buf),
      "{\"accuracy_m\": %.6f, \"completion_m\": %.6f, \"chamfer_l1_m\": %.6f, \"accuracy_cm\": %.3f, "
      "\"completion_cm\": %.3f, \"chamfer_l1_cm\": %.3f, \"precision\": %.6f, \"recall\": %.6f, "
      "\"f_score\": %.6f, \"pred_points\": %zu, \"gt_points\": %zu",
      m.accuracy, m.completion, m.chamfer_l1, 100 * m.accuracy, 100 * m.completion, 100 * m.chamfer_l1,
      m.precision, m.recall, m.f_score, m.pred_points, m.gt_points);
  std::string out = buf;
  if (!m.by_orientation.empty()) out += ", \"by_orientation\": " + slices_json(m.by_orientation);
  if (!m.by_range.empty()) out += ", \"by_range\": " + slices_json(m.by_range);
  return out + "}";
}

std::string to_table(const Metrics& m) {
  char buf[512];
  std::snprintf(
      buf, sizeof(buf),
      "  accuracy    %8.3f cm\n  completion  %8.3f cm\n  chamfer-l1  %8.3f cm\n  precision   %8.2f %%\n"
      "  recall      %8.2f %%\n  f-score     %8.2f %%\n  points      %zu predicted, %zu ground truth\n",
      100 * m.accuracy, 100 * m.completion, 100 * m.chamfer_l1, 100 * m.precision, 100 * m.recall,
      100 * m.f_score, m.pred_points, m.gt_points);
  return buf + slices_table("orientation", m.by_orientation) + slices_table("range to the nearest sensor", m.by_range);
}

}  // namespace dnmap
