#include "dnmap/submap.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace dnmap {
namespace {

Submap valid() {
  Submap s;
  s.robot_id = "robot_1";
  s.sequence = 1;
  s.points = {{1, 2, 3}, {4, 5, 6}};
  return s;
}

TEST(Submap, AcceptsAValidSubmap) { EXPECT_FALSE(check_submap(valid(), {}).has_value()); }

TEST(Submap, RefusesEachKindOfBadInput) {
  const SubmapLimits limits;
  auto expect_reason = [&](Submap s, const std::string& needle) {
    auto why = check_submap(s, limits);
    ASSERT_TRUE(why.has_value()) << needle;
    EXPECT_NE(why->find(needle), std::string::npos) << *why;
  };
  Submap s = valid();
  s.robot_id.clear();
  expect_reason(s, "robot id is empty");
  s = valid();
  s.robot_id.assign(65, 'x');
  expect_reason(s, "limit of 64");
  s = valid();
  s.robot_id = "a\nb";
  expect_reason(s, "control character");
  s = valid();
  s.points[1].y() = std::nanf("");
  expect_reason(s, "point 1 is not finite");
  s = valid();
  s.position.x() = INFINITY;
  expect_reason(s, "position is not finite");
  s = valid();
  s.orientation.coeffs() << 0, 0, 0, 2;
  expect_reason(s, "unit quaternion");
  s = valid();
  s.position = Vec3d(1e6, 0, 0);
  expect_reason(s, "from the map origin");
  s = valid();
  s.points.clear();
  expect_reason(s, "no points");
  s = valid();
  s.intensity = {1.f};
  expect_reason(s, "intensities for");
  s = valid();
  s.points.push_back({1000, 0, 0});
  expect_reason(s, "farther than");
  s = valid();
  SubmapLimits few;
  few.max_points = 1;
  ASSERT_TRUE(check_submap(s, few).has_value());
}

TEST(Submap, PoseUsesTheOrientation) {
  Submap s = valid();
  s.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(M_PI / 2, Vec3d::UnitZ()));
  s.position = Vec3d(1, 0, 0);
  const Vec3d p = s.pose() * Vec3d(1, 0, 0);
  EXPECT_NEAR(p.x(), 1.0, 1e-12);
  EXPECT_NEAR(p.y(), 1.0, 1e-12);
}

}  // namespace
}  // namespace dnmap
