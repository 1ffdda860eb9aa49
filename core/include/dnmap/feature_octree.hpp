#pragma once
// The sparse octree behind every feature volume (paper Sec. 3, "Octree-Based Feature Volume"): per feature
// level, the allocated voxels (Morton keys), their shared corners (one row each) and a voxel -> 8 corner rows
// table. Level 0 is the coarsest (leaf_size * 2^(levels-1)), level levels-1 the finest (leaf_size).
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "dnmap/model_config.hpp"
#include "dnmap/types.hpp"

namespace dnmap {

// Open-addressing hash from a 64-bit key to a 32-bit value (linear probing). Keys must not be ~0.
class FlatHashMap {
 public:
  static constexpr uint32_t kMissing = 0xffffffffu;
  uint32_t find(uint64_t key) const {
    if (slots_.empty()) return kMissing;
    for (size_t i = slot(key);; i = (i + 1) & mask_) {
      if (slots_[i].key == key) return slots_[i].value;
      if (slots_[i].key == kEmpty) return kMissing;
    }
  }
  // Starts loading the key's home slot (to overlap the cache misses of many look-ups).
  void prefetch(uint64_t key) const {
    if (!slots_.empty()) __builtin_prefetch(&slots_[slot(key)]);
  }
  // Inserts key -> value unless present; returns the stored value.
  uint32_t insert(uint64_t key, uint32_t value);
  size_t size() const { return size_; }
  void reserve(size_t n);
  void clear();

 private:
  static constexpr uint64_t kEmpty = ~0ULL;
  struct Slot {
    uint64_t key;
    uint32_t value;
  };
  size_t slot(uint64_t key) const {
    return static_cast<size_t>((key * 0x9E3779B97F4A7C15ULL) >> shift_) & mask_;
  }
  void rehash(size_t capacity);
  std::vector<Slot> slots_;  // key and value side by side: one cache line per probe
  size_t mask_ = 0;
  int shift_ = 64;
  size_t size_ = 0;
};

// Where a point falls at one level: its voxel's 8 corner rows (z fastest: k = 4dx + 2dy + dz), the
// interpolation weights (trilinear or smoothstep, ModelConfig::interpolation) and their spatial gradient
// (per metre).
struct CornerWeights {
  std::array<uint32_t, 8> row;
  std::array<float, 8> w;
  std::array<std::array<float, 3>, 8> dw;
};

class FeatureOctree {
 public:
  FeatureOctree() = default;
  FeatureOctree(float leaf_size, int levels, Interpolation interpolation);

  int levels() const { return static_cast<int>(levels_.size()); }
  float leaf_size() const { return leaf_size_; }
  Interpolation interpolation() const { return interpolation_; }
  float voxel_size(int level) const { return levels_[level].size; }
  // 1 / voxel_size(level) exactly as locate() scales points (a power-of-two multiple of 1 / leaf_size).
  float inv_voxel_size(int level) const { return levels_[level].inv_size; }

  // Allocates, at every level, the voxel holding each point (and its corners). Existing voxels and rows
  // keep their indices; new corner rows are appended. Points outside the Morton range throw dnmap::Error.
  void allocate(std::span<const Vec3f> points);
  // Allocates finest-level voxels by integer coordinate (and their parents at coarser levels).
  void allocate_leaves(std::span<const Vec3i> leaves);
  // Room for `other`'s voxels and corners at every level (the same number of levels), so that allocating
  // the same leaves again (bake, the decoders) never rehashes or regrows.
  void reserve_like(const FeatureOctree& other);
  // Room for `voxels` voxels and `corners` corners at `level` without rehashing or reallocating.
  void reserve(int level, size_t voxels, size_t corners);

  size_t num_voxels(int level) const { return levels_[level].voxel_keys.size(); }
  size_t num_corners(int level) const { return levels_[level].corner_keys.size(); }
  const std::vector<uint64_t>& voxel_keys(int level) const { return levels_[level].voxel_keys; }
  const std::vector<uint64_t>& corner_keys(int level) const { return levels_[level].corner_keys; }
  const std::array<uint32_t, 8>& voxel_corners(int level, size_t voxel) const {
    return levels_[level].voxel_corners[voxel];
  }
  // Index of the voxel with integer coordinate v at `level`, or FlatHashMap::kMissing.
  uint32_t find_voxel(int level, const Vec3i& v) const;
  uint32_t find_corner(int level, const Vec3i& c) const;

  // Observed space is the union of the closed boxes of the allocated leaves: a point on a face, edge or
  // corner of an allocated leaf is observed even where the leaf beyond it is absent, and is interpolated in
  // that leaf (and its ancestors at coarser levels). Faces are matched within kFaceTolerance of a leaf (in
  // units of the leaf edge) so that float rounding of a point meant to lie on a face does not move it out.
  static constexpr float kFaceTolerance = 1.0f / 1024.0f;

  // Fills `out` for point p at `level`; false when p is not observed (see locate_batch). `with_gradient`
  // also fills dw.
  bool locate(int level, const Vec3f& p, CornerWeights& out, bool with_gradient) const;
  // locate() for n points at once, with the hash probes of all points in flight together. An observed point
  // is located in the voxel of `level` that holds its leaf (the leaf floor(p) picks when allocated, else an
  // allocated neighbour whose closed box holds p). A point that is not observed is located by floor(p) at
  // this level: coarse levels then still answer where only the finest one is missing (the reference's
  // behaviour in free space), and found[i] says whether that voxel exists.
  void locate_batch(int level, const Vec3f* points, int n, CornerWeights* out, uint8_t* found,
                    bool with_gradient) const;
  // True when p lies in the closed box of an allocated finest-level voxel.
  bool observed(const Vec3f& p) const;
  // The allocated leaf whose closed box holds p: floor(p)'s leaf when allocated, else the first allocated
  // neighbour (in a fixed order) within kFaceTolerance. False when p is not observed.
  bool observing_leaf(const Vec3f& p, Vec3i& leaf) const;
  // Interpolation weights of p in the voxel of `level` that holds `leaf` (an allocated leaf whose closed box
  // holds p); the fractional position is clamped to the voxel.
  void locate_in_leaf(int level, const Vec3i& leaf, const Vec3f& p, CornerWeights& out,
                      bool with_gradient) const;

  // Integer coordinate of the finest-level voxel holding p (coarser ones are it shifted right).
  Vec3i leaf_of(const Vec3f& p) const;

 private:
  struct Level {
    float size = 0;
    float inv_size = 0;
    FlatHashMap voxels;
    std::vector<uint64_t> voxel_keys;
    std::vector<std::array<uint32_t, 8>> voxel_corners;
    FlatHashMap corners;
    std::vector<uint64_t> corner_keys;
  };
  void add_voxel(Level& level, const Vec3i& v);
  // observing_leaf() once floor(p)'s leaf is known to be absent: false at once unless p is near a face.
  bool neighbour_leaf(const Vec3f& p, Vec3i& leaf) const;
  float leaf_size_ = 0.2f;
  Interpolation interpolation_ = Interpolation::kTrilinear;
  std::vector<Level> levels_;
};

// The leaves across the faces a point lies on: per axis the floor leaf (step 0) and, when the point's
// fractional position t in it is within FeatureOctree::kFaceTolerance of a face, the leaf beyond (-1 or
// +1). Shared by the octree and the baked kernel so that both search the same neighbours in the same order.
struct FaceNeighbours {
  int steps[3][2];
  int count[3];
  bool near_face = false;
};
inline FaceNeighbours face_neighbours(const float t[3]) {
  FaceNeighbours n;
  for (int a = 0; a < 3; ++a) {
    n.steps[a][0] = 0;
    n.count[a] = 1;
    if (t[a] < FeatureOctree::kFaceTolerance)
      n.steps[a][n.count[a]++] = -1;
    else if (t[a] > 1.0f - FeatureOctree::kFaceTolerance)
      n.steps[a][n.count[a]++] = 1;
    n.near_face |= n.count[a] > 1;
  }
  return n;
}

// Weight of the far corner along one axis at fractional position t in [0, 1], and its derivative in t:
// trilinear t (the paper) or smoothstep 3t^2 - 2t^3 (SHINE's polynomial interpolation).
inline float axis_weight(Interpolation interpolation, float t) {
  return interpolation == Interpolation::kTrilinear ? t : t * t * (3.0f - 2.0f * t);
}
inline float axis_weight_derivative(Interpolation interpolation, float t) {
  return interpolation == Interpolation::kTrilinear ? 1.0f : 6.0f * t * (1.0f - t);
}

}  // namespace dnmap
