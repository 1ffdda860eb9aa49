#pragma once
// Ray samples of accepted submaps, computed on a worker thread as the submaps arrive and already split by
// the regions each submap touches. Sampling a 64-beam scan (preprocess, then a surface and free-space
// samples per ray) and splitting it cost about as much as a first tile update trains, and they used to run
// on the training thread before every update: here they run on the other core while the trainer trains,
// and the training thread finds each region's samples ready.
//
// Bounded: at most `capacity` submaps are queued or held ready; beyond that the oldest is dropped and the
// training thread samples that submap itself (sampling is deterministic per submap, so the result is the
// same either way).
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include "dnmap/ray_sampler.hpp"
#include "dnmap/server/region_trainer.hpp"
#include "dnmap/server/store.hpp"
#include "dnmap/submap.hpp"

namespace dnmap::server {

class SamplePrefetch {
 public:
  using Sampler = std::function<RegionSamples(const SubmapKey&, const Submap&)>;
  struct Sampled {
    RegionSamples regions;  // the samples of each region the submap touches
    double stamp = 0.0;     // the submap's
  };
  struct Stats {
    uint64_t offered = 0, sampled = 0, hits = 0, misses = 0, dropped = 0;
  };

  // capacity 0: no worker, every take() misses.
  SamplePrefetch(Sampler sampler, size_t capacity);
  ~SamplePrefetch();
  SamplePrefetch(const SamplePrefetch&) = delete;
  SamplePrefetch& operator=(const SamplePrefetch&) = delete;

  // Thread-safe. Queues an accepted submap for sampling.
  void offer(const SubmapKey& key, std::shared_ptr<const Submap> submap);
  // The samples of `key`, removed from the cache: at once when ready, after the worker finishes when it
  // is sampling it now; nullptr when it was never offered, was dropped, failed, or is still queued (then
  // it leaves the queue: the caller samples it itself rather than wait behind the others).
  std::shared_ptr<const Sampled> take(const SubmapKey& key);
  Stats stats() const;

 private:
  void work();
  bool drop_oldest_locked();  // false: nothing left to drop

  Sampler sampler_;
  size_t capacity_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<std::pair<SubmapKey, std::shared_ptr<const Submap>>> queue_;
  std::map<SubmapKey, std::shared_ptr<const Sampled>> ready_;
  std::deque<SubmapKey> ready_order_;  // oldest first, for dropping
  std::optional<SubmapKey> busy_;      // being sampled now
  bool stop_ = false;
  Stats stats_;
  std::thread worker_;
};

}  // namespace dnmap::server
