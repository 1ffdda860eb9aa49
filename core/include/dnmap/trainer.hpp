#pragma once
// Training of a NeuralMap (paper Sec. 3-4): BCE on sigmoid-squashed SDF (Eq. 3) plus the Eikonal term on
// near-surface samples (Eq. 4-5), Adam over every parameter, batches drawn uniformly with replacement.
// Deterministic for a given seed: results do not depend on the thread count (fixed chunks, ordered
// reductions, row-owned scatter).
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <vector>

#include "dnmap/neural_map.hpp"
#include "dnmap/random.hpp"
#include "dnmap/sample.hpp"

namespace dnmap {

struct TrainConfig {
  int iterations = 20000;
  int batch = 8192;
  float lr = 0.01f;
  int lr_drop_iteration = 10000;
  float lr_drop_factor = 0.1f;
  float weight_decay = 1e-7f;   // L2 on the decoder only (Adam's coupled decay, as torch.optim.Adam)
  float eikonal_weight = 0.1f;  // lambda of Eq. 5
  bool freeze_shared = false;   // keep the decoder and component sets fixed (shared pre-trained model)
  int threads = 0;              // 0 = OpenMP default
  uint64_t seed = 1;            // batch sampling
  float beta1 = 0.9f, beta2 = 0.99f, eps = 1e-15f;

  // Throws dnmap::Error naming the field.
  void validate() const;
};

struct TrainStats {
  double loss = 0;          // sdf_loss + eikonal_weight * eikonal_loss
  double sdf_loss = 0;      // mean BCE over the batch
  double eikonal_loss = 0;  // mean (||grad SDF|| - 1)^2 over the batch's near-surface samples
  int iteration = 0;        // iterations completed
};

class Trainer {
 public:
  Trainer(NeuralMap& map, const TrainConfig& config);
  ~Trainer();
  Trainer(const Trainer&) = delete;
  Trainer& operator=(const Trainer&) = delete;

  // Copies the samples; batches are drawn from them. Throws if empty or not finite.
  void set_samples(std::span<const RaySample> samples);
  // Draws batches from the caller's samples in place, without a copy: they must stay alive and unchanged
  // until the next set_samples() / use_samples() (a tile server's region reservoir, which can hold
  // millions). Throws if empty or not finite.
  void use_samples(std::span<const RaySample> samples);

  // One Adam step on a batch drawn from the samples. Every step()/train() returns with every parameter
  // exactly where dense Adam would have put it (rows the batches did not touch keep moving by their
  // momentum; they are brought up to date lazily, in closed form).
  TrainStats step();
  // Runs `iterations` steps (negative: TrainConfig::iterations); `progress` (optional) sees every step's
  // statistics (the map itself is brought fully up to date when train() returns).
  TrainStats train(int iterations = -1, const std::function<void(const TrainStats&)>& progress = {});
  // One Adam step per explicit batch, in order (instead of drawn batches). Throws if a batch is empty.
  TrainStats train_on(std::span<const std::vector<RaySample>> batches);
  int iteration() const { return iteration_; }
  // Keeps every level's table (composition or codebook logits; shine features) where it is in the steps
  // that follow, while the continuous rows and (unless freeze_shared) the shared model train: a tile
  // server's first update of new submaps then changes no code (what clients receive stays small; the
  // refinement trains the codes). Frozen rows neither move nor age: their Adam state resumes where it
  // stood when they are thawed. Takes effect from the next step.
  void set_codes_frozen(bool frozen);
  bool codes_frozen() const;

  // Loss of an explicit batch and its gradient w.r.t. every parameter group (NeuralMap::parameters()
  // order, dense, same sizes), without updating anything. Logit gradients use the straight-through
  // estimator (Eq. 12); vq logits the softmax Jacobian.
  TrainStats loss_and_gradient(std::span<const RaySample> batch, std::vector<std::vector<float>>& gradient);

 private:
  struct State;
  // Loss and gradients of a batch; with `update`, also one Adam step on every parameter.
  TrainStats compute(std::span<const RaySample> batch, bool update);
  TrainStats draw_and_update();
  TrainStats update_with(std::span<const RaySample> batch);
  // Brings every table row that the last batches skipped up to the current iteration.
  void catch_up_all();
  NeuralMap& map_;
  TrainConfig config_;
  std::vector<RaySample> owned_;      // set_samples' copy
  std::span<const RaySample> samples_;  // what batches are drawn from: owned_ or the caller's
  std::vector<RaySample> batch_, drawn_;
  std::vector<uint64_t> indices_;
  SplitMix64 rng_;  // the batch draws
  int iteration_ = 0;
  std::unique_ptr<State> state_;
};

}  // namespace dnmap
