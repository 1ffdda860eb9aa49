#pragma once
// The server's durable state in one SQLite database (WAL mode, synchronous=FULL): every accepted submap,
// the regions each one touches, the shared model versions, and the latest tile of each region.
// A submap is committed before put_submap() returns, so the server acknowledges only what is on disk:
// with synchronous=FULL every commit fsyncs the write-ahead log, so a power cut loses no committed
// transaction (NORMAL would lose the commits since the last checkpoint). docs/operations.md says more.
// At open a bounded integrity check (PRAGMA quick_check) refuses a corrupt file, naming it.
// Thread-safe: one connection, and every method holds the store's lock (transactions never interleave).
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "dnmap/region_grid.hpp"
#include "dnmap/sample.hpp"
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
  uint64_t points = 0;
  Vec3d last_position = Vec3d::Zero();  // the pose of the submap with the highest sequence number
  Eigen::Quaterniond last_orientation = Eigen::Quaterniond::Identity();
};

// A region's replay as the store keeps it (server/region_trainer.hpp, RegionReplay): the samples its
// trainer learns from, how many it was offered, and the steps it had run.
struct ReplayRecord {
  SampleSet samples;
  uint64_t seen = 0;
  uint64_t iterations = 0;
};

struct StoreOptions {
  // Time budget of the integrity check at open (PRAGMA quick_check); 0 skips it. A check that does not
  // finish in time is abandoned (a large store), never counted as a failure.
  double integrity_check_s = 10.0;
};

// The disk (or SQLite's page limit) is full: nothing was written, and writing again later may succeed.
class StoreFull : public Error {
 public:
  using Error::Error;
};

class Store {
 public:
  // Throws dnmap::Error naming the file when it is not a store, has another schema or fails the check.
  explicit Store(const std::filesystem::path& path, const StoreOptions& options = {});
  ~Store();
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  enum class PutResult { kInserted, kDuplicate };
  // Stores the submap and marks `regions` dirty in one transaction; a (robot, sequence) already stored is
  // a duplicate and changes nothing. With shards, `handoff_to` names the holders that were down: the submap
  // is recorded for each of them in the same transaction (a duplicate's too, unless its points were pruned).
  PutResult put_submap(const Submap& submap, const std::vector<RegionKey>& regions,
                       const std::vector<std::string>& handoff_to = {});
  // Whether the submap was ever stored (a pruned one too: a re-sent copy stays a duplicate).
  bool has_submap(const std::string& robot_id, uint64_t sequence) const;
  // nullopt when it was never stored or has been pruned.
  std::optional<Submap> get_submap(const std::string& robot_id, uint64_t sequence) const;
  // The stored submaps of a region that its stored replay has not absorbed (all of them when it has none).
  std::vector<SubmapKey> submaps_in_region(const RegionKey& region) const;
  // The regions a stored submap feeds (as ingest recorded them), sorted.
  std::vector<RegionKey> regions_of(const std::string& robot_id, uint64_t sequence) const;
  uint64_t submap_count() const;  // every submap ever accepted, pruned ones too
  // Up to `limit` stored submaps in arrival order after the one with arrival number `after` (0: from the
  // first), each with its arrival number (for paging).
  std::vector<std::pair<int64_t, SubmapKey>> submaps_after(int64_t after, size_t limit) const;
  // Per robot: how many submaps are stored, the highest sequence number, points and the latest pose;
  // the robots with the most recent arrivals first, at most `limit`.
  std::vector<RobotCounts> robot_counts(size_t limit = SIZE_MAX) const;

  void put_model(uint64_t version, const std::vector<uint8_t>& payload);
  // A new shared model and every region dirty again, in one transaction: a crash leaves either the old
  // model with its tiles or the new one with every region to re-train, never tiles stuck on the old one.
  void install_model(uint64_t version, const std::vector<uint8_t>& payload);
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
  // Regions whose tile names an older model than the latest stored one become dirty (a store written by a
  // server that committed a model swap in two steps and crashed between them); returns how many.
  size_t dirty_tiles_of_older_models();
  std::optional<TileRecord> tile(const RegionKey& region) const;
  std::vector<TileRecord> tiles() const;
  std::vector<RegionState> regions() const;
  std::vector<RegionState> dirty_regions() const;  // most stale first

  // Retention (docs/operations.md, "Retention and quota"). Stores the region's replay and records that it
  // absorbed `absorbed` (submaps of the region whose samples were offered to it), then prunes every one of
  // them that all the regions it touches have absorbed: one transaction. Returns the submaps pruned.
  size_t put_replay(const RegionKey& region, const ReplayRecord& replay,
                    const std::vector<SubmapKey>& absorbed);
  std::optional<ReplayRecord> replay(const RegionKey& region) const;
  // The training steps of every stored replay (no samples read).
  std::vector<std::pair<RegionKey, uint64_t>> replay_iterations() const;
  // Bytes the database's live pages take (pages freed by pruning are reused, so they do not count);
  // the store quota (store.quota_gb) is checked against this.
  uint64_t used_bytes() const;
  uint64_t pruned_count() const;  // submaps pruned since the store was created

  // Hand-offs (docs/scaling.md, "A standby per region"): the submaps recorded for `shard`, at most `limit`;
  // one that shard has answered goes; how many each shard has left. A submap with hand-offs is not pruned.
  std::vector<SubmapKey> handoffs(const std::string& shard, size_t limit) const;
  void remove_handoff(const std::string& shard, const SubmapKey& key);
  std::map<std::string, uint64_t> handoff_counts() const;

 private:
  void exec(const char* sql) const;
  void add_column(const char* table, const char* column);  // an INTEGER NOT NULL DEFAULT 0, unless present
  void check_integrity(double seconds);
  [[noreturn]] void fail(const std::string& what) const;
  sqlite3* db_ = nullptr;
  mutable std::recursive_mutex mutex_;
  std::string path_;
};

// Of `dirty` (Store::dirty_regions: most stale first), the region the training thread updates next: of the
// ready ones whose oldest new submap arrived within `window` seconds of the most stale ready one's, the one
// with the most new submaps (one update brings more scans to the clients; at start-up the robots' first
// scans mostly share one region), the most stale of those on a tie. Null when none is ready. The most
// stale region waits for at most the regions within the window.
const RegionState* most_urgent(std::span<const RegionState> dirty, double window,
                               const std::function<bool(const RegionState&)>& ready);

}  // namespace dnmap::server
