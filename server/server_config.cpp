#include "server_config.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <sstream>

#include "dnmap/parse.hpp"

namespace dnmap::server {
namespace {

struct Key {
  ServerKey info;
  std::function<void(ServerConfig&, const std::string&)> set;
  std::function<std::string(const ServerConfig&)> get;
};

[[noreturn]] void out_of_range(const std::string& key, const std::string& value, const std::string& range) {
  throw Error("config key " + key + ": value '" + value + "' is out of range (allowed: " + range + ")");
}

std::string show(double v) {
  std::ostringstream o;
  o << v;
  return o.str();
}

// A real key in (lo, hi], or in [lo, hi] when `with_lo` (lo itself meaning "off").
template <class T>
Key real(const std::string& name, T ServerConfig::*field, double lo, double hi, const std::string& help,
         bool with_lo = false) {
  const std::string range = (with_lo ? "[" : "(") + show(lo) + ", " + show(hi) + "]";
  return {{name, range, help},
          [=](ServerConfig& c, const std::string& t) {
            const double v = parse_double(t, "config key " + name);
            if (!((with_lo ? v >= lo : v > lo) && v <= hi)) out_of_range(name, t, range);
            c.*field = static_cast<T>(v);
          },
          [=](const ServerConfig& c) { return show(static_cast<double>(c.*field)); }};
}

template <class T>
Key integer(const std::string& name, T ServerConfig::*field, long long lo, long long hi,
            const std::string& help) {
  const std::string range = "integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
  return {{name, range, help},
          [=](ServerConfig& c, const std::string& t) {
            const long long v = parse_int(t, "config key " + name);
            if (v < lo || v > hi) out_of_range(name, t, range);
            c.*field = static_cast<T>(v);
          },
          [=](const ServerConfig& c) { return std::to_string(c.*field); }};
}

Key text(const std::string& name, std::string ServerConfig::*field, const std::string& help,
         std::vector<std::string> choices = {}) {
  std::string range = "text";
  if (!choices.empty()) {
    range.clear();
    for (const auto& c : choices) range += (range.empty() ? "" : " | ") + c;
  }
  return {{name, range, help},
          [=](ServerConfig& c, const std::string& t) {
            if (!choices.empty() && std::find(choices.begin(), choices.end(), t) == choices.end())
              out_of_range(name, t, range);
            if (choices.empty() && name == "server.id" && (t.empty() || t.size() > 64))
              out_of_range(name, t, "1..64 characters");
            c.*field = t;
          },
          [=](const ServerConfig& c) { return c.*field; }};
}

template <class T>
Key quota_real(const std::string& name, T ServerConfig::Quota::*field, double lo, double hi, const std::string& help) {
  const std::string range = "(" + show(lo) + ", " + show(hi) + "]";
  return {{name, range, help},
          [=](ServerConfig& c, const std::string& t) {
            const double v = parse_double(t, "config key " + name);
            if (!(v > lo && v <= hi)) out_of_range(name, t, range);
            c.quota.*field = static_cast<T>(v);
          },
          [=](const ServerConfig& c) { return show(static_cast<double>(c.quota.*field)); }};
}

template <class T>
Key limit(const std::string& name, T SubmapLimits::*field, double lo, double hi, const std::string& help) {
  const std::string range = "(" + show(lo) + ", " + show(hi) + "]";
  return {{name, range, help},
          [=](ServerConfig& c, const std::string& t) {
            const double v = parse_double(t, "config key " + name);
            if (!(v > lo && v <= hi)) out_of_range(name, t, range);
            c.limits.*field = static_cast<T>(v);
          },
          [=](const ServerConfig& c) { return show(static_cast<double>(c.limits.*field)); }};
}

const std::vector<Key>& table() {
  static const std::vector<Key> keys = {
      text("server.id", &ServerConfig::id, "name in the status topic"),
      text("server.store", &ServerConfig::store, "SQLite database (WAL) holding submaps, models and tiles"),
      real("server.store_check_s", &ServerConfig::store_check_s, 0.0, 3600.0,
           "seconds the integrity check of the store at open may take (0: none; unfinished: not a failure)",
           true),
      real("server.status_period", &ServerConfig::status_period, 0.0, 3600.0,
           "seconds between status samples"),
      text("server.model_file", &ServerConfig::model_file,
           "shared model (decoder + component sets) trained elsewhere; empty: see bootstrap.mode"),
      text("server.latency_log", &ServerConfig::latency_log,
           "append one JSON line per submap when a tile first includes it (empty: off)"),
      integer("server.max_trainers", &ServerConfig::max_trainers, 1, 100000,
              "region trainers held in memory; the least recently used beyond it is saved and rebuilt later"),
      text("dds.vendor", &ServerConfig::vendor, "DDS implementation", {"fastdds", "cyclonedds"}),
      integer("dds.domain", &ServerConfig::domain, -1, 232, "DDS domain id (-1: ROS_DOMAIN_ID, else 0)"),
      text(
          "dds.profile", &ServerConfig::profile,
          "loopback, lan, or a vendor XML file (empty: FASTRTPS_DEFAULT_PROFILES_FILE or CYCLONEDDS_URI when "
          "set, else loopback; docs/deploy.md)"),
      text("dds.profile_dir", &ServerConfig::profile_dir,
           "folder of the named profiles <vendor>-<name>.xml (empty: the installed share/dnmap/dds)"),
      {{"security.enabled", "false | true",
        "DDS-Security: authenticated, access-controlled, encrypted; robots write only as themselves"},
       [](ServerConfig& c, const std::string& t) {
         if (t != "true" && t != "false") out_of_range("security.enabled", t, "false | true");
         c.security = t == "true";
       },
       [](const ServerConfig& c) { return std::string(c.security ? "true" : "false"); }},
      text("security.dir", &ServerConfig::security_dir,
           "PKI folder made by deploy/security/dnmap-pki.sh (CAs, governance, CRL, one folder per identity)"),
      text("security.identity", &ServerConfig::security_identity,
           "this server's identity: the folder of security.dir holding cert.pem, key.pem, permissions.p7s"),
      text("ros.cloud_topic", &ServerConfig::ros_cloud_topic,
           "ROS 2 topic of sensor_msgs/msg/PointCloud2 clouds to ingest, e.g. points (empty: off)"),
      text("ros.tf_topic", &ServerConfig::ros_tf_topic, "ROS 2 topic of tf2_msgs/msg/TFMessage transforms"),
      text("ros.tf_static_topic", &ServerConfig::ros_tf_static_topic, "ROS 2 topic of the static transforms"),
      text("ros.pose_source", &ServerConfig::ros_pose_source,
           "what poses the clouds: tf (ros.tf_topic), or odometry (nav_msgs/msg/Odometry on ros.odom_topic, "
           "its header.frame_id being ros.map_frame); ros.tf_static_topic is read with either",
           {"tf", "odometry"}),
      text("ros.odom_topic", &ServerConfig::ros_odom_topic,
           "ROS 2 topic of nav_msgs/msg/Odometry (ros.pose_source odometry)"),
      text("ros.map_frame", &ServerConfig::ros_map_frame, "the frame the clouds are posed in"),
      text("ros.robot_id", &ServerConfig::ros_robot_id, "the robot id the ROS 2 clouds are stored under"),
      real("regions.size", &ServerConfig::region_size, 1.0, 10000.0, "edge of a square region (m)"),
      {{"regions.margin", "[0, regions.size / 2)", "overlap of a tile beyond its region (m)"},
       [](ServerConfig& c, const std::string& t) {
         const double v = parse_double(t, "config key regions.margin");
         if (!(v >= 0.0 && std::isfinite(v))) out_of_range("regions.margin", t, "[0, regions.size / 2)");
         c.region_margin = v;
       },
       [](const ServerConfig& c) { return show(c.region_margin); }},
      integer("update.iterations", &ServerConfig::update_iterations, 1, 1000000,
              "training steps of the update that publishes new submaps (small: latency)"),
      integer("update.replay_samples", &ServerConfig::replay_samples, 1000, 100000000,
              "samples kept per region"),
      integer("update.refine_iterations", &ServerConfig::refine_iterations, 0, 100000000,
              "steps a region keeps getting while the server is idle"),
      integer("update.refine_chunk", &ServerConfig::refine_chunk, 1, 1000000,
              "steps per refinement update while idle (each publishes a tile; yields to new submaps)"),
      {{"update.publish_tolerance", "[0, 1]",
        "a float row clients hold is re-sent once it moved by more than this (0: every change)"},
       [](ServerConfig& c, const std::string& t) {
         const double v = parse_double(t, "config key update.publish_tolerance");
         if (!(v >= 0.0 && v <= 1.0)) out_of_range("update.publish_tolerance", t, "[0, 1]");
         c.publish_tolerance = v;
       },
       [](const ServerConfig& c) { return show(c.publish_tolerance); }},
      integer("update.prefetch_submaps", &ServerConfig::prefetch_submaps, 0, 1024,
              "accepted submaps sampled ahead on a worker thread, queued or ready (0: none)"),
      integer("update.max_failures", &ServerConfig::max_failures, 1, 1000,
              "failed updates in a row before a region or submap is quarantined (reported in the status)"),
      text("bootstrap.mode", &ServerConfig::bootstrap_mode,
           "pretrained: serve from the first submap with server.model_file (empty: the model shipped in "
           "deploy/models); joint: train the shared model on the first submaps",
           {"pretrained", "joint"}),
      integer("bootstrap.submaps", &ServerConfig::bootstrap_submaps, 1, 100000,
              "accepted submaps before the shared model is trained"),
      integer("bootstrap.iterations", &ServerConfig::bootstrap_iterations, 1, 1000000,
              "joint training steps of the shared model"),
      real("bootstrap.wait", &ServerConfig::bootstrap_wait, 0.0, 86400.0,
           "seconds after the first submap before bootstrapping with fewer submaps"),
      limit("limits.max_points", &SubmapLimits::max_points, 0.0, 1e8, "points per submap"),
      limit("limits.max_robot_id_length", &SubmapLimits::max_robot_id_length, 0.0, 1024.0, "robot id length"),
      limit("limits.max_point_range", &SubmapLimits::max_point_range, 0.0, 1e5, "largest point range (m)"),
      limit("limits.max_distance_from_origin", &SubmapLimits::max_distance_from_origin, 0.0, 1e9,
            "largest sensor distance from the map origin (m)"),
      limit("limits.max_frame_id_length", &SubmapLimits::max_frame_id_length, 0.0, 1024.0, "frame id length"),
      quota_real("quota.submaps_per_s", &ServerConfig::Quota::submaps_per_s, 0.0, 1e6,
                 "submaps a robot may send per second, sustained"),
      quota_real("quota.points_per_s", &ServerConfig::Quota::points_per_s, 0.0, 1e10,
                 "points a robot may send per second, sustained"),
      quota_real("quota.burst_s", &ServerConfig::Quota::burst_s, 0.0, 3600.0,
                 "seconds of both rates a robot may send at once"),
      {{"quota.max_robots", "integer in [1, 100000]", "distinct robot ids served (others are rejected)"},
       [](ServerConfig& c, const std::string& t) {
         const long long v = parse_int(t, "config key quota.max_robots");
         if (v < 1 || v > 100000) out_of_range("quota.max_robots", t, "integer in [1, 100000]");
         c.quota.max_robots = static_cast<int>(v);
       },
       [](const ServerConfig& c) { return std::to_string(c.quota.max_robots); }},
      integer("store.absorb_submaps", &ServerConfig::absorb_submaps, 0, 10000000,
              "submaps fed to a region before its replay is saved and the submaps it absorbed may be pruned "
              "(0: never prune)"),
      real("store.quota_gb", &ServerConfig::store_quota_gb, 0.0, 1e6,
           "GB of live store pages beyond which new submaps are refused with a reason (0: no quota)", true),
  };
  return keys;
}

bool is_server_section(const std::string& section) {
  for (const auto& k : table())
    if (k.info.name.compare(0, section.size() + 1, section + ".") == 0) return true;
  return false;
}

}  // namespace

ServerConfig::ServerConfig() {
  mapping.train.batch = 4096;  // tile updates are small and frequent: see docs/benchmarks.md
}

void ServerConfig::validate() const {
  if (security && security_dir.empty())
    throw Error("config key security.dir: security.enabled is true but no PKI folder is named");
  if (!(region_margin < region_size / 2))
    throw Error("config key regions.margin: " + show(region_margin) + " must be below regions.size / 2 (" +
                show(region_size / 2) + ")");
  if (quota.burst_s * quota.points_per_s < static_cast<double>(limits.max_points))
    throw Error("config keys quota.burst_s/quota.points_per_s: a burst of " + show(quota.burst_s * quota.points_per_s) +
                " points cannot hold one submap of limits.max_points = " + show(static_cast<double>(limits.max_points)));
  if (quota.burst_s * quota.submaps_per_s < 1.0)
    throw Error("config keys quota.burst_s/quota.submaps_per_s: a burst of " + show(quota.burst_s * quota.submaps_per_s) +
                " submaps cannot hold one submap");
  mapping.validate();
}

const std::vector<ServerKey>& server_keys() {
  static const std::vector<ServerKey> keys = [] {
    std::vector<ServerKey> out;
    for (const auto& k : table()) out.push_back(k.info);
    return out;
  }();
  return keys;
}

void set_server_value(ServerConfig& config, const std::string& key, const std::string& value) {
  for (const auto& k : table())
    if (k.info.name == key) return k.set(config, value);
  const auto dot = key.find('.');
  if (dot != std::string::npos && is_server_section(key.substr(0, dot)))
    throw Error("unknown config key " + key + " (see dnmap-server --print-config)");
  set_config_value(config.mapping, key, value);  // the pipeline's keys, or its error naming the key
}

namespace {
// The sections of a parsed config; yaml-cpp throws for keys that are no scalar.
void apply_sections(ServerConfig& config, const YAML::Node& root, const std::string& source) {
  for (const auto& section : root) {
    const std::string name = section.first.as<std::string>();
    if (!section.second.IsMap())
      throw Error(source + ":" + std::to_string(section.first.Mark().line + 1) + ": section '" + name +
                  "' must hold key: value pairs");
    for (const auto& kv : section.second) {
      const std::string key = name + "." + kv.first.as<std::string>();
      if (!kv.second.IsScalar())
        throw Error(source + ":" + std::to_string(kv.first.Mark().line + 1) + ": " + key +
                    " must be a scalar");
      try {
        set_server_value(config, key, kv.second.as<std::string>());
      } catch (const Error& e) {
        throw Error(source + ":" + std::to_string(kv.first.Mark().line + 1) + ": " + e.what());
      }
    }
  }
}
}  // namespace

void apply_server_yaml(ServerConfig& config, const std::string& yaml_text, const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw Error(source + ":" + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
  if (!root || root.IsNull()) return;
  if (!root.IsMap()) throw Error(source + ": expected sections of key: value");
  try {
    apply_sections(config, root, source);
  } catch (const YAML::Exception& e) {  // a key that is no scalar ("? [a, b]: 1"), an alias of one, ...
    throw Error(source + ":" + std::to_string(e.mark.line + 1) + ": malformed config: " + e.msg);
  }
}

ServerConfig load_server_config(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw Error("cannot read config file '" + path.string() + "'");
  std::stringstream text;
  text << in.rdbuf();
  ServerConfig config;
  apply_server_yaml(config, text.str(), path.string());
  return config;
}

std::string to_yaml(const ServerConfig& config) {
  std::ostringstream out;
  std::string section;
  for (const auto& k : table()) {
    const std::string s = k.info.name.substr(0, k.info.name.find('.'));
    if (s != section) out << (section.empty() ? "" : "\n") << s << ":\n", section = s;
    std::string v = k.get(config);
    if (v.empty()) v = "\"\"";
    out << "  " << k.info.name.substr(s.size() + 1) << ": " << v << "  # " << k.info.range << ": "
        << k.info.help << "\n";
  }
  out << "\n# mapping sections (data, sampling, model, train) as in `dnmap map --print-config`:\n"
      << to_yaml(config.mapping);
  return out.str();
}

std::string to_markdown(const ServerConfig& config) {
  std::vector<MarkdownKey> keys;
  for (const auto& k : table()) keys.push_back({k.info.name, k.get(config), k.info.range, k.info.help});
  std::string out = markdown_key_table(keys);
  // The mapping sections are the pipeline's keys; only the defaults the server changes are listed.
  const PipelineConfig pipeline;
  std::vector<MarkdownKey> changed;
  for (const auto& k : config_keys()) {
    const std::string mine = get_config_value(config.mapping, k.name);
    if (mine != get_config_value(pipeline, k.name))
      changed.push_back({k.name, mine, k.range,
                         k.help + " (the pipeline's default: " + get_config_value(pipeline, k.name) + ")"});
  }
  out +=
      "\n#### mapping sections (data, sampling, model, train)\n\nEvery key of `dnmap map --print-config`; "
      "the server's "
      "defaults differ from the pipeline's in these:\n\n| key | default | allowed | meaning "
      "|\n|---|---|---|---|\n";
  for (const auto& k : changed)
    out += "| `" + k.name + "` | `" + k.value + "` | " + k.range + " | " + k.help + " |\n";
  return out;
}

}  // namespace dnmap::server
