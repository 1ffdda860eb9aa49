#pragma once
// Ingest: validate a submap, store it durably, then answer. The answer is only ever "accepted" for a
// submap that is committed to the store; a re-sent submap is a duplicate and changes nothing.
#include <map>
#include <mutex>
#include <string>

#include "dnmap/region_grid.hpp"
#include "store.hpp"

namespace dnmap::server {

struct RobotTally {
  uint64_t accepted = 0, duplicate = 0, rejected = 0, points = 0, last_seq = 0;
};

// The sensor pose of a submap (orientation normalised) and its points in the map frame.
Pose sensor_pose(const msg::Submap& submap);
std::vector<Vec3f> world_points(const msg::Submap& submap);

class Ingest {
 public:
  Ingest(Store& store, const RegionGrid& grid, const msg::SubmapLimits& limits);

  // Thread-safe. Never throws for bad input: a bad submap is rejected with its reason. A store failure
  // (disk full) is also a rejection, so the robot re-sends later and nothing is lost.
  msg::SubmapAck handle(const msg::Submap& submap);
  std::map<std::string, RobotTally> tallies() const;

 private:
  Store& store_;
  RegionGrid grid_;
  msg::SubmapLimits limits_;
  mutable std::mutex mutex_;
  std::map<std::string, RobotTally> tallies_;
};

}  // namespace dnmap::server
