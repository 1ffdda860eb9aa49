#include "dnmap/submap.hpp"

#include <cmath>

namespace dnmap {

Pose Submap::pose() const {
  Pose p = Pose::Identity();
  p.linear() = orientation.normalized().toRotationMatrix();
  p.translation() = position;
  return p;
}

std::optional<std::string> check_submap(const Submap& s, const SubmapLimits& limits) {
  if (s.robot_id.empty()) return "robot id is empty";
  if (s.robot_id.size() > limits.max_robot_id_length)
    return "robot id is " + std::to_string(s.robot_id.size()) + " bytes, more than the limit of " +
           std::to_string(limits.max_robot_id_length);
  for (unsigned char c : s.robot_id)
    if (c < 0x20 || c == 0x7f) return "robot id contains a control character";
  if (!std::isfinite(s.stamp)) return "stamp is not finite";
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
