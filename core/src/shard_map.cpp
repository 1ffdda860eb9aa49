#include "dnmap/shard_map.hpp"

#include <algorithm>

#include "dnmap/random.hpp"
#include "dnmap/types.hpp"

namespace dnmap {
namespace {

uint64_t fnv1a(const std::string& text) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char c : text) {
    h ^= c;
    h *= 0x100000001b3ull;
  }
  return h;
}

}  // namespace

uint64_t rendezvous_weight(const std::string& shard, const RegionKey& region) {
  const uint64_t key = (static_cast<uint64_t>(static_cast<uint32_t>(region.x)) << 32) |
                       static_cast<uint32_t>(region.y);
  return splitmix64(fnv1a(shard) ^ splitmix64(key));
}

ShardMap::ShardMap(std::vector<std::string> shards) : shards_(std::move(shards)) {
  if (shards_.size() > kMaxShards)
    throw Error("a shard map lists " + std::to_string(shards_.size()) + " shards, at most " +
                std::to_string(kMaxShards) + " are allowed");
  for (const auto& s : shards_) {
    if (s.empty()) throw Error("a shard map lists an empty shard id");
    if (s.size() > 64) throw Error("shard id '" + s.substr(0, 64) + "...' is longer than 64 bytes");
    if (s.find(',') != std::string::npos) throw Error("shard id '" + s + "' contains a comma");
  }
  std::sort(shards_.begin(), shards_.end());
  const auto dup = std::adjacent_find(shards_.begin(), shards_.end());
  if (dup != shards_.end()) throw Error("a shard map lists shard '" + *dup + "' twice");
}

ShardMap ShardMap::parse(const std::string& list) {
  std::vector<std::string> ids;
  const auto trim = [](std::string s) {
    const auto b = s.find_first_not_of(" \t");
    if (b == std::string::npos) return std::string();
    return s.substr(b, s.find_last_not_of(" \t") - b + 1);
  };
  if (trim(list).empty()) return {};
  size_t start = 0;
  while (true) {
    const size_t comma = list.find(',', start);
    ids.push_back(trim(list.substr(start, comma == std::string::npos ? std::string::npos : comma - start)));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return ShardMap(std::move(ids));
}

bool ShardMap::contains(const std::string& shard) const {
  return std::binary_search(shards_.begin(), shards_.end(), shard);
}

std::vector<std::string> ShardMap::ranked(const RegionKey& region) const {
  std::vector<std::pair<uint64_t, const std::string*>> w;
  w.reserve(shards_.size());
  for (const auto& s : shards_) w.emplace_back(rendezvous_weight(s, region), &s);
  std::sort(w.begin(), w.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first > b.first : *a.second < *b.second;
  });
  std::vector<std::string> out;
  out.reserve(w.size());
  for (const auto& [weight, id] : w) out.push_back(*id);
  return out;
}

std::string ShardMap::owner(const RegionKey& region) const {
  const std::string* best = nullptr;
  uint64_t best_w = 0;
  for (const auto& s : shards_) {  // sorted: on a tie the first id wins, as in ranked()
    const uint64_t w = rendezvous_weight(s, region);
    if (!best || w > best_w) best = &s, best_w = w;
  }
  return best ? *best : std::string();
}

std::vector<std::string> ShardMap::holders(const RegionKey& region, size_t replicas) const {
  auto out = ranked(region);
  if (out.size() > replicas) out.resize(replicas);
  return out;
}

bool ShardMap::owns(const std::string& shard, const RegionKey& region) const {
  return !sharded() || owner(region) == shard;
}

std::vector<std::string> ShardMap::owners(const std::vector<RegionKey>& regions) const {
  std::vector<std::string> out;
  if (!sharded()) return out;
  for (const auto& r : regions) out.push_back(owner(r));
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

std::string ShardMap::to_string() const {
  std::string out;
  for (const auto& s : shards_) out += (out.empty() ? "" : ",") + s;
  return out;
}

}  // namespace dnmap
