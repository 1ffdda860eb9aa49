#pragma once
// A map with a bound on its entries that evicts the least recently used one. The server keeps its region
// trainers in one (server.max_trainers): an evicted trainer hands its replay to the store, and the region is
// rebuilt from the store when it is needed again (docs/operations.md, "Trainers and memory").
// Not thread-safe (the training thread owns it).
#include <cstddef>
#include <cstdint>
#include <functional>
#include <list>
#include <map>
#include <stdexcept>
#include <utility>
#include <vector>

namespace dnmap::server {

template <class Key, class Value>
class LruCache {
 public:
  // Called with an entry just before it is dropped to make room; it must not touch the cache.
  using Evict = std::function<void(const Key&, Value&)>;

  LruCache(size_t capacity, Evict on_evict) : capacity_(capacity), on_evict_(std::move(on_evict)) {
    if (capacity_ == 0) throw std::invalid_argument("an LRU cache holds at least one entry");
  }

  // The entry of `key`, now the most recently used; a new one (value-initialised) when absent, made after
  // the least recently used entries beyond capacity - 1 were evicted (never `key`'s own).
  Value& operator[](const Key& key) {
    if (auto it = index_.find(key); it != index_.end()) {
      order_.splice(order_.begin(), order_, it->second);
      return it->second->second;
    }
    while (index_.size() >= capacity_) evict_oldest();
    order_.emplace_front(key, Value{});
    index_.emplace(key, order_.begin());
    return order_.front().second;
  }
  // The entry of `key` or null, without counting as a use.
  Value* find(const Key& key) {
    const auto it = index_.find(key);
    return it == index_.end() ? nullptr : &it->second->second;
  }
  const Value* find(const Key& key) const {
    const auto it = index_.find(key);
    return it == index_.end() ? nullptr : &it->second->second;
  }
  // Drops every entry without evicting it (the callback is not called).
  void clear() {
    index_.clear();
    order_.clear();
  }
  size_t size() const { return index_.size(); }
  size_t capacity() const { return capacity_; }
  uint64_t evictions() const { return evictions_; }
  // Visits every entry (most recently used first) without counting as a use; `visit` must not add or
  // drop entries.
  template <class Visit>
  void for_each(Visit&& visit) {
    for (auto& [k, v] : order_) visit(k, v);
  }
  // The entry operator[] evicts first when the cache is full (the least recently used), or null.
  const Key* least_recent() const { return order_.empty() ? nullptr : &order_.back().first; }
  // The keys, most recently used first.
  std::vector<Key> keys() const {
    std::vector<Key> out;
    for (const auto& [k, v] : order_) out.push_back(k);
    return out;
  }

 private:
  void evict_oldest() {
    auto last = std::prev(order_.end());
    // Out of the index first: the callback sees an entry the cache no longer holds.
    index_.erase(last->first);
    std::pair<Key, Value> entry = std::move(*last);
    order_.erase(last);
    ++evictions_;
    if (on_evict_) on_evict_(entry.first, entry.second);
  }

  size_t capacity_;
  Evict on_evict_;
  std::list<std::pair<Key, Value>> order_;  // most recently used first
  std::map<Key, typename std::list<std::pair<Key, Value>>::iterator> index_;
  uint64_t evictions_ = 0;
};

}  // namespace dnmap::server
