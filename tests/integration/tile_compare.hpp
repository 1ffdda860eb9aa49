#pragma once
// The multi-process tests' oracle for "the client caught up": the tiles a follower holds against the tiles
// in the server's store, decoded here with the stored shared model.
#include <string>

#include "dnmap/baked_map.hpp"
#include "dnmap/client/tile_follower.hpp"
#include "dnmap/server/store.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"

namespace dnmap::itest {

// The follower's tiles against the store's: the same regions at the same versions, the same bits.
// Returns the number of tiles compared; nothing when the follower does not hold them all yet.
inline size_t identical_tiles(const client::TileFollower& follower, const server::Store& store,
                              std::string& why) {
  const auto stored = store.tiles();
  const auto model = store.latest_model();
  if (stored.empty() || !model) {
    why = "the store has no tile or model yet";
    return 0;
  }
  const SharedModel shared = SharedModel::decode(model->second);
  const auto held = follower.tiles().snapshot();
  for (const auto& t : stored) {
    const auto it = held->find(t.region);
    if (it == held->end() || it->second.tile_version != t.tile_version) {
      why = "region " + std::to_string(t.region.x) + "," + std::to_string(t.region.y) + " held at v" +
            (it == held->end() ? std::string("-") : std::to_string(it->second.tile_version)) + ", stored v" +
            std::to_string(t.tile_version);
      return 0;
    }
    const auto map = std::dynamic_pointer_cast<const BakedMap>(it->second.field);
    if (!map) {
      why = "a held tile is not a baked map";
      return 0;
    }
    const BakedMap server_map = apply_map_delta(nullptr, decode_tile(t.payload).body, shared);
    if (encode_map(*map) != encode_map(server_map)) {
      why =
          "region " + std::to_string(t.region.x) + "," + std::to_string(t.region.y) + " differs in its bits";
      return 0;
    }
  }
  return stored.size();
}

}  // namespace dnmap::itest
