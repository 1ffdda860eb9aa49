#include "dnmap/feature_octree.hpp"

#include <cmath>
#include <sstream>

#include "dnmap/morton.hpp"

namespace dnmap {

uint32_t FlatHashMap::insert(uint64_t key, uint32_t value) {
  if ((size_ + 1) * 2 > keys_.size()) rehash(keys_.empty() ? 64 : keys_.size() * 2);
  for (size_t i = slot(key);; i = (i + 1) & mask_) {
    if (keys_[i] == key) return values_[i];
    if (keys_[i] == kEmpty) {
      keys_[i] = key;
      values_[i] = value;
      ++size_;
      return value;
    }
  }
}

void FlatHashMap::reserve(size_t n) {
  size_t capacity = 64;
  while (capacity < 2 * n) capacity *= 2;
  if (capacity > keys_.size()) rehash(capacity);
}

void FlatHashMap::clear() {
  keys_.clear();
  values_.clear();
  mask_ = 0;
  shift_ = 64;
  size_ = 0;
}

void FlatHashMap::rehash(size_t capacity) {
  std::vector<uint64_t> old_keys = std::move(keys_);
  std::vector<uint32_t> old_values = std::move(values_);
  keys_.assign(capacity, kEmpty);
  values_.assign(capacity, 0);
  mask_ = capacity - 1;
  shift_ = 64;
  for (size_t c = capacity; c > 1; c >>= 1) --shift_;
  size_ = 0;
  for (size_t i = 0; i < old_keys.size(); ++i)
    if (old_keys[i] != kEmpty) insert(old_keys[i], old_values[i]);
}

FeatureOctree::FeatureOctree(float leaf_size, int levels) : leaf_size_(leaf_size), levels_(levels) {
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
    const Vec3i c = v + Vec3i((k >> 2) & 1, (k >> 1) & 1, k & 1);
    const uint64_t ck = morton_encode(c);
    const auto row = static_cast<uint32_t>(level.corner_keys.size());
    rows[k] = level.corners.insert(ck, row);
    if (rows[k] == row) level.corner_keys.push_back(ck);
  }
  level.voxel_corners.push_back(rows);
}

void FeatureOctree::allocate(std::span<const Vec3f> points) {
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
    allocate_leaves(std::span<const Vec3i>(&leaf, 1));
  }
}

void FeatureOctree::allocate_leaves(std::span<const Vec3i> leaves) {
  const int finest = levels() - 1;
  for (const Vec3i& leaf : leaves) {
    // Corners reach one past the voxel, so keep one voxel of margin inside the Morton range.
    if (!morton_in_range(leaf) || !morton_in_range(leaf + Vec3i::Ones()))
      throw Error("octree allocate: leaf voxel outside the Morton range");
    for (int l = 0; l < levels(); ++l) {
      const int shift = finest - l;
      // Arithmetic shift floors negative coordinates, matching voxel_of at the coarser size.
      add_voxel(levels_[l], Vec3i(leaf.x() >> shift, leaf.y() >> shift, leaf.z() >> shift));
    }
  }
}

uint32_t FeatureOctree::find_voxel(int level, const Vec3i& v) const {
  if (!morton_in_range(v)) return FlatHashMap::kMissing;
  return levels_[level].voxels.find(morton_encode(v));
}

uint32_t FeatureOctree::find_corner(int level, const Vec3i& c) const {
  if (!morton_in_range(c)) return FlatHashMap::kMissing;
  return levels_[level].corners.find(morton_encode(c));
}

bool FeatureOctree::locate(int level, const Vec3f& p, CornerWeights& out, bool with_gradient) const {
  const Level& lv = levels_[level];
  const float gx = p.x() * lv.inv_size, gy = p.y() * lv.inv_size, gz = p.z() * lv.inv_size;
  const float fx = std::floor(gx), fy = std::floor(gy), fz = std::floor(gz);
  if (!(std::fabs(fx) < kMortonOffset && std::fabs(fy) < kMortonOffset && std::fabs(fz) < kMortonOffset))
    return false;
  const Vec3i v(static_cast<int>(fx), static_cast<int>(fy), static_cast<int>(fz));
  const uint32_t voxel = lv.voxels.find(morton_encode(v));
  if (voxel == FlatHashMap::kMissing) return false;
  out.row = lv.voxel_corners[voxel];
  const float t[3] = {gx - fx, gy - fy, gz - fz};
  float s1[3], s0[3], d1[3];
  for (int a = 0; a < 3; ++a) {
    s1[a] = smoothstep(t[a]);
    s0[a] = 1.0f - s1[a];
    d1[a] = smoothstep_derivative(t[a]) * lv.inv_size;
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
  return true;
}

bool FeatureOctree::observed(const Vec3f& p) const {
  if (!p.allFinite() ||
      (p.array().abs() * levels_.back().inv_size >= static_cast<float>(kMortonOffset)).any())
    return false;
  return find_voxel(levels() - 1, leaf_of(p)) != FlatHashMap::kMissing;
}

}  // namespace dnmap
