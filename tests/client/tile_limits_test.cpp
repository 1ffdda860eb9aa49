// The client assembler's own bounds and removals through its API (AssemblerLimits, remove()): regions
// held or waiting are bounded, a removal must name the version it removes and applies only to that
// version or a later one. The forged-tile cases that also apply to older clients: hostile_tiles_test.cpp.
#include <gtest/gtest.h>

#include "../core/growing_map.hpp"
#include "assembler_fixture.hpp"
#include "dnmap/client/tile_assembler.hpp"
#include "dnmap/tile_codec.hpp"

namespace dnmap::client {
namespace {

using testing_support::Stream;

const Stream& stream() {
  static const Stream s = testing_support::delta_stream(6, 4);  // snapshots at v1, v5
  return s;
}

TileAssembler with_model() {
  return testing_support::assembler_with_model(stream());
}

msg::TileUpdate forged(const msg::TileUpdate& u, uint64_t version, int32_t x, int32_t y) {
  const DecodedTile t = decode_tile(u.payload);
  TileHeader h = t.header;
  h.region_x = x;
  h.region_y = y;
  h.tile_version = version;
  return msg::TileUpdate{x, y, version, h.model_version, msg::TileOp::update, encode_tile(h, t.body)};
}

uint64_t held(const TileAssembler& a, RegionKey key = {2, -1}) {
  const auto t = a.current(key);
  return t ? t->tile_version : 0;
}

TEST(TileLimits, RegionsAreBounded) {
  const Stream& s = stream();
  AssemblerLimits limits;
  limits.max_regions = 10;
  TileAssembler a(limits);
  std::vector<std::string> errors;
  a.add_model(1, s.shared, errors);
  for (int32_t x = 0; x < 10; ++x) a.offer(forged(s.snapshot_of[0], 1, x, 0), false);
  EXPECT_EQ(a.regions(), 10u);
  EXPECT_THROW(a.offer(forged(s.snapshot_of[0], 1, 10, 0), false), Error);
  // A removal frees a region.
  EXPECT_TRUE(a.remove(msg::TileUpdate{0, 0, 1, 1, msg::TileOp::remove, {}}));
  EXPECT_NO_THROW(a.offer(forged(s.snapshot_of[0], 1, 10, 0), false));
}

TEST(TileLimits, RemovalsNameTheVersionTheyRemove) {
  const Stream& s = stream();
  TileAssembler a = with_model();
  a.offer(s.snapshot_of[4], false);  // v5
  const msg::TileUpdate unversioned{2, -1, 0, 0, msg::TileOp::remove, {}};
  EXPECT_THROW(a.remove(unversioned), Error);
  EXPECT_FALSE(a.remove(msg::TileUpdate{2, -1, 4, 1, msg::TileOp::remove, {}}));  // older than the held v5
  msg::TileUpdate with_payload{2, -1, 5, 1, msg::TileOp::remove, {1, 2, 3}};
  EXPECT_THROW(a.remove(with_payload), Error);
  EXPECT_EQ(held(a), 5u);
  EXPECT_TRUE(a.remove(msg::TileUpdate{2, -1, 5, 1, msg::TileOp::remove, {}}));
  EXPECT_EQ(held(a), 0u);
  a.offer(s.snapshot_of[5], false);
  EXPECT_EQ(held(a), 6u);
}

}  // namespace
}  // namespace dnmap::client
