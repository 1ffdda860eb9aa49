#pragma once
// An independent double-precision re-implementation of the neural map's forward pass and loss, written
// from the paper's equations (per-corner composition, trilinear or smoothstep interpolation, ReLU MLP, BCE +
// Eikonal), used as the oracle for finite-difference gradient checks.
#include <cmath>
#include <span>
#include <vector>

#include "dnmap/neural_map.hpp"
#include "dnmap/sample.hpp"

namespace dnmap::testing {

struct ReferenceModel {
  ModelConfig config;
  const FeatureOctree* tree = nullptr;
  std::vector<std::string> names;
  std::vector<std::vector<double>> groups;  // same order and layout as NeuralMap::parameters()
  bool bits_as_values = false;              // bit layers read their table entries as b itself (surrogate)

  explicit ReferenceModel(NeuralMap& map) : config(map.config()), tree(&map.octree()) {
    for (auto& g : map.parameters()) {
      names.push_back(g.name);
      groups.emplace_back(g.values.begin(), g.values.end());
    }
  }
  const std::vector<double>& group(const std::string& name) const {
    for (size_t i = 0; i < names.size(); ++i)
      if (names[i] == name) return groups[i];
    static const std::vector<double> empty;
    return empty;
  }

  // Corner embedding of `row` at level l (Eq. 8, 11/13, VQ softmax, or a raw feature row).
  std::vector<double> embedding(int l, uint32_t row) const {
    const int D = config.feature_dim, B = config.bits;
    const auto& tab = group("table." + std::to_string(l));
    const auto& comp = group("components." + std::to_string(l));
    std::vector<double> e(D, 0.0);
    auto bit = [&](int j) { return bits_as_values ? tab[row * B + j] : (tab[row * B + j] > 0 ? 1.0 : 0.0); };
    switch (config.mode) {
      case FeatureMode::kShine:
        for (int d = 0; d < D; ++d) e[d] = tab[row * D + d];
        break;
      case FeatureMode::kVq: {
        const int K = 1 << B;
        double m = -1e300, sum = 0;
        for (int i = 0; i < K; ++i) m = std::max(m, tab[row * K + i]);
        std::vector<double> p(K);
        for (int i = 0; i < K; ++i) sum += (p[i] = std::exp(tab[row * K + i] - m));
        for (int i = 0; i < K; ++i)
          for (int d = 0; d < D; ++d) e[d] += p[i] / sum * comp[i * D + d];
        break;
      }
      case FeatureMode::kDecompositionNaive:
        for (int d = 0; d < D; ++d) {
          e[d] = comp[D * B + d];
          for (int j = 0; j < B; ++j) e[d] += bit(j) * comp[d * B + j];
        }
        break;
      default:
        for (int d = 0; d < D; ++d) {
          e[d] = comp[D * 2 * B + d];
          for (int j = 0; j < B; ++j)
            e[d] += (1 - bit(j)) * comp[d * 2 * B + j] + bit(j) * comp[d * 2 * B + B + j];
        }
        break;
    }
    return e;
  }

  // Decoder output y and its spatial gradient at x.
  double output(const Vec3d& x, Vec3d* grad = nullptr) const {
    const int D = config.feature_dim, H = config.hidden_dim, L = config.feature_levels;
    std::vector<double> z(D, 0.0), J(D * 3, 0.0);
    for (int l = 0; l < L; ++l) {
      const double size = config.leaf_size * (1 << (L - 1 - l));
      Vec3i v;
      double t[3];
      for (int a = 0; a < 3; ++a) {
        const double g = x[a] / size;
        v[a] = static_cast<int>(std::floor(g));
        t[a] = g - v[a];
      }
      if (tree->find_voxel(l, v) == FlatHashMap::kMissing) continue;  // zero feature from this level
      for (int k = 0; k < 8; ++k) {
        const int o[3] = {(k >> 2) & 1, (k >> 1) & 1, k & 1};
        double w = 1, dw[3] = {1, 1, 1};
        for (int a = 0; a < 3; ++a) {
          const bool tri = config.interpolation == Interpolation::kTrilinear;
          const double s = tri ? t[a] : t[a] * t[a] * (3 - 2 * t[a]),
                       ds = (tri ? 1.0 : 6 * t[a] * (1 - t[a])) / size;
          const double wa = o[a] ? s : 1 - s, da = o[a] ? ds : -ds;
          w *= wa;
          for (int b = 0; b < 3; ++b) dw[b] *= (a == b) ? da : wa;
        }
        const uint32_t row = tree->find_corner(l, v + Vec3i(o[0], o[1], o[2]));
        std::vector<double> e = embedding(l, row);
        if (l == 0 && config.has_continuous()) {
          const auto& c = group("continuous");
          for (int d = 0; d < D; ++d) e[d] += c[row * D + d];
        }
        for (int d = 0; d < D; ++d) {
          z[d] += w * e[d];
          for (int b = 0; b < 3; ++b) J[d * 3 + b] += e[d] * dw[b];
        }
      }
    }
    const auto& p = group("decoder");
    const double *A1 = p.data(), *c1 = A1 + H * D, *A2 = c1 + H, *c2 = A2 + H * H, *a3 = c2 + H, *c3 = a3 + H;
    std::vector<double> h1(H), h2(H), m1(H), m2(H);
    for (int h = 0; h < H; ++h) {
      double acc = c1[h];
      for (int d = 0; d < D; ++d) acc += A1[h * D + d] * z[d];
      h1[h] = acc > 0 ? acc : 0;
      m1[h] = acc > 0;
    }
    double y = c3[0];
    for (int h = 0; h < H; ++h) {
      double acc = c2[h];
      for (int i = 0; i < H; ++i) acc += A2[h * H + i] * h1[i];
      h2[h] = acc > 0 ? acc : 0;
      m2[h] = acc > 0;
      y += a3[h] * h2[h];
    }
    if (grad) {
      std::vector<double> u1(H, 0.0), gz(D, 0.0);
      for (int i = 0; i < H; ++i) {
        for (int h = 0; h < H; ++h) u1[i] += A2[h * H + i] * m2[h] * a3[h];
        u1[i] *= m1[i];
      }
      for (int d = 0; d < D; ++d)
        for (int h = 0; h < H; ++h) gz[d] += A1[h * D + d] * u1[h];
      *grad = Vec3d::Zero();
      for (int d = 0; d < D; ++d)
        for (int b = 0; b < 3; ++b) (*grad)[b] += J[d * 3 + b] * gz[d];
    }
    return y;
  }

  // Eq. 3-5: mean BCE over the batch + lambda * mean Eikonal over its near-surface samples.
  double loss(std::span<const RaySample> batch, double eikonal_weight) const {
    const double s = config.sigma;
    double bce = 0, eik = 0;
    int near = 0;
    for (const auto& r : batch) {
      Vec3d g;
      const double y = output(Vec3d(r.x, r.y, r.z), &g);
      const double t = 1 / (1 + std::exp(r.sdf / s));
      bce += (y > 0 ? y + std::log1p(std::exp(-y)) : std::log1p(std::exp(y))) - t * y;
      if (r.near_surface) {
        eik += std::pow(s * g.norm() - 1, 2);
        ++near;
      }
    }
    return bce / batch.size() + (near ? eikonal_weight * eik / near : 0.0);
  }
};

}  // namespace dnmap::testing
