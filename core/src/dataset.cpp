#include "dnmap/dataset.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

#include "dnmap/mesh.hpp"

namespace dnmap {
namespace fs = std::filesystem;

namespace {

std::string lower_ext(const fs::path& p) {
  std::string e = p.extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return std::tolower(c); });
  return e;
}

// Splits a line on spaces, tabs and commas; returns false when a token is not a number.
bool parse_numbers(const std::string& line, std::vector<double>& out) {
  out.clear();
  std::string token;
  std::string s = line;
  std::replace(s.begin(), s.end(), ',', ' ');
  std::istringstream in(s);
  while (in >> token) {
    char* end = nullptr;
    const double v = std::strtod(token.c_str(), &end);
    if (end != token.c_str() + token.size()) return false;
    out.push_back(v);
  }
  return true;
}

bool blank(const std::string& line) {
  return std::all_of(line.begin(), line.end(), [](unsigned char c) { return std::isspace(c); });
}

Pose pose_from_3x4(const std::vector<double>& v) {
  Pose p = Pose::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) p.matrix()(r, c) = v[static_cast<std::size_t>(4 * r + c)];
  return p;
}

void check_rotation(const Pose& p, const std::string& where) {
  const Mat3d r = p.linear();
  if ((r.transpose() * r - Mat3d::Identity()).cwiseAbs().maxCoeff() > 1e-2)
    throw Error(where + ": rotation part is not orthonormal");
  if (r.determinant() < 0.0) throw Error(where + ": rotation part is a reflection (determinant -1)");
}

std::vector<Vec3f> keep_finite(std::vector<Vec3f> pts, std::size_t* dropped) {
  const std::size_t before = pts.size();
  std::erase_if(pts, [](const Vec3f& p) { return !p.allFinite(); });
  if (dropped) *dropped = before - pts.size();
  return pts;
}

std::vector<fs::path> list_scans(const fs::path& dir, std::string& ext) {
  std::vector<fs::path> files;
  ext.clear();
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (!entry.is_regular_file()) continue;
    const std::string e = lower_ext(entry.path());
    if (e != ".bin" && e != ".pcd" && e != ".ply") continue;
    if (!ext.empty() && e != ext)
      throw Error(dir.string() + ": mixes " + ext + " and " + e + " scans; keep one format per folder");
    ext = e;
    files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end(), [](const fs::path& a, const fs::path& b) {
    return natural_less(a.filename().string(), b.filename().string());
  });
  return files;
}

}  // namespace

bool natural_less(const std::string& a, const std::string& b) {
  std::size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    const bool da = std::isdigit(static_cast<unsigned char>(a[i])),
               db = std::isdigit(static_cast<unsigned char>(b[j]));
    if (da && db) {
      std::size_t ie = i, je = j;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
      // Compare digit runs by value: strip leading zeros, then length, then lexicographically.
      std::size_t is = i, js = j;
      while (is + 1 < ie && a[is] == '0') ++is;
      while (js + 1 < je && b[js] == '0') ++js;
      if (ie - is != je - js) return ie - is < je - js;
      const int c = a.compare(is, ie - is, b, js, je - js);
      if (c != 0) return c < 0;
      if (ie - i != je - j) return ie - i < je - j;  // "01" after "1" so the order is total
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

std::vector<Vec3f> read_kitti_bin(const fs::path& path, std::size_t* dropped) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw Error("cannot open scan '" + path.string() + "'");
  const auto size = static_cast<std::size_t>(in.tellg());
  if (size % 16 != 0)
    throw Error(path.string() + ": size " + std::to_string(size) +
                " bytes is not a multiple of 16 (float32 x, y, z, reflectance records): truncated file?");
  in.seekg(0);
  std::vector<float> raw(size / 4);
  if (!in.read(reinterpret_cast<char*>(raw.data()), static_cast<std::streamsize>(size)))
    throw Error(path.string() + ": read failed");
  std::vector<Vec3f> pts(size / 16);
  for (std::size_t i = 0; i < pts.size(); ++i) pts[i] = {raw[4 * i], raw[4 * i + 1], raw[4 * i + 2]};
  return keep_finite(std::move(pts), dropped);
}

std::vector<Vec3f> read_point_cloud(const fs::path& path, std::size_t* dropped) {
  const std::string e = lower_ext(path);
  if (e == ".bin") return read_kitti_bin(path, dropped);
  if (!fs::is_regular_file(path)) throw Error("cannot open scan '" + path.string() + "'");
  if (e == ".pcd") return read_pcd(path, dropped);
  if (e == ".ply") return keep_finite(read_ply_vertices(path), dropped);
  throw Error(path.string() + ": unsupported scan format (use .bin, .pcd or .ply)");
}

std::vector<Pose> read_poses(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw Error("cannot open pose file '" + path.string() + "'");
  std::vector<Pose> poses;
  std::string line;
  std::vector<double> v;
  int line_no = 0;
  std::size_t width = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (blank(line) || line[line.find_first_not_of(" \t")] == '#') continue;
    const std::string where = path.string() + ":" + std::to_string(line_no);
    if (!parse_numbers(line, v)) {
      if (poses.empty() && width == 0 && line_no == 1) continue;  // a CSV header line
      throw Error(where + ": not a list of numbers");
    }
    if (v.size() != 12 && v.size() != 7)
      throw Error(where + ": expected 12 numbers (3x4 matrix) or 7 (x y z qx qy qz qw), found " +
                  std::to_string(v.size()));
    if (width != 0 && v.size() != width)
      throw Error(where + ": " + std::to_string(v.size()) + " numbers where earlier lines have " +
                  std::to_string(width));
    width = v.size();
    for (double x : v)
      if (!std::isfinite(x)) throw Error(where + ": pose holds NaN or inf");
    Pose p = Pose::Identity();
    if (width == 12) {
      p = pose_from_3x4(v);
      check_rotation(p, where);
    } else {
      Eigen::Quaterniond q(v[6], v[3], v[4], v[5]);
      if (!(q.norm() >= 1e-6 && std::isfinite(q.norm())))  // 1e200 squared overflows: no rotation either
        throw Error(where + ": quaternion has zero or overflowing norm");
      p.linear() = q.normalized().toRotationMatrix();
      p.translation() = Vec3d(v[0], v[1], v[2]);
    }
    poses.push_back(p);
  }
  if (poses.empty()) throw Error(path.string() + ": no poses");
  return poses;
}

Pose read_kitti_calib(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw Error("cannot open calibration file '" + path.string() + "'");
  std::string line;
  int line_no = 0;
  std::vector<double> v;
  while (std::getline(in, line)) {
    ++line_no;
    // Odometry calib files say "Tr:", the raw-data ones "Tr_velo_to_cam:".
    std::size_t skip = 0;
    if (line.rfind("Tr:", 0) == 0) skip = 3;
    else if (line.rfind("Tr_velo_to_cam:", 0) == 0) skip = 15;
    else continue;
    const std::string where = path.string() + ":" + std::to_string(line_no);
    if (!parse_numbers(line.substr(skip), v) || v.size() != 12) throw Error(where + ": Tr needs 12 numbers");
    for (double x : v)
      if (!std::isfinite(x)) throw Error(where + ": Tr holds NaN or inf");
    Pose tr = pose_from_3x4(v);
    check_rotation(tr, where);
    return tr;
  }
  throw Error(path.string() + ": no 'Tr:' line");
}

Dataset Dataset::open(const fs::path& dir, const DatasetOptions& options) {
  if (!fs::is_directory(dir)) throw Error("data folder '" + dir.string() + "' does not exist");
  const fs::path scan_dir = fs::is_directory(dir / "velodyne") ? dir / "velodyne" : dir;
  std::string ext;
  Dataset ds;
  ds.files_ = list_scans(scan_dir, ext);
  if (ds.files_.empty()) throw Error(scan_dir.string() + ": no .bin, .pcd or .ply scans");

  fs::path pose_file = options.pose_file;
  if (pose_file.empty()) pose_file = fs::exists(dir / "poses.txt") ? dir / "poses.txt" : dir / "poses.csv";
  if (!fs::exists(pose_file)) throw Error(dir.string() + ": no pose file (poses.txt or poses.csv)");
  ds.poses_ = read_poses(pose_file);
  if (ds.poses_.size() != ds.files_.size())
    throw Error(pose_file.string() + ": " + std::to_string(ds.poses_.size()) + " poses for " +
                std::to_string(ds.files_.size()) + " scans in " + scan_dir.string());

  // KITTI poses are of the left camera; the calibration is required for .bin, optional otherwise.
  const fs::path calib = options.calib_file.empty() ? dir / "calib.txt" : options.calib_file;
  std::ifstream pf(pose_file);
  std::string first;
  while (std::getline(pf, first) && blank(first)) {
  }
  std::vector<double> nums;
  const bool kitti_matrices = parse_numbers(first, nums) && nums.size() == 12;
  if (kitti_matrices && (ext == ".bin" || fs::exists(calib) || !options.calib_file.empty())) {
    const Pose tr = read_kitti_calib(calib);
    const Pose tr_inv = tr.inverse();
    for (auto& p : ds.poses_) p = tr_inv * p * tr;
  }

  const int n = static_cast<int>(ds.files_.size());
  const int last = options.last_frame < 0 ? n - 1 : options.last_frame;
  if (options.step < 1) throw Error("frame step must be >= 1 (got " + std::to_string(options.step) + ")");
  if (options.first_frame < 0 || options.first_frame >= n || last >= n || last < options.first_frame)
    throw Error("frame range " + std::to_string(options.first_frame) + ".." +
                std::to_string(options.last_frame) + " is outside the sequence 0.." + std::to_string(n - 1));
  for (int f = options.first_frame; f <= last; f += options.step) ds.frames_.push_back(f);
  return ds;
}

Scan Dataset::load(std::size_t i) const {
  Scan s;
  s.frame = frames_.at(i);
  s.pose = pose(i);
  s.points = read_point_cloud(scan_path(i), &s.dropped_nonfinite);
  return s;
}

}  // namespace dnmap
