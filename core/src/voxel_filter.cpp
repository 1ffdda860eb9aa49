#include "dnmap/voxel_filter.hpp"

#include <cmath>
#include <string>
#include <unordered_map>

namespace dnmap {

std::vector<Vec3f> voxel_downsample(std::span<const Vec3f> points, float voxel, std::vector<std::size_t>* first) {
  if (!(voxel > 0.0f))
    throw Error("voxel_downsample: voxel size must be > 0 (got " + std::to_string(voxel) + ")");
  constexpr long long kHalf = 1LL << 20;  // 21 bits per axis, centred on the origin
  std::unordered_map<unsigned long long, std::size_t> slot;
  slot.reserve(points.size() / 2 + 1);
  std::vector<Vec3d> sum;
  std::vector<unsigned> count;
  const double inv = 1.0 / voxel;
  if (first) first->clear();
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Vec3f& p = points[i];
    if (!p.allFinite()) continue;  // no position to bin (also keeps the integer casts defined)
    unsigned long long key = 0;
    for (int a = 0; a < 3; ++a) {
      const long long k = static_cast<long long>(std::floor(p[a] * inv)) + kHalf;
      if (k < 0 || k >= 2 * kHalf)
        throw Error("voxel_downsample: point coordinate " + std::to_string(p[a]) +
                    " is out of the grid range");
      key = (key << 21) | static_cast<unsigned long long>(k);
    }
    auto [it, inserted] = slot.try_emplace(key, sum.size());
    if (inserted) {
      sum.push_back(Vec3d::Zero());
      count.push_back(0);
      if (first) first->push_back(i);
    }
    sum[it->second] += p.cast<double>();
    ++count[it->second];
  }
  std::vector<Vec3f> out(sum.size());
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = (sum[i] / count[i]).cast<float>();
  return out;
}

}  // namespace dnmap
