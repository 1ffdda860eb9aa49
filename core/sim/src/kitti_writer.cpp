#include "dnmap/sim/kitti_writer.hpp"

#include <bit>
#include <cstdio>
#include <iomanip>
#include <numbers>

namespace dnmap {
namespace {

namespace fs = std::filesystem;

// KITTI's number format: 12 digits in scientific notation, space separated.
void write_row_major(std::ostream& out, const Eigen::Matrix<double, 3, 4>& m) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) out << (r || c ? " " : "") << m(r, c);
}

std::ofstream open_text(const fs::path& path) {
  std::ofstream out(path);
  if (!out) throw Error("cannot open '" + path.string() + "' for writing");
  out << std::scientific << std::setprecision(12);
  return out;
}

}  // namespace

KittiCalibration kitti_like_calibration() {
  KittiCalibration c;
  const double f = 7.188560000000e+02, cx = 6.071928000000e+02, cy = 1.852157000000e+02;
  const double tx[4] = {0.0, -3.861448000000e+02, 4.538225000000e+01, -3.372877000000e+02};
  const double ty[4] = {0.0, 0.0, -1.130887000000e-01, 2.369057000000e+00};
  const double tz[4] = {0.0, 0.0, 3.779761000000e-03, 4.915215000000e-03};
  for (int i = 0; i < 4; ++i) {
    c.projection[i] << f, 0.0, cx, tx[i], 0.0, f, cy, ty[i], 0.0, 0.0, 1.0, tz[i];
  }
  // Camera axes (x right, y down, z forward) from LiDAR axes (x forward, y left, z up), then a small
  // mounting misalignment of a few tenths of a degree, and the lever arm of KITTI's rig.
  Mat3d axes;
  axes << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  const double deg = std::numbers::pi / 180.0;
  const Mat3d tilt =
      (Eigen::AngleAxisd(0.46 * deg, Vec3d::UnitZ()) * Eigen::AngleAxisd(-0.41 * deg, Vec3d::UnitY()) *
       Eigen::AngleAxisd(0.03 * deg, Vec3d::UnitX()))
          .toRotationMatrix();
  c.velo_to_cam.linear() = axes * tilt;
  c.velo_to_cam.translation() = Vec3d(-1.198459927713e-02, -5.403984729748e-02, -2.921968648686e-01);
  return c;
}

KittiWriter::KittiWriter(const fs::path& dir, KittiCalibration calibration) : dir_(dir), calib_(calibration) {
  std::error_code ec;
  fs::create_directories(dir_ / "velodyne", ec);
  if (ec) throw Error("cannot create '" + (dir_ / "velodyne").string() + "': " + ec.message());
  std::ofstream calib = open_text(dir_ / "calib.txt");
  for (int i = 0; i < 4; ++i) {
    calib << "P" << i << ": ";
    write_row_major(calib, calib_.projection[i]);
    calib << "\n";
  }
  calib << "Tr: ";
  write_row_major(calib, calib_.velo_to_cam.matrix().topRows<3>());
  calib << "\n";
  calib.close();
  if (!calib) throw Error("failed writing '" + (dir_ / "calib.txt").string() + "'");
  poses_ = open_text(dir_ / "poses.txt");
  times_ = open_text(dir_ / "times.txt");
  times_ << std::setprecision(6);  // KITTI's times.txt: "1.036540e-01"
}

void KittiWriter::add(std::span<const LidarPoint> points, const Pose& lidar_pose, double time) {
  static_assert(std::endian::native == std::endian::little, "KITTI .bin files are little-endian float32");
  char name[16];
  std::snprintf(name, sizeof(name), "%06zu.bin", count_);
  const fs::path path = dir_ / "velodyne" / name;
  std::ofstream bin(path, std::ios::binary);
  if (!bin) throw Error("cannot open '" + path.string() + "' for writing");
  bin.write(reinterpret_cast<const char*>(points.data()), static_cast<std::streamsize>(points.size_bytes()));
  bin.close();
  if (!bin) throw Error("failed writing '" + path.string() + "' (disk full?)");
  const Pose camera = calib_.velo_to_cam * lidar_pose * calib_.velo_to_cam.inverse();
  write_row_major(poses_, camera.matrix().topRows<3>());
  poses_ << "\n";
  times_ << time << "\n";
  if (!poses_ || !times_) throw Error("failed writing poses.txt/times.txt in '" + dir_.string() + "'");
  ++count_;
}

void KittiWriter::close() {
  if (!poses_.is_open()) return;
  poses_.close();
  times_.close();
  if (!poses_ || !times_) throw Error("failed closing poses.txt/times.txt in '" + dir_.string() + "'");
}

}  // namespace dnmap
