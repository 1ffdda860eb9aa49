#pragma once
// What a neural map is made of: octree geometry, feature mode (the paper's method and its baselines),
// embedding size, bit width and decoder width. Plain struct, validated in one place.
#include <cstdint>
#include <string>
#include <string_view>

namespace dnmap {

enum class FeatureMode : uint8_t {
  kDnmap = 0,               // Eq. 6 + 9-13: decomposed discrete codes at every level + continuous at level 0
  kDnmapDiscrete = 1,       // the same without the continuous embeddings
  kShine = 2,               // SHINE-Mapping: D floats per corner at every level
  kVq = 3,                  // VQ-AD indexing: 2^B logits per corner, softmax over a 2^B x D codebook
  kDecompositionNaive = 4,  // Eq. 8: e = e_b + sum_j b_j de_j (offsets only learn where b_j = 1)
};

// Accepts "dnmap", "dnmap-discrete", "shine", "vq", "decomposition-naive"; throws dnmap::Error otherwise.
FeatureMode parse_feature_mode(std::string_view name);
const char* feature_mode_name(FeatureMode mode);

// How a point's feature is interpolated from its voxel's 8 corners, per axis weight of the far corner at
// fractional position t: trilinear (t, the paper's interp operator) or smoothstep (3t^2 - 2t^3,
// SHINE-Mapping's polynomial interpolation). Smoothstep's weights are flat at every voxel face, and the faces
// of all levels coincide at multiples of the coarsest voxel, so a surface a few centimetres from such a face
// can only be reached through the decoder's curvature: a level plane 3 cm above z = 0 seen at a grazing angle
// lost 7-9 % of its returns with smoothstep and keeps all but 1.3 % with trilinear (tests/fidelity).
enum class Interpolation : uint8_t { kSmoothstep = 0, kTrilinear = 1 };

// Accepts "trilinear", "smoothstep"; throws dnmap::Error otherwise.
Interpolation parse_interpolation(std::string_view name);
const char* interpolation_name(Interpolation interpolation);

struct ModelConfig {
  float leaf_size = 0.2f;  // finest voxel edge (m)
  int feature_levels = 3;  // 0.8 / 0.4 / 0.2 m with the default leaf
  int feature_dim = 8;     // D
  int bits = 8;            // B (1..16; vq at most 12: its codebook has 2^B rows per level)
  FeatureMode mode = FeatureMode::kDnmap;
  int hidden_dim = 32;    // decoder D -> H -> H -> 1
  float sigma = 0.05f;    // s of Eq. 3 (m); the decoder output is SDF / s
  uint64_t seed = 1;      // initialisation of every parameter
  bool efficient = true;  // Eq. 14 (interpolate codes, compose once) instead of composing every corner
  // The baked map (files, tiles) keeps the continuous embeddings at half precision (IEEE binary16, 11
  // significant bits); the trainable map always trains them in float32.
  bool half_continuous = true;
  Interpolation interpolation = Interpolation::kTrilinear;

  // Throws dnmap::Error naming the field and its allowed range.
  void validate() const;

  bool has_codes() const { return mode != FeatureMode::kShine; }
  bool has_continuous() const { return mode == FeatureMode::kDnmap; }
  // Floats per corner row of a level's table: B logits, 2^B logits (vq) or D features (shine).
  int table_width() const;
  // Floats of a level's shared component set: W (D x 2B) + e'_b (D) for dnmap modes, de (D x B) + e_b (D)
  // for the naive decomposition, the codebook (2^B x D) for vq, none for shine.
  int component_size() const;
  // Decoder parameters: A1 (H x D), c1 (H), A2 (H x H), c2 (H), a3 (H), c3 (1), row-major, in this order.
  int decoder_size() const { return hidden_dim * feature_dim + hidden_dim * hidden_dim + 3 * hidden_dim + 1; }
};

// The code a corner starts with, before any training: a hash of the corner (its level and Morton key,
// dnmap/morton.hpp) and the configuration's seed, so that anyone holding the configuration computes it
// (docs/protocol.md, "Initial codes"): the logits of a new corner are initialised with these signs, and
// the map delta codes a corner's code as its change from this one. Modes with composition bits
// (dnmap, dnmap-discrete, decomposition-naive): the low B bits of
//   h = mix(mix(corner_key + 0x9E3779B97F4A7C15 * (level + 1)) XOR seed),
//   mix(x): x += 0x9E3779B97F4A7C15; x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9;
//           x = (x ^ (x >> 27)) * 0x94D049BB133111EB; x ^ (x >> 31)   (splitmix64, all mod 2^64);
// vq and shine: 0.
uint32_t initial_code(const ModelConfig& config, int level, uint64_t corner_key);

}  // namespace dnmap
