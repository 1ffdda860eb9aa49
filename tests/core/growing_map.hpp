#pragma once
// A map that grows and trains in steps, as a server's region does: each step adds a patch of surface
// (new leaves) and trains a few iterations with the shared model frozen, then bakes. For the delta tests.
#include <zstd.h>

#include <cstring>
#include <memory>
#include <span>

#include "../../core/bench/synthetic_scene.hpp"
#include "dnmap/baked_map.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"
#include "dnmap/trainer.hpp"
#include "dnmap/transport/messages.hpp"

namespace dnmap::testing_support {

class GrowingMap {
 public:
  explicit GrowingMap(FeatureMode mode) {
    ModelConfig mc;
    mc.mode = mode;
    map_ = std::make_unique<NeuralMap>(mc);
    shared_ = map_->shared_model();
  }
  BakedMap step(int i, int iterations) {
    const auto hits = synthetic::sphere_hits(Vec3f(0.6f * i, 0.2f, -0.3f), 1.0f, 3.0f, 1500, 7 + i);
    const SampleSet s = synthetic::ray_samples(hits, {}, 1 + i);
    samples_.insert(samples_.end(), s.begin(), s.end());
    map_->allocate(synthetic::near_points(s));
    TrainConfig tc;
    tc.batch = 512;
    tc.freeze_shared = true;
    Trainer trainer(*map_, tc);
    trainer.set_samples(samples_);
    trainer.train(iterations);
    return bake(*map_);
  }
  const SharedModel& shared() const { return shared_; }

 private:
  std::unique_ptr<NeuralMap> map_;
  SharedModel shared_;
  SampleSet samples_;
};

// What a server publishes for versions 1..n of region (2,-1) with model version 1: a snapshot at 1,
// 1 + every, 1 + 2 every, ..., deltas between; `snapshot_of` holds the snapshot of every version (what
// the store keeps) and `maps` the baked maps (the oracle).
struct Stream {
  std::vector<msg::TileUpdate> published;  // in publication order, one per version
  std::vector<bool> is_delta;
  std::vector<msg::TileUpdate> snapshot_of;
  std::vector<BakedMap> maps;
  SharedModel shared;
};

inline msg::TileUpdate delta_envelope(uint64_t version, const std::vector<uint8_t>& body) {
  TileHeader h;
  h.region_x = 2;
  h.region_y = -1;
  h.tile_version = version;
  h.model_version = 1;
  h.body_format = 2;  // a map delta (docs/protocol.md)
  return msg::TileUpdate{2, -1, version, 1, msg::TileOp::update, encode_tile(h, body)};
}

inline Stream delta_stream(int n, int every) {
  Stream s;
  GrowingMap g(FeatureMode::kDnmap);
  s.shared = g.shared();
  for (int v = 1; v <= n; ++v) {
    s.maps.push_back(g.step(v % 5, 3));
    s.snapshot_of.push_back(delta_envelope(v, encode_map_delta(nullptr, 0, s.maps.back())));
    const bool delta = (v - 1) % every != 0;
    s.published.push_back(delta ? delta_envelope(v, encode_map_delta(&s.maps[v - 2], v - 1, s.maps.back()))
                                : s.snapshot_of.back());
    s.is_delta.push_back(delta);
  }
  return s;
}

// A snapshot body (map delta, base 0) with `real`'s header and configuration that claims 4 million new
// leaves in a zstd frame of repeated bytes, padded with zeros to 64 KiB (what the old bound of 64 leaves
// per body byte let through): a decompression bomb.
inline std::vector<uint8_t> bomb_snapshot_body(std::span<const uint8_t> real) {
  std::vector<uint8_t> body(real.begin(), real.begin() + 40);  // fixed header and configuration
  const uint64_t count = uint64_t{1} << 22;
  std::vector<uint8_t> ones(count, 1);
  std::vector<uint8_t> z(ZSTD_compressBound(ones.size()));
  z.resize(ZSTD_compress(z.data(), z.size(), ones.data(), ones.size(), 19));
  body.resize(56);
  std::memcpy(body.data() + 40, &count, 8);
  const uint64_t zn = z.size();
  std::memcpy(body.data() + 48, &zn, 8);
  body.insert(body.end(), z.begin(), z.end());
  body.resize(size_t{64} << 10, 0);
  return body;
}

}  // namespace dnmap::testing_support
