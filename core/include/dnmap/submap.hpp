#pragma once
// A robot's submap as the server ingests it: points in the sensor frame and the sensor pose in the map
// frame. Independent of the wire: the transport converts its IDL type to and from this.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "dnmap/types.hpp"

namespace dnmap {

struct Submap {
  std::string robot_id;
  uint64_t sequence = 0;
  double stamp = 0.0;  // seconds, robot clock
  std::string frame_id = "map";
  Vec3d position = Vec3d::Zero();                                   // sensor origin in the map frame
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();  // sensor-to-map rotation, as sent
  std::vector<Vec3f> points;                                        // sensor frame, metres
  std::vector<float> intensity;                                     // empty, or one per point

  Pose pose() const;  // requires a valid (unit) orientation
};

// Sequence numbers above this are refused: the store keeps them as SQLite's signed 64-bit integers.
inline constexpr uint64_t kMaxSubmapSequence = (uint64_t{1} << 63) - 1;
// Stamps are refused outside the wire Time's range, [0, 2^31) s (msg::to_time).
inline constexpr double kMaxSubmapStamp = 2147483648.0;

struct SubmapLimits {
  size_t max_robot_id_length = 64;
  size_t max_frame_id_length = 64;
  size_t max_points = 1'000'000;
  double max_distance_from_origin = 20'000.0;  // metres
  double max_point_range = 300.0;              // metres from the sensor
  double quaternion_tolerance = 1e-3;          // | |q| - 1 |
};

// Why a submap must be refused, or nothing when it is acceptable. Checks everything that can be known
// from the submap alone (the server checks sequence numbers against its store).
std::optional<std::string> check_submap(const Submap& submap, const SubmapLimits& limits);
// The robot id part of check_submap alone (1..max_robot_id_length bytes, no control characters).
std::optional<std::string> check_robot_id(const std::string& robot_id, const SubmapLimits& limits);

}  // namespace dnmap
