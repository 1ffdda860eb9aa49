#pragma once
// The map a client holds: one decoded tile per region, swapped atomically as updates arrive.
// A query takes one snapshot of the whole set, so it sees one consistent version of every tile even
// while another thread installs new versions.
#include <atomic>
#include <map>
#include <memory>
#include <mutex>

#include "dnmap/region_grid.hpp"
#include "dnmap/sdf_field.hpp"

namespace dnmap::client {

struct TileEntry {
  std::shared_ptr<const SdfField> field;
  uint64_t tile_version = 0;
  uint64_t model_version = 0;
};

class TileSet : public SdfField {
 public:
  using Snapshot = std::map<RegionKey, TileEntry>;

  explicit TileSet(const RegionGrid& grid);

  // Installs a tile for its region, replacing an older one; returns false (and keeps the current tile)
  // when the given version is not newer than the one held.
  bool put(const RegionKey& region, TileEntry entry);
  bool remove(const RegionKey& region);
  std::shared_ptr<const Snapshot> snapshot() const { return tiles_.load(); }
  size_t size() const { return snapshot()->size(); }
  const RegionGrid& grid() const { return grid_; }

  // A point is answered by the tile of the region it lies in; a point in a region without a tile is
  // unobserved, with a quiet NaN distance and a zero gradient.
  void query(std::span<const Vec3f> points, std::span<float> sdf, std::span<uint8_t> observed) const override;
  void query_gradient(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                      std::span<uint8_t> observed) const override;
  float leaf_size() const override;
  // The leaves of each tile inside its own region (margins overlap and are not repeated).
  void for_each_leaf(const std::function<void(const Vec3i&)>& visit) const override;

 private:
  template <typename Fn>
  void route(std::span<const Vec3f> points, const Snapshot& snap, Fn&& per_region) const;

  RegionGrid grid_;
  std::atomic<std::shared_ptr<const Snapshot>> tiles_;
  std::mutex write_mutex_;  // serialises writers; readers never take it
};

}  // namespace dnmap::client
