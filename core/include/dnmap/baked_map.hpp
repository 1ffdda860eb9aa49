#pragma once
// The baked map: what is stored and shipped after training (paper Sec. 4, "Implementation"). Logits become
// packed B-bit codes, each level's W collapses to the D x B offsets W1 - W0 and the bias e'_b + W0 1 (vq
// keeps its codebook and an argmax index per corner), continuous / shine features stay floats. Corner rows
// are in canonical order (the octree rebuilt from the sorted leaf keys), so a decoded file is identical to
// the map that was encoded.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <span>
#include <vector>

#include "dnmap/feature_octree.hpp"
#include "dnmap/model_config.hpp"
#include "dnmap/sdf_field.hpp"

namespace dnmap {

class NeuralMap;
struct SharedModel;
struct MapDeltaSummary;
struct MapLimits;
namespace engine {
struct Model;
class BakedQuery;
}  // namespace engine

class BakedMap : public SdfField {
 public:
  BakedMap() = default;

  const ModelConfig& config() const { return config_; }
  const FeatureOctree& octree() const { return tree_; }

  void query(std::span<const Vec3f> points, std::span<float> sdf, std::span<uint8_t> observed) const override;
  void query_gradient(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                      std::span<uint8_t> observed) const override;
  // query_gradient() (with_gradient) or query() through the generic engine path, whatever the map's shape.
  // query() uses a dedicated kernel for the default shapes (see has_fast_query); this is its reference.
  void query_reference(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                       std::span<uint8_t> observed, bool with_gradient) const;
  // True when queries run the dedicated kernel (codes of at most 8 bits, D = 8, hidden 32).
  bool has_fast_query() const;
  float leaf_size() const override { return config_.leaf_size; }
  void for_each_leaf(const std::function<void(const Vec3i&)>& visit) const override;

  // The B-bit code of a corner row (bit j = composition indicator b_j; vq: the codebook index).
  uint32_t code(int level, size_t row) const;
  // Per level: packed codes (row r at bits [r B, (r + 1) B), LSB first), offsets (D x B row-major; vq:
  // the 2^B x D codebook), bias (D; empty for vq) and shine features (rows x D).
  std::span<const uint8_t> packed_codes(int level) const { return codes_[level]; }
  std::span<const float> offsets(int level) const { return offsets_[level]; }
  std::span<const float> bias(int level) const { return bias_[level]; }
  std::span<const float> features(int level) const { return features_[level]; }
  std::span<const float> continuous() const { return continuous_; }
  std::span<const float> decoder() const { return decoder_; }

 private:
  friend BakedMap bake(const NeuralMap& map);
  friend BakedMap decode_map(std::span<const uint8_t> bytes, const MapLimits& limits);
  friend BakedMap apply_map_delta(const BakedMap* base, std::span<const uint8_t> body, const SharedModel& shared,
                                  MapDeltaSummary* summary, const MapLimits& limits);  // tile_delta.hpp
  friend BakedMap settle_onto(const BakedMap& published, const BakedMap& next, float tolerance);  // tile_delta.hpp
  friend BakedMap coarsen_rows(const BakedMap* published, const BakedMap& next, int mantissa_bits, float tolerance);  // tile_delta.hpp
  void resize_for_tree();
  // The decoder, offsets and bias, derived from the model as bake() stores them (after resize_for_tree);
  // throws dnmap::Error when the model does not fit the config.
  void take_shared(const SharedModel& shared);
  void build_model(engine::Model& model) const;
  ModelConfig config_;
  FeatureOctree tree_;
  std::vector<std::vector<uint8_t>> codes_;
  std::vector<std::vector<float>> offsets_, bias_, features_;
  std::vector<std::vector<float>> offsets_t_;  // offsets transposed (B x D), derived, for the fast kernels
  void derive();
  // The dedicated kernel's tables, built by the first query (a tile server bakes and encodes maps it never
  // queries): immutable once built, so copies of the map share them.
  struct FastQuery;
  std::shared_ptr<FastQuery> fast_;
  const engine::BakedQuery* fast_query() const;
  std::vector<float> continuous_;
  std::vector<float> decoder_;
};

BakedMap bake(const NeuralMap& map);

// What a map costs, as the paper counts it (Tab. 1-2) and as our file actually takes.
struct StorageBreakdown {
  size_t code_bytes = 0;        // B bits per corner row, per level
  size_t component_bytes = 0;   // component sets: levels x (B + 1) x D floats (vq: 2^B x D codebooks)
  size_t continuous_bytes = 0;  // dnmap's level-0 floats
  size_t feature_bytes = 0;     // shine's floats at every level
  size_t rep_bytes = 0;         // the neural representation: the four above
  size_t octree_bytes = 0;  // 8 bytes per voxel Morton code, all feature levels (the paper's spatial model)
  size_t total_bytes = 0;   // rep_bytes + octree_bytes (the paper's "Total"; the MLP is not counted)
  size_t decoder_bytes = 0;
  size_t own_bytes = 0;  // our .dnm encoding (leaf keys delta + zstd, codes packed, floats raw)
  // own_bytes by part: packed codes, continuous rows (binary16 when half_continuous), shine features,
  // decoder + component sets, and the compressed octree (with the few bytes of header and config).
  size_t own_code_bytes = 0, own_continuous_bytes = 0, own_feature_bytes = 0, own_model_bytes = 0,
         own_octree_bytes = 0;
  size_t voxels = 0, corners = 0;
};
StorageBreakdown storage(const BakedMap& map);

// Hard caps of the map decoders (docs/protocol.md, "Limits"). Within them, a decoder allocates only what
// the input's bytes pay for: a leaf or a corner row is built only when the rows it needs are present, so a
// small, highly compressible input claiming many leaves is refused before anything is allocated for them.
struct MapLimits {
  uint64_t max_leaves;  // finest-level leaves of one map
  uint64_t max_rows;    // corner rows over all levels
};
// A map file (`dnmap map` over a whole sequence).
inline constexpr MapLimits kMapFileLimits{uint64_t{1} << 26, uint64_t{1} << 28};
// One region's tile: well above a region's surface (a 60 m square at 0.2 m is 90 000 leaves a layer).
inline constexpr MapLimits kTileMapLimits{uint64_t{1} << 22, uint64_t{1} << 24};

// The .dnm body also carried by tiles. decode_map throws dnmap::Error on truncated, corrupt or oversized
// input (beyond `limits`, or a leaf count the bytes after it cannot hold) before allocating for it.
std::vector<uint8_t> encode_map(const BakedMap& map);
BakedMap decode_map(std::span<const uint8_t> bytes, const MapLimits& limits = kMapFileLimits);
void save_map(const std::filesystem::path& path, const BakedMap& map);
// Throws dnmap::Error naming the file on a missing, truncated or corrupt file.
BakedMap load_map(const std::filesystem::path& path);

}  // namespace dnmap
