// dnmap sim: a procedural city (or a given mesh) scanned by simulated robots, written as KITTI sequences
// with the ground-truth mesh beside them.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "dnmap/args.hpp"
#include "dnmap/city.hpp"
#include "dnmap/kitti_writer.hpp"
#include "dnmap/lidar_sim.hpp"
#include "dnmap/observed_surface.hpp"
#include "dnmap/trajectory.hpp"

namespace dnmap::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

constexpr const char* kUsage = R"(usage: dnmap sim --out DIR [options]
Simulates robots driving through a procedural city (or around a given mesh) with a spinning LiDAR and
writes DIR/gt_mesh.ply (the whole scene), DIR/gt_observed.ply (the triangles any beam hit),
DIR/sim.json (what was simulated) and one KITTI sequence per robot in DIR/robot_<k>/
(velodyne/NNNNNN.bin, poses.txt, calib.txt, times.txt). Read back with inv(Tr) * P * Tr, the LiDAR
poses are in the frame of gt_mesh.ply.

scene:
  --seed N            city layout, routes and noise (default 1)
  --blocks N          city blocks per side (default 3: about 150 x 150 m)
  --mesh FILE         scan this PLY/OBJ mesh instead; robots circle its bounding box
  --mesh-scale S      multiply the mesh's coordinates by S (e.g. 0.001 for millimetres)
  --y-up              the mesh has y up (as assimp exports): turn it to z up
robots:
  --robots K          number of robots (default 1); routes share the central streets
  --scans N           scans per robot (default 100)
  --spacing M         metres between scans (default 1.0)
  --speed V           m/s (default 10)
LiDAR:
  --beams B           default 64 (HDL-64E-like elevations, +2 to -24.9 deg)
  --columns C         firings per revolution (default 1024)
  --rate HZ           revolutions per second (default 10)
  --max-range M       default 120
  --noise SIGMA       Gaussian range noise in metres (default 0)
  --dropout P         probability of losing a return (default 0)
  --motion-distortion each column fires from the pose at its time in the sweep
  --observed-range M  gt_observed.ply counts returns up to M metres (default: the max range); match it
                      to the mapper's data.max_range for a fair recall
other:
  --bench             print one JSON line with the simulation throughput (--out optional then)
  --help
)";

int int_option(const Args& args, const std::string& key, int fallback, int lo, int hi) {
  const long long v = args.get_int(key, fallback);
  if (v < lo || v > hi)
    throw Error("--" + key + " must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "] (got " +
                std::to_string(v) + ")");
  return static_cast<int>(v);
}

std::string json_vec(const Vec3f& v) {
  std::ostringstream s;
  s << "[" << v.x() << ", " << v.y() << ", " << v.z() << "]";
  return s.str();
}

// A JSON string literal (escaped by nlohmann-json; bytes that are not UTF-8 become U+FFFD).
std::string json_string(const std::string& text) {
  return nlohmann::json(text).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

struct RobotStats {
  size_t scans = 0, points = 0;
};

}  // namespace

int cmd_sim(int argc, const char* const* argv) {
  const Args args(argc, argv,
                  {"out", "seed", "blocks", "mesh", "robots", "scans", "spacing", "speed", "beams", "columns",
                   "rate", "max-range", "noise", "dropout", "mesh-scale", "observed-range"},
                  {"motion-distortion", "bench", "help", "y-up"});
  if (args.flag("help")) {
    std::cout << kUsage;
    return kExitOk;
  }
  if (!args.positional().empty()) throw Error("unexpected argument '" + args.positional().front() + "'");
  const bool bench = args.flag("bench");
  const std::optional<fs::path> out =
      args.get("out") ? std::optional<fs::path>(*args.get("out")) : std::nullopt;
  if (!out && !bench) throw Error("missing required option --out (see --help)");
  const long long seed_value = args.get_int("seed", 1);
  if (seed_value < 0) throw Error("--seed must be >= 0");
  const uint64_t seed = static_cast<uint64_t>(seed_value);

  LidarConfig lidar;
  lidar.beams = int_option(args, "beams", lidar.beams, 1, 1024);
  lidar.columns = int_option(args, "columns", lidar.columns, 1, 65535);
  lidar.rate_hz = args.get_double("rate", lidar.rate_hz);
  lidar.max_range = args.get_double("max-range", lidar.max_range);
  lidar.range_noise_sigma = args.get_double("noise", 0.0);
  lidar.dropout = args.get_double("dropout", 0.0);
  lidar.motion_distortion = args.flag("motion-distortion");
  lidar.seed = seed;
  lidar.validate();
  const double observed_range = args.get_double("observed-range", lidar.max_range);
  if (!(observed_range > 0.0)) throw Error("--observed-range must be > 0");
  const float observed_sq = static_cast<float>(observed_range * observed_range);

  TrajectoryConfig route;
  route.robots = int_option(args, "robots", 1, 1, 64);
  route.scans = int_option(args, "scans", 100, 1, 1000000);
  route.spacing = args.get_double("spacing", route.spacing);
  route.speed = args.get_double("speed", route.speed);
  route.seed = seed;
  route.validate();

  // The scene.
  auto t0 = Clock::now();
  TriangleMesh mesh;
  std::optional<StreetGrid> streets;
  std::string source;
  if (const auto file = args.get("mesh")) {
    if (args.has("blocks")) throw Error("--blocks and --mesh exclude each other");
    mesh = read_mesh(*file);
    if (mesh.empty()) throw Error(*file + ": the mesh has no triangles");
    const double scale = args.get_double("mesh-scale", 1.0);
    if (!(scale > 0.0) || !std::isfinite(scale)) throw Error("--mesh-scale must be > 0");
    const bool y_up = args.flag("y-up");
    for (Vec3f& v : mesh.vertices) {
      if (y_up) v = Vec3f(v.x(), -v.z(), v.y());  // +90 deg about x: keeps the winding
      v *= static_cast<float>(scale);
    }
    source = "mesh:" + *file;
  } else {
    if (args.has("mesh-scale") || args.flag("y-up")) throw Error("--mesh-scale and --y-up need --mesh");
    CityConfig city_cfg;
    city_cfg.seed = seed;
    city_cfg.blocks_x = city_cfg.blocks_y = int_option(args, "blocks", city_cfg.blocks_x, 1, 50);
    City city = generate_city(city_cfg);
    mesh = std::move(city.mesh);
    streets = city.streets;
    source = "city";
  }
  const double scene_s = seconds_since(t0);
  t0 = Clock::now();
  const Bvh bvh(mesh);
  const double bvh_s = seconds_since(t0);
  const std::vector<Trajectory> drives =
      streets ? street_trajectories(*streets, route) : orbit_trajectories(bvh, route);

  if (out) {
    std::error_code ec;
    fs::create_directories(*out, ec);
    if (ec) throw Error("cannot create '" + out->string() + "': " + ec.message());
    write_ply(*out / "gt_mesh.ply", mesh);
  }

  const LidarSimulator sensor(bvh, lidar);
  const double sweep = 1.0 / lidar.rate_hz;
  ObservedSurface observed(mesh);
  std::vector<RobotStats> stats(drives.size());
  double sim_s = 0.0;
  for (size_t k = 0; k < drives.size(); ++k) {
    std::optional<KittiWriter> writer;
    if (out) writer.emplace(*out / ("robot_" + std::to_string(k)));
    const Trajectory& drive = drives[k];
    for (size_t i = 0; i < drive.poses().size(); ++i) {
      // The scan's pose is the sensor's at mid-sweep, when it faces forward (KITTI's convention).
      const double t = drive.times()[i];
      const uint64_t stream = (static_cast<uint64_t>(k) << 32) | i;
      const auto ts = Clock::now();
      const LidarScan scan = lidar.motion_distortion ? sensor.scan(drive.pose_at(t - sweep / 2),
                                                                   drive.pose_at(t + sweep / 2), stream)
                                                     : sensor.scan(drive.poses()[i], stream);
      sim_s += seconds_since(ts);
      for (size_t p = 0; p < scan.points.size(); ++p) {
        const LidarPoint& q = scan.points[p];
        if (q.x * q.x + q.y * q.y + q.z * q.z <= observed_sq) observed.add(scan.surface[p], scan.triangle[p]);
      }
      stats[k].points += scan.points.size();
      ++stats[k].scans;
      if (writer) writer->add(scan.points, drive.poses()[i], t);
    }
    if (writer) writer->close();
  }

  const Aabb box = mesh.bounds();
  const size_t observed_count = observed.observed_triangles();
  size_t total_scans = 0, total_points = 0;
  for (const auto& s : stats) {
    total_scans += s.scans;
    total_points += s.points;
  }
  if (out) {
    // The observed parts of the triangles: pieces near a return (see dnmap/observed_surface.hpp).
    write_ply(*out / "gt_observed.ply", observed.extract());
    std::ofstream js(*out / "sim.json");
    js << "{\n  \"source\": " << json_string(source) << ",\n  \"seed\": " << seed
       << ",\n  \"triangles\": " << mesh.triangles.size() << ",\n  \"observed_triangles\": " << observed_count
       << ",\n  \"observed_range\": " << observed_range << ",\n  \"bounds\": {\"min\": " << json_vec(box.min)
       << ", \"max\": " << json_vec(box.max) << "}"
       << ",\n  \"lidar\": {\"beams\": " << lidar.beams << ", \"columns\": " << lidar.columns
       << ", \"rate_hz\": " << lidar.rate_hz << ", \"max_range\": " << lidar.max_range
       << ", \"noise_sigma\": " << lidar.range_noise_sigma << ", \"dropout\": " << lidar.dropout
       << ", \"motion_distortion\": " << (lidar.motion_distortion ? "true" : "false") << "}"
       << ",\n  \"spacing\": " << route.spacing << ",\n  \"speed\": " << route.speed << ",\n  \"robots\": [";
    for (size_t k = 0; k < stats.size(); ++k)
      js << (k ? ", " : "") << "{\"dir\": \"robot_" << k << "\", \"scans\": " << stats[k].scans
         << ", \"points\": " << stats[k].points << "}";
    js << "]\n}\n";
    if (!js) throw Error("failed writing '" + (*out / "sim.json").string() + "'");
  }

  const double scans_per_s = sim_s > 0.0 ? total_scans / sim_s : 0.0;
  std::printf(
      "scene: %s, %zu triangles, bounds [%.1f %.1f %.1f] .. [%.1f %.1f %.1f] (built in %.2f s, BVH %.2f s)\n",
      source.c_str(), mesh.triangles.size(), box.min.x(), box.min.y(), box.min.z(), box.max.x(), box.max.y(),
      box.max.z(), scene_s, bvh_s);
  std::printf("lidar: %d beams x %d columns, %.1f Hz, %.0f m, noise %.3f m, dropout %.3f%s\n", lidar.beams,
              lidar.columns, lidar.rate_hz, lidar.max_range, lidar.range_noise_sigma, lidar.dropout,
              lidar.motion_distortion ? ", motion distortion" : "");
  for (size_t k = 0; k < stats.size(); ++k)
    std::printf("robot_%zu: %zu scans, %zu points, %.0f m driven\n", k, stats[k].scans, stats[k].points,
                route.spacing * (stats[k].scans ? stats[k].scans - 1 : 0));
  std::printf("simulated %zu scans in %.2f s (%.1f scans/s), %zu of %zu triangles observed%s%s\n",
              total_scans, sim_s, scans_per_s, observed_count, mesh.triangles.size(),
              out ? ", written to " : "", out ? out->string().c_str() : "");
  if (bench) {
    std::printf(
        "{\"bench\": \"sim\", \"triangles\": %zu, \"bvh_nodes\": %zu, \"bvh_build_s\": %.4f, \"scene_s\": "
        "%.4f, "
        "\"rays_per_scan\": %d, \"scans\": %zu, \"points\": %zu, \"sim_s\": %.4f, \"scans_per_s\": %.2f, "
        "\"mrays_per_s\": %.3f}\n",
        mesh.triangles.size(), bvh.node_count(), bvh_s, scene_s, lidar.beams * lidar.columns, total_scans,
        total_points, sim_s, scans_per_s,
        sim_s > 0.0 ? total_scans * double(lidar.beams) * lidar.columns / sim_s / 1e6 : 0.0);
  }
  return kExitOk;
}

}  // namespace dnmap::cli
