#include "optimizer.hpp"

#include <algorithm>
#include <cmath>

namespace dnmap::optim {

AdamStep adam_step(const TrainConfig& c, int iteration) {
  const float lr = iteration >= c.lr_drop_iteration ? c.lr * c.lr_drop_factor : c.lr;
  const int t = iteration + 1;
  AdamStep a;
  a.b1 = c.beta1;
  a.b2 = c.beta2;
  a.eps = c.eps;
  a.step = lr / (1.0f - static_cast<float>(std::pow(static_cast<double>(a.b1), t)));
  a.bc2_sqrt = std::sqrt(1.0f - static_cast<float>(std::pow(static_cast<double>(a.b2), t)));
  return a;
}

// One Adam update (torch.optim.Adam form, coupled L2 decay) of n parameters; clears the gradient.
DNMAP_MULTIVERSION
void adam_update(const AdamStep& a, float* __restrict p, float* __restrict g, float* __restrict m,
                 float* __restrict v, size_t n, float wd) {
  for (size_t i = 0; i < n; ++i) {
    const float gi = g[i] + wd * p[i];
    m[i] = a.b1 * m[i] + (1.0f - a.b1) * gi;
    v[i] = a.b2 * v[i] + (1.0f - a.b2) * gi * gi;
    p[i] -= a.step * m[i] / (std::sqrt(v[i]) / a.bc2_sqrt + a.eps);
    g[i] = 0.0f;
  }
}

// Turns a row's accumulated code gradient into the gradient of its stored parameters.
DNMAP_MULTIVERSION
void chain_row(engine::CodeSource source, const float* values, float* grad, int W) {
  switch (source) {
    case engine::CodeSource::kLogitBits:
      // Eq. 12 straight-through: b = sg[1(v>0) - sigmoid(v)] + sigmoid(v), so db/dv = sigmoid'(v).
      for (int j = 0; j < W; ++j) {
        const float p = 1.0f / (1.0f + engine::exp_vectorizable(-values[j]));
        grad[j] *= p * (1.0f - p);
      }
      break;
    case engine::CodeSource::kLogitSoftmax: {
      float m = values[0];
      for (int j = 1; j < W; ++j) m = std::max(m, values[j]);
      double sum = 0.0;
      for (int j = 0; j < W; ++j) sum += std::exp(static_cast<double>(values[j] - m));
      double dot = 0.0;
      for (int j = 0; j < W; ++j) dot += std::exp(static_cast<double>(values[j] - m)) / sum * grad[j];
      for (int j = 0; j < W; ++j) {
        const auto p = static_cast<float>(std::exp(static_cast<double>(values[j] - m)) / sum);
        grad[j] = p * (grad[j] - static_cast<float>(dot));
      }
      break;
    }
    default:
      break;
  }
}

// Chain to the stored parameters (chain_row) and one Adam step (adam_update) for the rows whose bits are set
// in `bits` (row = first + bit), clearing their gradient. Eight-wide rows run as vectors with the scalar
// code's operations, so both paths give the same numbers.
DNMAP_MULTIVERSION
void update_rows(const AdamStep& a, engine::CodeSource source, uint64_t bits, size_t first, int W,
                 float* __restrict values, float* __restrict grad, float* __restrict mv, int32_t* last,
                 int32_t iteration) {
  using engine::load8;
  using engine::store8;
  using engine::V8;
  const bool logits = source == engine::CodeSource::kLogitBits;
  for (; bits; bits &= bits - 1) {
    const size_t row = first + static_cast<size_t>(__builtin_ctzll(bits));
    last[row] = iteration;
    const size_t o = row * W;
    float* p = values + o;
    float* g = grad + o;
    float* m = mv + 2 * o;
    float* v = m + W;
    if (W != 8 || !(logits || source == engine::CodeSource::kFloatRows)) {
      chain_row(source, p, g, W);
      adam_update(a, p, g, m, v, W, 0.0f);
      continue;
    }
    V8 gi = load8(g);
    const V8 x = load8(p);
    if (logits) {
      const V8 s = 1.0f / (1.0f + engine::exp_vectorizable(-x));  // Eq. 12: db/dv = sigmoid'(v)
      gi *= s * (1.0f - s);
    }
    const V8 mi = a.b1 * load8(m) + (1.0f - a.b1) * gi;
    const V8 vi = a.b2 * load8(v) + (1.0f - a.b2) * gi * gi;
    V8 root;
    for (int j = 0; j < 8; ++j) root[j] = std::sqrt(vi[j]);
    store8(m, mi);
    store8(v, vi);
    store8(p, x - a.step * mi / (root / a.bc2_sqrt + a.eps));
    store8(g, V8{});
  }
}

// Inlined into the two catch-up loops below.
__attribute__((always_inline)) inline void Catchup::row(float* p, float* m, float* v, int W, int a, int b) const {
  const int k = b - a;
  const auto m_decay = static_cast<float>(power(b1k, config.beta1, k));
  const auto v_decay = static_cast<float>(power(b2k, config.beta2, k));
  double s1 = 0.0, s2 = 0.0;
  if (closed) {
    s1 = tails[a + 1][0] - power(rhok, rho, k) * tails[b + 1][0];
    s2 = tails[a + 1][1] - power(sigmak, sigma, k) * tails[b + 1][1];
  }
  const double eps = config.eps;
  // Smallest s_j over the steps that still move the row (bc2 <= 1).
  const double s_floor = power(b2h, std::sqrt(static_cast<double>(config.beta2)), std::min(k, horizon));
  // Blocks of eight lanes in float: the closed form when every lane has momentum and eps is negligible for
  // all (the common case), else the replay of the eight lanes together; the remaining lanes one by one.
  using engine::load8;
  using engine::V8;
  const auto limit = static_cast<float>(eps / (1e-4 * s_floor));
  int j0 = 0;
  for (; j0 + 8 <= W; j0 += 8) {
    float* pb = p + j0;
    float* mb = m + j0;
    float* vb = v + j0;
    V8 m8 = load8(mb), v8 = load8(vb);
    bool moving = false, all = closed;
    V8 root;
    for (int j = 0; j < 8; ++j) root[j] = std::sqrt(v8[j]);
    for (int j = 0; j < 8; ++j) {
      moving |= m8[j] != 0.0f;
      all &= m8[j] != 0.0f && root[j] >= limit;
    }
    if (all) {
      const auto f1 = static_cast<float>(s1), f2 = static_cast<float>(eps * s2);
      engine::store8(pb, load8(pb) - m8 / root * f1 + f2 * m8 / v8);
      engine::store8(mb, m8 * m_decay);
      engine::store8(vb, v8 * v_decay);
      continue;
    }
    int replay = 0;
    if (moving) {
      replay = closed ? std::min(k, horizon) : k;
      V8 p8 = load8(pb);
      for (int t = a + 1; t <= a + replay; ++t) {
        const float step = steps[t][0], bc2 = steps[t][1];
        m8 = config.beta1 * m8 + (1.0f - config.beta1) * 0.0f;
        v8 = config.beta2 * v8 + (1.0f - config.beta2) * 0.0f * 0.0f;
        for (int j = 0; j < 8; ++j) root[j] = std::sqrt(v8[j]);
        p8 = p8 - step * m8 / (root / bc2 + config.eps);
      }
      engine::store8(pb, p8);
    }
    engine::store8(mb, m8 * static_cast<float>(power(b1k, config.beta1, k - replay)));
    engine::store8(vb, v8 * static_cast<float>(power(b2k, config.beta2, k - replay)));
  }
  for (int j = j0; j < W; ++j) {
    if (m[j] == 0.0f) {
      v[j] *= v_decay;  // no momentum: only the second moment decays
      continue;
    }
    const double vj = v[j], root = std::sqrt(vj);
    if (closed && eps <= 1e-4 * root * s_floor) {
      p[j] = static_cast<float>(p[j] - m[j] / root * s1 + eps * m[j] / vj * s2);
      m[j] *= m_decay;
      v[j] *= v_decay;
      continue;
    }
    // Replay: the dense update with a zero gradient (adam_update's operations), then the decays of the
    // steps that no longer move the row.
    const int replay = closed ? std::min(k, horizon) : k;
    for (int t = a + 1; t <= a + replay; ++t) {
      const float step = steps[t][0], bc2 = steps[t][1];
      m[j] = config.beta1 * m[j] + (1.0f - config.beta1) * 0.0f;
      v[j] = config.beta2 * v[j] + (1.0f - config.beta2) * 0.0f * 0.0f;
      p[j] -= step * m[j] / (std::sqrt(v[j]) / bc2 + config.eps);
    }
    m[j] *= static_cast<float>(power(b1k, config.beta1, k - replay));
    v[j] *= static_cast<float>(power(b2k, config.beta2, k - replay));
  }
}

// The catch-up tables for rows owed steps before `iteration` (extends the per-iteration tables).
Catchup make_catchup(const TrainConfig& config, std::vector<std::array<double, 2>>& tails,
                     std::vector<std::array<float, 2>>& steps, int iteration) {
  Catchup cu(config, tails, steps);
  const int n1 = Catchup::terms(cu.rho), n2 = Catchup::terms(cu.sigma);
  const size_t need = static_cast<size_t>(iteration) + 1;
  // The tail of j reads the steps of j+1 .. j+max(n1, n2).
  while (steps.size() < need + std::max(n1, n2) + 1) {
    const AdamStep s = adam_step(config, static_cast<int>(steps.size()));
    steps.push_back({s.step, s.bc2_sqrt});
  }
  while (tails.size() < need) {
    const int j = static_cast<int>(tails.size()) - 1;
    std::array<double, 2> t = {0.0, 0.0};
    if (cu.closed) {
      double r = 1.0;
      for (int i = 1; i <= n1; ++i) {
        const double step = steps[j + i][0], bc2 = steps[j + i][1];
        t[0] += step * bc2 * (r *= cu.rho);
      }
      r = 1.0;
      for (int i = 1; i <= n2; ++i) {
        const double step = steps[j + i][0], bc2 = steps[j + i][1];
        t[1] += step * bc2 * bc2 * (r *= cu.sigma);
      }
    }
    tails.push_back(t);
  }
  return cu;
}

// Brings the row of every owned entry current through iteration `target` in each table of its level.
DNMAP_MULTIVERSION
void catch_up_rows(const Catchup& cu, const OwnEntries& list, const uint32_t* rows, const RowTable* tables,
                   int n_tables, int32_t* last, int target) {
  for (size_t c = 0; c < list.chunks; ++c) {
    const uint32_t* own = list.own + c * OwnEntries::kEntries;
    const uint32_t n = list.count[c];
    for (uint32_t i = 0; i < n; ++i) {
      if (i + 32 < n) __builtin_prefetch(last + rows[own[i + 32]]);
      if (i + 16 < n) {
        // Rows owed steps are read here first (the forward pass then finds them cached).
        const uint32_t ahead = rows[own[i + 16]];
        if (last[ahead] < target)
          for (int t = 0; t < n_tables; ++t) {
            const size_t o = static_cast<size_t>(ahead) * tables[t].W;
            __builtin_prefetch(tables[t].values + o, 1);
            __builtin_prefetch(tables[t].values + o + tables[t].W - 1, 1);
            __builtin_prefetch(tables[t].mv + 2 * o, 1);
            __builtin_prefetch(tables[t].mv + 2 * o + 2 * tables[t].W - 1, 1);
          }
      }
      const uint32_t row = rows[own[i]];
      if (last[row] >= target) continue;
      for (int t = 0; t < n_tables; ++t) {
        const size_t o = static_cast<size_t>(row) * tables[t].W;
        cu.row(tables[t].values + o, tables[t].mv + 2 * o, tables[t].mv + 2 * o + tables[t].W, tables[t].W,
               last[row], target);
      }
      last[row] = target;
    }
  }
}

// Brings rows [begin, end) current through iteration `target`.
DNMAP_MULTIVERSION
void catch_up_range(const Catchup& cu, size_t begin, size_t end, const RowTable* tables, int n_tables,
                    int32_t* last, int target) {
  for (size_t r = begin; r < end; ++r) {
    if (last[r] >= target) continue;
    for (int t = 0; t < n_tables; ++t) {
      const size_t o = r * tables[t].W;
      cu.row(tables[t].values + o, tables[t].mv + 2 * o, tables[t].mv + 2 * o + tables[t].W, tables[t].W,
             last[r], target);
    }
    last[r] = target;
  }
}

}  // namespace dnmap::optim
