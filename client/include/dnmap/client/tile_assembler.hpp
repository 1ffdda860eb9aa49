#pragma once
// Assembles each region's map from full snapshots (the transient-local tile topic) and deltas (the
// reliable delta stream), in tile-version order: a delta applies to the version it names as its base;
// one that arrives early waits (bounded); a missing delta is a gap that the region's next snapshot
// repairs. Bodies name the shared model version they decode with; an update whose model has not
// arrived waits for it. No DDS and no threads: TileFollower drives it, tests drive it directly.
//
// Nothing on the wire is trusted (docs/protocol.md, "Versions and removals" and "Limits"): versions follow
// tile_version_is_stale (dnmap/tile_codec.hpp), a delta steps exactly one version, a removal names the
// version it removes, bodies decode within kTileMapLimits, and everything that waits is bounded per region,
// in total and in bytes, as are the regions and the models held.
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "dnmap/baked_map.hpp"
#include "dnmap/neural_map.hpp"
#include "dnmap/region_grid.hpp"
#include "dnmap/tile_map.hpp"  // the body formats a tile may hold (kBodyDnmMap, kBodyMapDelta)
#include "dnmap/transport/messages.hpp"

namespace dnmap::client {

struct AssemblerLimits {
  size_t max_waiting_per_region = 64;          // deltas waiting for their base or model, per region
  size_t max_waiting = 1024;                   // snapshots and deltas waiting, over all regions
  size_t max_waiting_bytes = size_t{256} << 20;  // their payloads
  size_t max_regions = 65536;                  // regions held or waiting (the tile topics' max_instances)
  size_t max_models = 8;                       // shared model versions kept
};

struct AssembledTile {
  RegionKey region;
  std::shared_ptr<const BakedMap> map;
  uint64_t tile_version = 0;
  uint64_t model_version = 0;
  uint64_t bytes = 0;  // the payload that made this version
  bool from_delta = false;
};

struct AssemblerStats {
  uint64_t snapshots_applied = 0, deltas_applied = 0, removals_applied = 0;
  uint64_t stale = 0;    // updates and removals not newer than the held version
  uint64_t gaps = 0;     // deltas whose base is newer than the held version (a delta was lost)
  uint64_t dropped = 0;  // waiting updates discarded (a bound reached, superseded, or corrupt)
  uint64_t waiting = 0;  // updates waiting for their base or their model now
  uint64_t waiting_bytes = 0;
  uint64_t resets = 0;   // snapshots that replaced a newer held version (docs/protocol.md)
};

class TileAssembler {
 public:
  explicit TileAssembler(AssemblerLimits limits = {}) : limits_(limits) {}

  // An update from the snapshot topic (`delta` false) or the delta stream (`delta` true). Returns the
  // versions of its region that became current, oldest first (none when it waits or is stale). Throws
  // dnmap::Error for an update that cannot be valid (corrupt envelope, header not matching the sample,
  // version 0, a delta not stepping one version from its base, a body that does not decode within the
  // limits or does not apply to its named base, a new region beyond max_regions); the held version stays.
  std::vector<AssembledTile> offer(const msg::TileUpdate& update, bool delta);
  // A TILE_REMOVE from the snapshot topic: forgets the region (held tile and what waits for it) when the
  // removal's tile_version is at least the held version; false when it is older (stale). Throws for a
  // removal of version 0, or with a payload.
  bool remove(const msg::TileUpdate& removal);
  // A shared model version arrived: updates waiting for it are assembled now. Errors of those updates
  // are collected in `errors` (one line each) instead of thrown.
  std::vector<AssembledTile> add_model(uint64_t version, const SharedModel& model, std::vector<std::string>& errors);
  void remove(const RegionKey& region);  // forgets the region and what waits for it (the client's choice)

  std::optional<AssembledTile> current(const RegionKey& region) const;
  const AssemblerStats& stats() const { return stats_; }
  size_t regions() const { return regions_.size(); }
  size_t models() const { return models_.size(); }

 private:
  struct Waiting {
    msg::TileUpdate update;
    uint64_t arrival = 0;
  };
  struct Region {
    std::optional<AssembledTile> held;
    std::optional<Waiting> snapshot;       // the newest snapshot waiting for its model
    std::map<uint64_t, Waiting> deltas;    // waiting deltas by tile version
  };
  struct Model {
    SharedModel shared;
    uint64_t arrival = 0;
  };
  // Where a waiting update is, by arrival (oldest first), for the bounds over all regions.
  struct WaitingRef {
    RegionKey region;
    bool snapshot = false;
    uint64_t version = 0;
  };
  Region& region_for(const RegionKey& key);
  void prune(const RegionKey& key);  // forgets a region that holds and waits for nothing
  void apply_snapshot(Region& region, const msg::TileUpdate& update, std::vector<AssembledTile>& out);
  void apply_delta(Region& region, const msg::TileUpdate& update, std::vector<AssembledTile>& out);
  void drain(Region& region, std::vector<AssembledTile>& out);
  void wait_snapshot(const RegionKey& key, Region& region, const msg::TileUpdate& update);
  void wait_delta(const RegionKey& key, Region& region, const msg::TileUpdate& update);
  void forget_snapshot(Region& region);
  void forget_delta(Region& region, std::map<uint64_t, Waiting>::iterator it);
  void forget_region(std::map<RegionKey, Region>::iterator it);
  void enforce_bounds();
  void count_waiting();
  const SharedModel* model(uint64_t version) const;

  AssemblerLimits limits_;
  std::map<uint64_t, Model> models_;
  std::map<RegionKey, Region> regions_;
  std::map<uint64_t, WaitingRef> waiting_order_;  // by arrival
  uint64_t arrivals_ = 0;
  uint64_t waiting_bytes_ = 0;
  AssemblerStats stats_;
};

}  // namespace dnmap::client
