#include "dnmap/client/tile_follower.hpp"

#include <cmath>


namespace dnmap::client {

using namespace std::chrono_literals;

TileFollower::TileFollower(transport::Participant& participant, const RegionGrid& grid)
    : grid_(grid),
      tiles_(grid),
      models_(participant.create_reader<msg::GlobalModel>(transport::kModelTopic, transport::map_qos())),
      updates_(participant.create_reader<msg::TileUpdate>(transport::kTileTopic, transport::map_qos())),
      deltas_(participant.create_reader<msg::TileUpdate>(transport::kTileDeltaTopic, transport::delta_qos())) {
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
  std::lock_guard assemble(assemble_mutex_);
  std::lock_guard lock(mutex_);
  area_ = area;
  for (const auto& [key, entry] : *tiles_.snapshot())
    if (!in_area(key)) {
      tiles_.remove(key);
      assembler_.remove(key);  // a region followed again starts from its snapshot
    }
}

void TileFollower::handle(const msg::GlobalModel& model) {
  std::vector<AssembledTile> ready;
  std::vector<std::string> errors;
  {
    std::lock_guard assemble(assemble_mutex_);
    bool decoded = false;
    try {
      const SharedModel shared = SharedModel::decode(model.payload);
      decoded = true;
      ready = assembler_.add_model(model.version, shared, errors);
    } catch (const std::exception& e) {
      errors.push_back("model v" + std::to_string(model.version) + " rejected: " + e.what());
    }
    {
      std::lock_guard lock(mutex_);
      ++stats_.models_received;
      if (decoded) stats_.model_version = model.version;  // the latest to arrive, not the largest
    }
    install(ready, errors, assembler_.stats(), {}, 0);
  }
}

void TileFollower::handle(const msg::TileUpdate& update) {
  offer(update, false);
}

void TileFollower::handle_delta(const msg::TileUpdate& update) {
  offer(update, true);
}

void TileFollower::offer(const msg::TileUpdate& update, bool delta) {
  const RegionKey key{update.region_x, update.region_y};
  std::vector<AssembledTile> ready;
  std::vector<std::string> errors;
  {
    std::lock_guard assemble(assemble_mutex_);
    {
      std::lock_guard lock(mutex_);
      stats_.bytes_received += update.payload.size();
      ++(delta ? stats_.deltas_received : stats_.snapshots_received);
      if (!in_area(key)) {
        ++stats_.tiles_outside_area;
        return;
      }
    }
    try {
      if (update.op == msg::TileOp::remove) {
        if (delta) throw Error("a removal on the delta stream");
        if (assembler_.remove(update)) tiles_.remove(key);
      } else if (update.op == msg::TileOp::update) {
        ready = assembler_.offer(update, delta);
      } else {
        throw Error("unknown op " + std::to_string(static_cast<uint32_t>(update.op)));
      }
    } catch (const std::exception& e) {
      errors.push_back("tile (" + std::to_string(key.x) + "," + std::to_string(key.y) + ") v" +
                       std::to_string(update.tile_version) + (delta ? " delta" : "") + " rejected: " + e.what());
    }
    install(ready, errors, assembler_.stats(), key, update.tile_version);
  }
}

// Called with assemble_mutex_ held, so versions reach the tile set in the order they were assembled.
void TileFollower::install(const std::vector<AssembledTile>& ready, const std::vector<std::string>& errors,
                           const AssemblerStats& a, const RegionKey& key, uint64_t version) {
  std::vector<std::pair<RegionKey, uint64_t>> installed;
  for (const auto& t : ready)
    if (tiles_.put(t.region, {t.map, t.tile_version, t.model_version, t.bytes}))
      installed.push_back({t.region, t.tile_version});
  std::function<void(const RegionKey&, uint64_t, const std::string&)> callback;
  {
    std::lock_guard lock(mutex_);
    for (const auto& e : errors) {
      ++stats_.tiles_rejected;
      stats_.last_error = e;
    }
    for (const auto& t : ready) stats_.tile_bytes += t.bytes;
    stats_.tiles_installed += installed.size();
    stats_.tiles_waiting = a.waiting;
    stats_.deltas_applied = a.deltas_applied;
    stats_.delta_gaps = a.gaps;
    callback = callback_;
  }
  changed_.notify_all();
  if (!callback) return;
  for (const auto& [region, v] : installed) callback(region, v, "");
  for (const auto& e : errors) callback(key, version, e);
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
    while (auto u = deltas_.take()) {
      handle_delta(*u);
      any = true;
    }
    if (!any) updates_.wait_for_data(10ms);
  }
}

}  // namespace dnmap::client
