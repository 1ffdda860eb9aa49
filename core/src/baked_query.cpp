#include "baked_query.hpp"

#include <omp.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <memory>

#include "dnmap/baked_map.hpp"
#include "dnmap/morton.hpp"
#include "engine.hpp"
#include "multiversion.hpp"


namespace dnmap::engine {

namespace {

constexpr int kDim = 8, kHidden = 32, kMaxLevels = 8;
constexpr uint64_t kEmptyKey = ~0ULL;
constexpr uint64_t kGolden = 0x9E3779B97F4A7C15ULL;

// The voxel coordinate offset into [0, 2^21) per axis, side by side (cheaper than a Morton code, and the
// table hashes it anyway).
inline uint64_t pack_key(int x, int y, int z) {
  return static_cast<uint64_t>(x + kMortonOffset) | static_cast<uint64_t>(y + kMortonOffset) << 21 |
         static_cast<uint64_t>(z + kMortonOffset) << 42;
}

// Neighbouring voxels differ in a few low bits of each 21-bit field: mix them (as splitmix64) before the
// multiplicative hash, or the keys of a surface cluster into runs that double the probe length.
inline size_t home_slot(const BakedQuery::Level& level, uint64_t key) {
  key ^= key >> 29;
  key *= 0xbf58476d1ce4e5b9ULL;
  key ^= key >> 32;
  return static_cast<size_t>((key * kGolden) >> level.shift);
}

inline bool probe(const BakedQuery::Level& level, uint64_t key, uint64_t& payload) {
  const size_t mask = level.slots.size() - 1;
  for (size_t i = home_slot(level, key);; i = (i + 1) & mask) {
    const BakedQuery::Slot& slot = level.slots[i];
    if (slot.key == key) {
      payload = slot.payload;
      return true;
    }
    if (slot.key == kEmptyKey) return false;
  }
}

void insert(BakedQuery::Level& level, uint64_t key, uint64_t payload) {
  const size_t mask = level.slots.size() - 1;
  size_t i = home_slot(level, key);
  while (level.slots[i].key != kEmptyKey) i = (i + 1) & mask;
  level.slots[i] = {key, payload};
}

}  // namespace

// Per-thread chunk buffers, feature-major ([row][kChunk]) so that the decoder's inner loops run over points.
struct alignas(64) Scratch {
  uint64_t key[kMaxLevels][kChunk];
  uint64_t payload[kMaxLevels][kChunk];
  float t[kMaxLevels][3][kChunk];  // fractional position in the voxel
  uint8_t valid[kMaxLevels][kChunk];
  float z[kDim * kChunk];
  float G[kChunk][3][kDim];  // sum_k grad w_k e_k^T over levels: d(z)/dx, one 8-vector per axis
  float h1[kHidden * kChunk], h2[kHidden * kChunk], u[kHidden * kChunk], v[kHidden * kChunk];
  float gz[kDim * kChunk];
  float y[kChunk];
};

namespace {

enum class Act { kRelu, kNone, kMask };

// Y[o][s] = act(sum_i W[o][i] X[i][s] + b[o]) over a chunk (W row-major OUT x IN; b may be null). kMask keeps
// the sum where mask[o][s] > 0 (the ReLU derivative of the forward pass) and zeroes it elsewhere. Tiles of
// 4 outputs x 16 points keep 8 accumulators in registers: each weight broadcast feeds two FMAs.
template <int IN, int OUT, Act act>
inline void dense(const float* W, const float* b, const float* X, const float* mask, float* Y) {
  static_assert(OUT % 4 == 0);
  for (int o0 = 0; o0 < OUT; o0 += 4)
    for (int p = 0; p < kChunk; p += 16) {
      V8 acc[4][2];
#pragma GCC unroll 4
      for (int o = 0; o < 4; ++o) {
        const float c = b ? b[o0 + o] : 0.0f;
        acc[o][0] = V8{} + c;
        acc[o][1] = V8{} + c;
      }
      for (int i = 0; i < IN; ++i) {
        const V8 x0 = load8(X + i * kChunk + p), x1 = load8(X + i * kChunk + p + 8);
#pragma GCC unroll 4
        for (int o = 0; o < 4; ++o) {
          const float w = W[(o0 + o) * IN + i];
          acc[o][0] += w * x0;
          acc[o][1] += w * x1;
        }
      }
#pragma GCC unroll 4
      for (int o = 0; o < 4; ++o)
        for (int h = 0; h < 2; ++h) {
          float* out = Y + (o0 + o) * kChunk + p + 8 * h;
          V8 r = acc[o][h];
          if constexpr (act == Act::kRelu) {
            r = r > 0.0f ? r : V8{};
          } else if constexpr (act == Act::kMask) {
            const V8 m = load8(mask + (o0 + o) * kChunk + p + 8 * h);
            r = m > 0.0f ? r : V8{};
          }
          store8(out, r);
        }
    }
}

}  // namespace

bool BakedQuery::supports(const ModelConfig& config) {
  return config.has_codes() && config.bits <= 8 && config.feature_dim == kDim &&
         config.hidden_dim == kHidden && config.feature_levels <= kMaxLevels;
}

BakedQuery::BakedQuery(const BakedMap& map) {
  const ModelConfig& mc = map.config();
  if (!supports(mc)) throw Error("BakedQuery: unsupported map configuration");
  const FeatureOctree& tree = map.octree();
  const int L = mc.feature_levels, B = mc.bits, codes = 1 << B;
  sigma_ = mc.sigma;
  interpolation_ = mc.interpolation;
  levels_.resize(L);
  for (int l = 0; l < L; ++l) {
    // e(c) for every code c: M b(c) + beta (Eq. 11, 14), or the vq codebook row.
    std::vector<float> embed(static_cast<size_t>(codes) * kDim);
    const std::span<const float> off = map.offsets(l), bias = map.bias(l);
    for (int c = 0; c < codes; ++c)
      for (int d = 0; d < kDim; ++d) {
        float e;
        if (mc.mode == FeatureMode::kVq) {
          e = off[static_cast<size_t>(c) * kDim + d];
        } else {
          e = bias[d];
          for (int j = 0; j < B; ++j)
            if ((c >> j) & 1) e += off[static_cast<size_t>(d) * B + j];
        }
        embed[static_cast<size_t>(c) * kDim + d] = e;
      }
    Level& level = levels_[l];
    level.inv_size = tree.inv_voxel_size(l);
    level.block = l == 0 && mc.has_continuous();
    const size_t voxels = tree.num_voxels(l);
    // At most 3/4 full: with linear probing a hit still takes about 2.5 slots, mostly in the home line,
    // and a smaller table keeps more of itself in cache.
    size_t capacity = 64;
    while (capacity * 3 < 4 * voxels) capacity *= 2;
    level.slots.assign(capacity, Slot{kEmptyKey, 0});
    level.shift = 64 - std::countr_zero(capacity);
    if (level.block)
      level.rows.assign(voxels * 8 * kDim, 0.0f);
    else
      level.rows = embed;
    const std::span<const float> cont = map.continuous();
    for (size_t v = 0; v < voxels; ++v) {
      const Vec3i c = morton_decode(tree.voxel_keys(l)[v]);
      const std::array<uint32_t, 8>& rows = tree.voxel_corners(l, v);
      uint64_t payload = v;
      if (level.block) {
        // Eq. 6: the corner's discrete embedding plus its continuous one, summed before interpolation.
        for (int k = 0; k < 8; ++k) {
          const float* e = embed.data() + static_cast<size_t>(map.code(l, rows[k])) * kDim;
          float* out = level.rows.data() + (v * 8 + k) * kDim;
          for (int d = 0; d < kDim; ++d) out[d] = e[d] + cont[static_cast<size_t>(rows[k]) * kDim + d];
        }
      } else {
        payload = 0;
        for (int k = 0; k < 8; ++k) payload |= static_cast<uint64_t>(map.code(l, rows[k])) << (8 * k);
      }
      insert(level, pack_key(c.x(), c.y(), c.z()), payload);
    }
  }
  const DecoderDims d = decoder_dims(kDim, kHidden);
  const std::span<const float> p = map.decoder();
  a1_.assign(p.begin() + d.a1, p.begin() + d.c1);
  c1_.assign(p.begin() + d.c1, p.begin() + d.a2);
  a2_.assign(p.begin() + d.a2, p.begin() + d.c2);
  c2_.assign(p.begin() + d.c2, p.begin() + d.a3);
  a3_.assign(p.begin() + d.a3, p.begin() + d.c3);
  c3_ = p[d.c3];
  a2t_ = transposed(a2_, kHidden, kHidden);
  a1t_ = transposed(a1_, kHidden, kDim);
}

void BakedQuery::closed_box_fallback(Scratch& ws, const Vec3f& p, int s) const {
  const int L = static_cast<int>(levels_.size());
  const float t[3] = {ws.t[L - 1][0][s], ws.t[L - 1][1][s], ws.t[L - 1][2][s]};
  const FaceNeighbours n = face_neighbours(t);
  if (!n.near_face) return;
  const float inv = levels_[L - 1].inv_size;
  const int base[3] = {static_cast<int>(std::floor(p.x() * inv)), static_cast<int>(std::floor(p.y() * inv)),
                       static_cast<int>(std::floor(p.z() * inv))};
  // The same neighbour order as FeatureOctree::neighbour_leaf, so both paths pick the same leaf.
  for (int i = 0; i < n.count[0]; ++i)
    for (int j = 0; j < n.count[1]; ++j)
      for (int k = 0; k < n.count[2]; ++k) {
        if (i == 0 && j == 0 && k == 0) continue;
        const int v[3] = {base[0] + n.steps[0][i], base[1] + n.steps[1][j], base[2] + n.steps[2][k]};
        if (!morton_in_range(Vec3i(v[0], v[1], v[2]))) continue;
        uint64_t payload = 0;
        if (!probe(levels_[L - 1], pack_key(v[0], v[1], v[2]), payload)) continue;
        for (int l = 0; l < L; ++l) {
          // A level whose floor voxel exists keeps it, as in the generic path: where that voxel differs
          // from the leaf's ancestor, p is on their shared face and both give the same interpolation.
          if (ws.valid[l][s]) continue;
          const Level& level = levels_[l];
          const int shift = L - 1 - l;
          const int c[3] = {v[0] >> shift, v[1] >> shift, v[2] >> shift};
          const float g[3] = {p.x() * level.inv_size, p.y() * level.inv_size, p.z() * level.inv_size};
          for (int a = 0; a < 3; ++a) ws.t[l][a][s] = std::clamp(g[a] - static_cast<float>(c[a]), 0.0f, 1.0f);
          ws.valid[l][s] = probe(level, pack_key(c[0], c[1], c[2]), ws.payload[l][s]);
        }
        return;
      }
}

// Five stages over a chunk of points, about 120 lines, kept in one function on purpose: it is the query's
// hot loop, compiled once per instruction set (DNMAP_MULTIVERSION), and each stage starts the
// memory loads the next one waits for. A stage moved into a function the compiler does not inline would
// run at the default instruction set only (target_clones clones this function, not its callees).
DNMAP_MULTIVERSION
void BakedQuery::chunk(Scratch& ws, const Vec3f* points, int n, float* sdf, Vec3f* gradient,
                       uint8_t* observed, bool with_gradient) const {
  const int L = static_cast<int>(levels_.size());
  // Stage 1: every level's voxel key, and start loading its home slot (the tables exceed the caches).
  for (int l = 0; l < L; ++l) {
    const Level& level = levels_[l];
    const float inv = level.inv_size;
    for (int s = 0; s < n; ++s) {
      const float g[3] = {points[s].x() * inv, points[s].y() * inv, points[s].z() * inv};
      const float f[3] = {std::floor(g[0]), std::floor(g[1]), std::floor(g[2])};
      for (int a = 0; a < 3; ++a) ws.t[l][a][s] = g[a] - f[a];
      const bool in = std::fabs(f[0]) < kMortonOffset && std::fabs(f[1]) < kMortonOffset &&
                      std::fabs(f[2]) < kMortonOffset;  // else (or not finite) never allocated
      if (!in) {
        ws.key[l][s] = kEmptyKey;
        continue;
      }
      const uint64_t key = pack_key(static_cast<int>(f[0]), static_cast<int>(f[1]), static_cast<int>(f[2]));
      ws.key[l][s] = key;
      __builtin_prefetch(&level.slots[home_slot(level, key)]);  // repeats merge: cheaper than a branch
    }
  }
  // Stage 2: probe, and start loading voxel blocks.
  for (int l = 0; l < L; ++l) {
    const Level& level = levels_[l];
    for (int s = 0; s < n; ++s) {
      // Probing again for a point in the previous point's voxel (often the case) hits L1, and costs
      // less than the unpredictable branch that would skip it.
      const uint64_t key = ws.key[l][s];
      uint64_t payload = 0;
      const bool found = key != kEmptyKey && probe(level, key, payload);
      if (found && level.block) {
        const float* b = level.rows.data() + payload * 8 * kDim;
        for (int line = 0; line < 4; ++line) __builtin_prefetch(b + 16 * line);
      }
      ws.valid[l][s] = found;
      ws.payload[l][s] = payload;
    }
  }
  // Stage 2b (rare): a point whose floor leaf is absent but that lies on the closed box of an allocated
  // leaf is interpolated in that leaf and its ancestors, as FeatureOctree::locate_batch does.
  for (int s = 0; s < n; ++s)
    if (!ws.valid[L - 1][s] && ws.key[L - 1][s] != kEmptyKey) closed_box_fallback(ws, points[s], s);
  // Stage 3: z = sum over levels and corners of w_k e_k (Eq. 6, 14); with the gradient also
  // G_a = sum grad_a w_k e_k, so that d(output)/dx_a = G_a . d(output)/dz.
  for (int s = 0; s < n; ++s) {
    V8 z{}, G0{}, G1{}, G2{};
    for (int l = 0; l < L; ++l) {
      if (!ws.valid[l][s]) continue;
      const Level& level = levels_[l];
      float s1[3], s0[3];
      for (int a = 0; a < 3; ++a) {
        s1[a] = axis_weight(interpolation_, ws.t[l][a][s]);
        s0[a] = 1.0f - s1[a];
      }
      // Corner k = 4 dx + 2 dy + dz (FeatureOctree's order).
      const V8 wx = {s0[0], s0[0], s0[0], s0[0], s1[0], s1[0], s1[0], s1[0]};
      const V8 wy = {s0[1], s0[1], s1[1], s1[1], s0[1], s0[1], s1[1], s1[1]};
      const V8 wz = {s0[2], s1[2], s0[2], s1[2], s0[2], s1[2], s0[2], s1[2]};
      const V8 wxy = wx * wy;
      const V8 w = wxy * wz;
      const float* rows[8];
      const uint64_t payload = ws.payload[l][s];
      if (level.block) {
        for (int k = 0; k < 8; ++k) rows[k] = level.rows.data() + (payload * 8 + k) * kDim;
      } else {
        for (int k = 0; k < 8; ++k) rows[k] = level.rows.data() + ((payload >> (8 * k)) & 0xffu) * kDim;
      }
      if (!with_gradient) {
        for (int k = 0; k < 8; ++k) z += w[k] * load8(rows[k]);
        continue;
      }
      float d1[3];
      for (int a = 0; a < 3; ++a)
        d1[a] = axis_weight_derivative(interpolation_, ws.t[l][a][s]) * level.inv_size;
      const V8 dx = {-d1[0], -d1[0], -d1[0], -d1[0], d1[0], d1[0], d1[0], d1[0]};
      const V8 dy = {-d1[1], -d1[1], d1[1], d1[1], -d1[1], -d1[1], d1[1], d1[1]};
      const V8 dz = {-d1[2], d1[2], -d1[2], d1[2], -d1[2], d1[2], -d1[2], d1[2]};
      const V8 wgx = dx * wy * wz, wgy = wx * dy * wz, wgz = wxy * dz;
      for (int k = 0; k < 8; ++k) {
        const V8 e = load8(rows[k]);
        z += w[k] * e;
        G0 += wgx[k] * e;
        G1 += wgy[k] * e;
        G2 += wgz[k] * e;
      }
    }
    for (int d = 0; d < kDim; ++d) ws.z[d * kChunk + s] = z[d];
    if (with_gradient) {
      store8(ws.G[s][0], G0);
      store8(ws.G[s][1], G1);
      store8(ws.G[s][2], G2);
    }
  }
  for (int d = 0; d < kDim; ++d) std::fill(ws.z + d * kChunk + n, ws.z + (d + 1) * kChunk, 0.0f);
  // Stage 4: the decoder over the chunk.
  dense<kDim, kHidden, Act::kRelu>(a1_.data(), c1_.data(), ws.z, nullptr, ws.h1);
  dense<kHidden, kHidden, Act::kRelu>(a2_.data(), c2_.data(), ws.h1, nullptr, ws.h2);
  for (int p = 0; p < kChunk; p += 8) {
    V8 acc = V8{} + c3_;
    for (int h = 0; h < kHidden; ++h) acc += a3_[h] * load8(ws.h2 + h * kChunk + p);
    store8(ws.y + p, acc);
  }
  for (int s = 0; s < n; ++s) {
    sdf[s] = sigma_ * ws.y[s];
    observed[s] = ws.valid[L - 1][s];
  }
  if (!with_gradient) return;
  // Stage 5: gz = A1^T (1(h1 > 0) A2^T (1(h2 > 0) a3)), then the chain rule through the interpolation.
  for (int h = 0; h < kHidden; ++h)
    for (int p = 0; p < kChunk; p += 8) {
      const V8 m = load8(ws.h2 + h * kChunk + p);
      store8(ws.u + h * kChunk + p, m > 0.0f ? V8{} + a3_[h] : V8{});
    }
  dense<kHidden, kHidden, Act::kMask>(a2t_.data(), nullptr, ws.u, ws.h1, ws.v);
  dense<kHidden, kDim, Act::kNone>(a1t_.data(), nullptr, ws.v, nullptr, ws.gz);
  for (int s = 0; s < n; ++s) {
    V8 g;
    for (int d = 0; d < kDim; ++d) g[d] = ws.gz[d * kChunk + s];
    gradient[s] = sigma_ * Vec3f(hsum8(load8(ws.G[s][0]) * g), hsum8(load8(ws.G[s][1]) * g),
                                 hsum8(load8(ws.G[s][2]) * g));
  }
}

void BakedQuery::evaluate(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                          std::span<uint8_t> observed, bool with_gradient) const {
  if (sdf.size() < points.size() || observed.size() < points.size() ||
      (with_gradient && gradient.size() < points.size()))
    throw Error("SDF query: output spans are shorter than the point list");
  const auto n = static_cast<long long>(points.size());
  const long long chunks = (n + kChunk - 1) / kChunk;
#pragma omp parallel if (chunks > 4)
  {
    const std::unique_ptr<Scratch> ws(new Scratch);  // uninitialised: every read is written first
#pragma omp for schedule(dynamic, 8)
    for (long long c = 0; c < chunks; ++c) {
      const long long first = c * kChunk;
      chunk(*ws, points.data() + first, static_cast<int>(std::min<long long>(kChunk, n - first)),
            sdf.data() + first, with_gradient ? gradient.data() + first : nullptr, observed.data() + first,
            with_gradient);
    }
  }
}

}  // namespace dnmap::engine
