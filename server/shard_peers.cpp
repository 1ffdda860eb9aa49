#include "dnmap/server/shard_peers.hpp"

#include <algorithm>
#include <chrono>
#include <cstdlib>

namespace dnmap::server {

std::map<std::string, uint64_t> parse_handoffs(const std::string& text) {
  std::map<std::string, uint64_t> out;
  size_t start = 0;
  while (start < text.size() && out.size() < ShardMap::kMaxShards) {
    size_t end = text.find(',', start);
    if (end == std::string::npos) end = text.size();
    const std::string entry = text.substr(start, end - start);
    const size_t colon = entry.rfind(':');
    if (colon != std::string::npos && colon > 0 && colon + 1 < entry.size() && colon <= 64 &&
        entry.find_first_not_of("0123456789", colon + 1) == std::string::npos && entry.size() - colon <= 20)
      out[entry.substr(0, colon)] = std::strtoull(entry.c_str() + colon + 1, nullptr, 10);
    start = end + 1;
  }
  return out;
}

std::string format_handoffs(const std::map<std::string, uint64_t>& pending) {
  std::string out;
  for (const auto& [shard, n] : pending)
    if (n > 0) out += (out.empty() ? "" : ",") + shard + ":" + std::to_string(n);
  return out;
}

ShardPeers::ShardPeers(std::string self, ShardMap map, size_t replicas, double liveliness_s, Clock clock)
    : self_(std::move(self)),
      map_(std::move(map)),
      replicas_(std::max<size_t>(1, std::min(replicas, std::max<size_t>(1, map_.shards().size())))),
      liveliness_s_(liveliness_s),
      clock_(std::move(clock)) {
  if (!clock_)
    clock_ = [] {
      return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
    };
  started_ = clock_();
}

void ShardPeers::heard(const std::string& id, bool caught_up, const std::string& handoffs) {
  if (id == self_ || !map_.contains(id)) return;
  std::set<std::string> pending;
  for (const auto& [shard, n] : parse_handoffs(handoffs))
    if (n > 0) pending.insert(shard);
  std::lock_guard lock(mutex_);
  Peer& p = peers_[id];
  p.heard = clock_();
  p.ever = true;
  p.caught_up = caught_up;
  p.pending_for = std::move(pending);
}

bool ShardPeers::up_locked(const std::string& id, double now) const {
  if (id == self_) return true;
  const auto it = peers_.find(id);
  // Not heard yet: up while this shard has listened for less than liveliness_s (discovery across hosts
  // takes a while; counting the others down at start would take submaps alone that they would store too).
  if (it == peers_.end() || !it->second.ever) return now - started_ < liveliness_s_;
  return now - it->second.heard <= liveliness_s_;
}

bool ShardPeers::up(const std::string& id) const {
  std::lock_guard lock(mutex_);
  return up_locked(id, clock_());
}

bool ShardPeers::holds(const RegionKey& region) const {
  if (!map_.sharded()) return true;
  const auto h = holders(region);
  return std::find(h.begin(), h.end(), self_) != h.end();
}

std::vector<std::string> ShardPeers::must_hold(const RegionKey& region) const {
  const auto all = holders(region);
  if (!replicated()) return all;
  std::lock_guard lock(mutex_);
  const double now = clock_();
  std::vector<std::string> live;
  for (const auto& h : all)
    if (up_locked(h, now)) live.push_back(h);
  return live.empty() ? all : live;
}

std::vector<std::string> ShardPeers::down(const RegionKey& region) const {
  std::vector<std::string> out;
  if (!replicated()) return out;
  std::lock_guard lock(mutex_);
  const double now = clock_();
  for (const auto& h : holders(region))
    if (!up_locked(h, now)) out.push_back(h);
  return out;
}

bool ShardPeers::caught_up_locked(double now) const {
  if (!replicated()) return true;
  if (now - started_ < liveliness_s_) return false;
  for (const auto& [id, p] : peers_)
    if (up_locked(id, now) && p.pending_for.count(self_)) return false;
  return true;
}

bool ShardPeers::caught_up() const {
  std::lock_guard lock(mutex_);
  return caught_up_locked(clock_());
}

std::string ShardPeers::server_of(const RegionKey& region) const {
  if (!map_.sharded()) return self_;
  if (!replicated()) return map_.owner(region);
  std::lock_guard lock(mutex_);
  const double now = clock_();
  for (const auto& h : holders(region)) {
    if (h == self_) {
      if (caught_up_locked(now)) return h;
      continue;
    }
    const auto it = peers_.find(h);  // not heard yet: not known to be caught up
    if (it != peers_.end() && it->second.ever && it->second.caught_up && up_locked(h, now)) return h;
  }
  return {};
}

}  // namespace dnmap::server
