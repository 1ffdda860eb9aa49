#pragma once
// Generated training scenes for benchmarks and tests: surface hits seen from sensor positions, turned into
// ray samples as the paper's data preparation does (Sec. 5.1; N_S near-surface samples within +-3s along
// the ray, N_F free-space samples between begin_ratio * range and range + end_distance).
#include <algorithm>
#include <cmath>
#include <random>
#include <span>
#include <vector>

#include "dnmap/sample.hpp"

namespace dnmap::synthetic {

struct Hit {
  Vec3f origin;
  Vec3f point;
};

struct RaySampling {
  int near_per_ray = 3;
  int free_per_ray = 6;
  float band = 0.15f;  // +-3 s for s = 0.05
  float begin_ratio = 0.5f;
  float end_distance = 1.0f;
};

inline SampleSet ray_samples(std::span<const Hit> hits, const RaySampling& opt, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u01(0.0f, 1.0f);
  SampleSet out;
  out.reserve(hits.size() * (opt.near_per_ray + opt.free_per_ray));
  for (const Hit& h : hits) {
    const Vec3f ray = h.point - h.origin;
    const float range = ray.norm();
    if (range < 1e-3f) continue;
    const Vec3f dir = ray / range;
    auto push = [&](float depth, bool near) {
      const Vec3f p = h.origin + dir * depth;
      RaySample r;
      r.x = p.x();
      r.y = p.y();
      r.z = p.z();
      r.sdf = depth - range;  // positive behind the surface
      r.near_surface = near ? 1 : 0;
      out.push_back(r);
    };
    for (int i = 0; i < opt.near_per_ray; ++i) push(range + opt.band * (2.0f * u01(rng) - 1.0f), true);
    const float hi = 1.0f + opt.end_distance / range;
    for (int i = 0; i < opt.free_per_ray; ++i)
      push(range * (opt.begin_ratio + (hi - opt.begin_ratio) * u01(rng)), false);
  }
  return out;
}

// Near-surface sample positions (what the octree is allocated from).
inline std::vector<Vec3f> near_points(const SampleSet& samples) {
  std::vector<Vec3f> pts;
  for (const auto& r : samples)
    if (r.near_surface) pts.push_back(r.position());
  return pts;
}

// A street: ground z = 0 over |x| <= half_length, |y| <= half_width, and building walls at y = +-half_width
// up to `height`, seen from sensors every 4 m along the x axis at z = 1.8 m.
inline std::vector<Hit> street_hits(float half_length, float half_width, float height, size_t n,
                                    uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u01(0.0f, 1.0f);
  const float ground = 4 * half_length * half_width, walls = 2 * 2 * half_length * height;
  std::vector<Hit> hits;
  hits.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    Vec3f p;
    const float x = half_length * (2 * u01(rng) - 1);
    if (u01(rng) * (ground + walls) < ground)
      p = Vec3f(x, half_width * (2 * u01(rng) - 1), 0.0f);
    else
      p = Vec3f(x, u01(rng) < 0.5f ? -half_width : half_width, height * u01(rng));
    const float sx =
        std::clamp(std::round(x / 4.0f) * 4.0f + 4.0f * (u01(rng) - 0.5f), -half_length, half_length);
    hits.push_back({Vec3f(sx, 0.0f, 1.8f), p});
  }
  return hits;
}

// A sphere of radius r at c seen from sensors on a ring of radius ring_radius at the sphere's height.
inline std::vector<Hit> sphere_hits(const Vec3f& c, float r, float ring_radius, size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> g(0.0f, 1.0f);
  std::uniform_real_distribution<float> u01(0.0f, 1.0f);
  std::vector<Hit> hits;
  while (hits.size() < n) {
    const float a = 6.2831853f * u01(rng);
    const Vec3f o = c + Vec3f(ring_radius * std::cos(a), ring_radius * std::sin(a), 0.0f);
    // One draw per statement: the order of a constructor's arguments is the compiler's (GCC draws z
    // first, clang x), and the scene must not depend on it. This is GCC's order, the tests' thresholds'.
    const float nz = g(rng), ny = g(rng), nx = g(rng);
    Vec3f nrm(nx, ny, nz);
    nrm.normalize();
    // Visible from o iff n . (o - p) > 0 with p = c + r n; keep away from grazing rays as well.
    if (nrm.dot(o - c) <= r + 0.2f * (o - c).norm()) continue;
    hits.push_back({o, c + r * nrm});
  }
  return hits;
}

}  // namespace dnmap::synthetic
