#pragma once
// Internal evaluation engine shared by the trainable map, the trainer and the baked map: chunked
// (kChunk points, feature-major buffers) octree look-up, feature composition and the decoder MLP.
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <span>
#include <vector>

#include "dnmap/feature_octree.hpp"
#include "dnmap/model_config.hpp"
#include "dnmap/types.hpp"

namespace dnmap::engine {

constexpr int kChunk = 64;  // points per chunk; buffers are [dim][kChunk] so inner loops run over points

struct DecoderDims {
  int in = 0, hidden = 0;
  int a1 = 0, c1 = 0, a2 = 0, c2 = 0, a3 = 0, c3 = 0, size = 0;  // offsets into the flat parameter vector
};
DecoderDims decoder_dims(int in, int hidden);
// PyTorch nn.Linear default: weights and biases U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
void init_decoder(std::span<float> params, const DecoderDims& dims, std::mt19937_64& rng);

// Where a layer's per-corner code vector comes from.
enum class CodeSource : uint8_t {
  kLogitBits,      // 1(v > 0) of B logits (straight-through in training)
  kLogitSoftmax,   // softmax of 2^B logits (vq in training)
  kFloatRows,      // D floats (shine, continuous)
  kPackedBits,     // B bits packed per row (baked dnmap modes)
  kCodebookIndex,  // B-bit index into a 2^B x D codebook (baked vq): the code is the codebook row
};

// One feature layer: corner codes at an octree level composed into embeddings e_k = M code_k + beta
// (M is D x width; identity layers have e_k = code_k).
struct Layer {
  int level = 0;
  CodeSource source = CodeSource::kFloatRows;
  int width = 0;  // elements of a code vector
  bool identity = true;
  const float* table = nullptr;  // rows x width logits or floats
  const uint8_t* packed = nullptr;
  size_t packed_size = 0;
  int bits = 0;
  const float* codebook = nullptr;  // (1 << bits) x D
  const float* M = nullptr;
  const float* Mt = nullptr;  // M transposed (width x D), optional: enables the fixed-size kernels
  const float* beta = nullptr;
};

// The low-resolution continuous embeddings (Eq. 6): D floats per corner of level 0, added as they are.
inline Layer continuous_layer(int D, const float* table) {
  Layer layer;
  layer.level = 0;
  layer.source = CodeSource::kFloatRows;
  layer.identity = true;
  layer.width = D;
  layer.table = table;
  return layer;
}

// Eight floats as one value: GCC/Clang vector extensions compile to one ymm register in the x86-64-v3
// clones and to two xmm registers in the baseline ones, without intrinsics or non-portable flags.
// They never cross a library boundary, so the vector-ABI note (-Wpsabi) does not apply to the engine's
// translation units (the only includers of this internal header).
#pragma GCC diagnostic ignored "-Wpsabi"
typedef float V8 __attribute__((vector_size(32)));
inline V8 load8(const float* p) {
  V8 v;
  std::memcpy(&v, p, sizeof(v));
  return v;
}
inline void store8(float* p, const V8& v) {
  std::memcpy(p, &v, sizeof(v));
}
inline float hsum8(const V8& v) {
  return ((v[0] + v[1]) + (v[2] + v[3])) + ((v[4] + v[5]) + (v[6] + v[7]));
}

// Row-major rows x cols -> cols x rows.
inline std::vector<float> transposed(const std::vector<float>& m, int rows, int cols) {
  std::vector<float> t(m.size());
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c)
      t[static_cast<size_t>(c) * rows + r] = m[static_cast<size_t>(r) * cols + c];
  return t;
}

struct Model {
  const FeatureOctree* tree = nullptr;
  std::vector<Layer> layers;
  int dim = 0;
  const float* decoder = nullptr;
  DecoderDims dims;
  float sigma = 1.0f;
  bool efficient = true;

  // What every map sets the same way (tree, decoder, scale); the caller then adds its layers.
  void reset(const FeatureOctree& octree, const ModelConfig& config, const float* decoder_params, bool eq14) {
    tree = &octree;
    dim = config.feature_dim;
    decoder = decoder_params;
    dims = decoder_dims(config.feature_dim, config.hidden_dim);
    sigma = config.sigma;
    efficient = eq14;
    layers.clear();
  }
};

struct Workspace {
  int n = 0;
  std::array<Vec3f, kChunk> pts;
  std::vector<CornerWeights> cw;  // [level][kChunk]
  std::vector<uint8_t> valid;     // [level][kChunk]
  std::vector<float> codes;       // per layer [kChunk][8][width] decoded codes, offsets in code_off
  std::vector<size_t> code_off;
  std::vector<const float*> code_ptr;  // [layer][kChunk][8]: each corner's code (into codes or a table)
  std::vector<float> gamma;            // per layer [kChunk][width]: M^T g_z, offsets in gamma_off
  std::vector<size_t> gamma_off;
  std::vector<float> z, h1, h2, y, u1, u2, gz;  // [D|H][kChunk], y [kChunk]
  std::vector<float> v1, v2, w1, t2;            // [H][kChunk] backward temporaries
  std::vector<float> grad;                      // [3][kChunk] spatial gradient of the decoder output
  std::vector<float> scratch;
  void resize(const Model& model);
};

inline float* col(std::vector<float>& v, int row) {
  return v.data() + static_cast<size_t>(row) * kChunk;
}

// Floats reserved per decoded corner code: the width rounded up to whole bytes of bits.
inline int code_stride(const Layer& layer) {
  return (layer.width + 7) / 8 * 8;
}

inline const float* const* corner_codes(const Workspace& ws, size_t layer, int s) {
  return ws.code_ptr.data() + (layer * kChunk + s) * 8;
}

// Octree look-up for ws.pts[0..n) at every level; padding columns are marked invalid.
void locate_chunk(const Model& model, Workspace& ws, bool with_gradient);
// Fills the code cache and z (Eq. 6 sum over layers; Eq. 14 when model.efficient, else per-corner
// composition).
void features_chunk(const Model& model, Workspace& ws);
void mlp_forward(const float* p, const DecoderDims& d, Workspace& ws);
// u2 = 1(h2 > 0) a3, u1 = 1(h1 > 0) A2^T u2, gz = A1^T u1: the gradient of the output w.r.t. z.
void mlp_input_gradient(const float* p, const DecoderDims& d, Workspace& ws);
// grad = d(output)/dx for columns [0, cols) via the interpolation weights' gradient; fills gamma.
void spatial_gradient_chunk(const Model& model, Workspace& ws, int cols);
// Accumulates into g (decoder-sized): the gradient of sum_s delta[s] * y[s] plus the second-order
// Eikonal path sum_s R[:, s] . d(gz)/d(theta) over columns [0, eik_cols). Padding must have delta = R = 0.
void mlp_weight_gradient(const float* p, const DecoderDims& d, Workspace& ws, const float* delta,
                         const float* R, int eik_cols, float* g);

// Metric SDF (sigma * output, positive in free space) of many points, OpenMP over chunks.
void evaluate(const Model& model, std::span<const Vec3f> points, std::span<float> sdf,
              std::span<Vec3f> gradient, std::span<uint8_t> observed, bool with_gradient);

inline float sigmoid(float x) {
  return 1.0f / (1.0f + std::exp(-x));
}

typedef int V8i __attribute__((vector_size(32)));
inline int truncate_to_int(float x) {
  return static_cast<int>(x);
}
inline V8i truncate_to_int(const V8& x) {
  return __builtin_convertvector(x, V8i);
}
inline float to_float(int i) {
  return static_cast<float>(i);
}
inline V8 to_float(const V8i& i) {
  return __builtin_convertvector(i, V8);
}

// exp(x) to about 2 ulp (Cephes polynomial) in branch-free code, for one float or eight (V8) with the same
// operations (so both give the same numbers), for the per-element sigmoids of the optimiser's hot loops
// (std::exp is a libm call and stays scalar).
template <typename F>
inline F exp_vectorizable(F x) {
  x = x < -87.0f ? F{} - 87.0f : (x > 88.0f ? F{} + 88.0f : x);
  const F fx = x * 1.44269504088896341f;
  const auto ni = truncate_to_int(fx + (fx >= 0.0f ? F{} + 0.5f : F{} - 0.5f));  // round to nearest
  const F n = to_float(ni);
  const F r = (x - n * 0.693359375f) + n * 2.12194440e-4f;
  F p = F{} + 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  const F e = p * r * r + r + 1.0f;
  const auto bits = (ni + 127) << 23;
  F scale;
  std::memcpy(&scale, &bits, sizeof(scale));
  return e * scale;
}

}  // namespace dnmap::engine
