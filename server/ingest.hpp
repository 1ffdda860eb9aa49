#pragma once
// Ingest: validate a submap, store it durably, then answer. The answer is only ever "accepted" for a
// submap that is committed to the store; a re-sent submap is a duplicate and changes nothing.
#include <map>
#include <mutex>
#include <optional>
#include <string>

#include "dnmap/messages.hpp"
#include "dnmap/region_grid.hpp"
#include "dnmap/submap.hpp"
#include "store.hpp"

namespace dnmap::server {

struct RobotTally {
  uint64_t accepted = 0, duplicate = 0, rejected = 0, points = 0, last_seq = 0;
  Vec3d last_position = Vec3d::Zero();  // the pose of the accepted submap with the highest seq
  Eigen::Quaterniond last_orientation = Eigen::Quaterniond::Identity();
};

// A submap's points in the map frame.
std::vector<Vec3f> world_points(const Submap& submap);

class Ingest {
 public:
  Ingest(Store& store, const RegionGrid& grid, const SubmapLimits& limits);

  // Thread-safe. Never throws for bad input: a bad submap is rejected with its reason. When the store
  // fails (disk full) there is no answer (nullopt): the robot re-sends later and nothing is lost.
  std::optional<msg::SubmapAck> handle(const Submap& submap);
  std::map<std::string, RobotTally> tallies() const;
  // A submap refused before it reached handle() (its writer wrote as another robot): a rejection of `robot`.
  void count_refused(const std::string& robot);

 private:
  Store& store_;
  RegionGrid grid_;
  SubmapLimits limits_;
  mutable std::mutex mutex_;
  std::map<std::string, RobotTally> tallies_;
};

}  // namespace dnmap::server
