#pragma once
// Plain C++ mirrors of the wire types in idl/dnmap.idl. The server and the client work with these;
// only the transport backends convert them to and from the vendors' generated types. The submap
// itself is dnmap::Submap (dnmap/submap.hpp).
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "dnmap/types.hpp"

namespace dnmap::msg {

struct Time {
  int32_t sec = 0;
  uint32_t nanosec = 0;
};

// dnmap::Submap keeps its stamp in seconds; the wire in seconds + nanoseconds.
inline Time to_time(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0.0 ||
      seconds >= static_cast<double>(std::numeric_limits<int32_t>::max())) {
    throw Error("stamp " + std::to_string(seconds) + " s does not fit the wire Time (0 .. 2^31 s)");
  }
  const double whole = std::floor(seconds);
  auto ns = static_cast<int64_t>(std::llround((seconds - whole) * 1e9));
  auto sec = static_cast<int64_t>(whole);
  if (ns >= 1'000'000'000) {
    ns -= 1'000'000'000;
    ++sec;
  }
  return {static_cast<int32_t>(sec), static_cast<uint32_t>(ns)};
}
inline double to_seconds(const Time& t) {
  return static_cast<double>(t.sec) + 1e-9 * static_cast<double>(t.nanosec);
}

enum class AckStatus : uint32_t { accepted = 0, duplicate = 1, rejected = 2 };

struct SubmapAck {
  std::string robot_id;
  uint64_t seq = 0;
  AckStatus status = AckStatus::accepted;
  std::string reason;
  std::string server_id;  // the answering server (its ServerStatus::server_id)
  // With shards (docs/scaling.md): every shard owning a region the submap feeds, "a,b" (sorted); the
  // submap is safe once each of them answered. Empty: one server owns every region.
  std::string owners;
};

struct GlobalModel {
  std::string model_id;
  uint64_t version = 0;
  std::vector<uint8_t> payload;
};

enum class TileOp : uint32_t { update = 0, remove = 1 };

struct TileUpdate {
  int32_t region_x = 0;
  int32_t region_y = 0;
  uint64_t tile_version = 0;
  uint64_t model_version = 0;
  TileOp op = TileOp::update;
  std::vector<uint8_t> payload;
};

struct RobotCounts {
  std::string robot_id;
  uint64_t submaps_accepted = 0;
  uint64_t submaps_duplicate = 0;
  uint64_t submaps_rejected = 0;
  uint64_t points_accepted = 0;
  uint64_t last_seq = 0;
  // The sensor pose of the accepted submap with the highest seq (a viewer draws the robots from it).
  Vec3d last_position = Vec3d::Zero();
  Eigen::Quaterniond last_orientation = Eigen::Quaterniond::Identity();
};

// A region the server still has work for (ServerStatus::work).
struct RegionWork {
  int32_t region_x = 0, region_y = 0;
  double oldest_unpublished_age_s = 0.0;  // 0: every submap it holds is in a published tile
  uint32_t refine_iterations_left = 0;
};

// A region or a submap the server stopped updating after repeated failures (ServerStatus::quarantined).
struct Quarantined {
  int32_t region_x = 0, region_y = 0;
  std::string robot_id;  // empty: the whole region; else only the submap (robot_id, seq)
  uint64_t seq = 0;
  uint32_t failures = 0;
  std::string reason;
};

struct ServerStatus {
  std::string server_id;
  Time stamp;
  std::vector<RobotCounts> robots;
  uint32_t queue_depth = 0;  // regions holding submaps not yet in a published tile
  double training_rate = 0.0;
  uint64_t model_version = 0;
  std::vector<RegionWork> work;  // empty: the server is idle (nothing to train, nothing to refine)
  std::vector<Quarantined> quarantined;  // left alone, not in `work` or `queue_depth`
  // The shard map (dnmap::ShardMap::to_string, docs/scaling.md); empty: this server owns every region.
  std::string shards;
  double region_size = 0.0, region_margin = 0.0;  // regions.size, regions.margin (metres)
  // With shards.replicas > 1: whether this shard may serve its regions (no holder has submaps pending for
  // it), and the submaps it took while other holders were down, per holder, "b:12,c:3".
  bool caught_up = true;
  std::string handoffs;
};

}  // namespace dnmap::msg
