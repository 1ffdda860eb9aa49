// make_tile / open_tile (dnmap/tile_map.hpp): what the server makes, a client opens to the same map.
#include "dnmap/tile_map.hpp"

#include <gtest/gtest.h>

#include "dnmap/tile_delta.hpp"
#include "growing_map.hpp"

namespace dnmap {
namespace {

// Two maps are the same when their canonical snapshots are byte for byte the same.
std::vector<uint8_t> canonical(const BakedMap& m) {
  return encode_map_delta(nullptr, 0, m);
}

TEST(TileMap, SnapshotsAndDeltasOpenToTheMapsTheyWereMadeFrom) {
  testing_support::GrowingMap g(FeatureMode::kDnmap);
  const BakedMap v1 = g.step(0, 3), v2 = g.step(1, 3);
  TileHeader h{3, -4, 1, 7, 0};
  const auto snapshot = make_tile(h, v1);
  const DecodedTile s = decode_tile(snapshot);
  EXPECT_EQ(s.header.body_format, kBodyMapDelta);
  EXPECT_EQ(s.header.region_x, 3);
  EXPECT_EQ(s.header.model_version, 7u);
  EXPECT_EQ(tile_base_version(s), 0u);
  EXPECT_EQ(canonical(open_tile(s, nullptr, g.shared())), canonical(v1));

  h.tile_version = 2;
  const auto delta = make_tile(h, v2, &v1);
  const DecodedTile d = decode_tile(delta);
  EXPECT_EQ(tile_base_version(d), 1u);
  EXPECT_LT(delta.size(), make_tile(h, v2).size());  // the delta carries less than the snapshot
  EXPECT_EQ(canonical(open_tile(d, &v1, g.shared())), canonical(v2));
  EXPECT_THROW(open_tile(d, nullptr, g.shared()), Error);   // a delta without its base
  EXPECT_THROW(open_tile(s, &v1, g.shared()), Error);       // a snapshot applied to a base
  EXPECT_THROW(make_tile(h, v1, &v2), Error);               // v1 is no extension of v2 (leaves missing)
  h.tile_version = 0;
  EXPECT_THROW(make_tile(h, v2, &v1), Error);               // no version below 0 to be a delta from
}

TEST(TileMap, UnknownBodyFormatsAreRefused) {
  testing_support::GrowingMap g(FeatureMode::kDnmap);
  const BakedMap v1 = g.step(0, 1);
  TileHeader h{0, 0, 1, 1, 9};
  const auto bytes = encode_tile(h, canonical(v1));
  const DecodedTile t = decode_tile(bytes);
  EXPECT_THROW(tile_base_version(t), Error);
  EXPECT_THROW(open_tile(t, nullptr, g.shared()), Error);
}

}  // namespace
}  // namespace dnmap
