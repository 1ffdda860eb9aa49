#pragma once
// Which shard serves which region now (docs/scaling.md, "A standby per region"): the shard map, how many
// shards hold each region (shards.replicas), and which shards are up and caught up, as their status
// samples tell. With one holder per region (the default) the owner always serves its regions and nothing
// here depends on time. Thread-safe.
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "dnmap/shard_map.hpp"

namespace dnmap::server {

// "b:12,c:3": the submaps a shard took while each of those holders was down, not yet handed to them
// (ServerStatus.handoffs). Malformed entries are skipped; at most ShardMap::kMaxShards entries are read.
std::map<std::string, uint64_t> parse_handoffs(const std::string& text);
std::string format_handoffs(const std::map<std::string, uint64_t>& pending);

class ShardPeers {
 public:
  using Clock = std::function<double()>;  // seconds, monotonic
  ShardPeers(std::string self, ShardMap map, size_t replicas, double liveliness_s, Clock clock = {});

  // A status sample of shard `id` (the status thread). This shard's own and those of ids not in the map
  // are ignored.
  void heard(const std::string& id, bool caught_up, const std::string& handoffs);

  const std::string& self() const { return self_; }
  const ShardMap& map() const { return map_; }
  // More than one holder per region: liveliness, standbys and hand-offs matter.
  bool replicated() const { return replicas_ > 1; }
  // This shard always; another one when heard within liveliness_s, or not heard yet while this shard has
  // run for less than liveliness_s (a peer is not counted down before there was time to hear it).
  bool up(const std::string& id) const;
  std::vector<std::string> holders(const RegionKey& region) const { return map_.holders(region, replicas_); }
  bool holds(const RegionKey& region) const;
  // The shards a submap feeding `region` must reach to be safe: its holders that are up, or all of them
  // when none is (then it waits for them).
  std::vector<std::string> must_hold(const RegionKey& region) const;
  // Its holders that are down: what this shard takes for the region meanwhile is handed to them later.
  std::vector<std::string> down(const RegionKey& region) const;
  // The shard serving the region now (training and publishing it): its first holder that is up and caught
  // up; empty when none is. Unreplicated: its owner.
  std::string server_of(const RegionKey& region) const;
  bool serves(const RegionKey& region) const { return server_of(region) == self_; }
  // This shard may serve: it has been up for liveliness_s (so it heard every peer that is up) and no peer
  // that is up reports submaps pending for it. Always, unreplicated.
  bool caught_up() const;

 private:
  struct Peer {
    double heard = 0.0;
    bool ever = false;
    bool caught_up = false;
    std::set<std::string> pending_for;  // the holders it has hand-offs for
  };
  bool up_locked(const std::string& id, double now) const;
  bool caught_up_locked(double now) const;
  std::string self_;
  ShardMap map_;
  size_t replicas_;
  double liveliness_s_;
  Clock clock_;
  double started_;
  mutable std::mutex mutex_;
  std::map<std::string, Peer> peers_;
};

}  // namespace dnmap::server
