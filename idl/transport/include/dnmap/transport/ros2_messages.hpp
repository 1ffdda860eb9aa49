#pragma once
// The ROS 2 messages the server ingests (idl/ros2.idl), as plain structs: sensor_msgs/msg/PointCloud2 and
// tf2_msgs/msg/TFMessage with what they contain, and nav_msgs/msg/Odometry, field for field as the public
// message definitions say.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "dnmap/types.hpp"

namespace dnmap::ros2 {

struct Time {  // builtin_interfaces/msg/Time
  int32_t sec = 0;
  uint32_t nanosec = 0;
  double seconds() const { return static_cast<double>(sec) + 1e-9 * static_cast<double>(nanosec); }
};

struct Header {  // std_msgs/msg/Header
  Time stamp;
  std::string frame_id;
};

struct PointField {  // sensor_msgs/msg/PointField
  enum Type : uint8_t { INT8 = 1, UINT8 = 2, INT16 = 3, UINT16 = 4, INT32 = 5, UINT32 = 6, FLOAT32 = 7, FLOAT64 = 8 };
  std::string name;
  uint32_t offset = 0;
  uint8_t datatype = 0;
  uint32_t count = 1;
};

struct PointCloud2 {  // sensor_msgs/msg/PointCloud2
  Header header;
  uint32_t height = 1;
  uint32_t width = 0;
  std::vector<PointField> fields;
  bool is_bigendian = false;
  uint32_t point_step = 0;
  uint32_t row_step = 0;
  std::vector<uint8_t> data;  // row_step * height bytes
  bool is_dense = true;
};

struct TransformStamped {  // geometry_msgs/msg/TransformStamped: child_frame_id in header.frame_id
  Header header;
  std::string child_frame_id;
  Vec3d translation = Vec3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
};

struct TFMessage {  // tf2_msgs/msg/TFMessage
  std::vector<TransformStamped> transforms;
};

// nav_msgs/msg/Odometry: the pose of child_frame_id in header.frame_id (geometry_msgs PoseWithCovariance)
// and its velocity in child_frame_id (TwistWithCovariance); covariances row-major 6 x 6.
struct Odometry {
  Header header;
  std::string child_frame_id;
  Vec3d position = Vec3d::Zero();
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();
  std::array<double, 36> pose_covariance{};
  Vec3d linear = Vec3d::Zero(), angular = Vec3d::Zero();
  std::array<double, 36> twist_covariance{};
};

struct ColorRGBA {  // std_msgs/msg/ColorRGBA
  float r = 0, g = 0, b = 0, a = 0;
};

// visualization_msgs/msg/Marker, the fields a triangle list uses; on the wire the texture, UV, text and
// mesh-file fields are written empty and ignored when read.
struct Marker {
  enum Type : int32_t { TRIANGLE_LIST = 11 };
  enum Action : int32_t { ADD = 0, DELETE = 2, DELETEALL = 3 };
  Header header;
  std::string ns;
  int32_t id = 0;
  int32_t type = TRIANGLE_LIST;
  int32_t action = ADD;
  Vec3d position = Vec3d::Zero();  // pose
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();
  Vec3d scale = Vec3d::Ones();
  ColorRGBA color;
  Time lifetime;  // builtin_interfaces/msg/Duration (sec, nanosec); zero: forever
  bool frame_locked = false;
  std::vector<Vec3d> points;  // TRIANGLE_LIST: three per triangle
  std::vector<ColorRGBA> colors;  // empty, or one per point
};

}  // namespace dnmap::ros2
