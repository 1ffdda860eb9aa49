#include "dnmap/mesher.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <string>
#include <unordered_map>
#include <unordered_set>

namespace dnmap {

namespace {

// Corner c of a cell sits at offset (c & 1, c >> 1 & 1, c >> 2 & 1).
// The 6 Kuhn tetrahedra: 0 -> e_a -> e_a + e_b -> 7 for each ordering (a, b, c) of the axes. Along
// every edge of these tetrahedra the coordinates only grow, which gives each edge a unique key.
constexpr std::array<std::array<int, 4>, 6> kTets = {{
    {0, 1, 3, 7},
    {0, 1, 5, 7},
    {0, 2, 3, 7},
    {0, 2, 6, 7},
    {0, 4, 5, 7},
    {0, 4, 6, 7},
}};

struct BlockMesh {
  std::vector<std::uint64_t> keys;  // global edge key of each local vertex
  std::vector<Vec3f> positions;
  std::vector<Vec3i> triangles;  // local vertex indices
};

struct Grid {
  Vec3f origin;
  float res;
  std::array<std::int64_t, 3> n;  // grid points per axis
  std::int64_t index(std::int64_t i, std::int64_t j, std::int64_t k) const {
    return i + n[0] * (j + n[1] * k);
  }
  Vec3f point(std::int64_t i, std::int64_t j, std::int64_t k) const {
    return {origin.x() + res * static_cast<float>(i), origin.y() + res * static_cast<float>(j),
            origin.z() + res * static_cast<float>(k)};
  }
};

BlockMesh mesh_block(const SdfField& field, const Grid& g, const std::array<std::int64_t, 3>& lo,
                     const std::array<std::int64_t, 3>& hi, bool observed_only) {
  // Grid points lo..hi inclusive; cells lo..hi-1.
  const std::int64_t mx = hi[0] - lo[0] + 1, my = hi[1] - lo[1] + 1, mz = hi[2] - lo[2] + 1;
  std::vector<Vec3f> pts(static_cast<std::size_t>(mx * my * mz));
  for (std::int64_t k = 0; k < mz; ++k)
    for (std::int64_t j = 0; j < my; ++j)
      for (std::int64_t i = 0; i < mx; ++i)
        pts[static_cast<std::size_t>(i + mx * (j + my * k))] = g.point(lo[0] + i, lo[1] + j, lo[2] + k);
  std::vector<float> sdf(pts.size());
  std::vector<std::uint8_t> obs(pts.size());
  field.query(pts, sdf, obs);

  BlockMesh out;
  std::unordered_map<std::uint64_t, int> local;
  auto vertex = [&](std::int64_t ci, std::int64_t cj, std::int64_t ck, int a, int b, const float* f,
                    const std::size_t* idx) {
    if (a > b) std::swap(a, b);  // along a Kuhn edge the lower corner is a subset of the upper one
    const std::uint64_t key =
        static_cast<std::uint64_t>(
            g.index(lo[0] + ci + (a & 1), lo[1] + cj + (a >> 1 & 1), lo[2] + ck + (a >> 2 & 1))) *
            8u +
        static_cast<std::uint64_t>(a ^ b);
    auto [it, inserted] = local.try_emplace(key, static_cast<int>(out.keys.size()));
    if (inserted) {
      const Vec3f& pa = pts[idx[a]];
      const Vec3f& pb = pts[idx[b]];
      const float t = f[a] / (f[a] - f[b]);
      out.keys.push_back(key);
      out.positions.push_back(pa + t * (pb - pa));
    }
    return it->second;
  };
  for (std::int64_t ck = 0; ck + 1 < mz; ++ck)
    for (std::int64_t cj = 0; cj + 1 < my; ++cj)
      for (std::int64_t ci = 0; ci + 1 < mx; ++ci) {
        std::size_t idx[8];
        float f[8];
        bool skip = false, any_neg = false, any_pos = false;
        for (int c = 0; c < 8; ++c) {
          idx[c] = static_cast<std::size_t>((ci + (c & 1)) +
                                            mx * ((cj + (c >> 1 & 1)) + my * (ck + (c >> 2 & 1))));
          f[c] = sdf[idx[c]];
          if ((observed_only && !obs[idx[c]]) || !std::isfinite(f[c])) skip = true;
          (f[c] < 0.0f ? any_neg : any_pos) = true;
        }
        if (skip || !any_neg || !any_pos) continue;
        for (const auto& tet : kTets) {
          int neg[4], pos[4], nn = 0, np = 0;
          for (int v : tet) (f[v] < 0.0f ? neg[nn++] : pos[np++]) = v;
          if (nn == 0 || np == 0) continue;
          // Orientation: the normal must point from the negative (inside) to the positive side.
          Vec3f dir = Vec3f::Zero();
          for (int q = 0; q < np; ++q) dir += pts[idx[pos[q]]] / static_cast<float>(np);
          for (int q = 0; q < nn; ++q) dir -= pts[idx[neg[q]]] / static_cast<float>(nn);
          auto emit = [&](int v0, int v1, int v2) {
            const Vec3f n =
                (out.positions[static_cast<std::size_t>(v1)] - out.positions[static_cast<std::size_t>(v0)])
                    .cross(out.positions[static_cast<std::size_t>(v2)] -
                           out.positions[static_cast<std::size_t>(v0)]);
            if (n.dot(dir) < 0.0f) std::swap(v1, v2);
            out.triangles.emplace_back(v0, v1, v2);
          };
          if (nn == 1 || np == 1) {
            const int lone = nn == 1 ? neg[0] : pos[0];
            const int* others = nn == 1 ? pos : neg;
            emit(vertex(ci, cj, ck, lone, others[0], f, idx), vertex(ci, cj, ck, lone, others[1], f, idx),
                 vertex(ci, cj, ck, lone, others[2], f, idx));
          } else {
            // Two inside, two outside: the crossing edges a-c, a-d, b-d, b-c form a quad in this order.
            const int ac = vertex(ci, cj, ck, neg[0], pos[0], f, idx),
                      ad = vertex(ci, cj, ck, neg[0], pos[1], f, idx);
            const int bd = vertex(ci, cj, ck, neg[1], pos[1], f, idx),
                      bc = vertex(ci, cj, ck, neg[1], pos[0], f, idx);
            emit(ac, ad, bd);
            emit(ac, bd, bc);
          }
        }
      }
  return out;
}

int find_root(std::vector<int>& parent, int x) {
  while (parent[static_cast<std::size_t>(x)] != x) {
    parent[static_cast<std::size_t>(x)] =
        parent[static_cast<std::size_t>(parent[static_cast<std::size_t>(x)])];
    x = parent[static_cast<std::size_t>(x)];
  }
  return x;
}

}  // namespace

void MesherConfig::validate() const {
  if (!(resolution > 0.0f && resolution <= 10.0f))
    throw Error("mesh.resolution must be in (0, 10] m (got " + std::to_string(resolution) + ")");
  if (min_component_triangles < 0) throw Error("mesh.min_component_triangles must be >= 0");
  if (block_cells < 1 || block_cells > 512) throw Error("mesh.block_cells must be in [1, 512]");
  if (box && box->empty()) throw Error("mesh box is empty (min > max)");
}

Aabb leaf_bounds(const SdfField& field) {
  Aabb box;
  const float leaf = field.leaf_size();
  field.for_each_leaf([&](const Vec3i& v) {
    box.extend(v.cast<float>() * leaf);
    box.extend((v + Vec3i::Ones()).cast<float>() * leaf);
  });
  return box;
}

TriangleMesh extract_mesh(const SdfField& field, const MesherConfig& config) {
  config.validate();
  const Aabb box = config.box ? *config.box : leaf_bounds(field);
  if (box.empty()) return {};
  Grid g;
  g.res = config.resolution;
  // Align the grid to multiples of the resolution so meshes of overlapping boxes share vertices.
  g.origin = (box.min / g.res).array().floor().matrix() * g.res;
  for (int a = 0; a < 3; ++a)
    g.n[a] = static_cast<std::int64_t>(std::ceil((box.max[a] - g.origin[a]) / g.res)) + 1;
  if (static_cast<double>(g.n[0]) * static_cast<double>(g.n[1]) * static_cast<double>(g.n[2]) > 1e17)
    throw Error("mesh grid is too large: reduce the box or coarsen mesh.resolution");
  const std::int64_t bc = config.block_cells;
  std::array<std::int64_t, 3> nb;
  for (int a = 0; a < 3; ++a) nb[a] = std::max<std::int64_t>(1, (g.n[a] - 2) / bc + 1);

  // Blocks that can hold an observed cell: those overlapping an allocated leaf (or all of them).
  std::vector<std::int64_t> blocks;
  if (config.observed_only) {
    std::unordered_set<std::int64_t> active;
    const float leaf = field.leaf_size();
    field.for_each_leaf([&](const Vec3i& v) {
      std::array<std::int64_t, 3> b0, b1;
      for (int a = 0; a < 3; ++a) {
        const double lo = (static_cast<double>(v[a]) * leaf - g.origin[a]) / g.res;
        const double hi = (static_cast<double>(v[a] + 1) * leaf - g.origin[a]) / g.res;
        const std::int64_t c0 = std::max<std::int64_t>(0, static_cast<std::int64_t>(std::floor(lo)) - 1);
        const std::int64_t c1 = std::min<std::int64_t>(g.n[a] - 2, static_cast<std::int64_t>(std::ceil(hi)));
        if (c1 < c0) return;
        b0[a] = c0 / bc;
        b1[a] = c1 / bc;
      }
      for (std::int64_t k = b0[2]; k <= b1[2]; ++k)
        for (std::int64_t j = b0[1]; j <= b1[1]; ++j)
          for (std::int64_t i = b0[0]; i <= b1[0]; ++i) active.insert(i + nb[0] * (j + nb[1] * k));
    });
    blocks.assign(active.begin(), active.end());
    std::sort(blocks.begin(), blocks.end());
  } else {
    blocks.resize(static_cast<std::size_t>(nb[0] * nb[1] * nb[2]));
    std::iota(blocks.begin(), blocks.end(), 0);
  }

  std::vector<BlockMesh> parts(blocks.size());
#pragma omp parallel for schedule(dynamic, 1)
  for (std::ptrdiff_t b = 0; b < static_cast<std::ptrdiff_t>(blocks.size()); ++b) {
    const std::int64_t id = blocks[static_cast<std::size_t>(b)];
    const std::array<std::int64_t, 3> bi = {id % nb[0], (id / nb[0]) % nb[1], id / (nb[0] * nb[1])};
    std::array<std::int64_t, 3> lo, hi;
    for (int a = 0; a < 3; ++a) {
      lo[a] = bi[a] * bc;
      hi[a] = std::min(lo[a] + bc, g.n[a] - 1);
    }
    if (hi[0] > lo[0] && hi[1] > lo[1] && hi[2] > lo[2])
      parts[static_cast<std::size_t>(b)] = mesh_block(field, g, lo, hi, config.observed_only);
  }

  // Weld: vertices on block faces are produced by both blocks with the same edge key.
  TriangleMesh mesh;
  std::unordered_map<std::uint64_t, int> global;
  for (auto& part : parts) {
    std::vector<int> remap(part.keys.size());
    for (std::size_t v = 0; v < part.keys.size(); ++v) {
      auto [it, inserted] = global.try_emplace(part.keys[v], static_cast<int>(mesh.vertices.size()));
      if (inserted) mesh.vertices.push_back(part.positions[v]);
      remap[v] = it->second;
    }
    for (const Vec3i& t : part.triangles)
      mesh.triangles.emplace_back(remap[static_cast<std::size_t>(t[0])],
                                  remap[static_cast<std::size_t>(t[1])],
                                  remap[static_cast<std::size_t>(t[2])]);
    part = BlockMesh{};  // release as we go
  }
  remove_small_components(mesh, config.min_component_triangles);
  return mesh;
}

void remove_small_components(TriangleMesh& mesh, int min_triangles) {
  if (min_triangles <= 1 || mesh.triangles.empty()) return;
  const int nv = static_cast<int>(mesh.vertices.size());
  std::vector<int> parent(static_cast<std::size_t>(nv));
  std::iota(parent.begin(), parent.end(), 0);
  for (const Vec3i& t : mesh.triangles)
    for (int e = 1; e < 3; ++e) {
      const int a = find_root(parent, t[0]), b = find_root(parent, t[e]);
      if (a != b) parent[static_cast<std::size_t>(std::max(a, b))] = std::min(a, b);
    }
  std::vector<int> count(static_cast<std::size_t>(nv), 0);
  for (const Vec3i& t : mesh.triangles) ++count[static_cast<std::size_t>(find_root(parent, t[0]))];
  std::vector<bool> keep(mesh.triangles.size());
  for (std::size_t t = 0; t < keep.size(); ++t)
    keep[t] = count[static_cast<std::size_t>(find_root(parent, mesh.triangles[t][0]))] >= min_triangles;
  mesh = select_triangles(mesh, keep);
}

TriangleMesh select_triangles(const TriangleMesh& mesh, const std::vector<bool>& keep) {
  std::vector<int> remap(mesh.vertices.size(), -1);
  TriangleMesh out;
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    if (!keep[t]) continue;
    Vec3i nt;
    for (int e = 0; e < 3; ++e) {
      int& r = remap[static_cast<std::size_t>(mesh.triangles[t][e])];
      if (r < 0) {
        r = static_cast<int>(out.vertices.size());
        out.vertices.push_back(mesh.vertices[static_cast<std::size_t>(mesh.triangles[t][e])]);
      }
      nt[e] = r;
    }
    out.triangles.push_back(nt);
  }
  return out;
}

}  // namespace dnmap
