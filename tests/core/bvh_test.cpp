#include "dnmap/sim/bvh.hpp"

#include <gtest/gtest.h>

#include <random>

namespace dnmap {
namespace {

// Reference: Moller-Trumbore in double against every triangle. Also reports how close the hit is to
// the triangle's boundary (smallest barycentric), so that rays grazing an edge may disagree.
struct BruteHit {
  double t = std::numeric_limits<double>::infinity();
  int triangle = -1;
  double edge_margin = 1.0;
};

BruteHit brute_force(const TriangleMesh& mesh, const Ray& ray, double t_max) {
  BruteHit best;
  const Vec3d o = ray.origin.cast<double>(), d = ray.direction.cast<double>();
  for (size_t i = 0; i < mesh.triangles.size(); ++i) {
    const auto& tri = mesh.triangles[i];
    const Vec3d a = mesh.vertices[tri[0]].cast<double>(), b = mesh.vertices[tri[1]].cast<double>(),
                c = mesh.vertices[tri[2]].cast<double>();
    const Vec3d e1 = b - a, e2 = c - a, p = d.cross(e2);
    const double det = e1.dot(p);
    if (std::abs(det) < 1e-18) continue;
    const Vec3d s = o - a;
    const double u = s.dot(p) / det;
    const Vec3d q = s.cross(e1);
    const double v = d.dot(q) / det;
    const double t = e2.dot(q) / det;
    if (u < 0 || v < 0 || u + v > 1 || t <= 0 || t >= t_max || t >= best.t) continue;
    best = {t, static_cast<int>(i), std::min({u, v, 1 - u - v})};
  }
  return best;
}

// A soup of random triangles of mixed sizes, some overlapping, plus a few degenerate ones.
TriangleMesh random_soup(int count, std::mt19937& rng) {
  std::uniform_real_distribution<float> pos(-10.0f, 10.0f), size(0.05f, 3.0f), unit(-1.0f, 1.0f);
  TriangleMesh m;
  for (int i = 0; i < count; ++i) {
    const Vec3f c(pos(rng), pos(rng), pos(rng));
    const float s = size(rng);
    const int base = static_cast<int>(m.vertices.size());
    for (int k = 0; k < 3; ++k) m.vertices.push_back(c + s * Vec3f(unit(rng), unit(rng), unit(rng)));
    if (i % 97 == 0) m.vertices.back() = m.vertices[base];  // degenerate: never hit
    m.triangles.emplace_back(base, base + 1, base + 2);
  }
  return m;
}

TEST(Bvh, MatchesBruteForceOnRandomRays) {
  std::mt19937 rng(7);
  const TriangleMesh mesh = random_soup(2000, rng);
  const Bvh bvh(mesh);
  EXPECT_GT(bvh.node_count(), 100u);
  EXPECT_LE(bvh.depth(), 64);
  std::uniform_real_distribution<float> pos(-14.0f, 14.0f), unit(-1.0f, 1.0f);
  int hits = 0, compared = 0;
  for (int i = 0; i < 3000; ++i) {
    Ray ray{Vec3f(pos(rng), pos(rng), pos(rng)), Vec3f(unit(rng), unit(rng), unit(rng))};
    if (ray.direction.norm() < 0.1f) continue;
    const float t_max = (i % 3 == 0) ? 8.0f : std::numeric_limits<float>::infinity();
    const RayHit h = bvh.intersect(ray, t_max);
    const BruteHit ref = brute_force(mesh, ray, t_max);
    ++compared;
    if (ref.edge_margin < 1e-5) continue;  // grazing an edge: either answer is right in float
    ASSERT_EQ(h.hit(), ref.triangle >= 0) << "ray " << i;
    if (!h.hit()) continue;
    ++hits;
    EXPECT_NEAR(h.t, ref.t, 1e-4 * std::max(1.0, ref.t)) << "ray " << i;
    if (h.triangle != ref.triangle) {
      // Two triangles at the same distance (overlap): the distance must still agree.
      EXPECT_NEAR(h.t, ref.t, 1e-4) << "ray " << i;
    }
  }
  EXPECT_GT(hits, 300);
  EXPECT_GT(compared, 2600);
}

TEST(Bvh, BatchEqualsSingleRays) {
  std::mt19937 rng(3);
  const TriangleMesh mesh = random_soup(2000, rng);
  const Bvh bvh(mesh);
  std::uniform_real_distribution<float> unit(-1.0f, 1.0f);
  std::vector<Ray> rays(5000);
  for (auto& r : rays) r = {Vec3f::Zero(), Vec3f(unit(rng), unit(rng), unit(rng))};
  std::vector<RayHit> hits(rays.size());
  bvh.intersect(rays, hits, 50.0f);
  for (size_t i = 0; i < rays.size(); ++i) {
    const RayHit single = bvh.intersect(rays[i], 50.0f);
    ASSERT_EQ(hits[i].triangle, single.triangle);
    ASSERT_EQ(hits[i].t, single.t);
  }
}

// Rays aimed exactly at the shared vertices and edges of a closed cube must never leak through.
TEST(Bvh, WatertightOnSharedEdges) {
  TriangleMesh cube;
  for (int i = 0; i < 8; ++i)
    cube.vertices.emplace_back(i & 1 ? 1.0f : -1.0f, i & 2 ? 1.0f : -1.0f, i & 4 ? 1.0f : -1.0f);
  // Two triangles per face, outward winding.
  const int faces[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                           {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& f : faces) {
    cube.triangles.emplace_back(f[0], f[1], f[2]);
    cube.triangles.emplace_back(f[0], f[2], f[3]);
  }
  const Bvh bvh(cube);
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> unit(-1.0f, 1.0f);
  int leaks = 0;
  for (int i = 0; i < 20000; ++i) {
    // Target a point on a face diagonal or edge of the cube, from a random point inside.
    const Vec3f inside(0.9f * unit(rng), 0.9f * unit(rng), 0.9f * unit(rng));
    const float s = unit(rng);
    Vec3f target;
    switch (i % 3) {
      case 0:
        target = Vec3f(s, s, 1.0f);
        break;  // diagonal shared by the two triangles of +z
      case 1:
        target = Vec3f(1.0f, s, 1.0f);
        break;  // edge shared by +x and +z
      default:
        target = Vec3f(1.0f, 1.0f, 1.0f);
        break;  // corner
    }
    const RayHit h = bvh.intersect({inside, target - inside});
    if (!h.hit()) ++leaks;
  }
  EXPECT_EQ(leaks, 0);
}

TEST(Bvh, RespectsRangeAndReportsNormals) {
  TriangleMesh plane;
  plane.vertices = {{-5, -5, 0}, {5, -5, 0}, {5, 5, 0}, {-5, 5, 0}};
  plane.triangles = {{0, 1, 2}, {0, 2, 3}};
  const Bvh bvh(plane);
  const Ray down{Vec3f(0.3f, 0.2f, 2.0f), Vec3f(0, 0, -1)};
  EXPECT_NEAR(bvh.intersect(down).t, 2.0f, 1e-6f);
  EXPECT_FALSE(bvh.intersect(down, 1.5f).hit());         // beyond t_max
  EXPECT_FALSE(bvh.intersect(down, 10.0f, 2.5f).hit());  // before t_min
  EXPECT_FALSE(bvh.intersect({Vec3f(0, 0, 2), Vec3f(0, 0, 1)}).hit());
  EXPECT_TRUE(bvh.normal(bvh.intersect(down).triangle).isApprox(Vec3f(0, 0, 1)));
  EXPECT_FALSE(Bvh(TriangleMesh{}).intersect(down).hit());
  TriangleMesh bad = plane;
  bad.triangles.emplace_back(0, 1, 7);
  EXPECT_THROW(Bvh{bad}, Error);
}

}  // namespace
}  // namespace dnmap
