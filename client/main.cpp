// dnmap-client: a robot (replay a KITTI-layout sequence as submaps), a follower (print tile updates),
// local SDF queries and meshing of the map a server publishes. DDS over the loopback profiles.
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>

#include "dnmap/cli/cli_app.hpp"
#include "dnmap/cli/progress.hpp"
#include "dnmap/client/client_config.hpp"
#include "dnmap/client/submap_publisher.hpp"
#include "dnmap/client/tile_follower.hpp"
#include "dnmap/dataset.hpp"
#include "dnmap/mesher.hpp"
#include "dnmap/shard_map.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"
#include "dnmap/transport/dds_cli.hpp"
#include "dnmap/transport/dds_config.hpp"
#include "dnmap/transport/ros2_messages.hpp"

namespace {

using namespace dnmap;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

// One JSON value on a line of stdout (robot ids and errors escaped; invalid UTF-8 replaced, never thrown).
void print_json(const nlohmann::ordered_json& value) {
  std::cout << value.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) << "\n" << std::flush;
}

// What every subcommand has: its configuration (client_config.hpp: the DDS set-up and the server's
// region geometry) from --config, then --set and the options that stand for a key in the order given.
struct CommonOptions {
  cli::ConfigOptions config;
  cli::PrintConfig print;
  client::ClientConfig settings;  // resolved from the above before the subcommand runs (configured())
};

void add_common_options(CLI::App& sub, CommonOptions& o, bool regions = true) {
  cli::add_config_options(sub, o.config, "YAML file with sections dds, security, regions",
                          "dnmap-client " + sub.get_name() + " --print-config");
  cli::add_print_config(sub, o.print);
  transport::add_dds_options(sub, o.config.sets);
  if (!regions) return;
  cli::add_key_option(sub, "--region-size", o.config.sets, "regions.size",
                      "as --set regions.size=M: the server's regions.size (tiles are keyed by it)")
      ->type_name("M")
      ->check(CLI::Range(1e-3, 1e6))
      ->group("Map");
  cli::add_key_option(sub, "--margin", o.config.sets, "regions.margin",
                      "as --set regions.margin=M: the server's regions.margin (tiles are blended across "
                      "borders over +-margin/2)")
      ->type_name("M")
      ->check(CLI::Range(0.0, 1e6))
      ->group("Map");
}

// The subcommand's configuration resolved, then printed (--print-config) or `run`.
cli::Action configured(CommonOptions& o, cli::Action run) {
  return [&o, run = std::move(run)] {
    cli::apply_config_options(client::client_config_table(), o.settings, o.config);
    o.settings.validate();
    if (o.print.print) {
      std::cout << cli::print_config(client::client_config_table(), o.settings, o.print);
      return cli::kExitOk;
    }
    return run();
  };
}

std::unique_ptr<transport::Participant> participant(transport::DdsOptions options,
                                                    const std::string& robot_id = "") {
  // A robot's identity is its robot id unless named; a reader names its own (e.g. client_0).
  if (!options.security_dir.empty() && options.identity.empty()) options.identity = robot_id;
  const auto dds = transport::resolve_dds(options, transport::DdsEnvironment::current());
  std::fprintf(stderr, "[dnmap-client] %s\n", dds.describe().c_str());
  return transport::Participant::create(dds.config);
}

RegionGrid grid(const CommonOptions& o) {
  return o.settings.grid();
}

struct RobotOptions {
  CommonOptions common;
  std::string data, robot_id;
  double rate = 2.0, timeout = 120;
  double duration = 0;  // > 0: the sequence again and again until this many seconds passed
  int first = 0, last = -1, step = 1;
  long long resend_after = 1500, resend_max = 15000;
};

int run_robot(const RobotOptions& o) {
  DatasetOptions opts;
  opts.first_frame = o.first;
  opts.last_frame = o.last;
  opts.step = o.step;
  const Dataset data = Dataset::open(o.data, opts);
  const double rate = o.rate;
  auto p = participant(o.common.settings.dds, o.robot_id);
  client::PublisherOptions po;
  po.resend_after = std::chrono::milliseconds(o.resend_after);
  po.resend_max = std::chrono::milliseconds(o.resend_max);
  client::SubmapPublisher robot(*p, o.robot_id, po);
  robot.on_ack([](const msg::SubmapAck& a) {
    if (a.status == msg::AckStatus::rejected)
      std::fprintf(stderr, "[robot %s] seq %llu rejected: %s\n", a.robot_id.c_str(),
                   static_cast<unsigned long long>(a.seq), a.reason.c_str());
  });
  const auto start = Clock::now();
  uint64_t bytes = 0;
  // With --duration the sequence repeats: pass k numbers its submaps after pass k-1's (a patrolling robot).
  const uint64_t period = data.size() == 0 ? 1 : static_cast<uint64_t>(data.frame_index(data.size() - 1)) + 1;
  uint64_t sent = 0;
  for (uint64_t pass = 0;; ++pass) {
    if (pass > 0 &&
        (o.duration <= 0 || std::chrono::duration<double>(Clock::now() - start).count() >= o.duration))
      break;
    for (size_t i = 0; i < data.size(); ++i, ++sent) {
      if (o.duration > 0 && std::chrono::duration<double>(Clock::now() - start).count() >= o.duration) break;
      const Scan scan = data.load(i);
      Submap s;
      s.sequence = static_cast<uint64_t>(data.frame_index(i)) + pass * period;
      s.stamp = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
      s.frame_id = "lidar";
      s.position = scan.pose.translation();
      s.orientation = Eigen::Quaterniond(scan.pose.linear());
      s.points = scan.points;
      bytes += sizeof(Vec3f) * s.points.size() + sizeof(float) * s.intensity.size();
      robot.publish(std::move(s));
      if (rate > 0) std::this_thread::sleep_until(start + std::chrono::duration<double>((sent + 1) / rate));
    }
  }
  const bool answered =
      robot.wait_all_answered(std::chrono::milliseconds(static_cast<long long>(o.timeout * 1000)));
  const auto st = robot.stats();
  uint64_t over_quota = 0;  // rejections by the server's store quota (server.store.quota_gb)
  for (const auto& r : robot.rejections()) over_quota += r.reason.rfind("store quota", 0) == 0 ? 1 : 0;
  const nlohmann::ordered_json summary = {
      {"robot", o.robot_id},
      {"published", st.published},
      {"accepted", st.accepted},
      {"duplicate", st.duplicate},
      {"rejected", st.rejected},
      {"rejected_store_quota", over_quota},
      {"resent", st.resent},
      {"unanswered", st.in_flight},
      {"point_bytes", bytes},
      {"seconds", std::round(std::chrono::duration<double>(Clock::now() - start).count() * 100) / 100}};
  print_json(summary);
  return answered && st.rejected == 0 ? 0 : 1;
}

// Waits until the follower holds at least `min_tiles` tiles and no tile has arrived for `settle`
// seconds; with `status`, also until the server reports itself idle (no dirty region, no refinement left)
// in every status sample of that window. Gives up after `timeout` seconds.
void wait_for_map(const client::TileFollower& f, double settle, double timeout, size_t min_tiles,
                  transport::Reader<msg::ServerStatus>* status, bool quiet) {
  const auto start = Clock::now();
  cli::StatusLine progress("[dnmap-client] waiting for the map: ", !quiet);
  size_t work = 0;
  uint64_t last = ~0ull;
  auto last_change = Clock::now();
  bool idle = status == nullptr;
  // Every server's latest report (several with shards: the map is settled when each shard the statuses
  // name is idle).
  std::map<std::string, std::pair<bool, size_t>> servers;  // id -> idle, regions with work
  std::set<std::string> shards;
  while (std::chrono::duration<double>(Clock::now() - start).count() < timeout) {
    const auto st = f.stats();
    if (st.tiles_installed != last) last = st.tiles_installed, last_change = Clock::now();
    if (status) {
      while (auto s = status->take()) {
        // `work` lists refinement still to come; between two refinement updates nothing else shows it.
        // A shard still catching up, or holding submaps for one that is, has work to come too.
        const bool now_idle = s->queue_depth == 0 && s->work.empty() && s->model_version > 0 && s->caught_up &&
                              s->handoffs.empty();
        if (!now_idle) last_change = Clock::now();
        servers[s->server_id] = {now_idle, s->work.size()};
        try {
          const ShardMap named = ShardMap::parse(s->shards);
          shards.insert(named.shards().begin(), named.shards().end());
        } catch (const Error&) {
          // a status that names no sound shard list adds no shard to wait for
        }
      }
      idle = !servers.empty();
      work = 0;
      for (const auto& [id, state] : servers) idle = idle && state.first, work += state.second;
      for (const auto& id : shards) idle = idle && servers.count(id) > 0;
    }
    const std::string state =
        std::to_string(f.tiles().size()) + " tiles, " + std::to_string(st.tiles_installed) + " updates" +
        (status ? (idle ? ", server idle" : ", server busy (" + std::to_string(work) + " regions refining)")
                : "");
    if (idle && f.tiles().size() >= min_tiles &&
        std::chrono::duration<double>(Clock::now() - last_change).count() >= settle) {
      progress.finish(state + ": settled");
      return;
    }
    progress.update(state);
    std::this_thread::sleep_for(50ms);
  }
  std::fprintf(stderr, "dnmap-client: the map did not settle within %.0f s; using what has arrived\n",
               timeout);
}

struct FollowOptions {
  CommonOptions common;
  double duration = 10.0, x = 0, y = 0, radius = 0;
};

int run_follow(const FollowOptions& o) {
  auto p = participant(o.common.settings.dds);
  client::TileFollower f(*p, grid(o.common));
  f.set_area({o.x, o.y, o.radius});
  f.on_tile([](const RegionKey& k, uint64_t v, const std::string& error) {
    nlohmann::ordered_json line = {
        {"region", {k.x, k.y}}, {"tile_version", v}, {"status", error.empty() ? "installed" : "rejected"}};
    if (!error.empty()) line["error"] = error;
    print_json(line);
    std::fflush(stdout);
  });
  std::this_thread::sleep_for(std::chrono::duration<double>(o.duration));
  return 0;
}

struct QueryOptions {
  CommonOptions common;
  std::string points;
  double settle = 1.0, timeout = 30.0;
  bool normals = false, quiet = false, wait_idle = false;
};

int run_query(const QueryOptions& opt) {
  std::vector<Vec3f> pts;
  std::ifstream file;
  std::istream* in = &std::cin;
  if (!opt.points.empty()) {
    file.open(opt.points);
    if (!file) throw Error("cannot read points file '" + opt.points + "'");
    in = &file;
  }
  std::string line;
  for (int n = 1; std::getline(*in, line); ++n) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    Vec3f v;
    if (!(ls >> v.x() >> v.y() >> v.z()) || !v.allFinite())
      throw Error("points line " + std::to_string(n) + ": expected 'x y z'");
    pts.push_back(v);
  }
  auto p = participant(opt.common.settings.dds);
  client::TileFollower f(*p, grid(opt.common));
  auto status = p->create_reader<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos());
  wait_for_map(f, opt.settle, opt.timeout, 1, opt.wait_idle ? &status : nullptr, opt.quiet);
  std::vector<float> d(pts.size());
  std::vector<Vec3f> g(pts.size());
  std::vector<uint8_t> o(pts.size());
  if (opt.normals)
    f.tiles().query_normals(pts, d, g, o);
  else
    f.tiles().query_gradient(pts, d, g, o);
  for (size_t i = 0; i < pts.size(); ++i)
    std::printf("%.4f %.4f %.4f %.5f %.5f %.5f %.5f %d\n", pts[i].x(), pts[i].y(), pts[i].z(), d[i], g[i].x(),
                g[i].y(), g[i].z(), o[i]);
  return 0;
}

struct MeshOptions {
  CommonOptions common;
  std::string out, box;
  double resolution = 0.1, settle = 3.0, timeout = 60.0;
  int min_tiles = 1;
  long long query_bench = 0;
  bool wait_idle = false, quiet = false;
};

int run_mesh(const MeshOptions& o) {
  auto p = participant(o.common.settings.dds);
  client::TileFollower f(*p, grid(o.common));
  auto status = p->create_reader<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos());
  wait_for_map(f, o.settle, o.timeout, static_cast<size_t>(o.min_tiles), o.wait_idle ? &status : nullptr,
               o.quiet);
  if (f.tiles().size() == 0) throw Error("no tile arrived: is a server publishing on this domain?");
  MesherConfig mc;
  mc.resolution = static_cast<float>(o.resolution);
  if (!o.box.empty()) {
    float v[6];
    if (std::sscanf(o.box.c_str(), "%f,%f,%f,%f,%f,%f", v, v + 1, v + 2, v + 3, v + 4, v + 5) != 6)
      throw Error("--box takes x0,y0,z0,x1,y1,z1");
    Aabb b;
    b.min = Vec3f(v[0], v[1], v[2]);
    b.max = Vec3f(v[3], v[4], v[5]);
    mc.box = b;
  }
  cli::StatusLine progress("[dnmap-client] ", !o.quiet);
  progress.finish("meshing " + std::to_string(f.tiles().size()) + " tiles at " +
                  std::to_string(mc.resolution).substr(0, 5) + " m");
  const TriangleMesh mesh = extract_mesh(f.tiles(), mc);
  write_ply(o.out, mesh);
  progress.finish("meshed: " + std::to_string(mesh.triangles.size()) + " triangles -> " + o.out);
  const auto st = f.stats();
  // What the client holds now: the current version of every tile as a full snapshot would carry it.
  // Beside it, the paper's count of the same tiles (Rep. + 8 bytes per octree voxel, margins included).
  uint64_t map_bytes = 0, paper_total_bytes = 0;
  for (const auto& [key, entry] : *f.tiles().snapshot()) {
    if (const auto map = std::dynamic_pointer_cast<const BakedMap>(entry.field)) {
      map_bytes += kTileHeaderSize + encode_map_delta(nullptr, 0, *map).size();
      paper_total_bytes += storage(*map).total_bytes;
    }
  }
  double qps = 0, gqps = 0;
  if (const auto n = static_cast<size_t>(o.query_bench); n > 0 && !mesh.vertices.empty()) {
    // Points within 10 cm of the surface, batches of 64k as a planner would send them.
    std::vector<Vec3f> pts(n);
    uint64_t x = 12345;
    auto next = [&x] {
      x ^= x << 13, x ^= x >> 7, x ^= x << 17;
      return static_cast<float>(x % 2001) / 10000.0f - 0.1f;
    };
    for (size_t i = 0; i < n; ++i)
      pts[i] = mesh.vertices[i % mesh.vertices.size()] + Vec3f(next(), next(), next());
    std::vector<float> d(n);
    std::vector<Vec3f> g(n);
    std::vector<uint8_t> seen(n);
    const size_t batch = 65536;
    auto t0 = Clock::now();
    for (size_t i = 0; i < n; i += batch) {
      const size_t m = std::min(batch, n - i);
      f.tiles().query(std::span(pts).subspan(i, m), std::span(d).subspan(i, m),
                      std::span(seen).subspan(i, m));
    }
    qps = static_cast<double>(n) / std::chrono::duration<double>(Clock::now() - t0).count();
    t0 = Clock::now();
    for (size_t i = 0; i < n; i += batch) {
      const size_t m = std::min(batch, n - i);
      f.tiles().query_gradient(std::span(pts).subspan(i, m), std::span(d).subspan(i, m),
                               std::span(g).subspan(i, m), std::span(seen).subspan(i, m));
    }
    gqps = static_cast<double>(n) / std::chrono::duration<double>(Clock::now() - t0).count();
  }
  const nlohmann::ordered_json summary = {{"tiles", f.tiles().size()},
                                          {"tile_bytes", st.tile_bytes},
                                          {"tiles_received", st.tiles_installed},
                                          {"tiles_rejected", st.tiles_rejected},
                                          {"bytes_streamed", st.bytes_received},
                                          {"snapshots_received", st.snapshots_received},
                                          {"deltas_received", st.deltas_received},
                                          {"deltas_applied", st.deltas_applied},
                                          {"delta_gaps", st.delta_gaps},
                                          {"map_bytes", map_bytes},
                                          {"paper_total_bytes", paper_total_bytes},
                                          {"triangles", mesh.triangles.size()},
                                          {"queries_per_s", std::round(qps)},
                                          {"grad_queries_per_s", std::round(gqps)},
                                          {"out", o.out}};
  print_json(summary);
  return 0;
}

struct RvizOptions {
  CommonOptions common;
  std::string topic = "dnmap_map", frame = "map", ns = "dnmap";
  double resolution = 0.2, period = 1.0, duration = 0;
  int min_component = 50;
};

std::atomic<bool> g_stop{false};
extern "C" void on_stop_signal(int) {
  g_stop = true;
}

// A region's id among the markers: stable across updates, distinct for |x|, |y| < 32768.
int32_t marker_id(const RegionKey& k) {
  return static_cast<int32_t>((static_cast<uint32_t>(k.x & 0xffff) << 16) |
                              static_cast<uint32_t>(k.y & 0xffff));
}

// Follows the tiles and publishes each region's mesh as a visualization_msgs/msg/Marker TRIANGLE_LIST on
// rt/<topic> (transient-local, so RViz started later gets the whole map), re-meshed at most once per
// --period after its tile changed; a region whose mesh is empty is deleted. One JSON line per marker.
int run_rviz(const RvizOptions& o) {
  auto p = participant(o.common.settings.dds);
  const RegionGrid regions = grid(o.common);
  client::TileFollower f(*p, regions);
  auto markers = p->create_writer<ros2::Marker>(transport::ros_topic(o.topic), transport::ros_marker_qos());
  std::mutex mutex;
  std::set<RegionKey> changed;
  f.on_tile([&](const RegionKey& k, uint64_t, const std::string& error) {
    if (!error.empty()) return;
    std::lock_guard lock(mutex);
    changed.insert(k);
  });
  {
    std::lock_guard lock(mutex);
    for (const auto& [key, entry] : *f.tiles().snapshot()) changed.insert(key);
  }
  std::signal(SIGINT, on_stop_signal);
  std::signal(SIGTERM, on_stop_signal);
  std::fprintf(stderr, "[dnmap-client] publishing the map for RViz on %s (frame %s)\n",
               transport::ros_topic(o.topic).c_str(), o.frame.c_str());
  const auto start = Clock::now();
  while (!g_stop &&
         (o.duration <= 0 || std::chrono::duration<double>(Clock::now() - start).count() < o.duration)) {
    std::set<RegionKey> due;  // regions whose tile changed since their last marker
    {
      std::lock_guard lock(mutex);
      due.swap(changed);
    }
    const Aabb leaves = due.empty() ? Aabb{} : leaf_bounds(f.tiles());  // once per batch: the z range
    for (const RegionKey& k : due) {
      MesherConfig mc;
      mc.resolution = static_cast<float>(o.resolution);
      mc.min_component_triangles = o.min_component;
      Aabb box = regions.bounds(k);  // the region itself: neighbours mesh their own side of a border
      box.min.z() = leaves.min.z();
      box.max.z() = leaves.max.z();
      ros2::Marker m;
      m.header.frame_id = o.frame;
      const double now =
          std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
      m.header.stamp = {static_cast<int32_t>(now), static_cast<uint32_t>((now - std::floor(now)) * 1e9)};
      m.ns = o.ns;
      m.id = marker_id(k);
      m.color = {0.75f, 0.75f, 0.8f, 1.0f};
      if (!box.empty()) {
        mc.box = box;
        const TriangleMesh mesh = extract_mesh(f.tiles(), mc);
        m.points.reserve(3 * mesh.triangles.size());
        for (const auto& t : mesh.triangles)
          for (int c = 0; c < 3; ++c) m.points.push_back(mesh.vertices[t[c]].cast<double>());
      }
      m.action = m.points.empty() ? ros2::Marker::DELETE : ros2::Marker::ADD;
      markers.write(m);
      print_json({{"region", {k.x, k.y}},
                  {"marker_id", m.id},
                  {"triangles", m.points.size() / 3},
                  {"action", m.points.empty() ? "delete" : "add"}});
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(o.period));
  }
  return 0;
}

void add_rviz(CLI::App& app, cli::Action& action) {
  auto o = std::make_shared<RvizOptions>();
  auto* sub =
      app.add_subcommand("rviz", "publish the map as visualization_msgs/msg/Marker triangle lists for RViz");
  sub->footer(
      "Follows the map and publishes one visualization_msgs/msg/Marker (TRIANGLE_LIST, namespace --ns, id "
      "from\n"
      "the region key) per region on the ROS 2 topic rt/<topic>, with the ROS 2 type name\n"
      "visualization_msgs::msg::dds_::Marker_ (reliable, transient-local: RViz set to 'Transient Local'\n"
      "durability gets the whole map). Each region is re-meshed when its tile changes, at most once per\n"
      "--period. Prints one JSON line per marker published. Runs until SIGINT/SIGTERM or --duration.");
  sub->add_option("-t,--topic", o->topic, "ROS 2 topic (without rt/)");
  sub->add_option("-f,--frame", o->frame, "header.frame_id of the markers (the server's map frame)");
  sub->add_option("--ns", o->ns, "marker namespace");
  sub->add_option("-r,--resolution", o->resolution, "mesh grid spacing in metres")
      ->type_name("M")
      ->check(CLI::Range(1e-3, 100.0));
  sub->add_option("--min-component", o->min_component, "drop mesh pieces with fewer triangles")
      ->type_name("N")
      ->check(CLI::NonNegativeNumber);
  sub->add_option("--period", o->period, "seconds between re-meshing rounds")
      ->type_name("S")
      ->check(CLI::Range(0.01, 3600.0));
  sub->add_option("--duration", o->duration, "stop after S seconds (0: on SIGINT/SIGTERM)")
      ->type_name("S")
      ->check(CLI::NonNegativeNumber);
  add_common_options(*sub, o->common);
  cli::on_selected(*sub, action, configured(o->common, [o] { return run_rviz(*o); }));
}

// The subcommands' options and help.
void add_robot(CLI::App& app, cli::Action& action) {
  auto o = std::make_shared<RobotOptions>();
  auto* sub = app.add_subcommand("robot", "replay a KITTI-layout sequence as a robot: one submap per scan");
  sub->footer(
      "Replays a KITTI-layout sequence (velodyne/*.bin, poses.txt, calib.txt) as a robot: one submap per "
      "scan\n"
      "(sequence number = frame index), re-sent until acknowledged: after --resend-after ms, then twice as\n"
      "long each time up to --resend-max ms, with jitter. --rate 0 sends as fast as acks allow.\n"
      "Prints one JSON summary on stdout. Exit 0 when every submap was accepted (or already stored), 1 when\n"
      "any was rejected or unanswered.");
  sub->add_option("-d,--data", o->data, "the sequence")->type_name("DIR")->required();
  sub->add_option("-r,--robot-id", o->robot_id, "this robot's id")->type_name("ID")->required();
  sub->add_option("--rate", o->rate, "scans per second (0: as fast as acks allow)")
      ->type_name("HZ")
      ->check(CLI::Range(0.0, 1e6));
  sub->add_option("--first", o->first, "first frame")->check(CLI::NonNegativeNumber);
  sub->add_option("--last", o->last, "last frame, inclusive (-1: the last)")->check(CLI::Range(-1, 1 << 30));
  sub->add_option("--step", o->step, "every N-th frame")->check(CLI::Range(1, 1 << 30));
  sub->add_option("--duration", o->duration,
                  "repeat the sequence until S seconds passed, numbering each pass after the last (0: once)")
      ->type_name("S")
      ->check(CLI::Range(0.0, 1e7));
  sub->add_option("--resend-after", o->resend_after, "re-send an unanswered submap after MS milliseconds")
      ->type_name("MS")
      ->check(CLI::Range(1LL, 3600000LL));
  sub->add_option("--resend-max", o->resend_max, "longest wait between re-sends (the waits double up to it)")
      ->type_name("MS")
      ->check(CLI::Range(1LL, 3600000LL));
  sub->add_option("--timeout", o->timeout, "seconds to wait for the last answers")
      ->type_name("S")
      ->check(CLI::Range(0.0, 1e6));
  add_common_options(*sub, o->common, false);
  cli::on_selected(*sub, action, configured(o->common, [o] { return run_robot(*o); }));
}

void add_follow(CLI::App& app, cli::Action& action) {
  auto o = std::make_shared<FollowOptions>();
  auto* sub =
      app.add_subcommand("follow", "print one JSON line per tile update received (installed or rejected)");
  sub->add_option("--duration", o->duration, "seconds to follow")
      ->type_name("S")
      ->check(CLI::Range(0.0, 1e7));
  sub->add_option("-x,--x", o->x, "centre of the followed area (with --radius)");
  sub->add_option("-y,--y", o->y, "centre of the followed area (with --radius)");
  sub->add_option("--radius", o->radius, "follow only the regions within R of (x, y) (0: all)")
      ->type_name("R")
      ->check(CLI::NonNegativeNumber);
  add_common_options(*sub, o->common);
  cli::on_selected(*sub, action, configured(o->common, [o] { return run_follow(*o); }));
}

void add_query(CLI::App& app, cli::Action& action) {
  auto o = std::make_shared<QueryOptions>();
  auto* sub = app.add_subcommand("query", "SDF and gradient at the points read, from the followed tiles");
  sub->footer(
      "Reads 'x y z' lines (from FILE or stdin), waits for the map, prints 'x y z sdf gx gy gz observed'\n"
      "(--normals: the unit normal nx ny nz instead of the gradient).");
  sub->add_option("-p,--points", o->points, "points file (default: stdin)")
      ->type_name("FILE")
      ->check(CLI::ExistingFile);
  sub->add_option("--settle", o->settle, "seconds without a new tile before answering")
      ->type_name("S")
      ->check(CLI::Range(0.0, 1e6));
  sub->add_option("--timeout", o->timeout, "seconds to wait for the map at most")
      ->type_name("S")
      ->check(CLI::Range(0.0, 1e7));
  sub->add_flag("--normals", o->normals, "the unit normal instead of the gradient");
  sub->add_flag("--wait-idle", o->wait_idle,
                "also wait for the server (every shard the statuses name) to report no work left");
  sub->add_flag("-q,--quiet", o->quiet, "no progress on stderr");
  add_common_options(*sub, o->common);
  cli::on_selected(*sub, action, configured(o->common, [o] { return run_query(*o); }));
}

void add_mesh(CLI::App& app, cli::Action& action) {
  auto o = std::make_shared<MeshOptions>();
  auto* sub = app.add_subcommand("mesh", "follow the map until it settles, then mesh it (or a box) to PLY");
  sub->footer(
      "Follows the map until no tile arrived for --settle seconds, then meshes it (or a box) to PLY and "
      "prints\n"
      "one JSON summary on stdout (progress on stderr). --query-bench N then times N SDF queries (and N "
      "with\n"
      "gradient) at points near the mesh. --wait-idle also waits for the server's status to report no dirty\n"
      "region and no refinement left.");
  sub->add_option("-o,--out", o->out, "output PLY")->type_name("FILE.ply")->required();
  sub->add_option("-r,--resolution", o->resolution, "grid spacing in metres")
      ->type_name("M")
      ->check(CLI::Range(1e-4, 100.0));
  sub->add_option("--box", o->box, "mesh only inside this box")->type_name("x0,y0,z0,x1,y1,z1");
  sub->add_option("--settle", o->settle, "seconds without a new tile before meshing")
      ->type_name("S")
      ->check(CLI::Range(0.0, 1e6));
  sub->add_option("--timeout", o->timeout, "seconds to wait for the map at most")
      ->type_name("S")
      ->check(CLI::Range(0.0, 1e7));
  sub->add_option("--min-tiles", o->min_tiles, "wait for at least N tiles")
      ->type_name("N")
      ->check(CLI::Range(0, 1 << 30));
  sub->add_option("--query-bench", o->query_bench, "then time N SDF queries near the mesh")
      ->type_name("N")
      ->check(CLI::Range(0LL, 1LL << 32));
  sub->add_flag("--wait-idle", o->wait_idle,
                "also wait for the server (every shard the statuses name) to report no work left");
  sub->add_flag("-q,--quiet", o->quiet, "no progress on stderr");
  add_common_options(*sub, o->common);
  cli::on_selected(*sub, action, configured(o->common, [o] { return run_mesh(*o); }));
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "dnmap-client: a robot (replay a sequence as submaps), a follower (print tile updates), local SDF "
      "queries\n"
      "and meshing of the map a server publishes. DDS over the loopback profiles unless told otherwise."};
  cli::setup_app(app, "dnmap-client");
  cli::Action action;
  add_robot(app, action);
  add_follow(app, action);
  add_query(app, action);
  add_mesh(app, action);
  add_rviz(app, action);
  app.require_subcommand(1);
  return cli::run_app(app, argc, argv, [&] { return action(); });
}
