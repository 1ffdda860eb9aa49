#include "dnmap/server/latency_log.hpp"

#include <nlohmann/json.hpp>

namespace dnmap::server {

std::string latency_line(const LatencyRecord& r) {
  const nlohmann::ordered_json j = {{"robot", r.robot_id},
                                    {"seq", r.sequence},
                                    {"region", {r.region.x, r.region.y}},
                                    {"tile_version", r.tile_version},
                                    {"stamp", r.stamp},
                                    {"published", r.published},
                                    {"latency_s", r.published - r.stamp}};
  // Ids arrive from the network: bytes that are not UTF-8 are replaced, never thrown on.
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

}  // namespace dnmap::server
