#include "dnmap/sim/mesh_builder.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <numbers>

namespace dnmap {
namespace {

// Divergence theorem: positive for a closed mesh wound outward, and equal to its volume.
double signed_volume(const TriangleMesh& m) {
  double v = 0.0;
  for (const auto& t : m.triangles)
    v += m.vertices[t[0]].cast<double>().dot(
        m.vertices[t[1]].cast<double>().cross(m.vertices[t[2]].cast<double>()));
  return v / 6.0;
}

// Closed and consistently wound: every directed edge (by vertex position) has exactly one reverse twin.
bool closed_and_consistent(const TriangleMesh& m) {
  auto key = [&](int i) {
    const Vec3f& p = m.vertices[i];
    return std::array<long, 3>{std::lround(p.x() * 1e5), std::lround(p.y() * 1e5), std::lround(p.z() * 1e5)};
  };
  std::map<std::pair<std::array<long, 3>, std::array<long, 3>>, int> edges;
  for (const auto& t : m.triangles)
    for (int k = 0; k < 3; ++k) ++edges[{key(t[k]), key(t[(k + 1) % 3])}];
  for (const auto& [e, n] : edges) {
    if (n != 1) return false;
    auto twin = edges.find({e.second, e.first});
    if (twin == edges.end() || twin->second != 1) return false;
  }
  return true;
}

TEST(MeshBuilder, BoxIsClosedOutwardWithItsVolume) {
  TriangleMesh m;
  MeshBuilder(m).box({-1, 0, 2}, {2, 0.5f, 4});
  EXPECT_EQ(m.triangles.size(), 12u);
  EXPECT_NEAR(signed_volume(m), 3.0 * 0.5 * 2.0, 1e-5);
  EXPECT_NEAR(m.surface_area(), 2 * (3 * 0.5 + 3 * 2 + 0.5 * 2), 1e-5);
  EXPECT_TRUE(closed_and_consistent(m));
}

TEST(MeshBuilder, SubdividedQuadsBoundEdgesAndKeepArea) {
  TriangleMesh m;
  MeshBuilder mb(m, 0.7f);
  mb.box({0, 0, 0}, {5, 3, 1});
  EXPECT_NEAR(signed_volume(m), 15.0, 1e-4);
  EXPECT_NEAR(m.surface_area(), 2 * (15 + 5 + 3), 1e-3);
  for (const auto& t : m.triangles) {
    for (int k = 0; k < 3; ++k) {
      // Cells are at most 0.7 x 0.7, so no edge (diagonals included) exceeds 0.7 * sqrt(2).
      EXPECT_LE((m.vertices[t[k]] - m.vertices[t[(k + 1) % 3]]).norm(), 0.7f * std::sqrt(2.0f) + 1e-4f);
    }
  }
}

TEST(MeshBuilder, OmittedFacesAreMissing) {
  TriangleMesh m;
  MeshBuilder(m).box({0, 0, 0}, {1, 1, 1}, kAllFaces & ~kFaceMinZ);
  EXPECT_EQ(m.triangles.size(), 10u);
  for (const auto& t : m.triangles) {
    const Vec3f n = (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]);
    EXPECT_GT(n.z(), -0.5f);  // no downward face left
  }
}

TEST(MeshBuilder, CylinderConeEllipsoidVolumes) {
  const int sides = 12;
  const double polygon_area = 0.5 * sides * std::sin(2 * std::numbers::pi / sides);  // unit circumradius
  {
    TriangleMesh m;
    MeshBuilder(m).cylinder({1, 2, 3}, {1, 2, 5}, 0.5f, sides);
    EXPECT_NEAR(signed_volume(m), polygon_area * 0.25 * 2.0, 1e-4);
    EXPECT_TRUE(closed_and_consistent(m));
  }
  {
    TriangleMesh m;  // along a slanted axis
    MeshBuilder(m).cylinder({0, 0, 0}, {1, 1, 1}, 0.2f, sides);
    EXPECT_NEAR(signed_volume(m), polygon_area * 0.04 * std::sqrt(3.0), 1e-4);
  }
  {
    TriangleMesh m;
    MeshBuilder(m).cone({0, 0, 1}, 2.0f, 3.0f, sides);
    EXPECT_NEAR(signed_volume(m), polygon_area * 4.0 * 3.0 / 3.0, 1e-3);
    EXPECT_TRUE(closed_and_consistent(m));
  }
  {
    TriangleMesh m;
    MeshBuilder(m).ellipsoid({0, 0, 0}, {1, 2, 3}, 3);
    EXPECT_EQ(m.triangles.size(), 20u * 64u);
    const double exact = 4.0 / 3.0 * std::numbers::pi * 6.0;
    EXPECT_NEAR(signed_volume(m), exact, 0.02 * exact);  // inscribed polyhedron: slightly smaller
    EXPECT_LT(signed_volume(m), exact);
    EXPECT_TRUE(closed_and_consistent(m));
  }
}

TEST(MeshBuilder, TransformMovesAndKeepsWinding) {
  TriangleMesh m;
  MeshBuilder mb(m);
  Eigen::Isometry3f t = Eigen::Isometry3f::Identity();
  t.translate(Vec3f(10, 0, 0));
  t.rotate(Eigen::AngleAxisf(0.7f, Vec3f::UnitZ()));
  mb.set_transform(t);
  std::array<Vec3f, 8> c;
  for (int i = 0; i < 8; ++i)
    c[i] = Vec3f(i & 1 ? 2.0f : 0.0f, i & 2 ? 1.0f : 0.0f, i & 4 ? (i & 1 ? 0.5f : 1.0f) : 0.0f);
  mb.hexahedron(c);  // a wedge-topped block: 2 x 1 floor, heights 1 and 0.5
  EXPECT_NEAR(signed_volume(m), 2.0 * 1.0 * 0.75, 1e-4);
  bool has_far_corner = false;
  for (const auto& v : m.vertices) {
    const Vec3f local = t.inverse() * v;
    EXPECT_TRUE((local.array() > -1e-4f).all() && (local.array() < Eigen::Array3f(2, 1, 1) + 1e-4f).all());
    has_far_corner |= (v - t * Vec3f(2, 1, 0.5f)).norm() < 1e-5f;
  }
  EXPECT_TRUE(has_far_corner);
  EXPECT_THROW(MeshBuilder(m, 0.0f), Error);
}

}  // namespace
}  // namespace dnmap
