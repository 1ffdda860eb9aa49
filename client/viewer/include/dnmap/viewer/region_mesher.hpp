#pragma once
// Meshes the regions whose tile changed, one at a time on its own thread (never on the DDS thread that
// installs tiles): the TileSet is meshed inside the region's square (blended across its borders, as a
// query sees it), between the lowest and highest leaf of the region's tile, at a grid spacing fit for a
// browser. A region marked again while it is queued is meshed once, at its newest version.
#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "dnmap/client/tile_set.hpp"
#include "dnmap/mesher.hpp"

namespace dnmap::viewer {

struct RegionMeshResult {
  RegionKey region;
  uint64_t tile_version = 0;
  std::shared_ptr<const std::string> message;  // encoded (mesh_codec.hpp): a mesh or a removal
  size_t vertices = 0, triangles = 0;
  std::chrono::steady_clock::time_point installed;  // when the tile was marked
  double mesh_seconds = 0;
};

class RegionMesher {
 public:
  using Callback = std::function<void(const RegionMeshResult&)>;
  // `config.box` is replaced per region; the callback runs on the mesher's thread.
  RegionMesher(const client::TileSet& tiles, MesherConfig config, Callback callback);
  ~RegionMesher();
  RegionMesher(const RegionMesher&) = delete;
  RegionMesher& operator=(const RegionMesher&) = delete;

  // Queues the region (thread-safe, O(log n), never blocks on meshing).
  void mark(const RegionKey& region);
  // Queues every region the tile set holds.
  void mark_all();
  size_t pending() const;
  // Blocks until nothing is queued or being meshed, or the timeout passes; returns whether it drained.
  bool wait_idle(std::chrono::milliseconds timeout) const;

  // Meshes one region now on the caller's thread (the thread uses it; tests may too).
  RegionMeshResult mesh_region(const RegionKey& region) const;

 private:
  void loop();

  const client::TileSet& tiles_;
  MesherConfig config_;
  Callback callback_;
  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  std::map<RegionKey, std::chrono::steady_clock::time_point> queue_;
  bool busy_ = false, stop_ = false;
  std::thread thread_;
};

}  // namespace dnmap::viewer
