#pragma once
// Voxel-grid down-sampling: one point (the centroid) per occupied cube of a given edge length.
#include <span>
#include <vector>

#include "dnmap/types.hpp"

namespace dnmap {

// Output order is the order in which voxels are first hit, so the result is deterministic.
// Throws dnmap::Error when voxel <= 0 or a coordinate is too far out for a 21-bit voxel index.
// With `first`, first[i] is the index of the first input point that fell into output point i's voxel (to
// carry a per-point attribute through the filter).
std::vector<Vec3f> voxel_downsample(std::span<const Vec3f> points, float voxel,
                                    std::vector<std::size_t>* first = nullptr);

}  // namespace dnmap
