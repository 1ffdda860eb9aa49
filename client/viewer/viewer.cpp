#include "dnmap/viewer/viewer.hpp"

#include <algorithm>
#include <boost/property_tree/json_parser.hpp>
#include <boost/property_tree/ptree.hpp>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <nlohmann/json.hpp>

namespace dnmap::viewer {

namespace {

double unix_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

void keep_recent(std::deque<double>& values, double v) {
  values.push_back(v);
  if (values.size() > 10000) values.pop_front();
}

std::string fmt(const char* format, auto... args) {
  char buffer[256];
  std::snprintf(buffer, sizeof buffer, format, args...);
  return buffer;
}

}  // namespace

std::string json_escape(const std::string& s) {
  // nlohmann-json's escaping without the quotes; bytes that are not UTF-8 become U+FFFD.
  const std::string quoted = nlohmann::json(s).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  return quoted.substr(1, quoted.size() - 2);
}

double percentile(std::deque<double> values, double p) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  const size_t rank = static_cast<size_t>(std::ceil(p / 100.0 * static_cast<double>(values.size())));
  return values[std::clamp<size_t>(rank, 1, values.size()) - 1];
}

Viewer::Viewer(const client::TileSet& tiles, ViewerConfig config)
    : tiles_(tiles),
      config_(std::move(config)),
      web_(config_.web, [this](const std::string& text) { return handle_text(text); },
           [this] { return stats_members(); }),
      mesher_(tiles, config_.mesher, [this](const RegionMeshResult& r) { meshed(r); }) {}

void Viewer::tile_changed(const RegionKey& region, uint64_t tile_version) {
  const auto snapshot = tiles_.snapshot();
  const auto it = snapshot->find(region);
  {
    std::lock_guard lock(mutex_);
    auto& info = info_[region];
    if (it != snapshot->end()) {
      if (it->second.tile_version == info.version && info.installed_unix > 0) return;  // nothing new
      info.version = it->second.tile_version;
      info.model_version = it->second.model_version;
      info.bytes = it->second.bytes;
    } else {
      info.version = tile_version;
    }
    info.installed_unix = unix_now();
    info.installed = Clock::now();
  }
  mesher_.mark(region);
}

void Viewer::meshed(const RegionMeshResult& r) {
  web_.put_region(r.region, r.message);
  std::lock_guard lock(mutex_);
  ++meshes_made_;
  mesh_bytes_made_ += r.message->size();
  mesh_seconds_ += r.mesh_seconds;
  if (r.tile_version == 0 && !tiles_.snapshot()->count(r.region)) {
    info_.erase(r.region);  // removed
    return;
  }
  auto& info = info_[r.region];
  info.triangles = r.triangles;
  info.message_bytes = r.message->size();
  info.meshed_version = r.tile_version;
  if (r.tile_version == info.version)
    keep_recent(mesh_latency_s_, std::chrono::duration<double>(Clock::now() - info.installed).count());
}

void Viewer::server_status(const msg::ServerStatus& status) {
  std::lock_guard lock(mutex_);
  status_ = status;
  status_received_unix_ = unix_now();
  for (const auto& r : status.robots) {
    if (r.submaps_accepted == 0) continue;
    if (!robots_.count(r.robot_id) && robots_.size() >= config_.max_robots) continue;  // bounded
    auto& track = robots_[r.robot_id];
    track.last = r;
    if (track.path.empty() || (track.path.back() - r.last_position).norm() >= config_.trajectory_step)
      track.path.push_back(r.last_position);
    while (track.path.size() > config_.trajectory_points) track.path.pop_front();
  }
}

std::string Viewer::state_json() const {
  const double now = unix_now();
  std::ostringstream o;
  std::lock_guard lock(mutex_);
  o << "{\"type\": \"state\", \"now\": " << fmt("%.3f", now)
    << ", \"region_size\": " << tiles_.grid().size() << ", \"server\": ";
  if (status_) {
    uint64_t submaps = 0, points = 0;
    for (const auto& r : status_->robots) submaps += r.submaps_accepted, points += r.points_accepted;
    o << "{\"id\": \"" << json_escape(status_->server_id) << "\", \"submaps\": " << submaps
      << ", \"points\": " << points << ", \"queue_depth\": " << status_->queue_depth
      << ", \"training_rate\": " << fmt("%.1f", status_->training_rate);
    double oldest = 0.0;
    uint64_t refine_left = 0;
    for (const auto& w : status_->work)
      oldest = std::max(oldest, w.oldest_unpublished_age_s), refine_left += w.refine_iterations_left;
    o << ", \"work_regions\": " << status_->work.size() << ", \"oldest_unpublished_s\": " << fmt("%.1f", oldest)
      << ", \"refine_iterations_left\": " << refine_left << ", \"quarantined\": " << status_->quarantined.size()
      << ", \"model_version\": " << status_->model_version
      << ", \"age_s\": " << fmt("%.1f", now - status_received_unix_) << "}";
  } else {
    o << "null";
  }
  o << ", \"tiles\": [";
  bool first = true;
  for (const auto& [key, t] : info_) {
    if (t.installed_unix == 0) continue;
    o << (first ? "" : ", ") << "{\"region\": [" << key.x << ", " << key.y << "], \"version\": " << t.version
      << ", \"meshed_version\": " << t.meshed_version << ", \"model_version\": " << t.model_version
      << ", \"age_s\": " << fmt("%.1f", now - t.installed_unix) << ", \"tile_bytes\": " << t.bytes
      << ", \"mesh_bytes\": " << t.message_bytes << ", \"triangles\": " << t.triangles << "}";
    first = false;
  }
  o << "], \"robots\": [";
  first = true;
  for (const auto& [id, track] : robots_) {
    const auto& p = track.last.last_position;
    const auto& q = track.last.last_orientation;
    const double yaw = std::atan2(2.0 * (q.w() * q.z() + q.x() * q.y()), 1.0 - 2.0 * (q.y() * q.y() + q.z() * q.z()));
    o << (first ? "" : ", ") << "{\"id\": \"" << json_escape(id) << "\", \"position\": ["
      << fmt("%.2f, %.2f, %.2f", p.x(), p.y(), p.z()) << "], \"yaw\": " << fmt("%.3f", yaw)
      << ", \"submaps\": " << track.last.submaps_accepted << ", \"last_seq\": " << track.last.last_seq
      << ", \"path\": [";
    for (size_t i = 0; i < track.path.size(); ++i)
      o << (i ? ", " : "") << fmt("[%.2f, %.2f, %.2f]", track.path[i].x(), track.path[i].y(), track.path[i].z());
    o << "]}";
    first = false;
  }
  o << "], \"viewer\": {" << stats_members_locked() << "}}";
  return o.str();
}

std::string Viewer::stats_members_locked() const {
  return fmt("\"regions\": %zu, \"meshes_made\": %llu, \"mesh_bytes_made\": %llu, \"mesh_seconds\": %.3f, ",
             info_.size(), (unsigned long long)meshes_made_, (unsigned long long)mesh_bytes_made_, mesh_seconds_) +
         fmt("\"mesh_latency_p50_s\": %.3f, \"mesh_latency_p95_s\": %.3f, ", percentile(mesh_latency_s_, 50),
             percentile(mesh_latency_s_, 95)) +
         fmt("\"browser_latency_p50_s\": %.3f, \"browser_latency_p95_s\": %.3f, \"browser_acks\": %zu",
             percentile(browser_latency_s_, 50), percentile(browser_latency_s_, 95), browser_latency_s_.size());
}

std::string Viewer::stats_members() const {
  std::lock_guard lock(mutex_);
  return stats_members_locked();
}

void Viewer::publish_state() { web_.put_state(state_json()); }

std::string Viewer::handle_text(const std::string& text) {
  namespace pt = boost::property_tree;
  pt::ptree tree;
  try {
    std::istringstream in(text);
    pt::read_json(in, tree);
  } catch (const std::exception&) {
    return "{\"type\": \"error\", \"error\": \"not JSON\"}";
  }
  const pt::ptree none;  // get_child's default is returned by reference: it must outlive the loop
  auto numbers = [&](const char* key) {
    std::vector<double> v;
    for (const auto& child : tree.get_child(key, none)) v.push_back(child.second.get_value<double>(NAN));
    return v;
  };
  const std::string type = tree.get<std::string>("type", "");
  if (type == "query") {
    const auto p = numbers("p");
    if (p.size() != 3 || !std::all_of(p.begin(), p.end(), [](double x) { return std::isfinite(x); }))
      return "{\"type\": \"error\", \"error\": \"query needs p: [x, y, z]\"}";
    const Vec3f point(static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2]));
    float sdf = 0;
    Vec3f gradient = Vec3f::Zero();
    uint8_t observed = 0;
    tiles_.query_gradient({&point, 1}, {&sdf, 1}, {&gradient, 1}, {&observed, 1});
    const RegionKey key = tiles_.grid().key_of(point.x(), point.y());
    const auto snapshot = tiles_.snapshot();
    const auto it = snapshot->find(key);
    const std::string sdf_text = std::isfinite(sdf) ? fmt("%.4f", sdf) : std::string("null");
    return fmt("{\"type\": \"query\", \"p\": [%.3f, %.3f, %.3f], \"sdf\": ", point.x(), point.y(), point.z()) +
           sdf_text + fmt(", \"gradient\": [%.4f, %.4f, %.4f], \"observed\": %s", gradient.x(), gradient.y(),
                          gradient.z(), observed ? "true" : "false") +
           fmt(", \"region\": [%d, %d], \"tile_version\": %llu}", key.x, key.y,
               (unsigned long long)(it == snapshot->end() ? 0 : it->second.tile_version));
  }
  if (type == "ack") {
    const auto r = numbers("region");
    const double version = tree.get<double>("version", -1);
    if (r.size() != 2 || !std::isfinite(r[0]) || !std::isfinite(r[1])) return "";
    std::lock_guard lock(mutex_);
    const auto it = info_.find({static_cast<int32_t>(r[0]), static_cast<int32_t>(r[1])});
    if (it != info_.end() && static_cast<double>(it->second.version) == version)
      keep_recent(browser_latency_s_, std::chrono::duration<double>(Clock::now() - it->second.installed).count());
    return "";
  }
  return "{\"type\": \"error\", \"error\": \"unknown message type\"}";
}

}  // namespace dnmap::viewer
