#include "dnmap/sim/city.hpp"

#include <gtest/gtest.h>

#include <random>

#include "dnmap/sim/bvh.hpp"
#include "dnmap/sim/trajectory.hpp"

namespace dnmap {
namespace {

const City& benchmark_city() {
  static const City city = generate_city(CityConfig{});
  return city;
}

// A smaller city for the ray-casting tests, so that they stay quick under the sanitizers.
const City& small_city() {
  static const City city = [] {
    CityConfig cfg;
    cfg.blocks_x = cfg.blocks_y = 2;
    cfg.seed = 7;
    return generate_city(cfg);
  }();
  return city;
}

const Bvh& small_bvh() {
  static const Bvh bvh(small_city().mesh);
  return bvh;
}

TEST(City, DeterministicForASeed) {
  CityConfig cfg;
  cfg.blocks_x = cfg.blocks_y = 2;
  const City a = generate_city(cfg), b = generate_city(cfg);
  ASSERT_EQ(a.mesh.vertices.size(), b.mesh.vertices.size());
  ASSERT_EQ(a.mesh.triangles, b.mesh.triangles);
  ASSERT_EQ(a.mesh.vertices, b.mesh.vertices);
  cfg.seed = 2;
  const City c = generate_city(cfg);
  EXPECT_FALSE(a.mesh.vertices == c.mesh.vertices);
  EXPECT_EQ(a.streets.x_streets, c.streets.x_streets);  // the seed changes the contents, not the grid
}

TEST(City, BenchmarkCitySizeAndBounds) {
  const City& city = benchmark_city();
  const CityConfig cfg;
  EXPECT_GT(city.mesh.triangles.size(), 200000u);
  EXPECT_LT(city.mesh.triangles.size(), 600000u);
  // About 150 m across: the street grid plus roads, sidewalks and verge on either side.
  const float half =
      static_cast<float>(1.5 * cfg.pitch() + cfg.road_width / 2 + cfg.sidewalk_width + cfg.margin);
  EXPECT_NEAR(city.bounds.min.x(), -half, 1e-3);
  EXPECT_NEAR(city.bounds.max.x(), half, 1e-3);
  EXPECT_NEAR(city.bounds.min.y(), -half, 1e-3);
  EXPECT_NEAR(city.bounds.max.y(), half, 1e-3);
  EXPECT_GT(2 * half, 140.0f);
  EXPECT_LT(2 * half, 200.0f);
  EXPECT_EQ(city.bounds.min.z(), 0.0f);
  EXPECT_GT(city.bounds.max.z(), 12.0f);  // there are multi-storey buildings
  EXPECT_LT(city.bounds.max.z(), cfg.kerb_height + cfg.max_floors * cfg.floor_height + 8.0);
  ASSERT_EQ(city.streets.x_streets.size(), 4u);
  ASSERT_EQ(city.streets.y_streets.size(), 4u);
  EXPECT_NEAR(city.streets.x_streets[1] - city.streets.x_streets[0], cfg.pitch(), 1e-9);
  const Aabb b = city.mesh.bounds();
  EXPECT_EQ(b.min, city.bounds.min);
  EXPECT_EQ(b.max, city.bounds.max);
}

TEST(City, TrianglesAreValidAndNotDegenerate) {
  const TriangleMesh& m = benchmark_city().mesh;
  const int nv = static_cast<int>(m.vertices.size());
  size_t degenerate = 0;
  for (const auto& t : m.triangles) {
    ASSERT_TRUE((t.array() >= 0).all() && (t.array() < nv).all());
    const Vec3f n = (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]);
    degenerate += n.norm() < 1e-7f;
  }
  EXPECT_EQ(degenerate, 0u);
  for (const auto& v : m.vertices) ASSERT_TRUE(v.allFinite());
}

// Everything is a closed, outward-wound solid (or the ground seen from above), so rays from open
// space only ever meet front faces: the property an SDF's sign depends on.
TEST(City, RaysFromTheStreetsHitFrontFaces) {
  const Bvh& bvh = small_bvh();
  TrajectoryConfig tc;
  tc.robots = 4;
  tc.scans = 60;
  tc.spacing = 2.0;
  const auto drives = street_trajectories(small_city().streets, tc);
  std::mt19937 rng(5);
  std::normal_distribution<float> g;
  size_t hits = 0, back = 0;
  for (const auto& d : drives) {
    for (const Pose& p : d.poses()) {
      for (int k = 0; k < 60; ++k) {
        const Ray ray{p.translation().cast<float>(), Vec3f(g(rng), g(rng), g(rng)).normalized()};
        const RayHit h = bvh.intersect(ray, 150.0f);
        if (!h.hit()) continue;
        ++hits;
        back += bvh.normal(h.triangle).dot(ray.direction) > 0.0f;
      }
    }
  }
  EXPECT_GT(hits, 5000u);
  EXPECT_LT(static_cast<double>(back) / hits, 1e-3) << back << " of " << hits;
}

// The robots drive on clear road: nothing within 0.8 m of the sensor or of the wheels' height.
TEST(City, StreetRoutesAreClearOfObstacles) {
  const Bvh& bvh = small_bvh();
  TrajectoryConfig tc;
  tc.robots = 4;
  tc.scans = 150;
  const auto drives = street_trajectories(small_city().streets, tc);
  for (size_t k = 0; k < drives.size(); ++k) {
    for (const Pose& p : drives[k].poses()) {
      const Vec3f o = p.translation().cast<float>();
      const RayHit down = bvh.intersect({o, -Vec3f::UnitZ()});
      ASSERT_TRUE(down.hit());
      EXPECT_NEAR(down.t, tc.sensor_height, 1e-4) << "robot " << k << " at " << o.transpose();
      for (float z : {0.3f, 1.0f, 0.0f}) {
        for (int a = 0; a < 16; ++a) {
          const float ang = a * 2.0f * 3.14159265f / 16;
          const Vec3f from(o.x(), o.y(), z > 0.0f ? z : o.z());
          EXPECT_FALSE(bvh.intersect({from, Vec3f(std::cos(ang), std::sin(ang), 0)}, 0.8f).hit())
              << "robot " << k << " at " << from.transpose();
        }
      }
    }
  }
}

TEST(City, ConfigErrorsNameTheField) {
  CityConfig cfg;
  cfg.blocks_x = 0;
  try {
    generate_city(cfg);
    FAIL() << "blocks_x = 0 accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("blocks_x"), std::string::npos);
  }
  cfg = CityConfig{};
  cfg.min_floors = 5;
  cfg.max_floors = 3;
  EXPECT_THROW(generate_city(cfg), Error);
  cfg = CityConfig{};
  cfg.road_width = std::nan("");
  EXPECT_THROW(generate_city(cfg), Error);
}

}  // namespace
}  // namespace dnmap
