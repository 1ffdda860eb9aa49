// libFuzzer: the .dnm map decoder (decode_map, as clients run it on a tile body of format 1) on arbitrary
// bytes, and on arbitrary bodies behind a valid header and checksum (random CRCs almost never pass, so
// that mode reaches the body's own checks). Rejection must be a dnmap::Error; an accepted map must
// re-encode to a file that decodes to the same map; no allocation may exceed libFuzzer's -malloc_limit_mb.
#include <cstdlib>
#include <cstring>

#include "dnmap/crc32c.hpp"
#include "fuzz_seeds.hpp"

namespace {

std::vector<uint8_t> wrap(const uint8_t* body, size_t n, uint32_t version) {
  std::vector<uint8_t> out = {'D', 'N', 'M', 'P'};
  auto put = [&](auto v) {
    const auto* p = reinterpret_cast<const uint8_t*>(&v);
    out.insert(out.end(), p, p + sizeof v);
  };
  put(version);
  put(static_cast<uint64_t>(n));
  put(dnmap::crc32c({body, n}));
  out.insert(out.end(), body, body + n);
  return out;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  std::vector<std::vector<uint8_t>> seeds;
  for (const auto& v : dnmap::fuzz::all_versions()) {
    for (const auto* m : {&v.v1, &v.v2}) {
      const auto file = dnmap::encode_map(*m);
      std::vector<uint8_t> raw = {0};
      raw.insert(raw.end(), file.begin(), file.end());
      seeds.push_back(raw);
      std::vector<uint8_t> body = {1};
      body.insert(body.end(), file.begin() + 20, file.end());
      seeds.push_back(body);
    }
  }
  dnmap::fuzz::write_seeds_if_asked(seeds, "map");
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::vector<uint8_t> bytes =
      (data[0] & 1) ? wrap(data + 1, size - 1, (data[0] & 2) ? 1 : 2) : std::vector<uint8_t>(data + 1, data + size);
  try {
    const dnmap::BakedMap map = dnmap::decode_map(bytes, dnmap::kTileMapLimits);
    const auto again = dnmap::encode_map(map);
    if (dnmap::encode_map(dnmap::decode_map(again)) != again) std::abort();
    const dnmap::Vec3f p(0.05f, 0.1f, -0.2f);
    float sdf = 0;
    uint8_t observed = 0;
    map.query({&p, 1}, {&sdf, 1}, {&observed, 1});
  } catch (const dnmap::Error&) {
  }
  return 0;
}
