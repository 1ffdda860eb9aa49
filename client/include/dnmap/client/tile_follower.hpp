#pragma once
// Follows the map a server publishes: the shared model, the tile snapshots and the delta stream (all
// regions, or those within an area of interest that can move with the robot). A TileAssembler puts each
// region's versions together in order (a lost delta waits for the region's next snapshot) and each new
// version is installed in a TileSet; a tile naming a model version not received yet waits for it; a
// corrupt tile is rejected and reported, and the previous version of its region stays in use.
#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <thread>

#include "dnmap/client/tile_assembler.hpp"
#include "dnmap/client/tile_set.hpp"
#include "dnmap/transport/messages.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap::client {

struct FollowStats {
  uint64_t tiles_installed = 0, tiles_rejected = 0, tiles_waiting = 0, tiles_outside_area = 0;
  uint64_t tile_bytes = 0, models_received = 0;  // tile_bytes: payloads of the versions installed
  uint64_t bytes_received = 0;                    // every snapshot and delta payload that arrived
  uint64_t snapshots_received = 0, deltas_received = 0, deltas_applied = 0, delta_gaps = 0;
  uint64_t model_version = 0;
  std::string last_error;
};

struct AreaOfInterest {
  double x = 0, y = 0, radius = 0;  // radius <= 0: every region
};

class TileFollower {
 public:
  TileFollower(transport::Participant& participant, const RegionGrid& grid);
  ~TileFollower();
  TileFollower(const TileFollower&) = delete;
  TileFollower& operator=(const TileFollower&) = delete;

  // Regions whose square comes within `radius` of (x, y) are followed; others are ignored (and dropped
  // from the held map when the area moves away). Thread-safe.
  void set_area(const AreaOfInterest& area);

  const TileSet& tiles() const { return tiles_; }
  FollowStats stats() const;
  // Called (from the follower's thread) after each tile is installed or rejected.
  void on_tile(std::function<void(const RegionKey&, uint64_t version, const std::string& error)> callback);
  // Blocks until `predicate(stats())` holds or the timeout passes; returns whether it held.
  bool wait_until(const std::function<bool(const FollowStats&)>& predicate,
                  std::chrono::milliseconds timeout) const;

  // Decodes and installs one tile update as if it had arrived (the thread uses it; tests may too).
  void handle(const msg::TileUpdate& update);  // from the snapshot topic
  void handle_delta(const msg::TileUpdate& update);
  void handle(const msg::GlobalModel& model);

 private:
  void loop();
  bool in_area(const RegionKey& key) const;
  void offer(const msg::TileUpdate& update, bool delta);
  void install(const std::vector<AssembledTile>& tiles, const std::vector<std::string>& errors,
               const AssemblerStats& assembler, const RegionKey& key, uint64_t version);

  RegionGrid grid_;
  TileSet tiles_;
  transport::Reader<msg::GlobalModel> models_;
  transport::Reader<msg::TileUpdate> updates_;
  transport::Reader<msg::TileUpdate> deltas_;
  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  FollowStats stats_;
  AreaOfInterest area_;
  std::mutex assemble_mutex_;  // serialises the assembler (taken before mutex_, never inside it)
  TileAssembler assembler_;
  std::function<void(const RegionKey&, uint64_t, const std::string&)> callback_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace dnmap::client
