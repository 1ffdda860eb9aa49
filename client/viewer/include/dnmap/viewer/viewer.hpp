#pragma once
// dnmap-viewer's state, independent of DDS: it is told which tile changed (by a TileFollower, or by a
// test) and what the server reports; it meshes the changed region off the caller's thread, streams the
// region meshes and a JSON state (tiles with version and age, robots with their recent trajectories,
// the server's status, the viewer's own latency figures) to browsers, and answers their SDF queries
// from the tiles it holds.
#include <chrono>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "dnmap/client/tile_set.hpp"
#include "dnmap/transport/messages.hpp"
#include "dnmap/viewer/region_mesher.hpp"
#include "dnmap/viewer/web_server.hpp"

namespace dnmap::viewer {

struct ViewerConfig {
  WebConfig web;
  MesherConfig mesher = [] {
    MesherConfig m;
    m.resolution = 0.2f;  // a browser's share: a quarter of the 10 cm mesh's triangles
    m.min_component_triangles = 50;
    return m;
  }();
  size_t max_robots = 256;          // robots drawn (a status naming more: the first ones seen)
  size_t trajectory_points = 1000;  // per robot, the most recent
  double trajectory_step = 0.25;    // metres between kept trajectory points
};

class Viewer {
 public:
  Viewer(const client::TileSet& tiles, ViewerConfig config);

  // Thread-safe; cheap (the meshing happens on the mesher's thread).
  void tile_changed(const RegionKey& region, uint64_t tile_version);
  void server_status(const msg::ServerStatus& status);
  // Sends the current state to every browser (call periodically: the tiles' ages change).
  void publish_state();

  std::string url() const { return web_.url(); }
  uint16_t port() const { return web_.port(); }
  const WebServer& web() const { return web_; }
  RegionMesher& mesher() { return mesher_; }
  std::string state_json() const;
  // Answers {"type": "query", "p": [x, y, z]} and {"type": "ack", "region": [x, y], "version": v}.
  std::string handle_text(const std::string& text);

 private:
  using Clock = std::chrono::steady_clock;
  struct TileInfo {
    uint64_t version = 0, model_version = 0, bytes = 0;
    double installed_unix = 0;  // when this version arrived
    Clock::time_point installed;
    size_t triangles = 0, message_bytes = 0;
    uint64_t meshed_version = 0;
  };
  struct RobotTrack {
    msg::RobotCounts last;
    std::deque<Vec3d> path;
  };
  void meshed(const RegionMeshResult& r);
  std::string stats_members() const;
  std::string stats_members_locked() const;

  const client::TileSet& tiles_;
  ViewerConfig config_;
  mutable std::mutex mutex_;
  std::map<RegionKey, TileInfo> info_;
  std::map<std::string, RobotTrack> robots_;
  std::optional<msg::ServerStatus> status_;
  double status_received_unix_ = 0;
  std::deque<double> mesh_latency_s_, browser_latency_s_;  // the most recent, bounded
  uint64_t meshes_made_ = 0, mesh_bytes_made_ = 0;
  double mesh_seconds_ = 0;
  WebServer web_;        // before the mesher: the mesher's callback uses it,
  RegionMesher mesher_;  // and is stopped first
};

// Percentile (0..100) of the values, nearest rank; 0 when empty.
double percentile(std::deque<double> values, double p);
std::string json_escape(const std::string& s);

}  // namespace dnmap::viewer
