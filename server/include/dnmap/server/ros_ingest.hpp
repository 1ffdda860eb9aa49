#pragma once
// ROS 2 robots feed the server with no bridge (docs/ros2.md): sensor_msgs/msg/PointCloud2 clouds become
// submaps, posed by the tf2_msgs/msg/TFMessage transforms from the map frame to the cloud's frame at the
// cloud's stamp (chains of frames composed, dynamic transforms interpolated, static ones at any time), or
// by nav_msgs/msg/Odometry poses taken as the same dynamic transforms. No
// DDS here: the daemon reads the topics and hands the messages over.
#include <deque>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "dnmap/submap.hpp"
#include "dnmap/transport/ros2_messages.hpp"

namespace dnmap::server {

struct DecodedCloud {
  std::vector<Vec3f> points;    // sensor frame
  std::vector<float> intensity;  // one per point, or empty when the cloud has no intensity field
  size_t dropped_nonfinite = 0;
};

// x, y, z as FLOAT32 or FLOAT64 at any offsets and point step, rows of row_step bytes, either byte order;
// an optional "intensity" (any numeric type); other fields (time, ring, ...) ignored. Non-finite points are
// dropped. Throws dnmap::Error naming what is wrong (missing field, field past point_step, data too short,
// more than `max_points` points).
DecodedCloud decode_point_cloud(const ros2::PointCloud2& cloud, size_t max_points);

// The transforms seen on /tf and /tf_static, as tf2 keeps them: per child frame its parent and a time
// history (interpolated, never extrapolated), or one static transform.
class TfBuffer {
 public:
  enum class Status { ok, wait, never };
  explicit TfBuffer(double history_s = 30.0) : history_s_(history_s) {}
  void add(const ros2::TransformStamped& transform, bool is_static);
  // `frame`'s pose in `target` at `time` (seconds): ok; wait (some transform on the way has no sample at
  // or after `time` yet, or the chain is not connected yet); never (`time` is older than the history kept).
  Status lookup(const std::string& target, const std::string& frame, double time, Pose& out) const;

 private:
  struct Sample {
    double time;
    Vec3d translation;
    Eigen::Quaterniond rotation;
  };
  struct Edge {
    std::string parent;
    bool is_static = false;
    std::deque<Sample> samples;  // sorted by time; one for a static edge
  };
  Status edge_at(const Edge& edge, double time, Pose& out) const;
  double history_s_;
  std::map<std::string, Edge> edges_;  // by child frame
};

struct RosIngestConfig {
  std::string robot_id = "ros2";  // the robot the clouds are stored under
  std::string map_frame = "map";
  size_t max_waiting = 32;   // clouds waiting for their transform; the oldest is dropped past this
  double max_wait_s = 5.0;   // a cloud whose transform has not come this long after it arrived is dropped
  size_t max_points = 1'000'000;
};

class RosIngest {
 public:
  explicit RosIngest(RosIngestConfig config) : config_(std::move(config)) {}
  void add_tf(const ros2::TFMessage& message, bool is_static);
  // An odometry sample is the dynamic transform header.frame_id -> child_frame_id at its stamp, matched to
  // clouds exactly as /tf is (interpolated between samples, never extrapolated). Throws dnmap::Error on a
  // message no transform can come from (empty frames, a frame its own parent, non-finite or zero rotation).
  void add_odometry(const ros2::Odometry& odometry);
  // `now`: the receiver's clock (seconds), for max_wait_s.
  void add_cloud(ros2::PointCloud2 cloud, double now);
  // The submaps of the clouds whose pose is known by now (sequence: the stamp in microseconds, so a cloud
  // received twice is stored once); `dropped` gets one line per cloud given up on.
  std::vector<Submap> ready(double now, std::vector<std::string>& dropped);
  size_t waiting() const { return waiting_.size(); }

 private:
  struct Waiting {
    ros2::PointCloud2 cloud;
    double arrived;
  };
  RosIngestConfig config_;
  TfBuffer tf_;
  std::deque<Waiting> waiting_;
};

}  // namespace dnmap::server
