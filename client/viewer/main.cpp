// dnmap-viewer: follows the map a server publishes, like any client, and shows it in a browser: it
// serves the page (three.js from Debian's libjs-three) and streams region meshes over WebSocket.
#include <csignal>
#include <cstdio>
#include <iostream>
#include <memory>
#include <thread>

#include "dnmap/args.hpp"
#include "dnmap/install_dirs.hpp"
#include "dnmap/transport/dds_config.hpp"
#include "tile_follower.hpp"
#include "viewer.hpp"

namespace {

using namespace dnmap;
using namespace std::chrono_literals;

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) { g_stop = true; }

constexpr const char* kHelp =
    "usage: dnmap-viewer [options]\n"
    "Follows the model and tiles on a DDS domain and serves a live 3D view of the map to browsers.\n"
    "  --bind ADDR                   address to listen on (default 127.0.0.1: this machine only)\n"
    "  --port N                      HTTP/WebSocket port (default 8090; 0 picks a free one)\n"
    "  --resolution M                mesh grid spacing for the browser (default 0.2)\n"
    "  --min-component N             drop mesh pieces with fewer triangles (default 50)\n"
    "  --x X --y Y --radius R        follow only the regions within R of (x, y) (default: all)\n"
    "  --max-connections N           browsers and HTTP connections at once (default 64)\n"
    "  --stall-seconds S             disconnect a browser that has not read for S seconds (default 10)\n"
    "  --web-dir DIR, --three-dir DIR  the page and three.js (defaults: the project's, Debian's)\n"
    "  --duration S                  stop after S seconds (default: on SIGINT/SIGTERM)\n"
    "  --region-size M, --margin M   the server's regions.size and regions.margin (default 50, 3)\n"
    "Prints the page's URL on its first line of output.\n";

int run(int argc, char** argv) {
  const Args args(argc, argv,
                  {"vendor", "domain", "profile-dir", "dds-profile", "region-size", "margin", "bind", "port", "resolution",
                   "min-component", "x", "y", "radius", "max-connections", "stall-seconds", "web-dir",
                   "three-dir", "duration", "security", "identity"},
                  {"help"});
  if (args.flag("help")) {
    std::cout << kHelp << transport::kDdsOptionsHelp;
    return 0;
  }
  viewer::ViewerConfig vc;
  vc.web.bind = args.get_or("bind", "127.0.0.1");
  const long long port = args.get_int("port", 8090);
  if (port < 0 || port > 65535) throw Error("--port must be in [0, 65535]");
  vc.web.port = static_cast<uint16_t>(port);
  vc.web.web_dir = args.get_or("web-dir", data_dir("viewer", DNMAP_VIEWER_WEB_DIR));
  vc.web.three_dir = args.get_or("three-dir", vc.web.three_dir);
  const long long max_connections = args.get_int("max-connections", 64);
  if (max_connections < 1) throw Error("--max-connections must be at least 1");
  vc.web.max_connections = static_cast<size_t>(max_connections);
  vc.web.stall_seconds = args.get_double("stall-seconds", 10.0);
  vc.mesher.resolution = static_cast<float>(args.get_double("resolution", 0.2));
  vc.mesher.min_component_triangles = static_cast<int>(args.get_int("min-component", 50));
  vc.mesher.validate();
  vc.web.validate();

  const auto dds = transport::resolve_dds(transport::dds_options(args), transport::DdsEnvironment::current());
  std::fprintf(stderr, "[dnmap-viewer] %s\n", dds.describe().c_str());
  auto participant = transport::Participant::create(dds.config);
  const RegionGrid grid(args.get_double("region-size", 50.0), args.get_double("margin", 3.0));

  client::TileFollower follower(*participant, grid);
  // Shared with the follower's callback, which may still run on the follower's thread while run() returns.
  const auto shared_view = std::make_shared<viewer::Viewer>(follower.tiles(), vc);
  viewer::Viewer& view = *shared_view;
  follower.on_tile([weak = std::weak_ptr<viewer::Viewer>(shared_view)](const RegionKey& key, uint64_t version,
                                                                       const std::string& error) {
    // A rejected tile leaves the region as it was.
    if (const auto v = weak.lock(); v && error.empty()) v->tile_changed(key, version);
  });
  follower.set_area({args.get_double("x", 0), args.get_double("y", 0), args.get_double("radius", 0)});
  // Tiles installed before the callback was set (transient-local history arriving at once).
  for (const auto& [key, entry] : *follower.tiles().snapshot()) view.tile_changed(key, entry.tile_version);
  auto status = participant->create_reader<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos());

  std::printf("dnmap-viewer: serving %s (domain %d, %s%s)\n", view.url().c_str(), participant->domain_id(),
              args.get_or("vendor", "fastdds").c_str(), participant->secure() ? ", secured" : "");
  std::fflush(stdout);
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  const double duration = args.get_double("duration", 0);
  const auto start = std::chrono::steady_clock::now();
  auto last_state = start - 1s;
  while (!g_stop) {
    while (auto s = status.take()) view.server_status(*s);
    const auto now = std::chrono::steady_clock::now();
    if (now - last_state >= 1s) {
      view.publish_state();
      last_state = now;
    }
    if (duration > 0 && now - start >= std::chrono::duration<double>(duration)) break;
    status.wait_for_data(100ms);
  }
  std::fprintf(stderr, "dnmap-viewer: stopping; %s\n", view.web().stats_json().c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc - 1, argv + 1);
  } catch (const Error& e) {
    std::cerr << "dnmap-viewer: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "dnmap-viewer: internal error: " << e.what() << "\n";
    return 1;
  }
}
