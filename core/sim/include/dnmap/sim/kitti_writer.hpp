#pragma once
// Writes simulated scans as a KITTI odometry sequence: DIR/velodyne/NNNNNN.bin (float32 x, y, z,
// reflectance), DIR/poses.txt (3x4 row-major camera poses), DIR/calib.txt (P0..P3, Tr), DIR/times.txt.
#include <array>
#include <filesystem>
#include <fstream>
#include <span>

#include "dnmap/sim/lidar_sim.hpp"

namespace dnmap {

struct KittiCalibration {
  std::array<Eigen::Matrix<double, 3, 4>, 4> projection;  // P0..P3 (rectified camera projections)
  Pose velo_to_cam = Pose::Identity();                    // Tr: LiDAR frame to camera 0 frame
};

// The projections of KITTI's odometry sequences 00-02 and a realistic, slightly rotated LiDAR-to-camera
// transform (not the identity, so that readers must apply it).
KittiCalibration kitti_like_calibration();

class KittiWriter {
 public:
  // Creates DIR and DIR/velodyne and writes calib.txt. Throws dnmap::Error when DIR cannot be written.
  KittiWriter(const std::filesystem::path& dir, KittiCalibration calibration = kitti_like_calibration());

  // Appends scan number scans(): its points in the LiDAR frame, the LiDAR-to-world pose and the time in
  // seconds. poses.txt receives the camera pose Tr * lidar_pose * inv(Tr), so that a reader recovers the
  // LiDAR pose, in the same world frame, as inv(Tr) * P * Tr.
  void add(std::span<const LidarPoint> points, const Pose& lidar_pose, double time);
  size_t scans() const { return count_; }
  // Flushes poses.txt and times.txt; throws dnmap::Error if anything failed to reach the disk.
  void close();

 private:
  std::filesystem::path dir_;
  KittiCalibration calib_;
  std::ofstream poses_, times_;
  size_t count_ = 0;
};

}  // namespace dnmap
