#pragma once
// One line of the latency log (server.latency_log): a submap that reached a published tile, as one JSON
// object (the robot id escaped as sent: ids are not restricted to safe characters).
#include <cstdint>
#include <string>

#include "dnmap/region_grid.hpp"

namespace dnmap::server {

struct LatencyRecord {
  std::string robot_id;
  uint64_t sequence = 0;
  RegionKey region;
  uint64_t tile_version = 0;
  double stamp = 0;      // the submap's own stamp (s since the epoch)
  double published = 0;  // when its tile was published
};

// {"robot": ..., "seq": ..., "region": [x, y], "tile_version": ..., "stamp": ..., "published": ..., "latency_s": ...}
std::string latency_line(const LatencyRecord& record);

}  // namespace dnmap::server
