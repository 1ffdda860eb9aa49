// The client's assembly of snapshots and deltas: with deltas lost, reordered or early, a client ends bit
// for bit on the map a client reading only the final snapshot holds; a gap is noticed and repaired by the
// next snapshot; corrupt updates are refused and the held version stays.
#include <gtest/gtest.h>

#include "../core/growing_map.hpp"
#include "assembler_fixture.hpp"
#include "dnmap/client/tile_assembler.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"

namespace dnmap::client {
namespace {

using testing_support::Stream;

const Stream& stream() {
  static const Stream s = testing_support::delta_stream(11, 4);
  return s;
}

TileAssembler with_model() {
  return testing_support::assembler_with_model(stream());
}

std::vector<uint8_t> held_bytes(const TileAssembler& a) {
  const auto t = a.current({2, -1});
  return t ? encode_map(*t->map) : std::vector<uint8_t>{};
}

TEST(TileAssembler, DeltasInOrderMatchTheSnapshotsOfEveryVersion) {
  const Stream& s = stream();
  TileAssembler a = with_model();
  for (size_t i = 0; i < s.published.size(); ++i) {
    const auto out = a.offer(s.published[i], s.is_delta[i]);
    ASSERT_EQ(out.size(), 1u) << "version " << i + 1;
    EXPECT_EQ(out[0].tile_version, i + 1);
    ASSERT_EQ(held_bytes(a), encode_map(s.maps[i])) << "version " << i + 1;
  }
  EXPECT_EQ(a.stats().deltas_applied, 8u);
  EXPECT_EQ(a.stats().gaps, 0u);
  // The deltas are a fraction of the snapshots they stand for.
  size_t delta_bytes = 0, snapshot_bytes = 0;
  for (size_t i = 0; i < s.published.size(); ++i)
    if (s.is_delta[i]) delta_bytes += s.published[i].payload.size(), snapshot_bytes += s.snapshot_of[i].payload.size();
  EXPECT_LT(delta_bytes, snapshot_bytes);
}

TEST(TileAssembler, LostDeltaIsAGapRepairedByTheNextSnapshot) {
  const Stream& s = stream();
  // A client that only reads snapshots: here the final version's (what a late joiner receives).
  TileAssembler only_snapshots = with_model();
  only_snapshots.offer(s.snapshot_of.back(), false);
  TileAssembler a = with_model();
  for (size_t i = 0; i < s.published.size(); ++i) {
    const uint64_t v = i + 1;
    if (v == 3 || v == 6 || v == 7) continue;  // lost deliveries
    a.offer(s.published[i], s.is_delta[i]);
    if (v == 4) {
      EXPECT_EQ(a.current({2, -1})->tile_version, 2u) << "v4 must wait for the missing v3";
    }
  }
  EXPECT_GE(a.stats().gaps, 2u);
  EXPECT_EQ(a.current({2, -1})->tile_version, 11u);
  EXPECT_EQ(held_bytes(a), held_bytes(only_snapshots));
  EXPECT_EQ(held_bytes(a), encode_map(s.maps.back()));
}

TEST(TileAssembler, EarlyDeltasWaitForTheirBaseAndModel) {
  const Stream& s = stream();
  TileAssembler a;  // no model yet
  // A late joiner: the delta history arrives before the snapshot it continues, the model last.
  for (int v = 11; v >= 9; --v) EXPECT_TRUE(a.offer(s.published[v - 1], s.is_delta[v - 1]).empty());
  EXPECT_EQ(a.stats().waiting, 3u);
  std::vector<std::string> errors;
  const auto out = a.add_model(1, s.shared, errors);
  EXPECT_TRUE(errors.empty());
  ASSERT_EQ(out.size(), 3u);
  EXPECT_EQ(out.back().tile_version, 11u);
  EXPECT_EQ(held_bytes(a), encode_map(s.maps.back()));
  EXPECT_EQ(a.stats().waiting, 0u);
  // Old versions arriving late change nothing.
  a.offer(s.published[4], false);
  a.offer(s.published[9], true);
  EXPECT_EQ(a.current({2, -1})->tile_version, 11u);
  EXPECT_EQ(a.stats().stale, 2u);
}

TEST(TileAssembler, CorruptUpdatesAreRefusedAndTheHeldVersionStays) {
  const Stream& s = stream();
  TileAssembler a = with_model();
  a.offer(s.published[0], false);
  auto bad = s.published[1];
  bad.payload[bad.payload.size() / 2] ^= 0x10;  // envelope CRC
  EXPECT_THROW(a.offer(bad, true), Error);
  auto wrong_region = s.published[1];
  wrong_region.region_x = 3;
  EXPECT_THROW(a.offer(wrong_region, true), Error);
  EXPECT_THROW(a.offer(s.published[1], false), Error);  // a delta on the snapshot topic
  EXPECT_EQ(a.current({2, -1})->tile_version, 1u);
  EXPECT_EQ(a.offer(s.published[1], true).size(), 1u);
}

}  // namespace
}  // namespace dnmap::client
