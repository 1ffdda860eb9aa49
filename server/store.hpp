#pragma once
// The server's durable state in one SQLite database (WAL mode, synchronous=FULL): every accepted submap,
// the regions each one touches, the shared model versions, and the latest tile of each region.
// A submap is committed before put_submap() returns, so the server acknowledges only what is on disk.
// Thread-safe: one connection, and every method holds the store's lock (transactions never interleave).
#include <cstdint>
#include <filesystem>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "dnmap/region_grid.hpp"
#include "dnmap/submap.hpp"

struct sqlite3;

namespace dnmap::server {

struct SubmapKey {
  std::string robot_id;
  uint64_t sequence = 0;
  auto operator<=>(const SubmapKey&) const = default;
};

struct TileRecord {
  RegionKey region;
  uint64_t tile_version = 0;
  uint64_t model_version = 0;
  std::vector<uint8_t> payload;
};

struct RegionState {
  RegionKey region;
  uint64_t generation = 0;          // bumped by every submap that touches the region
  uint64_t trained_generation = 0;  // generation the stored tile was trained on
  uint64_t tile_version = 0;
  double dirty_since = 0.0;  // unix seconds of the oldest untrained submap (staleness)
  bool dirty() const { return generation > trained_generation; }
};

struct RobotCounts {
  std::string robot_id;
  uint64_t accepted = 0;
  uint64_t max_sequence = 0;
};

class Store {
 public:
  explicit Store(const std::filesystem::path& path);
  ~Store();
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  enum class PutResult { kInserted, kDuplicate };
  // Stores the submap and marks `regions` dirty in one transaction; a (robot, sequence) already stored is
  // a duplicate and changes nothing.
  PutResult put_submap(const Submap& submap, const std::vector<RegionKey>& regions);
  bool has_submap(const std::string& robot_id, uint64_t sequence) const;
  std::optional<Submap> get_submap(const std::string& robot_id, uint64_t sequence) const;
  std::vector<SubmapKey> submaps_in_region(const RegionKey& region) const;
  // The regions a stored submap feeds (as ingest recorded them), sorted.
  std::vector<RegionKey> regions_of(const std::string& robot_id, uint64_t sequence) const;
  uint64_t submap_count() const;
  // Up to `limit` stored submaps in arrival order after the one with arrival number `after` (0: from the
  // first), each with its arrival number (for paging).
  std::vector<std::pair<int64_t, SubmapKey>> submaps_after(int64_t after, size_t limit) const;
  std::vector<RobotCounts> robot_counts() const;

  void put_model(uint64_t version, const std::vector<uint8_t>& payload);
  std::optional<std::pair<uint64_t, std::vector<uint8_t>>> latest_model() const;

  // Stores a region's new tile; the region stays dirty if submaps arrived after `trained_generation`.
  void put_tile(const TileRecord& tile, uint64_t trained_generation);
  // Replaces a region's stored tile (the same map under a new version) without touching its training state.
  void replace_tile(const TileRecord& tile);
  // Records that the region was trained on `trained_generation` without producing a tile (no samples
  // fell inside it: only its margin was touched).
  void mark_trained(const RegionKey& region, uint64_t trained_generation);
  // Every region becomes dirty (a new shared model: every tile is re-trained against it).
  void mark_all_dirty();
  std::optional<TileRecord> tile(const RegionKey& region) const;
  std::vector<TileRecord> tiles() const;
  std::vector<RegionState> regions() const;
  std::vector<RegionState> dirty_regions() const;  // most stale first

 private:
  void exec(const char* sql) const;
  sqlite3* db_ = nullptr;
  mutable std::recursive_mutex mutex_;
  std::string path_;
};

}  // namespace dnmap::server
