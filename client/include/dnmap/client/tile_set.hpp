#pragma once
// The map a client holds: one decoded tile per region, swapped atomically as updates arrive.
// A query takes one snapshot of the whole set, so it sees one consistent version of every tile even
// while another thread installs new versions.
#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <utility>
#include <vector>

#include "dnmap/region_grid.hpp"
#include "dnmap/sdf_field.hpp"

namespace dnmap::client {

struct TileEntry {
  std::shared_ptr<const SdfField> field;
  uint64_t tile_version = 0;
  uint64_t model_version = 0;
  uint64_t bytes = 0;  // the tile's encoded size as received
};

class TileSet : public SdfField {
 public:
  using Snapshot = std::map<RegionKey, TileEntry>;

  // Across a region border the tiles on both sides are blended over a band of width 2 * blend_half_width
  // centred on the border (smoothstep weights, a partition of unity), so the SDF and its gradient are
  // continuous there. Each tile then answers up to blend_half_width beyond its region, which must stay
  // within the margin the server trained it on: the default (negative) is half the grid's margin; 0
  // answers each point from its own region's tile alone.
  explicit TileSet(const RegionGrid& grid, double blend_half_width = -1.0);

  // Installs a tile for its region, replacing the held one; returns false (and keeps the current tile)
  // when the given version is stale: the held one or just below it (dnmap::tile_version_is_stale). Any
  // other version replaces it, so that no version, however large, holds a region for good.
  bool put(const RegionKey& region, TileEntry entry);
  bool remove(const RegionKey& region);
  std::shared_ptr<const Snapshot> snapshot() const { return tiles_.load(); }
  size_t size() const { return snapshot()->size(); }
  const RegionGrid& grid() const { return grid_; }
  double blend_half_width() const { return blend_; }

  // A point is answered by the tile of the region it lies in, or near a border by the weighted blend of
  // the held tiles around it that observe it (weights renormalised over those). A point that no such
  // tile observes is unobserved with its own region's tile's answer, or, in a region without a tile, a
  // quiet NaN distance and a zero gradient.
  void query(std::span<const Vec3f> points, std::span<float> sdf, std::span<uint8_t> observed) const override;
  void query_gradient(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                      std::span<uint8_t> observed) const override;
  // As query_gradient(), with the gradient scaled to a unit normal (pointing into free space) for
  // planners; zero where the point is unobserved or the gradient vanishes.
  void query_normals(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> normals,
                     std::span<uint8_t> observed) const;
  float leaf_size() const override;
  // The leaves of each tile inside its own region (margins overlap and are not repeated).
  void for_each_leaf(const std::function<void(const Vec3i&)>& visit) const override;

 private:
  struct AxisSplit;  // the one or two regions along one axis that share a coordinate, with weights
  AxisSplit split(double coordinate) const;
  // A query's three steps: the common case of a batch inside one region; else the points grouped by
  // every region they draw on; then each group asked of its tile and the answers blended.
  struct RegionGroup;  // the points of a batch that draw on one region, with that region's weights
  using RegionGroups = std::vector<std::pair<RegionKey, RegionGroup>>;
  template <bool kGradient>
  void answer(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
              std::span<uint8_t> observed) const;
  template <bool kGradient>
  bool answer_in_one_region(const Snapshot& snap, std::span<const Vec3f> points, std::span<float> sdf,
                            std::span<Vec3f> gradient, std::span<uint8_t> observed) const;
  RegionGroups group_by_region(const Snapshot& snap, std::span<const Vec3f> points) const;
  template <bool kGradient>
  static void blend(const RegionGroups& groups, std::span<const Vec3f> points, std::span<float> sdf,
                    std::span<Vec3f> gradient, std::span<uint8_t> observed);

  RegionGrid grid_;
  double blend_;
  std::atomic<std::shared_ptr<const Snapshot>> tiles_;
  std::mutex write_mutex_;  // serialises writers; readers never take it
};

}  // namespace dnmap::client
