#include "tile_set.hpp"

#include <gtest/gtest.h>

#include <cmath>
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
  TileSet set(RegionGrid(10.0, 1.0));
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

}  // namespace
}  // namespace dnmap::client
