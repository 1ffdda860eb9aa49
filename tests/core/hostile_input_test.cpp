// Hostile input to the decoders a client or server runs on wire bytes (docs/security.md, "Hostile
// input"): a small, highly compressible "bomb" is refused before anything is allocated for what it
// claims, scattered leaves cannot make the octree outgrow the rows present, every truncation at every
// byte offset and every oversized count is refused with a dnmap::Error. Allocations are measured with a
// counting allocator.
#include <gtest/gtest.h>
#include <zstd.h>

#include <cstring>
#include <limits>

#include "../../core/bench/synthetic_scene.hpp"
#include "../alloc_counter.hpp"
#include "../error_of.hpp"
#include "dnmap/baked_map.hpp"
#include "dnmap/crc32c.hpp"
#include "dnmap/morton.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"
#include "dnmap/trainer.hpp"
#include "growing_map.hpp"

namespace dnmap {
namespace {

using testing_support::PeakAllocation;

// .dnm layout (core/src/map_file.cpp): 20-byte header, then the body: config (25 bytes), leaf count,
// octree length, octree block, rows.
constexpr size_t kDnmHeader = 20, kDnmCount = 25, kDnmOctree = 41;
// Map delta layout (core/src/tile_delta.cpp): 16-byte fixed header, config (25), then the leaf list.
constexpr size_t kDeltaCount = 41;

std::vector<uint8_t> rewrap_dnm(std::span<const uint8_t> body, uint32_t version = 3) {
  std::vector<uint8_t> out = {'D', 'N', 'M', 'P'};
  auto put = [&](auto v) {
    const auto* p = reinterpret_cast<const uint8_t*>(&v);
    out.insert(out.end(), p, p + sizeof v);
  };
  put(version);
  put(static_cast<uint64_t>(body.size()));
  put(crc32c(body));
  out.insert(out.end(), body.begin(), body.end());
  return out;
}

template <class T>
void poke(std::vector<uint8_t>& bytes, size_t at, T v) {
  std::memcpy(bytes.data() + at, &v, sizeof v);
}

std::vector<uint8_t> zstd(const std::vector<uint8_t>& raw) {
  std::vector<uint8_t> z(ZSTD_compressBound(raw.size()));
  z.resize(ZSTD_compress(z.data(), z.size(), raw.data(), raw.size(), 19));
  return z;
}

const BakedMap& small_map() {
  static const BakedMap map = [] {
    ModelConfig mc;
    NeuralMap m(mc);
    const auto hits = synthetic::sphere_hits(Vec3f(0.1f, 0.2f, -0.3f), 1.0f, 3.0f, 1500, 3);
    const SampleSet samples = synthetic::ray_samples(hits, {}, 1);
    m.allocate(synthetic::near_points(samples));
    TrainConfig tc;
    tc.batch = 512;
    Trainer trainer(m, tc);
    trainer.set_samples(samples);
    trainer.train(2);
    return bake(m);
  }();
  return map;
}

// A .dnm body claiming `count` leaves whose varint gaps are all `gap` (so zstd packs them into almost
// nothing), followed by `rows` zero bytes where the rows would be.
std::vector<uint8_t> dnm_bomb(uint64_t count, uint64_t gap, size_t rows) {
  const std::vector<uint8_t> good = encode_map(small_map());
  std::vector<uint8_t> body(good.begin() + kDnmHeader, good.begin() + kDnmHeader + kDnmCount);  // the config
  std::vector<uint8_t> varints;
  for (uint64_t i = 0; i < count; ++i)
    for (uint64_t v = (i == 0 ? 1 : gap);; v >>= 7) {
      varints.push_back(static_cast<uint8_t>(v >= 0x80 ? (v & 0x7f) | 0x80 : v));
      if (v < 0x80) break;
    }
  const auto z = zstd(varints);
  body.resize(kDnmOctree);
  poke(body, kDnmCount, count);
  poke(body, kDnmCount + 8, static_cast<uint64_t>(z.size()));
  body.insert(body.end(), z.begin(), z.end());
  body.resize(body.size() + rows, 0);
  return rewrap_dnm(body);
}

using testing_support::error_of;

// 4 million leaves in 64 KiB (the size the old 64-leaves-per-byte bound let through): refused before
// the leaves, the octree or the rows are allocated.
TEST(HostileDecode, DnmBombIsRefusedBeforeAllocating) {
  const auto bomb = dnm_bomb(uint64_t{1} << 22, 1, 64 << 10);
  ASSERT_LT(bomb.size(), size_t{70} << 10);
  PeakAllocation peak;
  const std::string why = error_of([&] { decode_map(bomb); });
  EXPECT_NE(why.find("leaf count 4194304 needs at least"), std::string::npos) << why;
  EXPECT_LT(peak.growth(), size_t{64} << 10) << "bytes allocated while refusing a " << bomb.size() << "-byte bomb";
  // The tile limits refuse it outright, as does any count beyond the cap.
  EXPECT_NE(error_of([&] { decode_map(dnm_bomb((uint64_t{1} << 22) + 1, 1, 16), kTileMapLimits); })
                .find("exceeds the limit"),
            std::string::npos);
}

// Leaves far apart share no corner: with exactly the bytes one corner row per leaf needs, the octree
// build stops once the rows its corners need pass what the body holds, long before every leaf is built.
TEST(HostileDecode, ScatteredLeavesStopTheOctreeEarly) {
  const uint64_t count = 200'000;
  const size_t rows = static_cast<size_t>(small_map().decoder().size() * 4 + 3 * (8 * 8 + 8) * 4 + count);
  const auto bomb = dnm_bomb(count, 8 * 8 * 8, rows);  // every other voxel along each axis
  PeakAllocation peak;
  const std::string why = error_of([&] { decode_map(bomb); });
  EXPECT_NE(why.find("the octree needs at least"), std::string::npos) << why;
  // A bounded multiple of what the input holds: below what decoding a real map costs (a small map's
  // decoded form takes 25x its .dnm bytes, a small snapshot's 100x: the octree, rows and query tables).
  std::printf("scattered leaves: %zu bytes refused after allocating at most %zu\n", bomb.size(), peak.growth());
  EXPECT_LT(peak.growth(), 16 * bomb.size()) << why;
}

TEST(HostileDecode, DnmTruncatedAtEveryOffsetAndOversizedCounts) {
  const std::vector<uint8_t> good = encode_map(small_map());
  ASSERT_NO_THROW(decode_map(good));
  const std::span<const uint8_t> body(good.data() + kDnmHeader, good.size() - kDnmHeader);
  // Re-wrapped with a valid header and checksum, so the body's own checks are what refuses it.
  for (size_t n = 0; n < body.size(); ++n)
    EXPECT_THROW(decode_map(rewrap_dnm(body.first(n))), Error) << "body truncated to " << n;
  for (size_t n = 0; n < good.size(); ++n) EXPECT_THROW(decode_map(std::span(good).first(n)), Error) << n;
  uint64_t count;
  std::memcpy(&count, body.data() + kDnmCount, 8);
  for (uint64_t forged : {count + 1, count * 2, uint64_t{1} << 26, (uint64_t{1} << 26) + 1, uint64_t{1} << 40,
                          uint64_t{1} << 63, std::numeric_limits<uint64_t>::max()}) {
    std::vector<uint8_t> bad(body.begin(), body.end());
    poke(bad, kDnmCount, forged);
    PeakAllocation peak;
    EXPECT_THROW(decode_map(rewrap_dnm(bad)), Error) << "leaf count " << forged;
    EXPECT_LT(peak.growth(), 4 * good.size() + (size_t{1} << 20)) << "leaf count " << forged;
  }
  for (uint64_t forged : {uint64_t{1} << 32, std::numeric_limits<uint64_t>::max()}) {
    std::vector<uint8_t> bad(body.begin(), body.end());
    poke(bad, kDnmCount + 8, forged);
    EXPECT_THROW(decode_map(rewrap_dnm(bad)), Error) << "octree length " << forged;
  }
}

// The map delta: the same bomb as a snapshot body (what a tile carries), refused before the octree.
TEST(HostileDecode, DeltaBombIsRefusedBeforeAllocating) {
  testing_support::GrowingMap g(FeatureMode::kDnmap);
  const auto snapshot = encode_map_delta(nullptr, 0, g.step(0, 1));
  std::vector<uint8_t> bomb(snapshot.begin(), snapshot.begin() + kDeltaCount);
  const uint64_t count = uint64_t{1} << 22;
  const auto z = zstd(std::vector<uint8_t>(count, 1));
  bomb.resize(kDeltaCount + 16);
  poke(bomb, kDeltaCount, count);
  poke(bomb, kDeltaCount + 8, static_cast<uint64_t>(z.size()));
  bomb.insert(bomb.end(), z.begin(), z.end());
  bomb.resize(size_t{64} << 10, 0);  // what the old 64-leaves-per-byte bound wanted to see
  PeakAllocation peak;
  const std::string why = error_of([&] { apply_map_delta(nullptr, bomb, g.shared()); });
  EXPECT_NE(why.find("map delta"), std::string::npos) << why;
  EXPECT_LT(peak.growth(), size_t{1} << 20) << why;
  // With a valid row-group structure of empty groups, the leaf bound itself refuses it.
  std::vector<uint8_t> framed(bomb.begin(), bomb.begin() + static_cast<std::ptrdiff_t>(kDeltaCount + 16 + z.size()));
  for (int group = 0; group < 4; ++group) {
    framed.resize(framed.size() + 16, 0);  // no rows, no frame
    framed.push_back(group < 3 ? 3 : 4);   // kind (format 4): code residuals, then binary16 residuals
    framed.push_back(group < 3 ? 8 : 8);   // width: B, then D
    framed.resize(framed.size() + 8, 0);   // an empty residual block
  }
  PeakAllocation peak2;
  const std::string why2 = error_of([&] { apply_map_delta(nullptr, framed, g.shared()); });
  EXPECT_NE(why2.find("new leaves need more corners"), std::string::npos) << why2;
  EXPECT_LT(peak2.growth(), size_t{1} << 20) << why2;
}

TEST(HostileDecode, DeltaTruncatedAtEveryOffsetAndOversizedCounts) {
  testing_support::GrowingMap g(FeatureMode::kDnmap);
  const BakedMap v1 = g.step(0, 1);
  const BakedMap v2 = g.step(1, 1);
  const auto delta = encode_map_delta(&v1, 1, v2);
  const auto snapshot = encode_map_delta(nullptr, 0, v2);
  for (const auto* body : {&delta, &snapshot}) {
    const BakedMap* base = body == &delta ? &v1 : nullptr;
    ASSERT_NO_THROW(apply_map_delta(base, *body, g.shared()));
    for (size_t n = 0; n < body->size(); ++n)
      EXPECT_THROW(apply_map_delta(base, std::span(*body).first(n), g.shared()), Error) << "truncated to " << n;
    uint64_t count;
    std::memcpy(&count, body->data() + kDeltaCount, 8);
    for (uint64_t forged : {count + 1, uint64_t{1} << 22, uint64_t{1} << 40, std::numeric_limits<uint64_t>::max()}) {
      auto bad = *body;
      poke(bad, kDeltaCount, forged);
      PeakAllocation peak;
      EXPECT_THROW(apply_map_delta(base, bad, g.shared()), Error) << "leaf count " << forged;
      EXPECT_LT(peak.growth(), 8 * body->size() + (size_t{1} << 20)) << "leaf count " << forged;
    }
  }
}

TEST(HostileDecode, SharedModelAndEnvelopeTruncatedAtEveryOffset) {
  testing_support::GrowingMap g(FeatureMode::kDnmap);
  const auto model = g.shared().encode();
  ASSERT_NO_THROW(SharedModel::decode(model));
  for (size_t n = 0; n < model.size(); ++n)
    EXPECT_THROW(SharedModel::decode(std::span(model).first(n)), Error) << n;
  TileHeader h;
  h.tile_version = 3;
  const auto tile = encode_tile(h, encode_map_delta(nullptr, 0, g.step(0, 1)));
  for (size_t n = 0; n < tile.size(); ++n) EXPECT_THROW(decode_tile(std::span(tile).first(n)), Error) << n;
}

}  // namespace
}  // namespace dnmap
