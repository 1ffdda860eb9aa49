#pragma once
// One region's tile while the server maps: its neural map (octree over the region plus its margin),
// the replay buffer of the region's ray samples, and its trainer. Submaps add samples and voxels;
// each update trains a few hundred iterations against the frozen shared model, then bakes.
#include <functional>
#include <memory>
#include <random>

#include "dnmap/baked_map.hpp"
#include "dnmap/neural_map.hpp"
#include "dnmap/ray_sampler.hpp"
#include "dnmap/region_grid.hpp"
#include "dnmap/submap.hpp"
#include "dnmap/trainer.hpp"

namespace dnmap::server {

struct RegionTrainingConfig {
  ModelConfig model;
  TrainConfig train;  // batch, learning rate, Eikonal weight; freeze_shared is forced on for tiles
  PreprocessConfig preprocess;
  SamplingConfig sampling;
  size_t max_samples = 2'000'000;  // replay buffer bound per region (reservoir sampling beyond it)
};

// What a region's trainer learns from, kept in the store so that an evicted trainer is rebuilt with the
// same data (server/trainer_cache.hpp) and absorbed submaps can be pruned (docs/operations.md).
struct RegionReplay {
  SampleSet samples;        // the reservoir: a uniform sample of every sample the region was offered
  uint64_t seen = 0;        // samples offered so far (the reservoir's denominator)
  uint64_t iterations = 0;  // training steps the trainer had run
};

// Preprocessing and ray sampling of one submap in the map frame (the same as the offline pipeline).
SampleSet sample_submap(const Submap& submap, const PreprocessConfig& preprocess,
                        const SamplingConfig& sampling);

// A submap's samples split by region: for each region, the samples inside its box with margin (the ones
// RegionTrainer::add_samples keeps), in the submap's order.
using RegionSamples = std::vector<std::pair<RegionKey, SampleSet>>;
RegionSamples split_by_region(const SampleSet& samples, const std::vector<RegionKey>& regions,
                              const RegionGrid& grid);

class RegionTrainer {
 public:
  // `shared` (decoder + component sets) is applied and frozen; null trains everything (bootstrap).
  RegionTrainer(const RegionKey& region, const Aabb& box, const RegionTrainingConfig& config,
                const SharedModel* shared);

  // Keeps the samples inside the region's box (x-y, with margin) and allocates their voxels.
  // Returns how many samples were offered to the replay (inside the box).
  // Replay policy: the first max_samples are kept; beyond that each new sample replaces a uniformly
  // drawn one with probability max_samples / seen (reservoir sampling, Vitter's algorithm R), so the
  // replay stays a uniform sample of everything the region saw, and its size never exceeds max_samples.
  size_t add_samples(const SampleSet& samples);
  // The replay and the step count (what the store keeps of an evicted trainer).
  RegionReplay replay() const { return {samples_, seen_, iterations_}; }
  // A fresh trainer takes a stored replay: its samples (at most max_samples are kept) and their voxels.
  // Training steps are not restored (the caller trains the rebuilt map up to replay.iterations).
  void restore(const RegionReplay& replay);
  struct Run {
    double loss = 0.0;  // the mean loss of the last step
    int steps = 0;      // steps run: `iterations` unless it yielded
  };
  // Trains `iterations` steps. `on_step` (optional) runs after every step (the server counts its training
  // rate with it). `yield` (optional) is asked every kYieldSlice steps: when it returns true the run stops
  // there, so a long refinement gives way to new submaps within a fraction of a second.
  Run train(int iterations, const std::function<void()>& on_step = {}, const std::function<bool()>& yield = {});
  static constexpr int kYieldSlice = 50;
  BakedMap bake() const { return dnmap::bake(*map_); }
  // Trainer::set_codes_frozen for the calls that follow.
  void set_codes_frozen(bool frozen) { trainer_->set_codes_frozen(frozen); }

  const RegionKey& region() const { return region_; }
  NeuralMap& map() { return *map_; }
  size_t num_samples() const { return samples_.size(); }
  uint64_t iterations() const { return iterations_; }

 private:
  RegionKey region_;
  Aabb box_;
  RegionTrainingConfig config_;
  std::unique_ptr<NeuralMap> map_;
  std::unique_ptr<Trainer> trainer_;
  SampleSet samples_;
  bool samples_changed_ = false;
  uint64_t seen_ = 0;  // samples offered so far (reservoir)
  uint64_t iterations_ = 0;
  std::mt19937_64 rng_;
};

}  // namespace dnmap::server
