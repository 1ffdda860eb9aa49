#pragma once
// Voxel-grid down-sampling: one point (the centroid) per occupied cube of a given edge length.
#include <span>
#include <vector>

#include "dnmap/types.hpp"

namespace dnmap {

// Output order is the order in which voxels are first hit, so the result is deterministic.
// Throws dnmap::Error when voxel <= 0 or a coordinate is too far out for a 21-bit voxel index.
std::vector<Vec3f> voxel_downsample(std::span<const Vec3f> points, float voxel);

}  // namespace dnmap
