#include "dnmap/trainer.hpp"

#include <omp.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>
#include <sstream>

#include "engine.hpp"
#include "optimizer.hpp"

namespace dnmap {

using engine::kChunk;
using optim::AdamStep;
using optim::Catchup;
using optim::OwnEntries;
using optim::RowTable;

namespace {

template <typename T>
void require(bool ok, const char* field, T value, const char* range) {
  if (ok) return;
  std::ostringstream msg;
  msg << "train config: " << field << " = " << value << " is invalid (allowed: " << range << ")";
  throw Error(msg.str());
}

// log(1 + exp(y)) without overflow.
inline double softplus(double y) {
  return y > 0 ? y + std::log1p(std::exp(-y)) : std::log1p(std::exp(y));
}

constexpr uint32_t kNoRow = 0xffffffffu;

}  // namespace

void TrainConfig::validate() const {
  require(iterations >= 0, "iterations", iterations, ">= 0");
  require(batch >= 1 && batch <= (1 << 24), "batch", batch, "1 .. 16777216");
  require(std::isfinite(lr) && lr > 0.0f, "lr", lr, "> 0");
  require(lr_drop_iteration >= 0, "lr_drop_iteration", lr_drop_iteration, ">= 0");
  require(std::isfinite(lr_drop_factor) && lr_drop_factor > 0.0f && lr_drop_factor <= 1.0f, "lr_drop_factor",
          lr_drop_factor, "(0, 1]");
  require(std::isfinite(weight_decay) && weight_decay >= 0.0f, "weight_decay", weight_decay, ">= 0");
  require(std::isfinite(eikonal_weight) && eikonal_weight >= 0.0f, "eikonal_weight", eikonal_weight, ">= 0");
  require(threads >= 0 && threads <= 1024, "threads", threads, "0 (OpenMP default) .. 1024");
  require(beta1 >= 0.0f && beta1 < 1.0f, "beta1", beta1, "[0, 1)");
  require(beta2 >= 0.0f && beta2 < 1.0f, "beta2", beta2, "[0, 1)");
  require(eps > 0.0f, "eps", eps, "> 0");
}

struct Trainer::State {
  struct LayerInfo {
    int group = 0;
    int width = 0;
    engine::CodeSource source = engine::CodeSource::kFloatRows;
    bool frozen = false;  // a level table while codes are frozen: no scatter, no Adam, no catch-up
  };
  std::vector<NeuralMap::ParamGroup> groups;
  // Dense groups: m, v, grad. Tables: m and v interleaved per row ([m W][v W], one cache line for W = 8)
  // and a dense row gradient that only the touched rows ever make non-zero (cleared by the update).
  std::vector<AlignedVector<float>> m, v, grad;
  // Per table group, one bit per row touched by the batch. Rows are owned in blocks of 64 (one word) by
  // thread (row >> 6) % T, so each row is summed in batch order by one thread and the optimiser walks each
  // thread's rows in ascending (memory) order.
  std::vector<std::vector<uint64_t>> touched;
  // Per level and corner row: the iteration through which the row's Adam state and values (in every table
  // of the level) are current. Rows no batch touched since are brought up to date in closed form (Catchup)
  // before they are read.
  std::vector<std::vector<int32_t>> last;
  std::vector<std::vector<RowTable>> level_tables;  // per level, the tables indexed by its rows
  // Catch-up tables per iteration j (see Catchup): tails[j + 1] for j >= -1, and the Adam step of j.
  std::vector<std::array<double, 2>> tails;
  std::vector<std::array<float, 2>> steps;  // step, bc2_sqrt
  struct Located {
    std::vector<CornerWeights> cw;
    std::vector<uint8_t> valid;
  };
  std::vector<Located> located;  // per chunk: the octree look-up, done before any row is read
  Composition comp;
  engine::Model model;
  std::vector<LayerInfo> layers;
  bool codes_frozen = false;  // Trainer::set_codes_frozen: the level tables' layers are left out of the update
  std::vector<size_t> shared_off;  // per layer offset of dM/dbeta in the per-chunk shared buffer (or npos)
  size_t shared_size = 0;
  std::vector<float> chunk_shared;
  std::vector<double> chunk_loss;           // [chunk][2]: BCE sum, Eikonal sum
  std::vector<std::vector<uint32_t>> rows;  // per level [batch slot][8] corner rows (kNoRow: none)
  // Per level and thread, the entries (slot * 8 + corner) whose row the thread owns, in batch order: chunk c
  // fills [c * 8 kChunk, + own_count) so that each thread walks only its own rows.
  std::vector<std::vector<uint32_t>> own;  // [level * T + t]
  std::vector<uint32_t> own_count;         // [(level * T + t) * chunks + c]
  std::vector<std::vector<float>> coef, gamma;
  std::vector<engine::Workspace> ws;
  std::vector<std::vector<float>> R, delta;
  int threads = 1;

  // One batch as the phases see it (order_batch).
  struct Pass {
    const RaySample* batch = nullptr;  // near-surface samples first
    size_t n = 0, n_near = 0, chunks = 0;
    float inv_n = 0.0f, eik_scale = 0.0f;  // 1 / N, lambda / N_near
  };
  // The phases of Trainer::compute, in order; locate .. scatter_and_update run inside one parallel region
  // (each thread calls them with its id; their loops are the region's work-shared loops).
  void prepare(NeuralMap& map, int iteration);
  Pass order_batch(std::span<const RaySample> batch_in, std::vector<RaySample>& batch, float eikonal_weight);
  void locate(const Pass& pass, int tid);
  void catch_up_owned(const Pass& pass, const Catchup& catchup, int tid, int target);
  void forward_backward(const Pass& pass, const ModelConfig& mc, int tid);
  void scatter_and_update(const Pass& pass, const AdamStep* adam, int iteration, int tid);
  void reduce_shared(const Pass& pass, const ModelConfig& mc);
  void update_dense(const AdamStep& adam, const TrainConfig& config);
  TrainStats stats(const Pass& pass, float eikonal_weight, int iteration) const;
};

Trainer::Trainer(NeuralMap& map, const TrainConfig& config)
    : map_(map), config_(config), rng_{config.seed}, state_(std::make_unique<State>()) {
  config_.validate();
  state_->threads = config_.threads > 0 ? config_.threads : omp_get_max_threads();
}

Trainer::~Trainer() = default;

namespace {
void check_samples(std::span<const RaySample> samples) {
  if (samples.empty()) throw Error("trainer: no training samples");
  for (size_t i = 0; i < samples.size(); ++i)
    if (!std::isfinite(samples[i].x) || !std::isfinite(samples[i].y) || !std::isfinite(samples[i].z) ||
        !std::isfinite(samples[i].sdf))
      throw Error("trainer: sample " + std::to_string(i) + " is not finite");
}
}  // namespace

void Trainer::use_samples(std::span<const RaySample> samples) {
  check_samples(samples);
  samples_ = samples;
  if (samples.data() != owned_.data()) std::vector<RaySample>().swap(owned_);  // no stale copy kept
}

void Trainer::set_samples(std::span<const RaySample> samples) {
  check_samples(samples);
  owned_ = std::vector<RaySample>(samples.begin(), samples.end());  // a copy first: `samples` may be owned_
  samples_ = owned_;
}

namespace {

// Adds coef[e] * gamma[e / 8] to the gradient row of every owned entry e, in entry (batch) order, and marks
// the row touched.
DNMAP_MULTIVERSION
void scatter_rows(const OwnEntries& list, const uint32_t* rows, const float* coef, const float* gamma, int W,
                  float* grad, uint64_t* touched) {
  for (size_t c = 0; c < list.chunks; ++c) {
    const uint32_t* own = list.own + c * OwnEntries::kEntries;
    const uint32_t n = list.count[c];
    for (uint32_t i = 0; i < n; ++i) {
      if (i + 16 < n) __builtin_prefetch(grad + size_t{rows[own[i + 16]]} * W, 1);
      const uint32_t e = own[i], row = rows[e];
      touched[row >> 6] |= 1ULL << (row & 63);
      float* gr = grad + static_cast<size_t>(row) * W;
      const float a = coef[e];
      const float* gm = gamma + (e >> 3) * W;
      if (W == 8) {
        engine::store8(gr, engine::load8(gr) + a * engine::load8(gm));
        continue;
      }
      for (int j = 0; j < W; ++j) gr[j] += a * gm[j];
    }
  }
}

// Everything the per-layer backward pass of one chunk reads and writes.
struct LayerBackprop {
  const engine::Model& model;
  const engine::Workspace& ws;
  size_t first;         // batch slot of the chunk's first sample
  int ec;               // Eikonal columns (near-surface prefix)
  const float* delta;   // dL/dy per column
  const float (*q)[3];  // dE/d(grad y) per Eikonal column
  float* R;             // [D][kChunk] out: J q, the Eikonal error at z
  float* shared;        // per-chunk dM / dbeta blocks
  const std::vector<size_t>& shared_off;
  std::vector<std::vector<float>>& coef;
  std::vector<std::vector<float>>& gamma;
  float* tmp;
};

// For each layer and sample: per-corner coefficients a_k = delta w_k + q . grad w_k and gamma (for the row
// scatter), r = J q (second-order Eikonal path), and the component-set gradients dM, dbeta.
DNMAP_MULTIVERSION
void backprop_layers(const LayerBackprop& b) {
  const engine::Model& model = b.model;
  const engine::Workspace& ws = b.ws;
  const int D = model.dim;
  for (size_t li = 0; li < model.layers.size(); ++li) {
    const engine::Layer& layer = model.layers[li];
    const int W = layer.width;
    const bool fast = W == 8 && D == 8 && (layer.identity || layer.Mt);
    float* ctil = b.tmp;
    float* atil = b.tmp + W;
    float* dM = b.shared_off[li] != SIZE_MAX ? b.shared + b.shared_off[li] : nullptr;
    for (int s = 0; s < ws.n; ++s) {
      const size_t slot = b.first + s;
      if (!ws.valid[layer.level * kChunk + s]) continue;  // rows were set to kNoRow by the look-up
      const CornerWeights& cw = ws.cw[layer.level * kChunk + s];
      const float* const* codes = engine::corner_codes(ws, li, s);
      float ck[8] = {}, ak[8];
      float kappa = 0.0f, asum = 0.0f;
      for (int k = 0; k < 8; ++k) {
        if (s < b.ec) ck[k] = b.q[s][0] * cw.dw[k][0] + b.q[s][1] * cw.dw[k][1] + b.q[s][2] * cw.dw[k][2];
        // Per-corner coefficient of the code gradient: SDF loss through w_k, Eikonal through grad w_k.
        ak[k] = b.delta[s] * cw.w[k] + ck[k];
        kappa += ck[k];
        asum += ak[k];
        b.coef[li][slot * 8 + k] = ak[k];
      }
      const float* gamma = ws.gamma.data() + ws.gamma_off[li] + static_cast<size_t>(s) * W;
      std::copy(gamma, gamma + W, b.gamma[li].data() + slot * W);
      if (fast) {
        using engine::load8;
        using engine::V8;
        if (s < b.ec) {
          // r = J q = sum_k c_k e_k = M (sum_k c_k code_k) + beta sum_k c_k.
          V8 ct = ck[0] * load8(codes[0]);
          for (int k = 1; k < 8; ++k) ct += ck[k] * load8(codes[k]);
          V8 r = ct;
          if (!layer.identity) {
            r = layer.beta ? kappa * load8(layer.beta) : V8{};
            for (int j = 0; j < 8; ++j) r += ct[j] * load8(layer.Mt + 8 * j);
          }
          for (int d = 0; d < 8; ++d) b.R[d * kChunk + s] += r[d];
        }
        if (dM) {
          V8 at = ak[0] * load8(codes[0]);
          for (int k = 1; k < 8; ++k) at += ak[k] * load8(codes[k]);
          V8 g;
          for (int d = 0; d < 8; ++d) g[d] = ws.gz[d * kChunk + s];
          for (int d = 0; d < 8; ++d) engine::store8(dM + 8 * d, load8(dM + 8 * d) + g[d] * at);
          engine::store8(dM + 64, load8(dM + 64) + asum * g);
        }
        continue;
      }
      if (s < b.ec) {
        // r = J q = sum_k c_k e_k: the Eikonal error pushed back to z (second-order path).
        for (int j = 0; j < W; ++j) {
          float acc = 0.0f;
          for (int k = 0; k < 8; ++k) acc += ck[k] * codes[k][j];
          ctil[j] = acc;
        }
        for (int d = 0; d < D; ++d) {
          float r;
          if (layer.identity) {
            r = ctil[d];
          } else {
            r = layer.beta ? layer.beta[d] * kappa : 0.0f;
            const float* m = layer.M + static_cast<size_t>(d) * W;
            for (int j = 0; j < W; ++j) r += m[j] * ctil[j];
          }
          b.R[d * kChunk + s] += r;
        }
      }
      if (dM) {
        // dL/dM = g_z (sum_k a_k code_k)^T, dL/dbeta = g_z sum_k a_k.
        for (int j = 0; j < W; ++j) {
          float acc = 0.0f;
          for (int k = 0; k < 8; ++k) acc += ak[k] * codes[k][j];
          atil[j] = acc;
        }
        float* dbeta = dM + static_cast<size_t>(D) * W;
        for (int d = 0; d < D; ++d) {
          const float g = ws.gz[d * kChunk + s];
          float* row = dM + static_cast<size_t>(d) * W;
          for (int j = 0; j < W; ++j) row[j] += g * atil[j];
          dbeta[d] += g * asum;
        }
      }
    }
  }
}

}  // namespace

// The phases of one step (Trainer::compute). Each reads what the phases before it left in the State.

// Parameter groups, their Adam state (grown with the map), the model's layers and the per-level tables.
void Trainer::State::prepare(NeuralMap& map, int iteration) {
  const ModelConfig& mc = map.config();
  const int D = mc.feature_dim;
  groups = map.parameters();
  const size_t G = groups.size();
  m.resize(G);
  v.resize(G);
  grad.resize(G);
  touched.resize(G);
  for (size_t g = 0; g < G; ++g) {
    const size_t n = groups[g].values.size();
    if (groups[g].row_width > 0) {
      m[g].resize(2 * n, 0.0f);
      grad[g].resize(n, 0.0f);
      touched[g].resize((n / groups[g].row_width + 63) / 64, 0);
    } else {
      m[g].resize(n, 0.0f);
      v[g].resize(n, 0.0f);
      grad[g].resize(n, 0.0f);
    }
  }
  map.build_model(comp, model, mc.efficient);
  const size_t nl = model.layers.size();
  layers.assign(nl, {});
  shared_off.assign(nl, SIZE_MAX);
  shared_size = model.dims.size;
  for (size_t li = 0; li < nl; ++li) {
    const engine::Layer& layer = model.layers[li];
    const std::string name = layer.table == map.continuous().data() && mc.has_continuous()
                                 ? std::string("continuous")
                                 : "table." + std::to_string(layer.level);
    for (size_t g = 0; g < G; ++g)
      if (groups[g].name == name) layers[li].group = static_cast<int>(g);
    layers[li].width = layer.width;
    layers[li].source = layer.source;
    layers[li].frozen = codes_frozen && name != "continuous";
    if (!layer.identity) {
      shared_off[li] = shared_size;
      shared_size += static_cast<size_t>(D) * layer.width + D;
    }
  }
  const int L = map.octree().levels();
  level_tables.assign(L, {});
  last.resize(L);
  for (int l = 0; l < L; ++l)  // new rows: m = v = 0, nothing owed
    last[l].resize(map.octree().num_corners(l), iteration - 1);
  for (size_t li = 0; li < nl; ++li) {
    if (layers[li].frozen) continue;  // its rows keep their values and Adam state; `last` ages only the others
    const int g = layers[li].group;
    level_tables[model.layers[li].level].push_back({groups[g].values.data(), m[g].data(), layers[li].width});
  }
}

// The batch in `batch` with its near-surface samples first, so each chunk's Eikonal columns are a prefix,
// and the per-batch buffers sized for it.
Trainer::State::Pass Trainer::State::order_batch(std::span<const RaySample> batch_in, std::vector<RaySample>& batch,
                                                 float eikonal_weight) {
  Pass pass;
  const size_t N = pass.n = batch_in.size();
  for (const RaySample& r : batch_in) pass.n_near += r.near_surface ? 1 : 0;
  batch.resize(N);
  for (size_t i = 0, a = 0, b = pass.n_near; i < N; ++i)
    batch[batch_in[i].near_surface ? a++ : b++] = batch_in[i];
  pass.batch = batch.data();
  pass.inv_n = 1.0f / static_cast<float>(N);
  pass.eik_scale = pass.n_near > 0 ? eikonal_weight / static_cast<float>(pass.n_near) : 0.0f;

  const size_t chunks = pass.chunks = (N + kChunk - 1) / kChunk;
  const int L = static_cast<int>(last.size()), T = threads;
  const size_t nl = model.layers.size();
  chunk_shared.assign(chunks * shared_size, 0.0f);
  chunk_loss.assign(chunks * 2, 0.0);
  rows.resize(L);
  own.resize(static_cast<size_t>(L) * T);
  own_count.resize(static_cast<size_t>(L) * T * chunks);
  for (int l = 0; l < L; ++l) rows[l].resize(N * 8);  // every slot is written by its chunk
  for (auto& o : own) o.resize(chunks * OwnEntries::kEntries);
  coef.resize(nl);
  gamma.resize(nl);
  for (size_t li = 0; li < nl; ++li) {
    coef[li].resize(N * 8);
    gamma[li].resize(N * layers[li].width);
  }
  ws.resize(T);
  R.resize(T);
  delta.resize(T);
  located.resize(chunks);
  return pass;
}

// Inside the parallel region: the octree look-up of the whole batch, each chunk's corner rows, and per level
// and thread the entries whose rows the thread owns.
void Trainer::State::locate(const Pass& pass, int tid) {
  const int L = static_cast<int>(last.size()), T = threads;
  const size_t N = pass.n, chunks = pass.chunks;
  engine::Workspace& w = ws[tid];
  w.resize(model);
  std::vector<uint32_t*> owned(T);
  std::vector<uint32_t> count(T);
#pragma omp for schedule(dynamic, 2)  // chunks write only their own slots and lists
  for (long long c = 0; c < static_cast<long long>(chunks); ++c) {
    const size_t first = static_cast<size_t>(c) * kChunk;
    w.n = static_cast<int>(std::min<size_t>(kChunk, N - first));
    for (int s = 0; s < w.n; ++s) w.pts[s] = pass.batch[first + s].position();
    engine::locate_chunk(model, w, true);
    for (int l = 0; l < L; ++l) {
      uint32_t* r = rows[l].data() + first * 8;
      for (int t = 0; t < T; ++t) {
        owned[t] = own[static_cast<size_t>(l) * T + t].data() + c * OwnEntries::kEntries;
        count[t] = 0;
      }
      for (int s = 0; s < w.n; ++s) {
        const bool valid = w.valid[l * kChunk + s];
        for (int k = 0; k < 8; ++k) {
          const uint32_t row = valid ? w.cw[l * kChunk + s].row[k] : kNoRow;
          r[s * 8 + k] = row;
          if (!valid) continue;
          const uint32_t t = (row >> 6) % static_cast<uint32_t>(T);
          owned[t][count[t]++] = static_cast<uint32_t>((first + s) * 8 + k);
        }
      }
      for (int t = 0; t < T; ++t) own_count[(static_cast<size_t>(l) * T + t) * chunks + c] = count[t];
    }
    auto& out = located[c];
    out.cw.resize(w.cw.size());
    out.valid.resize(w.valid.size());
    w.cw.swap(out.cw);
    w.valid.swap(out.valid);
  }
}

// Inside the parallel region: the rows this thread owns that the batch reads, brought current (dense Adam,
// see Catchup) through iteration `target` before the forward pass reads them.
void Trainer::State::catch_up_owned(const Pass& pass, const Catchup& catchup, int tid, int target) {
  const int L = static_cast<int>(last.size()), T = threads;
  for (int l = 0; l < L; ++l) {
    const size_t lt = static_cast<size_t>(l) * T + tid;
    optim::catch_up_rows(catchup, {own[lt].data(), own_count.data() + lt * pass.chunks, pass.chunks}, rows[l].data(),
                         level_tables[l].data(), static_cast<int>(level_tables[l].size()), last[l].data(), target);
  }
}

// Inside the parallel region: per chunk, the forward pass, the loss (Eq. 3 and 4) and the backward pass into
// the per-corner coefficients and the chunk's shared gradients.
void Trainer::State::forward_backward(const Pass& pass, const ModelConfig& mc, int tid) {
  const int D = mc.feature_dim;
  const float sig = mc.sigma;
  const size_t N = pass.n, chunks = pass.chunks;
  engine::Workspace& w = ws[tid];
  std::vector<float>& Rt = R[tid];
  std::vector<float>& dt = delta[tid];
  Rt.assign(static_cast<size_t>(D) * kChunk, 0.0f);
  dt.assign(kChunk, 0.0f);
  std::vector<float> tmp(static_cast<size_t>(2) * std::max(D, 1 << (mc.has_codes() ? mc.bits : 0)) + 16);
  // Chunks are independent and write their own slots, so dynamic scheduling keeps determinism.
#pragma omp for schedule(dynamic, 2)
  for (long long c = 0; c < static_cast<long long>(chunks); ++c) {
    const size_t first = static_cast<size_t>(c) * kChunk;
    w.n = static_cast<int>(std::min<size_t>(kChunk, N - first));
    const int ec = static_cast<int>(std::clamp<long long>(static_cast<long long>(pass.n_near) - first, 0, w.n));
    w.cw.swap(located[c].cw);
    w.valid.swap(located[c].valid);
    engine::features_chunk(model, w);
    engine::mlp_forward(model.decoder, model.dims, w);
    engine::mlp_input_gradient(model.decoder, model.dims, w);
    engine::spatial_gradient_chunk(model, w, w.n);

    // Eq. 3: BCE(sigmoid(y), sigmoid(SDF / s)) with SDF = -label (labels are positive behind the surface).
    double bce = 0.0, eik = 0.0;
    std::fill(dt.begin(), dt.end(), 0.0f);
    for (int s = 0; s < w.n; ++s) {
      const float t = engine::sigmoid(-pass.batch[first + s].sdf / sig);
      const float y = w.y[s];
      bce += softplus(y) - static_cast<double>(t) * y;
      dt[s] = (engine::sigmoid(y) - t) * pass.inv_n;
    }
    // Eq. 4: (||grad SDF|| - 1)^2 with grad SDF = s * grad y; q = dE/d(grad y), scaled by lambda / N_near.
    float q[kChunk][3] = {};
    for (int s = 0; s < ec; ++s) {
      const float gx = w.grad[s], gy = w.grad[kChunk + s], gz = w.grad[2 * kChunk + s];
      const float norm = std::sqrt(gx * gx + gy * gy + gz * gz);
      const float e = sig * norm - 1.0f;
      eik += static_cast<double>(e) * e;
      const float k = norm > 1e-20f ? pass.eik_scale * 2.0f * e * sig / norm : 0.0f;
      q[s][0] = k * gx;
      q[s][1] = k * gy;
      q[s][2] = k * gz;
    }
    std::fill(Rt.begin(), Rt.end(), 0.0f);
    float* shared = chunk_shared.data() + static_cast<size_t>(c) * shared_size;
    backprop_layers({model, w, first, ec, dt.data(), q, Rt.data(), shared, shared_off, coef, gamma, tmp.data()});
    engine::mlp_weight_gradient(model.decoder, model.dims, w, dt.data(), Rt.data(), ec, shared);
    chunk_loss[2 * c] = bce;
    chunk_loss[2 * c + 1] = eik;
    w.cw.swap(located[c].cw);
    w.valid.swap(located[c].valid);
  }
}

// Inside the parallel region: the row-owned scatter of the code gradients coef * gamma: each row is summed in
// batch order by one thread, which then (with `adam`) applies Adam to the rows it owns (the rest catch up
// later, see Catchup), in ascending row order.
void Trainer::State::scatter_and_update(const Pass& pass, const AdamStep* adam, int iteration, int tid) {
  const int T = threads;
  for (size_t li = 0; li < model.layers.size(); ++li) {
    if (layers[li].frozen) continue;
    const int g = layers[li].group;
    const int W = layers[li].width;
    const int l = model.layers[li].level;
    const size_t lt = static_cast<size_t>(l) * T + tid;
    scatter_rows({own[lt].data(), own_count.data() + lt * pass.chunks, pass.chunks}, rows[l].data(),
                 coef[li].data(), gamma[li].data(), W, grad[g].data(), touched[g].data());
    if (!adam) continue;
    const engine::CodeSource source = layers[li].source;
    float* values = groups[g].values.data();
    float* mv = m[g].data();
    float* gr = grad[g].data();
    std::vector<uint64_t>& bitmap = touched[g];
    const size_t ahead = 2 * static_cast<size_t>(T);
    for (size_t w = tid; w < bitmap.size(); w += T) {
      if (w + ahead < bitmap.size())
        for (uint64_t bits = bitmap[w + ahead]; bits; bits &= bits - 1) {
          // Load the rows this thread reaches two words from now.
          const size_t row = (w + ahead) * 64 + static_cast<size_t>(__builtin_ctzll(bits));
          __builtin_prefetch(values + row * W, 1);
          __builtin_prefetch(mv + row * 2 * W, 1);
        }
      optim::update_rows(*adam, source, bitmap[w], w * 64, W, values, gr, mv, last[l].data(), iteration);
      bitmap[w] = 0;
    }
  }
}

// The ordered reduction of the per-chunk shared gradients (independent of the thread count) into the decoder's
// and the component sets' gradients.
void Trainer::State::reduce_shared(const Pass& pass, const ModelConfig& mc) {
  const int D = mc.feature_dim, B = mc.bits;
  std::vector<float> shared(shared_size, 0.0f);
  for (size_t c = 0; c < pass.chunks; ++c) {
    const float* src = chunk_shared.data() + c * shared_size;
    for (size_t i = 0; i < shared_size; ++i) shared[i] += src[i];
  }
  auto& gdec = grad[0];
  for (int i = 0; i < model.dims.size; ++i) gdec[i] += shared[i];
  for (size_t li = 0; li < model.layers.size(); ++li) {
    if (shared_off[li] == SIZE_MAX) continue;
    const engine::Layer& layer = model.layers[li];
    const int W = layer.width;
    const float* dM = shared.data() + shared_off[li];
    const float* dbeta = dM + static_cast<size_t>(D) * W;
    int cg = -1;
    for (size_t g = 0; g < groups.size(); ++g)
      if (groups[g].name == "components." + std::to_string(layer.level)) cg = static_cast<int>(g);
    auto& gc = grad[cg];
    switch (mc.mode) {
      case FeatureMode::kVq:
        for (int i = 0; i < W; ++i)
          for (int d = 0; d < D; ++d) gc[i * D + d] += dM[d * W + i];
        break;
      case FeatureMode::kDecompositionNaive:
        for (int i = 0; i < D * B; ++i) gc[i] += dM[i];
        for (int d = 0; d < D; ++d) gc[D * B + d] += dbeta[d];
        break;
      default:
        // M = W1 - W0, beta = e'_b + W0 1 (Eq. 11): chain back to W0, W1 and e'_b.
        for (int d = 0; d < D; ++d) {
          for (int j = 0; j < B; ++j) {
            gc[d * 2 * B + j] += dbeta[d] - dM[d * B + j];
            gc[d * 2 * B + B + j] += dM[d * B + j];
          }
          gc[D * 2 * B + d] += dbeta[d];
        }
        break;
    }
  }
}

// One Adam step on every dense group (decoder, component sets) unless frozen.
void Trainer::State::update_dense(const AdamStep& adam, const TrainConfig& config) {
  for (size_t g = 0; g < groups.size(); ++g) {
    auto& grp = groups[g];
    if (grp.row_width > 0) continue;
    if (grp.shared && config.freeze_shared) {
      std::fill(grad[g].begin(), grad[g].end(), 0.0f);
      continue;
    }
    optim::adam_update(adam, grp.values.data(), grad[g].data(), m[g].data(), v[g].data(), grp.values.size(),
                       grp.name == "decoder" ? config.weight_decay : 0.0f);
  }
}

TrainStats Trainer::State::stats(const Pass& pass, float eikonal_weight, int iteration) const {
  TrainStats out;
  double bce = 0.0, eik = 0.0;
  for (size_t c = 0; c < pass.chunks; ++c) {
    bce += chunk_loss[2 * c];
    eik += chunk_loss[2 * c + 1];
  }
  out.sdf_loss = bce / static_cast<double>(pass.n);
  out.eikonal_loss = pass.n_near > 0 ? eik / static_cast<double>(pass.n_near) : 0.0;
  out.loss = out.sdf_loss + eikonal_weight * out.eikonal_loss;
  out.iteration = iteration;
  return out;
}

TrainStats Trainer::compute(std::span<const RaySample> batch_in, bool update) {
  State& st = *state_;
  const ModelConfig& mc = map_.config();
  st.prepare(map_, iteration_);
  const State::Pass pass = st.order_batch(batch_in, batch_, config_.eikonal_weight);
  std::optional<Catchup> catchup;
  if (update) catchup.emplace(optim::make_catchup(config_, st.tails, st.steps, iteration_));
  const AdamStep adam = optim::adam_step(config_, iteration_);
#pragma omp parallel num_threads(st.threads)
  {
    const int tid = omp_get_thread_num();
    st.locate(pass, tid);
    if (update) st.catch_up_owned(pass, *catchup, tid, iteration_ - 1);
#pragma omp barrier  // every row is current before any chunk reads it
    st.forward_backward(pass, mc, tid);
    st.scatter_and_update(pass, update ? &adam : nullptr, iteration_, tid);
  }
  st.reduce_shared(pass, mc);
  if (update) st.update_dense(adam, config_);
  return st.stats(pass, config_.eikonal_weight, iteration_);
}

TrainStats Trainer::loss_and_gradient(std::span<const RaySample> batch,
                                      std::vector<std::vector<float>>& gradient) {
  if (batch.empty()) throw Error("trainer: empty batch");
  TrainStats stats = compute(batch, false);
  State& st = *state_;
  gradient.assign(st.grad.size(), {});
  for (size_t g = 0; g < st.grad.size(); ++g)
    if (st.groups[g].row_width == 0) {
      gradient[g].assign(st.grad[g].begin(), st.grad[g].end());
      std::fill(st.grad[g].begin(), st.grad[g].end(), 0.0f);
    }
  for (const auto& info : st.layers) {
    const int g = info.group, W = info.width;
    const float* values = st.groups[g].values.data();
    auto& grad = st.grad[g];
    std::vector<float>& out = gradient[g];
    out.assign(st.groups[g].values.size(), 0.0f);
    std::vector<uint64_t>& touched = st.touched[g];
    for (size_t w = 0; w < touched.size(); ++w)
      for (uint64_t bits = touched[w]; bits; bits &= bits - 1) {
        const size_t o = (w * 64 + static_cast<size_t>(__builtin_ctzll(bits))) * W;
        optim::chain_row(info.source, values + o, grad.data() + o, W);
        std::copy_n(grad.data() + o, W, out.data() + o);
        std::fill_n(grad.data() + o, W, 0.0f);
      }
    std::fill(touched.begin(), touched.end(), 0);
  }
  return stats;
}

TrainStats Trainer::draw_and_update() {
  if (samples_.empty()) throw Error("trainer: set_samples() before step()");
  // Uniform with replacement; the modulo bias is below 2^-40 for any realistic sample count.
  const uint64_t n = samples_.size();
  indices_.resize(config_.batch);
  for (int i = 0; i < config_.batch; ++i) indices_[i] = rng_.next() % n;
  drawn_.resize(config_.batch);
  for (int i = 0; i < config_.batch; ++i) {
    if (i + 16 < config_.batch) __builtin_prefetch(&samples_[indices_[i + 16]]);
    drawn_[i] = samples_[indices_[i]];
  }
  return update_with(drawn_);
}

TrainStats Trainer::update_with(std::span<const RaySample> batch) {
  TrainStats stats = compute(batch, true);
  ++iteration_;
  stats.iteration = iteration_;
  return stats;
}

void Trainer::catch_up_all() {
  State& st = *state_;
  if (st.last.empty() || iteration_ == 0) return;
  const Catchup cu = optim::make_catchup(config_, st.tails, st.steps, iteration_);
  const int target = iteration_ - 1;
  for (size_t l = 0; l < st.last.size(); ++l) {
    const RowTable* tables = st.level_tables[l].data();
    const auto n_tables = static_cast<int>(st.level_tables[l].size());
    int32_t* last = st.last[l].data();
    const size_t rows = st.last[l].size(), block = 4096;
    const auto blocks = static_cast<long long>((rows + block - 1) / block);
#pragma omp parallel for schedule(static) num_threads(st.threads)
    for (long long b = 0; b < blocks; ++b)
      optim::catch_up_range(cu, static_cast<size_t>(b) * block, std::min(rows, static_cast<size_t>(b + 1) * block),
                     tables, n_tables, last, target);
  }
}

void Trainer::set_codes_frozen(bool frozen) { state_->codes_frozen = frozen; }
bool Trainer::codes_frozen() const { return state_->codes_frozen; }

TrainStats Trainer::step() {
  TrainStats stats = draw_and_update();
  catch_up_all();
  return stats;
}

TrainStats Trainer::train(int iterations, const std::function<void(const TrainStats&)>& progress) {
  TrainStats stats;
  if (iterations < 0) iterations = config_.iterations;
  for (int i = 0; i < iterations; ++i) {
    stats = draw_and_update();
    if (progress) progress(stats);
  }
  catch_up_all();
  return stats;
}

TrainStats Trainer::train_on(std::span<const std::vector<RaySample>> batches) {
  for (const auto& b : batches)
    if (b.empty()) throw Error("trainer: empty batch");
  TrainStats stats;
  for (const auto& b : batches) stats = update_with(b);
  catch_up_all();
  return stats;
}

}  // namespace dnmap
