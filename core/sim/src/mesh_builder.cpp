#include "dnmap/sim/mesh_builder.hpp"

#include <cmath>
#include <map>
#include <numbers>

namespace dnmap {

MeshBuilder::MeshBuilder(TriangleMesh& out, float max_edge) : out_(out), max_edge_(max_edge) {
  if (!(max_edge > 0.0f)) throw Error("MeshBuilder: max_edge must be > 0");
}

int MeshBuilder::vertex(const Vec3f& local) {
  out_.vertices.push_back(transform_ * local);
  return static_cast<int>(out_.vertices.size()) - 1;
}

void MeshBuilder::triangle(const Vec3f& a, const Vec3f& b, const Vec3f& c, const Vec3f& outward) {
  const int ia = vertex(a), ib = vertex(b), ic = vertex(c);
  if ((b - a).cross(c - a).dot(outward) >= 0.0f)
    out_.triangles.emplace_back(ia, ib, ic);
  else
    out_.triangles.emplace_back(ia, ic, ib);
}

void MeshBuilder::quad(const Vec3f& a, const Vec3f& b, const Vec3f& c, const Vec3f& d, const Vec3f& outward) {
  const float lu = std::max((b - a).norm(), (c - d).norm()), lv = std::max((d - a).norm(), (c - b).norm());
  if (lu == 0.0f || lv == 0.0f) return;  // a degenerate strip has no area to emit
  const int nu = std::max(1, static_cast<int>(std::ceil(lu / max_edge_)));
  const int nv = std::max(1, static_cast<int>(std::ceil(lv / max_edge_)));
  const bool flip = (b - a).cross(d - a).dot(outward) < 0.0f;
  const int base = static_cast<int>(out_.vertices.size());
  for (int j = 0; j <= nv; ++j) {
    const float v = static_cast<float>(j) / nv;
    for (int i = 0; i <= nu; ++i) {
      const float u = static_cast<float>(i) / nu;
      vertex((1 - u) * (1 - v) * a + u * (1 - v) * b + u * v * c + (1 - u) * v * d);  // bilinear
    }
  }
  for (int j = 0; j < nv; ++j) {
    for (int i = 0; i < nu; ++i) {
      const int p00 = base + j * (nu + 1) + i, p10 = p00 + 1, p01 = p00 + nu + 1, p11 = p01 + 1;
      if (flip) {
        out_.triangles.emplace_back(p00, p11, p10);
        out_.triangles.emplace_back(p00, p01, p11);
      } else {
        out_.triangles.emplace_back(p00, p10, p11);
        out_.triangles.emplace_back(p00, p11, p01);
      }
    }
  }
}

void MeshBuilder::box(const Vec3f& lo, const Vec3f& hi, uint8_t faces) {
  std::array<Vec3f, 8> c;
  for (int i = 0; i < 8; ++i)
    c[i] = Vec3f(i & 1 ? hi.x() : lo.x(), i & 2 ? hi.y() : lo.y(), i & 4 ? hi.z() : lo.z());
  hexahedron(c, faces);
}

void MeshBuilder::hexahedron(const std::array<Vec3f, 8>& c, uint8_t faces) {
  Vec3f centroid = Vec3f::Zero();
  for (const auto& p : c) centroid += p / 8.0f;
  // Each face as four corner indices in order around it, matching the BoxFace bits.
  static constexpr int kQuads[6][4] = {{0, 2, 6, 4}, {1, 3, 7, 5}, {0, 1, 5, 4},
                                       {2, 3, 7, 6}, {0, 1, 3, 2}, {4, 5, 7, 6}};
  for (int f = 0; f < 6; ++f) {
    if (!(faces & (1 << f))) continue;
    const auto& q = kQuads[f];
    const Vec3f mid = (c[q[0]] + c[q[1]] + c[q[2]] + c[q[3]]) / 4.0f;
    quad(c[q[0]], c[q[1]], c[q[2]], c[q[3]], mid - centroid);
  }
}

void MeshBuilder::cylinder(const Vec3f& base, const Vec3f& top, float radius, int sides) {
  const Vec3f axis = top - base;
  if (axis.norm() == 0.0f || radius <= 0.0f || sides < 3) return;
  const Vec3f dir = axis.normalized();
  const Vec3f u = dir.unitOrthogonal(), v = dir.cross(u);
  for (int i = 0; i < sides; ++i) {
    const double a0 = 2.0 * std::numbers::pi * i / sides, a1 = 2.0 * std::numbers::pi * (i + 1) / sides;
    const Vec3f r0 = radius * (static_cast<float>(std::cos(a0)) * u + static_cast<float>(std::sin(a0)) * v);
    const Vec3f r1 = radius * (static_cast<float>(std::cos(a1)) * u + static_cast<float>(std::sin(a1)) * v);
    quad(base + r0, base + r1, top + r1, top + r0, r0 + r1);
    triangle(base, base + r0, base + r1, -dir);
    triangle(top, top + r0, top + r1, dir);
  }
}

void MeshBuilder::cone(const Vec3f& base_center, float radius, float height, int sides) {
  if (radius <= 0.0f || height <= 0.0f || sides < 3) return;
  const Vec3f apex = base_center + Vec3f(0, 0, height);
  for (int i = 0; i < sides; ++i) {
    const double a0 = 2.0 * std::numbers::pi * i / sides, a1 = 2.0 * std::numbers::pi * (i + 1) / sides;
    const Vec3f r0(radius * static_cast<float>(std::cos(a0)), radius * static_cast<float>(std::sin(a0)),
                   0.0f);
    const Vec3f r1(radius * static_cast<float>(std::cos(a1)), radius * static_cast<float>(std::sin(a1)),
                   0.0f);
    const Vec3f side_out = (r0 + r1).normalized() * height + Vec3f(0, 0, radius);
    triangle(base_center + r0, base_center + r1, apex, side_out);
    triangle(base_center, base_center + r0, base_center + r1, Vec3f(0, 0, -1));
  }
}

void MeshBuilder::ellipsoid(const Vec3f& center, const Vec3f& radii, int subdivisions) {
  // Icosahedron on the unit sphere, each face split in four per subdivision and pushed back out.
  const float t = (1.0f + std::sqrt(5.0f)) / 2.0f;
  std::vector<Vec3f> verts = {{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                              {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  for (auto& p : verts) p.normalize();
  std::vector<Eigen::Vector3i> faces = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                        {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                        {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                        {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (int s = 0; s < subdivisions; ++s) {
    std::map<std::pair<int, int>, int> midpoints;
    auto mid = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      auto it = midpoints.find(key);
      if (it != midpoints.end()) return it->second;
      verts.push_back((verts[a] + verts[b]).normalized());
      return midpoints[key] = static_cast<int>(verts.size()) - 1;
    };
    std::vector<Eigen::Vector3i> next;
    for (const auto& f : faces) {
      const int ab = mid(f[0], f[1]), bc = mid(f[1], f[2]), ca = mid(f[2], f[0]);
      next.insert(next.end(), {{f[0], ab, ca}, {f[1], bc, ab}, {f[2], ca, bc}, {ab, bc, ca}});
    }
    faces = std::move(next);
  }
  const int base = static_cast<int>(out_.vertices.size());
  for (const auto& p : verts) vertex(center + p.cwiseProduct(radii));
  // The icosahedron above is wound outward already; scaling by positive radii keeps it so.
  for (const auto& f : faces) out_.triangles.push_back(f + Eigen::Vector3i::Constant(base));
}

}  // namespace dnmap
