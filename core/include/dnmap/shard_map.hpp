#pragma once
// Which server process (shard) owns which region of the world: rendezvous (highest random weight)
// hashing of the region key against every shard id, computed the same way by every process that
// knows the shard list (the servers from their configuration, robots from the status topic).
// docs/scaling.md explains the assignment and what it moves when a shard is added or removed.
#include <cstdint>
#include <string>
#include <vector>

#include "dnmap/region_grid.hpp"

namespace dnmap {

// The weight of `shard` for `region`: a 64-bit hash of both (FNV-1a of the id, mixed with the region
// key by the splitmix64 finaliser), the same on every platform and in every process.
uint64_t rendezvous_weight(const std::string& shard, const RegionKey& region);

class ShardMap {
 public:
  // Unsharded: one server owns every region.
  ShardMap() = default;
  // The shards by id (order does not matter: kept sorted). Throws dnmap::Error for an empty id, an id
  // of more than 64 bytes, a repeated id or more than kMaxShards shards.
  explicit ShardMap(std::vector<std::string> shards);
  // "a,b,c" (spaces around the commas allowed; empty: unsharded); the same errors as above.
  static ShardMap parse(const std::string& list);

  static constexpr size_t kMaxShards = 256;

  bool sharded() const { return !shards_.empty(); }
  const std::vector<std::string>& shards() const { return shards_; }
  bool contains(const std::string& shard) const;
  // Every shard by rank for `region`, highest weight first (ties by id): the first is the region's
  // owner. Empty when unsharded.
  std::vector<std::string> ranked(const RegionKey& region) const;
  // The region's owner (empty when unsharded).
  std::string owner(const RegionKey& region) const;
  // The region's first `replicas` shards by rank (all of them when there are fewer): its holders, the
  // owner first. Empty when unsharded.
  std::vector<std::string> holders(const RegionKey& region, size_t replicas) const;
  // Whether `shard` owns `region` (always, when unsharded).
  bool owns(const std::string& shard, const RegionKey& region) const;
  // The distinct owners of any of `regions`, sorted (empty when unsharded).
  std::vector<std::string> owners(const std::vector<RegionKey>& regions) const;
  // "a,b,c": what parse reads back.
  std::string to_string() const;

 private:
  std::vector<std::string> shards_;  // sorted, unique
};

}  // namespace dnmap
