#include "dnmap/sim/observed_surface.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace dnmap {

namespace {
// A cell keeps this many returns: enough to cover it (its size is the radius), bounded memory when a
// sensor dwells on one spot.
constexpr size_t kReturnsPerCell = 8;
}  // namespace

ObservedSurface::ObservedSurface(const TriangleMesh& mesh, float radius, float piece)
    : mesh_(mesh), radius_(radius), piece_(piece), hit_(mesh.triangles.size(), 0) {
  if (!(radius > 0.0f) || !(piece > 0.0f) || !std::isfinite(radius) || !std::isfinite(piece))
    throw Error("ObservedSurface: radius and piece size must be positive metres");
}

size_t ObservedSurface::CellHash::operator()(const CellKey& k) const {
  return (static_cast<size_t>(static_cast<uint32_t>(k.x)) * 73856093u) ^
         (static_cast<size_t>(static_cast<uint32_t>(k.y)) * 19349663u) ^
         (static_cast<size_t>(static_cast<uint32_t>(k.z)) * 83492791u);
}

ObservedSurface::CellKey ObservedSurface::cell_of(const Vec3f& p) const {
  return {static_cast<int32_t>(std::floor(p.x() / radius_)),
          static_cast<int32_t>(std::floor(p.y() / radius_)),
          static_cast<int32_t>(std::floor(p.z() / radius_))};
}

void ObservedSurface::add(const Vec3f& point, int32_t triangle) {
  if (triangle < 0 || static_cast<size_t>(triangle) >= hit_.size())
    throw Error("ObservedSurface::add: triangle " + std::to_string(triangle) + " is not in the mesh");
  hit_[static_cast<size_t>(triangle)] = 1;
  auto& cell = cells_[cell_of(point)];
  if (cell.size() < kReturnsPerCell) cell.push_back(point);
}

size_t ObservedSurface::observed_triangles() const {
  return static_cast<size_t>(std::count(hit_.begin(), hit_.end(), uint8_t{1}));
}

bool ObservedSurface::near_return(const Vec3f& p) const {
  const CellKey c = cell_of(p);
  const float r2 = radius_ * radius_;
  for (int dx = -1; dx <= 1; ++dx)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dz = -1; dz <= 1; ++dz) {
        auto it = cells_.find({c.x + dx, c.y + dy, c.z + dz});
        if (it == cells_.end()) continue;
        for (const Vec3f& q : it->second)
          if ((q - p).squaredNorm() <= r2) return true;
      }
  return false;
}

TriangleMesh ObservedSurface::extract() const {
  TriangleMesh out;
  for (size_t t = 0; t < mesh_.triangles.size(); ++t) {
    if (!hit_[t]) continue;
    const Vec3f a = mesh_.vertices[mesh_.triangles[t][0]], b = mesh_.vertices[mesh_.triangles[t][1]],
                c = mesh_.vertices[mesh_.triangles[t][2]];
    const float edge = std::max({(b - a).norm(), (c - b).norm(), (a - c).norm()});
    const int n = std::max(1, static_cast<int>(std::ceil(edge / piece_)));
    // Barycentric grid: vertex (i, j) = a + (b - a) i / n + (c - a) j / n, i + j <= n; each cell gives an
    // upright piece and, except on the diagonal, an inverted one, all with the parent's orientation.
    // Vertices are shared within the parent and written only when a kept piece uses them.
    std::vector<int> index(static_cast<size_t>(n + 1) * (n + 2) / 2, -1);
    auto vertex = [&](int i, int j) {
      int& v = index[static_cast<size_t>(i) * (2 * n + 3 - i) / 2 + j];
      if (v < 0) {
        v = static_cast<int>(out.vertices.size());
        out.vertices.push_back(a + (b - a) * (static_cast<float>(i) / n) +
                               (c - a) * (static_cast<float>(j) / n));
      }
      return v;
    };
    auto emit = [&](int i0, int j0, int i1, int j1, int i2, int j2) {
      const float third = 1.0f / (3.0f * n);
      const Vec3f centroid = a + (b - a) * (static_cast<float>(i0 + i1 + i2) * third) +
                             (c - a) * (static_cast<float>(j0 + j1 + j2) * third);
      if (near_return(centroid)) out.triangles.emplace_back(vertex(i0, j0), vertex(i1, j1), vertex(i2, j2));
    };
    for (int i = 0; i < n; ++i)
      for (int j = 0; i + j < n; ++j) {
        emit(i, j, i + 1, j, i, j + 1);
        if (i + j + 1 < n) emit(i + 1, j, i + 1, j + 1, i, j + 1);
      }
  }
  return out;
}

}  // namespace dnmap
