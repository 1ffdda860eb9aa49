// dnmap-viewer: follows the map a server publishes, like any client, and shows it in a browser: it
// serves the page (three.js from Debian's libjs-three) and streams region meshes over WebSocket.
#include <csignal>
#include <cstdio>
#include <iostream>
#include <memory>
#include <thread>

#include "dnmap/cli/cli_app.hpp"
#include "dnmap/client/client_config.hpp"
#include "dnmap/client/tile_follower.hpp"
#include "dnmap/config_table.hpp"
#include "dnmap/install_dirs.hpp"
#include "dnmap/transport/dds_cli.hpp"
#include "dnmap/transport/dds_config.hpp"
#include "dnmap/viewer/viewer.hpp"

namespace {

using namespace dnmap;
using namespace std::chrono_literals;

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) {
  g_stop = true;
}

// The viewer's keys: the client's (client_config.hpp), then viewer.*.
struct ViewerSettings {
  client::ClientConfig client;
  viewer::ViewerConfig vc;
};

const ConfigTable<ViewerSettings>& viewer_config_table() {
  using V = ViewerSettings;
  static const ConfigTable<V> table =
      ConfigTable<V>()
          .include(client::client_config_table(), &V::client)
          .add({text_key<V>("viewer.bind", [](V& v) -> std::string& { return v.vc.web.bind; },
                            "address to listen on (127.0.0.1: this machine only)", {"an address", true, 255}),
                int_key<V>("viewer.port", [](V& v) -> uint16_t& { return v.vc.web.port; }, 0, 65535,
                           "HTTP/WebSocket port (0 picks a free one)"),
                real_key<V>("viewer.resolution", [](V& v) -> float& { return v.vc.mesher.resolution; }, 1e-3, 100,
                            Lower::closed, "mesh grid spacing for the browser (m)"),
                int_key<V>("viewer.min_component_triangles",
                           [](V& v) -> int& { return v.vc.mesher.min_component_triangles; }, 0, 1000000000,
                           "drop mesh pieces with fewer triangles"),
                int_key<V>("viewer.max_connections", [](V& v) -> size_t& { return v.vc.web.max_connections; }, 1,
                           1000000, "browsers and HTTP connections at once"),
                real_key<V>("viewer.stall_seconds", [](V& v) -> double& { return v.vc.web.stall_seconds; }, 0,
                            86400, Lower::open, "disconnect a browser that has not read for this many seconds"),
                text_key<V>("viewer.web_dir", [](V& v) -> std::string& { return v.vc.web.web_dir; },
                            "the page (empty: the installed one)"),
                text_key<V>("viewer.three_dir", [](V& v) -> std::string& { return v.vc.web.three_dir; },
                            "three.js (Debian's libjs-three)")});
  return table;
}

struct ViewerOptions {
  cli::ConfigOptions config;
  cli::PrintConfig print;
  double x = 0, y = 0, radius = 0, duration = 0;
};

int run(const ViewerOptions& o) {
  ViewerSettings settings;
  cli::apply_config_options(viewer_config_table(), settings, o.config);
  settings.client.validate();
  if (o.print.print) {
    std::cout << cli::print_config(viewer_config_table(), settings, o.print);
    return cli::kExitOk;
  }
  viewer::ViewerConfig vc = settings.vc;
  if (vc.web.web_dir.empty()) vc.web.web_dir = data_dir("viewer", DNMAP_VIEWER_WEB_DIR);
  vc.mesher.validate();
  vc.web.validate();

  const transport::DdsOptions& dds_options = settings.client.dds;
  const auto dds = transport::resolve_dds(dds_options, transport::DdsEnvironment::current());
  std::fprintf(stderr, "[dnmap-viewer] %s\n", dds.describe().c_str());
  auto participant = transport::Participant::create(dds.config);
  const RegionGrid grid = settings.client.grid();

  client::TileFollower follower(*participant, grid);
  // Shared with the follower's callback, which may still run on the follower's thread while run() returns.
  const auto shared_view = std::make_shared<viewer::Viewer>(follower.tiles(), vc);
  viewer::Viewer& view = *shared_view;
  follower.on_tile([weak = std::weak_ptr<viewer::Viewer>(shared_view)](const RegionKey& key, uint64_t version,
                                                                       const std::string& error) {
    // A rejected tile leaves the region as it was.
    if (const auto v = weak.lock(); v && error.empty()) v->tile_changed(key, version);
  });
  follower.set_area({o.x, o.y, o.radius});
  // Tiles installed before the callback was set (transient-local history arriving at once).
  for (const auto& [key, entry] : *follower.tiles().snapshot()) view.tile_changed(key, entry.tile_version);
  auto status =
      participant->create_reader<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos());

  std::printf("dnmap-viewer: serving %s (domain %d, %s%s)\n", view.url().c_str(), participant->domain_id(),
              transport::vendor_name(dds_options.vendor), participant->secure() ? ", secured" : "");
  std::fflush(stdout);
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  const double duration = o.duration;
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
  CLI::App app{
      "dnmap-viewer: follows the model and tiles on a DDS domain and serves a live 3D view of the map to\n"
      "browsers. Prints the page's URL on its first line of output."};
  cli::setup_app(app, "dnmap-viewer");
  ViewerOptions o;
  cli::KeyValues& keys = o.config.sets;
  cli::add_config_options(app, o.config, "YAML file with sections dds, security, regions, viewer",
                          "dnmap-viewer --print-config");
  cli::add_print_config(app, o.print);
  cli::add_key_option(app, "--bind", keys, "viewer.bind", "address to listen on (127.0.0.1: this machine only)")
      ->type_name("ADDR");
  cli::add_key_option(app, "-p,--port", keys, "viewer.port", "HTTP/WebSocket port (0 picks a free one)")
      ->check(CLI::Range(0, 65535));
  cli::add_key_option(app, "-r,--resolution", keys, "viewer.resolution", "mesh grid spacing for the browser")
      ->type_name("M")
      ->check(CLI::Range(1e-3, 100.0));
  cli::add_key_option(app, "--min-component", keys, "viewer.min_component_triangles",
                      "drop mesh pieces with fewer triangles")
      ->type_name("N")
      ->check(CLI::NonNegativeNumber);
  app.add_option("-x,--x", o.x, "centre of the followed area (with --radius)");
  app.add_option("-y,--y", o.y, "centre of the followed area (with --radius)");
  app.add_option("--radius", o.radius, "follow only the regions within R of (x, y) (0: all)")
      ->check(CLI::NonNegativeNumber);
  cli::add_key_option(app, "--max-connections", keys, "viewer.max_connections",
                      "browsers and HTTP connections at once")
      ->check(CLI::Range(1, 1000000));
  cli::add_key_option(app, "--stall-seconds", keys, "viewer.stall_seconds",
                      "disconnect a browser that has not read for S seconds")
      ->type_name("S")
      ->check(CLI::PositiveNumber);
  cli::add_key_option(app, "--web-dir", keys, "viewer.web_dir", "the page (default: the installed one)")
      ->check(CLI::ExistingDirectory);
  cli::add_key_option(app, "--three-dir", keys, "viewer.three_dir", "three.js (default: Debian's libjs-three)")
      ->check(CLI::ExistingDirectory);
  app.add_option("--duration", o.duration, "stop after S seconds (0: on SIGINT/SIGTERM)")
      ->type_name("S")
      ->check(CLI::NonNegativeNumber);
  cli::add_key_option(app, "--region-size", keys, "regions.size", "the server's regions.size")
      ->type_name("M")
      ->check(CLI::Range(1e-3, 1e6));
  cli::add_key_option(app, "--margin", keys, "regions.margin", "the server's regions.margin")
      ->type_name("M")
      ->check(CLI::Range(0.0, 1e6));
  transport::add_dds_options(app, keys);
  return cli::run_app(app, argc, argv, [&] { return run(o); });
}
