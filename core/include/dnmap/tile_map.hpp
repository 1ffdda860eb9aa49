#pragma once
// A region's map as a tile: the envelope (tile_codec.hpp) around a map body. The server makes tiles and
// clients open them through this one pair, so the body formats live here, beside the envelope.
#include <cstdint>
#include <vector>

#include "dnmap/baked_map.hpp"
#include "dnmap/neural_map.hpp"
#include "dnmap/tile_codec.hpp"

namespace dnmap {

// What a tile's body holds (TileHeader::body_format).
inline constexpr uint32_t kBodyDnmMap = 1;    // a whole .dnm map with its own copy of the shared model (read only)
inline constexpr uint32_t kBodyMapDelta = 2;  // a DNMD map delta (tile_delta.hpp); base version 0: a snapshot

// The tile of `map` at `header` (its body_format set to kBodyMapDelta): a full snapshot, or with `base`
// (the map published as header.tile_version - 1) the delta from it. Throws dnmap::Error when `map` is no
// extension of `base`: then only a snapshot describes it.
std::vector<uint8_t> make_tile(TileHeader header, const BakedMap& map, const BakedMap* base = nullptr);

// The version a tile's body is a delta from: 0 for a snapshot or a .dnm map. Throws dnmap::Error for a
// body format this build does not know, or a body that is no map delta.
uint64_t tile_base_version(const DecodedTile& tile);

// The map a tile holds: a snapshot's alone (`base` nullptr), a delta's applied to `base` (the map of the
// version it names). The shared parts derive from `shared`; allocations are bounded by `limits`. Throws
// dnmap::Error naming the fault for any body that is not a valid map of its format (tile_delta.hpp).
BakedMap open_tile(const DecodedTile& tile, const BakedMap* base, const SharedModel& shared,
                   const MapLimits& limits = kTileMapLimits);

}  // namespace dnmap
