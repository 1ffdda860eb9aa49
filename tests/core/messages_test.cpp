// Submap validation: what a server accepts from the network.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "dnmap/messages.hpp"

namespace dnmap::msg {
namespace {

Submap good_submap() {
  Submap s;
  s.robot_id = "robot_7";
  s.seq = 3;
  s.frame_id = "lidar";
  s.sensor_pose.orientation = {0.0, 0.0, std::sin(0.3), std::cos(0.3)};
  for (int i = 0; i < 100; ++i) {
    s.points.insert(s.points.end(), {0.1f * static_cast<float>(i), 2.0f, -1.0f});
    s.intensity.push_back(0.5f);
  }
  return s;
}

TEST(SubmapValidation, AcceptsAWellFormedSubmap) {
  EXPECT_EQ(validate_submap(good_submap()), std::nullopt);
  Submap no_intensity = good_submap();
  no_intensity.intensity.clear();
  EXPECT_EQ(validate_submap(no_intensity), std::nullopt);
}

TEST(SubmapValidation, RejectsEachKindOfBadField) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::vector<std::pair<const char*, void (*)(Submap&)>> cases = {
      {"robot_id", [](Submap& s) { s.robot_id.clear(); }},
      {"robot_id", [](Submap& s) { s.robot_id = std::string(1, 'a') + ' ' + 'b'; }},
      {"robot_id", [](Submap& s) { s.robot_id = std::string(129, 'r'); }},
      {"frame_id", [](Submap& s) { s.frame_id = std::string(1, '\n'); }},
      {"nanosec", [](Submap& s) { s.stamp.nanosec = 1'000'000'000u; }},
      {"position", [](Submap& s) { s.sensor_pose.position[1] = std::numeric_limits<double>::infinity(); }},
      {"position", [](Submap& s) { s.sensor_pose.position[0] = 2e6; }},
      {"unit quaternion",
       [](Submap& s) {
         s.sensor_pose.orientation = {0, 0, 0, 0};
       }},
      {"unit quaternion", [](Submap& s) { s.sensor_pose.orientation[3] *= 1.01; }},
      {"multiple of 3", [](Submap& s) { s.points.pop_back(); }},
      {"no points",
       [](Submap& s) {
         s.points.clear();
         s.intensity.clear();
       }},
      {"intensity has", [](Submap& s) { s.intensity.pop_back(); }},
      {"beyond", [](Submap& s) { s.points[4] = 5000.0f; }},
  };
  for (const auto& [what, damage] : cases) {
    Submap s = good_submap();
    damage(s);
    const auto error = validate_submap(s);
    ASSERT_TRUE(error.has_value()) << what;
    EXPECT_NE(error->find(what), std::string::npos) << *error;
  }
  Submap s = good_submap();
  s.points[7] = nan;
  EXPECT_NE(validate_submap(s).value_or("").find("point 2 is not finite"), std::string::npos);
  s = good_submap();
  s.intensity[5] = nan;
  EXPECT_NE(validate_submap(s).value_or("").find("intensity 5"), std::string::npos);
}

TEST(SubmapValidation, HonoursTheLimits) {
  SubmapLimits limits;
  limits.max_points = 99;
  EXPECT_TRUE(validate_submap(good_submap(), limits).has_value());
  limits.max_points = 100;
  EXPECT_FALSE(validate_submap(good_submap(), limits).has_value());
}

}  // namespace
}  // namespace dnmap::msg
