#pragma once
// Posed LiDAR scans on disk: the KITTI odometry layout, or a folder of PCD/PLY scans with a pose file.
#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

#include "dnmap/types.hpp"

namespace dnmap {

// One scan in its sensor frame, with the sensor-to-world pose.
struct Scan {
  std::vector<Vec3f> points;
  Pose pose = Pose::Identity();
  int frame = 0;                      // index of the frame in the whole sequence (natural sort order)
  std::size_t dropped_nonfinite = 0;  // NaN or inf points removed while reading
};

struct DatasetOptions {
  int first_frame = 0;
  int last_frame = -1;  // inclusive; -1 = the last frame of the sequence
  int step = 1;
  std::filesystem::path pose_file;   // empty: poses.txt or poses.csv in the data folder
  std::filesystem::path calib_file;  // empty: calib.txt in the data folder
};

// Layouts understood by Dataset::open():
//  - KITTI odometry: DIR/velodyne/*.bin (float32 x, y, z, reflectance), DIR/poses.txt (3x4 row-major per
//    line, camera frame), DIR/calib.txt with "Tr:"; the LiDAR pose is inv(Tr) * P * Tr.
//  - DIR/*.pcd or DIR/*.ply (or DIR/velodyne/...) with a pose file holding either 12 numbers a line
//    (KITTI style; the calib Tr is applied when a calib file exists) or 7 (x y z qx qy qz qw, spaces or
//    commas, one header line allowed).
// Scans are taken in natural sort order ("2.pcd" before "10.pcd"); line i of the pose file is scan i.
class Dataset {
 public:
  static Dataset open(const std::filesystem::path& dir, const DatasetOptions& options = {});

  // Selected frames (after first/last/step).
  std::size_t size() const { return frames_.size(); }
  int frame_index(std::size_t i) const { return frames_.at(i); }
  const Pose& pose(std::size_t i) const { return poses_.at(static_cast<std::size_t>(frames_.at(i))); }
  const std::filesystem::path& scan_path(std::size_t i) const {
    return files_.at(static_cast<std::size_t>(frames_.at(i)));
  }
  std::size_t sequence_length() const { return files_.size(); }
  // Reads the i-th selected scan; throws dnmap::Error naming the file on a malformed scan.
  Scan load(std::size_t i) const;

 private:
  std::vector<std::filesystem::path> files_;
  std::vector<Pose> poses_;
  std::vector<int> frames_;
};

// Individual readers, exposed for tests and tools. Non-finite points are dropped and counted.
std::vector<Vec3f> read_kitti_bin(const std::filesystem::path& path, std::size_t* dropped = nullptr);
std::vector<Vec3f> read_point_cloud(const std::filesystem::path& path, std::size_t* dropped = nullptr);
// PCD versions 0.6 and 0.7, ascii, binary or binary_compressed; any fields, x, y and z taken (pcd_reader.cpp).
std::vector<Vec3f> read_pcd(const std::filesystem::path& path, std::size_t* dropped = nullptr);
// 12 or 7 numbers a line, see Dataset. Errors name the file and line.
std::vector<Pose> read_poses(const std::filesystem::path& path);
// The "Tr:" line of a KITTI calib.txt (LiDAR to camera).
Pose read_kitti_calib(const std::filesystem::path& path);

// "a2b10" < "a10b2" comparing digit runs as numbers.
bool natural_less(const std::string& a, const std::string& b);

}  // namespace dnmap
