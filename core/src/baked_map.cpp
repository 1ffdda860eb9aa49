#include "dnmap/baked_map.hpp"

#include <algorithm>
#include <mutex>

#include "baked_query.hpp"
#include "dnmap/half.hpp"
#include "dnmap/morton.hpp"
#include "dnmap/neural_map.hpp"
#include "engine.hpp"

namespace dnmap {

namespace {
void put_code(std::vector<uint8_t>& packed, size_t row, int bits, uint32_t code) {
  const uint64_t bit0 = static_cast<uint64_t>(row) * bits;
  for (int j = 0; j < bits; ++j)
    if ((code >> j) & 1u) packed[(bit0 + j) >> 3] |= static_cast<uint8_t>(1u << ((bit0 + j) & 7));
}
}  // namespace

void BakedMap::resize_for_tree() {
  const int L = config_.feature_levels, D = config_.feature_dim, B = config_.bits;
  codes_.assign(L, {});
  offsets_.assign(L, {});
  bias_.assign(L, {});
  features_.assign(L, {});
  for (int l = 0; l < L; ++l) {
    const size_t rows = tree_.num_corners(l);
    if (config_.has_codes())
      codes_[l].assign((rows * B + 7) / 8, 0);
    else
      features_[l].assign(rows * D, 0.0f);
    if (config_.mode == FeatureMode::kVq) {
      offsets_[l].assign(static_cast<size_t>(1 << B) * D, 0.0f);
    } else if (config_.has_codes()) {
      offsets_[l].assign(static_cast<size_t>(D) * B, 0.0f);
      bias_[l].assign(D, 0.0f);
    }
  }
  continuous_.assign(config_.has_continuous() ? tree_.num_corners(0) * D : 0, 0.0f);
  decoder_.assign(config_.decoder_size(), 0.0f);
}

void BakedMap::take_shared(const SharedModel& shared) {
  check_shared_model(shared, config_);
  decoder_ = shared.decoder;
  for (int l = 0; l < config_.feature_levels; ++l) {
    if (config_.mode == FeatureMode::kVq) {
      offsets_[l] = shared.components[l];  // the 2^B x D codebook as it is
    } else if (config_.has_codes()) {
      // W collapses to the D x B offsets W1 - W0 and the bias e'_b + W0 1 (Eq. 11).
      std::vector<float> M, beta;
      compose_components(config_, shared.components[l], M, beta);
      offsets_[l] = std::move(M);
      bias_[l] = std::move(beta);
    }
  }
}

uint32_t BakedMap::code(int level, size_t row) const {
  const uint64_t bit0 = static_cast<uint64_t>(row) * config_.bits;
  uint32_t c = 0;
  for (int j = 0; j < config_.bits; ++j) {
    const uint64_t b = bit0 + j;
    c |= static_cast<uint32_t>((codes_[level][b >> 3] >> (b & 7)) & 1u) << j;
  }
  return c;
}

BakedMap bake(const NeuralMap& map) {
  const ModelConfig& mc = map.config();
  const int L = mc.feature_levels, D = mc.feature_dim, B = mc.bits;
  BakedMap out;
  out.config_ = mc;
  std::vector<uint64_t> keys = map.octree().voxel_keys(L - 1);
  std::sort(keys.begin(), keys.end());
  std::vector<Vec3i> leaves(keys.size());
  std::transform(keys.begin(), keys.end(), leaves.begin(), morton_decode);
  out.tree_ = FeatureOctree(mc.leaf_size, L, mc.interpolation);
  out.tree_.reserve_like(map.octree());
  out.tree_.allocate_leaves(leaves);
  out.resize_for_tree();

  const int W = mc.table_width();
  for (int l = 0; l < L; ++l) {
    const std::span<const float> table = map.table(l);
    const auto& corner_keys = out.tree_.corner_keys(l);
    // Rows in blocks of a multiple of 8, so that no two threads write one byte of packed codes.
    constexpr size_t kBlock = 4096;
    const auto blocks = static_cast<long long>((corner_keys.size() + kBlock - 1) / kBlock);
#pragma omp parallel for schedule(static)
    for (long long b = 0; b < blocks; ++b) {
      const size_t end = std::min(corner_keys.size(), static_cast<size_t>(b + 1) * kBlock);
      for (size_t r = static_cast<size_t>(b) * kBlock; r < end; ++r) {
        const uint32_t src = map.octree().find_corner(l, morton_decode(corner_keys[r]));
        const float* v = table.data() + static_cast<size_t>(src) * W;
        if (mc.mode == FeatureMode::kShine) {
          std::copy(v, v + D, out.features_[l].begin() + r * D);
        } else if (mc.mode == FeatureMode::kVq) {
          put_code(out.codes_[l], r, B, static_cast<uint32_t>(std::max_element(v, v + W) - v));  // hard index
        } else {
          uint32_t c = 0;
          for (int j = 0; j < B; ++j) c |= (v[j] > 0.0f ? 1u : 0u) << j;  // b = 1(v > 0)
          put_code(out.codes_[l], r, B, c);
        }
        if (l == 0 && mc.has_continuous())
          for (int d = 0; d < D; ++d) {
            const float value = map.continuous()[static_cast<size_t>(src) * D + d];
            out.continuous_[r * D + d] = mc.half_continuous ? round_to_half(value) : value;  // what the file holds
          }
      }
    }
  }
  out.take_shared(map.shared_model());
  out.derive();
  return out;
}

struct BakedMap::FastQuery {
  std::once_flag built;
  std::unique_ptr<const engine::BakedQuery> query;
};

bool BakedMap::has_fast_query() const { return fast_ != nullptr; }

const engine::BakedQuery* BakedMap::fast_query() const {
  if (!fast_) return nullptr;
  std::call_once(fast_->built, [&] { fast_->query = std::make_unique<const engine::BakedQuery>(*this); });
  return fast_->query.get();
}

void BakedMap::derive() {
  offsets_t_.assign(config_.feature_levels, {});
  fast_ = engine::BakedQuery::supports(config_) ? std::make_shared<FastQuery>() : nullptr;
  if (config_.mode == FeatureMode::kVq || !config_.has_codes()) return;
  for (int l = 0; l < config_.feature_levels; ++l)
    offsets_t_[l] = engine::transposed(offsets_[l], config_.feature_dim, config_.bits);
}

void BakedMap::build_model(engine::Model& model) const {
  const int L = config_.feature_levels, D = config_.feature_dim;
  model.reset(tree_, config_, decoder_.data(), true);
  for (int l = 0; l < L; ++l) {
    engine::Layer layer;
    layer.level = l;
    if (config_.mode == FeatureMode::kShine) {
      layer.source = engine::CodeSource::kFloatRows;
      layer.identity = true;
      layer.width = D;
      layer.table = features_[l].data();
    } else if (config_.mode == FeatureMode::kVq) {
      layer.source = engine::CodeSource::kCodebookIndex;
      layer.identity = true;
      layer.width = D;
      layer.packed = codes_[l].data();
      layer.packed_size = codes_[l].size();
      layer.bits = config_.bits;
      layer.codebook = offsets_[l].data();
    } else {
      layer.source = engine::CodeSource::kPackedBits;
      layer.identity = false;
      layer.width = config_.bits;
      layer.packed = codes_[l].data();
      layer.packed_size = codes_[l].size();
      layer.bits = config_.bits;
      layer.M = offsets_[l].data();
      layer.Mt = offsets_t_[l].data();
      layer.beta = bias_[l].data();
    }
    model.layers.push_back(layer);
  }
  if (config_.has_continuous()) model.layers.push_back(engine::continuous_layer(D, continuous_.data()));
}

void BakedMap::query_reference(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                               std::span<uint8_t> observed, bool with_gradient) const {
  if (tree_.levels() == 0) throw Error("BakedMap::query: empty map");
  engine::Model model;
  build_model(model);
  engine::evaluate(model, points, sdf, gradient, observed, with_gradient);
}

void BakedMap::query(std::span<const Vec3f> points, std::span<float> sdf, std::span<uint8_t> observed) const {
  if (const auto* fast = fast_query())
    fast->evaluate(points, sdf, {}, observed, false);
  else
    query_reference(points, sdf, {}, observed, false);
}

void BakedMap::query_gradient(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                              std::span<uint8_t> observed) const {
  if (const auto* fast = fast_query())
    fast->evaluate(points, sdf, gradient, observed, true);
  else
    query_reference(points, sdf, gradient, observed, true);
}

void BakedMap::for_each_leaf(const std::function<void(const Vec3i&)>& visit) const {
  if (tree_.levels() == 0) return;
  for (uint64_t key : tree_.voxel_keys(config_.feature_levels - 1)) visit(morton_decode(key));
}

}  // namespace dnmap
