// libFuzzer: the client's tile assembly (dnmap/client/tile_assembler.hpp) driven by arbitrary sequences of
// models, snapshots, deltas and removals: real updates with forged regions, versions, models and damaged
// payloads, and arbitrary payloads. Errors must be dnmap::Error; after every step the assembler stays
// within its limits (waiting updates, their bytes, regions, models) and a held tile's version is never 0.
#include <fuzzer/FuzzedDataProvider.h>

#include <cstdlib>

#include "dnmap/client/tile_assembler.hpp"
#include "fuzz_seeds.hpp"

namespace {

using dnmap::msg::TileOp;
using dnmap::msg::TileUpdate;

TileUpdate envelope(int32_t x, int32_t y, uint64_t version, uint64_t model, const std::vector<uint8_t>& body) {
  dnmap::TileHeader h;
  h.region_x = x;
  h.region_y = y;
  h.tile_version = version;
  h.model_version = model;
  h.body_format = 2;
  return {x, y, version, model, TileOp::update, dnmap::encode_tile(h, body)};
}

struct Bodies {
  std::vector<std::vector<uint8_t>> all;  // snapshot v1, snapshot v2, delta v1 -> v2
};

const Bodies& bodies() {
  static const Bodies b = [] {
    const auto& v = dnmap::fuzz::all_versions()[0];
    return Bodies{{dnmap::encode_map_delta(nullptr, 0, v.v1), dnmap::encode_map_delta(nullptr, 0, v.v2),
                   dnmap::encode_map_delta(&v.v1, 1, v.v2)}};
  }();
  return b;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  bodies();
  dnmap::fuzz::write_seeds_if_asked({{0, 1, 0, 1, 2, 0, 0, 2, 1}, {1, 0, 0, 0, 2, 2, 1, 0, 0, 3, 0, 1}}, "assembler");
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzedDataProvider in(data, size);
  dnmap::client::AssemblerLimits limits;
  limits.max_waiting_per_region = 3;
  limits.max_waiting = 6;
  limits.max_waiting_bytes = 40'000;
  limits.max_regions = 4;
  limits.max_models = 2;
  dnmap::client::TileAssembler a(limits);
  const auto& shared = dnmap::fuzz::all_versions()[0].shared;
  for (int step = 0; step < 64 && in.remaining_bytes() > 0; ++step) {
    const int op = in.ConsumeIntegralInRange<int>(0, 4);
    const auto x = in.ConsumeIntegralInRange<int32_t>(-2, 2), y = in.ConsumeIntegralInRange<int32_t>(-1, 1);
    const uint64_t version = in.ConsumeBool() ? in.ConsumeIntegralInRange<uint64_t>(0, 4) : in.ConsumeIntegral<uint64_t>();
    const uint64_t model = in.ConsumeIntegralInRange<uint64_t>(0, 3);
    try {
      if (op == 0) {
        std::vector<std::string> errors;
        a.add_model(model, shared, errors);
      } else if (op == 1 || op == 2) {
        const auto& body = bodies().all[in.ConsumeIntegralInRange<size_t>(0, 2)];
        TileUpdate u = envelope(x, y, version, model, body);
        if (in.ConsumeBool() && !u.payload.empty()) u.payload[in.ConsumeIntegral<size_t>() % u.payload.size()] ^= 1;
        a.offer(u, op == 2);
      } else if (op == 3) {
        a.remove(TileUpdate{x, y, version, model, TileOp::remove, in.ConsumeBytes<uint8_t>(in.ConsumeIntegralInRange<size_t>(0, 2))});
      } else {
        a.offer(envelope(x, y, version, model, in.ConsumeBytes<uint8_t>(in.ConsumeIntegralInRange<size_t>(0, 600))),
                in.ConsumeBool());
      }
    } catch (const dnmap::Error&) {
    }
    const auto& s = a.stats();
    if (s.waiting > limits.max_waiting || s.waiting_bytes > limits.max_waiting_bytes || a.regions() > limits.max_regions ||
        a.models() > limits.max_models)
      std::abort();
    for (int32_t i = -2; i <= 2; ++i)
      for (int32_t j = -1; j <= 1; ++j)
        if (const auto t = a.current({i, j}); t && t->tile_version == 0) std::abort();
  }
  return 0;
}
