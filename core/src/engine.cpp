#include "engine.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "multiversion.hpp"


namespace dnmap::engine {

DecoderDims decoder_dims(int in, int hidden) {
  DecoderDims d;
  d.in = in;
  d.hidden = hidden;
  d.a1 = 0;
  d.c1 = d.a1 + hidden * in;
  d.a2 = d.c1 + hidden;
  d.c2 = d.a2 + hidden * hidden;
  d.a3 = d.c2 + hidden;
  d.c3 = d.a3 + hidden;
  d.size = d.c3 + 1;
  return d;
}

void init_decoder(std::span<float> params, const DecoderDims& d, std::mt19937_64& rng) {
  auto fill = [&](int offset, int count, int fan_in) {
    std::uniform_real_distribution<float> u(-1.0f / std::sqrt(static_cast<float>(fan_in)),
                                            1.0f / std::sqrt(static_cast<float>(fan_in)));
    for (int i = 0; i < count; ++i) params[offset + i] = u(rng);
  };
  fill(d.a1, d.hidden * d.in, d.in);
  fill(d.c1, d.hidden, d.in);
  fill(d.a2, d.hidden * d.hidden, d.hidden);
  fill(d.c2, d.hidden, d.hidden);
  fill(d.a3, d.hidden, d.hidden);
  fill(d.c3, 1, d.hidden);
}

void Workspace::resize(const Model& model) {
  const int levels = model.tree->levels();
  cw.resize(static_cast<size_t>(levels) * kChunk);
  valid.assign(static_cast<size_t>(levels) * kChunk, 0);
  code_off.clear();
  gamma_off.clear();
  size_t co = 0, go = 0;
  int max_width = model.dim;
  for (const Layer& l : model.layers) {
    code_off.push_back(co);
    gamma_off.push_back(go);
    co += static_cast<size_t>(kChunk) * 8 * code_stride(l);
    go += static_cast<size_t>(kChunk) * l.width;
    max_width = std::max(max_width, l.width);
  }
  codes.assign(co, 0.0f);
  code_ptr.assign(model.layers.size() * kChunk * 8, nullptr);
  gamma.assign(go, 0.0f);
  const size_t D = static_cast<size_t>(model.dim) * kChunk,
               H = static_cast<size_t>(model.dims.hidden) * kChunk;
  z.assign(D, 0.0f);
  gz.assign(D, 0.0f);
  h1.assign(H, 0.0f);
  h2.assign(H, 0.0f);
  u1.assign(H, 0.0f);
  u2.assign(H, 0.0f);
  v1.assign(H, 0.0f);
  v2.assign(H, 0.0f);
  w1.assign(H, 0.0f);
  t2.assign(H, 0.0f);
  y.assign(kChunk, 0.0f);
  grad.assign(3 * kChunk, 0.0f);
  scratch.assign(static_cast<size_t>(max_width) + model.dim, 0.0f);
}

namespace {
// Bits of a byte as 8 floats (LSB first): expands packed codes with plain copies instead of per-bit converts.
struct BitTable {
  float v[256][8];
  constexpr BitTable() : v() {
    for (int c = 0; c < 256; ++c)
      for (int j = 0; j < 8; ++j) v[c][j] = static_cast<float>((c >> j) & 1);
  }
};
constexpr BitTable kBits;

// The B-bit code of a row: one unaligned 64-bit load (B <= 16 bits never straddle more than 3 bytes).
inline uint32_t packed_code(const Layer& layer, uint32_t row) {
  const uint64_t bit0 = static_cast<uint64_t>(row) * layer.bits;
  const size_t byte = bit0 >> 3;
  uint64_t word = 0;
  if (byte + 8 <= layer.packed_size)
    std::memcpy(&word, layer.packed + byte, 8);
  else
    std::memcpy(&word, layer.packed + byte, layer.packed_size - byte);
  return static_cast<uint32_t>(word >> (bit0 & 7)) & ((1u << layer.bits) - 1u);
}
}  // namespace

inline const float* read_code(const Layer& layer, uint32_t row, int dim, float* scratch) {
  const int w = layer.width;
  switch (layer.source) {
    case CodeSource::kFloatRows:
      return layer.table + static_cast<size_t>(row) * w;
    case CodeSource::kLogitBits: {
      const float* v = layer.table + static_cast<size_t>(row) * w;
      for (int j = 0; j < w; ++j) scratch[j] = v[j] > 0.0f ? 1.0f : 0.0f;  // Eq. 12 forward: 1(v > 0)
      return scratch;
    }
    case CodeSource::kLogitSoftmax: {
      const float* v = layer.table + static_cast<size_t>(row) * w;
      float m = v[0];
      for (int j = 1; j < w; ++j) m = std::max(m, v[j]);
      float sum = 0.0f;
      for (int j = 0; j < w; ++j) sum += (scratch[j] = std::exp(v[j] - m));
      const float inv = 1.0f / sum;
      for (int j = 0; j < w; ++j) scratch[j] *= inv;
      return scratch;
    }
    case CodeSource::kPackedBits: {
      // Up to 8 bits the code's float expansion is a row of the table itself: no copy at all. Wider codes
      // are copied a byte at a time (scratch holds the width rounded up to 8 floats, Workspace::resize).
      const uint32_t code = packed_code(layer, row);
      if (w <= 8) return kBits.v[code];
      for (int j = 0; j < w; j += 8)
        std::memcpy(scratch + j, kBits.v[(code >> j) & 0xffu], 8 * sizeof(float));
      return scratch;
    }
    case CodeSource::kCodebookIndex:
      return layer.codebook + static_cast<size_t>(packed_code(layer, row)) * dim;
  }
  return scratch;
}

void locate_chunk(const Model& model, Workspace& ws, bool with_gradient) {
  const int levels = model.tree->levels();
  for (int l = 0; l < levels; ++l) {
    uint8_t* valid = ws.valid.data() + l * kChunk;
    model.tree->locate_batch(l, ws.pts.data(), ws.n, ws.cw.data() + l * kChunk, valid, with_gradient);
    std::fill(valid + ws.n, valid + kChunk, 0);
  }
}

namespace {

// Per-sample layer kernels with compile-time sizes (the defaults D = 8, B = 8) and a generic fallback.
// Mt is M transposed (8 x 8): z += M (sum_k w_k code_k) + beta as 16 vector FMAs.
inline void compose8(const float* const* codes, const float* w, const float* Mt, const float* beta,
                     float* z) {
  V8 cbar = w[0] * load8(codes[0]);
  for (int k = 1; k < 8; ++k) cbar += w[k] * load8(codes[k]);
  V8 acc = beta ? load8(beta) : V8{};
  for (int j = 0; j < 8; ++j) acc += cbar[j] * load8(Mt + 8 * j);
  for (int d = 0; d < 8; ++d) z[d * kChunk] += acc[d];
}

inline void interpolate8(const float* const* codes, const float* w, float* z) {
  V8 acc = w[0] * load8(codes[0]);
  for (int k = 1; k < 8; ++k) acc += w[k] * load8(codes[k]);
  for (int d = 0; d < 8; ++d) z[d * kChunk] += acc[d];
}

// d(output)/dx of one 8-wide layer: gamma . (sum_k code_k grad w_k^T) + (beta . g_z) sum_k grad w_k.
inline void spatial8(const float* const* codes, const CornerWeights& cw, const float* gamma, float bg,
                     float* g3) {
  const V8 gm = load8(gamma);
  V8 G0 = cw.dw[0][0] * load8(codes[0]), G1 = cw.dw[0][1] * load8(codes[0]),
     G2 = cw.dw[0][2] * load8(codes[0]);
  for (int k = 1; k < 8; ++k) {
    const V8 c = load8(codes[k]);
    G0 += cw.dw[k][0] * c;
    G1 += cw.dw[k][1] * c;
    G2 += cw.dw[k][2] * c;
  }
  g3[0] += hsum8(gm * G0);
  g3[1] += hsum8(gm * G1);
  g3[2] += hsum8(gm * G2);
  if (bg != 0.0f)
    for (int k = 0; k < 8; ++k)
      for (int a = 0; a < 3; ++a) g3[a] += bg * cw.dw[k][a];
}

}  // namespace

DNMAP_MULTIVERSION
void features_chunk(const Model& model, Workspace& ws) {
  const int D = model.dim;
  std::fill(ws.z.begin(), ws.z.end(), 0.0f);
  float* scratch = ws.scratch.data();
  float* e = ws.scratch.data() + (ws.scratch.size() - D);
  // Start loading every corner row of the chunk (tables are far larger than the caches).
  for (const Layer& layer : model.layers)
    for (int s = 0; s < ws.n; ++s) {
      if (!ws.valid[layer.level * kChunk + s]) continue;
      const CornerWeights& cw = ws.cw[layer.level * kChunk + s];
      for (int k = 0; k < 8; ++k) {
        if (layer.table)
          __builtin_prefetch(layer.table + static_cast<size_t>(cw.row[k]) * layer.width);
        else if (layer.packed)
          __builtin_prefetch(layer.packed + ((static_cast<size_t>(cw.row[k]) * layer.bits) >> 3));
      }
    }
  for (size_t li = 0; li < model.layers.size(); ++li) {
    const Layer& layer = model.layers[li];
    const int W = layer.width;
    const int stride = code_stride(layer);
    const bool fixed = D == 8 && W == 8 && layer.Mt;
    for (int s = 0; s < ws.n; ++s) {
      if (!ws.valid[layer.level * kChunk + s]) continue;
      const CornerWeights& cw = ws.cw[layer.level * kChunk + s];
      float* decoded = ws.codes.data() + ws.code_off[li] + static_cast<size_t>(s) * 8 * stride;
      const float** codes = ws.code_ptr.data() + (li * kChunk + s) * 8;
      for (int k = 0; k < 8; ++k) codes[k] = read_code(layer, cw.row[k], D, decoded + k * stride);
      float* zs = ws.z.data() + s;
      if (layer.identity) {
        if (D == 8) {
          interpolate8(codes, cw.w.data(), zs);
          continue;
        }
        for (int d = 0; d < D; ++d) {
          float acc = 0.0f;
          for (int k = 0; k < 8; ++k) acc += cw.w[k] * codes[k][d];
          zs[d * kChunk] += acc;
        }
      } else if (model.efficient) {
        // Eq. 14: interpolate the codes first, then compose once: z_l = M interp(code) + beta.
        if (fixed) {
          compose8(codes, cw.w.data(), layer.Mt, layer.beta, zs);
          continue;
        }
        float* cbar = scratch;
        for (int j = 0; j < W; ++j) cbar[j] = 0.0f;
        for (int k = 0; k < 8; ++k)
          for (int j = 0; j < W; ++j) cbar[j] += cw.w[k] * codes[k][j];
        for (int d = 0; d < D; ++d) {
          const float* m = layer.M + static_cast<size_t>(d) * W;
          float acc = layer.beta ? layer.beta[d] : 0.0f;
          for (int j = 0; j < W; ++j) acc += m[j] * cbar[j];
          zs[d * kChunk] += acc;
        }
      } else {
        // Basic path (Fig. 3a): compose every corner's embedding (Eq. 13), then interpolate.
        for (int k = 0; k < 8; ++k) {
          for (int d = 0; d < D; ++d) {
            const float* m = layer.M + static_cast<size_t>(d) * W;
            float acc = layer.beta ? layer.beta[d] : 0.0f;
            for (int j = 0; j < W; ++j) acc += m[j] * codes[k][j];
            e[d] = acc;
          }
          for (int d = 0; d < D; ++d) zs[d * kChunk] += cw.w[k] * e[d];
        }
      }
    }
  }
}

namespace {

DNMAP_MULTIVERSION
void dense_relu(const float* A, const float* c, int out, int in, const float* x, float* y, bool relu) {
  for (int h = 0; h < out; ++h) {
    float acc[kChunk];
    for (int s = 0; s < kChunk; ++s) acc[s] = c[h];
    for (int i = 0; i < in; ++i) {
      const float a = A[h * in + i];
      const float* xi = x + i * kChunk;
      for (int s = 0; s < kChunk; ++s) acc[s] += a * xi[s];
    }
    float* yh = y + h * kChunk;
    if (relu)
      for (int s = 0; s < kChunk; ++s) yh[s] = acc[s] > 0.0f ? acc[s] : 0.0f;
    else
      for (int s = 0; s < kChunk; ++s) yh[s] = acc[s];
  }
}

// y[j][s] = sum_i A[i][j] x[i][s] (A is rows x cols row-major; transposed product), optionally masked.
DNMAP_MULTIVERSION
void dense_transposed(const float* A, int rows, int cols, const float* x, float* y, const float* mask) {
  for (int j = 0; j < cols; ++j) {
    float acc[kChunk];
    for (int s = 0; s < kChunk; ++s) acc[s] = 0.0f;
    for (int i = 0; i < rows; ++i) {
      const float a = A[i * cols + j];
      const float* xi = x + i * kChunk;
      for (int s = 0; s < kChunk; ++s) acc[s] += a * xi[s];
    }
    float* yj = y + j * kChunk;
    if (mask) {
      const float* mj = mask + j * kChunk;
      for (int s = 0; s < kChunk; ++s) yj[s] = mj[s] > 0.0f ? acc[s] : 0.0f;
    } else {
      for (int s = 0; s < kChunk; ++s) yj[s] = acc[s];
    }
  }
}

// y[h][s] = 1(mask[h][s] > 0) sum_i A[h][i] x[i][s].
DNMAP_MULTIVERSION
void dense_masked(const float* A, int out, int in, const float* x, const float* mask, float* y) {
  for (int h = 0; h < out; ++h) {
    float acc[kChunk];
    for (int s = 0; s < kChunk; ++s) acc[s] = 0.0f;
    for (int i = 0; i < in; ++i) {
      const float a = A[h * in + i];
      const float* xi = x + i * kChunk;
      for (int s = 0; s < kChunk; ++s) acc[s] += a * xi[s];
    }
    const float* mh = mask + h * kChunk;
    float* yh = y + h * kChunk;
    for (int s = 0; s < kChunk; ++s) yh[s] = mh[s] > 0.0f ? acc[s] : 0.0f;
  }
}

// sum_s a[s] b[s] over a chunk, in fixed lanes so it vectorises without reassociation.
inline float dot_chunk(const float* a, const float* b, int cols) {
  float lanes[16] = {};
  for (int s = 0; s < cols; s += 16)
    for (int j = 0; j < 16; ++j) lanes[j] += a[s + j] * b[s + j];
  float sum = 0.0f;
  for (int j = 0; j < 16; ++j) sum += lanes[j];
  return sum;
}

// g[i][j] += sum_s (a[i][s] b[j][s] + c[i][s] e[j][s]); the second pair only over [0, cols2).
DNMAP_MULTIVERSION
void outer_accumulate(const float* a, const float* b, const float* c, const float* e, int rows, int cols,
                      int cols2, float* g) {
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) {
      float v = dot_chunk(a + i * kChunk, b + j * kChunk, kChunk);
      if (cols2 > 0) v += dot_chunk(c + i * kChunk, e + j * kChunk, cols2);
      g[i * cols + j] += v;
    }
}

}  // namespace

void mlp_forward(const float* p, const DecoderDims& d, Workspace& ws) {
  dense_relu(p + d.a1, p + d.c1, d.hidden, d.in, ws.z.data(), ws.h1.data(), true);
  dense_relu(p + d.a2, p + d.c2, d.hidden, d.hidden, ws.h1.data(), ws.h2.data(), true);
  dense_relu(p + d.a3, p + d.c3, 1, d.hidden, ws.h2.data(), ws.y.data(), false);
}

void mlp_input_gradient(const float* p, const DecoderDims& d, Workspace& ws) {
  const float* a3 = p + d.a3;
  for (int h = 0; h < d.hidden; ++h) {
    const float* h2 = col(ws.h2, h);
    float* u2 = col(ws.u2, h);
    for (int s = 0; s < kChunk; ++s) u2[s] = h2[s] > 0.0f ? a3[h] : 0.0f;
  }
  dense_transposed(p + d.a2, d.hidden, d.hidden, ws.u2.data(), ws.u1.data(), ws.h1.data());
  dense_transposed(p + d.a1, d.hidden, d.in, ws.u1.data(), ws.gz.data(), nullptr);
}

DNMAP_MULTIVERSION
void spatial_gradient_chunk(const Model& model, Workspace& ws, int cols) {
  const int D = model.dim;
  std::fill(ws.grad.begin(), ws.grad.end(), 0.0f);
  for (size_t li = 0; li < model.layers.size(); ++li) {
    const Layer& layer = model.layers[li];
    const int W = layer.width;
    for (int s = 0; s < cols; ++s) {
      if (!ws.valid[layer.level * kChunk + s]) continue;
      const CornerWeights& cw = ws.cw[layer.level * kChunk + s];
      float* gamma = ws.gamma.data() + ws.gamma_off[li] + static_cast<size_t>(s) * W;
      float bg = 0.0f;
      if (layer.identity) {
        for (int d = 0; d < D; ++d) gamma[d] = ws.gz[d * kChunk + s];
      } else {
        if (W == 8 && D == 8) {
          V8 gm{}, g{};
          for (int d = 0; d < 8; ++d) g[d] = ws.gz[d * kChunk + s];
          for (int d = 0; d < 8; ++d) gm += g[d] * load8(layer.M + 8 * d);
          std::memcpy(gamma, &gm, sizeof(gm));
          if (layer.beta) bg = hsum8(g * load8(layer.beta));
        } else {
          for (int j = 0; j < W; ++j) gamma[j] = 0.0f;
          for (int d = 0; d < D; ++d) {
            const float g = ws.gz[d * kChunk + s];
            const float* m = layer.M + static_cast<size_t>(d) * W;
            for (int j = 0; j < W; ++j) gamma[j] += m[j] * g;
            if (layer.beta) bg += layer.beta[d] * g;
          }
        }
      }
      // d(output)/dx = sum_k (e_k . g_z) grad w_k with e_k . g_z = code_k . gamma + beta . g_z, evaluated as
      // gamma . (sum_k code_k grad w_k^T) so that the inner loops run over the code (vectorisable).
      const float* const* codes = corner_codes(ws, li, s);
      float g3[3] = {0.0f, 0.0f, 0.0f};
      if (W == 8) {
        spatial8(codes, cw, gamma, bg, g3);
        bg = 0.0f;  // included
      } else {
        for (int k = 0; k < 8; ++k) {
          float dk = 0.0f;
          for (int j = 0; j < W; ++j) dk += codes[k][j] * gamma[j];
          for (int a = 0; a < 3; ++a) g3[a] += dk * cw.dw[k][a];
        }
      }
      if (bg != 0.0f)
        for (int k = 0; k < 8; ++k)
          for (int a = 0; a < 3; ++a) g3[a] += bg * cw.dw[k][a];
      ws.grad[s] += g3[0];
      ws.grad[kChunk + s] += g3[1];
      ws.grad[2 * kChunk + s] += g3[2];
    }
  }
}

void mlp_weight_gradient(const float* p, const DecoderDims& d, Workspace& ws, const float* delta,
                         const float* R, int eik_cols, float* g) {
  const int H = d.hidden, D = d.in;
  // SDF-loss path: the backpropagated error at each hidden layer is delta * u (u = d output / d
  // pre-activation).
  float* v1 = ws.v1.data();
  float* v2 = ws.v2.data();
  for (int h = 0; h < H; ++h)
    for (int s = 0; s < kChunk; ++s) {
      v1[h * kChunk + s] = delta[s] * ws.u1[h * kChunk + s];
      v2[h * kChunk + s] = delta[s] * ws.u2[h * kChunk + s];
    }
  float dc3 = 0.0f;
  for (int s = 0; s < kChunk; ++s) dc3 += delta[s];
  g[d.c3] += dc3;
  for (int h = 0; h < H; ++h) {
    g[d.a3 + h] += dot_chunk(delta, col(ws.h2, h), kChunk);
    float s1 = 0.0f, s2 = 0.0f;
    for (int s = 0; s < kChunk; ++s) {
      s1 += v1[h * kChunk + s];
      s2 += v2[h * kChunk + s];
    }
    g[d.c1 + h] += s1;
    g[d.c2 + h] += s2;
  }
  // Eikonal path (second order): gz = A1^T u1 with u1, u2 piecewise constant in z (ReLU), so
  // dE/dA1 = u1 R^T, dE/dA2 = u2 w1^T with w1 = 1(h1>0) A1 R, dE/da3 = 1(h2>0) A2 w1. No bias terms.
  const int ec = eik_cols > 0 ? (eik_cols + 15) / 16 * 16 : 0;
  float* w1 = ws.w1.data();
  if (ec > 0) {
    dense_masked(p + d.a1, H, D, R, ws.h1.data(), w1);
    dense_masked(p + d.a2, H, H, w1, ws.h2.data(), ws.t2.data());
    for (int h = 0; h < H; ++h) {
      float acc = 0.0f;
      for (int s = 0; s < ec; ++s) acc += ws.t2[h * kChunk + s];
      g[d.a3 + h] += acc;
    }
  }
  outer_accumulate(v2, ws.h1.data(), ws.u2.data(), w1, H, H, ec, g + d.a2);
  outer_accumulate(v1, ws.z.data(), ws.u1.data(), R, H, D, ec, g + d.a1);
}

void evaluate(const Model& model, std::span<const Vec3f> points, std::span<float> sdf,
              std::span<Vec3f> gradient, std::span<uint8_t> observed, bool with_gradient) {
  if (sdf.size() < points.size() || observed.size() < points.size() ||
      (with_gradient && gradient.size() < points.size()))
    throw Error("SDF query: output spans are shorter than the point list");
  const auto n = static_cast<long long>(points.size());
  const long long chunks = (n + kChunk - 1) / kChunk;
  const int finest = model.tree->levels() - 1;
#pragma omp parallel if (chunks > 4)
  {
    Workspace ws;
    ws.resize(model);
#pragma omp for schedule(static)
    for (long long c = 0; c < chunks; ++c) {
      const long long first = c * kChunk;
      ws.n = static_cast<int>(std::min<long long>(kChunk, n - first));
      for (int s = 0; s < ws.n; ++s) ws.pts[s] = points[first + s];
      locate_chunk(model, ws, with_gradient);
      features_chunk(model, ws);
      mlp_forward(model.decoder, model.dims, ws);
      if (with_gradient) {
        mlp_input_gradient(model.decoder, model.dims, ws);
        spatial_gradient_chunk(model, ws, ws.n);
      }
      for (int s = 0; s < ws.n; ++s) {
        sdf[first + s] = model.sigma * ws.y[s];
        observed[first + s] = ws.valid[finest * kChunk + s];
        if (with_gradient)
          gradient[first + s] = model.sigma * Vec3f(ws.grad[s], ws.grad[kChunk + s], ws.grad[2 * kChunk + s]);
      }
    }
  }
}

}  // namespace dnmap::engine
