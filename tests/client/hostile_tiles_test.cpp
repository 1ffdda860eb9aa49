// Forged tiles against the client's assembly (docs/protocol.md, "Versions and removals", "Limits"): a
// tile with version 2^64 - 1 does not hold its region, a delta must step one version, a removal must name
// the version it removes (tile_limits_test.cpp), waiting updates are bounded over all regions and in bytes, a burst of model
// versions cannot strand the held tiles, and a bomb tile is refused without allocating for it.
#include <gtest/gtest.h>

#include <cstring>
#include <limits>

#include "../alloc_counter.hpp"
#include "../core/growing_map.hpp"
#include "assembler_fixture.hpp"
#include "dnmap/client/tile_assembler.hpp"
#include "dnmap/client/tile_set.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"

namespace dnmap::client {
namespace {

using testing_support::PeakAllocation;
using testing_support::Stream;
constexpr uint64_t kMax = std::numeric_limits<uint64_t>::max();
// The assembler's default bounds (AssemblerLimits), spelled out so that this file also builds against
// clients from before them (to show that each test fails there).
constexpr size_t kMaxWaiting = 1024, kMaxWaitingBytes = size_t{256} << 20;

const Stream& stream() {
  static const Stream s = testing_support::delta_stream(11, 4);  // snapshots at v1, v5, v9
  return s;
}

TileAssembler with_model() {
  return testing_support::assembler_with_model(stream());
}

// `u`'s body in a fresh envelope naming another region, version or model (a forger's copy).
msg::TileUpdate forged(const msg::TileUpdate& u, uint64_t version, int32_t x = 2, int32_t y = -1, uint64_t model = 1) {
  const DecodedTile t = decode_tile(u.payload);
  TileHeader h = t.header;
  h.region_x = x;
  h.region_y = y;
  h.tile_version = version;
  h.model_version = model;
  return msg::TileUpdate{x, y, version, model, msg::TileOp::update, encode_tile(h, t.body)};
}

uint64_t held(const TileAssembler& a, RegionKey key = {2, -1}) {
  const auto t = a.current(key);
  return t ? t->tile_version : 0;
}

TEST(HostileTiles, MaxVersionSnapshotDoesNotHoldTheRegion) {
  const Stream& s = stream();
  TileAssembler a = with_model();
  a.offer(s.snapshot_of[4], false);  // v5
  ASSERT_EQ(held(a), 5u);
  a.offer(forged(s.snapshot_of[0], kMax), false);  // the v1 map as version 2^64 - 1
  // The server's next version replaces it, as a snapshot (a delta waits for its base: the v6 delta is
  // based on v5, which the client no longer holds).
  a.offer(s.snapshot_of[5], false);
  EXPECT_EQ(held(a), 6u);
  EXPECT_EQ(encode_map(*a.current({2, -1})->map), encode_map(s.maps[5]));
  // And the deltas after it continue it.
  a.offer(s.published[6], true);
  EXPECT_EQ(held(a), 7u);
  // Stale versions (the held one, just below it) are still ignored.
  a.offer(s.snapshot_of[4], false);
  EXPECT_EQ(held(a), 7u);
}

TEST(HostileTiles, TileSetTakesTheNextVersionAfterAMaxVersion) {
  TileSet set(RegionGrid(40.0, 0.0));
  auto tile = std::make_shared<const BakedMap>(stream().maps[0]);
  EXPECT_TRUE(set.put({0, 0}, {tile, 5, 1}));
  EXPECT_TRUE(set.put({0, 0}, {tile, kMax, 1}));
  EXPECT_TRUE(set.put({0, 0}, {tile, 6, 1}));
  EXPECT_EQ(set.snapshot()->at({0, 0}).tile_version, 6u);
  EXPECT_FALSE(set.put({0, 0}, {tile, 6, 1}));
  EXPECT_FALSE(set.put({0, 0}, {tile, 2, 1}));
}

TEST(HostileTiles, ADeltaMustStepOneVersion) {
  const Stream& s = stream();
  TileAssembler a = with_model();
  a.offer(s.snapshot_of[4], false);                                 // v5
  EXPECT_THROW(a.offer(forged(s.published[5], kMax), true), Error);  // the v5 -> v6 delta as v5 -> 2^64 - 1
  EXPECT_THROW(a.offer(forged(s.published[5], 8), true), Error);
  EXPECT_EQ(held(a), 5u);
  EXPECT_EQ(a.offer(s.published[5], true).size(), 1u);
  EXPECT_EQ(held(a), 6u);
  msg::TileUpdate zero = s.snapshot_of[5];
  zero.tile_version = 0;
  EXPECT_THROW(a.offer(zero, false), Error);
}

// 2000 regions of deltas whose base never comes: what waits is bounded over all regions.
TEST(HostileTiles, WaitingUpdatesAreBoundedOverAllRegions) {
  const Stream& s = stream();
  TileAssembler a = with_model();
  for (int32_t x = 0; x < 2000; ++x) a.offer(forged(s.published[5], 6, x, 7), true);
  EXPECT_LE(a.stats().waiting, kMaxWaiting);
  EXPECT_GE(a.stats().dropped, 2000u - kMaxWaiting);
  // The region being followed still assembles.
  a.offer(s.snapshot_of[4], false);
  a.offer(s.published[5], true);
  EXPECT_EQ(held(a), 6u);
}

// 300 deltas of 1 MiB each (a valid envelope and DNMD header, then filler) for regions without a base:
// what the assembler keeps stays below its byte bound.
TEST(HostileTiles, WaitingBytesAreBounded) {
  const Stream& s = stream();
  TileAssembler a = with_model();
  const DecodedTile real = decode_tile(s.published[5].payload);
  std::vector<uint8_t> body(real.body.begin(), real.body.begin() + 16);  // magic, version, flags, base 5
  body.resize(size_t{1} << 20, 0x5a);
  PeakAllocation peak;
  for (int32_t x = 0; x < 300; ++x) {
    TileHeader h = real.header;
    h.region_x = x;
    h.region_y = 9;
    a.offer(msg::TileUpdate{x, 9, 6, 1, msg::TileOp::update, encode_tile(h, body)}, true);
  }
  EXPECT_LT(peak.growth(), kMaxWaitingBytes + (size_t{8} << 20));
}

TEST(HostileTiles, ABurstOfModelVersionsDoesNotStrandTheHeldTiles) {
  const Stream& s = stream();
  TileAssembler a = with_model();
  a.offer(s.snapshot_of[4], false);  // v5, model 1
  std::vector<std::string> errors;
  for (uint64_t v = 1000; v < 1016; ++v) a.add_model(v, s.shared, errors);
  // The delta v6 names model 1: it is still there.
  EXPECT_EQ(a.offer(s.published[5], true).size(), 1u);
  EXPECT_EQ(held(a), 6u);
}

// A snapshot whose body claims 4 million leaves in 64 KiB: refused with a clear error, nothing allocated
// for it, and the held version stays.
TEST(HostileTiles, BombTileIsRefusedAndTheHeldVersionStays) {
  const Stream& s = stream();
  TileAssembler a = with_model();
  a.offer(s.snapshot_of[4], false);
  const DecodedTile real = decode_tile(s.snapshot_of[5].payload);
  const std::vector<uint8_t> body = testing_support::bomb_snapshot_body(real.body);
  TileHeader h = real.header;
  const msg::TileUpdate bomb{2, -1, 6, 1, msg::TileOp::update, encode_tile(h, body)};
  PeakAllocation peak;
  try {
    a.offer(bomb, false);
    ADD_FAILURE() << "the bomb was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("map delta"), std::string::npos) << e.what();
  }
  EXPECT_LT(peak.growth(), size_t{1} << 20);
  EXPECT_EQ(held(a), 5u);
}

}  // namespace
}  // namespace dnmap::client
