// Map fidelity against analytic ground truth: planes at every offset inside a leaf (on a face, just above
// one, just below the next), tilted planes and vertical walls, each seen by a simulated 64-beam LiDAR at
// the grazing angles a car's sensor sees a road at. For every plane, the share of the LiDAR returns that
// fell on it lying within 10 cm of the mesh (exact point-to-triangle distance) must be at least 98 %, at
// mesh resolutions 0.1, 0.07 and 0.05 m, for the trainable map, the baked map (its fast kernel) and a
// client's tile set whose region borders cross the scene.
//
// These are the cases that lost surfaces before observed space was the union of closed leaf boxes: a
// mesh cell in the upper half of a leaf has its top corners on the face of the leaf above, which a thin
// horizontal surface seen at a grazing angle never allocates.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <unordered_map>

#include "dnmap/baked_map.hpp"
#include "dnmap/client/tile_set.hpp"
#include "dnmap/mesher.hpp"
#include "dnmap/neural_map.hpp"
#include "dnmap/ray_sampler.hpp"
#include "dnmap/sim/bvh.hpp"
#include "dnmap/sim/lidar_sim.hpp"
#include "dnmap/trainer.hpp"

namespace dnmap::client {
namespace {

// Heights (or depths) within a 0.2 m leaf: on the face, near either face, and between.
constexpr float kOffsets[] = {0.0f, 0.03f, 0.07f, 0.1f, 0.13f, 0.15f, 0.17f, 0.199f};
constexpr int kPlanes = 8;

void add_quad(TriangleMesh& m, const Vec3f& a, const Vec3f& b, const Vec3f& c, const Vec3f& d) {
  const int base = static_cast<int>(m.vertices.size());
  for (const Vec3f& v : {a, b, c, d}) m.vertices.push_back(v);
  m.triangles.emplace_back(base, base + 1, base + 2);
  m.triangles.emplace_back(base, base + 2, base + 3);
}

// A scene, the sensor poses that see it, and which plane (if any) a true surface point lies on.
struct Scene {
  std::string name;
  TriangleMesh mesh;
  std::vector<Pose> poses;
  std::function<int(const Vec3f&)> plane_of;
};

constexpr float kSensorHeight = 1.73f;  // a car's roof LiDAR (KITTI)

// Nine scans 2 m apart along x, as a car at 20 m/s with a 10 Hz LiDAR keeps every fifth.
std::vector<Pose> drive(float height) {
  std::vector<Pose> poses;
  for (int k = -4; k <= 4; ++k) {
    const float x = 2.0f * static_cast<float>(k);
    Pose p = Pose::Identity();
    p.translation() = Eigen::Vector3d(x, 0.0, height);
    poses.push_back(p);
  }
  return poses;
}

// Strips 3 m wide along the driving direction x, strip i at offset kOffsets[i] (z = offset + slope x),
// with the risers between them; the outer strips and the ends reach beyond the sensor's range, so no
// edge of the scene is seen (a street does not end in mid-air).
Scene strips(const std::string& name, float slope) {
  Scene s;
  s.name = name;
  const float x0 = -45.0f, x1 = 45.0f, width = 3.0f, y0 = -kPlanes * width / 2, outer = 30.0f;
  auto z = [&](int i, float x) { return kOffsets[i] + slope * x; };
  for (int i = 0; i < kPlanes; ++i) {
    const float ya = i == 0 ? y0 - outer : y0 + width * i, yb = i + 1 == kPlanes ? y0 + width * (i + 1) + outer : y0 + width * (i + 1);
    add_quad(s.mesh, {x0, ya, z(i, x0)}, {x1, ya, z(i, x1)}, {x1, yb, z(i, x1)}, {x0, yb, z(i, x0)});
    if (i + 1 < kPlanes)
      add_quad(s.mesh, {x0, yb, z(i, x0)}, {x1, yb, z(i, x1)}, {x1, yb, z(i + 1, x1)}, {x0, yb, z(i + 1, x0)});
  }
  s.poses = drive(kSensorHeight);
  s.plane_of = [=](const Vec3f& p) {
    const int i = std::clamp(static_cast<int>(std::floor((p.y() - y0) / width)), 0, kPlanes - 1);
    const float inside = std::min(i == 0 ? outer : p.y() - (y0 + width * i),
                                  i + 1 == kPlanes ? outer : y0 + width * (i + 1) - p.y());
    if (inside < 1e-3f || std::abs(p.z() - (kOffsets[i] + slope * p.x())) > 1e-3f) return -1;  // a riser
    return i;
  };
  return s;
}

// Wall segments 7.5 m long at y = 6 m + offset, facing the sensor that drives past them along x, with
// the short steps between them; the ground below the sensor is left out so only the walls return.
Scene walls() {
  Scene s;
  s.name = "walls";
  const float x0 = -30.0f, length = 7.5f, y = 6.0f, zb = -kSensorHeight - 0.5f, zt = 3.0f, outer = 20.0f;
  for (int i = 0; i < kPlanes; ++i) {
    const float xa = i == 0 ? x0 - outer : x0 + length * i, xb = i + 1 == kPlanes ? x0 + length * (i + 1) + outer : x0 + length * (i + 1),
                yi = y + kOffsets[i];
    add_quad(s.mesh, {xa, yi, zb}, {xa, yi, zt}, {xb, yi, zt}, {xb, yi, zb});
    if (i + 1 < kPlanes) add_quad(s.mesh, {xb, yi, zb}, {xb, yi, zt}, {xb, y + kOffsets[i + 1], zt}, {xb, y + kOffsets[i + 1], zb});
  }
  s.poses = drive(0.0f);
  s.plane_of = [=](const Vec3f& p) {
    const int i = std::clamp(static_cast<int>(std::floor((p.x() - x0) / length)), 0, kPlanes - 1);
    const float inside = std::min(i == 0 ? outer : p.x() - (x0 + length * i),
                                  i + 1 == kPlanes ? outer : x0 + length * (i + 1) - p.x());
    if (inside < 1e-3f || std::abs(p.y() - (y + kOffsets[i])) > 1e-3f) return -1;
    return i;
  };
  return s;
}

struct Observed {
  SampleSet samples;
  std::vector<Vec3f> surface_points;         // near-surface samples: where the octree is allocated
  std::vector<std::vector<Vec3f>> returns;   // per plane, the returns that fell on it
};

Observed observe(const Scene& scene) {
  const Bvh bvh(scene.mesh);
  LidarConfig lidar;
  lidar.max_range = 60.0;
  const LidarSimulator sim(bvh, lidar);
  PreprocessConfig pre;
  pre.max_range = 25.0f;  // the road 25 m away is seen at 4 degrees
  const RaySampler sampler(SamplingConfig{});  // the defaults: +-3s band, depth-ratio free space
  Observed out;
  out.returns.resize(kPlanes);
  for (size_t f = 0; f < scene.poses.size(); ++f) {
    const LidarScan raw = sim.scan(scene.poses[f], f);
    Scan scan;
    scan.pose = scene.poses[f];
    scan.frame = static_cast<int>(f);
    for (const LidarPoint& p : raw.points) scan.points.emplace_back(p.x, p.y, p.z);
    const PreparedScan prepared = preprocess(scan, pre);
    const size_t first = out.samples.size();
    sampler.sample(prepared, out.samples);
    for (size_t s = first; s < out.samples.size(); ++s)
      if (out.samples[s].near_surface) out.surface_points.push_back(out.samples[s].position());
    // The noise-free returns are their own true surface points; keep those the map was given.
    for (const Vec3f& p : prepared.points) {
      const int plane = scene.plane_of(p);
      if (plane >= 0) out.returns[static_cast<size_t>(plane)].push_back(p);
    }
  }
  return out;
}

// Squared distance from p to the triangle abc, exactly: the closest point by the triangle's Voronoi regions
// (Ericson, Real-Time Collision Detection, 5.1.5); for a triangle without area, its nearest edge.
float squared_distance_to_segment(const Vec3f& p, const Vec3f& a, const Vec3f& b) {
  const Vec3f ab = b - a;
  const float len2 = ab.squaredNorm();
  const float t = len2 > 0.0f ? std::clamp((p - a).dot(ab) / len2, 0.0f, 1.0f) : 0.0f;
  return (a + t * ab - p).squaredNorm();
}

float squared_distance_to_triangle(const Vec3f& p, const Vec3f& a, const Vec3f& b, const Vec3f& c) {
  const Vec3f ab = b - a, ac = c - a, ap = p - a, bp = p - b, cp = p - c;
  const float d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0.0f && d2 <= 0.0f) return ap.squaredNorm();
  const float d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0.0f && d4 <= d3) return bp.squaredNorm();
  const float d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0.0f && d5 <= d6) return cp.squaredNorm();
  const float vc = d1 * d4 - d3 * d2, vb = d5 * d2 - d1 * d6, va = d3 * d6 - d5 * d4;
  if (vc <= 0.0f && d1 >= 0.0f && d3 <= 0.0f) return squared_distance_to_segment(p, a, b);
  if (vb <= 0.0f && d2 >= 0.0f && d6 <= 0.0f) return squared_distance_to_segment(p, a, c);
  if (va <= 0.0f && d4 - d3 >= 0.0f && d5 - d6 >= 0.0f) return squared_distance_to_segment(p, b, c);
  const float sum = va + vb + vc;
  if (!(sum > 0.0f))  // no area: the closest of its edges
    return std::min({squared_distance_to_segment(p, a, b), squared_distance_to_segment(p, a, c),
                     squared_distance_to_segment(p, b, c)});
  const float v = vb / sum, w = vc / sum;
  return (a + v * ab + w * ac - p).squaredNorm();
}

// For every point, whether some triangle of the mesh lies within `radius` of it (exact distances; the
// triangles binned by centroid in cells of `radius`, a point searching the cells its candidates can be in).
std::vector<bool> within_of_mesh(const TriangleMesh& mesh, const std::vector<Vec3f>& points, float radius) {
  auto cell = [&](const Vec3f& p) { return Eigen::Vector3i((p / radius).array().floor().cast<int>()); };
  auto key = [](const Eigen::Vector3i& c) {
    return (static_cast<uint64_t>(c.x() + (1 << 20)) << 42) | (static_cast<uint64_t>(c.y() + (1 << 20)) << 21) |
           static_cast<uint64_t>(c.z() + (1 << 20));
  };
  std::vector<std::pair<uint64_t, int>> binned(mesh.triangles.size());
  float reach = 0.0f;  // farthest vertex from its triangle's centroid
  for (size_t t = 0; t < mesh.triangles.size(); ++t) {
    const Eigen::Vector3i& tri = mesh.triangles[t];
    const Vec3f centroid = (mesh.vertices[tri.x()] + mesh.vertices[tri.y()] + mesh.vertices[tri.z()]) / 3.0f;
    for (int k = 0; k < 3; ++k) reach = std::max(reach, (mesh.vertices[tri[k]] - centroid).norm());
    binned[t] = {key(cell(centroid)), static_cast<int>(t)};
  }
  std::sort(binned.begin(), binned.end());
  std::unordered_map<uint64_t, std::pair<size_t, size_t>> cells;  // key -> range in binned
  for (size_t i = 0; i < binned.size();) {
    size_t j = i;
    while (j < binned.size() && binned[j].first == binned[i].first) ++j;
    cells[binned[i].first] = {i, j};
    i = j;
  }
  // The cells a candidate's centroid can be in (within radius + reach of the point), nearest first, so a
  // point near the mesh stops after a cell or two.
  const float search = radius + reach;
  const int span = static_cast<int>(std::ceil(search / radius));
  std::vector<Eigen::Vector3i> offsets;
  for (int dx = -span; dx <= span; ++dx)
    for (int dy = -span; dy <= span; ++dy)
      for (int dz = -span; dz <= span; ++dz) offsets.emplace_back(dx, dy, dz);
  std::sort(offsets.begin(), offsets.end(), [](const auto& a, const auto& b) { return a.squaredNorm() < b.squaredNorm(); });
  const float r2 = radius * radius;
  std::vector<bool> out(points.size(), false);
  for (size_t i = 0; i < points.size(); ++i) {
    const Vec3f& p = points[i];
    const Eigen::Vector3i c = cell(p);
    for (const Eigen::Vector3i& d : offsets) {
      const Eigen::Vector3i at = c + d;
      const Vec3f lo = at.cast<float>() * radius, gap = (lo - p).cwiseMax(p - (lo.array() + radius).matrix()).cwiseMax(0.0f);
      if (gap.squaredNorm() > search * search) continue;  // no centroid within reach in that cell
      const auto it = cells.find(key(at));
      if (it == cells.end()) continue;
      for (size_t b = it->second.first; b < it->second.second && !out[i]; ++b) {
        const Eigen::Vector3i& tri = mesh.triangles[static_cast<size_t>(binned[b].second)];
        out[i] = squared_distance_to_triangle(p, mesh.vertices[tri.x()], mesh.vertices[tri.y()], mesh.vertices[tri.z()]) <= r2;
      }
      if (out[i]) break;
    }
  }
  return out;
}

// Share of each plane's returns within 10 cm of the mesh (exact point-to-triangle distances); `missed`
// gets a few of the returns that are not.
std::vector<double> recall_per_plane(const TriangleMesh& mesh, const Observed& obs,
                                     std::vector<std::vector<Vec3f>>& missed) {
  std::vector<Vec3f> all;  // every plane's returns, in plane order
  for (const auto& returns : obs.returns) all.insert(all.end(), returns.begin(), returns.end());
  const std::vector<bool> near_mesh = within_of_mesh(mesh, all, 0.1f);
  std::vector<double> out;
  missed.assign(obs.returns.size(), {});
  size_t at = 0;
  for (size_t k = 0; k < obs.returns.size(); ++k) {
    const auto& returns = obs.returns[k];
    size_t near = 0;
    for (size_t i = 0; i < returns.size(); ++i, ++at) {
      if (near_mesh[at])
        ++near;
      else if (missed[k].size() < 12)
        missed[k].push_back(returns[i]);
    }
    out.push_back(returns.empty() ? 0.0 : static_cast<double>(near) / static_cast<double>(returns.size()));
  }
  return out;
}

// The bar for every plane: 98 % of its returns within 10 cm of the mesh. Measured 2026-12-18
// (trilinear interpolation, every mesh piece kept; 1500 steps; exact distances): horizontal 99.3-100 %,
// tilted 99.2-100 %, walls 98.5-100 % (2026-12-16, to a sampling of the mesh 2 cm apart, which reads
// distances up to 1.4 cm long: 98.7-100, 98.2-99.9, 98.5-100 %). With smoothstep weights the level plane 3 cm above z = 0 (a face of every level)
// kept 91.4-93.0 %; with pieces under 300 triangles removed the outer walls kept 94.7-98.2 %.
constexpr double kRequired = 0.98;

void expect_complete(const SdfField& field, const Observed& obs, const std::string& what) {
  for (const float resolution : {0.1f, 0.07f, 0.05f}) {
    MesherConfig mc;
    mc.resolution = resolution;
    const TriangleMesh mesh = extract_mesh(field, mc);
    std::vector<std::vector<Vec3f>> missed;
    const std::vector<double> recall = recall_per_plane(mesh, obs, missed);
    std::string line;
    for (int i = 0; i < kPlanes; ++i) {
      char buf[64];
      std::snprintf(buf, sizeof buf, " %.3f:%.1f%%", kOffsets[i], 100.0 * recall[static_cast<size_t>(i)]);
      line += buf;
      std::string where;
      for (const Vec3f& p : missed[static_cast<size_t>(i)]) {
        std::snprintf(buf, sizeof buf, " (%.2f %.2f %.3f)", p.x(), p.y(), p.z());
        where += buf;
      }
      EXPECT_GE(recall[static_cast<size_t>(i)], kRequired)
          << what << " at " << resolution << " m: plane at offset " << kOffsets[i] << " m ("
          << obs.returns[static_cast<size_t>(i)].size() << " returns), missed for example" << where;
    }
    std::printf("%s, %.2f m (%zu triangles):%s\n", what.c_str(), resolution, mesh.triangles.size(), line.c_str());
  }
}

// The oracle itself: exact distances against a dense barycentric sampling of each triangle (never nearer
// than exact, at most a sampling step farther), including slivers and degenerate triangles; the binned
// search against every triangle.
TEST(FidelityOracle, TriangleDistanceAndBinnedSearchMatchBruteForce) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-0.3f, 0.3f);
  auto random_point = [&] { return Vec3f(u(rng), u(rng), u(rng)); };
  for (int trial = 0; trial < 300; ++trial) {
    Vec3f a = random_point(), b = random_point(), c = random_point();
    if (trial % 10 == 0) c = a + 0.5f * (b - a);  // degenerate: on a line
    if (trial % 10 == 1) b = c = a;               // a point
    const Vec3f p = random_point();
    float sampled = std::numeric_limits<float>::max();
    constexpr int n = 200;
    for (int i = 0; i <= n; ++i)
      for (int j = 0; i + j <= n; ++j) {
        const Vec3f q = a + (b - a) * (static_cast<float>(i) / n) + (c - a) * (static_cast<float>(j) / n);
        sampled = std::min(sampled, (q - p).norm());
      }
    const float exact = std::sqrt(squared_distance_to_triangle(p, a, b, c));
    const float step = std::max({(b - a).norm(), (c - a).norm(), (c - b).norm()}) / n;
    EXPECT_LE(exact, sampled + 1e-5f) << "trial " << trial;
    EXPECT_GE(exact, sampled - step - 1e-5f) << "trial " << trial;
  }
  TriangleMesh mesh;
  for (int t = 0; t < 400; ++t) {
    const Vec3f base = 4.0f * random_point();
    for (int k = 0; k < 3; ++k) mesh.vertices.push_back(base + 0.3f * random_point());
    mesh.triangles.emplace_back(3 * t, 3 * t + 1, 3 * t + 2);
  }
  std::vector<Vec3f> points;
  for (int i = 0; i < 3000; ++i) points.push_back(4.0f * random_point());
  const std::vector<bool> binned = within_of_mesh(mesh, points, 0.1f);
  size_t near = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    bool brute = false;
    for (const auto& tri : mesh.triangles)
      brute = brute || squared_distance_to_triangle(points[i], mesh.vertices[tri.x()], mesh.vertices[tri.y()],
                                                    mesh.vertices[tri.z()]) <= 0.01f;
    EXPECT_EQ(binned[i], brute) << "point " << i;
    near += brute;
  }
  EXPECT_GT(near, 100u);  // the scene has both kinds
  EXPECT_LT(near, points.size() - 100);
}

class Fidelity : public ::testing::TestWithParam<int> {};

Scene scene_of(int which) {
  if (which == 0) return strips("horizontal", 0.0f);
  if (which == 1) return strips("tilted", 0.04f);
  return walls();
}

TEST_P(Fidelity, EveryPlaneIsInTheMesh) {
  const Scene scene = scene_of(GetParam());
  const Observed obs = observe(scene);
  for (int i = 0; i < kPlanes; ++i) ASSERT_GT(obs.returns[static_cast<size_t>(i)].size(), 500u) << scene.name << " " << i;

  ModelConfig model;  // the defaults: dnmap, 8 bits, 0.2 m leaves, 3 levels
  NeuralMap map(model);
  map.allocate(obs.surface_points);
  TrainConfig train;
  train.iterations = 1500;
  Trainer trainer(map, train);
  trainer.set_samples(obs.samples);
  trainer.train(train.iterations);
  expect_complete(map, obs, scene.name + ", trainable map");

  const BakedMap baked = bake(map);
  ASSERT_TRUE(baked.has_fast_query());
  expect_complete(baked, obs, scene.name + ", baked map");

  // The client's tile set: four regions whose borders x = 0 and y = 0 cross the scene, each tile holding
  // the baked map, so the set's own observed-space rule and border blending are what is measured (tiles
  // trained apart, as the server does, are tests/client/border_test.cpp's subject).
  const RegionGrid grid(40.0, 2.0);
  TileSet tiles(grid);
  const auto field = std::make_shared<const BakedMap>(baked);
  for (const RegionKey key : {RegionKey{-1, -1}, RegionKey{0, -1}, RegionKey{-1, 0}, RegionKey{0, 0}})
    ASSERT_TRUE(tiles.put(key, {field, 1, 1}));
  expect_complete(tiles, obs, scene.name + ", tile set");
}

INSTANTIATE_TEST_SUITE_P(Planes, Fidelity, ::testing::Values(0, 1, 2), [](const auto& p) {
  return std::string(p.param == 0 ? "Horizontal" : (p.param == 1 ? "Tilted" : "Walls"));
});

}  // namespace
}  // namespace dnmap::client
