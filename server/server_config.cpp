#include "dnmap/server/server_config.hpp"

#include "dnmap/region_grid.hpp"

namespace dnmap::server {
namespace {

std::string show(double v) {
  return config_text::format_real(v, false);
}

using S = ServerConfig;

std::vector<ConfigEntry<S>> server_entries() {
  constexpr Lower open = Lower::open, closed = Lower::closed;
  return {
      text_key<S>("server.id", &S::id, "name in the status topic", {"1..64 bytes of text", true, 64}),
      text_key<S>("server.store", &S::store, "SQLite database (WAL) holding submaps, models and tiles"),
      real_key<S>("server.store_check_s", &S::store_check_s, 0.0, 3600.0, closed,
                  "seconds the integrity check of the store at open may take (0: none; unfinished: not a "
                  "failure)"),
      real_key<S>("server.status_period", &S::status_period, 0.0, 3600.0, open, "seconds between status samples"),
      text_key<S>("server.model_file", &S::model_file,
                  "shared model (decoder + component sets) trained elsewhere; empty: see bootstrap.mode"),
      text_key<S>("server.latency_log", &S::latency_log,
                  "append one JSON line per submap when a tile first includes it (empty: off)"),
      int_key<S>("server.max_trainers", &S::max_trainers, 1, 100000,
                 "region trainers held in memory; the least recently used beyond it is saved and rebuilt later"),
      choice_key<S>("dds.vendor", &S::vendor, {"fastdds", "cyclonedds"}, "DDS implementation"),
      int_key<S>("dds.domain", &S::domain, -1, 232, "DDS domain id (-1: ROS_DOMAIN_ID, else 0)"),
      text_key<S>("dds.profile", &S::profile,
                  "loopback, lan, or a vendor XML file (empty: FASTRTPS_DEFAULT_PROFILES_FILE or CYCLONEDDS_URI "
                  "when set, else loopback; docs/deploy.md)"),
      text_key<S>("dds.profile_dir", &S::profile_dir,
                  "folder of the named profiles <vendor>-<name>.xml (empty: the installed share/dnmap/dds)"),
      bool_key<S>("security.enabled", &S::security,
                  "DDS-Security: authenticated, access-controlled, encrypted; robots write only as themselves"),
      text_key<S>("security.dir", &S::security_dir,
                  "PKI folder made by deploy/security/dnmap-pki.sh (CAs, governance, CRL, one folder per "
                  "identity)"),
      text_key<S>("security.identity", &S::security_identity,
                  "this server's identity: the folder of security.dir holding cert.pem, key.pem, permissions.p7s"),
      text_key<S>("ros.cloud_topic", &S::ros_cloud_topic,
                  "ROS 2 topic of sensor_msgs/msg/PointCloud2 clouds to ingest, e.g. points (empty: off)"),
      text_key<S>("ros.tf_topic", &S::ros_tf_topic, "ROS 2 topic of tf2_msgs/msg/TFMessage transforms"),
      text_key<S>("ros.tf_static_topic", &S::ros_tf_static_topic, "ROS 2 topic of the static transforms"),
      choice_key<S>("ros.pose_source", &S::ros_pose_source, {"tf", "odometry"},
                    "what poses the clouds: tf (ros.tf_topic), or odometry (nav_msgs/msg/Odometry on "
                    "ros.odom_topic, its header.frame_id being ros.map_frame); ros.tf_static_topic is read with "
                    "either"),
      text_key<S>("ros.odom_topic", &S::ros_odom_topic,
                  "ROS 2 topic of nav_msgs/msg/Odometry (ros.pose_source odometry)"),
      text_key<S>("ros.map_frame", &S::ros_map_frame, "the frame the clouds are posed in"),
      text_key<S>("ros.robot_id", &S::ros_robot_id, "the robot id the ROS 2 clouds are stored under"),
      real_key<S>("regions.size", &S::region_size, 1.0, 10000.0, open, "edge of a square region (m)"),
      // Below half the region size: a cross-key check of ServerConfig::validate.
      real_key<S>("regions.margin", &S::region_margin, 0.0, 5000.0, closed, "overlap of a tile beyond its region (m)",
                  "[0, regions.size / 2)"),
      text_key<S>("shards.ids", &S::shard_ids,
                  "every shard serving this map, server.id among them, e.g. \"a,b\" (docs/scaling.md); empty: "
                  "this server owns every region", {"comma-separated shard ids (1..64 bytes each)", false, 16384}),
      text_key<S>("shards.model_authority", &S::model_authority,
                  "the shard that publishes the shared model, the others follow it (empty: the first id "
                  "in sorted order)", {"a shard id", false, 64}),
      int_key<S>("shards.replicas", &S::replicas, 1, 8,
                 "shards holding each region: its owner serves it, the others keep its submaps and take over "
                 "when the owner is down"),
      real_key<S>("shards.liveliness_s", &S::liveliness_s, 0.0, 3600.0, open,
                  "a shard whose status has not been heard for this long is down (shards.replicas > 1)"),
      int_key<S>("update.iterations", &S::update_iterations, 1, 1000000,
                 "training steps of the update that publishes new submaps (small: latency)"),
      int_key<S>("update.replay_samples", &S::replay_samples, 1000, 100000000, "samples kept per region"),
      int_key<S>("update.refine_iterations", &S::refine_iterations, 0, 100000000,
                 "steps a region keeps getting while the server is idle"),
      int_key<S>("update.refine_chunk", &S::refine_chunk, 1, 1000000,
                 "steps per refinement update while idle (each publishes a tile; yields to new submaps)"),
      bool_key<S>("update.draft_freeze_codes", &S::draft_freeze_codes,
                  "a draft (an update refinement will follow) trains only the continuous rows, no codes"),
      int_key<S>("update.draft_mantissa_bits", &S::draft_mantissa_bits, 0, 10,
                 "binary16 mantissa bits a draft's continuous rows are published with (10: exact)"),
      real_key<S>("update.draft_tolerance", &S::draft_tolerance, 0.0, 100.0, closed,
                  "a draft re-sends a continuous row clients hold once it moved by more than this (0: every change)"),
      real_key<S>("update.publish_tolerance", &S::publish_tolerance, 0.0, 1.0, closed,
                  "a float row clients hold is re-sent once it moved by more than this (0: every change)"),
      int_key<S>("update.prefetch_submaps", &S::prefetch_submaps, 0, 1024,
                 "accepted submaps sampled ahead on a worker thread, queued or ready (0: none)"),
      int_key<S>("update.max_failures", &S::max_failures, 1, 1000,
                 "failed updates in a row before a region or submap is quarantined (reported in the status)"),
      choice_key<S>("bootstrap.mode", &S::bootstrap_mode, {"pretrained", "joint"},
                    "pretrained: serve from the first submap with server.model_file (empty: the model shipped in "
                    "deploy/models); joint: train the shared model on the first submaps"),
      int_key<S>("bootstrap.submaps", &S::bootstrap_submaps, 1, 100000,
                 "accepted submaps before the shared model is trained"),
      int_key<S>("bootstrap.iterations", &S::bootstrap_iterations, 1, 1000000,
                 "joint training steps of the shared model"),
      real_key<S>("bootstrap.wait", &S::bootstrap_wait, 0.0, 86400.0, open,
                  "seconds after the first submap before bootstrapping with fewer submaps"),
      int_key<S>("limits.max_points", [](S& c) -> size_t& { return c.limits.max_points; }, 1, 100000000,
                 "points per submap"),
      int_key<S>("limits.max_robot_id_length", [](S& c) -> size_t& { return c.limits.max_robot_id_length; }, 1,
                 1024, "robot id length"),
      real_key<S>("limits.max_point_range", [](S& c) -> double& { return c.limits.max_point_range; }, 0.0, 1e5,
                  open, "largest point range (m)"),
      real_key<S>("limits.max_distance_from_origin",
                  [](S& c) -> double& { return c.limits.max_distance_from_origin; }, 0.0, 1e9, open,
                  "largest sensor distance from the map origin (m)"),
      int_key<S>("limits.max_frame_id_length", [](S& c) -> size_t& { return c.limits.max_frame_id_length; }, 1,
                 1024, "frame id length"),
      real_key<S>("quota.submaps_per_s", [](S& c) -> double& { return c.quota.submaps_per_s; }, 0.0, 1e6, open,
                  "submaps a robot may send per second, sustained"),
      real_key<S>("quota.points_per_s", [](S& c) -> double& { return c.quota.points_per_s; }, 0.0, 1e10, open,
                  "points a robot may send per second, sustained"),
      real_key<S>("quota.burst_s", [](S& c) -> double& { return c.quota.burst_s; }, 0.0, 3600.0, open,
                  "seconds of both rates a robot may send at once"),
      int_key<S>("quota.max_robots", [](S& c) -> int& { return c.quota.max_robots; }, 1, 100000,
                 "distinct robot ids served (others are rejected)"),
      int_key<S>("store.absorb_submaps", &S::absorb_submaps, 0, 10000000,
                 "submaps fed to a region before its replay is saved and the submaps it absorbed may be pruned "
                 "(0: never prune)"),
      real_key<S>("store.quota_gb", &S::store_quota_gb, 0.0, 1e6, closed,
                  "GB of live store pages beyond which new submaps are refused with a reason (0: no quota)"),
  };
}

}  // namespace

ServerConfig::ServerConfig() {
  mapping.train.batch = 4096;  // tile updates are small and frequent: see docs/benchmarks.md
}

void ServerConfig::validate() const {
  if (security && security_dir.empty())
    throw Error("config key security.dir: security.enabled is true but no PKI folder is named");
  check_region_keys(region_size, region_margin);
  if (quota.burst_s * quota.points_per_s < static_cast<double>(limits.max_points))
    throw Error("config keys quota.burst_s/quota.points_per_s: a burst of " + show(quota.burst_s * quota.points_per_s) +
                " points cannot hold one submap of limits.max_points = " + show(static_cast<double>(limits.max_points)));
  if (quota.burst_s * quota.submaps_per_s < 1.0)
    throw Error("config keys quota.burst_s/quota.submaps_per_s: a burst of " + show(quota.burst_s * quota.submaps_per_s) +
                " submaps cannot hold one submap");
  mapping.validate();
  const ShardMap shards = shard_map();
  if (shards.sharded() && !shards.contains(id))
    throw Error("config keys shards.ids/server.id: this server's id '" + id + "' is not among the shards " +
                shards.to_string());
  if (shards.sharded() && replicas > 1 && !(status_period < liveliness_s / 2))
    throw Error("config keys server.status_period/shards.liveliness_s: a shard's status every " + show(status_period) +
                " s cannot show it alive within " + show(liveliness_s) + " s (the period must be below half of it)");
  if (!model_authority.empty() && !shards.contains(model_authority))
    throw Error("config keys shards.model_authority/shards.ids: '" + model_authority +
                "' is not among the shards '" + shard_ids + "'");
}

ShardMap ServerConfig::shard_map() const {
  try {
    return ShardMap::parse(shard_ids);
  } catch (const Error& e) {
    throw Error(std::string("config key shards.ids: ") + e.what());
  }
}

std::string ServerConfig::model_authority_id() const {
  if (!model_authority.empty()) return model_authority;
  const ShardMap shards = shard_map();
  return shards.sharded() ? shards.shards().front() : id;
}

const ConfigTable<ServerConfig>& server_config_table() {
  static const ConfigTable<ServerConfig> table =
      ConfigTable<ServerConfig>(server_entries()).include(pipeline_config_table(), &ServerConfig::mapping);
  return table;
}

void set_server_value(ServerConfig& config, const std::string& key, const std::string& value) {
  server_config_table().set(config, key, value);
}

void apply_server_yaml(ServerConfig& config, const std::string& yaml_text, const std::string& source) {
  server_config_table().apply_yaml(config, yaml_text, source);
}

ServerConfig load_server_config(const std::filesystem::path& path) {
  ServerConfig config;
  server_config_table().apply_file(config, path);
  return config;
}

std::string to_yaml(const ServerConfig& config) {
  return server_config_table().to_yaml(config);
}

std::string to_markdown(const ServerConfig& config) {
  std::vector<MarkdownKey> keys;
  for (const auto& k : server_config_table().markdown_keys(config))
    if (!pipeline_config_table().contains(k.name)) keys.push_back(k);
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
