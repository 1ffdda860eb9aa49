#include "dnmap/sim/bvh.hpp"

#include <algorithm>
#include <array>
#include <cmath>

namespace dnmap {
namespace {

constexpr int kBins = 16;
constexpr int kMaxLeaf = 8;
constexpr int kStackSize = 64;
// Below this level only median splits are made, so the depth (and the traversal stack) stays under
// kSahLevels + log2(triangles) <= kStackSize for any mesh of up to 2^24 triangles.
constexpr int kSahLevels = 40;
constexpr float kTraversalCost = 1.0f;  // relative to one triangle test

float half_area(const Aabb& b) {
  if (b.empty()) return 0.0f;
  const Vec3f d = b.max - b.min;
  return d.x() * d.y() + d.y() * d.z() + d.z() * d.x();
}

void merge(Aabb& into, const Aabb& other) {
  into.min = into.min.cwiseMin(other.min);
  into.max = into.max.cwiseMax(other.max);
}

// Per-ray constants of the watertight test (Woop, Benthin, Wald 2013): the ray is sheared so that it
// runs along +z, and the edge functions are evaluated in 2D where shared edges give identical values.
struct ShearedRay {
  Vec3f origin;
  int kx, ky, kz;
  float sx, sy, sz;
  Vec3f inv_dir;
  std::array<int, 3> dir_neg;

  explicit ShearedRay(const Ray& r) : origin(r.origin) {
    const Vec3f& d = r.direction;
    d.cwiseAbs().maxCoeff(&kz);
    kx = (kz + 1) % 3;
    ky = (kx + 1) % 3;
    if (d[kz] < 0.0f) std::swap(kx, ky);  // keeps the winding so the sign test stays valid
    sx = d[kx] / d[kz];
    sy = d[ky] / d[kz];
    sz = 1.0f / d[kz];
    for (int i = 0; i < 3; ++i) {
      // A huge finite value instead of infinity keeps 0 * inv finite for rays lying in a slab plane.
      inv_dir[i] = d[i] != 0.0f ? 1.0f / d[i] : std::copysign(1e30f, d[i]);
      dir_neg[i] = inv_dir[i] < 0.0f;
    }
  }
};

// Returns the hit distance in (t_min, t_max), or t_max when the ray misses.
inline float intersect_triangle(const ShearedRay& r, const Vec3f& a, const Vec3f& b, const Vec3f& c,
                                float t_min, float t_max) {
  const Vec3f A = a - r.origin, B = b - r.origin, C = c - r.origin;
  const float ax = A[r.kx] - r.sx * A[r.kz], ay = A[r.ky] - r.sy * A[r.kz];
  const float bx = B[r.kx] - r.sx * B[r.kz], by = B[r.ky] - r.sy * B[r.kz];
  const float cx = C[r.kx] - r.sx * C[r.kz], cy = C[r.ky] - r.sy * C[r.kz];
  float u = cx * by - cy * bx, v = ax * cy - ay * cx, w = bx * ay - by * ax;
  if (u == 0.0f || v == 0.0f || w == 0.0f) {
    // Exactly on an edge in single precision: decide in double so both neighbours agree.
    u = static_cast<float>(double(cx) * double(by) - double(cy) * double(bx));
    v = static_cast<float>(double(ax) * double(cy) - double(ay) * double(cx));
    w = static_cast<float>(double(bx) * double(ay) - double(by) * double(ax));
  }
  if ((u < 0.0f || v < 0.0f || w < 0.0f) && (u > 0.0f || v > 0.0f || w > 0.0f)) return t_max;
  const float det = u + v + w;
  if (det == 0.0f) return t_max;
  const float az = r.sz * A[r.kz], bz = r.sz * B[r.kz], cz = r.sz * C[r.kz];
  const float t = (u * az + v * bz + w * cz) / det;
  return (t > t_min && t < t_max) ? t : t_max;
}

// Slab test; returns the entry distance or infinity when the box is missed within (t_min, t_max).
inline float intersect_box(const ShearedRay& r, const Vec3f& lo, const Vec3f& hi, float t_min, float t_max) {
  float t0 = t_min, t1 = t_max;
  for (int i = 0; i < 3; ++i) {
    const float near = ((r.dir_neg[i] ? hi[i] : lo[i]) - r.origin[i]) * r.inv_dir[i];
    const float far = ((r.dir_neg[i] ? lo[i] : hi[i]) - r.origin[i]) * r.inv_dir[i];
    t0 = near > t0 ? near : t0;
    t1 = far < t1 ? far : t1;
  }
  // The slack of 1 + 2 gamma(3) keeps rounding from culling boxes the ray grazes (Ize 2013).
  return t0 <= t1 * 1.00000024f ? t0 : std::numeric_limits<float>::infinity();
}

}  // namespace

Bvh::Bvh(const TriangleMesh& mesh) {
  const int n_mesh = static_cast<int>(mesh.triangles.size());
  normals_.assign(mesh.triangles.size(), Vec3f::Zero());
  std::vector<int> order;
  std::vector<Aabb> boxes;
  std::vector<Vec3f> centroids;
  order.reserve(mesh.triangles.size());
  const int n_vert = static_cast<int>(mesh.vertices.size());
  for (int i = 0; i < n_mesh; ++i) {
    const Eigen::Vector3i& t = mesh.triangles[i];
    if ((t.array() < 0).any() || (t.array() >= n_vert).any())
      throw Error("Bvh: triangle " + std::to_string(i) + " indexes a vertex outside the mesh's " +
                  std::to_string(n_vert));
    const Vec3f &a = mesh.vertices[t[0]], &b = mesh.vertices[t[1]], &c = mesh.vertices[t[2]];
    if (!a.allFinite() || !b.allFinite() || !c.allFinite())
      throw Error("Bvh: triangle " + std::to_string(i) + " has a non-finite vertex");
    const Vec3f n = (b - a).cross(c - a);
    if (n.squaredNorm() == 0.0f) continue;  // degenerate triangles cannot be hit
    normals_[i] = n.normalized();
    Aabb box;
    box.extend(a);
    box.extend(b);
    box.extend(c);
    merge(bounds_, box);
    tris_.push_back({a, b, c, i});
    boxes.push_back(box);
    centroids.push_back((a + b + c) / 3.0f);
    order.push_back(static_cast<int>(order.size()));
  }
  if (tris_.empty()) return;
  nodes_.reserve(2 * tris_.size());
  build(order, boxes, centroids, 0, static_cast<int>(tris_.size()), 1);
  // Store the triangles in leaf order so a leaf reads one contiguous run.
  std::vector<Tri> sorted(tris_.size());
  for (size_t i = 0; i < order.size(); ++i) sorted[i] = tris_[order[i]];
  tris_ = std::move(sorted);
}

int Bvh::build(std::vector<int>& order, std::vector<Aabb>& boxes, std::vector<Vec3f>& centroids, int begin,
               int end, int level) {
  depth_ = std::max(depth_, level);
  const int index = static_cast<int>(nodes_.size());
  nodes_.push_back({Vec3f::Zero(), Vec3f::Zero(), 0, 0});  // filled in once the children exist
  Aabb box, cbox;
  for (int i = begin; i < end; ++i) {
    merge(box, boxes[order[i]]);
    cbox.extend(centroids[order[i]]);
  }
  const int n = end - begin;
  auto make_leaf = [&] {
    nodes_[index] = {box.min, box.max, begin, n};
    return index;
  };
  if (n <= 2) return make_leaf();

  // Binned SAH over the axis with the cheapest split.
  float best_cost = std::numeric_limits<float>::infinity();
  int best_axis = -1, best_bin = -1;
  const Vec3f extent = cbox.max - cbox.min;
  for (int axis = 0; axis < 3 && level <= kSahLevels; ++axis) {
    if (!(extent[axis] > 0.0f)) continue;
    std::array<Aabb, kBins> bin_box;
    std::array<int, kBins> bin_count{};
    const float scale = kBins / extent[axis];
    for (int i = begin; i < end; ++i) {
      const int b =
          std::min(kBins - 1, static_cast<int>((centroids[order[i]][axis] - cbox.min[axis]) * scale));
      ++bin_count[b];
      merge(bin_box[b], boxes[order[i]]);
    }
    std::array<float, kBins> right_area{};
    std::array<int, kBins> right_count{};
    Aabb acc;
    int cnt = 0;
    for (int b = kBins - 1; b > 0; --b) {
      merge(acc, bin_box[b]);
      cnt += bin_count[b];
      right_area[b] = half_area(acc);
      right_count[b] = cnt;
    }
    acc = Aabb{};
    cnt = 0;
    for (int b = 0; b < kBins - 1; ++b) {
      merge(acc, bin_box[b]);
      cnt += bin_count[b];
      if (cnt == 0 || right_count[b + 1] == 0) continue;
      const float cost = half_area(acc) * cnt + right_area[b + 1] * right_count[b + 1];
      if (cost < best_cost) {
        best_cost = cost;
        best_axis = axis;
        best_bin = b;
      }
    }
  }

  int mid;
  if (best_axis >= 0) {
    const float leaf_cost = half_area(box) * n;
    best_cost = kTraversalCost * half_area(box) + best_cost;
    if (n <= kMaxLeaf && leaf_cost <= best_cost) return make_leaf();
    const float scale = kBins / extent[best_axis];
    auto* split = std::partition(order.data() + begin, order.data() + end, [&](int t) {
      return std::min(kBins - 1, static_cast<int>((centroids[t][best_axis] - cbox.min[best_axis]) * scale)) <=
             best_bin;
    });
    mid = static_cast<int>(split - order.data());
  } else {
    // Too deep for SAH, or all centroids coincide: halve by count along the widest centroid extent.
    if (n <= kMaxLeaf) return make_leaf();
    int axis;
    extent.maxCoeff(&axis);
    mid = begin + n / 2;
    std::nth_element(order.data() + begin, order.data() + mid, order.data() + end,
                     [&](int a, int b) { return centroids[a][axis] < centroids[b][axis]; });
  }
  build(order, boxes, centroids, begin, mid, level + 1);
  const int right = build(order, boxes, centroids, mid, end, level + 1);
  nodes_[index] = {box.min, box.max, right, 0};
  return index;
}

RayHit Bvh::intersect(const Ray& ray, float t_max, float t_min) const {
  RayHit hit;
  if (nodes_.empty()) return hit;
  const ShearedRay r(ray);
  float closest = t_max;
  int best = -1;
  std::array<int, kStackSize> stack;
  int top = 0;
  int node = 0;
  if (intersect_box(r, nodes_[0].lo, nodes_[0].hi, t_min, closest) == std::numeric_limits<float>::infinity())
    return hit;
  while (true) {
    const Node& nd = nodes_[node];
    if (nd.count > 0) {
      for (int i = nd.first, e = nd.first + nd.count; i < e; ++i) {
        const Tri& tri = tris_[i];
        const float t = intersect_triangle(r, tri.a, tri.b, tri.c, t_min, closest);
        if (t < closest) {
          closest = t;
          best = tri.id;
        }
      }
    } else {
      int near = node + 1, far = nd.first;
      const float tn = intersect_box(r, nodes_[near].lo, nodes_[near].hi, t_min, closest);
      const float tf = intersect_box(r, nodes_[far].lo, nodes_[far].hi, t_min, closest);
      const bool hn = tn != std::numeric_limits<float>::infinity();
      const bool hf = tf != std::numeric_limits<float>::infinity();
      if (hn && hf) {
        if (tf < tn) std::swap(near, far);
        stack[top++] = far;  // the build bounds the depth by kStackSize
        node = near;
        continue;
      }
      if (hn) {
        node = near;
        continue;
      }
      if (hf) {
        node = far;
        continue;
      }
    }
    if (top == 0) break;
    node = stack[--top];
  }
  if (best >= 0) {
    hit.t = closest;
    hit.triangle = best;
  }
  return hit;
}

void Bvh::intersect(std::span<const Ray> rays, std::span<RayHit> hits, float t_max, float t_min) const {
  if (hits.size() != rays.size())
    throw Error("Bvh::intersect: " + std::to_string(rays.size()) + " rays but " +
                std::to_string(hits.size()) + " hit slots");
  const long long n = static_cast<long long>(rays.size());
#pragma omp parallel for schedule(dynamic, 256)
  for (long long i = 0; i < n; ++i) hits[i] = intersect(rays[i], t_max, t_min);
}

Vec3f Bvh::normal(int triangle) const {
  if (triangle < 0 || triangle >= static_cast<int>(normals_.size()))
    throw Error("Bvh::normal: triangle " + std::to_string(triangle) + " out of range");
  return normals_[triangle];
}

}  // namespace dnmap
