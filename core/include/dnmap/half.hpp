#pragma once
// IEEE 754 binary16 ("half") conversion for storage: the baked map's continuous embeddings are kept and
// shipped at half precision (11 significant bits). Round to nearest, ties to even; overflow to infinity;
// NaN stays NaN. Plain integer code, so every compiler and CPU gives the same bits.
#include <bit>
#include <cstdint>

namespace dnmap {

inline uint16_t float_to_half(float value) {
  const uint32_t f = std::bit_cast<uint32_t>(value);
  const uint32_t sign = (f >> 16) & 0x8000u;
  const uint32_t abs = f & 0x7fffffffu;
  if (abs >= 0x7f800000u)  // infinity or NaN (a NaN keeps a payload bit so it stays NaN)
    return static_cast<uint16_t>(sign | 0x7c00u | (abs > 0x7f800000u ? 0x200u | ((abs >> 13) & 0x3ffu) : 0u));
  if (abs >= 0x477ff000u) return static_cast<uint16_t>(sign | 0x7c00u);  // rounds above 65504: infinity
  if (abs < 0x38800000u) {  // below 2^-14: a subnormal half (or zero)
    if (abs < 0x33000000u) return static_cast<uint16_t>(sign);  // below half the smallest subnormal
    const uint32_t mantissa = (abs & 0x7fffffu) | 0x800000u;
    const int shift = 126 - static_cast<int>(abs >> 23);  // h = m 2^(E - 126) for exponent field E: 14..24
    const uint32_t half_ulp = 1u << (shift - 1);
    uint32_t h = mantissa >> shift;
    const uint32_t rest = mantissa & ((1u << shift) - 1u);
    if (rest > half_ulp || (rest == half_ulp && (h & 1u))) ++h;
    return static_cast<uint16_t>(sign | h);
  }
  // Normal: rebias the exponent (127 -> 15) and round the 23-bit mantissa to 10 bits.
  uint32_t h = ((abs - 0x38000000u) >> 13);
  const uint32_t rest = abs & 0x1fffu;
  if (rest > 0x1000u || (rest == 0x1000u && (h & 1u))) ++h;  // a carry into the exponent is correct
  return static_cast<uint16_t>(sign | h);
}

inline float half_to_float(uint16_t h) {
  const uint32_t sign = static_cast<uint32_t>(h & 0x8000u) << 16;
  const uint32_t exponent = (h >> 10) & 0x1fu;
  uint32_t mantissa = h & 0x3ffu;
  if (exponent == 0x1fu) return std::bit_cast<float>(sign | 0x7f800000u | (mantissa << 13));
  if (exponent != 0) return std::bit_cast<float>(sign | ((exponent + 112u) << 23) | (mantissa << 13));
  if (mantissa == 0) return std::bit_cast<float>(sign);
  // Subnormal half: normalise.
  int e = 113;
  while (!(mantissa & 0x400u)) {
    mantissa <<= 1;
    --e;
  }
  return std::bit_cast<float>(sign | (static_cast<uint32_t>(e) << 23) | ((mantissa & 0x3ffu) << 13));
}

// The float nearest to `value` that a half can hold (what storing and reading it back gives).
inline float round_to_half(float value) {
  return half_to_float(float_to_half(value));
}

// A half's bit pattern as a 16-bit integer in the order of the values (-NaN < -inf < ... < -0 < +0 < ... <
// +inf < +NaN), so that nearby values have nearby ordinals (the map delta codes rows by their difference);
// and back. A bijection on all 65536 patterns.
inline uint16_t half_ordinal(uint16_t h) {
  return (h & 0x8000u) ? static_cast<uint16_t>(~h) : static_cast<uint16_t>(h | 0x8000u);
}
inline uint16_t half_from_ordinal(uint16_t o) {
  return (o & 0x8000u) ? static_cast<uint16_t>(o & 0x7fffu) : static_cast<uint16_t>(~o);
}

}  // namespace dnmap
