#include "dnmap/client/tile_set.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <thread>

namespace dnmap::client {
namespace {

// A tile whose field is a constant `value` plus x, defined (observed) on a given set of leaves.
class ConstantTile : public SdfField {
 public:
  ConstantTile(float value, std::vector<Vec3i> leaves = {}) : value_(value), leaves_(std::move(leaves)) {}
  void query(std::span<const Vec3f> p, std::span<float> sdf, std::span<uint8_t> observed) const override {
    for (size_t i = 0; i < p.size(); ++i) sdf[i] = value_ + p[i].x(), observed[i] = 1;
  }
  void query_gradient(std::span<const Vec3f> p, std::span<float> sdf, std::span<Vec3f> g,
                      std::span<uint8_t> observed) const override {
    query(p, sdf, observed);
    for (auto& v : g) v = Vec3f::UnitX();
  }
  float leaf_size() const override { return 0.5f; }
  void for_each_leaf(const std::function<void(const Vec3i&)>& visit) const override {
    for (const auto& v : leaves_) visit(v);
  }

 private:
  float value_;
  std::vector<Vec3i> leaves_;
};

TEST(TileSet, RoutesEachPointToTheTileOfItsRegion) {
  TileSet set(RegionGrid(10.0, 1.0), 0.0);  // no blending: each point from its own region's tile
  ASSERT_TRUE(set.put({0, 0}, {std::make_shared<ConstantTile>(100.f), 1, 1}));
  ASSERT_TRUE(set.put({1, 0}, {std::make_shared<ConstantTile>(200.f), 1, 1}));
  ASSERT_TRUE(set.put({-1, 0}, {std::make_shared<ConstantTile>(300.f), 1, 1}));
  const std::vector<Vec3f> pts = {{1, 1, 0}, {11, 1, 0}, {-1, 1, 0}, {5, 15, 0}, {9.99f, 9.99f, 2}};
  std::vector<float> d(pts.size());
  std::vector<uint8_t> o(pts.size());
  std::vector<Vec3f> g(pts.size());
  set.query(pts, d, o);
  EXPECT_FLOAT_EQ(d[0], 101.f);
  EXPECT_FLOAT_EQ(d[1], 211.f);
  EXPECT_FLOAT_EQ(d[2], 299.f);
  EXPECT_TRUE(std::isnan(d[3]));
  EXPECT_EQ(o[3], 0);
  EXPECT_FLOAT_EQ(d[4], 100.f + 9.99f);
  set.query_gradient(pts, d, g, o);
  EXPECT_EQ(g[0], Vec3f::UnitX());
  EXPECT_EQ(g[3], Vec3f::Zero());
  EXPECT_EQ(o[0] + o[1] + o[2] + o[3] + o[4], 4);

  // A batch entirely inside one region takes the fast path and must agree.
  const std::vector<Vec3f> one = {{12, 3, 0}, {13, 4, 0}};
  std::vector<float> d1(2);
  std::vector<uint8_t> o1(2);
  set.query(one, d1, o1);
  EXPECT_FLOAT_EQ(d1[0], 212.f);
  EXPECT_FLOAT_EQ(d1[1], 213.f);
}

TEST(TileSet, KeepsTheNewestVersionAndRemoves) {
  TileSet set(RegionGrid(10.0, 1.0));
  EXPECT_TRUE(set.put({0, 0}, {std::make_shared<ConstantTile>(1.f), 5, 1}));
  EXPECT_FALSE(set.put({0, 0}, {std::make_shared<ConstantTile>(2.f), 4, 1}));
  EXPECT_FALSE(set.put({0, 0}, {std::make_shared<ConstantTile>(2.f), 5, 1}));
  EXPECT_TRUE(set.put({0, 0}, {std::make_shared<ConstantTile>(3.f), 6, 1}));
  std::vector<Vec3f> p = {{0, 0, 0}};
  std::vector<float> d(1);
  std::vector<uint8_t> o(1);
  set.query(p, d, o);
  EXPECT_FLOAT_EQ(d[0], 3.f);
  EXPECT_TRUE(set.remove({0, 0}));
  EXPECT_FALSE(set.remove({0, 0}));
  EXPECT_EQ(set.size(), 0u);
  EXPECT_THROW(set.put({0, 0}, {nullptr, 7, 1}), Error);
}

TEST(TileSet, LeavesInTheMarginAreNotRepeated) {
  TileSet set(RegionGrid(10.0, 2.0));
  // Leaf 0.5 m: leaf 19 spans [9.5, 10) (region 0), leaf 20 spans [10, 10.5) (region 1).
  set.put(
      {0, 0},
      {std::make_shared<ConstantTile>(0.f, std::vector<Vec3i>{{18, 0, 0}, {19, 0, 0}, {20, 0, 0}}), 1, 1});
  set.put(
      {1, 0},
      {std::make_shared<ConstantTile>(0.f, std::vector<Vec3i>{{19, 0, 0}, {20, 0, 0}, {21, 0, 0}}), 1, 1});
  std::vector<Vec3i> leaves;
  set.for_each_leaf([&](const Vec3i& v) { leaves.push_back(v); });
  std::sort(leaves.begin(), leaves.end(), [](auto& a, auto& b) { return a.x() < b.x(); });
  ASSERT_EQ(leaves.size(), 4u);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(leaves[static_cast<size_t>(i)].x(), 18 + i);
}

TEST(TileSet, QueriesSeeOneVersionWhileTilesUpdate) {
  TileSet set(RegionGrid(10.0, 1.0));
  set.put({0, 0}, {std::make_shared<ConstantTile>(0.f), 1, 1});
  std::atomic<bool> stop{false};
  std::thread writer([&] {
    for (uint64_t v = 2; v < 3000; ++v)
      set.put({0, 0}, {std::make_shared<ConstantTile>(static_cast<float>(v)), v, 1});
    stop = true;
  });
  std::vector<Vec3f> p(256, Vec3f(0, 1, 0));
  std::vector<float> d(p.size());
  std::vector<uint8_t> o(p.size());
  float last = 0.f;
  int queries = 0;
  while (!stop || queries < 10) {
    set.query(p, d, o);
    for (float x : d) ASSERT_EQ(x, d[0]);  // one version within a query
    ASSERT_GE(d[0], last);                 // versions only move forward
    last = d[0];
    ++queries;
  }
  writer.join();
  EXPECT_GT(queries, 0);
}

// A tile whose field is the linear function a + b . p everywhere, observed where x >= observed_from_x.
class LinearTile : public SdfField {
 public:
  LinearTile(float a, Vec3f b, float observed_from_x = -1e9f) : a_(a), b_(b), from_(observed_from_x) {}
  void query(std::span<const Vec3f> p, std::span<float> sdf, std::span<uint8_t> observed) const override {
    for (size_t i = 0; i < p.size(); ++i) sdf[i] = a_ + b_.dot(p[i]), observed[i] = p[i].x() >= from_;
  }
  void query_gradient(std::span<const Vec3f> p, std::span<float> sdf, std::span<Vec3f> g,
                      std::span<uint8_t> observed) const override {
    query(p, sdf, observed);
    for (auto& v : g) v = b_;
  }
  float leaf_size() const override { return 0.5f; }
  void for_each_leaf(const std::function<void(const Vec3i&)>&) const override {}

 private:
  float a_;
  Vec3f b_;
  float from_;
};

// Four regions of 10 m meeting at (10, 10), each tile a different plane-like field.
std::unique_ptr<TileSet> four_tiles(double margin) {
  auto set_ptr = std::make_unique<TileSet>(RegionGrid(10.0, margin));
  TileSet& set = *set_ptr;
  set.put({0, 0}, {std::make_shared<LinearTile>(0.0f, Vec3f(0.00f, 0.00f, 1.0f)), 1, 1});
  set.put({1, 0}, {std::make_shared<LinearTile>(0.3f, Vec3f(0.02f, 0.00f, 1.0f)), 1, 1});
  set.put({0, 1}, {std::make_shared<LinearTile>(-0.2f, Vec3f(0.00f, -0.01f, 1.0f)), 1, 1});
  set.put({1, 1}, {std::make_shared<LinearTile>(0.1f, Vec3f(0.01f, 0.01f, 0.9f)), 1, 1});
  return set_ptr;
}

float sdf_at(const TileSet& set, const Vec3f& p, uint8_t* observed = nullptr) {
  float d = 0.0f;
  uint8_t o = 0;
  set.query(std::span<const Vec3f>(&p, 1), std::span<float>(&d, 1), std::span<uint8_t>(&o, 1));
  if (observed) *observed = o;
  return d;
}

TEST(TileSet, BlendIsContinuousAcrossBordersAndCorners) {
  const auto tiles = four_tiles(2.0);
  const TileSet& set = *tiles;  // blend over +-1 m around each border
  EXPECT_DOUBLE_EQ(set.blend_half_width(), 1.0);
  // Without blending the fields jump by 0.3 m at x = 10 (y = 5); with it, along lines crossing the
  // border and the four-region corner, no 1 mm step changes the SDF by more than the fields' slope
  // allows (at most ~1.2e-3 here: |grad| <= 1 plus the weights' slope 1.5 / 2 m times a 0.5 m spread).
  for (const Vec3f& dir : {Vec3f(1, 0, 0), Vec3f(0, 1, 0), Vec3f(1, 1, 0).normalized()}) {
    for (const Vec3f& start :
         {Vec3f(8, 5, 0.2f), Vec3f(5, 8, -0.1f), Vec3f(8, 8, 0.0f), Vec3f(8.5f, 9.7f, 0.05f)}) {
      float prev = sdf_at(set, start), worst = 0.0f;
      for (int k = 1; k <= 4000; ++k) {
        uint8_t o = 0;
        const float d = sdf_at(set, start + dir * (k * 1e-3f), &o);
        ASSERT_EQ(o, 1);
        worst = std::max(worst, std::abs(d - prev));
        prev = d;
      }
      EXPECT_LT(worst, 2e-3f) << "direction " << dir.transpose() << " from " << start.transpose();
    }
  }
  // Outside the band each tile answers alone; on a border both sides weigh one half.
  EXPECT_FLOAT_EQ(sdf_at(set, Vec3f(8.9f, 5, 0.5f)), 0.5f);
  EXPECT_FLOAT_EQ(sdf_at(set, Vec3f(11.1f, 5, 0.5f)), 0.3f + 0.02f * 11.1f + 0.5f);
  EXPECT_NEAR(sdf_at(set, Vec3f(10, 5, 0.5f)), 0.5f * (0.5f) + 0.5f * (0.3f + 0.2f + 0.5f), 1e-5f);
  EXPECT_NEAR(sdf_at(set, Vec3f(10, 10, 0)), 0.25f * (0.0f + 0.5f - 0.3f + 0.3f), 1e-5f);
}

TEST(TileSet, BlendedGradientMatchesFiniteDifferences) {
  const auto tiles = four_tiles(2.0);
  const TileSet& set = *tiles;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(8.5f, 11.5f), z(-0.5f, 0.5f);
  std::vector<Vec3f> pts;
  for (int i = 0; i < 200; ++i) pts.push_back({u(rng), u(rng), z(rng)});
  pts.push_back({10, 10, 0});
  pts.push_back({9.0f, 10.0f, 0.1f});  // where a band begins
  std::vector<float> d(pts.size());
  std::vector<Vec3f> g(pts.size());
  std::vector<uint8_t> o(pts.size());
  set.query_gradient(pts, d, g, o);
  const float h = 1e-3f;
  for (size_t i = 0; i < pts.size(); ++i) {
    ASSERT_EQ(o[i], 1);
    EXPECT_NEAR(d[i], sdf_at(set, pts[i]), 1e-6f);  // the gradient path answers the same distance
    for (int a = 0; a < 3; ++a) {
      Vec3f e = Vec3f::Zero();
      e[a] = h;
      const float fd = (sdf_at(set, pts[i] + e) - sdf_at(set, pts[i] - e)) / (2 * h);
      EXPECT_NEAR(g[i][a], fd, 2e-3f) << "point " << pts[i].transpose() << " axis " << a;
    }
  }
}

TEST(TileSet, NormalsAreUnitGradients) {
  const auto tiles = four_tiles(2.0);
  std::vector<Vec3f> pts = {{5, 5, 0.1f}, {15, 15, 0}, {10, 10, 0}, {-5, 5, 0}};  // the last: no tile
  std::vector<float> d(pts.size());
  std::vector<Vec3f> g(pts.size()), nrm(pts.size());
  std::vector<uint8_t> o(pts.size());
  tiles->query_gradient(pts, d, g, o);
  tiles->query_normals(pts, d, nrm, o);
  EXPECT_EQ(nrm[0], Vec3f(0, 0, 1));
  EXPECT_NEAR((nrm[1] - Vec3f(0.01f, 0.01f, 0.9f).normalized()).norm(), 0.0f, 1e-6f);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_NEAR(nrm[i].norm(), 1.0f, 1e-6f);
    EXPECT_NEAR((nrm[i] - g[i].normalized()).norm(), 0.0f, 1e-6f);
  }
  EXPECT_EQ(o[3], 0);
  EXPECT_EQ(nrm[3], Vec3f::Zero());
}

TEST(TileSet, BlendUsesOnlyTilesThatObserveThePoint) {
  TileSet set(RegionGrid(10.0, 2.0));
  set.put({0, 0}, {std::make_shared<LinearTile>(1.0f, Vec3f::Zero()), 1, 1});
  // The right tile observes only x >= 10.5: left of that the left tile answers alone.
  set.put({1, 0}, {std::make_shared<LinearTile>(2.0f, Vec3f::Zero(), 10.5f), 1, 1});
  EXPECT_FLOAT_EQ(sdf_at(set, {9.8f, 5, 0}), 1.0f);
  uint8_t o = 0;
  EXPECT_FLOAT_EQ(sdf_at(set, {10.2f, 5, 0}, &o), 1.0f);
  EXPECT_EQ(o, 1);
  EXPECT_GT(sdf_at(set, {10.6f, 5, 0}), 1.0f);
  // A neighbour without a tile does not pull the answer either.
  EXPECT_FLOAT_EQ(sdf_at(set, {5, 9.5f, 0}), 1.0f);
  // A point in the band whose own region has no tile, answered by the neighbour that observes it.
  EXPECT_FLOAT_EQ(sdf_at(set, {5, 10.4f, 0}, &o), 1.0f);
  EXPECT_EQ(o, 1);
  EXPECT_TRUE(std::isnan(sdf_at(set, {5, 11.5f, 0}, &o)));
  EXPECT_EQ(o, 0);
  // Non-finite and absurd coordinates are unobserved, never a crash.
  const float inf = std::numeric_limits<float>::infinity(), qnan = std::numeric_limits<float>::quiet_NaN();
  for (const Vec3f& p :
       {Vec3f(qnan, 5, 0), Vec3f(5, inf, 0), Vec3f(-inf, qnan, 0), Vec3f(1e30f, -1e30f, 0)}) {
    EXPECT_TRUE(std::isnan(sdf_at(set, p, &o)));
    EXPECT_EQ(o, 0);
  }
  const std::vector<Vec3f> mixed = {{5, 5, 0}, {qnan, 5, 0}};
  std::vector<float> d(2);
  std::vector<uint8_t> om(2);
  set.query(mixed, d, om);
  EXPECT_FLOAT_EQ(d[0], 1.0f);
  EXPECT_EQ(om[0], 1);
  EXPECT_EQ(om[1], 0);
  // The band may not reach beyond what the server trained a tile on.
  EXPECT_THROW(TileSet(RegionGrid(10.0, 1.0), 1.5), Error);
}

}  // namespace
}  // namespace dnmap::client
