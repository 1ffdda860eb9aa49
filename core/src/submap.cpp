#include "dnmap/submap.hpp"

#include <cmath>

namespace dnmap {

Pose Submap::pose() const {
  Pose p = Pose::Identity();
  p.linear() = orientation.normalized().toRotationMatrix();
  p.translation() = position;
  return p;
}

std::optional<std::string> check_robot_id(const std::string& robot_id, const SubmapLimits& limits) {
  if (robot_id.empty()) return "robot id is empty";
  if (robot_id.size() > limits.max_robot_id_length)
    return "robot id is " + std::to_string(robot_id.size()) + " bytes, more than the limit of " +
           std::to_string(limits.max_robot_id_length);
  for (unsigned char c : robot_id)
    if (c < 0x20 || c == 0x7f) return "robot id contains a control character";
  return std::nullopt;
}

std::optional<std::string> check_submap(const Submap& s, const SubmapLimits& limits) {
  if (auto why = check_robot_id(s.robot_id, limits)) return why;
  if (s.sequence > kMaxSubmapSequence)
    return "sequence number " + std::to_string(s.sequence) + " is above the limit of 2^63 - 1";
  if (s.frame_id.size() > limits.max_frame_id_length)
    return "frame id is " + std::to_string(s.frame_id.size()) + " bytes, more than the limit of " +
           std::to_string(limits.max_frame_id_length);
  for (unsigned char c : s.frame_id)
    if (c < 0x20 || c == 0x7f) return "frame id contains a control character";
  if (!std::isfinite(s.stamp)) return "stamp is not finite";
  if (s.stamp < 0.0 || s.stamp >= kMaxSubmapStamp)
    return "stamp " + std::to_string(s.stamp) + " s is outside the wire's range [0, 2^31) s";
  if (!s.position.allFinite()) return "pose position is not finite";
  const Eigen::Vector4d q = s.orientation.coeffs();
  if (!q.allFinite()) return "pose orientation is not finite";
  if (std::abs(q.norm() - 1.0) > limits.quaternion_tolerance)
    return "pose orientation is not a unit quaternion (norm " + std::to_string(q.norm()) + ")";
  if (s.position.norm() > limits.max_distance_from_origin)
    return "pose is " + std::to_string(s.position.norm()) + " m from the map origin, beyond the limit of " +
           std::to_string(limits.max_distance_from_origin) + " m";
  if (s.points.empty()) return "submap has no points";
  if (s.points.size() > limits.max_points)
    return "submap has " + std::to_string(s.points.size()) + " points, more than the limit of " +
           std::to_string(limits.max_points);
  if (!s.intensity.empty() && s.intensity.size() != s.points.size())
    return "submap has " + std::to_string(s.intensity.size()) + " intensities for " +
           std::to_string(s.points.size()) + " points";
  const float max_range2 = static_cast<float>(limits.max_point_range * limits.max_point_range);
  for (size_t i = 0; i < s.points.size(); ++i) {
    if (!s.points[i].allFinite()) return "point " + std::to_string(i) + " is not finite";
    if (s.points[i].squaredNorm() > max_range2)
      return "point " + std::to_string(i) + " is farther than " + std::to_string(limits.max_point_range) +
             " m from the sensor";
  }
  for (size_t i = 0; i < s.intensity.size(); ++i)
    if (!std::isfinite(s.intensity[i])) return "intensity " + std::to_string(i) + " is not finite";
  return std::nullopt;
}

}  // namespace dnmap
