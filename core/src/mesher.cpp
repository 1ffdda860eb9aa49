#include "dnmap/mesher.hpp"

#include <pcl/surface/marching_cubes.h>  // the marching cubes case tables (pcl::edgeTable, pcl::triTable)

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>
#include <unordered_map>
#include <unordered_set>

#include "dnmap/feature_octree.hpp"
#include "dnmap/morton.hpp"

namespace dnmap {

namespace {

// Our corner c of a cell sits at offset (c & 1, c >> 1 & 1, c >> 2 & 1).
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

// The marching cubes tables number corners (0,0,0) (1,0,0) (1,1,0) (0,1,0) (0,0,1) (1,0,1) (1,1,1)
// (0,1,1): kCubeCorner maps theirs to ours; edge e joins their corners kCubeEdge[e].
constexpr std::array<int, 8> kCubeCorner = {0, 1, 3, 2, 4, 5, 7, 6};
constexpr std::array<std::array<int, 2>, 12> kCubeEdge = {{
    {0, 1}, {1, 2}, {2, 3}, {3, 0}, {4, 5}, {5, 6}, {6, 7}, {7, 4}, {0, 4}, {1, 5}, {2, 6}, {3, 7},
}};

struct BlockMesh {
  std::vector<std::uint64_t> keys;  // global edge key of each local vertex
  std::vector<Vec3f> positions;
  std::vector<Vec3i> triangles;  // local vertex indices
};

// Grid point (i, j, k) sits at (origin + (i, j, k)) * spacing: global multiples of the spacing, so the
// leaf faces (multiples of per_leaf points) are grid planes.
struct Grid {
  std::array<std::int64_t, 3> origin;
  double spacing;
  int per_leaf;                   // cells per leaf edge (0 when a cell is coarser than a leaf)
  std::array<std::int64_t, 3> n;  // grid points per axis
  std::int64_t index(std::int64_t i, std::int64_t j, std::int64_t k) const {
    return i + n[0] * (j + n[1] * k);
  }
  Vec3f point(std::int64_t i, std::int64_t j, std::int64_t k) const {
    return Vec3f(static_cast<float>(static_cast<double>(origin[0] + i) * spacing),
                 static_cast<float>(static_cast<double>(origin[1] + j) * spacing),
                 static_cast<float>(static_cast<double>(origin[2] + k) * spacing));
  }
};

std::int64_t floor_div(std::int64_t a, std::int64_t b) {
  return a / b - ((a % b != 0) && ((a < 0) != (b < 0)));
}

// Allocated leaves, for the cell mask (read-only once built, shared by the block threads).
class LeafSet {
 public:
  explicit LeafSet(const SdfField& field) {
    field.for_each_leaf([&](const Vec3i& v) {
      if (morton_in_range(v)) set_.insert(morton_encode(v), 1);
    });
  }
  bool has(std::int64_t x, std::int64_t y, std::int64_t z) const {
    const Vec3i v(static_cast<int>(x), static_cast<int>(y), static_cast<int>(z));
    return morton_in_range(v) && set_.find(morton_encode(v)) != FlatHashMap::kMissing;
  }

 private:
  FlatHashMap set_;
};

class BlockMesher {
 public:
  BlockMesher(const SdfField& field, const Grid& g, const MesherConfig& config, const LeafSet* leaves)
      : field_(field), g_(g), config_(config), leaves_(leaves) {}

  // Cells lo..hi-1 (grid points lo..hi inclusive).
  BlockMesh run(const std::array<std::int64_t, 3>& lo, const std::array<std::int64_t, 3>& hi) {
    lo_ = lo;
    m_ = {hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1};
    if (!select_cells()) return {};
    evaluate_points();
    for (std::int64_t ck = 0; ck + 1 < m_[2]; ++ck)
      for (std::int64_t cj = 0; cj + 1 < m_[1]; ++cj)
        for (std::int64_t ci = 0; ci + 1 < m_[0]; ++ci)
          if (cell_[static_cast<std::size_t>(ci + (m_[0] - 1) * (cj + (m_[1] - 1) * ck))]) cell(ci, cj, ck);
    return std::move(out_);
  }

 private:
  std::size_t local(std::int64_t i, std::int64_t j, std::int64_t k) const {
    return static_cast<std::size_t>(i + m_[0] * (j + m_[1] * k));
  }

  // Marks the cells to mesh and the grid points they need; false when there are none.
  bool select_cells() {
    const std::int64_t cx = m_[0] - 1, cy = m_[1] - 1, cz = m_[2] - 1;
    cell_.assign(static_cast<std::size_t>(cx * cy * cz), 0);
    need_.assign(static_cast<std::size_t>(m_[0] * m_[1] * m_[2]), 0);
    bool any = false;
    for (std::int64_t ck = 0; ck < cz; ++ck)
      for (std::int64_t cj = 0; cj < cy; ++cj)
        for (std::int64_t ci = 0; ci < cx; ++ci) {
          bool keep = true;
          if (leaves_ && g_.per_leaf > 0) {
            const std::int64_t p = g_.per_leaf;
            keep = leaves_->has(floor_div(g_.origin[0] + lo_[0] + ci, p), floor_div(g_.origin[1] + lo_[1] + cj, p),
                                floor_div(g_.origin[2] + lo_[2] + ck, p));
          }
          if (!keep) continue;
          any = true;
          cell_[static_cast<std::size_t>(ci + cx * (cj + cy * ck))] = 1;
          for (int c = 0; c < 8; ++c) need_[local(ci + (c & 1), cj + (c >> 1 & 1), ck + (c >> 2 & 1))] = 1;
        }
    return any;
  }

  // The field at every needed grid point (one batched query); NaN marks a point that is not observed
  // where observation is required (cells coarser than a leaf).
  void evaluate_points() {
    pts_.resize(need_.size());
    std::vector<Vec3f> q;
    std::vector<std::size_t> where;
    for (std::int64_t k = 0; k < m_[2]; ++k)
      for (std::int64_t j = 0; j < m_[1]; ++j)
        for (std::int64_t i = 0; i < m_[0]; ++i) {
          const std::size_t at = local(i, j, k);
          pts_[at] = g_.point(lo_[0] + i, lo_[1] + j, lo_[2] + k);
          if (!need_[at]) continue;
          q.push_back(pts_[at]);
          where.push_back(at);
        }
    std::vector<float> d(q.size());
    std::vector<std::uint8_t> obs(q.size());
    field_.query(q, d, obs);
    sdf_.assign(need_.size(), std::numeric_limits<float>::quiet_NaN());
    const bool need_observed = config_.observed_only && g_.per_leaf == 0;
    for (std::size_t s = 0; s < q.size(); ++s)
      if (!need_observed || obs[s]) sdf_[where[s]] = d[s];
  }

  void cell(std::int64_t ci, std::int64_t cj, std::int64_t ck) {
    std::size_t idx[8];
    float f[8];
    bool any_neg = false, any_pos = false;
    for (int c = 0; c < 8; ++c) {
      idx[c] = local(ci + (c & 1), cj + (c >> 1 & 1), ck + (c >> 2 & 1));
      f[c] = sdf_[idx[c]];
      if (!std::isfinite(f[c])) return;
      (f[c] < 0.0f ? any_neg : any_pos) = true;
    }
    if (!any_neg || !any_pos) return;
    if (config_.method == MeshMethod::kMarchingCubes)
      cubes(ci, cj, ck, idx, f);
    else
      tetrahedra(ci, cj, ck, idx, f);
  }

  // The vertex on the edge from corner a to corner b (our numbering) of cell (ci, cj, ck), shared with
  // every other cell and block that cuts the same edge through its key.
  int vertex(int a, int b, const float* f, const std::size_t* idx, std::uint64_t key) {
    auto [it, inserted] = local_.try_emplace(key, static_cast<int>(out_.keys.size()));
    if (inserted) {
      const Vec3f& pa = pts_[idx[a]];
      const Vec3f& pb = pts_[idx[b]];
      const float t = f[a] / (f[a] - f[b]);
      out_.keys.push_back(key);
      out_.positions.push_back(pa + t * (pb - pa));
    }
    return it->second;
  }
  std::uint64_t corner_index(std::int64_t ci, std::int64_t cj, std::int64_t ck, int c) const {
    return static_cast<std::uint64_t>(
        g_.index(lo_[0] + ci + (c & 1), lo_[1] + cj + (c >> 1 & 1), lo_[2] + ck + (c >> 2 & 1)));
  }

  void cubes(std::int64_t ci, std::int64_t cj, std::int64_t ck, const std::size_t* idx, const float* f) {
    int case_index = 0;
    for (int c = 0; c < 8; ++c)
      if (f[kCubeCorner[c]] < 0.0f) case_index |= 1 << c;
    int edge_vertex[12];
    const unsigned int edges = pcl::edgeTable[case_index];
    for (int e = 0; e < 12; ++e) {
      if (!(edges & (1u << e))) continue;
      int a = kCubeCorner[kCubeEdge[e][0]], b = kCubeCorner[kCubeEdge[e][1]];
      if (a > b) std::swap(a, b);  // a cube edge runs along one axis: key by its lower end and the axis
      const int axis = (a ^ b) == 1 ? 0 : ((a ^ b) == 2 ? 1 : 2);
      edge_vertex[e] = vertex(a, b, f, idx, corner_index(ci, cj, ck, a) * 3u + static_cast<std::uint64_t>(axis));
    }
    const int* tri = pcl::triTable[case_index];
    // The table winds triangles towards the corners below the iso level: reversed, they face outward.
    for (int t = 0; tri[t] >= 0; t += 3)
      out_.triangles.emplace_back(edge_vertex[tri[t]], edge_vertex[tri[t + 2]], edge_vertex[tri[t + 1]]);
  }

  void tetrahedra(std::int64_t ci, std::int64_t cj, std::int64_t ck, const std::size_t* idx, const float* f) {
    auto vtx = [&](int a, int b) {
      if (a > b) std::swap(a, b);  // along a Kuhn edge the lower corner is a subset of the upper one
      return vertex(a, b, f, idx, corner_index(ci, cj, ck, a) * 8u + static_cast<std::uint64_t>(a ^ b));
    };
    for (const auto& tet : kTets) {
      int neg[4], pos[4], nn = 0, np = 0;
      for (int v : tet) (f[v] < 0.0f ? neg[nn++] : pos[np++]) = v;
      if (nn == 0 || np == 0) continue;
      // Orientation: the normal must point from the negative (inside) to the positive side.
      Vec3f dir = Vec3f::Zero();
      for (int q = 0; q < np; ++q) dir += pts_[idx[pos[q]]] / static_cast<float>(np);
      for (int q = 0; q < nn; ++q) dir -= pts_[idx[neg[q]]] / static_cast<float>(nn);
      auto emit = [&](int v0, int v1, int v2) {
        const auto& P = out_.positions;
        const Vec3f n = (P[static_cast<std::size_t>(v1)] - P[static_cast<std::size_t>(v0)])
                            .cross(P[static_cast<std::size_t>(v2)] - P[static_cast<std::size_t>(v0)]);
        if (n.dot(dir) < 0.0f) std::swap(v1, v2);
        out_.triangles.emplace_back(v0, v1, v2);
      };
      if (nn == 1 || np == 1) {
        const int lone = nn == 1 ? neg[0] : pos[0];
        const int* others = nn == 1 ? pos : neg;
        emit(vtx(lone, others[0]), vtx(lone, others[1]), vtx(lone, others[2]));
      } else {
        // Two inside, two outside: the crossing edges a-c, a-d, b-d, b-c form a quad in this order.
        const int ac = vtx(neg[0], pos[0]), ad = vtx(neg[0], pos[1]);
        const int bd = vtx(neg[1], pos[1]), bc = vtx(neg[1], pos[0]);
        emit(ac, ad, bd);
        emit(ac, bd, bc);
      }
    }
  }

  const SdfField& field_;
  const Grid& g_;
  const MesherConfig& config_;
  const LeafSet* leaves_;
  std::array<std::int64_t, 3> lo_{}, m_{};
  std::vector<std::uint8_t> cell_, need_;
  std::vector<Vec3f> pts_;
  std::vector<float> sdf_;
  std::unordered_map<std::uint64_t, int> local_;
  BlockMesh out_;
};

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

const char* mesh_method_name(MeshMethod method) {
  return method == MeshMethod::kMarchingCubes ? "cubes" : "tetrahedra";
}

MeshMethod parse_mesh_method(const std::string& name) {
  if (name == "cubes") return MeshMethod::kMarchingCubes;
  if (name == "tetrahedra") return MeshMethod::kMarchingTetrahedra;
  throw Error("mesh.method must be one of cubes, tetrahedra (got \"" + name + "\")");
}

double mesh_spacing(float leaf, float resolution) {
  const double l = leaf, r = resolution;
  if (r >= l) return l * std::floor(r / l + 1e-6);
  return l / std::ceil(l / r - 1e-6);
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
  const float leaf = field.leaf_size();
  if (!(leaf > 0.0f)) throw Error("mesher: the field reports no leaf size");
  Grid g;
  g.spacing = mesh_spacing(leaf, config.resolution);
  const double ratio = static_cast<double>(leaf) / g.spacing;
  g.per_leaf = ratio > 0.999 ? static_cast<int>(std::lround(ratio)) : 0;
  // The grid points inside the box (1e-4 of a cell of tolerance keeps points on its faces despite the
  // float rounding of leaf bounds).
  for (int a = 0; a < 3; ++a) {
    const double lo = std::ceil(static_cast<double>(box.min[a]) / g.spacing - 1e-4);
    const double hi = std::floor(static_cast<double>(box.max[a]) / g.spacing + 1e-4);
    if (!(std::fabs(lo) < 1e15 && std::fabs(hi) < 1e15)) throw Error("mesh box is too large");
    g.origin[a] = static_cast<std::int64_t>(lo);
    g.n[a] = std::max<std::int64_t>(0, static_cast<std::int64_t>(hi) - g.origin[a] + 1);
    if (g.n[a] < 2) return {};
  }
  if (static_cast<double>(g.n[0]) * static_cast<double>(g.n[1]) * static_cast<double>(g.n[2]) > 1e17)
    throw Error("mesh grid is too large: reduce the box or coarsen mesh.resolution");
  // Blocks hold whole leaves when cells refine them (fewer leaf look-ups at block borders).
  std::int64_t bc = config.block_cells;
  if (g.per_leaf > 1) bc = std::max<std::int64_t>(g.per_leaf, bc / g.per_leaf * g.per_leaf);
  std::array<std::int64_t, 3> nb;
  for (int a = 0; a < 3; ++a) nb[a] = std::max<std::int64_t>(1, (g.n[a] - 2) / bc + 1);

  // Blocks that can hold a meshed cell: those overlapping an allocated leaf (or all of them).
  std::vector<std::int64_t> blocks;
  std::optional<LeafSet> leaves;
  if (config.observed_only) {
    leaves.emplace(field);
    std::unordered_set<std::int64_t> active;
    field.for_each_leaf([&](const Vec3i& v) {
      std::array<std::int64_t, 3> b0, b1;
      for (int a = 0; a < 3; ++a) {
        // Cells touching the leaf's closed box, in grid-local indices.
        const double lo = static_cast<double>(v[a]) * leaf / g.spacing - static_cast<double>(g.origin[a]);
        const double hi = static_cast<double>(v[a] + 1) * leaf / g.spacing - static_cast<double>(g.origin[a]);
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
  const LeafSet* leaf_set = leaves ? &*leaves : nullptr;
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
      parts[static_cast<std::size_t>(b)] = BlockMesher(field, g, config, leaf_set).run(lo, hi);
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
