#pragma once
// The trainable neural map (paper Sec. 4): a sparse feature octree whose corners hold composition logits
// (dnmap modes), codebook logits (vq) or features (shine), per-level component sets, low-resolution
// continuous embeddings at the coarsest level (dnmap), and the decoder MLP. Every parameter trains.
//
// Output convention: the decoder's output y is the SDF in units of s (ModelConfig::sigma); the public
// query returns metric SDF d = s * y, positive in free space. Training labels (RaySample::sdf, positive
// behind the surface) are converted once in the loss: target = sigmoid(-label / s).
#include <cstdint>
#include <filesystem>
#include <functional>
#include <new>
#include <random>
#include <span>
#include <string>
#include <vector>

#include "dnmap/feature_octree.hpp"
#include "dnmap/model_config.hpp"
#include "dnmap/sdf_field.hpp"

namespace dnmap {

namespace engine {
struct Model;
}

// Allocates on 64-byte boundaries: an 8-float table row then fills half a cache line, never straddling two
// (the trainer's hot loops are bound by the cache lines they touch per row).
template <typename T>
struct CacheLineAllocator {
  using value_type = T;
  static constexpr std::align_val_t kAlign{64};
  CacheLineAllocator() = default;
  template <typename U>
  CacheLineAllocator(const CacheLineAllocator<U>&) {}
  T* allocate(size_t n) { return static_cast<T*>(::operator new(n * sizeof(T), kAlign)); }
  void deallocate(T* p, size_t) { ::operator delete(p, kAlign); }
  template <typename U>
  bool operator==(const CacheLineAllocator<U>&) const {
    return true;
  }
};
template <typename T>
using AlignedVector = std::vector<T, CacheLineAllocator<T>>;
struct Composition;

// The parts of a map that can be shared by many maps (a pre-trained global model): the decoder and the
// per-level component sets. Serialisable; applied to maps of the same mode, D, B, levels and H.
struct SharedModel {
  FeatureMode mode = FeatureMode::kDnmap;
  int feature_levels = 0, feature_dim = 0, bits = 0, hidden_dim = 0;
  Interpolation interpolation = Interpolation::kTrilinear;  // the decoder was trained on these features
  std::vector<float> decoder;
  std::vector<std::vector<float>> components;  // per level, ModelConfig::component_size() floats

  std::vector<uint8_t> encode() const;
  // Throws dnmap::Error on a truncated or corrupt buffer (CRC32C checked).
  static SharedModel decode(std::span<const uint8_t> bytes);
};

class NeuralMap : public SdfField {
 public:
  explicit NeuralMap(const ModelConfig& config);

  const ModelConfig& config() const { return config_; }
  const FeatureOctree& octree() const { return tree_; }

  // Allocates the voxels holding these (near-surface) points at every level; new corner rows are
  // initialised from the map's random stream, existing ones are untouched (maps grow incrementally).
  void allocate(std::span<const Vec3f> surface_points);
  size_t num_voxels(int level) const { return tree_.num_voxels(level); }
  size_t num_corners(int level) const { return tree_.num_corners(level); }

  void query(std::span<const Vec3f> points, std::span<float> sdf, std::span<uint8_t> observed) const override;
  void query_gradient(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                      std::span<uint8_t> observed) const override;
  float leaf_size() const override { return config_.leaf_size; }
  void for_each_leaf(const std::function<void(const Vec3i&)>& visit) const override;

  // The query feature z (Eq. 6) of each point, n x D row-major; `efficient` picks Eq. 14 or the basic
  // per-corner composition (they agree to float rounding).
  void features(std::span<const Vec3f> points, std::span<float> z, bool efficient) const;

  // Every trainable parameter as a named group. Names and layouts:
  //   "decoder"          ModelConfig::decoder_size() floats (layout in ModelConfig)
  //   "components.<l>"   ModelConfig::component_size() floats of level l (layout in ModelConfig)
  //   "table.<l>"        num_corners(l) x table_width() floats (logits or features), row = corner
  //   "continuous"       num_corners(0) x D floats (dnmap only)
  struct ParamGroup {
    std::string name;
    std::span<float> values;
    int row_width = 0;    // > 0: a per-corner table (sparse updates); 0: a dense group
    bool shared = false;  // part of the SharedModel (frozen with TrainConfig::freeze_shared)
  };
  std::vector<ParamGroup> parameters();

  SharedModel shared_model() const;
  // Throws dnmap::Error when the shared model's mode, D, B, levels or H differ from this map's.
  void set_shared_model(const SharedModel& shared);

  std::span<const float> decoder() const { return decoder_; }
  std::span<const float> components(int level) const { return components_[level]; }
  std::span<const float> table(int level) const { return tables_[level]; }
  std::span<const float> continuous() const { return continuous_; }

  // Internal: the evaluation view (used by the trainer and bake). `comp` owns the derived M and beta.
  void build_model(Composition& comp, engine::Model& model, bool efficient) const;

 private:
  ModelConfig config_;
  FeatureOctree tree_;
  std::mt19937_64 rng_;
  std::vector<float> decoder_;
  std::vector<std::vector<float>> components_;
  std::vector<AlignedVector<float>> tables_;
  AlignedVector<float> continuous_;
};

// A SharedModel in its own file (magic, version, CRC32C); load throws dnmap::Error naming the file.
void save_shared_model(const std::filesystem::path& path, const SharedModel& shared);
SharedModel load_shared_model(const std::filesystem::path& path);

// Derived composition per level: e_k = M code_k + beta (for dnmap: M = W1 - W0, beta = e'_b + W0 1).
struct Composition {
  std::vector<std::vector<float>> M, Mt, beta;  // Mt = M transposed, for the fixed-size kernels
};

// Throws dnmap::Error when `shared` cannot serve maps of `config`: another mode, D, B, levels, H or
// interpolation, or parameter counts that differ from the config's.
void check_shared_model(const SharedModel& shared, const ModelConfig& config);
// One level's component set collapsed to e_k = M code_k + beta: M (D x B) and beta (D) for the decomposed
// modes (Eq. 8; Eq. 11/13: M = W1 - W0, beta = e'_b + W0 1), vq's codebook transposed (D x 2^B) with no
// beta, nothing for shine. What the trainer evaluates and what bake() stores.
void compose_components(const ModelConfig& config, std::span<const float> components, std::vector<float>& M,
                        std::vector<float>& beta);

}  // namespace dnmap
