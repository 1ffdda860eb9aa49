#pragma once
// Assembles each region's map from full snapshots (the transient-local tile topic) and deltas (the
// reliable delta stream), in tile-version order: a delta applies to the version it names as its base;
// one that arrives early waits (bounded); a missing delta is a gap that the region's next snapshot
// repairs. Bodies name the shared model version they decode with; an update whose model has not
// arrived waits for it. No DDS and no threads: TileFollower drives it, tests drive it directly.
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "dnmap/baked_map.hpp"
#include "dnmap/messages.hpp"
#include "dnmap/neural_map.hpp"
#include "dnmap/region_grid.hpp"

namespace dnmap::client {

// Tile envelope body formats (docs/protocol.md, "Tile envelope").
inline constexpr uint32_t kBodyDnmMap = 1;    // a whole .dnm map with its own copy of the shared model
inline constexpr uint32_t kBodyMapDelta = 2;  // a DNMD map delta (base version 0: a full snapshot)

struct AssembledTile {
  RegionKey region;
  std::shared_ptr<const BakedMap> map;
  uint64_t tile_version = 0;
  uint64_t model_version = 0;
  uint64_t bytes = 0;  // the payload that made this version
  bool from_delta = false;
};

struct AssemblerStats {
  uint64_t snapshots_applied = 0, deltas_applied = 0;
  uint64_t stale = 0;    // updates not newer than the held version
  uint64_t gaps = 0;     // deltas whose base is newer than the held version (a delta was lost)
  uint64_t dropped = 0;  // waiting updates discarded (bound reached, or superseded)
  uint64_t waiting = 0;  // updates waiting for their base or their model now
};

class TileAssembler {
 public:
  explicit TileAssembler(size_t max_waiting_per_region = 64) : max_waiting_(max_waiting_per_region) {}

  // An update from the snapshot topic (`delta` false) or the delta stream (`delta` true). Returns the
  // versions of its region that became current, oldest first (none when it waits or is stale). Throws
  // dnmap::Error for an update that cannot be valid (corrupt envelope, header not matching the sample,
  // a delta body that does not apply to its named base); the held version then stays.
  std::vector<AssembledTile> offer(const msg::TileUpdate& update, bool delta);
  // A shared model version arrived: updates waiting for it are assembled now. Errors of those updates
  // are collected in `errors` (one line each) instead of thrown.
  std::vector<AssembledTile> add_model(uint64_t version, const SharedModel& model, std::vector<std::string>& errors);
  void remove(const RegionKey& region);  // forgets the region and what waits for it

  std::optional<AssembledTile> current(const RegionKey& region) const;
  const AssemblerStats& stats() const { return stats_; }

 private:
  struct Region {
    std::optional<AssembledTile> held;
    std::optional<msg::TileUpdate> snapshot;      // the newest snapshot waiting for its model
    std::map<uint64_t, msg::TileUpdate> deltas;  // waiting deltas by tile version
  };
  void apply_snapshot(Region& region, const msg::TileUpdate& update, std::vector<AssembledTile>& out);
  void apply_delta(Region& region, const msg::TileUpdate& update, std::vector<AssembledTile>& out);
  void drain(Region& region, std::vector<AssembledTile>& out);
  void count_waiting();
  const SharedModel* model(uint64_t version) const;

  size_t max_waiting_;
  std::map<uint64_t, SharedModel> models_;  // the few most recent versions
  std::map<RegionKey, Region> regions_;
  AssemblerStats stats_;
};

}  // namespace dnmap::client
