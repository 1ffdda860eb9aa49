#include "dnmap/half.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

namespace dnmap {
namespace {

// The value of a binary16 bit pattern from its definition (sign, 5-bit exponent, 10-bit fraction).
double half_value(uint16_t h) {
  const int sign = h >> 15, exponent = (h >> 10) & 0x1f, fraction = h & 0x3ff;
  const double s = sign ? -1.0 : 1.0;
  if (exponent == 0x1f) return fraction ? std::numeric_limits<double>::quiet_NaN() : s * INFINITY;
  if (exponent == 0) return s * std::ldexp(fraction, -24);
  return s * std::ldexp(1024 + fraction, exponent - 25);
}

TEST(Half, EveryHalfDecodesToItsValueAndEncodesBack) {
  for (uint32_t h = 0; h < 0x10000u; ++h) {
    const double expect = half_value(static_cast<uint16_t>(h));
    const float got = half_to_float(static_cast<uint16_t>(h));
    if (std::isnan(expect)) {
      EXPECT_TRUE(std::isnan(got)) << h;
      EXPECT_TRUE(std::isnan(half_to_float(float_to_half(got)))) << h;
      continue;
    }
    ASSERT_EQ(static_cast<double>(got), expect) << h;
    ASSERT_EQ(float_to_half(got), h) << h;
  }
}

TEST(Half, FloatsRoundToTheNearestHalfTiesToEven) {
  std::mt19937 rng(5);
  std::uniform_int_distribution<uint32_t> bits;
  for (int i = 0; i < 2'000'000; ++i) {
    float f;
    const uint32_t b = bits(rng);
    std::memcpy(&f, &b, sizeof f);
    if (std::isnan(f)) continue;
    const uint16_t h = float_to_half(f);
    const double got = half_value(h);
    if (std::fabs(f) >= 65520.0) {  // rounds past the largest half (65504)
      ASSERT_TRUE(std::isinf(got)) << f;
      continue;
    }
    // No half lies nearer to f; on a tie the chosen one is even.
    for (const int step : {-1, 1}) {
      const uint16_t n = static_cast<uint16_t>(h + step);
      if ((n & 0x7c00u) == 0x7c00u || ((h & 0x7fffu) == 0 && step < 0)) continue;
      const double other = half_value(n);
      const double dg = std::fabs(f - got), dn = std::fabs(f - other);
      ASSERT_LE(dg, dn) << f;
      if (dg == dn) {
        ASSERT_EQ(h & 1u, 0u) << f;
      }
    }
  }
  EXPECT_EQ(float_to_half(0.1f), 0x2e66);  // 0.0999755859375
  EXPECT_EQ(float_to_half(-2.0f), 0xc000);
  EXPECT_EQ(float_to_half(6.0e-8f), 0x0001);  // the smallest subnormal, 2^-24
  EXPECT_EQ(round_to_half(1.0f + 1.0f / 2048), 1.0f);              // a tie: to the even neighbour
  EXPECT_EQ(round_to_half(1.0f + 3.0f / 2048), 1.0f + 1.0f / 512);  // a tie the other way
}

// The ordinal the map delta codes binary16 rows by: a bijection on all 65536 patterns, and increasing with
// the value (oracle: the exact value of each pattern) over every non-NaN half, -0 just below +0.
TEST(Half, OrdinalIsABijectionInTheOrderOfTheValues) {
  std::vector<int> seen(65536, 0);
  for (uint32_t h = 0; h < 65536; ++h) {
    const uint16_t o = half_ordinal(static_cast<uint16_t>(h));
    ++seen[o];
    ASSERT_EQ(half_from_ordinal(o), h);
  }
  EXPECT_TRUE(std::all_of(seen.begin(), seen.end(), [](int n) { return n == 1; }));
  std::vector<std::pair<double, uint16_t>> values;  // (value, ordinal), -0 as a tiny negative
  for (uint32_t h = 0; h < 65536; ++h) {
    const double v = half_value(static_cast<uint16_t>(h));
    if (std::isnan(v)) continue;
    values.push_back({v == 0.0 && (h & 0x8000u) ? -1e-300 : v, half_ordinal(static_cast<uint16_t>(h))});
  }
  std::sort(values.begin(), values.end());
  for (size_t i = 1; i < values.size(); ++i) ASSERT_LT(values[i - 1].second, values[i].second) << values[i].first;
  EXPECT_EQ(half_ordinal(float_to_half(1.0f)) + 1, half_ordinal(float_to_half(1.0f + 1.0f / 1024)));
  EXPECT_EQ(half_ordinal(0x0000) - 1, half_ordinal(0x8000));  // +0 right above -0
}

}  // namespace
}  // namespace dnmap
