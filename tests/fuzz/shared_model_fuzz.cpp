// libFuzzer: the shared model decoder (SharedModel::decode, as clients run it on every GlobalModel
// payload) on arbitrary bytes and on arbitrary bodies behind a valid header and checksum. Rejection must
// be a dnmap::Error; an accepted model must re-encode to exactly its input (the format is canonical).
#include <cstdlib>

#include "dnmap/crc32c.hpp"
#include "fuzz_seeds.hpp"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  std::vector<std::vector<uint8_t>> seeds;
  for (const auto& v : dnmap::fuzz::all_versions()) {
    const auto bytes = v.shared.encode();
    std::vector<uint8_t> raw = {0};
    raw.insert(raw.end(), bytes.begin(), bytes.end());
    seeds.push_back(raw);
    std::vector<uint8_t> body = {1};
    body.insert(body.end(), bytes.begin() + 20, bytes.end());
    seeds.push_back(body);
  }
  dnmap::fuzz::write_seeds_if_asked(seeds, "model");
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  std::vector<uint8_t> bytes;
  if (data[0] & 1) {
    bytes = {'D', 'N', 'S', 'M', 1, 0, 0, 0};
    const uint64_t n = size - 1;
    const uint32_t crc = dnmap::crc32c({data + 1, size - 1});
    bytes.insert(bytes.end(), reinterpret_cast<const uint8_t*>(&n), reinterpret_cast<const uint8_t*>(&n) + 8);
    bytes.insert(bytes.end(), reinterpret_cast<const uint8_t*>(&crc), reinterpret_cast<const uint8_t*>(&crc) + 4);
  }
  bytes.insert(bytes.end(), data + 1, data + size);
  try {
    const dnmap::SharedModel model = dnmap::SharedModel::decode(bytes);
    if (model.encode() != bytes) std::abort();
  } catch (const dnmap::Error&) {
  }
  return 0;
}
