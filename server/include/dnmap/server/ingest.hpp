#pragma once
// Ingest: validate a submap, store it durably, then answer. The answer is only ever "accepted" for a
// submap that is committed to the store; a re-sent submap is a duplicate and changes nothing.
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>

#include "dnmap/region_grid.hpp"
#include <memory>

#include "dnmap/server/shard_peers.hpp"
#include "dnmap/server/store.hpp"
#include "dnmap/submap.hpp"
#include "dnmap/transport/messages.hpp"

namespace dnmap::server {

// Since the server started, but for accepted, points, last_seq and the pose: those start from the store.
struct RobotTally {
  uint64_t accepted = 0, duplicate = 0, rejected = 0, points = 0, last_seq = 0;
  uint64_t throttled = 0;  // submaps not answered: over the robot's quota (re-sent later by the robot)
  uint64_t over_store_quota = 0;        // of `rejected`: refused because the store is at store.quota_gb
  uint64_t not_owned = 0;  // with shards: valid submaps feeding no region of this shard (not stored, not answered)
  Vec3d last_position = Vec3d::Zero();  // the pose of the accepted submap with the highest seq
  Eigen::Quaterniond last_orientation = Eigen::Quaterniond::Identity();
};

// A submap's points in the map frame.
std::vector<Vec3f> world_points(const Submap& submap);

// Per-robot quota (server_config.hpp, quota.*): two token buckets, submaps and points, each holding
// burst_s seconds of its rate and full at first; at most max_robots robot ids are served.
struct IngestQuota {
  double submaps_per_s = 20.0;
  double points_per_s = 5e6;
  double burst_s = 5.0;
  size_t max_robots = 256;
  // store.quota_gb: beyond this many bytes of live store pages a valid submap is refused (rejected with a
  // reason naming the quota, never stored, never acknowledged as accepted); 0: no quota.
  uint64_t max_store_bytes = 0;
};

// The start of the reason a submap refused by the store quota is rejected with (robots see it).
inline constexpr const char* kStoreQuotaReason = "store quota";

// Tally keys that are not robot ids: submaps whose robot id is invalid, and robots beyond max_robots.
inline constexpr const char* kInvalidRobot = "<invalid>";
inline constexpr const char* kOtherRobots = "<other>";

class Ingest {
 public:
  using Clock = std::function<double()>;  // seconds, monotonic
  Ingest(Store& store, const RegionGrid& grid, const SubmapLimits& limits, const IngestQuota& quota = {},
         Clock clock = {});

  // Thread-safe. Never throws for bad input: a bad submap is rejected with its reason. There is no answer
  // (nullopt) when the store fails (disk full) or the robot is over its quota (the robot re-sends later and
  // nothing is lost), nor for an invalid robot id or one beyond max_robots (counted under kInvalidRobot and
  // kOtherRobots). The quota is checked after the robot id and before anything that costs in proportion
  // to the submap; every submap of a robot counts, accepted or not.
  std::optional<msg::SubmapAck> handle(const Submap& submap);
  std::map<std::string, RobotTally> tallies() const;
  // With shards (docs/scaling.md), before the first handle(): this server is shard `peers->self()`. A
  // submap is stored with the regions it feeds that this shard holds, and answered naming every shard it
  // must reach (ShardPeers::must_hold of each region it feeds); one that feeds none of this shard's regions
  // is neither stored nor answered. Holders that are down get it handed off later (Store::handoffs).
  // Every answer carries this shard's id as its server id.
  void set_sharding(std::shared_ptr<const ShardPeers> peers);
  // A submap refused before it reached handle() (its writer wrote as another robot): a rejection of `robot`.
  void count_refused(const std::string& robot);

 private:
  struct Bucket {
    double submaps = 0, points = 0, last = 0;
  };
  bool take_quota(const std::string& robot, size_t points);

  Store& store_;
  RegionGrid grid_;
  SubmapLimits limits_;
  IngestQuota quota_;
  Clock clock_;
  std::string self_;
  std::shared_ptr<const ShardPeers> peers_;
  mutable std::mutex mutex_;
  std::map<std::string, RobotTally> tallies_;  // at most max_robots robots, plus the two keys above
  std::map<std::string, Bucket> buckets_;      // the same robots
  uint64_t full_unanswered_ = 0;               // copies not answered since the store became full
  uint64_t over_quota_ = 0;                    // submaps refused since the store reached its quota
};

}  // namespace dnmap::server
