#include "tile_assembler.hpp"

#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"

namespace dnmap::client {
namespace {

constexpr size_t kModelsKept = 8;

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

// The base version a delta names; throws for a delta that cannot be one.
uint64_t delta_base(const msg::TileUpdate& u) {
  const DecodedTile tile = open_envelope(u);
  if (tile.header.body_format != kBodyMapDelta)
    throw Error("body format " + std::to_string(tile.header.body_format) + " on the delta stream");
  const uint64_t base = map_delta_base(tile.body);
  if (base == 0 || base >= u.tile_version)
    throw Error("delta base v" + std::to_string(base) + " is not older than the tile");
  return base;
}

}  // namespace

const SharedModel* TileAssembler::model(uint64_t version) const {
  auto it = models_.find(version);
  return it == models_.end() ? nullptr : &it->second;
}

std::optional<AssembledTile> TileAssembler::current(const RegionKey& region) const {
  auto it = regions_.find(region);
  if (it == regions_.end()) return std::nullopt;
  return it->second.held;
}

void TileAssembler::remove(const RegionKey& region) {
  regions_.erase(region);
  count_waiting();
}

void TileAssembler::count_waiting() {
  uint64_t n = 0;
  for (const auto& [key, r] : regions_) n += r.deltas.size() + (r.snapshot ? 1 : 0);
  stats_.waiting = n;
}

std::vector<AssembledTile> TileAssembler::offer(const msg::TileUpdate& update, bool delta) {
  std::vector<AssembledTile> out;
  if (update.op != msg::TileOp::update) throw Error(name(update) + ": not a map update");
  const uint64_t base = delta ? delta_base(update) : 0;  // checks the envelope of a delta up front
  Region& region = regions_[RegionKey{update.region_x, update.region_y}];
  const auto& held = region.held;
  if (held && (update.tile_version <= held->tile_version && update.model_version <= held->model_version)) {
    ++stats_.stale;
    return out;
  }
  if (!delta) {
    if (!model(update.model_version)) {
      if (region.snapshot) ++stats_.dropped;
      region.snapshot = update;  // the newest snapshot replaces an older waiting one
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
    region.deltas[update.tile_version] = update;
    while (region.deltas.size() > max_waiting_) {
      region.deltas.erase(region.deltas.begin());
      ++stats_.dropped;
    }
  }
  count_waiting();
  return out;
}

std::vector<AssembledTile> TileAssembler::add_model(uint64_t version, const SharedModel& shared,
                                                    std::vector<std::string>& errors) {
  models_[version] = shared;
  while (models_.size() > kModelsKept) models_.erase(models_.begin());
  std::vector<AssembledTile> out;
  for (auto& [key, region] : regions_) {
    if (region.snapshot && model(region.snapshot->model_version)) {
      const msg::TileUpdate u = std::move(*region.snapshot);
      region.snapshot.reset();
      try {
        if (!region.held || u.tile_version > region.held->tile_version ||
            u.model_version > region.held->model_version)
          apply_snapshot(region, u, out);
      } catch (const std::exception& e) {
        errors.push_back(name(u) + " rejected: " + e.what());
      }
    }
    drain(region, out);
  }
  count_waiting();
  return out;
}

void TileAssembler::apply_snapshot(Region& region, const msg::TileUpdate& u, std::vector<AssembledTile>& out) {
  const DecodedTile tile = open_envelope(u);
  std::shared_ptr<const BakedMap> map;
  if (tile.header.body_format == kBodyDnmMap) {
    map = std::make_shared<const BakedMap>(decode_map(tile.body));
  } else if (tile.header.body_format == kBodyMapDelta) {
    if (map_delta_base(tile.body) != 0) throw Error("a delta on the snapshot topic");
    map = std::make_shared<const BakedMap>(apply_map_delta(nullptr, tile.body, *model(u.model_version)));
  } else {
    throw Error("unknown body format " + std::to_string(tile.header.body_format));
  }
  region.held = AssembledTile{{u.region_x, u.region_y}, map, u.tile_version, u.model_version, u.payload.size(), false};
  ++stats_.snapshots_applied;
  out.push_back(*region.held);
}

void TileAssembler::apply_delta(Region& region, const msg::TileUpdate& u, std::vector<AssembledTile>& out) {
  const DecodedTile tile = open_envelope(u);
  auto map = std::make_shared<const BakedMap>(
      apply_map_delta(region.held->map.get(), tile.body, *model(u.model_version)));
  region.held = AssembledTile{{u.region_x, u.region_y}, map, u.tile_version, u.model_version, u.payload.size(), true};
  ++stats_.deltas_applied;
  out.push_back(*region.held);
}

// Applies the waiting deltas that continue the held version, and forgets those it superseded.
void TileAssembler::drain(Region& region, std::vector<AssembledTile>& out) {
  if (!region.held) return;
  for (;;) {
    while (!region.deltas.empty() && region.deltas.begin()->first <= region.held->tile_version) {
      region.deltas.erase(region.deltas.begin());
      ++stats_.dropped;
    }
    if (region.deltas.empty()) return;
    const msg::TileUpdate& next = region.deltas.begin()->second;
    if (next.model_version != region.held->model_version || !model(next.model_version) ||
        delta_base(next) != region.held->tile_version)
      return;  // still a gap: the next snapshot repairs it
    const msg::TileUpdate u = std::move(region.deltas.begin()->second);
    region.deltas.erase(region.deltas.begin());
    try {
      apply_delta(region, u, out);
    } catch (const std::exception&) {
      ++stats_.dropped;  // a corrupt waiting delta: the region waits for its next snapshot
      return;
    }
  }
}

}  // namespace dnmap::client
