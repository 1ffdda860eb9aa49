// libFuzzer: the map delta decoder (apply_map_delta, as clients run it on every tile of format 2) on
// arbitrary bodies (seeded with real bodies of map delta formats 4, 3 and 2), as snapshots and as deltas
// against a real base of each feature mode, with the shared model the base was made with. Rejection must
// be a dnmap::Error; an accepted map must be described exactly by its own delta against the same base; no
// allocation may exceed -malloc_limit_mb.
#include <cstdlib>

#include "fuzz_seeds.hpp"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  std::vector<std::vector<uint8_t>> seeds;
  const auto& all = dnmap::fuzz::all_versions();
  for (size_t i = 0; i < all.size(); ++i)
    for (const uint16_t format : {dnmap::kMapDeltaVersion, uint16_t{3}, uint16_t{2}}) {  // older ones are read too
      auto snapshot = dnmap::encode_map_delta(nullptr, 0, all[i].v2, format);
      snapshot.insert(snapshot.begin(), static_cast<uint8_t>(i << 1));
      seeds.push_back(snapshot);
      auto delta = dnmap::encode_map_delta(&all[i].v1, 1, all[i].v2, format);
      delta.insert(delta.begin(), static_cast<uint8_t>(i << 1 | 1));
      seeds.push_back(delta);
    }
  dnmap::fuzz::write_seeds_if_asked(seeds, "delta");
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const auto& all = dnmap::fuzz::all_versions();
  const auto& v = all[(data[0] >> 1) % all.size()];
  const dnmap::BakedMap* base = (data[0] & 1) ? &v.v1 : nullptr;
  const std::span<const uint8_t> body(data + 1, size - 1);
  try {
    const dnmap::BakedMap map = dnmap::apply_map_delta(base, body, v.shared);
    const auto again = dnmap::encode_map_delta(base, base ? 1 : 0, map);
    if (dnmap::encode_map(dnmap::apply_map_delta(base, again, v.shared)) != dnmap::encode_map(map)) std::abort();
  } catch (const dnmap::Error&) {
  }
  return 0;
}
