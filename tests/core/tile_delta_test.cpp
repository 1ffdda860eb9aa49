// Map deltas: a chain of deltas rebuilds every version bit for bit (the oracle is the server's own bake
// and its .dnm encoding, which covers codes, rows, octree and the shared parts derived from the model);
// a delta is much smaller than a snapshot when little changed; hostile bodies are refused, never crash.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>

#include "dnmap/baked_map.hpp"
#include "dnmap/morton.hpp"
#include "dnmap/tile_delta.hpp"
#include "growing_map.hpp"

namespace dnmap {
namespace {

using testing_support::GrowingMap;

void expect_identical(const BakedMap& a, const BakedMap& b) {
  ASSERT_EQ(encode_map(a), encode_map(b));
}

class MapDeltaModes : public testing::TestWithParam<FeatureMode> {};

TEST_P(MapDeltaModes, ChainRebuildsEveryVersionBitForBit) {
  GrowingMap g(GetParam());
  std::vector<BakedMap> versions;
  for (int i = 0; i < 4; ++i) versions.push_back(g.step(i, 5));
  versions.push_back(g.step(1, 5));  // a step with no new leaf (the same patch again): rows only
  BakedMap held = apply_map_delta(nullptr, encode_map_delta(nullptr, 0, versions[0]), g.shared());
  expect_identical(held, versions[0]);
  for (size_t v = 1; v < versions.size(); ++v) {
    const auto body = encode_map_delta(&versions[v - 1], v, versions[v]);
    EXPECT_EQ(map_delta_base(body), v);
    MapDeltaSummary summary;
    held = apply_map_delta(&held, body, g.shared(), &summary);
    expect_identical(held, versions[v]);
    EXPECT_EQ(summary.base_version, v);
    EXPECT_EQ(summary.new_leaves,
              versions[v].octree().num_voxels(2) - versions[v - 1].octree().num_voxels(2));
    // The snapshot of the same version decodes to the same map.
    expect_identical(apply_map_delta(nullptr, encode_map_delta(nullptr, 0, versions[v]), g.shared()), held);
  }
}

INSTANTIATE_TEST_SUITE_P(Modes, MapDeltaModes,
                         testing::Values(FeatureMode::kDnmap, FeatureMode::kDnmapDiscrete, FeatureMode::kShine,
                                         FeatureMode::kVq),
                         [](const testing::TestParamInfo<FeatureMode>& mode) {
                           std::string n = feature_mode_name(mode.param);
                           for (auto& ch : n)
                             if (ch == '-') ch = '_';
                           return n;
                         });

TEST(MapDelta, UnchangedMapIsTinyAndSnapshotCarriesNoSharedModel) {
  GrowingMap g(FeatureMode::kDnmap);
  const BakedMap v1 = g.step(0, 5);
  const auto snapshot = encode_map_delta(nullptr, 0, v1);
  const auto same = encode_map_delta(&v1, 1, v1);
  EXPECT_LT(same.size(), 200u);  // headers and empty lists only
  // The .dnm carries the decoder and the offsets; the snapshot names the model instead.
  const size_t shared_bytes = (v1.decoder().size() + 3 * (v1.offsets(0).size() + v1.bias(0).size())) * 4;
  EXPECT_LT(snapshot.size() + shared_bytes / 2, encode_map(v1).size());
}

// Format 3 codes a delta's codes and binary16 rows as residuals against the base; a snapshot's rows are
// raw, as in format 2. So a stored format 2 snapshot still decodes to the same map, while a format 3 delta
// relabelled as format 2 is refused (its groups are of another kind than format 2 holds), never misread.
TEST(MapDelta, Format2SnapshotsStillReadAndResidualGroupsNeedFormat3) {
  GrowingMap g(FeatureMode::kDnmap);
  const BakedMap v1 = g.step(0, 5);
  const BakedMap v2 = g.step(1, 5);
  auto snapshot = encode_map_delta(nullptr, 0, v2);
  auto delta = encode_map_delta(&v1, 1, v2);
  uint16_t version;
  std::memcpy(&version, snapshot.data() + 4, 2);
  EXPECT_EQ(version, 3);
  const uint16_t two = 2;
  std::memcpy(snapshot.data() + 4, &two, 2);
  expect_identical(apply_map_delta(nullptr, snapshot, g.shared()), v2);
  std::memcpy(delta.data() + 4, &two, 2);
  EXPECT_THROW(apply_map_delta(&v1, delta, g.shared()), Error);
  for (const uint16_t bad : {uint16_t{1}, uint16_t{4}}) {
    std::memcpy(snapshot.data() + 4, &bad, 2);
    EXPECT_THROW(apply_map_delta(nullptr, snapshot, g.shared()), Error) << bad;
  }
}

// The publisher's dead band: each float row of a corner both versions hold is either the published row
// (and then it moved by at most the tolerance) or the new one (and then it moved by more); codes and new
// corners are the new map's; a delta against the published map rebuilds the settled map bit for bit and
// leaves the settled rows out.
TEST(MapDelta, SettledRowsStayWithinToleranceAndTheDeltaLeavesThemOut) {
  for (const FeatureMode mode : {FeatureMode::kDnmap, FeatureMode::kShine}) {
    SCOPED_TRACE(feature_mode_name(mode));
    GrowingMap g(mode);
    const BakedMap v1 = g.step(0, 5);
    const BakedMap v2 = g.step(1, 5);
    const int D = v2.config().feature_dim;
    const int level = 0;
    auto rows_of = [&](const BakedMap& m) { return mode == FeatureMode::kShine ? m.features(level) : m.continuous(); };
    // The tolerance: the median of the old corners' largest component change, so both cases occur.
    std::vector<float> moves;
    const auto& keys = v2.octree().corner_keys(level);
    for (size_t r = 0; r < keys.size(); ++r) {
      const uint32_t b = v1.octree().find_corner(level, morton_decode(keys[r]));
      if (b == FlatHashMap::kMissing) continue;
      float m = 0.0f;
      for (int d = 0; d < D; ++d) m = std::max(m, std::abs(rows_of(v2)[r * D + d] - rows_of(v1)[b * D + d]));
      moves.push_back(m);
    }
    ASSERT_GT(moves.size(), 20u);
    std::nth_element(moves.begin(), moves.begin() + moves.size() / 2, moves.end());
    const float tol = moves[moves.size() / 2];
    ASSERT_GT(tol, 0.0f);

    const BakedMap settled = settle_onto(v1, v2, tol);
    size_t kept = 0, sent = 0, fresh = 0;
    for (size_t r = 0; r < keys.size(); ++r) {
      const float* now = rows_of(settled).data() + r * D;
      const float* next = rows_of(v2).data() + r * D;
      const uint32_t b = v1.octree().find_corner(level, morton_decode(keys[r]));
      if (b == FlatHashMap::kMissing) {
        ++fresh;
        ASSERT_EQ(std::memcmp(now, next, sizeof(float) * D), 0) << "a new corner keeps its trained row";
        continue;
      }
      const float* old = rows_of(v1).data() + b * D;
      float m = 0.0f;
      for (int d = 0; d < D; ++d) m = std::max(m, std::abs(next[d] - old[d]));
      if (m <= tol) {
        ++kept;
        ASSERT_EQ(std::memcmp(now, old, sizeof(float) * D), 0) << "row " << r << " moved " << m;
      } else {
        ++sent;
        ASSERT_EQ(std::memcmp(now, next, sizeof(float) * D), 0) << "row " << r << " moved " << m;
      }
    }
    EXPECT_GT(kept, 0u);
    EXPECT_GT(sent, 0u);
    if (mode != FeatureMode::kShine) {
      for (int l = 0; l < v2.config().feature_levels; ++l) {
        ASSERT_TRUE(std::equal(settled.packed_codes(l).begin(), settled.packed_codes(l).end(),
                               v2.packed_codes(l).begin(), v2.packed_codes(l).end()));
      }
    }
    const auto exact = encode_map_delta(&v1, 1, v2);
    const auto body = encode_map_delta(&v1, 1, settled);
    EXPECT_LT(body.size(), exact.size());
    expect_identical(apply_map_delta(&v1, body, g.shared()), settled);
    // Queries answer from the settled rows (the fast kernel is rebuilt, not shared with v2).
    std::vector<Vec3f> p;
    v2.for_each_leaf([&](const Vec3i& k) {
      if (p.size() < 2000) p.push_back((k.cast<float>() + Vec3f(0.5f, 0.5f, 0.5f)) * v2.leaf_size());
    });
    std::vector<float> a(p.size()), b(p.size()), c(p.size());
    std::vector<uint8_t> o(p.size());
    settled.query(p, a, o);
    settled.query_reference(p, b, {}, o, false);
    apply_map_delta(&v1, body, g.shared()).query(p, c, o);
    for (size_t i = 0; i < p.size(); ++i) {
      ASSERT_NEAR(a[i], b[i], 1e-5f);
      ASSERT_EQ(a[i], c[i]);
    }
    // Tolerance 0 changes nothing.
    expect_identical(settle_onto(v1, v2, 0.0f), v2);
  }
}

TEST(MapDelta, RefusesAWrongBaseOrModel) {
  GrowingMap g(FeatureMode::kDnmap);
  const BakedMap v1 = g.step(0, 3);
  const BakedMap v2 = g.step(1, 3);
  const auto delta = encode_map_delta(&v1, 1, v2);
  EXPECT_THROW(apply_map_delta(nullptr, delta, g.shared()), Error);  // no base
  // Against a base that lacks leaves the delta does not list, new rows would have no value.
  GrowingMap other(FeatureMode::kDnmap);
  const BakedMap unrelated = other.step(3, 1);
  EXPECT_THROW(apply_map_delta(&unrelated, delta, g.shared()), Error);
  // The newer map is no extension of... the older one seen the other way round.
  EXPECT_THROW(encode_map_delta(&v2, 2, v1), Error);
  SharedModel wrong = g.shared();
  wrong.components.pop_back();
  EXPECT_THROW(apply_map_delta(&v1, delta, wrong), Error);
}

TEST(MapDelta, HostileBodiesAreRefusedNeverCrash) {
  GrowingMap g(FeatureMode::kDnmap);
  const BakedMap v1 = g.step(0, 3);
  const BakedMap v2 = g.step(1, 3);
  const auto delta = encode_map_delta(&v1, 1, v2);
  const auto snapshot = encode_map_delta(nullptr, 0, v2);
  for (const auto* body : {&delta, &snapshot}) {
    const BakedMap* base = body == &delta ? &v1 : nullptr;
    for (size_t n = 0; n < body->size(); n += 1 + n / 64) {
      std::vector<uint8_t> cut(body->begin(), body->begin() + n);
      EXPECT_THROW(apply_map_delta(base, cut, g.shared()), Error) << "truncated to " << n;
    }
    auto longer = *body;
    longer.push_back(0);
    EXPECT_THROW(apply_map_delta(base, longer, g.shared()), Error);
    std::mt19937 rng(5);
    for (int i = 0; i < 400; ++i) {
      auto bad = *body;
      bad[rng() % bad.size()] ^= static_cast<uint8_t>(1u << (rng() % 8));
      try {
        apply_map_delta(base, bad, g.shared());  // a flipped value bit is a valid (other) map
      } catch (const Error&) {
      }
    }
  }
  // Forged counts: the leaf count of a snapshot far beyond what its bytes could hold.
  auto forged = snapshot;
  const size_t count_at = 16 + 23;
  const uint64_t huge = uint64_t{1} << 40;
  std::memcpy(forged.data() + count_at, &huge, 8);
  EXPECT_THROW(apply_map_delta(nullptr, forged, g.shared()), Error);
}

}  // namespace
}  // namespace dnmap
