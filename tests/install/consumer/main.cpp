// Out-of-tree use of the installed SDK: publish submaps of a flat ground seen from a robot, follow the
// tile the server trains for it, and query the SDF against the plane (the oracle: signed height above it).
// Usage: dnmap_consumer VENDOR DOMAIN. Exit 0 when every check holds.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "dnmap/client/submap_publisher.hpp"
#include "dnmap/client/tile_follower.hpp"
#include "dnmap/transport/transport.hpp"

namespace {

using namespace std::chrono_literals;

int failures = 0;
void check(bool ok, const std::string& what) {
  std::printf("%s: %s\n", ok ? "ok" : "FAILED", what.c_str());
  if (!ok) ++failures;
}

// A ground plane z = 0 seen by a sensor 1.8 m above (x0, y0): rings of points on the plane, in the
// sensor's frame (the submap's pose is the sensor's pose in the world).
dnmap::Submap ground_scan(uint64_t seq, float x0, float y0) {
  dnmap::Submap s;
  s.sequence = seq;
  s.stamp = static_cast<double>(seq);
  s.frame_id = "lidar";
  s.position = Eigen::Vector3d(x0, y0, 1.8);
  s.orientation = Eigen::Quaterniond::Identity();
  for (float r = 2.0f; r <= 14.0f; r += 0.25f)
    for (int k = 0; k < 360; ++k) {
      const float a = static_cast<float>(k) * 3.14159265f / 180.0f;
      s.points.emplace_back(r * std::cos(a), r * std::sin(a), -1.8f);
    }
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: dnmap_consumer VENDOR DOMAIN\n");
    return 2;
  }
  namespace tr = dnmap::transport;
  const std::string profiles = tr::default_profile_dir();
  // The installed library finds the profiles installed beside it, not in a source tree.
  check(profiles == std::string(DNMAP_DATA_DIR) + "/dds", "profiles from the install: " + profiles);
  auto participant = tr::Participant::create(tr::loopback_config(tr::parse_vendor(argv[1]), std::stoi(argv[2]),
                                                                   profiles));

  const dnmap::RegionGrid grid(50.0, 3.0);  // the server's regions.size and regions.margin
  dnmap::client::TileFollower follower(*participant, grid);
  dnmap::client::SubmapPublisher robot(*participant, "consumer");
  for (uint64_t seq = 0; seq < 3; ++seq) robot.publish(ground_scan(seq, 20.0f + 2.0f * seq, 25.0f));
  check(robot.wait_all_answered(60s), "every submap answered");
  check(robot.stats().accepted == 3, "3 submaps accepted (" + std::to_string(robot.stats().accepted) + ")");

  const dnmap::RegionKey key = grid.key_of(22.0, 25.0);
  const bool got = follower.wait_until(
      [&](const dnmap::client::FollowStats&) { return follower.tiles().snapshot()->count(key) == 1; }, 90s);
  check(got, "the tile of region (" + std::to_string(key.x) + ", " + std::to_string(key.y) + ") arrived");
  if (!got) return 1;

  // Inside the observed ring (4-10 m from the sensors), within the band around the plane the map observes.
  std::vector<dnmap::Vec3f> points;
  std::vector<float> height;
  for (float dx : {-6.0f, -4.0f, 4.0f, 6.0f})
    for (float z : {-0.1f, 0.0f, 0.1f, 0.2f}) {
      points.emplace_back(22.0f + dx, 25.0f + 1.0f, z);
      height.push_back(z);
    }
  std::vector<float> sdf(points.size());
  std::vector<uint8_t> observed(points.size());
  follower.tiles().query(points, sdf, observed);
  size_t seen = 0;
  double worst = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    if (!observed[i]) continue;
    ++seen;
    std::printf("  (%.1f, %.1f, %.1f): sdf %.3f\n", points[i].x(), points[i].y(), points[i].z(), sdf[i]);
    worst = std::max(worst, std::abs(static_cast<double>(sdf[i]) - height[i]));
  }
  check(seen == points.size(), std::to_string(seen) + " of " + std::to_string(points.size()) + " points observed");
  check(seen > 0 && worst < 0.2, "SDF within 0.2 m of the height above the plane (worst " +
                                     std::to_string(worst) + " m)");
  bool rising = true;  // four heights per column, lowest first
  for (size_t i = 0; i + 3 < points.size(); i += 4) rising = rising && sdf[i + 3] > sdf[i] + 0.1f;
  check(rising, "the SDF rises with the height above the plane in every column");
  std::printf("%s\n", failures == 0 ? "consumer: PASS" : "consumer: FAIL");
  return failures == 0 ? 0 : 1;
}
