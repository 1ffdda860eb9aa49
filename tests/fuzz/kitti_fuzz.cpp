// libFuzzer: the KITTI readers (velodyne .bin scans, poses.txt, calib.txt) on the same bytes. Bad input
// must be refused with a dnmap::Error; what is accepted is checked independently: a scan holds one point
// per 16-byte record less the non-finite ones it counted, all finite; a pose or a calibration is finite
// with an orthonormal, right-handed rotation.
#include <cmath>
#include <cstdlib>
#include <cstring>

#include "dnmap/dataset.hpp"
#include "fuzz_file.hpp"

namespace {

void check_pose(const dnmap::Pose& p) {
  if (!p.matrix().allFinite()) std::abort();
  const Eigen::Matrix3d r = p.linear();
  if ((r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-2 + 1e-12) std::abort();
  if (r.determinant() < 0.0) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const auto bin = dnmap::fuzz::input_file(".bin", data, size);
  try {
    size_t dropped = 0;
    const auto points = dnmap::read_kitti_bin(bin, &dropped);
    if (size % 16 != 0 || points.size() + dropped != size / 16) std::abort();
    size_t finite = 0;
    for (size_t i = 0; i < size / 16; ++i) {
      float xyz[3];
      std::memcpy(xyz, data + 16 * i, sizeof xyz);
      if (std::isfinite(xyz[0]) && std::isfinite(xyz[1]) && std::isfinite(xyz[2])) ++finite;
    }
    if (finite != points.size()) std::abort();
    for (const auto& p : points)
      if (!p.allFinite()) std::abort();
  } catch (const dnmap::Error&) {
    if (size % 16 == 0) std::abort();  // any whole number of records is a scan
  }
  const auto txt = dnmap::fuzz::input_file(".txt", data, size);
  try {
    const auto poses = dnmap::read_poses(txt);
    if (poses.empty()) std::abort();
    for (const auto& p : poses) check_pose(p);
  } catch (const dnmap::Error&) {
  }
  try {
    check_pose(dnmap::read_kitti_calib(txt));
  } catch (const dnmap::Error&) {
  }
  return 0;
}
