#pragma once
// The baked map's fast query kernel, for the shapes that ship by default: packed codes of at most 8 bits
// (dnmap, dnmap-discrete, decomposition-naive, vq), D = 8 and a 32-wide decoder. Other shapes (shine, wider
// codes, other D or H) use the generic engine path. Answers equal the generic path to float tolerance.
//
// What it precomputes (immutable, shared by copies of the map):
// - per level, the embedding of every possible code, e(c) = M b(c) + beta (vq: the codebook row), 2^B x 8
//   floats that stay in L1; by linearity sum_k w_k e(c_k) = M (sum_k w_k b_k) + beta (Eq. 14, as sum_k w_k
//   = 1);
// - per level, an open-addressing table from the voxel's packed coordinates straight to its 8 corner codes
//   (one byte each): one cache line per level and point instead of a voxel probe, a corner-row fetch and
//   eight code reads;
// - with continuous embeddings (dnmap), level 0 maps each voxel to a block of its 8 corners' full
//   embeddings e(c_k) + continuous_k (Eq. 6), 256 bytes, so that level costs the same as a code level.
#include <cstdint>
#include <span>
#include <vector>

#include "dnmap/model_config.hpp"
#include "dnmap/types.hpp"

namespace dnmap {
class BakedMap;
}

namespace dnmap::engine {

struct Scratch;  // per-thread chunk buffers (baked_query.cpp)

class BakedQuery {
 public:
  // True when the kernel handles maps of this configuration.
  static bool supports(const ModelConfig& config);
  // Precomputes the tables from the map's public contents; requires supports(map.config()).
  explicit BakedQuery(const BakedMap& map);

  // Metric SDF (sigma * decoder output), its spatial gradient when with_gradient, and the observed flags
  // (the point lies on the closed box of an allocated leaf, FeatureOctree's definition), OpenMP over
  // 64-point chunks.
  void evaluate(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                std::span<uint8_t> observed, bool with_gradient) const;

  struct Slot {
    uint64_t key;      // packed voxel coordinate, kEmptyKey when free
    uint64_t payload;  // corner k's code in byte k, or (block level) the voxel's block index
  };
  struct Level {
    float inv_size = 0.0f;
    bool block = false;       // payload is a block index into rows (8 corners x 8 floats per voxel)
    std::vector<float> rows;  // code level: 2^B x 8 code embeddings; block level: voxels x 64 floats
    std::vector<Slot> slots;  // power-of-two capacity, at most 3/4 full
    int shift = 64;           // slot = (key * golden) >> shift
  };

 private:
  void chunk(Scratch& ws, const Vec3f* points, int n, float* sdf, Vec3f* gradient, uint8_t* observed,
             bool with_gradient) const;
  // Re-locates point s of the chunk in an allocated leaf whose closed box holds it, when its floor leaf is
  // absent; leaves it unobserved otherwise.
  void closed_box_fallback(Scratch& ws, const Vec3f& p, int s) const;
  std::vector<Level> levels_;
  Interpolation interpolation_ = Interpolation::kTrilinear;
  float sigma_ = 1.0f;
  // Decoder, with the transposes the input gradient needs: A1 (32 x 8), c1, A2 (32 x 32), c2, a3, c3,
  // A2^T, A1^T.
  std::vector<float> a1_, c1_, a2_, c2_, a3_, a2t_, a1t_;
  float c3_ = 0.0f;
};

}  // namespace dnmap::engine
