#include "dnmap/viewer/region_mesher.hpp"

#include <algorithm>
#include <cstdio>

#include "dnmap/viewer/mesh_codec.hpp"

namespace dnmap::viewer {

using Clock = std::chrono::steady_clock;

RegionMesher::RegionMesher(const client::TileSet& tiles, MesherConfig config, Callback callback)
    : tiles_(tiles), config_(std::move(config)), callback_(std::move(callback)) {
  config_.validate();
  thread_ = std::thread([this] { loop(); });
}

RegionMesher::~RegionMesher() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  changed_.notify_all();
  thread_.join();
}

void RegionMesher::mark(const RegionKey& region) {
  {
    std::lock_guard lock(mutex_);
    queue_.emplace(region, Clock::now());  // a region queued already keeps its first mark time
  }
  changed_.notify_all();
}

void RegionMesher::mark_all() {
  for (const auto& [key, entry] : *tiles_.snapshot()) mark(key);
}

size_t RegionMesher::pending() const {
  std::lock_guard lock(mutex_);
  return queue_.size() + (busy_ ? 1 : 0);
}

bool RegionMesher::wait_idle(std::chrono::milliseconds timeout) const {
  std::unique_lock lock(mutex_);
  return changed_.wait_for(lock, timeout, [&] { return queue_.empty() && !busy_; });
}

RegionMeshResult RegionMesher::mesh_region(const RegionKey& region) const {
  RegionMeshResult r;
  r.region = region;
  const auto t0 = Clock::now();
  const auto snapshot = tiles_.snapshot();
  const auto it = snapshot->find(region);
  if (it == snapshot->end()) {
    r.message = std::make_shared<const std::string>(encode_region_removed(region, 0));
    return r;
  }
  r.tile_version = it->second.tile_version;
  TriangleMesh mesh;
  const Aabb leaves = leaf_bounds(*it->second.field);
  if (!leaves.empty()) {
    // The region's own square (its tile's margin is meshed by the neighbour), the tile's height range.
    const Aabb square = tiles_.grid().bounds(region);
    MesherConfig mc = config_;
    Aabb box;
    box.min = Vec3f(square.min.x(), square.min.y(), leaves.min.z());
    box.max = Vec3f(square.max.x(), square.max.y(), leaves.max.z());
    box.min = box.min.cwiseMax(leaves.min.cwiseMin(box.max));
    box.max = box.max.cwiseMin(leaves.max.cwiseMax(box.min));
    mc.box = box;
    if (!box.empty() && (box.max - box.min).minCoeff() > 0) mesh = extract_mesh(tiles_, mc);
  }
  r.vertices = mesh.vertices.size();
  r.triangles = mesh.triangles.size();
  r.message = std::make_shared<const std::string>(encode_region_mesh(region, r.tile_version, mesh));
  r.mesh_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return r;
}

void RegionMesher::loop() {
  std::unique_lock lock(mutex_);
  while (true) {
    changed_.wait(lock, [&] { return stop_ || !queue_.empty(); });
    if (stop_) return;
    const auto [region, marked] = *queue_.begin();
    queue_.erase(queue_.begin());
    busy_ = true;
    lock.unlock();
    try {
      RegionMeshResult r = mesh_region(region);
      r.installed = marked;
      callback_(r);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "[dnmap-viewer] region (%d, %d) not meshed: %s\n", region.x, region.y, e.what());
    }
    lock.lock();
    busy_ = false;
    changed_.notify_all();
  }
}

}  // namespace dnmap::viewer
