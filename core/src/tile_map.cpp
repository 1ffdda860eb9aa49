#include "dnmap/tile_map.hpp"

#include <string>

#include "dnmap/tile_delta.hpp"

namespace dnmap {

std::vector<uint8_t> make_tile(TileHeader header, const BakedMap& map, const BakedMap* base) {
  header.body_format = kBodyMapDelta;
  if (base && header.tile_version == 0) throw Error("make_tile: a delta needs a tile version above its base's");
  return encode_tile(header, encode_map_delta(base, base ? header.tile_version - 1 : 0, map));
}

uint64_t tile_base_version(const DecodedTile& tile) {
  switch (tile.header.body_format) {
    case kBodyDnmMap:
      return 0;
    case kBodyMapDelta:
      return map_delta_base(tile.body);
    default:
      throw Error("unknown body format " + std::to_string(tile.header.body_format));
  }
}

BakedMap open_tile(const DecodedTile& tile, const BakedMap* base, const SharedModel& shared,
                   const MapLimits& limits) {
  switch (tile.header.body_format) {
    case kBodyDnmMap:
      if (base) throw Error("a .dnm map body is no delta");
      return decode_map(tile.body, limits);
    case kBodyMapDelta:
      return apply_map_delta(base, tile.body, shared, nullptr, limits);
    default:
      throw Error("unknown body format " + std::to_string(tile.header.body_format));
  }
}

}  // namespace dnmap
