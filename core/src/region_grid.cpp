#include "dnmap/region_grid.hpp"

#include <algorithm>
#include <cmath>
#include <set>

#include "dnmap/config_table.hpp"

namespace dnmap {

void check_region_keys(double size, double margin) {
  if (!(margin < size / 2))
    throw Error("config key regions.margin: " + config_text::format_real(margin, false) +
                " must be below regions.size / 2 (" + config_text::format_real(size / 2, false) + ")");
}

RegionGrid::RegionGrid(double size, double margin) : size_(size), margin_(margin) {
  if (!(size > 0.0) || !std::isfinite(size)) throw Error("region size must be a positive number of metres");
  if (!(margin >= 0.0) || margin >= size / 2) throw Error("region margin must be in [0, size/2)");
}

RegionKey RegionGrid::key_of(double x, double y) const {
  return {static_cast<int32_t>(std::floor(x / size_)), static_cast<int32_t>(std::floor(y / size_))};
}

void RegionGrid::regions_covering(double x, double y, std::vector<RegionKey>& out) const {
  const RegionKey lo = key_of(x - margin_, y - margin_), hi = key_of(x + margin_, y + margin_);
  for (int32_t i = lo.x; i <= hi.x; ++i)
    for (int32_t j = lo.y; j <= hi.y; ++j) out.push_back({i, j});
}

std::vector<RegionKey> RegionGrid::regions_covering(const std::vector<Vec3f>& points) const {
  std::set<RegionKey> keys;
  std::vector<RegionKey> buf;
  for (const auto& p : points) {
    buf.clear();
    regions_covering(p.x(), p.y(), buf);
    keys.insert(buf.begin(), buf.end());
  }
  return {keys.begin(), keys.end()};
}

Aabb RegionGrid::bounds(const RegionKey& k) const {
  Aabb b;
  const float big = std::numeric_limits<float>::max();
  b.min = Vec3f(static_cast<float>(k.x * size_), static_cast<float>(k.y * size_), -big);
  b.max = Vec3f(static_cast<float>((k.x + 1) * size_), static_cast<float>((k.y + 1) * size_), big);
  return b;
}

Aabb RegionGrid::bounds_with_margin(const RegionKey& k) const {
  Aabb b = bounds(k);
  const float m = static_cast<float>(margin_);
  b.min.x() -= m;
  b.min.y() -= m;
  b.max.x() += m;
  b.max.y() += m;
  return b;
}

}  // namespace dnmap
