// libFuzzer: the tile envelope decoder on arbitrary bytes, and on valid envelopes damaged in one
// place (random CRCs almost never pass, so the second mode reaches the checks behind them).
// Rejection must be a dnmap::Error; acceptance must describe the input exactly.
#include <fuzzer/FuzzedDataProvider.h>

#include <cstdlib>
#include <cstring>

#include "dnmap/tile_codec.hpp"
#include "dnmap/types.hpp"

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
