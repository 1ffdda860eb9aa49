// A ROS 2-typed robot feeds a real dnmap-server with no bridge: sensor_msgs/msg/PointCloud2 on rt/points
// (x, y, z float32 in a padded driver-like layout, intensity, per-point time) posed by tf2_msgs/msg/TFMessage
// on rt/tf (map -> base_link, moving and turning) or by nav_msgs/msg/Odometry on rt/odom (ros.pose_source
// odometry, the same poses), and rt/tf_static (base_link -> lidar), published from Fast DDS and from Cyclone
// DDS with the ROS 2 type names. The stored submaps' poses are checked against the analytic trajectory at
// each cloud's stamp (between pose samples: interpolated), and the map against the ground plane the clouds
// sample: the tile arrives and its SDF is the height above the plane.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <thread>
#include <tuple>

#include "../test_domain.hpp"
#include "dnmap/client/tile_follower.hpp"
#include "dnmap/server/store.hpp"
#include "dnmap/transport/ros2_messages.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;

constexpr double kT0 = 1000.0;  // ROS time of the first transform
// The robot drives along x: base_link at (19 + 2 t, 25, 0) for t seconds after kT0, turning at 0.2 rad/s.
double base_x(double t) {
  return 19.0 + 2.0 * (t - kT0);
}
double base_yaw(double t) {
  return 0.2 * (t - kT0);
}

ros2::Time ros_time(double t) {
  const double s = std::floor(t);
  return {static_cast<int32_t>(s), static_cast<uint32_t>(std::llround((t - s) * 1e9))};
}

// The ground z = 0 seen from the lidar 1.8 m above base_link: rings on the plane, in the lidar frame, in a
// driver's layout (x, y, z float32 at 0, 4, 8, 4 bytes of padding, intensity float32 at 16, time float64 at
// 24).
ros2::PointCloud2 ground_cloud(double stamp) {
  ros2::PointCloud2 c;
  c.header = {ros_time(stamp), "lidar"};
  c.fields = {{"x", 0, ros2::PointField::FLOAT32, 1},
              {"y", 4, ros2::PointField::FLOAT32, 1},
              {"z", 8, ros2::PointField::FLOAT32, 1},
              {"intensity", 16, ros2::PointField::FLOAT32, 1},
              {"time", 24, ros2::PointField::FLOAT64, 1}};
  c.point_step = 32;
  std::vector<Vec3f> pts;
  for (float r = 2.0f; r <= 14.0f; r += 0.25f)
    for (int k = 0; k < 360; ++k) {
      const float a = static_cast<float>(k) * 3.14159265f / 180.0f;
      pts.emplace_back(r * std::cos(a), r * std::sin(a), -1.8f);
    }
  c.height = 1;
  c.width = static_cast<uint32_t>(pts.size());
  c.row_step = c.width * c.point_step;
  c.data.assign(c.row_step, 0);
  for (size_t i = 0; i < pts.size(); ++i) {
    uint8_t* p = c.data.data() + i * c.point_step;
    std::memcpy(p, pts[i].data(), 12);
    const float intensity = 50.0f;
    const double t = 1e-5 * static_cast<double>(i);
    std::memcpy(p + 16, &intensity, 4);
    std::memcpy(p + 24, &t, 8);
  }
  c.is_dense = true;
  return c;
}

// Starts `exe args...` with stderr appended to `log` (and stdout written to `out` when given).
pid_t spawn(const std::string& exe, const std::vector<std::string>& args, const fs::path& log,
            const fs::path& out = {}) {
  const pid_t pid = ::fork();
  if (pid != 0) return pid;
  if (!std::freopen(log.c_str(), "a", stderr) || (!out.empty() && !std::freopen(out.c_str(), "w", stdout)))
    ::_exit(126);
  std::vector<std::string> a = {exe};
  a.insert(a.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& x : a) argv.push_back(x.data());
  argv.push_back(nullptr);
  ::execv(exe.c_str(), argv.data());
  ::_exit(127);
}

class Server {
 public:
  Server(const fs::path& dir, int domain, bool odometry) : log_(dir / "server.log") {
    std::vector<std::string> args = {"--store", (dir / "s.db").string(), "--vendor", "fastdds", "--domain",
                                     std::to_string(domain), "--dds-profile", "loopback", "--set",
                                     "ros.cloud_topic=points", "--set", "ros.robot_id=ros_robot", "--set",
                                     "update.iterations=300", "--set", "update.refine_iterations=0"};
    if (odometry) args.insert(args.end(), {"--set", "ros.pose_source=odometry"});
    pid_ = spawn(std::string(DNMAP_BINARY_DIR) + "/server/dnmap-server", args, log_);
  }
  ~Server() {
    ::kill(pid_, SIGTERM);
    int status = 0;
    for (int i = 0; i < 200 && ::waitpid(pid_, &status, WNOHANG) == 0; ++i) std::this_thread::sleep_for(50ms);
    if (::waitpid(pid_, &status, WNOHANG) == 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, &status, 0);
    }
  }
  std::string log() const {
    std::ifstream in(log_);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  }

 private:
  fs::path log_;
  pid_t pid_ = -1;
};

// (vendor, pose source): true for nav_msgs/msg/Odometry, false for /tf.
class Ros2Ingest : public testing::TestWithParam<std::tuple<transport::Vendor, bool>> {};

TEST_P(Ros2Ingest, PointCloud2AndPosesFromARos2TypedPublisherBuildTheMap) {
  const auto [vendor, odometry] = GetParam();
  const int domain = dds_test::reserve_domain();
  const fs::path dir =
      fs::temp_directory_path() / ("dnmap_ros2_" + std::to_string(getpid()) + "_" +
                                   transport::vendor_name(vendor) + (odometry ? "_odom" : "_tf"));
  fs::remove_all(dir);
  fs::create_directories(dir);
  Server server(dir, domain, odometry);

  auto robot =
      transport::Participant::create(transport::loopback_config(vendor, domain, DNMAP_DDS_PROFILE_DIR));
  auto clouds =
      robot->create_writer<ros2::PointCloud2>(transport::ros_topic("/points"), transport::ros_cloud_qos());
  auto tf_static = robot->create_writer<ros2::TFMessage>(transport::ros_topic("tf_static"),
                                                         transport::ros_tf_static_qos());
  // Reliable as ROS 2's default publisher QoS; keep last 100 rather than 10, as the 31 poses go out at once
  // here (a real robot publishes them over 3 s).
  const transport::TopicQos odom_qos = transport::ros_odometry_qos();
  std::optional<transport::Writer<ros2::TFMessage>> tf;
  std::optional<transport::Writer<ros2::Odometry>> odom;
  if (odometry)
    odom.emplace(robot->create_writer<ros2::Odometry>(transport::ros_topic("odom"), odom_qos));
  else
    tf.emplace(robot->create_writer<ros2::TFMessage>(transport::ros_topic("tf"), transport::ros_tf_qos()));
  ASSERT_TRUE(clouds.wait_matched(1, 30s)) << server.log();
  ASSERT_TRUE(odometry ? odom->wait_matched(1, 30s) : tf->wait_matched(1, 30s)) << server.log();
  ASSERT_TRUE(tf_static.wait_matched(1, 30s));

  ros2::TransformStamped mount;
  mount.header = {ros_time(kT0), "base_link"};
  mount.child_frame_id = "lidar";
  mount.translation = {0, 0, 1.8};
  tf_static.write({{mount}});
  for (int k = 0; k <= 30; ++k) {  // 10 Hz poses over 3 s
    const double t = kT0 + 0.1 * k;
    const Eigen::Quaterniond yaw(Eigen::AngleAxisd(base_yaw(t), Vec3d::UnitZ()));
    if (odometry) {
      ros2::Odometry o;
      o.header = {ros_time(t), "map"};
      o.child_frame_id = "base_link";
      o.position = {base_x(t), 25.0, 0.0};
      o.orientation = yaw;
      o.pose_covariance[0] = o.pose_covariance[7] = 0.01;
      o.linear = {2.0, 0.0, 0.0};
      o.angular = {0.0, 0.0, 0.2};
      odom->write(o);
    } else {
      ros2::TransformStamped pose;
      pose.header = {ros_time(t), "map"};
      pose.child_frame_id = "base_link";
      pose.translation = {base_x(t), 25.0, 0.0};
      pose.rotation = yaw;
      tf->write({{pose}});
    }
  }
  ASSERT_TRUE(odometry ? odom->wait_for_acknowledgments(10s) : tf->wait_for_acknowledgments(10s));
  ASSERT_TRUE(tf_static.wait_for_acknowledgments(10s));
  for (const double s : {0.55, 1.55, 2.55}) {  // between odometry samples: interpolated
    clouds.write(ground_cloud(kT0 + s));
    std::this_thread::sleep_for(100ms);
  }

  auto follower_participant = transport::Participant::create(
      transport::loopback_config(transport::Vendor::fastdds, domain, DNMAP_DDS_PROFILE_DIR));
  const RegionGrid grid(50.0, 3.0);
  client::TileFollower follower(*follower_participant, grid);
  const RegionKey key = grid.key_of(22.0, 25.0);
  ASSERT_TRUE(follower.wait_until(
      [&](const client::FollowStats&) { return follower.tiles().snapshot()->count(key) == 1; }, 90s))
      << server.log();
  const std::string log = server.log();
  EXPECT_NE(log.find("ros: clouds from rt/points"), std::string::npos) << log;
  EXPECT_NE(log.find("ros_robot seq 1000550000 accepted"), std::string::npos)
      << log;  // stamp in microseconds
  EXPECT_EQ(log.find("ros: dropped"), std::string::npos) << log;
  EXPECT_NE(log.find(odometry ? "by rt/odom (odometry)" : "by rt/tf and"), std::string::npos) << log;

  // Each cloud stored with the lidar's pose at its stamp: base_link's (interpolated between the samples
  // around it) composed with the 1.8 m mount.
  {
    const server::Store store(dir / "s.db");
    for (const double s : {0.55, 1.55, 2.55}) {
      const double t = kT0 + s;
      const uint64_t seq = static_cast<uint64_t>(std::llround(t * 1e6));
      const auto submap = store.get_submap("ros_robot", seq);
      ASSERT_TRUE(submap.has_value()) << "seq " << seq << "\n" << log;
      EXPECT_NEAR((submap->position - Vec3d(base_x(t), 25.0, 1.8)).norm(), 0.0, 1e-3)
          << submap->position.transpose();
      const Eigen::Quaterniond expected(Eigen::AngleAxisd(base_yaw(t), Vec3d::UnitZ()));
      EXPECT_NEAR(submap->orientation.angularDistance(expected), 0.0, 1e-3) << "seq " << seq;
    }
  }

  // The SDF against the plane, inside the ring the three clouds observe.
  std::vector<Vec3f> points;
  std::vector<float> height;
  for (const float x : {16.0f, 18.0f, 28.0f, 30.0f})
    for (const float z : {-0.1f, 0.0f, 0.1f, 0.2f}) {
      points.emplace_back(x, 26.0f, z);
      height.push_back(z);
    }
  std::vector<float> sdf(points.size());
  std::vector<uint8_t> observed(points.size());
  follower.tiles().query(points, sdf, observed);
  for (size_t i = 0; i < points.size(); ++i) {
    ASSERT_TRUE(observed[i]) << points[i].transpose();
    EXPECT_NEAR(sdf[i], height[i], 0.2) << points[i].transpose();
  }
  for (size_t i = 0; i + 3 < points.size(); i += 4)
    EXPECT_GT(sdf[i + 3], sdf[i] + 0.1f) << points[i].transpose();

  // The way back (tf cases): `dnmap-client rviz` publishes the region as a visualization_msgs/msg/Marker
  // triangle list, read here with the ROS 2 type from the same IDL; its triangles lie on the map's surface
  // (the follower's SDF is 0 there) and on the plane the clouds sampled (z = 0), inside the region.
  if (!odometry) {
    // The map first settles (all three clouds trained in, no tile update for 3 s), so that the marker and
    // the follower hold the same tile version.
    uint64_t installed = follower.stats().tiles_installed;
    for (auto last = std::chrono::steady_clock::now(), until = last + 60s;
         std::chrono::steady_clock::now() < until && std::chrono::steady_clock::now() - last < 3s;) {
      std::this_thread::sleep_for(100ms);
      if (const uint64_t now = follower.stats().tiles_installed; now != installed)
        installed = now, last = std::chrono::steady_clock::now();
    }
    auto viewer =
        transport::Participant::create(transport::loopback_config(vendor, domain, DNMAP_DDS_PROFILE_DIR));
    auto markers =
        viewer->create_reader<ros2::Marker>(transport::ros_topic("dnmap_map"), transport::ros_marker_qos());
    const pid_t rviz = spawn(std::string(DNMAP_BINARY_DIR) + "/client/dnmap-client",
                             {"rviz", "--vendor", transport::vendor_name(vendor), "--domain", std::to_string(domain),
                              "--dds-profile", "loopback", "--duration", "40", "--period", "0.2", "--frame", "map"},
                             dir / "rviz.log", dir / "rviz.json");
    std::optional<ros2::Marker> got;
    const int32_t id = static_cast<int32_t>((static_cast<uint32_t>(key.x & 0xffff) << 16) | (key.y & 0xffff));
    for (auto until = std::chrono::steady_clock::now() + 40s;
         !got && std::chrono::steady_clock::now() < until;)
      if (auto m = markers.take(200ms); m && m->id == id && m->action == ros2::Marker::ADD)
        got = std::move(m);
    ::kill(rviz, SIGTERM);
    int status = 0;
    ::waitpid(rviz, &status, 0);
    ASSERT_TRUE(got.has_value()) << "no marker for the region";
    EXPECT_EQ(got->type, ros2::Marker::TRIANGLE_LIST);
    EXPECT_EQ(got->header.frame_id, "map");
    EXPECT_EQ(got->ns, "dnmap");
    ASSERT_GT(got->points.size(), 300u);
    ASSERT_EQ(got->points.size() % 3, 0u);
    std::vector<Vec3f> vertices;
    for (const Vec3d& v : got->points) vertices.push_back(v.cast<float>());
    std::vector<float> at(vertices.size());
    std::vector<uint8_t> seen(vertices.size());
    follower.tiles().query(vertices, at, seen);
    const Aabb region = grid.bounds(key);
    size_t off_surface = 0, off_plane = 0, outside = 0;
    std::vector<float> error(vertices.size());
    for (size_t i = 0; i < vertices.size(); ++i) {
      error[i] = std::abs(at[i]);
      off_surface += error[i] > 0.05f;
      off_plane += std::abs(vertices[i].z()) > 0.25f;
      outside += vertices[i].x() < region.min.x() - 1e-3f || vertices[i].x() > region.max.x() + 1e-3f ||
                 vertices[i].y() < region.min.y() - 1e-3f || vertices[i].y() > region.max.y() + 1e-3f;
    }
    std::sort(error.begin(), error.end());
    // Marching cubes places a vertex where the SDF interpolated along a cell edge is 0; the SDF between grid
    // points is not linear, so a vertex is near, not on, the zero set.
    const float median = error[error.size() / 2], p99 = error[error.size() * 99 / 100], worst = error.back();
    EXPECT_LT(median, 0.01f);
    EXPECT_LT(p99, 0.1f);
    EXPECT_LT(worst, 0.15f);
    EXPECT_LT(off_surface, vertices.size() / 20) << "of " << vertices.size() << " vertices; median " << median
                                                 << " p99 " << p99 << " max " << worst;  // |SDF| > 5 cm
    EXPECT_EQ(off_plane, 0u) << "of " << vertices.size() << " vertices";
    EXPECT_EQ(outside, 0u);
  }
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(VendorsAndPoseSources, Ros2Ingest,
                         testing::Combine(testing::ValuesIn(transport::available_vendors()), testing::Bool()),
                         [](const testing::TestParamInfo<std::tuple<transport::Vendor, bool>>& v) {
                           return std::string(transport::vendor_name(std::get<0>(v.param))) +
                                  (std::get<1>(v.param) ? "_odometry" : "_tf");
                         });

}  // namespace
}  // namespace dnmap
