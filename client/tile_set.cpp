#include "dnmap/client/tile_set.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>
#include <string>
#include <vector>

#include "dnmap/tile_codec.hpp"

namespace dnmap::client {

TileSet::TileSet(const RegionGrid& grid, double blend_half_width)
    : grid_(grid),
      blend_(blend_half_width < 0.0 ? grid.margin() / 2.0 : blend_half_width),
      tiles_(std::make_shared<const Snapshot>()) {
  if (!std::isfinite(blend_) || blend_ > grid.margin())
    throw Error("TileSet: blend half-width " + std::to_string(blend_) +
                " m must be within the regions' margin (" + std::to_string(grid.margin()) +
                " m): a tile is only trained that far beyond its region");
}

bool TileSet::put(const RegionKey& region, TileEntry entry) {
  if (!entry.field) throw Error("TileSet::put: empty tile");
  std::lock_guard lock(write_mutex_);
  auto current = tiles_.load();
  auto it = current->find(region);
  if (it != current->end() && tile_version_is_stale(it->second.tile_version, entry.tile_version)) return false;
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

struct TileSet::AxisSplit {
  int n = 1;
  int32_t index[2] = {0, 0};
  float weight[2] = {1.0f, 0.0f};
  float slope[2] = {0.0f, 0.0f};  // d(weight)/d(coordinate)
};

// Smoothstep s(t) = 3t^2 - 2t^3 has s(t) + s(1 - t) = 1, so the two regions' weights sum to one, and
// s'(0) = s'(1) = 0, so the blend is C1 where the band begins and ends.
TileSet::AxisSplit TileSet::split(double c) const {
  AxisSplit a;
  if (!std::isfinite(c)) {  // NaN or infinite: a region no tile is ever stored for
    a.index[0] = std::numeric_limits<int32_t>::min();
    return a;
  }
  const double size = grid_.size();
  // Clamped so that the cast and a neighbour's index stay within int32 for absurd coordinates.
  const double cell = std::clamp(std::floor(c / size), -2147483647.0, 2147483646.0);
  a.index[0] = static_cast<int32_t>(cell);
  if (blend_ <= 0.0) return a;
  const double u = c - cell * size;  // position inside the region, [0, size)
  const bool low = u < blend_;
  if (!low && u <= size - blend_) return a;
  const double t = ((low ? u : size - u) + blend_) / (2.0 * blend_);  // own share, in (0.5, 1]
  const double w = t * t * (3.0 - 2.0 * t);
  const double dw = 6.0 * t * (1.0 - t) / (2.0 * blend_) * (low ? 1.0 : -1.0);
  a.n = 2;
  a.index[1] = a.index[0] + (low ? -1 : 1);
  a.weight[0] = static_cast<float>(w);
  a.weight[1] = static_cast<float>(1.0 - w);
  a.slope[0] = static_cast<float>(dw);
  a.slope[1] = static_cast<float>(-dw);
  return a;
}

namespace {
template <bool kGradient>
void ask(const SdfField& field, std::span<const Vec3f> p, std::span<float> d, std::span<Vec3f> g,
         std::span<uint8_t> o) {
  if constexpr (kGradient)
    field.query_gradient(p, d, g, o);
  else
    field.query(p, d, o);
}

// A point in a region without a tile.
template <bool kGradient>
void answer_missing(size_t i, std::span<float> sdf, std::span<Vec3f> gradient, std::span<uint8_t> observed) {
  sdf[i] = std::numeric_limits<float>::quiet_NaN();
  observed[i] = 0;
  if constexpr (kGradient) gradient[i] = Vec3f::Zero();
}
}  // namespace

struct TileSet::RegionGroup {
  const SdfField* field = nullptr;  // null: no tile for the region
  std::vector<uint32_t> index;
  std::vector<float> weight, slope_x, slope_y;
  std::vector<uint8_t> own;  // the point lies in this region
};

template <bool kGradient>
void TileSet::answer(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                     std::span<uint8_t> observed) const {
  const size_t n = points.size();
  if (sdf.size() < n || observed.size() < n || (kGradient && gradient.size() < n))
    throw Error("TileSet query: output spans are shorter than the points");
  if (n == 0) return;
  const auto snap = snapshot();
  if (answer_in_one_region<kGradient>(*snap, points, sdf, gradient, observed)) return;
  RegionGroups groups = group_by_region(*snap, points);
  blend<kGradient>(groups, points, sdf, gradient, observed);
}

// The common case for a planner: every point well inside one region. No gathering, no blending.
template <bool kGradient>
bool TileSet::answer_in_one_region(const Snapshot& snap, std::span<const Vec3f> points, std::span<float> sdf,
                                   std::span<Vec3f> gradient, std::span<uint8_t> observed) const {
  const RegionKey first{split(points[0].x()).index[0], split(points[0].y()).index[0]};
  for (const auto& p : points) {
    const AxisSplit ax = split(p.x()), ay = split(p.y());
    if (ax.n != 1 || ay.n != 1 || ax.index[0] != first.x || ay.index[0] != first.y) return false;
  }
  auto it = snap.find(first);
  if (it != snap.end()) {
    ask<kGradient>(*it->second.field, points, sdf, gradient, observed);
  } else {
    for (size_t i = 0; i < points.size(); ++i) answer_missing<kGradient>(i, sdf, gradient, observed);
  }
  return true;
}

// One group of points per region that any point draws on, with that region's weight for each point.
TileSet::RegionGroups TileSet::group_by_region(const Snapshot& snap, std::span<const Vec3f> points) const {
  const size_t n = points.size();
  // A batch touches few regions: a flat list with the last hit cached beats a tree per point.
  RegionGroups groups;
  size_t last = 0;
  auto group_of = [&](const RegionKey& key) -> RegionGroup& {
    if (last < groups.size() && groups[last].first == key) return groups[last].second;
    for (last = 0; last < groups.size(); ++last)
      if (groups[last].first == key) return groups[last].second;
    auto tile = snap.find(key);
    groups.emplace_back(key, RegionGroup{});
    RegionGroup& g = groups.back().second;
    g.field = tile == snap.end() ? nullptr : tile->second.field.get();
    g.index.reserve(n);
    return g;
  };
  for (size_t i = 0; i < n; ++i) {
    const AxisSplit ax = split(points[i].x()), ay = split(points[i].y());
    for (int a = 0; a < ax.n; ++a)
      for (int b = 0; b < ay.n; ++b) {
        RegionGroup& g = group_of(RegionKey{ax.index[a], ay.index[b]});
        if (!g.field) {
          if (a == 0 && b == 0) g.own.push_back(1), g.index.push_back(static_cast<uint32_t>(i));
          continue;  // only the own region's absence matters (for the fallback in blend)
        }
        g.index.push_back(static_cast<uint32_t>(i));
        g.weight.push_back(ax.weight[a] * ay.weight[b]);
        g.slope_x.push_back(ax.slope[a] * ay.weight[b]);
        g.slope_y.push_back(ax.weight[a] * ay.slope[b]);
        g.own.push_back(a == 0 && b == 0 ? 1 : 0);
      }
  }
  return groups;
}

// Sums over the tiles that observe a point: W = sum w_k, A = sum w_k f_k, dW and dA their gradients.
template <bool kGradient>
void TileSet::blend(const RegionGroups& groups, std::span<const Vec3f> points, std::span<float> sdf,
                    std::span<Vec3f> gradient, std::span<uint8_t> observed) {
  const size_t n = points.size();
  std::vector<float> sum_w(n, 0.0f), sum_f(n, 0.0f);
  std::vector<Vec3f> sum_dw, sum_df;
  if constexpr (kGradient) sum_dw.assign(n, Vec3f::Zero()), sum_df.assign(n, Vec3f::Zero());
  std::vector<Vec3f> p, g;
  std::vector<float> d;
  std::vector<uint8_t> o;
  for (const auto& [key, group] : groups) {
    if (!group.field) {
      for (size_t k = 0; k < group.index.size(); ++k)
        answer_missing<kGradient>(group.index[k], sdf, gradient, observed);
      continue;
    }
    const size_t m = group.index.size();
    p.resize(m), d.resize(m), o.resize(m);
    if constexpr (kGradient) g.resize(m);
    for (size_t k = 0; k < m; ++k) p[k] = points[group.index[k]];
    ask<kGradient>(*group.field, p, d, g, o);
    for (size_t k = 0; k < m; ++k) {
      const size_t i = group.index[k];
      if (group.own[k]) {  // the fallback answer when no tile observes the point
        sdf[i] = d[k];
        observed[i] = 0;
        if constexpr (kGradient) gradient[i] = g[k];
      }
      if (!o[k]) continue;
      const float w = group.weight[k];
      sum_w[i] += w;
      sum_f[i] += w * d[k];
      if constexpr (kGradient) {
        const Vec3f dw(group.slope_x[k], group.slope_y[k], 0.0f);
        sum_dw[i] += dw;
        sum_df[i] += w * g[k] + d[k] * dw;
      }
    }
  }
  for (size_t i = 0; i < n; ++i) {
    if (!(sum_w[i] > 0.0f)) continue;
    const float f = sum_f[i] / sum_w[i];
    sdf[i] = f;
    observed[i] = 1;
    if constexpr (kGradient) gradient[i] = (sum_df[i] - f * sum_dw[i]) / sum_w[i];  // quotient rule
  }
}

void TileSet::query(std::span<const Vec3f> points, std::span<float> sdf, std::span<uint8_t> observed) const {
  answer<false>(points, sdf, {}, observed);
}

void TileSet::query_gradient(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> gradient,
                             std::span<uint8_t> observed) const {
  answer<true>(points, sdf, gradient, observed);
}

void TileSet::query_normals(std::span<const Vec3f> points, std::span<float> sdf, std::span<Vec3f> normals,
                            std::span<uint8_t> observed) const {
  answer<true>(points, sdf, normals, observed);
  for (size_t i = 0; i < points.size(); ++i) {
    const float norm = normals[i].norm();
    normals[i] = observed[i] && norm > 1e-6f ? Vec3f(normals[i] / norm) : Vec3f::Zero();
  }
}

float TileSet::leaf_size() const {
  const auto snap = snapshot();
  return snap->empty() ? 0.0f : snap->begin()->second.field->leaf_size();
}

void TileSet::for_each_leaf(const std::function<void(const Vec3i&)>& visit) const {
  const auto snap = snapshot();
  for (const auto& [region, entry] : *snap) {
    const float leaf = entry.field->leaf_size();
    const auto& key = region;  // a lambda may not capture a structured binding under clang 14
    entry.field->for_each_leaf([&](const Vec3i& v) {
      const Vec3f centre = (v.cast<float>() + Vec3f::Constant(0.5f)) * leaf;
      if (grid_.key_of(centre.x(), centre.y()) == key) visit(v);
    });
  }
}

}  // namespace dnmap::client
