// Bake (codes bit for bit, SDF to float tolerance), the .dnm file (round trip, compactness, corruption) and
// the shared model file.
#include <gtest/gtest.h>

#include <unistd.h>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>

#include "../../core/bench/synthetic_scene.hpp"
#include "dnmap/baked_map.hpp"
#include "dnmap/crc32c.hpp"
#include "dnmap/half.hpp"
#include "dnmap/morton.hpp"
#include "dnmap/trainer.hpp"

namespace dnmap {
namespace {

struct Trained {
  std::unique_ptr<NeuralMap> map;
  std::vector<Vec3f> probes;
};

Trained trained_map(FeatureMode mode, int bits, int iterations = 10, bool street = false,
                    Interpolation interpolation = Interpolation::kTrilinear) {
  ModelConfig mc;
  mc.mode = mode;
  mc.bits = bits;
  mc.interpolation = interpolation;
  Trained t;
  t.map = std::make_unique<NeuralMap>(mc);
  const auto hits = street ? synthetic::street_hits(20.0f, 5.0f, 4.0f, 20000, 3)
                           : synthetic::sphere_hits(Vec3f(0.1f, 0.2f, -0.3f), 1.0f, 3.0f, 3000, 3);
  const SampleSet samples = synthetic::ray_samples(hits, {}, 1);
  t.map->allocate(synthetic::near_points(samples));
  TrainConfig tc;
  tc.batch = 1024;
  Trainer trainer(*t.map, tc);
  trainer.set_samples(samples);
  trainer.train(iterations);
  for (size_t i = 0; i < samples.size(); i += 13) t.probes.push_back(samples[i].position());
  return t;
}

void expect_same_answers(const SdfField& a, const SdfField& b, const std::vector<Vec3f>& pts, float tol) {
  std::vector<float> sa(pts.size()), sb(pts.size());
  std::vector<Vec3f> ga(pts.size()), gb(pts.size());
  std::vector<uint8_t> oa(pts.size()), ob(pts.size());
  a.query_gradient(pts, sa, ga, oa);
  b.query_gradient(pts, sb, gb, ob);
  for (size_t i = 0; i < pts.size(); ++i) {
    ASSERT_EQ(oa[i], ob[i]);
    ASSERT_NEAR(sa[i], sb[i], tol) << "point " << i;
    ASSERT_NEAR((ga[i] - gb[i]).norm(), 0.0f, 20 * tol) << "point " << i;
  }
}

class BakeTest : public ::testing::TestWithParam<std::pair<FeatureMode, int>> {};

TEST_P(BakeTest, CodesBitForBitAndSameSdf) {
  const auto [mode, bits] = GetParam();
  Trained t = trained_map(mode, bits);
  const NeuralMap& map = *t.map;
  const BakedMap baked = bake(map);
  const int W = map.config().table_width();
  for (int l = 0; l < map.config().feature_levels; ++l) {
    ASSERT_EQ(baked.octree().num_corners(l), map.num_corners(l));
    ASSERT_EQ(baked.octree().num_voxels(l), map.num_voxels(l));
    for (size_t r = 0; r < baked.octree().num_corners(l); ++r) {
      const uint32_t src = map.octree().find_corner(l, morton_decode(baked.octree().corner_keys(l)[r]));
      ASSERT_NE(src, FlatHashMap::kMissing);
      const float* v = map.table(l).data() + static_cast<size_t>(src) * W;
      if (mode == FeatureMode::kShine) {
        for (int d = 0; d < W; ++d) ASSERT_EQ(baked.features(l)[r * W + d], v[d]);
      } else if (mode == FeatureMode::kVq) {
        ASSERT_EQ(baked.code(l, r), static_cast<uint32_t>(std::max_element(v, v + W) - v));
      } else {
        uint32_t c = 0;
        for (int j = 0; j < bits; ++j) c |= (v[j] > 0 ? 1u : 0u) << j;
        ASSERT_EQ(baked.code(l, r), c);
      }
    }
  }
  if (mode != FeatureMode::kVq) {
    // The baked map holds the continuous embeddings at half precision: compare with the trainable map
    // rounded the same way (else a probe near a ReLU kink of the decoder may see another one-sided
    // gradient, whatever the interpolation).
    NeuralMap rounded = map;
    for (auto& g : rounded.parameters())
      if (g.name == "continuous" && map.config().half_continuous)
        for (float& v : g.values) v = round_to_half(v);
    expect_same_answers(rounded, baked, t.probes, 2e-5f);
  } else {
    // vq trains with the softmax mixture and bakes the argmax: a map with (near) one-hot logits agrees.
    NeuralMap hard = map;
    for (auto& g : hard.parameters())
      if (g.row_width > 0)
        for (size_t r = 0; r < g.values.size() / W; ++r) {
          float* v = g.values.data() + r * W;
          const auto best = std::max_element(v, v + W) - v;
          for (int i = 0; i < W; ++i) v[i] = i == best ? 40.0f : -40.0f;
        }
    expect_same_answers(hard, baked, t.probes, 1e-4f);
  }
}

INSTANTIATE_TEST_SUITE_P(Modes, BakeTest,
                         ::testing::Values(std::pair{FeatureMode::kDnmap, 8},
                                           std::pair{FeatureMode::kDnmap, 4},
                                           std::pair{FeatureMode::kDnmapDiscrete, 6},
                                           std::pair{FeatureMode::kDecompositionNaive, 6},
                                           std::pair{FeatureMode::kShine, 8}, std::pair{FeatureMode::kVq, 4},
                                           std::pair{FeatureMode::kDnmap, 16},
                                           std::pair{FeatureMode::kDnmap, 1}));

TEST(MapFile, RoundTripIsIdentical) {
  Trained t = trained_map(FeatureMode::kDnmap, 6);
  const BakedMap baked = bake(*t.map);
  const auto path =
      std::filesystem::temp_directory_path() / ("dnmap_roundtrip_" + std::to_string(::getpid()) + ".dnm");
  save_map(path, baked);
  const BakedMap loaded = load_map(path);
  std::filesystem::remove(path);
  const int L = baked.config().feature_levels;
  for (int l = 0; l < L; ++l) {
    EXPECT_EQ(loaded.octree().voxel_keys(l), baked.octree().voxel_keys(l));
    EXPECT_EQ(loaded.octree().corner_keys(l), baked.octree().corner_keys(l));
    EXPECT_TRUE(std::ranges::equal(loaded.packed_codes(l), baked.packed_codes(l)));
    EXPECT_TRUE(std::ranges::equal(loaded.offsets(l), baked.offsets(l)));
    EXPECT_TRUE(std::ranges::equal(loaded.bias(l), baked.bias(l)));
  }
  EXPECT_TRUE(std::ranges::equal(loaded.continuous(), baked.continuous()));
  EXPECT_TRUE(std::ranges::equal(loaded.decoder(), baked.decoder()));
  expect_same_answers(baked, loaded, t.probes, 0.0f);
  EXPECT_EQ(encode_map(loaded), encode_map(baked));
}

TEST(MapFile, SmallerThanThePapersTotal) {
  for (FeatureMode mode : {FeatureMode::kDnmap, FeatureMode::kShine}) {
    Trained t = trained_map(mode, 8, 1, true);
    const StorageBreakdown s = storage(bake(*t.map));
    std::printf("%s: rep %zu B, paper total %zu B, our file %zu B (%zu voxels, %zu corners)\n",
                feature_mode_name(mode), s.rep_bytes, s.total_bytes, s.own_bytes, s.voxels, s.corners);
    const size_t D = 8, B = 8, L = 3;
    if (mode == FeatureMode::kDnmap) {
      size_t codes = 0;
      for (size_t l = 0; l < L; ++l) codes += (t.map->num_corners(l) * B + 7) / 8;
      EXPECT_EQ(s.code_bytes, codes);
      EXPECT_EQ(s.component_bytes, L * (B + 1) * D * 4);
      EXPECT_EQ(s.continuous_bytes, t.map->num_corners(0) * D * 4);
    } else {
      EXPECT_EQ(s.feature_bytes, s.corners * D * 4);
    }
    EXPECT_EQ(s.total_bytes, s.rep_bytes + 8 * s.voxels);
    EXPECT_LT(s.own_bytes, s.total_bytes) << feature_mode_name(mode);
  }
}

TEST(MapFile, TruncatedOrCorruptDataIsRejected) {
  Trained t = trained_map(FeatureMode::kDnmap, 4, 1);
  const std::vector<uint8_t> good = encode_map(bake(*t.map));
  ASSERT_NO_THROW(decode_map(good));
  for (size_t n : {size_t{0}, size_t{3}, size_t{10}, size_t{20}, good.size() / 2, good.size() - 1}) {
    std::vector<uint8_t> cut(good.begin(), good.begin() + n);
    EXPECT_THROW(decode_map(cut), Error) << "truncated to " << n;
  }
  std::mt19937 rng(1);
  for (int i = 0; i < 200; ++i) {
    std::vector<uint8_t> bad = good;
    bad[rng() % bad.size()] ^= static_cast<uint8_t>(1u << (rng() % 8));
    EXPECT_THROW(decode_map(bad), Error) << "flip " << i;
  }
  std::vector<uint8_t> longer = good;
  longer.push_back(0);
  EXPECT_THROW(decode_map(longer), Error);
  try {
    std::vector<uint8_t> bad = good;
    bad[4] = 9;  // format version
    decode_map(bad);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("version"), std::string::npos);
  }
  EXPECT_THROW(load_map("/nonexistent/map.dnm"), Error);
}

// A body whose checksum is right but whose contents are inconsistent must still be rejected cleanly.
TEST(MapFile, ConsistentChecksumButBadBodyIsRejected) {
  Trained t = trained_map(FeatureMode::kDnmap, 4, 1);
  const std::vector<uint8_t> good = encode_map(bake(*t.map));
  std::mt19937 rng(2);
  int rejected = 0;
  for (int i = 0; i < 100; ++i) {
    std::vector<uint8_t> bad = good;
    bad[20 + rng() % 40] ^= static_cast<uint8_t>(1u << (rng() % 8));  // config and octree header
    const uint32_t crc = crc32c({bad.data() + 20, bad.size() - 20});
    std::memcpy(bad.data() + 16, &crc, 4);
    try {
      decode_map(bad);
    } catch (const Error&) {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 50);  // the rest decode to a different but well-formed map
}

// The bytes of an older format: the same file without the one-byte field at `offset` (from the start of
// the file), under `version`, with the body length and checksum made consistent again.
std::vector<uint8_t> without_field(const std::vector<uint8_t>& bytes, size_t offset, uint32_t version) {
  std::vector<uint8_t> old = bytes;
  old.erase(old.begin() + static_cast<std::ptrdiff_t>(offset));
  std::memcpy(old.data() + 4, &version, 4);
  const uint64_t body = old.size() - 20;
  std::memcpy(old.data() + 8, &body, 8);
  const uint32_t crc = crc32c({old.data() + 20, old.size() - 20});
  std::memcpy(old.data() + 16, &crc, 4);
  return old;
}

TEST(MapFile, InterpolationIsRecordedAndVersion2ReadsAsSmoothstep) {
  Trained smooth = trained_map(FeatureMode::kDnmap, 8, 10, false, Interpolation::kSmoothstep);
  Trained tri = trained_map(FeatureMode::kDnmap, 8, 10, false, Interpolation::kTrilinear);
  const BakedMap bs = bake(*smooth.map), bt = bake(*tri.map);
  EXPECT_EQ(decode_map(encode_map(bs)).config().interpolation, Interpolation::kSmoothstep);
  EXPECT_EQ(decode_map(encode_map(bt)).config().interpolation, Interpolation::kTrilinear);
  expect_same_answers(bs, decode_map(encode_map(bs)), smooth.probes, 0.0f);
  // Version 2 (no interpolation byte: config byte 24 of the body, file offset 44) was all smoothstep.
  const std::vector<uint8_t> v3 = encode_map(bs);
  ASSERT_EQ(v3[44], static_cast<uint8_t>(Interpolation::kSmoothstep));
  const BakedMap old = decode_map(without_field(v3, 44, 2));
  EXPECT_EQ(old.config().interpolation, Interpolation::kSmoothstep);
  expect_same_answers(bs, old, smooth.probes, 0.0f);
  // The byte decides the field: the trilinear map read as smoothstep answers differently.
  std::vector<uint8_t> relabelled = encode_map(bt);
  relabelled[44] = static_cast<uint8_t>(Interpolation::kSmoothstep);
  const uint32_t crc = crc32c({relabelled.data() + 20, relabelled.size() - 20});
  std::memcpy(relabelled.data() + 16, &crc, 4);
  std::vector<float> a(tri.probes.size()), b(tri.probes.size());
  std::vector<uint8_t> oa(a.size()), ob(b.size());
  bt.query(tri.probes, a, oa);
  decode_map(relabelled).query(tri.probes, b, ob);
  EXPECT_NE(a, b);
  relabelled[44] = 2;  // no such interpolation
  const uint32_t crc2 = crc32c({relabelled.data() + 20, relabelled.size() - 20});
  std::memcpy(relabelled.data() + 16, &crc2, 4);
  EXPECT_THROW(decode_map(relabelled), Error);
}

TEST(SharedModel, InterpolationMustMatchAndVersion1ReadsAsSmoothstep) {
  Trained a = trained_map(FeatureMode::kDnmap, 8, 5, false, Interpolation::kSmoothstep);
  const SharedModel s = a.map->shared_model();
  EXPECT_EQ(SharedModel::decode(s.encode()).interpolation, Interpolation::kSmoothstep);
  ModelConfig mc;  // trilinear, the default
  NeuralMap tri(mc);
  EXPECT_THROW(tri.set_shared_model(s), Error);
  mc.interpolation = Interpolation::kSmoothstep;
  NeuralMap smooth(mc);
  smooth.set_shared_model(s);
  EXPECT_TRUE(std::ranges::equal(smooth.decoder(), a.map->decoder()));
  // Version 1 had no interpolation byte (body byte 6, after hidden_dim; file offset 26).
  const SharedModel old = SharedModel::decode(without_field(s.encode(), 26, 1));
  EXPECT_EQ(old.interpolation, Interpolation::kSmoothstep);
  EXPECT_EQ(old.decoder, s.decoder);
  EXPECT_EQ(old.components, s.components);
}

TEST(SharedModel, RoundTripAndMismatch) {
  Trained a = trained_map(FeatureMode::kDnmap, 8, 5);
  const SharedModel s = a.map->shared_model();
  const SharedModel back = SharedModel::decode(s.encode());
  EXPECT_EQ(back.decoder, s.decoder);
  EXPECT_EQ(back.components, s.components);
  ModelConfig mc;
  mc.seed = 99;
  NeuralMap other(mc);
  other.set_shared_model(back);
  EXPECT_TRUE(std::ranges::equal(other.decoder(), a.map->decoder()));
  mc.bits = 6;
  NeuralMap wrong(mc);
  EXPECT_THROW(wrong.set_shared_model(back), Error);
  const std::vector<uint8_t> bytes = s.encode();
  ASSERT_GT(bytes.size(), 5u);
  const std::vector<uint8_t> cut(bytes.begin(), bytes.end() - 5);
  EXPECT_THROW(SharedModel::decode(cut), Error);
  const auto path =
      std::filesystem::temp_directory_path() / ("dnmap_shared_" + std::to_string(::getpid()) + ".dns");
  save_shared_model(path, s);
  EXPECT_EQ(load_shared_model(path).decoder, s.decoder);
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace dnmap
