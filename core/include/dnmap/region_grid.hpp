#pragma once
// The world cut into square regions on the x-y plane. Each tile covers its region plus a margin, so a
// point near a border feeds the tiles on both sides and their SDFs agree there.
#include <vector>

#include <cstdint>

#include "dnmap/types.hpp"

namespace dnmap {

// A region of the world: the square [x, x+1) x [y, y+1) in units of the region size.
struct RegionKey {
  int32_t x = 0, y = 0;
  auto operator<=>(const RegionKey&) const = default;
};

// The cross-check of the configuration keys regions.size and regions.margin, which the server and every
// client read alike: throws dnmap::Error naming both keys unless margin < size / 2.
void check_region_keys(double size, double margin);

class RegionGrid {
 public:
  RegionGrid(double size, double margin);

  double size() const { return size_; }
  double margin() const { return margin_; }
  RegionKey key_of(double x, double y) const;
  // Every region whose tile (region grown by the margin) contains (x, y).
  void regions_covering(double x, double y, std::vector<RegionKey>& out) const;
  // The distinct regions that any of the points feed (sorted).
  std::vector<RegionKey> regions_covering(const std::vector<Vec3f>& world_points) const;
  // The region's square without the margin; z is unbounded.
  Aabb bounds(const RegionKey& key) const;
  Aabb bounds_with_margin(const RegionKey& key) const;

 private:
  double size_, margin_;
};

}  // namespace dnmap
