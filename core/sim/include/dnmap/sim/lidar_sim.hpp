#pragma once
// A spinning multi-beam LiDAR simulated by ray casting a mesh: HDL-64E-like by default, with range noise,
// dropout and optional motion distortion. Points come out in the sensor frame, as a real driver gives them.
#include <cstdint>
#include <vector>

#include "dnmap/sim/bvh.hpp"

namespace dnmap {

struct LidarConfig {
  int beams = 64;
  int columns = 1024;                  // firings per revolution
  double rate_hz = 10.0;               // revolutions per second
  double max_range = 120.0;            // metres; farther surfaces give no return
  double min_range = 0.5;              // metres; nearer returns (the sensor's own housing) are dropped
  double fov_up_deg = 2.0;             // elevation of the highest beam
  double fov_down_deg = -24.9;         // elevation of the lowest beam
  std::vector<double> elevations_deg;  // explicit beam elevations; empty: derived from beams and the fov
  double range_noise_sigma = 0.0;      // metres, Gaussian along the beam
  double dropout = 0.0;                // probability that a return is lost
  bool motion_distortion = false;      // if set, each column fires from the pose at its own time
  uint64_t seed = 0;                   // noise seed; a scan is a pure function of (config, poses, index)

  // Throws dnmap::Error naming the field and its allowed range.
  void validate() const;
};

// The elevation of each beam, top to bottom, in degrees. For 64 beams the two-block layout of the
// HDL-64E (upper block densely spaced, lower block coarser); otherwise evenly spaced over the fov.
std::vector<double> beam_elevations_deg(const LidarConfig& config);

struct LidarPoint {
  float x, y, z;      // sensor frame: x forward, y left, z up
  float reflectance;  // in [0, 1], from the angle of incidence
};
static_assert(sizeof(LidarPoint) == 16, "LidarPoint is written verbatim as KITTI's float32 x,y,z,r");

struct LidarScan {
  std::vector<LidarPoint> points;  // returns only, in firing order (column by column, top beam first)
  std::vector<uint16_t> beam;      // beam index of each point
  std::vector<uint16_t> column;    // column index of each point
  std::vector<int32_t> triangle;   // the mesh triangle each point was reflected by (ground truth)
  std::vector<Vec3f> surface;      // where each ray met that triangle, world frame, without noise
};

class LidarSimulator {
 public:
  // Keeps a reference to `scene`, which must outlive the simulator.
  LidarSimulator(const Bvh& scene, LidarConfig config);

  // One revolution. Column c fires at fraction (c + 0.5) / columns of the sweep, starting behind the
  // sensor and turning clockwise seen from above (as a Velodyne does). With motion distortion the
  // sensor pose moves from `sweep_start` to `sweep_end` over the sweep (linear position, slerp of the
  // rotation); otherwise every column fires from `sweep_start`. `scan_index` selects the noise stream.
  LidarScan scan(const Pose& sweep_start, const Pose& sweep_end, uint64_t scan_index) const;
  LidarScan scan(const Pose& pose, uint64_t scan_index) const { return scan(pose, pose, scan_index); }

  // Unit direction of a beam/column in the sensor frame, and the sweep fraction at which it fires.
  Vec3f direction(int beam, int column) const;
  double column_time_fraction(int column) const;
  const LidarConfig& config() const { return config_; }

 private:
  const Bvh& scene_;
  LidarConfig config_;
  std::vector<float> sin_el_, cos_el_;  // per beam
  std::vector<float> sin_az_, cos_az_;  // per column
};

// The pose at fraction s in [0, 1] between two poses: linear in position, spherical in rotation.
Pose interpolate_pose(const Pose& a, const Pose& b, double s);

}  // namespace dnmap
