#pragma once
// Robot drives for the simulator: smooth paths along the streets of a city (or around any mesh), with
// scan times and sensor poses along them.
#include <cstdint>
#include <vector>

#include "dnmap/sim/bvh.hpp"
#include "dnmap/sim/city.hpp"

namespace dnmap {

struct TrajectoryConfig {
  int robots = 1;
  int scans = 100;             // per robot
  double spacing = 1.0;        // metres driven between scans
  double speed = 10.0;         // m/s; with spacing, the time between scans
  double sensor_height = 1.7;  // above the ground
  double lane_offset = -1.0;   // right of the centreline; < 0: a sixth of the road width
  double turn_radius = 4.0;    // of the arcs at intersections
  double orbit_scale = 1.25;   // orbits around a mesh: semi-axes relative to its half extent
  uint64_t seed = 1;

  void validate() const;  // throws dnmap::Error naming the field
};

// A planar path (arc-length parametrised) with the scans taken along it. Poses are sensor-to-world,
// x forward, z up; the sensor stays level.
class Trajectory {
 public:
  Trajectory() = default;
  // `samples`: every `step` metres of arc length, x, y, heading (rad) and sensor height z.
  Trajectory(std::vector<Eigen::Vector4d> samples, double step, double speed);

  // Scan i is taken at times()[i] (seconds from the first scan) at poses()[i].
  const std::vector<double>& times() const { return times_; }
  const std::vector<Pose>& poses() const { return poses_; }
  // The sensor pose at any time, for motion distortion (times before the first scan are on the path
  // too: the path starts max(1 m, half a second of driving) before the first scan and runs as far past
  // the last one). Clamped to the ends of the path.
  Pose pose_at(double time) const;
  double length() const { return step_ * (samples_.size() > 1 ? samples_.size() - 1 : 0); }

  // Places `scans` scans every `spacing` metres starting `lead` metres into the path.
  void place_scans(int scans, double spacing, double lead);

 private:
  Pose pose_at_distance(double s) const;

  std::vector<Eigen::Vector4d> samples_;
  double step_ = 0.1, speed_ = 1.0, lead_ = 0.0;
  std::vector<double> times_;
  std::vector<Pose> poses_;
};

// One drive per robot along the city's streets, keeping right. Robot k enters from a different side
// and first crosses the city along a central street, so that all robots share the central streets;
// then it turns at random (no U-turns) until it has driven far enough.
std::vector<Trajectory> street_trajectories(const StreetGrid& streets, const TrajectoryConfig& config);

// Drives for an arbitrary mesh: robots circle an ellipse around the centre of its bounding box, each
// starting at a different phase, following the ground found by casting rays down.
std::vector<Trajectory> orbit_trajectories(const Bvh& scene, const TrajectoryConfig& config);

}  // namespace dnmap
