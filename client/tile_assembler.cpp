#include "dnmap/client/tile_assembler.hpp"

#include <algorithm>
#include <set>

#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_map.hpp"

namespace dnmap::client {
namespace {

std::string name(const msg::TileUpdate& u) {
  return "tile (" + std::to_string(u.region_x) + "," + std::to_string(u.region_y) + ") v" +
         std::to_string(u.tile_version);
}

DecodedTile open_envelope(const msg::TileUpdate& u) {
  DecodedTile tile = decode_tile(u.payload);
  const TileHeader& h = tile.header;
  if (h.region_x != u.region_x || h.region_y != u.region_y || h.tile_version != u.tile_version ||
      h.model_version != u.model_version)
    throw Error("tile header (" + std::to_string(h.region_x) + "," + std::to_string(h.region_y) + ") v" +
                std::to_string(h.tile_version) + " does not match its update");
  return tile;
}

// The base version a delta names; throws for a delta that cannot be one. A delta steps exactly one
// version (docs/protocol.md, "Versions and removals").
uint64_t delta_base(const msg::TileUpdate& u) {
  const DecodedTile tile = open_envelope(u);
  if (tile.header.body_format != kBodyMapDelta)
    throw Error("body format " + std::to_string(tile.header.body_format) + " on the delta stream");
  const uint64_t base = tile_base_version(tile);
  if (base == 0 || base >= u.tile_version)
    throw Error("delta base v" + std::to_string(base) + " is not older than the tile");
  if (u.tile_version - base != 1)
    throw Error("a delta from v" + std::to_string(base) + " to v" + std::to_string(u.tile_version) +
                " does not step one version");
  return base;
}

}  // namespace

const SharedModel* TileAssembler::model(uint64_t version) const {
  auto it = models_.find(version);
  return it == models_.end() ? nullptr : &it->second.shared;
}

std::optional<AssembledTile> TileAssembler::current(const RegionKey& region) const {
  auto it = regions_.find(region);
  if (it == regions_.end()) return std::nullopt;
  return it->second.held;
}

TileAssembler::Region& TileAssembler::region_for(const RegionKey& key) {
  auto it = regions_.find(key);
  if (it != regions_.end()) return it->second;
  if (regions_.size() >= limits_.max_regions)
    throw Error("region (" + std::to_string(key.x) + "," + std::to_string(key.y) + ") refused: " +
                std::to_string(regions_.size()) + " regions are held or waiting, the limit");
  return regions_[key];
}

void TileAssembler::prune(const RegionKey& key) {
  auto it = regions_.find(key);
  if (it != regions_.end() && !it->second.held && !it->second.snapshot && it->second.deltas.empty())
    regions_.erase(it);
}

void TileAssembler::forget_snapshot(Region& region) {
  if (!region.snapshot) return;
  waiting_order_.erase(region.snapshot->arrival);
  waiting_bytes_ -= region.snapshot->update.payload.size();
  region.snapshot.reset();
}

void TileAssembler::forget_delta(Region& region, std::map<uint64_t, Waiting>::iterator it) {
  waiting_order_.erase(it->second.arrival);
  waiting_bytes_ -= it->second.update.payload.size();
  region.deltas.erase(it);
}

void TileAssembler::forget_region(std::map<RegionKey, Region>::iterator it) {
  forget_snapshot(it->second);
  while (!it->second.deltas.empty()) forget_delta(it->second, it->second.deltas.begin());
  regions_.erase(it);
}

void TileAssembler::remove(const RegionKey& region) {
  if (auto it = regions_.find(region); it != regions_.end()) forget_region(it);
  count_waiting();
}

bool TileAssembler::remove(const msg::TileUpdate& removal) {
  if (removal.op != msg::TileOp::remove) throw Error(name(removal) + ": not a removal");
  if (removal.tile_version == 0) throw Error(name(removal) + ": a removal must name the version it removes");
  if (!removal.payload.empty()) throw Error(name(removal) + ": a removal carries no payload");
  auto it = regions_.find(RegionKey{removal.region_x, removal.region_y});
  if (it == regions_.end()) return false;
  if (it->second.held && removal.tile_version < it->second.held->tile_version) {
    ++stats_.stale;
    return false;
  }
  forget_region(it);
  ++stats_.removals_applied;
  count_waiting();
  return true;
}

void TileAssembler::count_waiting() {
  stats_.waiting = waiting_order_.size();
  stats_.waiting_bytes = waiting_bytes_;
}

void TileAssembler::wait_snapshot(const RegionKey& key, Region& region, const msg::TileUpdate& update) {
  if (region.snapshot) {
    forget_snapshot(region);
    ++stats_.dropped;  // the newest snapshot replaces an older waiting one
  }
  region.snapshot = Waiting{update, ++arrivals_};
  waiting_order_[arrivals_] = {key, true, update.tile_version};
  waiting_bytes_ += update.payload.size();
}

void TileAssembler::wait_delta(const RegionKey& key, Region& region, const msg::TileUpdate& update) {
  if (auto it = region.deltas.find(update.tile_version); it != region.deltas.end()) {
    forget_delta(region, it);
    ++stats_.dropped;
  }
  region.deltas[update.tile_version] = Waiting{update, ++arrivals_};
  waiting_order_[arrivals_] = {key, false, update.tile_version};
  waiting_bytes_ += update.payload.size();
  while (region.deltas.size() > limits_.max_waiting_per_region) {
    auto oldest = std::min_element(region.deltas.begin(), region.deltas.end(),
                                   [](const auto& a, const auto& b) { return a.second.arrival < b.second.arrival; });
    forget_delta(region, oldest);
    ++stats_.dropped;
  }
}

// The bounds over all regions: the oldest waiting updates go first.
void TileAssembler::enforce_bounds() {
  while (!waiting_order_.empty() &&
         (waiting_order_.size() > limits_.max_waiting || waiting_bytes_ > limits_.max_waiting_bytes)) {
    const WaitingRef ref = waiting_order_.begin()->second;
    auto it = regions_.find(ref.region);
    if (it == regions_.end()) {  // cannot happen: every entry belongs to a region
      waiting_order_.erase(waiting_order_.begin());
      continue;
    }
    if (ref.snapshot)
      forget_snapshot(it->second);
    else
      forget_delta(it->second, it->second.deltas.find(ref.version));
    ++stats_.dropped;
    prune(ref.region);
  }
}

std::vector<AssembledTile> TileAssembler::offer(const msg::TileUpdate& update, bool delta) {
  std::vector<AssembledTile> out;
  if (update.op != msg::TileOp::update) throw Error(name(update) + ": not a map update");
  if (update.tile_version == 0) throw Error(name(update) + ": version 0 is not a tile version");
  // The envelope is checked up front, so nothing corrupt waits.
  const uint64_t base = delta ? delta_base(update) : (open_envelope(update), 0);
  const RegionKey key{update.region_x, update.region_y};
  if (auto it = regions_.find(key);
      it != regions_.end() && it->second.held && tile_version_is_stale(it->second.held->tile_version, update.tile_version)) {
    ++stats_.stale;
    return out;
  }
  Region& region = region_for(key);
  try {
    const auto& held = region.held;
    if (!delta) {
      if (!model(update.model_version)) {
        wait_snapshot(key, region, update);
      } else {
        apply_snapshot(region, update, out);
        drain(region, out);
      }
    } else if (held && base == held->tile_version && update.model_version == held->model_version &&
               model(update.model_version)) {
      apply_delta(region, update, out);
      drain(region, out);
    } else {
      if (held && base > held->tile_version) ++stats_.gaps;
      wait_delta(key, region, update);
    }
  } catch (...) {
    prune(key);
    count_waiting();
    throw;
  }
  enforce_bounds();
  prune(key);
  count_waiting();
  return out;
}

std::vector<AssembledTile> TileAssembler::add_model(uint64_t version, const SharedModel& shared,
                                                    std::vector<std::string>& errors) {
  models_[version] = Model{shared, ++arrivals_};
  // Bounded: the oldest arrival goes first, but never a version a held tile names while another can go
  // (a burst of model versions from elsewhere cannot strand the tiles on the current one).
  while (models_.size() > limits_.max_models) {
    std::set<uint64_t> named;
    for (const auto& [key, region] : regions_)
      if (region.held) named.insert(region.held->model_version);
    auto victim = models_.end();
    for (bool spare_named : {true, false}) {
      for (auto it = models_.begin(); it != models_.end(); ++it)
        if (it->first != version && (!spare_named || !named.count(it->first)) &&
            (victim == models_.end() || it->second.arrival < victim->second.arrival))
          victim = it;
      if (victim != models_.end()) break;
    }
    if (victim == models_.end()) break;  // max_models 0: only the new one is left
    models_.erase(victim);
  }
  std::vector<AssembledTile> out;
  for (auto it = regions_.begin(); it != regions_.end();) {
    Region& region = it->second;
    if (region.snapshot && model(region.snapshot->update.model_version)) {
      const msg::TileUpdate u = std::move(region.snapshot->update);
      region.snapshot->update.payload.clear();
      waiting_order_.erase(region.snapshot->arrival);
      waiting_bytes_ -= u.payload.size();
      region.snapshot.reset();
      try {
        if (!region.held || !tile_version_is_stale(region.held->tile_version, u.tile_version))
          apply_snapshot(region, u, out);
        else
          ++stats_.stale;
      } catch (const std::exception& e) {
        errors.push_back(name(u) + " rejected: " + e.what());
      }
    }
    drain(region, out);
    const RegionKey key = it->first;
    ++it;
    prune(key);
  }
  count_waiting();
  return out;
}

void TileAssembler::apply_snapshot(Region& region, const msg::TileUpdate& u, std::vector<AssembledTile>& out) {
  const DecodedTile tile = open_envelope(u);
  if (tile_base_version(tile) != 0) throw Error("a delta on the snapshot topic");
  auto map = std::make_shared<const BakedMap>(open_tile(tile, nullptr, *model(u.model_version), kTileMapLimits));
  if (region.held && u.tile_version < region.held->tile_version) ++stats_.resets;
  region.held = AssembledTile{{u.region_x, u.region_y}, map, u.tile_version, u.model_version, u.payload.size(), false};
  ++stats_.snapshots_applied;
  out.push_back(*region.held);
}

void TileAssembler::apply_delta(Region& region, const msg::TileUpdate& u, std::vector<AssembledTile>& out) {
  const DecodedTile tile = open_envelope(u);
  auto map = std::make_shared<const BakedMap>(
      open_tile(tile, region.held->map.get(), *model(u.model_version), kTileMapLimits));
  region.held = AssembledTile{{u.region_x, u.region_y}, map, u.tile_version, u.model_version, u.payload.size(), true};
  ++stats_.deltas_applied;
  out.push_back(*region.held);
}

// Applies the waiting deltas that continue the held version, and forgets those it made stale. Deltas far
// from the held version (below the stale window, or beyond its successor) keep waiting, within the
// bounds: after a reset they may continue the next snapshot.
void TileAssembler::drain(Region& region, std::vector<AssembledTile>& out) {
  if (!region.held) return;
  for (auto it = region.deltas.begin(); it != region.deltas.end();) {
    auto next = std::next(it);
    if (tile_version_is_stale(region.held->tile_version, it->first)) {
      forget_delta(region, it);
      ++stats_.dropped;
    }
    it = next;
  }
  for (;;) {
    const uint64_t held = region.held->tile_version;
    if (held == UINT64_MAX) return;
    auto it = region.deltas.find(held + 1);  // a delta steps one version: its base is `held`
    if (it == region.deltas.end()) return;
    const msg::TileUpdate& next = it->second.update;
    if (next.model_version != region.held->model_version || !model(next.model_version)) return;
    const msg::TileUpdate u = std::move(it->second.update);
    waiting_order_.erase(it->second.arrival);
    waiting_bytes_ -= u.payload.size();
    region.deltas.erase(it);
    try {
      apply_delta(region, u, out);
    } catch (const std::exception&) {
      ++stats_.dropped;  // a corrupt waiting delta: the region waits for its next snapshot
      return;
    }
  }
}

}  // namespace dnmap::client
