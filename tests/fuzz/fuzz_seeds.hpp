#pragma once
// Real encodings for the fuzzers: small maps of every feature mode (untrained: allocated around a few
// dozen points on a sphere, parameters as initialised, baked), their .dnm files, snapshots and deltas,
// shared models and tile envelopes. A fuzzer writes them as its seed corpus when DNMAP_FUZZ_SEEDS names
// a folder (deploy/fuzz.sh does, before fuzzing), and uses them as the bases its inputs apply to.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "dnmap/baked_map.hpp"
#include "dnmap/neural_map.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"

namespace dnmap::fuzz {

inline std::vector<Vec3f> sphere(int n, float radius, Vec3f centre) {
  std::vector<Vec3f> p;
  for (int i = 0; i < n; ++i) {
    const float t = 2.399963f * static_cast<float>(i);  // golden angle
    const float z = 1.0f - 2.0f * (static_cast<float>(i) + 0.5f) / static_cast<float>(n);
    const float r = std::sqrt(1.0f - z * z);
    p.push_back(centre + radius * Vec3f(r * std::cos(t), r * std::sin(t), z));
  }
  return p;
}

struct Versions {
  ModelConfig config;
  SharedModel shared;
  BakedMap v1, v2;  // v2 extends v1
};

inline Versions versions(FeatureMode mode, int bits = 4) {
  Versions v;
  v.config.mode = mode;
  v.config.bits = bits;
  NeuralMap map(v.config);
  v.shared = map.shared_model();
  map.allocate(sphere(60, 0.5f, Vec3f(0.1f, 0.2f, -0.3f)));
  v.v1 = bake(map);
  map.allocate(sphere(30, 0.3f, Vec3f(0.9f, 0.2f, -0.3f)));
  v.v2 = bake(map);
  return v;
}

inline const std::vector<Versions>& all_versions() {
  static const std::vector<Versions> v = [] {
    std::vector<Versions> out;
    for (FeatureMode m : {FeatureMode::kDnmap, FeatureMode::kDnmapDiscrete, FeatureMode::kShine, FeatureMode::kVq})
      out.push_back(versions(m, m == FeatureMode::kVq ? 3 : 4));
    return out;
  }();
  return v;
}

// Writes `seeds` into $DNMAP_FUZZ_SEEDS and exits, when it is set.
inline void write_seeds_if_asked(const std::vector<std::vector<uint8_t>>& seeds, const char* name) {
  const char* dir = std::getenv("DNMAP_FUZZ_SEEDS");
  if (!dir) return;
  std::filesystem::create_directories(dir);
  for (size_t i = 0; i < seeds.size(); ++i) {
    std::ofstream f(std::filesystem::path(dir) / (std::string(name) + "_seed_" + std::to_string(i)), std::ios::binary);
    f.write(reinterpret_cast<const char*>(seeds[i].data()), static_cast<std::streamsize>(seeds[i].size()));
  }
  std::printf("%zu seeds written to %s\n", seeds.size(), dir);
  std::exit(0);
}

}  // namespace dnmap::fuzz
