// dnmap-client: a robot (replay a KITTI-layout sequence as submaps), a follower (print tile updates),
// local SDF queries and meshing of the map a server publishes. DDS over the loopback profiles.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>

#include "dnmap/args.hpp"
#include "dnmap/dataset.hpp"
#include "dnmap/mesher.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"
#include "dnmap/transport/dds_config.hpp"
#include "submap_publisher.hpp"
#include "tile_follower.hpp"

namespace {

using namespace dnmap;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

// One JSON value on a line of stdout (robot ids and errors escaped; invalid UTF-8 replaced, never thrown).
void print_json(const nlohmann::ordered_json& value) {
  std::cout << value.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) << "\n" << std::flush;
}

std::set<std::string> with_dds(std::set<std::string> options) {
  options.insert(transport::dds_option_names().begin(), transport::dds_option_names().end());
  return options;
}

std::unique_ptr<transport::Participant> participant(const Args& args) {
  transport::DdsOptions options = transport::dds_options(args);
  // A robot's identity is its robot id unless named; a reader names its own (e.g. client_0).
  if (!options.security_dir.empty() && options.identity.empty()) options.identity = args.get_or("robot-id", "");
  const auto dds = transport::resolve_dds(options, transport::DdsEnvironment::current());
  std::fprintf(stderr, "[dnmap-client] %s\n", dds.describe().c_str());
  return transport::Participant::create(dds.config);
}

// The server's regions.size and regions.margin: tiles are keyed by the first, and the second bounds how far
// beyond its region a tile may answer when neighbouring tiles are blended at a border.
RegionGrid grid(const Args& args) {
  return RegionGrid(args.get_double("region-size", 50.0), args.get_double("margin", 3.0));
}

const std::string kDdsHelp = std::string(transport::kDdsOptionsHelp) +
    "  --region-size M, --margin M   the server's regions.size and regions.margin (default 50, 3);\n"
    "                                tiles are blended across borders over +-margin/2\n";

int cmd_robot(int argc, char** argv) {
  const Args args(argc, argv,
                  with_dds({"data", "robot-id", "rate", "first", "last", "step", "resend-after", "resend-max", "timeout"}),
                  {"help"});
  if (args.flag("help")) {
    std::cout
        << "usage: dnmap-client robot --data DIR --robot-id ID [--rate HZ] [--first N --last N --step N]\n"
           "Replays a KITTI-layout sequence (velodyne/*.bin, poses.txt, calib.txt) as a robot: one submap "
           "per scan\n"
           "(sequence number = frame index), re-sent until acknowledged: after --resend-after ms (1500), "
           "then\n"
           "twice as long each time up to --resend-max ms (15000), with jitter. --rate 0 sends as fast as "
           "acks allow.\n"
           "Exit 0 when every submap was accepted (or already stored), 1 when any was rejected or "
           "unanswered.\n"
        << kDdsHelp;
    return 0;
  }
  DatasetOptions opts;
  opts.first_frame = static_cast<int>(args.get_int("first", 0));
  opts.last_frame = static_cast<int>(args.get_int("last", -1));
  opts.step = static_cast<int>(args.get_int("step", 1));
  const Dataset data = Dataset::open(args.require("data"), opts);
  const double rate = args.get_double("rate", 2.0);
  auto p = participant(args);
  client::PublisherOptions po;
  po.resend_after = std::chrono::milliseconds(args.get_int("resend-after", 1500));
  po.resend_max = std::chrono::milliseconds(args.get_int("resend-max", 15000));
  client::SubmapPublisher robot(*p, args.require("robot-id"), po);
  robot.on_ack([](const msg::SubmapAck& a) {
    if (a.status == msg::AckStatus::rejected)
      std::fprintf(stderr, "[robot %s] seq %llu rejected: %s\n", a.robot_id.c_str(),
                   static_cast<unsigned long long>(a.seq), a.reason.c_str());
  });
  const auto start = Clock::now();
  uint64_t bytes = 0;
  for (size_t i = 0; i < data.size(); ++i) {
    const Scan scan = data.load(i);
    Submap s;
    s.sequence = static_cast<uint64_t>(data.frame_index(i));
    s.stamp = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
    s.frame_id = "lidar";
    s.position = scan.pose.translation();
    s.orientation = Eigen::Quaterniond(scan.pose.linear());
    s.points = scan.points;
    bytes += sizeof(Vec3f) * s.points.size() + sizeof(float) * s.intensity.size();
    robot.publish(std::move(s));
    if (rate > 0) std::this_thread::sleep_until(start + std::chrono::duration<double>((i + 1) / rate));
  }
  const bool answered =
      robot.wait_all_answered(std::chrono::milliseconds(args.get_int("timeout", 120) * 1000));
  const auto st = robot.stats();
  const nlohmann::ordered_json summary = {
      {"robot", args.require("robot-id")}, {"published", st.published}, {"accepted", st.accepted},
      {"duplicate", st.duplicate},         {"rejected", st.rejected},   {"resent", st.resent},
      {"unanswered", st.in_flight},        {"point_bytes", bytes},
      {"seconds", std::round(std::chrono::duration<double>(Clock::now() - start).count() * 100) / 100}};
  print_json(summary);
  return answered && st.rejected == 0 ? 0 : 1;
}

// Waits until the follower holds at least `min_tiles` tiles and no tile has arrived for `settle`
// seconds; with `status`, also until the server reports itself idle (no dirty region, no refinement left)
// in every status sample of that window. Gives up after `timeout` seconds.
void wait_for_map(const client::TileFollower& f, double settle, double timeout, size_t min_tiles,
                  transport::Reader<msg::ServerStatus>* status = nullptr) {
  const auto start = Clock::now();
  uint64_t last = ~0ull;
  auto last_change = Clock::now();
  bool idle = status == nullptr;
  while (std::chrono::duration<double>(Clock::now() - start).count() < timeout) {
    const auto st = f.stats();
    if (st.tiles_installed != last) last = st.tiles_installed, last_change = Clock::now();
    if (status)
      while (auto s = status->take()) {
        // `work` lists refinement still to come; between two refinement updates nothing else shows it.
        const bool now_idle = s->queue_depth == 0 && s->work.empty() && s->model_version > 0;
        if (!now_idle) last_change = Clock::now();
        idle = now_idle;
      }
    if (idle && f.tiles().size() >= min_tiles &&
        std::chrono::duration<double>(Clock::now() - last_change).count() >= settle)
      return;
    std::this_thread::sleep_for(50ms);
  }
  std::fprintf(stderr, "dnmap-client: the map did not settle within %.0f s; using what has arrived\n",
               timeout);
}

int cmd_follow(int argc, char** argv) {
  const Args args(argc, argv, with_dds({"region-size", "margin", "duration", "x", "y", "radius"}), {"help"});
  if (args.flag("help")) {
    std::cout << "usage: dnmap-client follow [--duration S] [--x X --y Y --radius R]\n"
                 "Prints one JSON line per tile update received (installed or rejected).\n"
              << kDdsHelp;
    return 0;
  }
  auto p = participant(args);
  client::TileFollower f(*p, grid(args));
  f.set_area({args.get_double("x", 0), args.get_double("y", 0), args.get_double("radius", 0)});
  f.on_tile([](const RegionKey& k, uint64_t v, const std::string& error) {
    nlohmann::ordered_json line = {{"region", {k.x, k.y}},
                                   {"tile_version", v},
                                   {"status", error.empty() ? "installed" : "rejected"}};
    if (!error.empty()) line["error"] = error;
    print_json(line);
    std::fflush(stdout);
  });
  std::this_thread::sleep_for(std::chrono::duration<double>(args.get_double("duration", 10.0)));
  return 0;
}

int cmd_query(int argc, char** argv) {
  const Args args(argc, argv, with_dds({"region-size", "margin", "points", "settle", "timeout"}),
                  {"help", "normals"});
  if (args.flag("help")) {
    std::cout << "usage: dnmap-client query [--points FILE] [--settle S] [--timeout S] [--normals]\n"
                 "Reads 'x y z' lines (from FILE or stdin), waits for the map, prints 'x y z sdf gx gy gz "
                 "observed'\n(--normals: the unit normal nx ny nz instead of the gradient).\n"
              << kDdsHelp;
    return 0;
  }
  std::vector<Vec3f> pts;
  std::ifstream file;
  std::istream* in = &std::cin;
  if (auto path = args.get("points")) {
    file.open(*path);
    if (!file) throw Error("cannot read points file '" + *path + "'");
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
  auto p = participant(args);
  client::TileFollower f(*p, grid(args));
  wait_for_map(f, args.get_double("settle", 1.0), args.get_double("timeout", 30.0), 1);
  std::vector<float> d(pts.size());
  std::vector<Vec3f> g(pts.size());
  std::vector<uint8_t> o(pts.size());
  if (args.flag("normals"))
    f.tiles().query_normals(pts, d, g, o);
  else
    f.tiles().query_gradient(pts, d, g, o);
  for (size_t i = 0; i < pts.size(); ++i)
    std::printf("%.4f %.4f %.4f %.5f %.5f %.5f %.5f %d\n", pts[i].x(), pts[i].y(), pts[i].z(), d[i], g[i].x(),
                g[i].y(), g[i].z(), o[i]);
  return 0;
}

int cmd_mesh(int argc, char** argv) {
  const Args args(argc, argv,
                  with_dds({"region-size", "margin", "out", "resolution", "box", "settle", "timeout",
                            "min-tiles", "query-bench"}),
                  {"help", "wait-idle"});
  if (args.flag("help")) {
    std::cout
        << "usage: dnmap-client mesh --out FILE.ply [--resolution M] [--box x0,y0,z0,x1,y1,z1] [--settle S]\n"
           "Follows the map until no tile arrived for --settle seconds, then meshes it (or a box) to PLY.\n"
           "--query-bench N then times N SDF queries (and N with gradient) at points near the mesh.\n"
           "--wait-idle also waits for the server's status to report no dirty region and no refinement left.\n"
        << kDdsHelp;
    return 0;
  }
  auto p = participant(args);
  client::TileFollower f(*p, grid(args));
  auto status = p->create_reader<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos());
  wait_for_map(f, args.get_double("settle", 3.0), args.get_double("timeout", 60.0),
               static_cast<size_t>(args.get_int("min-tiles", 1)), args.flag("wait-idle") ? &status : nullptr);
  if (f.tiles().size() == 0) throw Error("no tile arrived: is a server publishing on this domain?");
  MesherConfig mc;
  mc.resolution = static_cast<float>(args.get_double("resolution", 0.1));
  if (auto box = args.get("box")) {
    float v[6];
    if (std::sscanf(box->c_str(), "%f,%f,%f,%f,%f,%f", v, v + 1, v + 2, v + 3, v + 4, v + 5) != 6)
      throw Error("--box takes x0,y0,z0,x1,y1,z1");
    Aabb b;
    b.min = Vec3f(v[0], v[1], v[2]);
    b.max = Vec3f(v[3], v[4], v[5]);
    mc.box = b;
  }
  const TriangleMesh mesh = extract_mesh(f.tiles(), mc);
  write_ply(args.require("out"), mesh);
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
  if (const auto n = static_cast<size_t>(args.get_int("query-bench", 0)); n > 0 && !mesh.vertices.empty()) {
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
    std::vector<uint8_t> o(n);
    const size_t batch = 65536;
    auto t0 = Clock::now();
    for (size_t i = 0; i < n; i += batch) {
      const size_t m = std::min(batch, n - i);
      f.tiles().query(std::span(pts).subspan(i, m), std::span(d).subspan(i, m), std::span(o).subspan(i, m));
    }
    qps = static_cast<double>(n) / std::chrono::duration<double>(Clock::now() - t0).count();
    t0 = Clock::now();
    for (size_t i = 0; i < n; i += batch) {
      const size_t m = std::min(batch, n - i);
      f.tiles().query_gradient(std::span(pts).subspan(i, m), std::span(d).subspan(i, m),
                               std::span(g).subspan(i, m), std::span(o).subspan(i, m));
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
                                          {"out", args.require("out")}};
  print_json(summary);
  return 0;
}

void usage() {
  std::cout << "usage: dnmap-client <robot|follow|query|mesh> [options]   (--help on each)\n";
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || std::string(argv[1]) == "--help") {
    usage();
    return argc < 2 ? 2 : 0;
  }
  const std::string cmd = argv[1];
  try {
    if (cmd == "robot") return cmd_robot(argc - 2, argv + 2);
    if (cmd == "follow") return cmd_follow(argc - 2, argv + 2);
    if (cmd == "query") return cmd_query(argc - 2, argv + 2);
    if (cmd == "mesh") return cmd_mesh(argc - 2, argv + 2);
    std::cerr << "dnmap-client: unknown command '" << cmd << "'\n";
    usage();
    return 2;
  } catch (const Error& e) {
    std::cerr << "dnmap-client " << cmd << ": error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "dnmap-client " << cmd << ": internal error: " << e.what() << "\n";
    return 1;
  }
}
