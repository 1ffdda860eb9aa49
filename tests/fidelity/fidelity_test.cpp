// Map fidelity against analytic ground truth: planes at every offset inside a leaf (on a face, just above
// one, just below the next), tilted planes and vertical walls, each seen by a simulated 64-beam LiDAR at
// the grazing angles a car's sensor sees a road at. For every plane, the share of the LiDAR returns that
// fell on it lying within 10 cm of the mesh must be at least 98 %, at mesh resolutions 0.1, 0.07 and
// 0.05 m, for the trainable map, the baked map (its fast kernel) and a client's tile set whose region
// borders cross the scene.
//
// These are the cases that lost surfaces before observed space was the union of closed leaf boxes: a
// mesh cell in the upper half of a leaf has its top corners on the face of the leaf above, which a thin
// horizontal surface seen at a grazing angle never allocates.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "dnmap/baked_map.hpp"
#include "dnmap/sim/bvh.hpp"
#include "dnmap/sim/lidar_sim.hpp"
#include "dnmap/mesher.hpp"
#include "dnmap/metrics.hpp"
#include "dnmap/neural_map.hpp"
#include "dnmap/ray_sampler.hpp"
#include "dnmap/trainer.hpp"
#include "tile_set.hpp"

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

// Share of each plane's returns within 10 cm of the mesh (the mesh densely sampled); `missed` gets a
// few of the returns that are not.
std::vector<double> recall_per_plane(const TriangleMesh& mesh, const Observed& obs,
                                     std::vector<std::vector<Vec3f>>& missed) {
  const std::vector<Vec3f> on_mesh = sample_surface(mesh, 2'000'000, 7);  // about 2 cm apart
  std::vector<Vec3f> all;  // one kd-tree for every plane's returns
  for (const auto& returns : obs.returns) all.insert(all.end(), returns.begin(), returns.end());
  const std::vector<float> d = nearest_distances(all, on_mesh);
  std::vector<double> out;
  missed.assign(obs.returns.size(), {});
  size_t at = 0;
  for (size_t k = 0; k < obs.returns.size(); ++k) {
    const auto& returns = obs.returns[k];
    size_t near = 0;
    for (size_t i = 0; i < returns.size(); ++i, ++at) {
      if (d[at] < 0.1f)
        ++near;
      else if (missed[k].size() < 12)
        missed[k].push_back(returns[i]);
    }
    out.push_back(returns.empty() ? 0.0 : static_cast<double>(near) / static_cast<double>(returns.size()));
  }
  return out;
}

// The bar for every plane: 98 % of its returns within 10 cm of the mesh. Measured 2026-12-16
// (trilinear interpolation, every mesh piece kept; 1500 steps): horizontal 98.7-100 %, tilted 98.2-99.9 %,
// walls 98.5-100 %. With smoothstep weights the level plane 3 cm above z = 0 (a face of every level)
// kept 91.4-93.0 %; with pieces under 300 triangles removed the outer walls kept 94.7-98.2 %.
constexpr double kRequired = 0.98;

void expect_complete(const SdfField& field, const Observed& obs, const std::string& scene, const std::string& what) {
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
  expect_complete(map, obs, scene.name, scene.name + ", trainable map");

  const BakedMap baked = bake(map);
  ASSERT_TRUE(baked.has_fast_query());
  expect_complete(baked, obs, scene.name, scene.name + ", baked map");

  // The client's tile set: four regions whose borders x = 0 and y = 0 cross the scene, each tile holding
  // the baked map, so the set's own observed-space rule and border blending are what is measured (tiles
  // trained apart, as the server does, are tests/client/border_test.cpp's subject).
  const RegionGrid grid(40.0, 2.0);
  TileSet tiles(grid);
  const auto field = std::make_shared<const BakedMap>(baked);
  for (const RegionKey key : {RegionKey{-1, -1}, RegionKey{0, -1}, RegionKey{-1, 0}, RegionKey{0, 0}})
    ASSERT_TRUE(tiles.put(key, {field, 1, 1}));
  expect_complete(tiles, obs, scene.name, scene.name + ", tile set");
}

INSTANTIATE_TEST_SUITE_P(Planes, Fidelity, ::testing::Values(0, 1, 2), [](const auto& p) {
  return std::string(p.param == 0 ? "Horizontal" : (p.param == 1 ? "Tilted" : "Walls"));
});

}  // namespace
}  // namespace dnmap::client
