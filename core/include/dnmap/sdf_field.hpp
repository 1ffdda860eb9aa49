#pragma once
// What the mesher, the evaluator, the server and the client need from any signed distance field:
// a trained map, a baked map, a set of tiles, or an analytic shape in a test.
#include <cstdint>
#include <functional>
#include <span>

#include "dnmap/types.hpp"

namespace dnmap {

class SdfField {
 public:
  virtual ~SdfField() = default;

  // Signed distance in metres (positive in free space) for each point. observed[i] is 1 when the point
  // lies on the closed box of an allocated finest-level voxel (faces, edges and corners included, where
  // the SDF is that voxel's interpolation: the field is defined there), else 0 and sdf[i] is whatever the
  // field gives without support (callers must not use it as geometry).
  virtual void query(std::span<const Vec3f> points, std::span<float> sdf,
                     std::span<uint8_t> observed) const = 0;

  // As query(), plus the spatial gradient of the SDF (not normalised).
  virtual void query_gradient(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                              std::span<uint8_t> observed) const = 0;

  // Edge length of a finest-level voxel, and every allocated finest-level voxel as integer coordinates
  // (voxel v covers [v * leaf_size, (v + 1) * leaf_size]). Observed space is the union of these closed boxes.
  virtual float leaf_size() const = 0;
  virtual void for_each_leaf(const std::function<void(const Vec3i&)>& visit) const = 0;
};

}  // namespace dnmap
