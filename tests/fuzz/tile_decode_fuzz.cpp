// libFuzzer: the tile envelope decoder on arbitrary bytes, and on valid envelopes damaged in one
// place (random CRCs almost never pass, so the second mode reaches the checks behind them).
// Rejection must be a dnmap::Error; acceptance must describe the input exactly.
#include <fuzzer/FuzzedDataProvider.h>

#include <cstdlib>
#include <cstring>

#include "dnmap/tile_codec.hpp"
#include "dnmap/types.hpp"
#include "fuzz_seeds.hpp"

namespace {

void decode_and_check(const std::vector<uint8_t>& bytes) {
  try {
    const dnmap::DecodedTile t = dnmap::decode_tile(bytes, 1u << 20);
    const auto again = dnmap::encode_tile(t.header, t.body);
    if (again != bytes) std::abort();
  } catch (const dnmap::Error&) {
  }
}

}  // namespace

// Seeds: the envelopes of real tiles (a snapshot of each feature mode), behind the mode byte 0.
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  if (!std::getenv("DNMAP_FUZZ_SEEDS")) return 0;
  std::vector<std::vector<uint8_t>> seeds;
  for (const auto& v : dnmap::fuzz::all_versions()) {
    dnmap::TileHeader h;
    h.region_x = -3;
    h.region_y = 7;
    h.tile_version = 5;
    h.model_version = 1;
    h.body_format = 2;  // a map delta body, as the server publishes (server/mapping_server.cpp)
    std::vector<uint8_t> seed = {0};
    const auto tile = dnmap::encode_tile(h, dnmap::encode_map_delta(nullptr, 0, v.v1));
    seed.insert(seed.end(), tile.begin(), tile.end());
    seeds.push_back(std::move(seed));
  }
  dnmap::fuzz::write_seeds_if_asked(seeds, "tile");
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  if ((data[0] & 1) == 0) {
    decode_and_check(std::vector<uint8_t>(data + 1, data + size));
    return 0;
  }
  FuzzedDataProvider in(data + 1, size - 1);
  dnmap::TileHeader h;
  h.region_x = in.ConsumeIntegral<int32_t>();
  h.region_y = in.ConsumeIntegral<int32_t>();
  h.tile_version = in.ConsumeIntegral<uint64_t>();
  h.model_version = in.ConsumeIntegral<uint64_t>();
  h.body_format = in.ConsumeIntegral<uint32_t>();
  const int mode = in.ConsumeIntegralInRange<int>(0, 3);
  const size_t where = in.ConsumeIntegral<size_t>();
  const uint8_t value = in.ConsumeIntegral<uint8_t>();
  const std::vector<uint8_t> body = in.ConsumeRemainingBytes<uint8_t>();
  std::vector<uint8_t> bytes = dnmap::encode_tile(h, body);
  const dnmap::DecodedTile ok = dnmap::decode_tile(bytes);  // a fresh envelope must decode
  if (ok.body.size() != body.size() || ok.header.tile_version != h.tile_version) std::abort();
  switch (mode) {
    case 0:
      bytes.resize(where % bytes.size());
      break;  // truncate
    case 1:
      bytes[where % bytes.size()] ^= (value | 1);
      break;  // corrupt one byte
    case 2:
      bytes.insert(bytes.begin() + where % bytes.size(), value);
      break;  // insert one
    default:
      bytes.push_back(value);
      break;  // trailing byte
  }
  try {
    dnmap::decode_tile(bytes, 1u << 20);
    std::abort();  // every single damage must be detected
  } catch (const dnmap::Error&) {
  }
  return 0;
}
