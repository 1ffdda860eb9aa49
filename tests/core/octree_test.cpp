// Morton coding, corner sharing, incremental allocation, and trilinear and smoothstep interpolation
// against brute force.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <random>
#include <set>

#include "dnmap/crc32c.hpp"
#include "dnmap/feature_octree.hpp"
#include "dnmap/morton.hpp"

namespace dnmap {
namespace {

uint64_t naive_morton(const Vec3i& c) {
  uint64_t code = 0;
  const uint64_t u[3] = {static_cast<uint64_t>(c.x() + kMortonOffset),
                         static_cast<uint64_t>(c.y() + kMortonOffset),
                         static_cast<uint64_t>(c.z() + kMortonOffset)};
  for (int i = 0; i < kMortonBits; ++i) {
    code |= ((u[2] >> i) & 1) << (3 * i);  // z lowest
    code |= ((u[1] >> i) & 1) << (3 * i + 1);
    code |= ((u[0] >> i) & 1) << (3 * i + 2);
  }
  return code;
}

TEST(Morton, MatchesBitByBitInterleaveAndRoundTrips) {
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> coord(-kMortonOffset, kMortonOffset - 1);
  for (int i = 0; i < 20000; ++i) {
    const Vec3i c(coord(rng), coord(rng), coord(rng));
    const uint64_t code = morton_encode(c);
    ASSERT_EQ(code, naive_morton(c));
    ASSERT_EQ(morton_decode(code), c);
  }
  EXPECT_EQ(morton_encode(Vec3i(0, 0, 1)) - morton_encode(Vec3i(0, 0, 0)), 1u);  // z is the lowest bit
  EXPECT_EQ(morton_encode(Vec3i(0, 1, 0)) - morton_encode(Vec3i(0, 0, 0)), 2u);
  EXPECT_EQ(morton_encode(Vec3i(1, 0, 0)) - morton_encode(Vec3i(0, 0, 0)), 4u);
}

TEST(Crc32c, KnownVectors) {
  const std::string digits = "123456789";
  EXPECT_EQ(crc32c({reinterpret_cast<const uint8_t*>(digits.data()), digits.size()}), 0xE3069283u);
  EXPECT_EQ(crc32c({}), 0u);
  std::vector<uint8_t> zeros(32, 0);
  EXPECT_EQ(crc32c(zeros), 0x8A9136AAu);  // RFC 3720 B.4
  // Continuing over two halves equals one pass.
  const auto* p = reinterpret_cast<const uint8_t*>(digits.data());
  EXPECT_EQ(crc32c({p + 4, 5}, crc32c({p, 4})), 0xE3069283u);
}

std::vector<Vec3f> random_points(int n, float extent, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-extent, extent);
  std::vector<Vec3f> pts(n);
  for (auto& p : pts) p = Vec3f(u(rng), u(rng), 0.3f * u(rng));
  return pts;
}

TEST(FeatureOctree, CornersAreSharedAndMatchBruteForce) {
  FeatureOctree tree(0.2f, 3, Interpolation::kTrilinear);
  const auto pts = random_points(3000, 4.0f, 7);
  tree.allocate(pts);
  for (int l = 0; l < 3; ++l) {
    const double size = 0.2 * (1 << (2 - l));
    std::set<std::array<int, 3>> voxels, corners;
    for (const auto& p : pts) {
      const std::array<int, 3> v = {static_cast<int>(std::floor(p.x() / size)),
                                    static_cast<int>(std::floor(p.y() / size)),
                                    static_cast<int>(std::floor(p.z() / size))};
      voxels.insert(v);
      for (int k = 0; k < 8; ++k)
        corners.insert({v[0] + ((k >> 2) & 1), v[1] + ((k >> 1) & 1), v[2] + (k & 1)});
    }
    ASSERT_EQ(tree.num_voxels(l), voxels.size()) << "level " << l;
    ASSERT_EQ(tree.num_corners(l), corners.size()) << "level " << l;
    std::set<uint32_t> rows_seen;
    for (size_t i = 0; i < tree.num_voxels(l); ++i) {
      const Vec3i v = morton_decode(tree.voxel_keys(l)[i]);
      ASSERT_TRUE(voxels.count({v.x(), v.y(), v.z()}));
      for (int k = 0; k < 8; ++k) {
        const Vec3i c = v + Vec3i((k >> 2) & 1, (k >> 1) & 1, k & 1);
        const uint32_t row = tree.voxel_corners(l, i)[k];
        ASSERT_EQ(tree.corner_keys(l)[row], morton_encode(c));  // one row per corner coordinate
        ASSERT_EQ(tree.find_corner(l, c), row);
        rows_seen.insert(row);
      }
    }
    EXPECT_EQ(rows_seen.size(), corners.size());
  }
}

TEST(FeatureOctree, IncrementalAllocationKeepsRows) {
  FeatureOctree tree(0.2f, 3, Interpolation::kTrilinear);
  const auto a = random_points(500, 3.0f, 1), b = random_points(500, 5.0f, 2);
  tree.allocate(a);
  std::vector<std::vector<uint64_t>> keys(3);
  std::vector<std::vector<std::array<uint32_t, 8>>> corners(3);
  for (int l = 0; l < 3; ++l) {
    keys[l] = tree.corner_keys(l);
    for (size_t i = 0; i < tree.num_voxels(l); ++i) corners[l].push_back(tree.voxel_corners(l, i));
  }
  tree.allocate(b);
  FeatureOctree all(0.2f, 3, Interpolation::kTrilinear);
  all.allocate(a);
  all.allocate(b);
  for (int l = 0; l < 3; ++l) {
    ASSERT_GE(tree.num_corners(l), keys[l].size());
    for (size_t r = 0; r < keys[l].size(); ++r) ASSERT_EQ(tree.corner_keys(l)[r], keys[l][r]);
    for (size_t i = 0; i < corners[l].size(); ++i) ASSERT_EQ(tree.voxel_corners(l, i), corners[l][i]);
    EXPECT_EQ(tree.num_corners(l), all.num_corners(l));
  }
}

// allocate() skips points whose leaf is the previous point's or already allocated; the oracle allocates
// every point's leaf one by one. Same voxels, same corner rows, in the same order, across calls.
TEST(FeatureOctree, AllocationSkippingKnownLeavesMatchesLeafByLeaf) {
  std::mt19937 rng(5);
  std::vector<Vec3f> scan = random_points(3000, 4.0f, 3);
  // Runs of points in one leaf, as a scan has them, and points revisiting earlier leaves.
  for (int i = 0; i < 2000; ++i) {
    const Vec3f& p = scan[rng() % scan.size()];
    scan.push_back(p + Vec3f(0.01f, -0.01f, 0.005f) * static_cast<float>(i % 3));
  }
  std::vector<Vec3f> later = random_points(1000, 6.0f, 4);
  FeatureOctree fast(0.2f, 3, Interpolation::kTrilinear), oracle(0.2f, 3, Interpolation::kTrilinear);
  for (const std::vector<Vec3f>* batch : {&scan, &later, &scan}) {
    fast.allocate(*batch);
    for (const Vec3f& p : *batch) {
      const Vec3i leaf = oracle.leaf_of(p);
      oracle.allocate_leaves(std::span<const Vec3i>(&leaf, 1));
    }
  }
  for (int l = 0; l < 3; ++l) {
    ASSERT_EQ(fast.voxel_keys(l), oracle.voxel_keys(l)) << l;
    ASSERT_EQ(fast.corner_keys(l), oracle.corner_keys(l)) << l;
    for (size_t v = 0; v < fast.num_voxels(l); ++v) ASSERT_EQ(fast.voxel_corners(l, v), oracle.voxel_corners(l, v));
  }
}

TEST(FeatureOctree, InterpolationWeightsAndGradientMatchBruteForce) {
  const auto pts = random_points(400, 2.0f, 5);
  for (const Interpolation interp : {Interpolation::kTrilinear, Interpolation::kSmoothstep}) {
    SCOPED_TRACE(interpolation_name(interp));
    FeatureOctree tree(0.2f, 3, interp);
    tree.allocate(pts);
    for (int l = 0; l < 3; ++l) {
      const double size = tree.voxel_size(l);
      for (const auto& p : pts) {
        CornerWeights cw;
        ASSERT_TRUE(tree.locate(l, p, cw, true));
        double sum = 0;
        for (int k = 0; k < 8; ++k) {
          double w = 1;
          for (int a = 0; a < 3; ++a) {
            const double g = p[a] / size, t = g - std::floor(g),
                         s = interp == Interpolation::kTrilinear ? t : t * t * (3 - 2 * t);
            w *= ((k >> (2 - a)) & 1) ? s : 1 - s;
          }
          ASSERT_NEAR(cw.w[k], w, 2e-5);
          sum += cw.w[k];
        }
        ASSERT_NEAR(sum, 1.0, 1e-5);
        // Gradient of the weights: central differences inside the voxel.
        for (int a = 0; a < 3; ++a) {
          const float h = 1e-3f;
          Vec3f pp = p, pm = p;
          pp[a] += h;
          pm[a] -= h;
          CornerWeights cp, cm;
          // Skip a stencil that leaves the open voxel: beyond a face the weights are another voxel's, or
          // (within the face tolerance of an absent neighbour) clamped.
          if (std::floor(pp[a] / size) != std::floor(p[a] / size) ||
              std::floor(pm[a] / size) != std::floor(p[a] / size))
            continue;
          if (!tree.locate(l, pp, cp, false) || !tree.locate(l, pm, cm, false) || cp.row != cw.row ||
              cm.row != cw.row)
            continue;  // crossed a voxel boundary
          for (int k = 0; k < 8; ++k) ASSERT_NEAR(cw.dw[k][a], (cp.w[k] - cm.w[k]) / (2 * h), 2e-2 / size);
        }
      }
    }
    // A point in no allocated voxel is not located and not observed.
    CornerWeights cw;
    EXPECT_FALSE(tree.locate(2, Vec3f(50, 50, 50), cw, false));
    EXPECT_FALSE(tree.observed(Vec3f(50, 50, 50)));
    EXPECT_TRUE(tree.observed(pts[0]));
    EXPECT_FALSE(tree.observed(Vec3f(std::nanf(""), 0, 0)));
  }
}

TEST(FeatureOctree, RejectsPointsOutsideTheMortonRange) {
  FeatureOctree tree(0.2f, 3, Interpolation::kTrilinear);
  std::vector<Vec3f> far = {Vec3f(1e6f, 0, 0)};
  EXPECT_THROW(tree.allocate(far), Error);
  std::vector<Vec3f> nan = {Vec3f(std::nanf(""), 0, 0)};
  EXPECT_THROW(tree.allocate(nan), Error);
}

}  // namespace
}  // namespace dnmap

namespace dnmap {
namespace {

// Observed space is the union of the closed leaf boxes: a point on a face, edge or corner of an
// allocated leaf whose neighbour beyond is absent is observed and interpolated in that leaf (t = 1), at
// every level; the same point one leaf further out is not.
TEST(FeatureOctree, ClosedLeafBoxesAreObservedWhereTheNeighbourIsAbsent) {
  for (const Interpolation interp : {Interpolation::kTrilinear, Interpolation::kSmoothstep}) {
    SCOPED_TRACE(interpolation_name(interp));
    FeatureOctree tree(0.2f, 3, interp);
    // One leaf [0.2, 0.4) x [0.4, 0.6) x [0.6, 0.8): every face borders an absent leaf, and the top face
    // z = 0.8 is also a face of the coarsest voxel (0.8 m), whose neighbour above is absent too.
    const std::vector<Vec3i> leaves = {Vec3i(1, 2, 3)};
    tree.allocate_leaves(leaves);
    const Vec3f lo(0.2f, 0.4f, 0.6f), hi(0.4f, 0.6f, 0.8f);
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    for (int trial = 0; trial < 2000; ++trial) {
      // A point of the closed box with 1..3 coordinates on a face (faces, edges, corners).
      Vec3f p;
      int on_face = 0;
      for (int a = 0; a < 3; ++a) {
        const float r = u(rng);
        p[a] = r < 0.25f ? lo[a] : (r < 0.5f ? hi[a] : lo[a] + (hi[a] - lo[a]) * u(rng));
        on_face += r < 0.5f;
      }
      if (on_face == 0) continue;
      ASSERT_TRUE(tree.observed(p)) << p.transpose();
      for (int l = 0; l < 3; ++l) {
        CornerWeights cw, ref;
        ASSERT_TRUE(tree.locate(l, p, cw, true)) << "level " << l << " " << p.transpose();
        tree.locate_in_leaf(l, leaves[0], p, ref, true);
        EXPECT_EQ(cw.row, ref.row);
        // The oracle: the weights (t, or smoothstep) of the position in the leaf's ancestor, clamped to [0,
        // 1].
        const double size = tree.voxel_size(l);
        const Vec3i v = Vec3i(1 >> (2 - l), 2 >> (2 - l), 3 >> (2 - l));
        double sum = 0;
        for (int k = 0; k < 8; ++k) {
          double w = 1;
          for (int a = 0; a < 3; ++a) {
            const double t = std::clamp(p[a] / size - v[a], 0.0, 1.0),
                         s = interp == Interpolation::kTrilinear ? t : t * t * (3 - 2 * t);
            w *= ((k >> (2 - a)) & 1) ? s : 1 - s;
          }
          EXPECT_NEAR(cw.w[k], w, 1e-5);
          sum += cw.w[k];
        }
        EXPECT_NEAR(sum, 1.0, 1e-5);
      }
      // Within the face tolerance outside the box (float rounding of a point meant to be on it): observed.
      Vec3f q = p;
      for (int a = 0; a < 3; ++a)
        if (p[a] == hi[a]) q[a] += 1e-5f;
      EXPECT_TRUE(tree.observed(q)) << q.transpose();
    }
    // A leaf further out, and just beyond the tolerance, is not observed.
    EXPECT_FALSE(tree.observed(Vec3f(0.3f, 0.5f, 0.9f)));
    EXPECT_FALSE(tree.observed(Vec3f(0.3f, 0.5f, 0.8f + 0.01f)));
    EXPECT_FALSE(tree.observed(Vec3f(0.2f - 0.01f, 0.5f, 0.7f)));
    CornerWeights cw;
    EXPECT_FALSE(tree.locate(2, Vec3f(0.3f, 0.5f, 0.81f), cw, false));
    // At the coarsest level the voxel above exists for neither: p at z = 0.85 is in no voxel of level 0.
    EXPECT_FALSE(tree.locate(0, Vec3f(0.3f, 0.5f, 0.85f), cw, false));
  }
}

}  // namespace
}  // namespace dnmap
