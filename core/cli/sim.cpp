// dnmap sim: a procedural city (or a given mesh) scanned by simulated robots, written as KITTI sequences
// with the ground-truth mesh beside them.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>

#include "commands.hpp"
#include "dnmap/cli/progress.hpp"
#include "dnmap/sim/city.hpp"
#include "dnmap/sim/kitti_writer.hpp"
#include "dnmap/sim/lidar_sim.hpp"
#include "dnmap/sim/observed_surface.hpp"
#include "dnmap/sim/trajectory.hpp"

namespace dnmap::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

struct SimOptions {
  std::optional<std::string> out, mesh;
  long long seed = 1;
  std::optional<int> blocks;
  std::optional<double> mesh_scale, observed_range;
  bool y_up = false, motion_distortion = false, bench = false, quiet = false;
  int robots = 1, scans = 100;
  LidarConfig lidar;
  TrajectoryConfig route;
};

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

// The scene: a mesh file (scaled, y-up turned z-up) or a procedural city with its streets.
struct Scene {
  TriangleMesh mesh;
  std::optional<StreetGrid> streets;
  std::string source;
};

Scene load_scene(const SimOptions& o, uint64_t seed) {
  Scene scene;
  if (const auto& file = o.mesh) {
    scene.mesh = read_mesh(*file);
    if (scene.mesh.empty()) throw Error(*file + ": the mesh has no triangles");
    const double scale = o.mesh_scale.value_or(1.0);
    for (Vec3f& v : scene.mesh.vertices) {
      if (o.y_up) v = Vec3f(v.x(), -v.z(), v.y());  // +90 deg about x: keeps the winding
      v *= static_cast<float>(scale);
    }
    scene.source = "mesh:" + *file;
  } else {
    CityConfig city_cfg;
    city_cfg.seed = seed;
    city_cfg.blocks_x = city_cfg.blocks_y = o.blocks.value_or(city_cfg.blocks_x);
    City city = generate_city(city_cfg);
    scene.mesh = std::move(city.mesh);
    scene.streets = city.streets;
    scene.source = "city";
  }
  return scene;
}

// Every robot's drive scanned (each written as a KITTI sequence under `out`), the returns within
// `observed_range` marking the observed surface; the seconds spent ray casting in `sim_s`.
std::vector<RobotStats> scan_drives(const std::vector<Trajectory>& drives, const LidarSimulator& sensor,
                                    const LidarConfig& lidar, double observed_range, ObservedSurface& observed,
                                    const std::optional<fs::path>& out, bool quiet, double& sim_s) {
  const float observed_sq = static_cast<float>(observed_range * observed_range);
  const double sweep = 1.0 / lidar.rate_hz;
  std::vector<RobotStats> stats(drives.size());
  size_t total_planned = 0;
  for (const auto& d : drives) total_planned += d.poses().size();
  ProgressBar progress("sim", static_cast<long>(total_planned), !quiet);
  long scans_done = 0;
  sim_s = 0.0;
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
      progress.update(++scans_done, "robot_" + std::to_string(k));
    }
    if (writer) writer->close();
  }
  progress.finish();
  return stats;
}

void write_sim_json(const fs::path& file, const Scene& scene, uint64_t seed, size_t observed_count,
                    double observed_range, const LidarConfig& lidar, const TrajectoryConfig& route,
                    const std::vector<RobotStats>& stats) {
  const Aabb box = scene.mesh.bounds();
  std::ofstream js(file);
  js << "{\n  \"source\": " << json_string(scene.source) << ",\n  \"seed\": " << seed
     << ",\n  \"triangles\": " << scene.mesh.triangles.size() << ",\n  \"observed_triangles\": " << observed_count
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
  if (!js) throw Error("failed writing '" + file.string() + "'");
}

int run_sim(const SimOptions& o) {
  const bool bench = o.bench;
  const std::optional<fs::path> out = o.out ? std::optional<fs::path>(*o.out) : std::nullopt;
  if (!out && !bench) throw Error("missing required option --out (see --help)");
  const uint64_t seed = static_cast<uint64_t>(o.seed);

  LidarConfig lidar = o.lidar;
  lidar.motion_distortion = o.motion_distortion;
  lidar.seed = seed;
  lidar.validate();
  const double observed_range = o.observed_range.value_or(lidar.max_range);

  TrajectoryConfig route = o.route;
  route.robots = o.robots;
  route.scans = o.scans;
  route.seed = seed;
  route.validate();

  auto t0 = Clock::now();
  const Scene scene = load_scene(o, seed);
  const TriangleMesh& mesh = scene.mesh;
  const double scene_s = seconds_since(t0);
  t0 = Clock::now();
  const Bvh bvh(mesh);
  const double bvh_s = seconds_since(t0);
  const std::vector<Trajectory> drives =
      scene.streets ? street_trajectories(*scene.streets, route) : orbit_trajectories(bvh, route);

  if (out) {
    std::error_code ec;
    fs::create_directories(*out, ec);
    if (ec) throw Error("cannot create '" + out->string() + "': " + ec.message());
    write_ply(*out / "gt_mesh.ply", mesh);
  }

  const LidarSimulator sensor(bvh, lidar);
  ObservedSurface observed(mesh);
  double sim_s = 0.0;
  const std::vector<RobotStats> stats = scan_drives(drives, sensor, lidar, observed_range, observed, out, o.quiet, sim_s);
  const Aabb box = mesh.bounds();
  const size_t observed_count = observed.observed_triangles();
  size_t total_scans = 0, total_points = 0;
  for (const auto& s : stats) {
    total_scans += s.scans;
    total_points += s.points;
  }
  if (out) {
    // The observed parts of the triangles: pieces near a return (see dnmap/sim/observed_surface.hpp).
    write_ply(*out / "gt_observed.ply", observed.extract());
    write_sim_json(*out / "sim.json", scene, seed, observed_count, observed_range, lidar, route, stats);
  }

  const std::string& source = scene.source;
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

}  // namespace

void add_sim_command(CLI::App& app, Action& action) {
  auto o = std::make_shared<SimOptions>();
  auto* sub = app.add_subcommand(
      "sim", "simulate LiDAR robots in a procedural city or a mesh; write KITTI sequences and ground truth");
  sub->footer(
      "Simulates robots driving through a procedural city (or around a given mesh) with a spinning LiDAR "
      "and\n"
      "writes DIR/gt_mesh.ply (the whole scene), DIR/gt_observed.ply (the triangles any beam hit),\n"
      "DIR/sim.json (what was simulated) and one KITTI sequence per robot in DIR/robot_<k>/\n"
      "(velodyne/NNNNNN.bin, poses.txt, calib.txt, times.txt). Read back with inv(Tr) * P * Tr, the LiDAR\n"
      "poses are in the frame of gt_mesh.ply. Progress goes to stderr (--quiet: none).");
  sub->add_option("-o,--out", o->out, "output folder (required unless --bench)")->type_name("DIR");
  // scene
  const char* scene = "Scene";
  sub->add_option("--seed", o->seed, "city layout, routes and noise")
      ->check(CLI::NonNegativeNumber)
      ->group(scene);
  auto* blocks = sub->add_option("--blocks", o->blocks, "city blocks per side (default 3: about 150 x 150 m)")
                     ->check(CLI::Range(1, 50))
                     ->group(scene);
  auto* mesh =
      sub->add_option("--mesh", o->mesh, "scan this PLY/OBJ mesh instead; robots circle its bounding box")
          ->type_name("FILE")
          ->check(CLI::ExistingFile)
          ->excludes(blocks)
          ->group(scene);
  sub->add_option("--mesh-scale", o->mesh_scale,
                  "multiply the mesh's coordinates by S (e.g. 0.001 for millimetres)")
      ->type_name("S")
      ->check(CLI::Range(1e-9, 1e9))
      ->needs(mesh)
      ->group(scene);
  sub->add_flag("--y-up", o->y_up, "the mesh has y up (as assimp exports): turn it to z up")
      ->needs(mesh)
      ->group(scene);
  // robots
  const char* robots = "Robots";
  sub->add_option("-k,--robots", o->robots, "number of robots; routes share the central streets")
      ->check(CLI::Range(1, 64))
      ->group(robots);
  sub->add_option("-n,--scans", o->scans, "scans per robot")->check(CLI::Range(1, 1000000))->group(robots);
  sub->add_option("--spacing", o->route.spacing, "metres between scans")
      ->check(CLI::PositiveNumber)
      ->group(robots);
  sub->add_option("--speed", o->route.speed, "m/s")->check(CLI::PositiveNumber)->group(robots);
  // LiDAR
  const char* lidar = "LiDAR";
  sub->add_option("--beams", o->lidar.beams, "beams (HDL-64E-like elevations, +2 to -24.9 deg)")
      ->check(CLI::Range(1, 1024))
      ->group(lidar);
  sub->add_option("--columns", o->lidar.columns, "firings per revolution")
      ->check(CLI::Range(1, 65535))
      ->group(lidar);
  sub->add_option("--rate", o->lidar.rate_hz, "revolutions per second")
      ->type_name("HZ")
      ->check(CLI::PositiveNumber)
      ->group(lidar);
  sub->add_option("--max-range", o->lidar.max_range, "metres")->check(CLI::PositiveNumber)->group(lidar);
  sub->add_option("--noise", o->lidar.range_noise_sigma, "Gaussian range noise in metres")
      ->type_name("SIGMA")
      ->check(CLI::NonNegativeNumber)
      ->group(lidar);
  sub->add_option("--dropout", o->lidar.dropout, "probability of losing a return")
      ->type_name("P")
      ->check(CLI::Range(0.0, 1.0))
      ->group(lidar);
  sub->add_flag("--motion-distortion", o->motion_distortion,
                "each column fires from the pose at its time in the sweep")
      ->group(lidar);
  sub->add_option("--observed-range", o->observed_range,
                  "gt_observed.ply counts returns up to M metres (default: the max range); match it to the "
                  "mapper's data.max_range for a fair recall")
      ->type_name("M")
      ->check(CLI::PositiveNumber)
      ->group(lidar);
  sub->add_flag("--bench", o->bench,
                "print one JSON line with the simulation throughput (--out optional then)");
  sub->add_flag("-q,--quiet", o->quiet, "no progress output");
  on_selected(*sub, action, [o] { return run_sim(*o); });
}

}  // namespace dnmap::cli
