#pragma once
// From a posed scan to training samples along its rays (paper Sec. 5.1, following SHINE-Mapping).
#include <cstdint>
#include <string>
#include <vector>

#include "dnmap/dataset.hpp"
#include "dnmap/sample.hpp"

namespace dnmap {

struct PreprocessConfig {
  float min_range = 1.5f;    // m, points closer to the sensor are dropped (MaiCity value)
  float max_range = 50.0f;   // m
  float min_z = -3.0f;       // m in the sensor frame, points below are dropped
  float voxel_size = 0.05f;  // m, voxel down-sampling before sampling
};

// A scan ready for sampling: end points in the world frame, and the sensor origin.
struct PreparedScan {
  Vec3f origin = Vec3f::Zero();
  std::vector<Vec3f> points;
  int frame = 0;
};

// Range crop, height crop (sensor frame), voxel down-sampling, transform to the world.
PreparedScan preprocess(const Scan& scan, const PreprocessConfig& config);

enum class FreeSpaceMode {
  kUniform,     // uniform between the sensor and the end point (one reading of paper Sec. 5.1)
  kDepthRatio,  // SHINE and the released DNMap: depth ratio uniform in [begin_ratio, 1 + end_dist / range];
                // some land behind the surface (up to end_dist along the ray) and are labelled so
};
FreeSpaceMode parse_free_space_mode(const std::string& name);
std::string to_string(FreeSpaceMode mode);

struct SamplingConfig {
  float sigma = 0.05f;  // s of Eq. 3 (MaiCity); the surface band is +-band_sigmas * s
  float band_sigmas = 3.0f;
  int surface_samples = 3;  // N_S
  int free_samples = 6;     // N_F
  // The reference's scheme. Its samples behind the surface constrain the SDF below a surface seen at a
  // grazing angle, where the +-3s band reaches only a few centimetres deep: on the seed-7 simulated city
  // recall went from 83.1 to 88.1 % (F 87.0 -> 91.5 %, docs/benchmarks.md) against kUniform.
  FreeSpaceMode free_mode = FreeSpaceMode::kDepthRatio;
  float begin_ratio = 0.5f;  // depth-ratio mode only
  float end_dist = 1.0f;     // m, depth-ratio mode only
  std::uint64_t seed = 42;
};

// Per ray N_S samples uniform within +-band of the end point, N_F free-space samples. Label = signed
// displacement along the ray from the end point, positive behind the surface. Deterministic for a
// (seed, frame) pair whatever the thread count: each ray draws from its own counter-based stream.
class RaySampler {
 public:
  explicit RaySampler(const SamplingConfig& config);
  // Appends (N_S + N_F) samples per end point to `out`; returns how many were appended.
  std::size_t sample(const PreparedScan& scan, SampleSet& out) const;
  const SamplingConfig& config() const { return config_; }

 private:
  SamplingConfig config_;
};

}  // namespace dnmap
