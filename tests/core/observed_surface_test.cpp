#include "dnmap/sim/observed_surface.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace dnmap {
namespace {

// The unit square [0, 4] x [0, 4] at z = 0 as two triangles, and a far triangle nobody hits.
TriangleMesh square() {
  TriangleMesh m;
  m.vertices = {{0, 0, 0}, {4, 0, 0}, {4, 4, 0}, {0, 4, 0}, {10, 10, 0}, {11, 10, 0}, {10, 11, 0}};
  m.triangles = {{0, 1, 2}, {0, 2, 3}, {4, 5, 6}};
  return m;
}

Vec3f centroid(const TriangleMesh& m, size_t t) {
  return (m.vertices[m.triangles[t][0]] + m.vertices[m.triangles[t][1]] + m.vertices[m.triangles[t][2]]) / 3;
}

TEST(ObservedSurface, KeepsThePiecesNearReturnsOnly) {
  const TriangleMesh mesh = square();
  const float r = 0.3f, piece = 0.1f;
  ObservedSurface seen(mesh, r, piece);
  const Vec3f hit(2.0f, 1.0f, 0.0f);  // on triangle 0 only (below the diagonal y = x)
  seen.add(hit, 0);
  EXPECT_EQ(seen.observed_triangles(), 1u);
  const TriangleMesh out = seen.extract();
  ASSERT_FALSE(out.empty());
  for (size_t t = 0; t < out.triangles.size(); ++t) {
    EXPECT_LE((centroid(out, t) - hit).norm(), r + 1e-5f);
    // The parent's orientation: normal +z.
    const Vec3f a = out.vertices[out.triangles[t][0]], b = out.vertices[out.triangles[t][1]],
                c = out.vertices[out.triangles[t][2]];
    EXPECT_GT((b - a).cross(c - a).z(), 0.0f);
  }
  // The kept area is the disc around the return, to within the pieces' size at its rim.
  const double area = out.surface_area(), pi = 3.14159265358979;
  EXPECT_GT(area, pi * (r - piece) * (r - piece));
  EXPECT_LT(area, pi * (r + piece) * (r + piece));
}

TEST(ObservedSurface, APieceNearAReturnOfANeighbourCounts) {
  // Returns on triangle 1 (above the diagonal) also keep pieces of triangle 0 when triangle 0 was hit
  // somewhere: the surface is continuous across the shared edge.
  const TriangleMesh mesh = square();
  ObservedSurface seen(mesh, 0.3f, 0.1f);
  seen.add({2.0f, 2.1f, 0.0f}, 1);
  seen.add({3.5f, 0.5f, 0.0f}, 0);
  const TriangleMesh out = seen.extract();
  bool below_diagonal_near_first = false;
  for (size_t t = 0; t < out.triangles.size(); ++t) {
    const Vec3f c = centroid(out, t);
    if (c.y() < c.x() && (c - Vec3f(2.0f, 2.1f, 0.0f)).norm() < 0.3f) below_diagonal_near_first = true;
  }
  EXPECT_TRUE(below_diagonal_near_first);
}

TEST(ObservedSurface, DenseReturnsKeepTheWholeTriangleAndBadInputIsRefused) {
  const TriangleMesh mesh = square();
  ObservedSurface seen(mesh, 0.2f, 0.1f);
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(0.0f, 4.0f);
  for (int i = 0; i < 20000; ++i) {
    const Vec3f p(u(rng), u(rng), 0.0f);
    seen.add(p, p.y() < p.x() ? 0 : 1);
  }
  EXPECT_NEAR(seen.extract().surface_area(), 16.0, 1e-3);
  EXPECT_THROW(seen.add({0, 0, 0}, 3), Error);
  EXPECT_THROW(seen.add({0, 0, 0}, -1), Error);
  EXPECT_THROW(ObservedSurface(mesh, 0.0f, 0.1f), Error);
}

}  // namespace
}  // namespace dnmap
