#include "tile_set.hpp"

#include <cmath>
#include <limits>
#include <mutex>
#include <vector>

namespace dnmap::client {

TileSet::TileSet(const RegionGrid& grid) : grid_(grid), tiles_(std::make_shared<const Snapshot>()) {}

bool TileSet::put(const RegionKey& region, TileEntry entry) {
  if (!entry.field) throw Error("TileSet::put: empty tile");
  std::lock_guard lock(write_mutex_);
  auto current = tiles_.load();
  auto it = current->find(region);
  if (it != current->end() && it->second.tile_version >= entry.tile_version &&
      it->second.model_version >= entry.model_version)
    return false;
  auto next = std::make_shared<Snapshot>(*current);
  (*next)[region] = std::move(entry);
  tiles_.store(std::move(next));
  return true;
}

bool TileSet::remove(const RegionKey& region) {
  std::lock_guard lock(write_mutex_);
  auto current = tiles_.load();
  if (!current->count(region)) return false;
  auto next = std::make_shared<Snapshot>(*current);
  next->erase(region);
  tiles_.store(std::move(next));
  return true;
}

// Calls per_region(field-or-null, indices) once per region present in the batch. A batch inside one
// region (the common case for a planner) needs no gathering.
template <typename Fn>
void TileSet::route(std::span<const Vec3f> points, const Snapshot& snap, Fn&& per_region) const {
  if (points.empty()) return;
  const RegionKey first = grid_.key_of(points[0].x(), points[0].y());
  bool single = true;
  for (const auto& p : points)
    if (grid_.key_of(p.x(), p.y()) != first) {
      single = false;
      break;
    }
  if (single) {
    auto it = snap.find(first);
    per_region(it == snap.end() ? nullptr : it->second.field.get(), nullptr, points.size());
    return;
  }
  std::map<RegionKey, std::vector<size_t>> groups;
  for (size_t i = 0; i < points.size(); ++i) groups[grid_.key_of(points[i].x(), points[i].y())].push_back(i);
  for (const auto& [key, idx] : groups) {
    auto it = snap.find(key);
    per_region(it == snap.end() ? nullptr : it->second.field.get(), &idx, idx.size());
  }
}

void TileSet::query(std::span<const Vec3f> points, std::span<float> sdf, std::span<uint8_t> observed) const {
  const auto snap = snapshot();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  route(points, *snap, [&](const SdfField* field, const std::vector<size_t>* idx, size_t n) {
    if (!idx) {
      if (field) return field->query(points, sdf, observed);
      std::fill(sdf.begin(), sdf.end(), nan);
      std::fill(observed.begin(), observed.end(), uint8_t{0});
      return;
    }
    if (!field) {
      for (size_t i : *idx) sdf[i] = nan, observed[i] = 0;
      return;
    }
    std::vector<Vec3f> p(n);
    std::vector<float> d(n);
    std::vector<uint8_t> o(n);
    for (size_t k = 0; k < n; ++k) p[k] = points[(*idx)[k]];
    field->query(p, d, o);
    for (size_t k = 0; k < n; ++k) sdf[(*idx)[k]] = d[k], observed[(*idx)[k]] = o[k];
  });
}

void TileSet::query_gradient(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                             std::span<uint8_t> observed) const {
  const auto snap = snapshot();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  route(points, *snap, [&](const SdfField* field, const std::vector<size_t>* idx, size_t n) {
    if (!idx) {
      if (field) return field->query_gradient(points, sdf, gradient, observed);
      std::fill(sdf.begin(), sdf.end(), nan);
      std::fill(gradient.begin(), gradient.end(), Vec3f::Zero());
      std::fill(observed.begin(), observed.end(), uint8_t{0});
      return;
    }
    if (!field) {
      for (size_t i : *idx) sdf[i] = nan, gradient[i] = Vec3f::Zero(), observed[i] = 0;
      return;
    }
    std::vector<Vec3f> p(n), g(n);
    std::vector<float> d(n);
    std::vector<uint8_t> o(n);
    for (size_t k = 0; k < n; ++k) p[k] = points[(*idx)[k]];
    field->query_gradient(p, d, g, o);
    for (size_t k = 0; k < n; ++k) {
      const size_t i = (*idx)[k];
      sdf[i] = d[k], gradient[i] = g[k], observed[i] = o[k];
    }
  });
}

float TileSet::leaf_size() const {
  const auto snap = snapshot();
  return snap->empty() ? 0.0f : snap->begin()->second.field->leaf_size();
}

void TileSet::for_each_leaf(const std::function<void(const Vec3i&)>& visit) const {
  const auto snap = snapshot();
  for (const auto& [key, entry] : *snap) {
    const float leaf = entry.field->leaf_size();
    entry.field->for_each_leaf([&](const Vec3i& v) {
      const Vec3f centre = (v.cast<float>() + Vec3f::Constant(0.5f)) * leaf;
      if (grid_.key_of(centre.x(), centre.y()) == key) visit(v);
    });
  }
}

}  // namespace dnmap::client
