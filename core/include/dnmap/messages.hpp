#pragma once
// Plain C++ mirrors of the wire types in idl/dnmap.idl. The server and the client work with these;
// only the transport backends convert them to and from the vendors' generated types.
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace dnmap::msg {

struct Time {
  int32_t sec = 0;
  uint32_t nanosec = 0;
};

struct Pose3d {
  std::array<double, 3> position{0.0, 0.0, 0.0};          // metres, map frame
  std::array<double, 4> orientation{0.0, 0.0, 0.0, 1.0};  // unit quaternion x, y, z, w
};

struct Submap {
  std::string robot_id;
  uint64_t seq = 0;
  Time stamp;
  std::string frame_id;
  Pose3d sensor_pose;            // sensor frame -> map frame
  std::vector<float> points;     // packed x, y, z in the sensor frame
  std::vector<float> intensity;  // empty or one per point
  size_t point_count() const { return points.size() / 3; }
};

enum class AckStatus : uint32_t { accepted = 0, duplicate = 1, rejected = 2 };

struct SubmapAck {
  std::string robot_id;
  uint64_t seq = 0;
  AckStatus status = AckStatus::accepted;
  std::string reason;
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
};

struct ServerStatus {
  std::string server_id;
  Time stamp;
  std::vector<RobotCounts> robots;
  uint32_t queue_depth = 0;
  double training_rate = 0.0;
  uint64_t model_version = 0;
};

// Limits a server enforces on incoming submaps (docs/protocol.md, "Submap validation").
struct SubmapLimits {
  size_t max_points = 4'000'000;
  size_t max_id_length = 128;
  float max_range = 1000.0f;           // metres, largest |p| of a point in the sensor frame
  double max_abs_position = 1.0e6;     // metres
  double quaternion_tolerance = 1e-3;  // allowed | |q| - 1 |
};

// Why a submap must be rejected, or nullopt when it is acceptable. Never throws: the input
// comes from the network.
std::optional<std::string> validate_submap(const Submap& submap, const SubmapLimits& limits = {});

}  // namespace dnmap::msg
