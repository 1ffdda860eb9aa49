#include "tile_follower.hpp"

#include <cmath>

#include "dnmap/baked_map.hpp"
#include "dnmap/tile_codec.hpp"

namespace dnmap::client {

using namespace std::chrono_literals;

TileFollower::TileFollower(transport::Participant& participant, const RegionGrid& grid)
    : grid_(grid),
      tiles_(grid),
      models_(participant.create_reader<msg::GlobalModel>(transport::kModelTopic, transport::map_qos())),
      updates_(participant.create_reader<msg::TileUpdate>(transport::kTileTopic, transport::map_qos())) {
  thread_ = std::thread([this] { loop(); });
}

TileFollower::~TileFollower() {
  stop_ = true;
  thread_.join();
}

void TileFollower::on_tile(std::function<void(const RegionKey&, uint64_t, const std::string&)> callback) {
  std::lock_guard lock(mutex_);
  callback_ = std::move(callback);
}

FollowStats TileFollower::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

bool TileFollower::wait_until(const std::function<bool(const FollowStats&)>& predicate,
                              std::chrono::milliseconds timeout) const {
  std::unique_lock lock(mutex_);
  return changed_.wait_for(lock, timeout, [&] { return predicate(stats_); });
}

bool TileFollower::in_area(const RegionKey& key) const {
  if (area_.radius <= 0) return true;
  const Aabb b = grid_.bounds(key);
  const double dx = std::max({double(b.min.x()) - area_.x, 0.0, area_.x - double(b.max.x())});
  const double dy = std::max({double(b.min.y()) - area_.y, 0.0, area_.y - double(b.max.y())});
  return dx * dx + dy * dy <= area_.radius * area_.radius;
}

void TileFollower::set_area(const AreaOfInterest& area) {
  std::lock_guard lock(mutex_);
  area_ = area;
  for (const auto& [key, entry] : *tiles_.snapshot())
    if (!in_area(key)) tiles_.remove(key);
}

void TileFollower::handle(const msg::GlobalModel& model) {
  std::vector<msg::TileUpdate> ready;
  {
    std::lock_guard lock(mutex_);
    ++stats_.models_received;
    stats_.model_version = std::max(stats_.model_version, model.version);
    for (auto it = waiting_.begin(); it != waiting_.end();) {
      if (it->second.model_version <= stats_.model_version) {
        ready.push_back(std::move(it->second));
        it = waiting_.erase(it);
      } else {
        ++it;
      }
    }
    stats_.tiles_waiting = waiting_.size();
  }
  changed_.notify_all();
  for (const auto& u : ready) install(u);
}

void TileFollower::handle(const msg::TileUpdate& update) {
  const RegionKey key{update.region_x, update.region_y};
  {
    std::lock_guard lock(mutex_);
    if (!in_area(key)) {
      ++stats_.tiles_outside_area;
      return;
    }
    if (update.op == msg::TileOp::update && update.model_version > stats_.model_version) {
      waiting_[key] = update;  // a newer update of the region replaces an older waiting one
      stats_.tiles_waiting = waiting_.size();
      return;
    }
  }
  install(update);
}

void TileFollower::install(const msg::TileUpdate& update) {
  const RegionKey key{update.region_x, update.region_y};
  std::string error;
  bool installed = false;
  if (update.op == msg::TileOp::remove) {
    tiles_.remove(key);
  } else {
    try {
      const DecodedTile tile = decode_tile(update.payload);
      const TileHeader& h = tile.header;
      if (h.region_x != update.region_x || h.region_y != update.region_y ||
          h.tile_version != update.tile_version || h.model_version != update.model_version)
        throw Error("tile header (" + std::to_string(h.region_x) + "," + std::to_string(h.region_y) + ") v" +
                    std::to_string(h.tile_version) + " does not match its update");
      auto map = std::make_shared<BakedMap>(decode_map(tile.body));
      installed = tiles_.put(key, {map, update.tile_version, update.model_version, update.payload.size()});
    } catch (const std::exception& e) {
      error = "tile (" + std::to_string(key.x) + "," + std::to_string(key.y) + ") v" +
              std::to_string(update.tile_version) + " rejected: " + e.what();
    }
  }
  std::function<void(const RegionKey&, uint64_t, const std::string&)> callback;
  {
    std::lock_guard lock(mutex_);
    if (!error.empty()) {
      ++stats_.tiles_rejected;
      stats_.last_error = error;
    } else if (installed) {
      ++stats_.tiles_installed;
      stats_.tile_bytes += update.payload.size();
    }
    callback = callback_;
  }
  changed_.notify_all();
  if (callback) callback(key, update.tile_version, error);
}

void TileFollower::loop() {
  while (!stop_) {
    bool any = false;
    while (auto m = models_.take()) {
      handle(*m);
      any = true;
    }
    while (auto u = updates_.take()) {
      handle(*u);
      any = true;
    }
    if (!any) updates_.wait_for_data(20ms);
  }
}

}  // namespace dnmap::client
