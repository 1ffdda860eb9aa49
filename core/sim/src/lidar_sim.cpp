#include "dnmap/sim/lidar_sim.hpp"

#include <cmath>
#include <numbers>

#include "dnmap/random.hpp"

namespace dnmap {
namespace {

// Counter-based randomness: a ray's draws come from its own stream keyed by (seed, scan, ray), so scans
// are reproducible whatever the thread count. Draw 0 decides dropout, draws 1-2 give the range noise.
struct RayNoise {
  double drop, gauss;
  RayNoise(uint64_t seed, uint64_t scan, uint64_t ray) {
    SplitMix64 s = SplitMix64::stream(SplitMix64::stream(seed, scan).next(), ray);
    drop = s.uniform_double();
    const double u1 = 1.0 - s.uniform_double(), u2 = s.uniform_double();             // u1 in (0, 1]
    gauss = std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);  // Box-Muller
  }
};

void check(bool ok, const std::string& field, const std::string& allowed) {
  if (!ok) throw Error("lidar config: " + field + " must be " + allowed);
}

}  // namespace

void LidarConfig::validate() const {
  check(beams >= 1 && beams <= 1024, "beams", "in [1, 1024]");
  check(columns >= 1 && columns <= 65535, "columns", "in [1, 65535]");
  check(std::isfinite(rate_hz) && rate_hz > 0.0, "rate_hz", "> 0");
  check(std::isfinite(max_range) && max_range > 0.0, "max_range", "> 0");
  check(std::isfinite(min_range) && min_range >= 0.0 && min_range < max_range, "min_range",
        "in [0, max_range)");
  check(std::isfinite(fov_up_deg) && std::isfinite(fov_down_deg) && fov_up_deg <= 90.0 &&
            fov_down_deg >= -90.0 && fov_down_deg <= fov_up_deg,
        "fov_up_deg/fov_down_deg", "within [-90, 90] with fov_down_deg <= fov_up_deg");
  check(elevations_deg.empty() || static_cast<int>(elevations_deg.size()) == beams, "elevations_deg",
        "empty or one value per beam (" + std::to_string(beams) + ")");
  for (double e : elevations_deg)
    check(std::isfinite(e) && std::abs(e) <= 90.0, "elevations_deg", "in [-90, 90]");
  check(std::isfinite(range_noise_sigma) && range_noise_sigma >= 0.0, "range_noise_sigma", ">= 0");
  check(std::isfinite(dropout) && dropout >= 0.0 && dropout <= 1.0, "dropout", "in [0, 1]");
}

std::vector<double> beam_elevations_deg(const LidarConfig& config) {
  if (!config.elevations_deg.empty()) return config.elevations_deg;
  const int n = config.beams;
  const double up = config.fov_up_deg, down = config.fov_down_deg, span = up - down;
  std::vector<double> el(n);
  if (n == 1) {
    el[0] = 0.5 * (up + down);
  } else if (n == 64) {
    // HDL-64E: 32 beams over +2.0..-8.33 deg, a 0.5 deg gap, 32 beams over -8.83..-24.9 deg;
    // the same proportions for another fov.
    const double upper_end = up - span * (10.33 / 26.9), lower_begin = up - span * (10.83 / 26.9);
    for (int i = 0; i < 32; ++i) {
      el[i] = up + (upper_end - up) * i / 31.0;
      el[32 + i] = lower_begin + (down - lower_begin) * i / 31.0;
    }
  } else {
    for (int i = 0; i < n; ++i) el[i] = up - span * i / (n - 1);
  }
  return el;
}

Pose interpolate_pose(const Pose& a, const Pose& b, double s) {
  const Eigen::Quaterniond qa(a.rotation()), qb(b.rotation());
  Pose p = Pose::Identity();
  p.linear() = qa.slerp(s, qb).toRotationMatrix();
  p.translation() = (1.0 - s) * a.translation() + s * b.translation();
  return p;
}

LidarSimulator::LidarSimulator(const Bvh& scene, LidarConfig config)
    : scene_(scene), config_(std::move(config)) {
  config_.validate();
  for (double e : beam_elevations_deg(config_)) {
    const double r = e * std::numbers::pi / 180.0;
    sin_el_.push_back(static_cast<float>(std::sin(r)));
    cos_el_.push_back(static_cast<float>(std::cos(r)));
  }
  for (int c = 0; c < config_.columns; ++c) {
    // Starts behind the sensor (azimuth pi) and turns clockwise, facing forward at mid-sweep.
    const double az = std::numbers::pi - 2.0 * std::numbers::pi * column_time_fraction(c);
    sin_az_.push_back(static_cast<float>(std::sin(az)));
    cos_az_.push_back(static_cast<float>(std::cos(az)));
  }
}

double LidarSimulator::column_time_fraction(int column) const {
  return (column + 0.5) / config_.columns;
}

Vec3f LidarSimulator::direction(int beam, int column) const {
  return {cos_el_[beam] * cos_az_[column], cos_el_[beam] * sin_az_[column], sin_el_[beam]};
}

LidarScan LidarSimulator::scan(const Pose& sweep_start, const Pose& sweep_end, uint64_t scan_index) const {
  const int beams = config_.beams, columns = config_.columns;
  const float max_range = static_cast<float>(config_.max_range),
              min_range = static_cast<float>(config_.min_range);
  std::vector<LidarPoint> slots(static_cast<size_t>(beams) * columns);
  std::vector<uint8_t> valid(slots.size(), 0);
  std::vector<int32_t> triangles(slots.size(), -1);
  std::vector<Vec3f> surface(slots.size());
  const bool noisy = config_.dropout > 0.0 || config_.range_noise_sigma > 0.0;

#pragma omp parallel for schedule(dynamic, 8)
  for (int c = 0; c < columns; ++c) {
    const Pose pose = config_.motion_distortion
                          ? interpolate_pose(sweep_start, sweep_end, column_time_fraction(c))
                          : sweep_start;
    const Eigen::Matrix3f rot = pose.rotation().cast<float>();
    const Vec3f origin = pose.translation().cast<float>();
    for (int b = 0; b < beams; ++b) {
      const size_t ray = static_cast<size_t>(c) * beams + b;
      const Vec3f local = direction(b, c);
      const Vec3f world = rot * local;
      const RayHit hit = scene_.intersect({origin, world}, max_range);
      if (!hit.hit() || hit.t < min_range) continue;
      double range = hit.t;
      if (noisy) {
        const RayNoise noise(config_.seed, scan_index, ray);
        if (noise.drop < config_.dropout) continue;
        range += config_.range_noise_sigma * noise.gauss;
      }
      if (range < min_range || range > max_range) continue;
      const Vec3f p = local * static_cast<float>(range);
      // Lambertian-like intensity: the cosine of the incidence angle, either side of the surface.
      const float reflectance = std::min(1.0f, std::abs(scene_.normal(hit.triangle).dot(world)));
      slots[ray] = {p.x(), p.y(), p.z(), reflectance};
      valid[ray] = 1;
      triangles[ray] = hit.triangle;
      surface[ray] = origin + world * hit.t;
    }
  }

  LidarScan out;
  size_t n = 0;
  for (uint8_t v : valid) n += v;
  out.points.reserve(n);
  out.beam.reserve(n);
  out.column.reserve(n);
  out.triangle.reserve(n);
  out.surface.reserve(n);
  for (size_t i = 0; i < slots.size(); ++i) {
    if (!valid[i]) continue;
    out.points.push_back(slots[i]);
    out.beam.push_back(static_cast<uint16_t>(i % beams));
    out.column.push_back(static_cast<uint16_t>(i / beams));
    out.triangle.push_back(triangles[i]);
    out.surface.push_back(surface[i]);
  }
  return out;
}

}  // namespace dnmap
