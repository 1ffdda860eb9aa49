#include "dnmap/server/region_feeder.hpp"

#include <algorithm>

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

namespace dnmap::server {

RegionFeeder::RegionFeeder(size_t threads, size_t max_weight, int nice) : max_weight_(max_weight) {
  for (size_t i = 0; i < std::max<size_t>(1, threads); ++i)
    threads_.emplace_back([this, nice] {
      // Linux: a thread's nice value is its own (best effort: a refusal leaves the thread as it is).
      if (nice != 0) (void)setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), nice);
      run();
    });
}

RegionFeeder::~RegionFeeder() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
    queue_.clear();
    weight_ = 0;
  }
  changed_.notify_all();
  for (auto& t : threads_) t.join();
}

bool RegionFeeder::try_post(const RegionKey& region, Work work, size_t weight) {
  {
    std::lock_guard lock(mutex_);
    if (!queue_.empty() && weight_ + weight > max_weight_) return false;
    queue_.push_back({region, std::move(work), weight});
    weight_ += weight;
  }
  changed_.notify_all();
  return true;
}

std::vector<RegionFeeder::Work> RegionFeeder::claim(const RegionKey& region) {
  std::unique_lock lock(mutex_);
  // Meanwhile no thread starts another item of the region: the claim waits for one item at most.
  const auto claiming = claiming_.insert(region);
  changed_.wait(lock, [&] { return running_.count(region) == 0; });
  claiming_.erase(claiming);
  std::vector<Work> mine;
  for (auto it = queue_.begin(); it != queue_.end();) {
    if (it->region == region) {
      mine.push_back(std::move(it->work));
      weight_ -= it->weight;
      it = queue_.erase(it);
    } else {
      ++it;
    }
  }
  return mine;
}

void RegionFeeder::discard() {
  std::unique_lock lock(mutex_);
  queue_.clear();
  weight_ = 0;
  changed_.wait(lock, [&] { return running_.empty(); });
}

void RegionFeeder::drain() {
  std::unique_lock lock(mutex_);
  changed_.wait(lock, [&] { return queue_.empty() && running_.empty(); });
}

size_t RegionFeeder::queued() const {
  std::lock_guard lock(mutex_);
  return queue_.size();
}

size_t RegionFeeder::failures() const {
  std::lock_guard lock(mutex_);
  return failures_;
}

void RegionFeeder::run() {
  std::unique_lock lock(mutex_);
  while (true) {
    // The first queued item of a region no other thread is working on: the earliest of its region.
    auto next = queue_.end();
    changed_.wait(lock, [&] {
      if (stop_) return true;
      next = std::find_if(queue_.begin(), queue_.end(),
                          [&](const Item& i) { return running_.count(i.region) == 0 && claiming_.count(i.region) == 0; });
      return next != queue_.end();
    });
    if (stop_) return;
    Item item = std::move(*next);
    queue_.erase(next);
    weight_ -= item.weight;
    const auto running = running_.insert(item.region);
    lock.unlock();
    bool failed = false;
    try {
      item.work();
    } catch (...) {
      failed = true;
    }
    item.work = nullptr;  // what it holds is released outside the lock
    lock.lock();
    running_.erase(running);
    if (failed) ++failures_;
    changed_.notify_all();
  }
}

}  // namespace dnmap::server
