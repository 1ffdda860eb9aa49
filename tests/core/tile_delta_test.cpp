// Map deltas: a chain of deltas rebuilds every version bit for bit (the oracle is the server's own bake
// and its .dnm encoding, which covers codes, rows, octree and the shared parts derived from the model);
// a delta is much smaller than a snapshot when little changed; hostile bodies are refused, never crash.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <bit>
#include <random>

#include "dnmap/baked_map.hpp"
#include "dnmap/half.hpp"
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
                                         FeatureMode::kVq, FeatureMode::kDecompositionNaive),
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

// Format 4 codes every body's codes and binary16 rows as residuals, a new corner's code against its
// initial code; format 3 codes only deltas so (new corners against 0), format 2 nothing. Older formats
// are still read (a store or an older server holds them): each decodes to the same map. A body relabelled
// as another format is refused or, where the layouts coincide, read as that format says.
TEST(MapDelta, OlderFormatsStillReadAndRelabelledBodiesAreNotMisread) {
  GrowingMap g(FeatureMode::kDnmap);
  const BakedMap v1 = g.step(0, 5);
  const BakedMap v2 = g.step(1, 5);
  auto version_of = [](const std::vector<uint8_t>& body) {
    uint16_t version;
    std::memcpy(&version, body.data() + 4, 2);
    return version;
  };
  auto relabel = [](std::vector<uint8_t> body, uint16_t version) {
    std::memcpy(body.data() + 4, &version, 2);
    return body;
  };
  EXPECT_EQ(version_of(encode_map_delta(nullptr, 0, v2)), 4);
  for (const uint16_t format : {uint16_t{2}, uint16_t{3}, uint16_t{4}}) {
    SCOPED_TRACE(format);
    const auto snapshot = encode_map_delta(nullptr, 0, v2, format);
    const auto delta = encode_map_delta(&v1, 1, v2, format);
    EXPECT_EQ(version_of(snapshot), format);
    expect_identical(apply_map_delta(nullptr, snapshot, g.shared()), v2);
    expect_identical(apply_map_delta(&v1, delta, g.shared()), v2);
  }
  // Residual groups under a label without them, and raw groups under one with them: refused.
  EXPECT_THROW(apply_map_delta(nullptr, relabel(encode_map_delta(nullptr, 0, v2), 2), g.shared()), Error);
  EXPECT_THROW(apply_map_delta(nullptr, relabel(encode_map_delta(nullptr, 0, v2), 3), g.shared()), Error);
  EXPECT_THROW(apply_map_delta(nullptr, relabel(encode_map_delta(nullptr, 0, v2, 3), 4), g.shared()), Error);
  EXPECT_THROW(apply_map_delta(&v1, relabel(encode_map_delta(&v1, 1, v2), 2), g.shared()), Error);
  // A format 4 delta read as format 3 gives its new corners the codes XOR 0 instead of XOR their initial
  // codes: another map (so the initial codes are really used), never a crash.
  const BakedMap misread = apply_map_delta(&v1, relabel(encode_map_delta(&v1, 1, v2), 3), g.shared());
  EXPECT_NE(encode_map(misread), encode_map(v2));
  for (const uint16_t bad : {uint16_t{1}, uint16_t{5}}) {
    EXPECT_THROW(apply_map_delta(nullptr, relabel(encode_map_delta(nullptr, 0, v2), bad), g.shared()), Error) << bad;
    EXPECT_THROW(encode_map_delta(nullptr, 0, v2, bad), Error) << bad;
  }
}

// The protocol text's definition of the initial code, computed here from docs/protocol.md ("Initial
// codes"), against the library's, and the test vectors printed there.
uint64_t doc_mix(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

TEST(InitialCode, MatchesTheProtocolText) {
  ModelConfig c;
  c.bits = 8;
  c.seed = 1;
  EXPECT_EQ(initial_code(c, 0, 0), 0xA0u);
  EXPECT_EQ(initial_code(c, 2, 123456789), 0xB5u);
  c.bits = 16;
  c.seed = 0xDEADBEEF;
  EXPECT_EQ(initial_code(c, 1, (uint64_t{1} << 62) + 5), 0x1BCEu);
  std::mt19937_64 rng(5);
  for (const FeatureMode mode : {FeatureMode::kDnmap, FeatureMode::kDnmapDiscrete,
                                 FeatureMode::kDecompositionNaive, FeatureMode::kVq, FeatureMode::kShine}) {
    c.mode = mode;
    c.bits = mode == FeatureMode::kVq ? 6 : 8;
    int ones = 0, n = 0;
    for (int i = 0; i < 2000; ++i) {
      c.seed = rng();
      const int level = static_cast<int>(rng() % 3);
      const uint64_t key = rng() >> 1;
      const uint32_t want =
          mode == FeatureMode::kVq || mode == FeatureMode::kShine
              ? 0u
              : static_cast<uint32_t>(doc_mix(doc_mix(key + 0x9E3779B97F4A7C15ull * (level + 1)) ^ c.seed) & 0xff);
      ASSERT_EQ(initial_code(c, level, key), want) << feature_mode_name(mode);
      ones += std::popcount(want);
      n += 8;
    }
    if (mode != FeatureMode::kVq && mode != FeatureMode::kShine) {
      EXPECT_NEAR(ones / double(n), 0.5, 0.02);
    }
  }
}

// A fresh map's codes are its corners' initial codes, in every mode with composition bits, so a snapshot
// of a map that has not trained its codes carries almost nothing for them.
TEST(InitialCode, AnUntrainedMapHoldsItAndItsSnapshotCodesCostAlmostNothing) {
  for (const FeatureMode mode : {FeatureMode::kDnmap, FeatureMode::kDnmapDiscrete, FeatureMode::kDecompositionNaive}) {
    SCOPED_TRACE(feature_mode_name(mode));
    ModelConfig mc;
    mc.mode = mode;
    mc.seed = 77;
    NeuralMap map(mc);
    const auto hits = synthetic::sphere_hits(Vec3f(0.f, 0.f, 0.f), 1.0f, 3.0f, 3000, 3);
    map.allocate(synthetic::near_points(synthetic::ray_samples(hits, {}, 1)));
    const BakedMap baked = bake(map);
    size_t corners = 0;
    for (int l = 0; l < mc.feature_levels; ++l) {
      const auto& keys = baked.octree().corner_keys(l);
      corners += keys.size();
      for (size_t r = 0; r < keys.size(); ++r) ASSERT_EQ(baked.code(l, r), initial_code(mc, l, keys[r])) << l << " " << r;
    }
    const size_t raw_codes = corners * static_cast<size_t>(mc.bits) / 8;
    const size_t snapshot = encode_map_delta(nullptr, 0, baked).size();
    const size_t raw_snapshot = encode_map_delta(nullptr, 0, baked, 3).size();
    // The format 3 snapshot packs every code; format 4's codes compress to (next to) nothing.
    EXPECT_GT(raw_snapshot - snapshot, raw_codes * 9 / 10) << snapshot << " of " << raw_snapshot;
    expect_identical(apply_map_delta(nullptr, encode_map_delta(nullptr, 0, baked), map.shared_model()), baked);
  }
}

// Rounding a binary16 to m mantissa bits against the nearest of all the values that have m bits, found by
// search over every finite pattern (ties to the even one, i.e. a zero bit at the last kept place).
TEST(DraftRows, HalfRoundingIsToNearestTiesToEven) {
  // The value of a magnitude pattern; 0x7c00 (infinity) stands for 2^16, the value past the largest finite.
  auto value = [](uint16_t p) { return p == 0x7c00 ? 65536.0 : static_cast<double>(half_to_float(p)); };
  for (const int m : {0, 2, 4, 7, 10}) {
    std::vector<uint16_t> kept;  // magnitudes whose dropped bits are zero, ascending (so by value), + 0x7c00
    for (uint32_t h = 0; h <= 0x7c00; ++h)
      if ((h & ((1u << (10 - m)) - 1)) == 0) kept.push_back(static_cast<uint16_t>(h));
    for (uint32_t h = 0; h < 0x10000; h += 7) {
      const uint16_t magnitude = h & 0x7fff;
      const uint16_t got = round_half_mantissa(static_cast<uint16_t>(h), m);
      if (magnitude >= 0x7c00) {
        EXPECT_EQ(got, h);
        continue;
      }
      const double x = value(magnitude);
      const auto hi = std::lower_bound(kept.begin(), kept.end(), magnitude);
      uint16_t nearest = *hi;
      if (*hi != magnitude) {
        const uint16_t up = *hi, down = *(hi - 1);
        const double du = value(up) - x, dd = x - value(down);
        const bool up_even = ((up >> (10 - m)) & 1u) == 0;
        nearest = du < dd || (du == dd && up_even) ? up : down;
      }
      // Rounding to infinity keeps the value as it is.
      const uint16_t want = nearest == 0x7c00 ? static_cast<uint16_t>(h) : static_cast<uint16_t>((h & 0x8000) | nearest);
      ASSERT_EQ(got, want) << std::hex << h << " m " << std::dec << m;
    }
  }
}

// A draft's rows: each component is the published value where that is at least as near the trained
// one as the rounded value, else the rounded value, whose dropped mantissa bits are zero; codes and
// leaves are the new map's; a delta against the published map rebuilds the draft bit for bit.
TEST(DraftRows, CoarsenedRowsKeepPublishedOrRoundedValues) {
  GrowingMap g(FeatureMode::kDnmap);
  const BakedMap v1 = g.step(0, 30);
  const BakedMap v2 = g.step(1, 30);
  const BakedMap first = coarsen_rows(nullptr, v1, 4);
  for (const float x : first.continuous())
    ASSERT_EQ(float_to_half(x) & 0x3f, 0) << x;  // 6 of 10 mantissa bits dropped
  const BakedMap draft = coarsen_rows(&first, v2, 4);
  const int D = v2.config().feature_dim;
  const auto& keys = v2.octree().corner_keys(0);
  size_t kept = 0, rounded = 0;
  for (size_t r = 0; r < keys.size(); ++r) {
    const uint32_t b = first.octree().find_corner(0, morton_decode(keys[r]));
    for (int d = 0; d < D; ++d) {
      const float x = v2.continuous()[r * D + d], got = draft.continuous()[r * D + d];
      const float q = half_to_float(round_half_mantissa(float_to_half(x), 4));
      if (b != FlatHashMap::kMissing) {
        const float p = first.continuous()[size_t{b} * D + d];
        const float want = std::abs(x - p) <= std::abs(x - q) ? p : q;
        ASSERT_EQ(got, want);
        (got == p ? kept : rounded) += 1;
      } else {
        ASSERT_EQ(got, q);
      }
    }
  }
  EXPECT_GT(kept, 0u);
  EXPECT_GT(rounded, 0u);
  for (int l = 0; l < v2.config().feature_levels; ++l)
    EXPECT_TRUE(std::equal(v2.packed_codes(l).begin(), v2.packed_codes(l).end(), draft.packed_codes(l).begin()));
  expect_identical(apply_map_delta(&first, encode_map_delta(&first, 1, draft), g.shared()), draft);
  EXPECT_LT(encode_map_delta(nullptr, 0, first).size(), encode_map_delta(nullptr, 0, v1).size());
  // With a tolerance, a held row whose every component moved by at most it stays the published row
  // whole (settle_onto's rule); the others follow the rule above.
  std::vector<float> moved;  // per held row, its largest move: the tolerance is their median
  for (size_t r = 0; r < keys.size(); ++r) {
    const uint32_t b = first.octree().find_corner(0, morton_decode(keys[r]));
    if (b == FlatHashMap::kMissing) continue;
    float m = 0.0f;
    for (int d = 0; d < D; ++d) m = std::max(m, std::abs(v2.continuous()[r * D + d] - first.continuous()[size_t{b} * D + d]));
    moved.push_back(m);
  }
  ASSERT_FALSE(moved.empty());
  std::nth_element(moved.begin(), moved.begin() + moved.size() / 2, moved.end());
  const float tol = moved[moved.size() / 2];
  const BakedMap settled = coarsen_rows(&first, v2, 4, tol);
  size_t whole = 0;
  for (size_t r = 0; r < keys.size(); ++r) {
    const uint32_t b = first.octree().find_corner(0, morton_decode(keys[r]));
    if (b == FlatHashMap::kMissing) continue;
    bool near = true;
    for (int d = 0; d < D; ++d) near = near && std::abs(v2.continuous()[r * D + d] - first.continuous()[size_t{b} * D + d]) <= tol;
    for (int d = 0; d < D; ++d) {
      const float x = v2.continuous()[r * D + d], p = first.continuous()[size_t{b} * D + d];
      const float q = half_to_float(round_half_mantissa(float_to_half(x), 4));
      ASSERT_EQ(settled.continuous()[r * D + d], near || std::abs(x - p) <= std::abs(x - q) ? p : q);
    }
    whole += near;
  }
  EXPECT_GT(whole, 0u);
  EXPECT_LT(encode_map_delta(&first, 1, settled).size(), encode_map_delta(&first, 1, draft).size());
  // 10 bits without a tolerance, or a mode without continuous rows: the map as it is.
  expect_identical(coarsen_rows(&first, v2, 10), v2);
  GrowingMap shine(FeatureMode::kShine);
  const BakedMap s1 = shine.step(0, 5);
  expect_identical(coarsen_rows(nullptr, s1, 2), s1);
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
