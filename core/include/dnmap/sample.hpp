#pragma once
// Training samples along LiDAR rays (paper Sec. 5.1): a position and its signed distance label.
#include <cstdint>
#include <vector>

#include "dnmap/types.hpp"

namespace dnmap {

// 20 bytes: position in the map frame, label = signed displacement along the ray from the end point
// (positive behind the surface), and whether it was drawn in the near-surface band (Eikonal term).
struct RaySample {
  float x, y, z;
  float sdf;
  uint8_t near_surface;
  uint8_t pad[3] = {0, 0, 0};
  Vec3f position() const { return {x, y, z}; }
};
static_assert(sizeof(RaySample) == 20, "samples must stay compact");

using SampleSet = std::vector<RaySample>;

}  // namespace dnmap
