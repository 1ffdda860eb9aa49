#include "dnmap/neural_map.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "dnmap/morton.hpp"
#include "engine.hpp"

namespace dnmap {

namespace {
// Initial spreads (reference notes): composition logits and continuous embeddings N(0, 0.05^2), component
// sets N(0, 0.01^2); shine features and the vq codebook follow the same scales.
constexpr float kLogitStd = 0.05f;
constexpr float kContinuousStd = 0.05f;
constexpr float kShineStd = 0.05f;
constexpr float kComponentStd = 0.01f;

void fill_normal(float* out, size_t n, float stddev, std::mt19937_64& rng) {
  std::normal_distribution<float> dist(0.0f, stddev);
  for (size_t i = 0; i < n; ++i) out[i] = dist(rng);
}
}  // namespace

NeuralMap::NeuralMap(const ModelConfig& config) : config_(config) {
  config_.validate();
  tree_ = FeatureOctree(config_.leaf_size, config_.feature_levels, config_.interpolation);
  rng_.seed(config_.seed);
  const auto dims = engine::decoder_dims(config_.feature_dim, config_.hidden_dim);
  decoder_.assign(dims.size, 0.0f);
  engine::init_decoder(decoder_, dims, rng_);
  components_.resize(config_.feature_levels);
  tables_.resize(config_.feature_levels);
  for (auto& c : components_) {
    c.assign(config_.component_size(), 0.0f);
    fill_normal(c.data(), c.size(), kComponentStd, rng_);
  }
}

void NeuralMap::allocate(std::span<const Vec3f> surface_points) {
  tree_.allocate(surface_points);
  const int width = config_.table_width();
  const float table_std = config_.mode == FeatureMode::kShine ? kShineStd : kLogitStd;
  // Composition logits take their signs from the corner's initial code (a hash of the corner, which a
  // tile's reader computes too) and their magnitudes from the generator: N(0, 0.05^2) all the same.
  const bool bit_logits = config_.has_codes() && config_.mode != FeatureMode::kVq;
  for (int l = 0; l < config_.feature_levels; ++l) {
    const size_t old_rows = tables_[l].size() / width;
    tables_[l].resize(tree_.num_corners(l) * width, 0.0f);
    float* fresh = tables_[l].data() + old_rows * width;
    const size_t n_new = tree_.num_corners(l) - old_rows;
    fill_normal(fresh, n_new * width, table_std, rng_);
    if (!bit_logits) continue;
    const auto& keys = tree_.corner_keys(l);
    for (size_t i = 0; i < n_new; ++i) {
      const uint32_t code = initial_code(config_, l, keys[old_rows + i]);
      for (int j = 0; j < width; ++j) {
        // A magnitude of exactly 0 would read as bit 0 (Eq. 12: 1(v > 0)).
        const float m = std::max(std::abs(fresh[i * width + j]), 1e-6f);
        fresh[i * width + j] = (code >> j) & 1u ? m : -m;
      }
    }
  }
  if (config_.has_continuous()) {
    const size_t D = config_.feature_dim;
    const size_t old_rows = continuous_.size() / D;
    continuous_.resize(tree_.num_corners(0) * D, 0.0f);
    fill_normal(continuous_.data() + old_rows * D, (tree_.num_corners(0) - old_rows) * D, kContinuousStd,
                rng_);
  }
}

void NeuralMap::build_model(Composition& comp, engine::Model& model, bool efficient) const {
  const int L = config_.feature_levels, D = config_.feature_dim;
  model.reset(tree_, config_, decoder_.data(), efficient);
  comp.M.assign(L, {});
  comp.beta.assign(L, {});
  comp.Mt.assign(L, {});
  for (int l = 0; l < L; ++l) {
    engine::Layer layer;
    layer.level = l;
    layer.table = tables_[l].data();
    layer.width = config_.table_width();
    std::vector<float>& M = comp.M[l];
    std::vector<float>& beta = comp.beta[l];
    compose_components(config_, components_[l], M, beta);
    layer.source = config_.mode == FeatureMode::kShine ? engine::CodeSource::kFloatRows
                   : config_.mode == FeatureMode::kVq  ? engine::CodeSource::kLogitSoftmax
                                                       : engine::CodeSource::kLogitBits;
    layer.identity = config_.mode == FeatureMode::kShine;
    if (!M.empty()) comp.Mt[l] = engine::transposed(M, D, layer.width);
    layer.M = M.empty() ? nullptr : M.data();
    layer.Mt = M.empty() ? nullptr : comp.Mt[l].data();
    layer.beta = beta.empty() ? nullptr : beta.data();
    model.layers.push_back(layer);
  }
  if (config_.has_continuous()) model.layers.push_back(engine::continuous_layer(D, continuous_.data()));
}

void NeuralMap::query(std::span<const Vec3f> points, std::span<float> sdf,
                      std::span<uint8_t> observed) const {
  Composition comp;
  engine::Model model;
  build_model(comp, model, config_.efficient);
  engine::evaluate(model, points, sdf, {}, observed, false);
}

void NeuralMap::query_gradient(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                               std::span<uint8_t> observed) const {
  Composition comp;
  engine::Model model;
  build_model(comp, model, config_.efficient);
  engine::evaluate(model, points, sdf, gradient, observed, true);
}

void NeuralMap::for_each_leaf(const std::function<void(const Vec3i&)>& visit) const {
  for (uint64_t key : tree_.voxel_keys(config_.feature_levels - 1)) visit(morton_decode(key));
}

void NeuralMap::features(std::span<const Vec3f> points, std::span<float> z, bool efficient) const {
  const int D = config_.feature_dim;
  if (z.size() < points.size() * D) throw Error("NeuralMap::features: output span too short");
  Composition comp;
  engine::Model model;
  build_model(comp, model, efficient);
  engine::Workspace ws;
  ws.resize(model);
  for (size_t first = 0; first < points.size(); first += engine::kChunk) {
    ws.n = static_cast<int>(std::min<size_t>(engine::kChunk, points.size() - first));
    for (int s = 0; s < ws.n; ++s) ws.pts[s] = points[first + s];
    engine::locate_chunk(model, ws, false);
    engine::features_chunk(model, ws);
    for (int s = 0; s < ws.n; ++s)
      for (int d = 0; d < D; ++d) z[(first + s) * D + d] = ws.z[d * engine::kChunk + s];
  }
}

std::vector<NeuralMap::ParamGroup> NeuralMap::parameters() {
  std::vector<ParamGroup> groups;
  groups.push_back({"decoder", decoder_, 0, true});
  for (int l = 0; l < config_.feature_levels; ++l)
    if (!components_[l].empty())
      groups.push_back({"components." + std::to_string(l), components_[l], 0, true});
  for (int l = 0; l < config_.feature_levels; ++l)
    groups.push_back({"table." + std::to_string(l), tables_[l], config_.table_width(), false});
  if (config_.has_continuous()) groups.push_back({"continuous", continuous_, config_.feature_dim, false});
  return groups;
}

SharedModel NeuralMap::shared_model() const {
  SharedModel s;
  s.mode = config_.mode;
  s.feature_levels = config_.feature_levels;
  s.feature_dim = config_.feature_dim;
  s.bits = config_.bits;
  s.hidden_dim = config_.hidden_dim;
  s.interpolation = config_.interpolation;
  s.decoder = decoder_;
  s.components = components_;
  return s;
}

void NeuralMap::set_shared_model(const SharedModel& shared) {
  check_shared_model(shared, config_);
  decoder_ = shared.decoder;
  components_ = shared.components;
}

void check_shared_model(const SharedModel& shared, const ModelConfig& config) {
  if (shared.mode != config.mode || shared.feature_levels != config.feature_levels ||
      shared.feature_dim != config.feature_dim || shared.bits != config.bits ||
      shared.hidden_dim != config.hidden_dim || shared.interpolation != config.interpolation) {
    std::ostringstream msg;
    msg << "shared model (" << feature_mode_name(shared.mode) << ", levels " << shared.feature_levels
        << ", D " << shared.feature_dim << ", B " << shared.bits << ", H " << shared.hidden_dim << ", "
        << interpolation_name(shared.interpolation) << ") does not match the map ("
        << feature_mode_name(config.mode) << ", levels " << config.feature_levels << ", D "
        << config.feature_dim << ", B " << config.bits << ", H " << config.hidden_dim << ", "
        << interpolation_name(config.interpolation) << ")";
    throw Error(msg.str());
  }
  if (shared.decoder.size() != static_cast<size_t>(config.decoder_size()) ||
      shared.components.size() != static_cast<size_t>(config.feature_levels))
    throw Error("shared model: parameter counts do not match the map");
  for (size_t l = 0; l < shared.components.size(); ++l)
    if (shared.components[l].size() != static_cast<size_t>(config.component_size()))
      throw Error("shared model: component set " + std::to_string(l) + " has the wrong size");
}

void compose_components(const ModelConfig& config, std::span<const float> c, std::vector<float>& M,
                        std::vector<float>& beta) {
  const int D = config.feature_dim, B = config.bits;
  M.clear();
  beta.clear();
  switch (config.mode) {
    case FeatureMode::kShine:
      break;
    case FeatureMode::kVq: {
      const int K = 1 << B;
      M.assign(static_cast<size_t>(D) * K, 0.0f);
      for (int i = 0; i < K; ++i)
        for (int d = 0; d < D; ++d) M[d * K + i] = c[i * D + d];
      break;
    }
    case FeatureMode::kDecompositionNaive:
      // Eq. 8: e = e_b + sum_j b_j de_j.
      M.assign(c.begin(), c.begin() + D * B);
      beta.assign(c.begin() + D * B, c.end());
      break;
    default:
      // Eq. 11/13: e = W [1-b; b] + e'_b = (W1 - W0) b + (e'_b + W0 1).
      M.assign(static_cast<size_t>(D) * B, 0.0f);
      beta.assign(D, 0.0f);
      for (int d = 0; d < D; ++d) {
        float b = c[D * 2 * B + d];
        for (int j = 0; j < B; ++j) {
          M[d * B + j] = c[d * 2 * B + B + j] - c[d * 2 * B + j];
          b += c[d * 2 * B + j];
        }
        beta[d] = b;
      }
      break;
  }
}

}  // namespace dnmap
