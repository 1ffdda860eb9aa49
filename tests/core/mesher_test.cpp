#include "dnmap/mesher.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <set>

namespace dnmap {
namespace {

// An analytic SDF observed on the leaves within `band` of its surface (inside `keep`, if given).
class AnalyticField : public SdfField {
 public:
  AnalyticField(std::function<float(const Vec3f&)> sdf, const Aabb& box, float band,
                std::function<bool(const Vec3f&)> keep = nullptr)
      : sdf_(std::move(sdf)) {
    const Vec3i lo = (box.min / leaf_).array().floor().cast<int>(),
                hi = (box.max / leaf_).array().floor().cast<int>();
    for (int i = lo.x(); i <= hi.x(); ++i)
      for (int j = lo.y(); j <= hi.y(); ++j)
        for (int k = lo.z(); k <= hi.z(); ++k) {
          const Vec3f c = (Vec3f(i, j, k) + Vec3f::Constant(0.5f)) * leaf_;
          if (std::abs(sdf_(c)) < band && (!keep || keep(c))) leaves_.insert({i, j, k});
        }
  }
  // Observed: on the closed box of an allocated leaf (SdfField's definition).
  void query(std::span<const Vec3f> p, std::span<float> sdf, std::span<uint8_t> observed) const override {
    for (std::size_t i = 0; i < p.size(); ++i) {
      sdf[i] = sdf_(p[i]);
      const Vec3f g = p[i] / leaf_;
      observed[i] = 0;
      for (int c = 0; c < 8 && !observed[i]; ++c) {
        Vec3i v;
        for (int a = 0; a < 3; ++a) v[a] = static_cast<int>(std::floor(g[a] - ((c >> a) & 1 ? 1e-3f : 0.0f)));
        observed[i] = leaves_.count({v.x(), v.y(), v.z()}) ? 1 : 0;
      }
    }
  }
  void query_gradient(std::span<const Vec3f> p, std::span<float> sdf, std::span<Vec3f> g,
                      std::span<uint8_t> observed) const override {
    query(p, sdf, observed);
    for (auto& x : g) x.setZero();  // the mesher never asks for gradients
  }
  float leaf_size() const override { return leaf_; }
  void for_each_leaf(const std::function<void(const Vec3i&)>& visit) const override {
    for (const auto& v : leaves_) visit(Vec3i(v[0], v[1], v[2]));
  }

 private:
  std::function<float(const Vec3f&)> sdf_;
  float leaf_ = 0.2f;
  std::set<std::array<int, 3>> leaves_;
};

Aabb cube(float h) {
  Aabb b;
  b.extend(Vec3f::Constant(-h));
  b.extend(Vec3f::Constant(h));
  return b;
}

const Vec3f kCentre(0.03f, -0.02f, 0.01f);
float sphere(const Vec3f& p) {
  return (p - kCentre).norm() - 1.0f;
}
float box_sdf(const Vec3f& p) {
  const Vec3f q = (p - kCentre).cwiseAbs() - Vec3f(0.8f, 0.6f, 0.5f);
  return q.cwiseMax(0.0f).norm() + std::min(q.maxCoeff(), 0.0f);
}

// Every undirected edge in exactly two triangles, once in each direction (closed, consistently oriented).
bool watertight(const TriangleMesh& m) {
  std::map<std::pair<int, int>, int> directed;
  for (const auto& t : m.triangles)
    for (int e = 0; e < 3; ++e) ++directed[{t[e], t[(e + 1) % 3]}];
  for (const auto& [edge, n] : directed) {
    if (n != 1) return false;
    const auto back = directed.find({edge.second, edge.first});
    if (back == directed.end() || back->second != 1) return false;
  }
  return true;
}

double signed_volume(const TriangleMesh& m) {
  double v = 0.0;
  for (const auto& t : m.triangles)
    v += m.vertices[t[0]].cast<double>().dot(
             m.vertices[t[1]].cast<double>().cross(m.vertices[t[2]].cast<double>())) /
         6.0;
  return v;
}

TEST(Mesher, SphereIsAccurateClosedAndOutward) {
  const AnalyticField field(sphere, cube(1.5f), 0.45f);
  MesherConfig cfg;
  cfg.min_component_triangles = 0;
  const TriangleMesh m = extract_mesh(field, cfg);
  ASSERT_GT(m.triangles.size(), 1000u);
  double worst = 0.0;
  for (const auto& v : m.vertices) worst = std::max(worst, double(std::abs(sphere(v))));
  // Linear interpolation of a sphere of radius 1 on a 10 cm grid errs by ~h^2 / 8R.
  EXPECT_LT(worst, 0.005);
  EXPECT_TRUE(watertight(m));
  const double pi = 3.14159265358979;
  EXPECT_NEAR(m.surface_area(), 4 * pi, 0.02 * 4 * pi);
  EXPECT_NEAR(signed_volume(m), 4.0 / 3.0 * pi, 0.02 * 4.0 / 3.0 * pi);  // positive: normals point outward
  // Euler characteristic of a sphere: V - E + F = 2.
  EXPECT_EQ(static_cast<long>(m.vertices.size()) - static_cast<long>(m.triangles.size()) * 3 / 2 +
                static_cast<long>(m.triangles.size()),
            2);
}

TEST(Mesher, BoxFacesAreExact) {
  const AnalyticField field(box_sdf, cube(1.3f), 0.45f);
  MesherConfig cfg;
  cfg.min_component_triangles = 0;
  const TriangleMesh m = extract_mesh(field, cfg);
  EXPECT_TRUE(watertight(m));
  std::size_t on_face = 0;
  for (const auto& v : m.vertices) {
    const float d = std::abs(box_sdf(v));
    EXPECT_LT(d, 0.05f);  // near edges and corners the cut chamfers by at most a cell
    if (d < 1e-4f) ++on_face;
  }
  // The SDF is linear across faces, so vertices away from edges are exact.
  EXPECT_GT(on_face, m.vertices.size() * 8 / 10);
  // Sampling chamfers the 15.2 m of box edges by at most one cell: each metre of edge loses at most
  // h (2 - sqrt 2) of area and h^2 / 2 of volume.
  const double area = 2 * (1.6 * 1.2 + 1.6 * 1.0 + 1.2 * 1.0), h = 0.1, edges = 15.2;
  EXPECT_LE(m.surface_area(), area + 1e-3);
  EXPECT_GE(m.surface_area(), area - edges * h * (2 - std::sqrt(2.0)));
  EXPECT_LE(signed_volume(m), 1.92 + 1e-3);
  EXPECT_GE(signed_volume(m), 1.92 - edges * h * h / 2);
}

TEST(Mesher, OnlyObservedSpaceIsMeshed) {
  const AnalyticField half(sphere, cube(1.5f), 0.45f, [](const Vec3f& c) { return c.x() > 0.0f; });
  MesherConfig cfg;
  cfg.min_component_triangles = 0;
  const TriangleMesh m = extract_mesh(half, cfg);
  ASSERT_FALSE(m.empty());
  for (const auto& v : m.vertices) EXPECT_GT(v.x(), -1e-4f);
  EXPECT_FALSE(watertight(m));
  EXPECT_NEAR(m.surface_area(), 2 * 3.14159265, 0.15 * 2 * 3.14159265);
  // A box that cuts the field: nothing outside it.
  Aabb box;
  box.extend(Vec3f(0, -2, -2));
  box.extend(Vec3f(2, 0, 2));
  cfg.box = box;
  const TriangleMesh quarter = extract_mesh(half, cfg);
  for (const auto& v : quarter.vertices) EXPECT_TRUE(box.contains(v));
  EXPECT_LT(quarter.triangles.size(), m.triangles.size());
}

TEST(Mesher, BlocksAndThreadsDoNotChangeTheMesh) {
  const AnalyticField field(sphere, cube(1.5f), 0.45f);
  MesherConfig cfg;
  cfg.min_component_triangles = 0;
  cfg.block_cells = 5;  // many block boundaries cross the surface: welding must join them
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  const TriangleMesh a = extract_mesh(field, cfg);
  omp_set_num_threads(std::max(2, threads));
  const TriangleMesh b = extract_mesh(field, cfg);
  omp_set_num_threads(threads);
  cfg.block_cells = 64;
  const TriangleMesh c = extract_mesh(field, cfg);
  EXPECT_TRUE(watertight(a));
  EXPECT_EQ(a.vertices, b.vertices);
  EXPECT_EQ(a.triangles, b.triangles);
  EXPECT_EQ(a.vertices.size(), c.vertices.size());
  EXPECT_EQ(a.triangles.size(), c.triangles.size());
  EXPECT_NEAR(a.surface_area(), c.surface_area(), 1e-6 * c.surface_area());
}

TEST(Mesher, SmallPiecesAreRemoved) {
  auto two = [](const Vec3f& p) {
    return std::min(sphere(p), (p - Vec3f(2.0f, 0, 0)).norm() - 0.12f);  // a tiny second piece
  };
  Aabb box = cube(1.5f);
  box.extend(Vec3f(2.5f, 0.5f, 0.5f));
  const AnalyticField field(two, box, 0.45f);
  MesherConfig cfg;
  cfg.min_component_triangles = 0;
  const TriangleMesh all = extract_mesh(field, cfg);
  cfg.min_component_triangles = 300;
  const TriangleMesh big = extract_mesh(field, cfg);
  EXPECT_GT(all.triangles.size(), big.triangles.size());
  EXPECT_TRUE(watertight(big));
  for (const auto& v : big.vertices) EXPECT_LT(v.x(), 1.5f);
  bool any_small = false;
  for (const auto& v : all.vertices) any_small = any_small || v.x() > 1.5f;
  EXPECT_TRUE(any_small);
}

// A plane z = h (+ slope x) in a single layer of leaves, as a road seen at grazing angles allocates: every
// offset within the leaf, at resolutions that divide the leaf and one that does not (0.07 m: rounded to
// 0.2 / 3), meshes the whole plane, with both triangulations.
TEST(Mesher, PlanesInOneLayerOfLeavesAreMeshedWhole) {
  for (const float tilt : {0.0f, 0.02f})
    for (const float h : {0.03f, 0.07f, 0.1f, 0.13f, 0.15f, 0.17f, 0.199f}) {
      const float slope = h < 0.1f ? tilt : -tilt;  // the tilted plane stays inside the layer over x in [0, 4]
      auto plane = [=](const Vec3f& p) { return (p.z() - h - slope * p.x()) / std::sqrt(1 + slope * slope); };
      Aabb box;
      box.extend(Vec3f(0.0f, 0.0f, 0.0f));
      box.extend(Vec3f(3.99f, 3.99f, 0.19f));
      // Leaves whose centre is within 0.2 m of the plane but only those of the layer z in [0, 0.2) for the
      // level plane; the tilted one (0.08 m of rise over 4 m) stays in that layer too.
      const AnalyticField field(plane, box, 0.3f, [](const Vec3f& c) { return c.z() > 0.0f && c.z() < 0.2f; });
      for (const float res : {0.1f, 0.07f, 0.05f})
        for (const MeshMethod method : {MeshMethod::kMarchingCubes, MeshMethod::kMarchingTetrahedra}) {
          MesherConfig cfg;
          cfg.resolution = res;
          cfg.method = method;
          cfg.min_component_triangles = 0;
          const TriangleMesh m = extract_mesh(field, cfg);
          const double area = 16.0 * std::sqrt(1.0 + slope * slope);
          EXPECT_NEAR(m.surface_area(), area, 1e-3 * area)
              << "h " << h << " slope " << slope << " res " << res << " " << mesh_method_name(method) << ": mesh from "
              << m.bounds().min.transpose() << " to " << m.bounds().max.transpose();
          for (const auto& v : m.vertices) ASSERT_LT(std::abs(plane(v)), 1e-4f);
        }
    }
}

TEST(Mesher, GridSpacingDividesTheLeaf) {
  EXPECT_DOUBLE_EQ(mesh_spacing(0.2f, 0.1f), 0.2f / 2.0);
  EXPECT_DOUBLE_EQ(mesh_spacing(0.2f, 0.07f), 0.2f / 3.0);
  EXPECT_DOUBLE_EQ(mesh_spacing(0.2f, 0.05f), 0.2f / 4.0);
  EXPECT_DOUBLE_EQ(mesh_spacing(0.2f, 0.2f), 0.2f);
  EXPECT_DOUBLE_EQ(mesh_spacing(0.2f, 0.5f), 0.4f);
}

// Marching cubes and tetrahedra are both closed and outward on a sphere; cubes need about half the
// triangles (the reason it is the default).
TEST(Mesher, CubesAndTetrahedraAreBothWatertight) {
  const AnalyticField field(sphere, cube(1.5f), 0.45f);
  MesherConfig cfg;
  cfg.min_component_triangles = 0;
  cfg.method = MeshMethod::kMarchingCubes;
  const TriangleMesh cubes = extract_mesh(field, cfg);
  cfg.method = MeshMethod::kMarchingTetrahedra;
  const TriangleMesh tets = extract_mesh(field, cfg);
  EXPECT_TRUE(watertight(cubes));
  EXPECT_TRUE(watertight(tets));
  const double pi = 3.14159265358979;
  EXPECT_NEAR(signed_volume(cubes), 4.0 / 3.0 * pi, 0.02 * 4.0 / 3.0 * pi);
  EXPECT_NEAR(signed_volume(tets), 4.0 / 3.0 * pi, 0.02 * 4.0 / 3.0 * pi);
  const double ratio = static_cast<double>(tets.triangles.size()) / static_cast<double>(cubes.triangles.size());
  std::printf("sphere at 0.1 m: %zu triangles (cubes), %zu (tetrahedra), ratio %.2f\n", cubes.triangles.size(),
              tets.triangles.size(), ratio);
  EXPECT_GT(ratio, 1.5);
}

// Ambiguous cube cases everywhere: a noisy field whose sign flips between neighbouring grid points. The
// table resolves every shared face the same way from both sides, so no edge is left open.
TEST(Mesher, CubesStayWatertightOnAmbiguousFaces) {
  auto noisy = [](const Vec3f& p) {
    const float r = (p - kCentre).norm() - 1.0f;
    return r + 0.08f * std::sin(37.0f * p.x()) * std::sin(41.0f * p.y()) * std::sin(43.0f * p.z());
  };
  const AnalyticField field(noisy, cube(1.5f), 0.6f);
  MesherConfig cfg;
  cfg.min_component_triangles = 0;
  const TriangleMesh m = extract_mesh(field, cfg);
  ASSERT_GT(m.triangles.size(), 1000u);
  EXPECT_TRUE(watertight(m));
}

TEST(Mesher, EmptyFieldAndBadConfig) {
  const AnalyticField none([](const Vec3f&) { return 1.0f; }, cube(1.0f), 0.1f);
  EXPECT_TRUE(extract_mesh(none).empty());
  MesherConfig cfg;
  cfg.resolution = 0.0f;
  EXPECT_THROW(extract_mesh(none, cfg), Error);
}

}  // namespace
}  // namespace dnmap
