#include "dnmap/messages.hpp"

#include <cmath>

namespace dnmap::msg {
namespace {

bool valid_id(const std::string& id, size_t max_length) {
  if (id.empty() || id.size() > max_length) return false;
  for (const char c : id) {
    // Printable ASCII only: ids end up in file names, logs and JSON.
    if (c < 0x21 || c > 0x7e) return false;
  }
  return true;
}

}  // namespace

std::optional<std::string> validate_submap(const Submap& s, const SubmapLimits& limits) {
  if (!valid_id(s.robot_id, limits.max_id_length)) {
    return "robot_id must be 1.." + std::to_string(limits.max_id_length) + " printable ASCII characters";
  }
  if (!s.frame_id.empty() && !valid_id(s.frame_id, limits.max_id_length)) {
    return "frame_id must be empty or printable ASCII of at most " + std::to_string(limits.max_id_length);
  }
  if (s.stamp.nanosec >= 1'000'000'000u) return "stamp.nanosec must be below 1e9";
  for (const double p : s.sensor_pose.position) {
    if (!std::isfinite(p) || std::abs(p) > limits.max_abs_position) {
      return "sensor_pose.position must be finite and within " + std::to_string(limits.max_abs_position) +
             " m";
    }
  }
  double norm2 = 0.0;
  for (const double q : s.sensor_pose.orientation) {
    if (!std::isfinite(q)) return "sensor_pose.orientation must be finite";
    norm2 += q * q;
  }
  if (std::abs(std::sqrt(norm2) - 1.0) > limits.quaternion_tolerance) {
    return "sensor_pose.orientation must be a unit quaternion (norm " + std::to_string(std::sqrt(norm2)) +
           ")";
  }
  if (s.points.size() % 3 != 0) {
    return "points has " + std::to_string(s.points.size()) + " floats, not a multiple of 3";
  }
  const size_t n = s.point_count();
  if (n == 0) return "submap has no points";
  if (n > limits.max_points) {
    return "submap has " + std::to_string(n) + " points, more than " + std::to_string(limits.max_points);
  }
  if (!s.intensity.empty() && s.intensity.size() != n) {
    return "intensity has " + std::to_string(s.intensity.size()) + " values for " + std::to_string(n) +
           " points";
  }
  const float max_r2 = limits.max_range * limits.max_range;
  for (size_t i = 0; i < n; ++i) {
    const float x = s.points[3 * i], y = s.points[3 * i + 1], z = s.points[3 * i + 2];
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) {
      return "point " + std::to_string(i) + " is not finite";
    }
    if (x * x + y * y + z * z > max_r2) {
      return "point " + std::to_string(i) + " is beyond " + std::to_string(limits.max_range) + " m";
    }
  }
  for (size_t i = 0; i < s.intensity.size(); ++i) {
    if (!std::isfinite(s.intensity[i])) return "intensity " + std::to_string(i) + " is not finite";
  }
  return std::nullopt;
}

}  // namespace dnmap::msg
