#pragma once
// A counter-based generator (SplitMix64): streams are cheap to create per ray or per sample, so results
// are deterministic whatever the thread count.
#include <cstdint>

namespace dnmap {

// One SplitMix64 output as a hash of `x`: its finaliser applied to x plus the golden-ratio increment.
constexpr std::uint64_t splitmix64(std::uint64_t x) {
  std::uint64_t z = x + 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

struct SplitMix64 {
  std::uint64_t state;
  // A stream for item `index` of the draw identified by `seed`.
  static SplitMix64 stream(std::uint64_t seed, std::uint64_t index) {
    SplitMix64 s{seed * 0x2545F4914F6CDD1DULL ^ (0xD1B54A32D192ED03ULL * (index + 1))};
    s.next();
    return s;
  }
  std::uint64_t next() {
    const std::uint64_t z = splitmix64(state);
    state += 0x9e3779b97f4a7c15ULL;
    return z;
  }
  // Uniform in [0, 1) with 24 bits, exact in float.
  float uniform() { return static_cast<float>(next() >> 40) * (1.0f / 16777216.0f); }
  // Uniform in [0, 1) with 53 bits.
  double uniform_double() { return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0); }
};

}  // namespace dnmap
