#pragma once
// Morton (Z-order) codes for voxel and corner keys: 21 bits per axis, z in the lowest bit (as the reference).
#include <cstdint>

#include "dnmap/types.hpp"

namespace dnmap {

// Signed integer coordinates are offset by kMortonOffset so that [-2^20, 2^20) maps to [0, 2^21).
constexpr int kMortonBits = 21;
constexpr int32_t kMortonOffset = 1 << (kMortonBits - 1);

inline bool morton_in_range(const Vec3i& c) {
  return (c.array() >= -kMortonOffset).all() && (c.array() < kMortonOffset).all();
}

namespace detail {
// Spreads the low 21 bits of v so that bit i lands at bit 3i.
inline uint64_t spread3(uint64_t v) {
  v &= 0x1fffffULL;
  v = (v | v << 32) & 0x1f00000000ffffULL;
  v = (v | v << 16) & 0x1f0000ff0000ffULL;
  v = (v | v << 8) & 0x100f00f00f00f00fULL;
  v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
  v = (v | v << 2) & 0x1249249249249249ULL;
  return v;
}
inline uint32_t compact3(uint64_t v) {
  v &= 0x1249249249249249ULL;
  v = (v ^ (v >> 2)) & 0x10c30c30c30c30c3ULL;
  v = (v ^ (v >> 4)) & 0x100f00f00f00f00fULL;
  v = (v ^ (v >> 8)) & 0x1f0000ff0000ffULL;
  v = (v ^ (v >> 16)) & 0x1f00000000ffffULL;
  v = (v ^ (v >> 32)) & 0x1fffffULL;
  return static_cast<uint32_t>(v);
}
}  // namespace detail

// Bit 3i holds z_i, 3i+1 holds y_i, 3i+2 holds x_i. Caller guarantees morton_in_range(c).
inline uint64_t morton_encode(const Vec3i& c) {
  const auto ux = static_cast<uint64_t>(c.x() + kMortonOffset);
  const auto uy = static_cast<uint64_t>(c.y() + kMortonOffset);
  const auto uz = static_cast<uint64_t>(c.z() + kMortonOffset);
  return detail::spread3(uz) | detail::spread3(uy) << 1 | detail::spread3(ux) << 2;
}

inline Vec3i morton_decode(uint64_t code) {
  return {static_cast<int>(detail::compact3(code >> 2)) - kMortonOffset,
          static_cast<int>(detail::compact3(code >> 1)) - kMortonOffset,
          static_cast<int>(detail::compact3(code)) - kMortonOffset};
}

}  // namespace dnmap
