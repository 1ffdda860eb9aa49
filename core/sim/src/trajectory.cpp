#include "dnmap/sim/trajectory.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "dnmap/random.hpp"

namespace dnmap {
namespace {

constexpr double kStep = 0.05;  // metres between path samples

// The path runs on this far before the first scan and after the last one (at least half a second of
// driving), so that motion distortion has poses for sweeps of up to a second around every scan.
double lead_distance(const TrajectoryConfig& c) {
  return std::max(1.0, 0.5 * c.speed);
}
double path_needed(const TrajectoryConfig& c) {
  return 2.0 * lead_distance(c) + (c.scans - 1) * c.spacing + 1.0;
}

using Vec2d = Eigen::Vector2d;

Vec2d right_of(const Vec2d& d) {
  return {d.y(), -d.x()};
}

double wrap_angle(double a) {
  return std::remainder(a, 2.0 * std::numbers::pi);
}

// A path made of straight pieces and circular arcs, sampled by arc length.
class PathBuilder {
 public:
  void line(const Vec2d& a, const Vec2d& b) {
    const double len = (b - a).norm();
    if (len <= 0.0) return;
    const Vec2d d = (b - a) / len;
    pieces_.push_back({a, d, Vec2d::Zero(), 0.0, 0.0, 0.0, len});
  }
  // Arc around `centre` of radius r from angle a0, turning by `sweep` radians (> 0 counter-clockwise).
  void arc(const Vec2d& centre, double r, double a0, double sweep) {
    pieces_.push_back({Vec2d::Zero(), Vec2d::Zero(), centre, r, a0, sweep, r * std::abs(sweep)});
  }
  double length() const {
    double l = 0.0;
    for (const auto& p : pieces_) l += p.length;
    return l;
  }
  // x, y, heading at every kStep metres, with sensor height z.
  std::vector<Eigen::Vector4d> sample(double z) const {
    std::vector<Eigen::Vector4d> out;
    double offset = 0.0;  // arc length at the start of the current piece
    size_t k = 0;
    const double total = length();
    for (const auto& p : pieces_) {
      for (; k * kStep <= offset + p.length + 1e-9 && k * kStep <= total + 1e-9; ++k) {
        const double s = std::min(k * kStep - offset, p.length);
        if (p.radius == 0.0) {
          const Vec2d q = p.start + p.dir * s;
          out.emplace_back(q.x(), q.y(), std::atan2(p.dir.y(), p.dir.x()), z);
        } else {
          const double sign = p.sweep > 0 ? 1.0 : -1.0, a = p.a0 + sign * s / p.radius;
          const Vec2d q = p.centre + p.radius * Vec2d(std::cos(a), std::sin(a));
          out.emplace_back(q.x(), q.y(), wrap_angle(a + sign * std::numbers::pi / 2), z);
        }
      }
      offset += p.length;
    }
    return out;
  }

 private:
  struct Piece {
    Vec2d start, dir, centre;
    double radius, a0, sweep, length;
  };
  std::vector<Piece> pieces_;
};

void check(bool ok, const std::string& field, const std::string& allowed) {
  if (!ok) throw Error("trajectory config: " + field + " must be " + allowed);
}

}  // namespace

void TrajectoryConfig::validate() const {
  check(robots >= 1 && robots <= 64, "robots", "in [1, 64]");
  check(scans >= 1 && scans <= 1000000, "scans", "in [1, 1000000]");
  check(std::isfinite(spacing) && spacing > 0.0 && spacing <= 100.0, "spacing", "in (0, 100] m");
  check(std::isfinite(speed) && speed > 0.0 && speed <= 100.0, "speed", "in (0, 100] m/s");
  check(std::isfinite(sensor_height) && sensor_height >= 0.0 && sensor_height <= 50.0, "sensor_height",
        "in [0, 50] m");
  check(std::isfinite(lane_offset), "lane_offset", "finite");
  check(std::isfinite(turn_radius) && turn_radius > 0.0, "turn_radius", "> 0 m");
  check(std::isfinite(orbit_scale) && orbit_scale > 0.0 && orbit_scale <= 10.0, "orbit_scale", "in (0, 10]");
}

Trajectory::Trajectory(std::vector<Eigen::Vector4d> samples, double step, double speed)
    : samples_(std::move(samples)), step_(step), speed_(speed) {
  if (samples_.empty()) throw Error("Trajectory: no path samples");
  if (!(step > 0.0) || !(speed > 0.0)) throw Error("Trajectory: step and speed must be > 0");
}

Pose Trajectory::pose_at_distance(double s) const {
  s = std::clamp(s, 0.0, length());
  const size_t i = std::min(static_cast<size_t>(s / step_), samples_.size() - 1);
  const size_t j = std::min(i + 1, samples_.size() - 1);
  const double f = std::clamp(s / step_ - static_cast<double>(i), 0.0, 1.0);
  const Eigen::Vector4d &a = samples_[i], &b = samples_[j];
  const double yaw = a[2] + f * wrap_angle(b[2] - a[2]);
  Pose p = Pose::Identity();
  p.linear() = Eigen::AngleAxisd(yaw, Vec3d::UnitZ()).toRotationMatrix();
  p.translation() = Vec3d(a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[3] + f * (b[3] - a[3]));
  return p;
}

Pose Trajectory::pose_at(double time) const {
  return pose_at_distance(lead_ + speed_ * time);
}

void Trajectory::place_scans(int scans, double spacing, double lead) {
  lead_ = lead;
  times_.clear();
  poses_.clear();
  for (int i = 0; i < scans; ++i) {
    times_.push_back(i * spacing / speed_);
    poses_.push_back(pose_at_distance(lead + i * spacing));
  }
}

std::vector<Trajectory> street_trajectories(const StreetGrid& streets, const TrajectoryConfig& config) {
  config.validate();
  const int nx = static_cast<int>(streets.x_streets.size()), ny = static_cast<int>(streets.y_streets.size());
  if (nx < 2 || ny < 2) throw Error("street_trajectories: the grid needs at least 2 streets each way");
  const double lane = config.lane_offset >= 0.0
                          ? config.lane_offset
                          : streets.road_width / 6.0;  // mid driving lane beside a parking lane
  const double radius =
      std::min(config.turn_radius, 0.45 * std::min(streets.x_streets[1] - streets.x_streets[0],
                                                   streets.y_streets[1] - streets.y_streets[0]));
  const double lead = lead_distance(config), needed = path_needed(config);
  auto node = [&](int i, int j) { return Vec2d(streets.x_streets[i], streets.y_streets[j]); };
  const int dirs[4][2] = {{1, 0}, {0, 1}, {-1, 0}, {0, -1}};  // E, N, W, S (counter-clockwise)

  std::vector<Trajectory> out;
  for (int k = 0; k < config.robots; ++k) {
    SplitMix64 rng = SplitMix64::stream(config.seed, static_cast<uint64_t>(k));
    // Robots 0..3 cross along the middle row or column from the W, E, S, N ends; further robots use
    // the neighbouring streets.
    const int side = k % 4, shift = k / 4;
    int i, j, dir;
    switch (side) {
      case 0:
        i = 0, j = (ny / 2 + shift) % ny, dir = 0;
        break;
      case 1:
        i = nx - 1, j = (ny / 2 + shift) % ny, dir = 2;
        break;
      case 2:
        i = (nx / 2 + shift) % nx, j = 0, dir = 1;
        break;
      default:
        i = (nx / 2 + shift) % nx, j = ny - 1, dir = 3;
        break;
    }
    std::vector<std::pair<Vec2d, int>> route = {{node(i, j), dir}};  // node and the heading leaving it
    bool crossing = true;  // straight on until the far side of the city
    double approx = 0.0;   // a lower bound of the lane path's length so far
    while (approx < needed) {
      const int ni = i + dirs[dir][0], nj = j + dirs[dir][1];
      approx += (node(ni, nj) - node(i, j)).norm();
      i = ni;
      j = nj;
      std::vector<int> options;
      for (int turn : {0, 1, 3}) {  // straight, left, right; never back
        const int d = (dir + turn) % 4, ti = i + dirs[d][0], tj = j + dirs[d][1];
        if (ti >= 0 && ti < nx && tj >= 0 && tj < ny) options.push_back(d);
      }
      const bool can_go_straight = options.front() == dir;
      if (crossing && can_go_straight) {
        route.emplace_back(node(i, j), dir);
        continue;
      }
      crossing = false;
      const int before = dir;
      dir = options[rng.next() % options.size()];
      // In the lane a turn cuts at most 2 * lane off the corner (a right turn), the arc less than 2 * radius.
      if (dir != before) approx -= 2.0 * lane + 2.0 * radius;
      route.emplace_back(node(i, j), dir);
    }

    // Keep right: offset every leg, then round each 90-degree corner with a quarter circle.
    PathBuilder path;
    const Vec2d d0(dirs[route[0].second][0], dirs[route[0].second][1]);
    Vec2d cursor = route[0].first + right_of(d0) * lane;
    for (size_t r = 1; r < route.size(); ++r) {
      const Vec2d din(dirs[route[r - 1].second][0], dirs[route[r - 1].second][1]);
      const Vec2d dout(dirs[route[r].second][0], dirs[route[r].second][1]);
      const Vec2d& c = route[r].first;
      if (din == dout) continue;  // straight through: the leg goes on
      const Vec2d corner = c + right_of(din) * lane + right_of(dout) * lane;
      const Vec2d t1 = corner - din * radius, centre = t1 + dout * radius;
      path.line(cursor, t1);
      const double a0 = std::atan2(t1.y() - centre.y(), t1.x() - centre.x());
      const double cross = din.x() * dout.y() - din.y() * dout.x();  // > 0: a left turn
      path.arc(centre, radius, a0, cross > 0 ? std::numbers::pi / 2 : -std::numbers::pi / 2);
      cursor = corner + dout * radius;
    }
    const Vec2d dl(dirs[route.back().second][0], dirs[route.back().second][1]);
    path.line(cursor, route.back().first + right_of(dl) * lane);
    Trajectory t(path.sample(config.sensor_height), kStep, config.speed);
    if (t.length() < needed - 1e-6)
      throw Error("street_trajectories: planned path too short (internal error)");
    t.place_scans(config.scans, config.spacing, lead);
    out.push_back(std::move(t));
  }
  return out;
}

std::vector<Trajectory> orbit_trajectories(const Bvh& scene, const TrajectoryConfig& config) {
  config.validate();
  const Aabb& box = scene.bounds();
  if (box.empty()) throw Error("orbit_trajectories: the scene is empty");
  const Vec3d lo = box.min.cast<double>(), hi = box.max.cast<double>();
  const Vec2d centre = 0.5 * (lo + hi).head<2>();
  const double ax = std::max(3.0, config.orbit_scale * 0.5 * (hi.x() - lo.x()));
  const double ay = std::max(3.0, config.orbit_scale * 0.5 * (hi.y() - lo.y()));
  // The ellipse sampled finely, then re-sampled by arc length.
  const int n = 20000;
  std::vector<Vec2d> ring(n + 1);
  std::vector<double> arc(n + 1, 0.0);
  for (int i = 0; i <= n; ++i) {
    const double a = 2.0 * std::numbers::pi * i / n;
    ring[i] = centre + Vec2d(ax * std::cos(a), ay * std::sin(a));
    if (i > 0) arc[i] = arc[i - 1] + (ring[i] - ring[i - 1]).norm();
  }
  const double circumference = arc[n];
  const double lead = lead_distance(config), needed = path_needed(config);
  const int samples = static_cast<int>(std::ceil(needed / kStep)) + 1;

  // Ground under a point: the lowest structure near the bottom of the scene, else the scene's floor.
  auto ground = [&](const Vec2d& p) {
    const Ray down{Vec3f(static_cast<float>(p.x()), static_cast<float>(p.y()), box.max.z() + 1.0f),
                   -Vec3f::UnitZ()};
    const RayHit h = scene.intersect(down);
    const double z = h.hit() ? box.max.z() + 1.0 - h.t : lo.z();
    return z < lo.z() + 3.0 ? z : lo.z();
  };

  std::vector<Trajectory> out;
  for (int k = 0; k < config.robots; ++k) {
    const double phase = circumference * k / config.robots;
    const double sense = k % 2 == 0 ? 1.0 : -1.0;  // alternate robots drive the other way round
    std::vector<Eigen::Vector4d> pts(samples);
    std::vector<double> zs(samples);
    for (int s = 0; s < samples; ++s) {
      double u = std::fmod(phase + sense * s * kStep, circumference);
      if (u < 0) u += circumference;
      const size_t idx = std::min<size_t>(std::upper_bound(arc.begin(), arc.end(), u) - arc.begin(), n) - 1;
      const double f = (u - arc[idx]) / std::max(1e-12, arc[idx + 1] - arc[idx]);
      const Vec2d p = ring[idx] + f * (ring[idx + 1] - ring[idx]);
      const Vec2d d = sense * (ring[idx + 1] - ring[idx]);
      pts[s] = {p.x(), p.y(), std::atan2(d.y(), d.x()), 0.0};
      zs[s] = ground(p);
    }
    // Smooth the ground over +-2 m so that the sensor does not jump over small objects.
    const int w = static_cast<int>(2.0 / kStep);
    for (int s = 0; s < samples; ++s) {
      double sum = 0.0;
      int cnt = 0;
      for (int q = std::max(0, s - w); q <= std::min(samples - 1, s + w); ++q, ++cnt) sum += zs[q];
      pts[s][3] = sum / cnt + config.sensor_height;
    }
    Trajectory t(std::move(pts), kStep, config.speed);
    t.place_scans(config.scans, config.spacing, lead);
    out.push_back(std::move(t));
  }
  return out;
}

}  // namespace dnmap
