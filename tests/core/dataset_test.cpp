#include "dnmap/dataset.hpp"

#include <gtest/gtest.h>

#include <unistd.h>
#include "pipeline_test_util.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>

#include "dnmap/metrics.hpp"

namespace dnmap {
namespace {
using test_util::error_of;
using test_util::kitti_dir;
namespace fs = std::filesystem;

// A fresh folder per test, removed at the end.
struct TempDir {
  fs::path path;
  explicit TempDir(const std::string& name)
      : path(fs::temp_directory_path() / ("dnmap_dataset_test_" + std::to_string(::getpid()) + "_" + name)) {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

void write_bin(const fs::path& path, const std::vector<std::array<float, 4>>& pts,
               std::size_t extra_bytes = 0) {
  std::ofstream out(path, std::ios::binary);
  for (const auto& p : pts) out.write(reinterpret_cast<const char*>(p.data()), 16);
  for (std::size_t i = 0; i < extra_bytes; ++i) out.put('\0');
}

constexpr const char* kIdentity34 = "1 0 0 0 0 1 0 0 0 0 1 0";

// A KITTI-style folder with `n` scans of 2 points each and identity calib.
void make_kitti(const fs::path& dir, int n) {
  fs::create_directories(dir / "velodyne");
  std::ofstream poses(dir / "poses.txt");
  for (int i = 0; i < n; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.bin", i);
    write_bin(dir / "velodyne" / name, {{1.0f, 2.0f, 3.0f, 0.5f}, {4.0f, 5.0f, 6.0f, 0.1f}});
    poses << "1 0 0 " << i << " 0 1 0 0 0 0 1 0\n";
  }
  std::ofstream(dir / "calib.txt") << "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: " << kIdentity34 << "\n";
}

TEST(Dataset, NaturalSortOrder) {
  std::vector<std::string> names = {"scan10.pcd", "scan2.pcd", "scan1.pcd", "scan002b.pcd", "scan02.pcd"};
  std::sort(names.begin(), names.end(), natural_less);
  // Equal numbers: the shorter digit run first, so the order is total.
  EXPECT_EQ(names,
            (std::vector<std::string>{"scan1.pcd", "scan2.pcd", "scan02.pcd", "scan002b.pcd", "scan10.pcd"}));
  EXPECT_FALSE(natural_less("a", "a"));
}

TEST(Dataset, KittiLayoutFramesAndSteps) {
  TempDir tmp("layout");
  make_kitti(tmp.path, 7);
  DatasetOptions opt;
  opt.first_frame = 1;
  opt.last_frame = 5;
  opt.step = 2;
  const Dataset ds = Dataset::open(tmp.path, opt);
  ASSERT_EQ(ds.size(), 3u);
  EXPECT_EQ(ds.frame_index(0), 1);
  EXPECT_EQ(ds.frame_index(2), 5);
  EXPECT_EQ(ds.sequence_length(), 7u);
  const Scan s = ds.load(1);
  EXPECT_EQ(s.frame, 3);
  ASSERT_EQ(s.points.size(), 2u);
  EXPECT_EQ(s.points[1], Vec3f(4, 5, 6));
  EXPECT_NEAR(s.pose.translation().x(), 3.0, 1e-12);
  opt.last_frame = 9;
  EXPECT_NE(error_of([&] { Dataset::open(tmp.path, opt); }).find("outside the sequence"), std::string::npos);
}

TEST(Dataset, CalibrationConjugatesThePose) {
  TempDir tmp("calib");
  make_kitti(tmp.path, 1);
  // Tr: a 90 degree turn about z plus an offset; P: a translation along camera x.
  std::ofstream(tmp.path / "calib.txt") << "Tr: 0 -1 0 0.5 1 0 0 0 0 0 1 0.25\n";
  std::ofstream(tmp.path / "poses.txt") << "1 0 0 2 0 1 0 0 0 0 1 0\n";
  const Dataset ds = Dataset::open(tmp.path);
  Pose tr = Pose::Identity();
  tr.linear() << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  tr.translation() << 0.5, 0, 0.25;
  Pose p = Pose::Identity();
  p.translation() << 2, 0, 0;
  // A LiDAR point x maps to the world as inv(Tr) * P * Tr * x.
  const Vec3d x(1, 2, 3);
  const Vec3d expected = tr.inverse() * (p * (tr * x));
  EXPECT_LT((ds.pose(0) * x - expected).norm(), 1e-12);
}

TEST(Dataset, NonFinitePointsAreDroppedAndCounted) {
  TempDir tmp("nan");
  make_kitti(tmp.path, 1);
  const float nan = std::nanf(""), inf = std::numeric_limits<float>::infinity();
  write_bin(tmp.path / "velodyne" / "000000.bin",
            {{1, 1, 1, 0}, {nan, 0, 0, 0}, {0, inf, 0, 0}, {2, 2, 2, 0}});
  const Scan s = Dataset::open(tmp.path).load(0);
  EXPECT_EQ(s.points.size(), 2u);
  EXPECT_EQ(s.dropped_nonfinite, 2u);
}

TEST(Dataset, TruncatedBinNamesTheFile) {
  TempDir tmp("trunc");
  make_kitti(tmp.path, 2);
  write_bin(tmp.path / "velodyne" / "000001.bin", {{1, 1, 1, 0}}, 7);
  const Dataset ds = Dataset::open(tmp.path);
  const std::string msg = error_of([&] { ds.load(1); });
  EXPECT_NE(msg.find("000001.bin"), std::string::npos) << msg;
  EXPECT_NE(msg.find("multiple of 16"), std::string::npos) << msg;
}

TEST(Dataset, BadPoseLineNamesFileAndLine) {
  TempDir tmp("badpose");
  make_kitti(tmp.path, 3);
  std::ofstream(tmp.path / "poses.txt") << kIdentity34 << "\n1 0 0 0 0 1 x 0 0 0 1 0\n"
                                        << kIdentity34 << "\n";
  std::string msg = error_of([&] { Dataset::open(tmp.path); });
  EXPECT_NE(msg.find("poses.txt:2"), std::string::npos) << msg;
  std::ofstream(tmp.path / "poses.txt") << kIdentity34 << "\n" << kIdentity34 << "\n1 0 0 0 0 1 0 0 0 0 1\n";
  msg = error_of([&] { Dataset::open(tmp.path); });
  EXPECT_NE(msg.find("poses.txt:3"), std::string::npos) << msg;
  EXPECT_NE(msg.find("found 11"), std::string::npos) << msg;
  std::ofstream(tmp.path / "poses.txt") << kIdentity34 << "\n1 0 0 nan 0 1 0 0 0 0 1 0\n"
                                        << kIdentity34 << "\n";
  msg = error_of([&] { Dataset::open(tmp.path); });
  EXPECT_NE(msg.find("poses.txt:2"), std::string::npos) << msg;
  EXPECT_NE(msg.find("NaN"), std::string::npos) << msg;
  std::ofstream(tmp.path / "poses.txt") << kIdentity34 << "\n2 0 0 0 0 1 0 0 0 0 1 0\n"
                                        << kIdentity34 << "\n";
  msg = error_of([&] { Dataset::open(tmp.path); });
  EXPECT_NE(msg.find("orthonormal"), std::string::npos) << msg;
}

TEST(Dataset, PoseCountMismatch) {
  TempDir tmp("count");
  make_kitti(tmp.path, 3);
  std::ofstream(tmp.path / "poses.txt") << kIdentity34 << "\n" << kIdentity34 << "\n";
  const std::string msg = error_of([&] { Dataset::open(tmp.path); });
  EXPECT_NE(msg.find("2 poses for 3 scans"), std::string::npos) << msg;
}

TEST(Dataset, MissingCalibIsAnError) {
  TempDir tmp("nocalib");
  make_kitti(tmp.path, 1);
  fs::remove(tmp.path / "calib.txt");
  std::string msg = error_of([&] { Dataset::open(tmp.path); });
  EXPECT_NE(msg.find("calib.txt"), std::string::npos) << msg;
  std::ofstream(tmp.path / "calib.txt") << "P0: 1 0 0 0 0 1 0 0 0 0 1 0\n";
  msg = error_of([&] { Dataset::open(tmp.path); });
  EXPECT_NE(msg.find("no 'Tr:' line"), std::string::npos) << msg;
  std::ofstream(tmp.path / "calib.txt") << "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: 1 0 0 0 0 1 0 0 0 0 1\n";
  msg = error_of([&] { Dataset::open(tmp.path); });
  EXPECT_NE(msg.find("calib.txt:2"), std::string::npos) << msg;
}

TEST(Dataset, PcdAndPlyFoldersWithCsvPoses) {
  TempDir tmp("pcd");
  std::ofstream(tmp.path / "b10.pcd")
      << "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
         "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n"
         "1 2 3\nnan nan nan\n4 5 6\n";
  std::ofstream(tmp.path / "b9.pcd")
      << "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
         "WIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n7 8 9\n";
  // CSV: header, then x y z qx qy qz qw; frame b9 comes first in natural order.
  std::ofstream(tmp.path / "poses.csv")
      << "x,y,z,qx,qy,qz,qw\n1,0,0,0,0,0,1\n0,0,0,0,0,0.7071067811865476,0.7071067811865476\n";
  const Dataset ds = Dataset::open(tmp.path);
  ASSERT_EQ(ds.size(), 2u);
  const Scan s0 = ds.load(0), s1 = ds.load(1);
  ASSERT_EQ(s0.points.size(), 1u);
  EXPECT_EQ(s0.points[0], Vec3f(7, 8, 9));
  EXPECT_NEAR(s0.pose.translation().x(), 1.0, 1e-12);
  EXPECT_EQ(s1.points.size(), 2u);
  EXPECT_EQ(s1.dropped_nonfinite, 1u);
  // 90 degrees about z: x -> y.
  EXPECT_LT((s1.pose * Vec3d(1, 0, 0) - Vec3d(0, 1, 0)).norm(), 1e-9);

  TempDir ply("ply");
  std::ofstream(ply.path / "0.ply")
      << "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
         "property float z\nend_header\n1 2 3\n4 5 6\n";
  std::ofstream(ply.path / "poses.txt") << kIdentity34 << "\n";
  const Scan p = Dataset::open(ply.path).load(0);
  ASSERT_EQ(p.points.size(), 2u);
  EXPECT_EQ(p.points[1], Vec3f(4, 5, 6));
}

TEST(Dataset, MalformedScansAreErrorsNotCrashes) {
  TempDir tmp("badpcd");
  std::ofstream(tmp.path / "0.pcd") << "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
                                       "COUNT 1 1 1\nWIDTH 1000\nHEIGHT 1\nPOINTS 1000\nDATA binary\nabc";
  std::ofstream(tmp.path / "poses.txt") << kIdentity34 << "\n";
  const Dataset ds = Dataset::open(tmp.path);
  const std::string msg = error_of([&] { ds.load(0); });
  EXPECT_NE(msg.find("0.pcd"), std::string::npos) << msg;

  TempDir ply("badply");
  std::ofstream(ply.path / "poses.txt") << kIdentity34 << "\n";
  for (const std::string& body :
       {std::string(
            "ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\nproperty float y\n"
            "property float z\nend_header\nabcdefgh"),
        std::string("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n2\n"),
        std::string("ply\nformat ascii 1.0\nelement vertex -5\nend_header\n"),
        std::string("not a ply at all\n"), std::string("")}) {
    std::ofstream(ply.path / "0.ply", std::ios::binary | std::ios::trunc) << body;
    const std::string m = error_of([&] { Dataset::open(ply.path).load(0); });
    EXPECT_NE(m.find("0.ply"), std::string::npos) << "body: " << body << " -> " << m;
  }
}

// Found by fuzzing (dnmap_fuzz_point_cloud): PCL's PCDReader crashed on an empty .pcd; the reader is now our
// own. Every header lie is refused naming the file, and all three body encodings give the same points.
TEST(Dataset, PcdHeadersAreCheckedAndEveryEncodingIsRead) {
  TempDir tmp("pcd_enc");
  const auto write = [&](const std::string& bytes) {
    std::ofstream(tmp.path / "s.pcd", std::ios::binary | std::ios::trunc) << bytes;
    return tmp.path / "s.pcd";
  };
  const std::string fields =
      "VERSION 0.7\nFIELDS x y z normal i\nSIZE 4 4 8 4 2\nTYPE F F F F U\nCOUNT 1 1 1 3 1\n";
  // Three points: (1, 2, 3), (-4.5, 0.25, 1e3), (nan, 0, 0) dropped; normal and i are read past.
  const float xs[3] = {1.0f, -4.5f, std::nanf("")}, ys[3] = {2.0f, 0.25f, 0.0f};
  const double zs[3] = {3.0, 1e3, 0.0};
  std::string aos;  // binary: point after point
  for (int i = 0; i < 3; ++i) {
    aos.append(reinterpret_cast<const char*>(&xs[i]), 4).append(reinterpret_cast<const char*>(&ys[i]), 4);
    aos.append(reinterpret_cast<const char*>(&zs[i]), 8).append(12, '\x7f').append("\x01\x02", 2);
  }
  std::string soa;  // binary_compressed: field after field
  for (int i = 0; i < 3; ++i) soa.append(reinterpret_cast<const char*>(&xs[i]), 4);
  for (int i = 0; i < 3; ++i) soa.append(reinterpret_cast<const char*>(&ys[i]), 4);
  for (int i = 0; i < 3; ++i) soa.append(reinterpret_cast<const char*>(&zs[i]), 8);
  soa.append(36, '\x7f').append(6, '\x03');
  std::string lzf;  // LZF literal runs: a control byte n - 1 (n <= 32), then n bytes
  for (size_t at = 0; at < soa.size(); at += 32) {
    const size_t n = std::min<size_t>(32, soa.size() - at);
    lzf += static_cast<char>(n - 1);
    lzf += soa.substr(at, n);
  }
  const auto sizes = [](uint32_t packed, uint32_t unpacked) {
    return std::string(reinterpret_cast<const char*>(&packed), 4) + std::string(reinterpret_cast<const char*>(&unpacked), 4);
  };
  const std::string head = fields + "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\n";
  const std::vector<std::string> bodies = {
      head + "DATA ascii\n1 2 3 0 0 1 7\n-4.5 0.25 1000 0 0 1 7\n\nnan 0 0 0 0 1 7\n",
      head + "DATA binary\n" + aos,
      head + "DATA binary_compressed\n" + sizes(static_cast<uint32_t>(lzf.size()), static_cast<uint32_t>(soa.size())) + lzf};
  for (const auto& body : bodies) {
    size_t dropped = 0;
    const auto pts = read_point_cloud(write(body), &dropped);
    ASSERT_EQ(pts.size(), 2u) << body.substr(0, 140);
    EXPECT_EQ(dropped, 1u);
    EXPECT_EQ(pts[0], Vec3f(1, 2, 3));
    EXPECT_EQ(pts[1], Vec3f(-4.5f, 0.25f, 1000.0f));
  }
  const std::vector<std::pair<std::string, std::string>> lies = {
      {"", "without a DATA line"},
      {head, "without a DATA line"},
      {fields + "WIDTH 3\nHEIGHT 1\nPOINTS 4\nDATA ascii\n", "POINTS is not WIDTH x HEIGHT"},
      {fields + "WIDTH 100000000\nHEIGHT 100000000\nDATA binary\n", "WIDTH x HEIGHT"},
      {head + "DATA binary\n" + aos.substr(0, 40), "shorter"},
      {head + "DATA ascii\n1 2 3\n", "claims more points than the file holds"},
      {"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n1 2\n", "has 2 values, not 3"},
      {head + "DATA binary_compressed\n" + sizes(10, 999999) + lzf, "uncompressed size"},
      {head + "DATA binary_compressed\n" + sizes(static_cast<uint32_t>(lzf.size()) + 100, static_cast<uint32_t>(soa.size())) + lzf, "shorter"},
      {"FIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 1\nDATA ascii\n1 2\n", "no x, y and z"},
      {"FIELDS x y z\nSIZE 4 4 3\nTYPE F F F\nWIDTH 1\nDATA ascii\n1 2 3\n", "SIZE 3"},
      {"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 99999999\nWIDTH 1\nDATA ascii\n1 2 3\n", "above"},
      {"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA lzma\n", "DATA must be"}};
  for (const auto& [text, why] : lies) {
    const std::string& body = text;  // a lambda may not capture a structured binding under clang 14
    const std::string msg = error_of([&] { read_point_cloud(write(body)); });
    EXPECT_NE(msg.find("s.pcd"), std::string::npos) << msg;
    EXPECT_NE(msg.find(why), std::string::npos) << "body " << body.substr(0, 80) << " -> " << msg;
  }
}

// Found by fuzzing (dnmap_fuzz_kitti): a pose or calibration whose rotation part is a reflection was taken
// (mirrored maps), and a quaternion whose norm overflows gave NaN rotations.
TEST(Dataset, ReflectionsAndOverflowingQuaternionsAreRefused) {
  TempDir tmp("mirror");
  std::ofstream(tmp.path / "poses.txt") << "1 0 0 0 0 1 0 0 0 0 -1 0\n";
  std::string msg = error_of([&] { read_poses(tmp.path / "poses.txt"); });
  EXPECT_NE(msg.find("poses.txt:1: rotation part is a reflection"), std::string::npos) << msg;
  std::ofstream(tmp.path / "poses.csv") << "0 0 0 0 0 0 1\n1 2 3 1e200 0 0 1e200\n";
  msg = error_of([&] { read_poses(tmp.path / "poses.csv"); });
  EXPECT_NE(msg.find("poses.csv:2: quaternion has zero or overflowing norm"), std::string::npos) << msg;
  std::ofstream(tmp.path / "calib.txt") << "Tr: 0 1 0 0 1 0 0 0 0 0 1 0\n";
  msg = error_of([&] { read_kitti_calib(tmp.path / "calib.txt"); });
  EXPECT_NE(msg.find("calib.txt:1: rotation part is a reflection"), std::string::npos) << msg;
  std::ofstream(tmp.path / "ok.txt") << "0 -1 0 5 1 0 0 6 0 0 1 7\n";  // a proper rotation still passes
  EXPECT_EQ(read_poses(tmp.path / "ok.txt").size(), 1u);
}

TEST(Dataset, RealKittiFrames) {
  const fs::path dir = kitti_dir();
  if (!fs::exists(dir / "poses.txt"))
    GTEST_SKIP() << "KITTI frames not found at " << dir << " (set DNMAP_KITTI_DIR)";
  const Dataset ds = Dataset::open(dir);
  ASSERT_EQ(ds.size(), 11u);
  const Scan s0 = ds.load(0), s1 = ds.load(1);
  EXPECT_GT(s0.points.size(), 100000u);
  // Frame 0's pose is the identity; the car drives along the LiDAR's x axis (camera z) ~0.86 m a frame.
  EXPECT_LT((s0.pose.matrix() - Eigen::Matrix4d::Identity()).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_NEAR(s1.pose.translation().x(), 0.86, 0.03);
  EXPECT_LT(std::abs(s1.pose.translation().z()), 0.05);
  // The poses register consecutive scans: points of frame 1 in the world lie close to those of frame 0.
  std::vector<Vec3f> w0, w1;
  for (const Vec3f& p : s0.points)
    if (p.norm() < 20.0f) w0.push_back((s0.pose.cast<float>() * p));
  for (std::size_t i = 0; i < s1.points.size(); i += 50)
    if (s1.points[i].norm() < 20.0f) w1.push_back(s1.pose.cast<float>() * s1.points[i]);
  std::vector<float> d = nearest_distances(w1, w0);
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
  EXPECT_LT(d[d.size() / 2], 0.08f) << "median registration residual";
}

}  // namespace
}  // namespace dnmap
