// ROS 2 ingest without DDS: PointCloud2 layouts decoded against the points written into them, transforms
// composed and interpolated against poses computed by hand, clouds waiting for their transform.
#include "dnmap/server/ros_ingest.hpp"

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstring>

namespace dnmap::server {
namespace {

using ros2::PointField;

template <class T>
void put(std::vector<uint8_t>& data, size_t at, T v, bool big) {
  uint8_t b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if (big != (std::endian::native == std::endian::big))
    for (size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(b[i], b[sizeof(T) - 1 - i]);
  std::memcpy(data.data() + at, b, sizeof(T));
}

// A cloud in the layout of a typical driver: x, y, z float32, then padding, intensity, ring, time.
ros2::PointCloud2 cloud(const std::vector<Vec3f>& pts, bool big = false, bool f64 = false, uint32_t height = 1) {
  ros2::PointCloud2 c;
  c.header.frame_id = "lidar";
  c.header.stamp = {100, 500'000'000};
  c.height = height;
  c.width = static_cast<uint32_t>(pts.size()) / height;
  const uint8_t t = f64 ? PointField::FLOAT64 : PointField::FLOAT32;
  const uint32_t s = f64 ? 8 : 4;
  c.fields = {{"y", 1 * s, t, 1}, {"x", 0, t, 1}, {"z", 2 * s, t, 1},
              {"intensity", 3 * s + 4, PointField::UINT16, 1}, {"t", 3 * s + 8, PointField::FLOAT64, 1}};
  c.point_step = 3 * s + 16 + 8;
  c.row_step = c.width * c.point_step + 12;  // rows padded
  c.is_bigendian = big;
  c.data.assign(static_cast<size_t>(c.row_step) * c.height, 0xAB);
  for (size_t i = 0; i < pts.size(); ++i) {
    const size_t at = (i / c.width) * c.row_step + (i % c.width) * c.point_step;
    for (int k = 0; k < 3; ++k) {
      if (f64) put<double>(c.data, at + k * s, pts[i][k], big);
      else put<float>(c.data, at + k * s, pts[i][k], big);
    }
    put<uint16_t>(c.data, at + 3 * s + 4, static_cast<uint16_t>(10 * i), big);
    put<double>(c.data, at + 3 * s + 8, 0.001 * i, big);
  }
  return c;
}

const std::vector<Vec3f> kPoints = {{1, 2, 3}, {-4.5f, 0.25f, 7}, {100, -200, 0.5f}, {0, 0, -1}, {3, 3, 3}, {9, 8, 7}};

TEST(RosCloud, DecodesAnyLayoutAndByteOrder) {
  for (const bool big : {false, true})
    for (const bool f64 : {false, true})
      for (const uint32_t height : {1u, 2u}) {
        const DecodedCloud d = decode_point_cloud(cloud(kPoints, big, f64, height), 1000);
        ASSERT_EQ(d.points.size(), kPoints.size()) << big << f64 << height;
        for (size_t i = 0; i < kPoints.size(); ++i) {
          EXPECT_EQ(d.points[i], kPoints[i]) << i;
          EXPECT_EQ(d.intensity[i], 10.0f * i);
        }
      }
}

TEST(RosCloud, DropsNonFinitePointsAndRefusesBadLayouts) {
  auto pts = kPoints;
  pts[1].x() = std::numeric_limits<float>::quiet_NaN();
  pts[4].z() = std::numeric_limits<float>::infinity();
  const DecodedCloud d = decode_point_cloud(cloud(pts), 1000);
  EXPECT_EQ(d.points.size(), 4u);
  EXPECT_EQ(d.dropped_nonfinite, 2u);
  EXPECT_EQ(d.points[1], kPoints[2]);
  EXPECT_EQ(d.intensity[1], 20.0f);

  auto no_z = cloud(kPoints);
  no_z.fields.erase(no_z.fields.begin() + 2);
  EXPECT_THROW(decode_point_cloud(no_z, 1000), Error);
  auto past = cloud(kPoints);
  past.fields[0].offset = past.point_step - 2;
  EXPECT_THROW(decode_point_cloud(past, 1000), Error);
  auto short_data = cloud(kPoints);
  short_data.data.resize(short_data.data.size() - 13);
  EXPECT_THROW(decode_point_cloud(short_data, 1000), Error);
  auto int_x = cloud(kPoints);
  int_x.fields[1].datatype = PointField::INT32;
  EXPECT_THROW(decode_point_cloud(int_x, 1000), Error);
  EXPECT_THROW(decode_point_cloud(cloud(kPoints), 5), Error);  // more points than allowed
  auto zero_step = cloud(kPoints);
  zero_step.point_step = 0;
  EXPECT_THROW(decode_point_cloud(zero_step, 1000), Error);
  auto huge = cloud(kPoints);
  huge.width = 0xFFFFFFFFu;  // width x height overflowing 32 bits is caught, not wrapped
  huge.height = 0xFFFFFFFFu;
  EXPECT_THROW(decode_point_cloud(huge, 1'000'000), Error);
}

ros2::TransformStamped tf(const std::string& parent, const std::string& child, double t, const Vec3d& p,
                          const Eigen::Quaterniond& q = Eigen::Quaterniond::Identity()) {
  ros2::TransformStamped m;
  m.header.frame_id = parent;
  m.header.stamp = {static_cast<int32_t>(std::floor(t)), static_cast<uint32_t>(std::llround((t - std::floor(t)) * 1e9))};
  m.child_frame_id = child;
  m.translation = p;
  m.rotation = q;
  return m;
}

TEST(RosTf, ComposesChainsAndInterpolatesWithoutExtrapolating) {
  TfBuffer b;
  const Eigen::Quaterniond yaw90(Eigen::AngleAxisd(M_PI / 2, Vec3d::UnitZ()));
  b.add(tf("base_link", "lidar", 0, {0.5, 0, 1.8}), true);  // static: valid at any time
  b.add(tf("map", "odom", 10, {100, 0, 0}), false);
  b.add(tf("map", "odom", 20, {100, 0, 0}), false);
  b.add(tf("odom", "base_link", 12, {0, 0, 0}), false);
  b.add(tf("odom", "base_link", 14, {10, 0, 0}, yaw90), false);
  Pose p;
  ASSERT_EQ(b.lookup("map", "lidar", 13, p), TfBuffer::Status::ok);
  // Halfway: base at (105, 0, 0) turned by 45 degrees; the lidar 0.5 m ahead of it and 1.8 m up.
  const Vec3d expected(105 + 0.5 * std::cos(M_PI / 4), 0.5 * std::sin(M_PI / 4), 1.8);
  EXPECT_LT((p.translation() - expected).norm(), 1e-9) << p.translation().transpose();
  EXPECT_NEAR(Eigen::AngleAxisd(p.linear()).angle(), M_PI / 4, 1e-9);
  EXPECT_EQ(b.lookup("map", "lidar", 14.5, p), TfBuffer::Status::wait);  // after the last odom->base
  EXPECT_EQ(b.lookup("map", "lidar", 11, p), TfBuffer::Status::never);   // before the first
  EXPECT_EQ(b.lookup("map", "camera", 13, p), TfBuffer::Status::wait);   // not connected
  ASSERT_EQ(b.lookup("map", "map", 1, p), TfBuffer::Status::ok);
  EXPECT_TRUE(p.isApprox(Pose::Identity()));
}

TEST(RosIngest, CloudsWaitForTheirTransformAndBecomeSubmaps) {
  RosIngestConfig rc;
  rc.robot_id = "r2";
  rc.max_wait_s = 1.0;
  RosIngest in(rc);
  std::vector<std::string> dropped;
  in.add_cloud(cloud(kPoints), 0.0);  // stamp 100.5
  EXPECT_TRUE(in.ready(0.1, dropped).empty());
  EXPECT_EQ(in.waiting(), 1u);
  in.add_tf({{tf("map", "lidar", 100, {1, 2, 3}), tf("map", "lidar", 101, {3, 2, 3})}}, false);
  const auto subs = in.ready(0.2, dropped);
  ASSERT_EQ(subs.size(), 1u);
  EXPECT_TRUE(dropped.empty());
  EXPECT_EQ(subs[0].robot_id, "r2");
  EXPECT_EQ(subs[0].sequence, 100'500'000u);  // the stamp in microseconds
  EXPECT_EQ(subs[0].frame_id, "lidar");
  EXPECT_LT((subs[0].position - Vec3d(2, 2, 3)).norm(), 1e-9);
  EXPECT_EQ(subs[0].points.size(), kPoints.size());
  EXPECT_FALSE(check_submap(subs[0], SubmapLimits{}).has_value());

  auto late = cloud(kPoints);
  late.header.stamp = {105, 0};  // no transform will come for it
  in.add_cloud(late, 1.0);
  EXPECT_TRUE(in.ready(1.5, dropped).empty());
  EXPECT_TRUE(in.ready(2.5, dropped).empty());
  ASSERT_EQ(dropped.size(), 1u);
  EXPECT_NE(dropped[0].find("no transform"), std::string::npos) << dropped[0];
  EXPECT_EQ(in.waiting(), 0u);
}

// nav_msgs/msg/Odometry as the pose source: map -> base_link from odometry, base_link -> lidar static; the
// cloud at 100.5 s between samples at 100 s and 101 s (yaw 0 and 90 degrees about z).
TEST(RosIngest, OdometryPosesCloudsAsTransformsDo) {
  RosIngest in(RosIngestConfig{});
  in.add_tf({{tf("base_link", "lidar", 0, {0, 0, 2})}}, true);
  auto odom = [](double t, Vec3d p, double yaw) {
    ros2::Odometry o;
    o.header = {{static_cast<int32_t>(t), 0}, "map"};
    o.child_frame_id = "base_link";
    o.position = p;
    o.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Vec3d::UnitZ()));
    return o;
  };
  in.add_odometry(odom(100, {10, 0, 0}, 0.0));
  std::vector<std::string> dropped;
  in.add_cloud(cloud(kPoints), 0.0);  // stamp 100.5
  EXPECT_TRUE(in.ready(0.1, dropped).empty());  // no sample after its stamp yet
  in.add_odometry(odom(101, {12, 0, 0}, M_PI / 2));
  const auto subs = in.ready(0.2, dropped);
  ASSERT_EQ(subs.size(), 1u);
  EXPECT_TRUE(dropped.empty());
  // Halfway: base_link at (11, 0, 0) turned 45 degrees; the lidar 2 m above it (the mount is vertical).
  EXPECT_LT((subs[0].position - Vec3d(11, 0, 2)).norm(), 1e-9) << subs[0].position.transpose();
  const Eigen::Quaterniond half(Eigen::AngleAxisd(M_PI / 4, Vec3d::UnitZ()));
  EXPECT_LT(subs[0].orientation.angularDistance(half), 1e-9);

  ros2::Odometry bad = odom(102, {1, 1, 1}, 0.0);
  bad.child_frame_id = "map";  // its own parent
  EXPECT_THROW(in.add_odometry(bad), Error);
  bad = odom(102, {1, 1, 1}, 0.0);
  bad.orientation.coeffs().setZero();
  EXPECT_THROW(in.add_odometry(bad), Error);
  bad = odom(102, {NAN, 1, 1}, 0.0);
  EXPECT_THROW(in.add_odometry(bad), Error);
}

}  // namespace
}  // namespace dnmap::server
