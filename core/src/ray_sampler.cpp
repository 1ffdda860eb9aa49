#include "dnmap/ray_sampler.hpp"

#include <cmath>

#include "dnmap/random.hpp"
#include "dnmap/voxel_filter.hpp"

namespace dnmap {

FreeSpaceMode parse_free_space_mode(const std::string& name) {
  if (name == "uniform") return FreeSpaceMode::kUniform;
  if (name == "depth_ratio") return FreeSpaceMode::kDepthRatio;
  throw Error("free-space mode '" + name + "' is not one of: uniform, depth_ratio");
}

std::string to_string(FreeSpaceMode mode) {
  return mode == FreeSpaceMode::kUniform ? "uniform" : "depth_ratio";
}

PreparedScan preprocess(const Scan& scan, const PreprocessConfig& config) {
  std::vector<Vec3f> kept;
  kept.reserve(scan.points.size());
  const float min_r2 = config.min_range * config.min_range, max_r2 = config.max_range * config.max_range;
  for (const Vec3f& p : scan.points) {
    const float r2 = p.squaredNorm();
    if (!p.allFinite() || r2 <= 1e-12f || r2 < min_r2 || r2 > max_r2 || p.z() < config.min_z) continue;
    kept.push_back(p);
  }
  PreparedScan out;
  out.frame = scan.frame;
  out.points = voxel_downsample(kept, config.voxel_size);
  const Eigen::Isometry3f pose = scan.pose.cast<float>();
  for (Vec3f& p : out.points) p = pose * p;
  out.origin = pose.translation();
  return out;
}

RaySampler::RaySampler(const SamplingConfig& config) : config_(config) {
  if (!(config.sigma > 0.0f)) throw Error("sampling: sigma must be > 0");
  if (config.surface_samples < 0 || config.free_samples < 0)
    throw Error("sampling: sample counts must be >= 0");
  if (config.free_mode == FreeSpaceMode::kDepthRatio &&
      !(config.begin_ratio >= 0.0f && config.begin_ratio < 1.0f))
    throw Error("sampling: begin_ratio must be in [0, 1)");
}

std::size_t RaySampler::sample(const PreparedScan& scan, SampleSet& out) const {
  const std::size_t per_ray = static_cast<std::size_t>(config_.surface_samples + config_.free_samples);
  const std::size_t base = out.size();
  const std::size_t n = scan.points.size();
  out.resize(base + n * per_ray);
  const float band = config_.band_sigmas * config_.sigma;
  const std::uint64_t seed = config_.seed ^ (static_cast<std::uint64_t>(scan.frame) << 40);
#pragma omp parallel for schedule(static)
  for (std::ptrdiff_t ii = 0; ii < static_cast<std::ptrdiff_t>(n); ++ii) {
    const auto i = static_cast<std::size_t>(ii);
    auto rng = SplitMix64::stream(seed, i);
    const Vec3f end = scan.points[i];
    const Vec3f ray = end - scan.origin;
    const float range = ray.norm();
    RaySample* slot = out.data() + base + i * per_ray;
    auto emit = [&](float displacement, bool near) {
      // Point at `displacement` metres past the end point along the ray: label = displacement.
      const Vec3f q = end + ray * (displacement / range);
      *slot++ = RaySample{q.x(), q.y(), q.z(), displacement, static_cast<uint8_t>(near ? 1 : 0)};
    };
    for (int k = 0; k < config_.surface_samples; ++k) emit((2.0f * rng.uniform() - 1.0f) * band, true);
    for (int k = 0; k < config_.free_samples; ++k) {
      float ratio;
      if (config_.free_mode == FreeSpaceMode::kUniform) {
        ratio = rng.uniform();  // in [0, 1): between the sensor and the end point
      } else {
        const float hi = 1.0f + config_.end_dist / range;
        ratio = config_.begin_ratio + rng.uniform() * (hi - config_.begin_ratio);
      }
      emit((ratio - 1.0f) * range, false);
    }
  }
  return n * per_ray;
}

}  // namespace dnmap
