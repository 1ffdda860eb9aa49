#include "dnmap/server/region_trainer.hpp"

#include <algorithm>

namespace dnmap::server {

SampleSet sample_submap(const Submap& submap, const PreprocessConfig& preprocess,
                        const SamplingConfig& sampling) {
  Scan scan;
  scan.pose = submap.pose();
  scan.frame = static_cast<int>(submap.sequence & 0x7fffffff);  // seeds the sampler: re-sampling is identical
  scan.points = submap.points;
  SampleSet out;
  RaySampler(sampling).sample(dnmap::preprocess(scan, preprocess), out);
  return out;
}

namespace {

bool in_box(const RaySample& s, const Aabb& box) {
  return s.x >= box.min.x() && s.x < box.max.x() && s.y >= box.min.y() && s.y < box.max.y();
}

}  // namespace

RegionSamples split_by_region(const SampleSet& samples, const std::vector<RegionKey>& regions,
                              const RegionGrid& grid) {
  RegionSamples out;
  std::vector<Aabb> boxes;
  out.reserve(regions.size());
  for (const auto& region : regions) {
    out.emplace_back(region, SampleSet{});
    boxes.push_back(grid.bounds_with_margin(region));
  }
  // One pass: a sample can only lie in the boxes of the regions whose keys span its position +- the
  // margin (a little more, so that rounding never leaves one out); the box test decides.
  const double reach = grid.margin() + 0.1;
  auto each = [&](auto&& take) {
    for (const auto& s : samples) {
      const RegionKey lo = grid.key_of(s.x - reach, s.y - reach), hi = grid.key_of(s.x + reach, s.y + reach);
      for (size_t k = 0; k < regions.size(); ++k) {
        const RegionKey& r = regions[k];
        if (r.x >= lo.x && r.x <= hi.x && r.y >= lo.y && r.y <= hi.y && in_box(s, boxes[k])) take(k, s);
      }
    }
  };
  std::vector<size_t> counts(regions.size(), 0);
  each([&](size_t k, const RaySample&) { ++counts[k]; });  // sized first: no regrowing of large sets
  for (size_t k = 0; k < regions.size(); ++k) out[k].second.reserve(counts[k]);
  each([&](size_t k, const RaySample& s) { out[k].second.push_back(s); });
  return out;
}

RegionTrainer::RegionTrainer(const RegionKey& region, const Aabb& box, const RegionTrainingConfig& config,
                             const SharedModel* shared)
    : region_(region),
      box_(box),
      config_(config),
      rng_(config.model.seed ^ (uint64_t(uint32_t(region.x)) << 32 | uint32_t(region.y))) {
  ModelConfig mc = config_.model;
  mc.seed ^= std::hash<int64_t>{}((int64_t{region.x} << 32) ^ int64_t{region.y});
  map_ = std::make_unique<NeuralMap>(mc);
  TrainConfig tc = config_.train;
  if (shared) {
    map_->set_shared_model(*shared);
    tc.freeze_shared = true;
  }
  trainer_ = std::make_unique<Trainer>(*map_, tc);
}

size_t RegionTrainer::add_samples(const SampleSet& samples) {
  std::vector<Vec3f> surface;
  surface.reserve(samples.size());
  // Grow the reservoir geometrically up to its bound, not by push_back's copies a submap at a time.
  if (const size_t want = std::min(config_.max_samples, samples_.size() + samples.size()); want > samples_.capacity()) {
    samples_.reserve(std::min(config_.max_samples, std::max(want, 2 * samples_.capacity())));
    samples_changed_ = true;  // moved: the trainer reads the reservoir in place (use_samples)
  }
  size_t kept = 0;
  for (const auto& s : samples) {
    if (!in_box(s, box_)) continue;
    ++kept;
    if (s.near_surface) surface.push_back(s.position());
    ++seen_;
    if (samples_.size() < config_.max_samples) {
      samples_.push_back(s);
    } else {
      // Reservoir sampling keeps a uniform sample of everything the region has seen.
      const uint64_t j = std::uniform_int_distribution<uint64_t>(0, seen_ - 1)(rng_);
      if (j < samples_.size()) samples_[j] = s;
    }
  }
  if (kept) samples_changed_ = true;  // before allocate, which may throw
  if (!surface.empty()) map_->allocate(surface);
  return kept;
}

void RegionTrainer::restore(const RegionReplay& replay) {
  if (!samples_.empty() || seen_ != 0) throw Error("a replay is restored into a fresh region trainer only");
  std::vector<Vec3f> surface;
  const size_t n = std::min(replay.samples.size(), config_.max_samples);
  samples_.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    const RaySample& s = replay.samples[i];
    if (!in_box(s, box_)) continue;  // a replay of other region geometry keeps only what fits
    samples_.push_back(s);
    if (s.near_surface) surface.push_back(s.position());
  }
  seen_ = std::max<uint64_t>(replay.seen, samples_.size());
  if (!surface.empty()) map_->allocate(surface);
  samples_changed_ = !samples_.empty();
}

RegionTrainer::Run RegionTrainer::train(int iterations, const std::function<void()>& on_step,
                                        const std::function<bool()>& yield) {
  if (samples_.empty()) throw Error("region has no samples to train on");
  if (samples_changed_) {
    trainer_->use_samples(samples_);  // in place: samples_ changes only in add_samples, which sets the flag
    samples_changed_ = false;
  }
  Run run;
  while (run.steps < iterations) {
    // Without `yield`, one call: the trainer's closing catch-up pass over every row runs once.
    const int slice = yield ? std::min(kYieldSlice, iterations - run.steps) : iterations - run.steps;
    const TrainStats stats = on_step ? trainer_->train(slice, [&](const TrainStats&) { on_step(); })
                                     : trainer_->train(slice);
    run.loss = stats.loss;
    run.steps += slice;
    iterations_ += static_cast<uint64_t>(slice);
    if (yield && run.steps < iterations && yield()) break;
  }
  return run;
}

}  // namespace dnmap::server
