#include "dnmap/feature_octree.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "dnmap/morton.hpp"
#include "multiversion.hpp"

namespace dnmap {

uint32_t FlatHashMap::insert(uint64_t key, uint32_t value) {
  if ((size_ + 1) * 2 > slots_.size()) rehash(slots_.empty() ? 64 : slots_.size() * 2);
  for (size_t i = slot(key);; i = (i + 1) & mask_) {
    if (slots_[i].key == key) return slots_[i].value;
    if (slots_[i].key == kEmpty) {
      slots_[i] = {key, value};
      ++size_;
      return value;
    }
  }
}

void FlatHashMap::reserve(size_t n) {
  size_t capacity = 64;
  while (capacity < 2 * n) capacity *= 2;
  if (capacity > slots_.size()) rehash(capacity);
}

void FlatHashMap::clear() {
  slots_.clear();
  mask_ = 0;
  shift_ = 64;
  size_ = 0;
}

void FlatHashMap::rehash(size_t capacity) {
  std::vector<Slot> old = std::move(slots_);
  slots_.assign(capacity, Slot{kEmpty, 0});
  mask_ = capacity - 1;
  shift_ = 64;
  for (size_t c = capacity; c > 1; c >>= 1) --shift_;
  size_ = 0;
  for (const Slot& s : old)
    if (s.key != kEmpty) insert(s.key, s.value);
}

FeatureOctree::FeatureOctree(float leaf_size, int levels, Interpolation interpolation)
    : leaf_size_(leaf_size), interpolation_(interpolation), levels_(levels) {
  for (int l = 0; l < levels; ++l) {
    // Power-of-two scaling is exact in float, so floor(p * inv_size) at a coarse level equals the finest
    // level's voxel shifted right: allocation and lookup always agree on a point's voxels.
    levels_[l].size = leaf_size * static_cast<float>(1 << (levels - 1 - l));
    levels_[l].inv_size = (1.0f / leaf_size) / static_cast<float>(1 << (levels - 1 - l));
  }
}

Vec3i FeatureOctree::leaf_of(const Vec3f& p) const {
  const float inv = levels_.back().inv_size;
  return {static_cast<int>(std::floor(p.x() * inv)), static_cast<int>(std::floor(p.y() * inv)),
          static_cast<int>(std::floor(p.z() * inv))};
}

void FeatureOctree::add_voxel(Level& level, const Vec3i& v) {
  const uint64_t key = morton_encode(v);
  const auto index = static_cast<uint32_t>(level.voxel_keys.size());
  if (level.voxels.insert(key, index) != index) return;
  level.voxel_keys.push_back(key);
  std::array<uint32_t, 8> rows{};
  for (int k = 0; k < 8; ++k) {
    const Vec3i c(v.x() + ((k >> 2) & 1), v.y() + ((k >> 1) & 1), v.z() + (k & 1));
    const uint64_t ck = morton_encode(c);
    const auto row = static_cast<uint32_t>(level.corner_keys.size());
    rows[k] = level.corners.insert(ck, row);
    if (rows[k] == row) level.corner_keys.push_back(ck);
  }
  level.voxel_corners.push_back(rows);
}

void FeatureOctree::allocate(std::span<const Vec3f> points) {
  // A scan puts dozens of points in each leaf: a point in the previous point's leaf, or in a leaf that is
  // already allocated (and so are its parents), costs one lookup, not one insertion attempt per level.
  const int finest = levels() - 1;
  Vec3i last(std::numeric_limits<int>::min(), 0, 0);
  for (size_t i = 0; i < points.size(); ++i) {
    const Vec3f& p = points[i];
    if (!p.allFinite()) {
      std::ostringstream msg;
      msg << "octree allocate: point " << i << " is not finite";
      throw Error(msg.str());
    }
    if ((p.array().abs() * levels_.back().inv_size >= static_cast<float>(kMortonOffset - 1)).any()) {
      std::ostringstream msg;
      msg << "octree allocate: point " << i << " (" << p.transpose()
          << ") lies outside the mappable range of +-" << static_cast<double>(kMortonOffset - 1) * leaf_size_
          << " m";
      throw Error(msg.str());
    }
    const Vec3i leaf = leaf_of(p);
    if (leaf == last) continue;
    last = leaf;
    if (find_voxel(finest, leaf) != FlatHashMap::kMissing) continue;
    allocate_leaves(std::span<const Vec3i>(&leaf, 1));
  }
}

void FeatureOctree::allocate_leaves(std::span<const Vec3i> leaves) {
  const int finest = levels() - 1;
  for (const Vec3i& leaf : leaves) {
    // Corners reach one past the voxel, so keep one voxel of margin inside the Morton range.
    if (!morton_in_range(leaf) || !morton_in_range(Vec3i(leaf.x() + 1, leaf.y() + 1, leaf.z() + 1)))
      throw Error("octree allocate: leaf voxel outside the Morton range");
    for (int l = 0; l < levels(); ++l) {
      const int shift = finest - l;
      // Arithmetic shift floors negative coordinates, matching voxel_of at the coarser size.
      add_voxel(levels_[l], Vec3i(leaf.x() >> shift, leaf.y() >> shift, leaf.z() >> shift));
    }
  }
}

void FeatureOctree::reserve_like(const FeatureOctree& other) {
  if (other.levels() != levels()) throw Error("octree reserve: another number of levels");
  for (int l = 0; l < levels(); ++l) reserve(l, other.num_voxels(l), other.num_corners(l));
}

void FeatureOctree::reserve(int l, size_t voxels, size_t corners) {
  Level& level = levels_.at(static_cast<size_t>(l));
  level.voxels.reserve(voxels);
  level.voxel_keys.reserve(voxels);
  level.voxel_corners.reserve(voxels);
  level.corners.reserve(corners);
  level.corner_keys.reserve(corners);
}

uint32_t FeatureOctree::find_voxel(int level, const Vec3i& v) const {
  if (!morton_in_range(v)) return FlatHashMap::kMissing;
  return levels_[level].voxels.find(morton_encode(v));
}

uint32_t FeatureOctree::find_corner(int level, const Vec3i& c) const {
  if (!morton_in_range(c)) return FlatHashMap::kMissing;
  return levels_[level].corners.find(morton_encode(c));
}

namespace {
// Weights of the 8 corners (and their gradient) from the fractional position t in the voxel.
inline void corner_weights(Interpolation interpolation, const float t[3], float inv_size, CornerWeights& out,
                           bool with_gradient) {
  float s1[3], s0[3], d1[3];
  for (int a = 0; a < 3; ++a) {
    s1[a] = axis_weight(interpolation, t[a]);
    s0[a] = 1.0f - s1[a];
    d1[a] = axis_weight_derivative(interpolation, t[a]) * inv_size;
  }
  for (int k = 0; k < 8; ++k) {
    const int bx = (k >> 2) & 1, by = (k >> 1) & 1, bz = k & 1;
    const float wx = bx ? s1[0] : s0[0], wy = by ? s1[1] : s0[1], wz = bz ? s1[2] : s0[2];
    out.w[k] = wx * wy * wz;
    if (with_gradient) {
      const float dx = bx ? d1[0] : -d1[0], dy = by ? d1[1] : -d1[1], dz = bz ? d1[2] : -d1[2];
      out.dw[k] = {dx * wy * wz, wx * dy * wz, wx * wy * dz};
    }
  }
}
}  // namespace

bool FeatureOctree::locate(int level, const Vec3f& p, CornerWeights& out, bool with_gradient) const {
  uint8_t found = 0;
  locate_batch(level, &p, 1, &out, &found, with_gradient);
  return found != 0;
}

DNMAP_MULTIVERSION
void FeatureOctree::locate_batch(int level, const Vec3f* points, int n, CornerWeights* out, uint8_t* found,
                                 bool with_gradient) const {
  const Level& lv = levels_[level];
  constexpr int kMax = 64;
  uint64_t keys[kMax];
  float frac[kMax][3];
  uint32_t voxel[kMax];
  for (int first = 0; first < n; first += kMax) {
    const int m = std::min(kMax, n - first);
    // Stage 1: keys, and start loading every hash slot.
    for (int i = 0; i < m; ++i) {
      const Vec3f& p = points[first + i];
      const float g[3] = {p.x() * lv.inv_size, p.y() * lv.inv_size, p.z() * lv.inv_size};
      const float f[3] = {std::floor(g[0]), std::floor(g[1]), std::floor(g[2])};
      if (!(std::fabs(f[0]) < kMortonOffset && std::fabs(f[1]) < kMortonOffset &&
            std::fabs(f[2]) < kMortonOffset)) {
        keys[i] = ~0ULL;  // outside the Morton range (or not finite): never allocated
        continue;
      }
      for (int a = 0; a < 3; ++a) frac[i][a] = g[a] - f[a];
      keys[i] = morton_encode(Vec3i(static_cast<int>(f[0]), static_cast<int>(f[1]), static_cast<int>(f[2])));
      lv.voxels.prefetch(keys[i]);
    }
    // Stage 2: probe, and start loading each voxel's corner rows.
    for (int i = 0; i < m; ++i) {
      if (i > 0 && keys[i] == keys[i - 1]) {  // queries are often coherent: same voxel as the previous point
        voxel[i] = voxel[i - 1];
        continue;
      }
      voxel[i] = keys[i] == ~0ULL ? FlatHashMap::kMissing : lv.voxels.find(keys[i]);
      if (voxel[i] != FlatHashMap::kMissing) __builtin_prefetch(&lv.voxel_corners[voxel[i]]);
    }
    // Stage 3: rows and interpolation weights. A point whose floor voxel is absent may still lie on the
    // closed box of an allocated leaf (the rare slow path: only points within the tolerance of a face).
    for (int i = 0; i < m; ++i) {
      const Vec3f& p = points[first + i];
      found[first + i] = voxel[i] != FlatHashMap::kMissing;
      if (found[first + i]) {
        out[first + i].row = lv.voxel_corners[voxel[i]];
        corner_weights(interpolation_, frac[i], lv.inv_size, out[first + i], with_gradient);
      } else if (keys[i] != ~0ULL) {
        Vec3i leaf;
        if (neighbour_leaf(p, leaf)) {
          locate_in_leaf(level, leaf, p, out[first + i], with_gradient);
          found[first + i] = 1;
        }
      }
    }
  }
}

bool FeatureOctree::neighbour_leaf(const Vec3f& p, Vec3i& leaf) const {
  const float inv = levels_.back().inv_size;
  const Vec3i base = leaf_of(p);
  float t[3];
  for (int a = 0; a < 3; ++a) t[a] = p[a] * inv - static_cast<float>(base[a]);
  const FaceNeighbours n = face_neighbours(t);
  if (!n.near_face) return false;
  const int finest = levels() - 1;
  for (int i = 0; i < n.count[0]; ++i)
    for (int j = 0; j < n.count[1]; ++j)
      for (int k = 0; k < n.count[2]; ++k) {
        if (i == 0 && j == 0 && k == 0) continue;  // the floor leaf: the caller found it absent
        const Vec3i v = base + Vec3i(n.steps[0][i], n.steps[1][j], n.steps[2][k]);
        if (find_voxel(finest, v) != FlatHashMap::kMissing) {
          leaf = v;
          return true;
        }
      }
  return false;
}

bool FeatureOctree::observing_leaf(const Vec3f& p, Vec3i& leaf) const {
  if (!p.allFinite() ||
      (p.array().abs() * levels_.back().inv_size >= static_cast<float>(kMortonOffset - 1)).any())
    return false;
  leaf = leaf_of(p);
  if (find_voxel(levels() - 1, leaf) != FlatHashMap::kMissing) return true;
  return neighbour_leaf(p, leaf);
}

void FeatureOctree::locate_in_leaf(int level, const Vec3i& leaf, const Vec3f& p, CornerWeights& out,
                                   bool with_gradient) const {
  const Level& lv = levels_[level];
  const int shift = levels() - 1 - level;
  const Vec3i v(leaf.x() >> shift, leaf.y() >> shift, leaf.z() >> shift);
  const uint32_t index = lv.voxels.find(morton_encode(v));
  if (index == FlatHashMap::kMissing) throw Error("octree: an allocated leaf has no ancestor voxel");
  float t[3];
  for (int a = 0; a < 3; ++a) t[a] = std::clamp(p[a] * lv.inv_size - static_cast<float>(v[a]), 0.0f, 1.0f);
  out.row = lv.voxel_corners[index];
  corner_weights(interpolation_, t, lv.inv_size, out, with_gradient);
}

bool FeatureOctree::observed(const Vec3f& p) const {
  Vec3i leaf;
  return observing_leaf(p, leaf);
}

}  // namespace dnmap
