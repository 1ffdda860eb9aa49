#include "dnmap/model_config.hpp"

#include <cmath>
#include <sstream>

#include "dnmap/random.hpp"
#include "dnmap/types.hpp"

namespace dnmap {

namespace {
struct ModeName {
  FeatureMode mode;
  const char* name;
};
constexpr ModeName kModeNames[] = {{FeatureMode::kDnmap, "dnmap"},
                                   {FeatureMode::kDnmapDiscrete, "dnmap-discrete"},
                                   {FeatureMode::kShine, "shine"},
                                   {FeatureMode::kVq, "vq"},
                                   {FeatureMode::kDecompositionNaive, "decomposition-naive"}};

template <typename T>
void require(bool ok, const char* field, T value, const char* range) {
  if (ok) return;
  std::ostringstream msg;
  msg << "model config: " << field << " = " << value << " is invalid (allowed: " << range << ")";
  throw Error(msg.str());
}
}  // namespace

FeatureMode parse_feature_mode(std::string_view name) {
  for (const auto& m : kModeNames)
    if (name == m.name) return m.mode;
  throw Error("unknown feature mode '" + std::string(name) +
              "' (allowed: dnmap, dnmap-discrete, shine, vq, decomposition-naive)");
}

const char* feature_mode_name(FeatureMode mode) {
  for (const auto& m : kModeNames)
    if (m.mode == mode) return m.name;
  return "unknown";
}

Interpolation parse_interpolation(std::string_view name) {
  if (name == "trilinear") return Interpolation::kTrilinear;
  if (name == "smoothstep") return Interpolation::kSmoothstep;
  throw Error("unknown interpolation '" + std::string(name) + "' (allowed: trilinear, smoothstep)");
}

const char* interpolation_name(Interpolation interpolation) {
  switch (interpolation) {
    case Interpolation::kTrilinear:
      return "trilinear";
    case Interpolation::kSmoothstep:
      return "smoothstep";
  }
  return "unknown";
}

void ModelConfig::validate() const {
  require(std::isfinite(leaf_size) && leaf_size >= 0.01f && leaf_size <= 100.0f, "leaf_size", leaf_size,
          "0.01 .. 100 m");
  require(feature_levels >= 1 && feature_levels <= 8, "feature_levels", feature_levels, "1 .. 8");
  require(feature_dim >= 1 && feature_dim <= 64, "feature_dim", feature_dim, "1 .. 64");
  require(bits >= 1 && bits <= 16, "bits", bits, "1 .. 16");
  if (mode == FeatureMode::kVq) require(bits <= 12, "bits", bits, "1 .. 12 for mode vq");
  require(static_cast<int>(mode) <= 4, "mode", static_cast<int>(mode),
          "dnmap, dnmap-discrete, shine, vq, decomposition-naive");
  require(hidden_dim >= 1 && hidden_dim <= 256, "hidden_dim", hidden_dim, "1 .. 256");
  require(std::isfinite(sigma) && sigma > 0.0f && sigma <= 10.0f, "sigma", sigma, "(0, 10] m");
  require(interpolation == Interpolation::kTrilinear || interpolation == Interpolation::kSmoothstep,
          "interpolation", static_cast<int>(interpolation), "trilinear, smoothstep");
}

int ModelConfig::table_width() const {
  switch (mode) {
    case FeatureMode::kShine:
      return feature_dim;
    case FeatureMode::kVq:
      return 1 << bits;
    default:
      return bits;
  }
}

int ModelConfig::component_size() const {
  switch (mode) {
    case FeatureMode::kShine:
      return 0;
    case FeatureMode::kVq:
      return (1 << bits) * feature_dim;
    case FeatureMode::kDecompositionNaive:
      return feature_dim * bits + feature_dim;
    default:
      return feature_dim * 2 * bits + feature_dim;
  }
}


uint32_t initial_code(const ModelConfig& config, int level, uint64_t corner_key) {
  if (!config.has_codes() || config.mode == FeatureMode::kVq) return 0;
  const uint64_t h =
      splitmix64(splitmix64(corner_key + 0x9E3779B97F4A7C15ull * static_cast<uint64_t>(level + 1)) ^ config.seed);
  return static_cast<uint32_t>(h & ((uint64_t{1} << config.bits) - 1));
}

}  // namespace dnmap
