#pragma once
// Ingest: validate a submap, store it durably, then answer. The answer is only ever "accepted" for a
// submap that is committed to the store; a re-sent submap is a duplicate and changes nothing.
#include <map>
#include <mutex>
#include <string>

#include "dnmap/region_grid.hpp"
#include "store.hpp"

namespace dnmap::server {

enum class AckStatus { kAccepted, kDuplicate, kRejected };
const char* to_string(AckStatus s);

struct Ack {
  std::string robot_id;
  uint64_t sequence = 0;
  AckStatus status = AckStatus::kRejected;
  std::string reason;
};

struct RobotTally {
  uint64_t accepted = 0, duplicate = 0, rejected = 0;
};

class Ingest {
 public:
  Ingest(Store& store, const RegionGrid& grid, const SubmapLimits& limits);

  // Thread-safe. Never throws for bad input: a bad submap is rejected with its reason. A store failure
  // (disk full) is also a rejection, so the robot re-sends later and nothing is lost.
  Ack handle(const Submap& submap);
  std::map<std::string, RobotTally> tallies() const;

 private:
  Store& store_;
  RegionGrid grid_;
  SubmapLimits limits_;
  mutable std::mutex mutex_;
  std::map<std::string, RobotTally> tallies_;
};

}  // namespace dnmap::server
