#pragma once
// Work on regions done on background threads while the training thread goes on: the server's update of
// one region hands the other regions' shares of its submaps to a RegionFeeder (docs/architecture.md). A
// region's items run in the order they were posted and never two at once; different regions' items run in
// parallel. Before the training thread touches a region's trainer itself it claims the region: that waits
// for the region's running item and hands back the ones still queued, for the caller to run.
//
// Bounded: at most `max_weight` (the items' weights, the server's samples) queued; try_post refuses beyond
// it and the caller runs the work itself.
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include "dnmap/region_grid.hpp"

namespace dnmap::server {

class RegionFeeder {
 public:
  // Work must not throw (an exception that escapes is swallowed and counted in failures()).
  using Work = std::function<void()>;

  // `nice` > 0 runs the threads at that nice value (Linux; 0: as the caller's): they use what the threads
  // on the critical path leave.
  RegionFeeder(size_t threads, size_t max_weight, int nice = 0);
  ~RegionFeeder();  // queued work is dropped, running work finishes
  RegionFeeder(const RegionFeeder&) = delete;
  RegionFeeder& operator=(const RegionFeeder&) = delete;

  // Queues `work` for `region` unless that would put more than max_weight in the queue (false: nothing was
  // queued). An item heavier than max_weight alone is queued when the queue is empty.
  bool try_post(const RegionKey& region, Work work, size_t weight);
  // Waits until no item of `region` runs (none is started meanwhile), then removes its queued items and
  // returns them in order.
  std::vector<Work> claim(const RegionKey& region);
  // Drops every queued item and waits for the running ones.
  void discard();
  // Waits until nothing is queued or running.
  void drain();

  size_t queued() const;
  size_t failures() const;

 private:
  struct Item {
    RegionKey region;
    Work work;
    size_t weight;
  };
  void run();

  size_t max_weight_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<Item> queue_;
  size_t weight_ = 0;
  std::multiset<RegionKey> running_;
  std::multiset<RegionKey> claiming_;  // regions a claim waits for: their queued items are not started
  size_t failures_ = 0;
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace dnmap::server
