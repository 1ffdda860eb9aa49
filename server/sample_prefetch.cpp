#include "dnmap/server/sample_prefetch.hpp"

#include <algorithm>

namespace dnmap::server {

SamplePrefetch::SamplePrefetch(Sampler sampler, size_t capacity) : sampler_(std::move(sampler)), capacity_(capacity) {
  if (capacity_ > 0) worker_ = std::thread([this] { work(); });
}

SamplePrefetch::~SamplePrefetch() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  changed_.notify_all();
  if (worker_.joinable()) worker_.join();
}

bool SamplePrefetch::drop_oldest_locked() {
  // Ready results go first (they hold the memory); then the oldest queued submap.
  while (!ready_order_.empty()) {
    const SubmapKey key = ready_order_.front();
    ready_order_.pop_front();
    if (ready_.erase(key) > 0) {
      ++stats_.dropped;
      return true;
    }
  }
  if (queue_.empty()) return false;
  queue_.pop_front();
  ++stats_.dropped;
  return true;
}

void SamplePrefetch::offer(const SubmapKey& key, std::shared_ptr<const Submap> submap) {
  if (capacity_ == 0 || !submap) return;
  {
    std::lock_guard lock(mutex_);
    if (stop_ || ready_.count(key) || busy_ == key ||
        std::any_of(queue_.begin(), queue_.end(), [&](const auto& q) { return q.first == key; }))
      return;
    ++stats_.offered;
    while (queue_.size() + ready_.size() + (busy_ ? 1 : 0) >= capacity_ && drop_oldest_locked()) {
    }
    queue_.emplace_back(key, std::move(submap));
  }
  changed_.notify_all();
}

std::shared_ptr<const SamplePrefetch::Sampled> SamplePrefetch::take(const SubmapKey& key) {
  std::unique_lock lock(mutex_);
  changed_.wait(lock, [&] { return busy_ != key; });  // being sampled now: it is nearly done
  if (auto it = ready_.find(key); it != ready_.end()) {
    auto samples = std::move(it->second);
    ready_.erase(it);
    std::erase(ready_order_, key);
    ++stats_.hits;
    return samples;
  }
  std::erase_if(queue_, [&](const auto& q) { return q.first == key; });
  ++stats_.misses;
  return nullptr;
}

SamplePrefetch::Stats SamplePrefetch::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

void SamplePrefetch::work() {
  std::unique_lock lock(mutex_);
  while (true) {
    changed_.wait(lock, [&] { return stop_ || !queue_.empty(); });
    if (stop_) return;
    auto [key, submap] = std::move(queue_.front());
    queue_.pop_front();
    busy_ = key;
    lock.unlock();
    std::shared_ptr<const Sampled> samples;
    try {
      samples = std::make_shared<const Sampled>(Sampled{sampler_(key, *submap), submap->stamp});
    } catch (const std::exception&) {
      // The training thread samples it again and reports the error there.
    }
    submap.reset();
    lock.lock();
    busy_.reset();
    if (samples) {
      ++stats_.sampled;
      ready_[key] = std::move(samples);
      ready_order_.push_back(key);
    }
    changed_.notify_all();
  }
}

}  // namespace dnmap::server
