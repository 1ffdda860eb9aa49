#include "dnmap/sim/kitti_writer.hpp"

#include <gtest/gtest.h>

#include <unistd.h>
#include <fstream>
#include <sstream>

namespace dnmap {
namespace {

namespace fs = std::filesystem;

// A tiny independent reader of the KITTI odometry files, as a downstream tool would read them.
std::vector<double> numbers_after(const std::string& line, const std::string& tag) {
  EXPECT_EQ(line.rfind(tag, 0), 0u) << line;
  std::istringstream in(line.substr(tag.size()));
  std::vector<double> v;
  double x;
  while (in >> x) v.push_back(x);
  return v;
}

Eigen::Matrix4d matrix_3x4(const std::vector<double>& v) {
  EXPECT_EQ(v.size(), 12u);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  for (int i = 0; i < 12 && i < static_cast<int>(v.size()); ++i) m(i / 4, i % 4) = v[i];
  return m;
}

std::vector<std::string> lines(const fs::path& p) {
  std::ifstream in(p);
  EXPECT_TRUE(in.good()) << p;
  std::vector<std::string> out;
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

TEST(KittiWriter, SequenceParsesBackWithPosesAndPoints) {
  const fs::path dir = fs::temp_directory_path() / ("dnmap_kitti_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  std::vector<std::vector<LidarPoint>> scans;
  std::vector<Pose> poses;
  {
    KittiWriter w(dir / "robot_0");
    for (int i = 0; i < 3; ++i) {
      std::vector<LidarPoint> pts;
      for (int k = 0; k < 100 + 50 * i; ++k)
        pts.push_back({0.5f * k, -0.25f * k + i, 1.0f / (k + 1), 0.01f * (k % 100)});
      Pose p = Pose::Identity();
      p.linear() = Eigen::AngleAxisd(0.3 * i + 0.1, Vec3d(0.1, 0.2, 1.0).normalized()).toRotationMatrix();
      p.translation() = Vec3d(10.0 + i, -20.0 + 0.5 * i, 1.7);
      w.add(pts, p, 0.1 * i);
      scans.push_back(pts);
      poses.push_back(p);
    }
    EXPECT_EQ(w.scans(), 3u);
    w.close();
  }
  const fs::path seq = dir / "robot_0";

  // calib.txt: P0..P3 and Tr, 12 numbers each; Tr is a rigid transform and not the identity.
  const auto calib = lines(seq / "calib.txt");
  ASSERT_EQ(calib.size(), 5u);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(numbers_after(calib[i], "P" + std::to_string(i) + ": ").size(), 12u);
  Eigen::Isometry3d tr;
  tr.matrix() = matrix_3x4(numbers_after(calib[4], "Tr: "));
  EXPECT_LT((tr.linear().transpose() * tr.linear() - Mat3d::Identity()).cwiseAbs().maxCoeff(), 1e-11);
  EXPECT_GT((tr.matrix() - Eigen::Matrix4d::Identity()).norm(), 0.5);
  EXPECT_NEAR(tr.linear().determinant(), 1.0, 1e-11);

  // poses.txt: the camera pose; the LiDAR pose is inv(Tr) * P * Tr.
  const auto pose_lines = lines(seq / "poses.txt");
  ASSERT_EQ(pose_lines.size(), 3u);
  const auto time_lines = lines(seq / "times.txt");
  ASSERT_EQ(time_lines.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    Eigen::Isometry3d cam;
    cam.matrix() = matrix_3x4(numbers_after(pose_lines[i], ""));
    const Pose lidar = tr.inverse() * cam * tr;
    EXPECT_LT((lidar.matrix() - poses[i].matrix()).cwiseAbs().maxCoeff(), 1e-9) << "scan " << i;
    EXPECT_NEAR(std::stod(time_lines[i]), 0.1 * i, 1e-9);

    char name[16];
    std::snprintf(name, sizeof(name), "%06d.bin", i);
    // velodyne/NNNNNN.bin: little-endian float32 x, y, z, reflectance per point, nothing else.
    const fs::path bin = seq / "velodyne" / name;
    ASSERT_TRUE(fs::exists(bin)) << bin;
    const auto bytes = fs::file_size(bin);
    ASSERT_EQ(bytes, scans[i].size() * 16u);
    std::ifstream in(bin, std::ios::binary);
    std::vector<float> f(bytes / 4);
    in.read(reinterpret_cast<char*>(f.data()), static_cast<std::streamsize>(bytes));
    ASSERT_TRUE(in.good());
    for (size_t k = 0; k < scans[i].size(); ++k) {
      EXPECT_EQ(f[4 * k + 0], scans[i][k].x);
      EXPECT_EQ(f[4 * k + 1], scans[i][k].y);
      EXPECT_EQ(f[4 * k + 2], scans[i][k].z);
      EXPECT_EQ(f[4 * k + 3], scans[i][k].reflectance);
    }
  }
  fs::remove_all(dir);
}

TEST(KittiWriter, UnwritableDirectoryIsAnError) {
  const fs::path file = fs::temp_directory_path() / ("dnmap_kitti_file_" + std::to_string(::getpid()));
  std::ofstream(file) << "x";
  EXPECT_THROW(KittiWriter(file / "seq"), Error);  // a regular file where a directory should go
  fs::remove(file);
}

}  // namespace
}  // namespace dnmap
