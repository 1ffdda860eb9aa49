#pragma once
// dnmap-server's configuration: one YAML file (sections of key: value) plus `--set section.key=value`
// overrides. Server sections are below; every other section (data, sampling, model, train) is the
// offline pipeline's (dnmap/config.hpp), so a tile is mapped exactly as `dnmap map` would map it.
#include <filesystem>
#include <string>
#include <vector>

#include "dnmap/config.hpp"
#include "dnmap/shard_map.hpp"
#include "dnmap/submap.hpp"

namespace dnmap::server {

struct ServerConfig {
  // server.*
  std::string id = "dnmap-server";
  std::string store = "dnmap-server.db";
  double store_check_s = 10.0;  // time budget of the store's integrity check at open; 0: none
  double status_period = 1.0;  // s
  std::string model_file;   // a shared model trained elsewhere (dnmap map --shared-out); empty: bootstrap
  std::string latency_log;  // JSON lines: publication-to-tile latency of every submap (benchmarks)
  // dds.*: the keys of transport::dds_config_table(), which dnmap-client and dnmap-viewer read, spelt the
  // same, over fields of the server's own since this library builds without a DDS vendor
  // (ClientConfig.KeysAreTheServersKeys holds the names, ranges and defaults equal).
  std::string vendor = "fastdds";
  int domain = -1;          // -1: ROS_DOMAIN_ID, else 0
  std::string profile;      // loopback, lan, a file; empty: the vendor's variable, else loopback
  std::string profile_dir;  // folder of the named profiles; empty: the installed share/dnmap/dds
  // security.* (docs/security.md): DDS-Security with the PKI folder of deploy/security/dnmap-pki.sh
  bool security = false;
  std::string security_dir;
  std::string security_identity = "server";
  // shards.* (docs/scaling.md): several servers serving one map, each owning the regions that rendezvous
  // hashing (dnmap/shard_map.hpp) gives its server.id. `shard_ids` lists every shard, server.id among them
  // ("a,b"; empty: this server owns every region); `model_authority` is the one shard that installs and
  // publishes the shared model (empty: the first id in sorted order), which the others follow.
  std::string shard_ids;
  std::string model_authority;
  // Shards holding each region (its first `replicas` by rank, docs/scaling.md): the owner serves it, the
  // others keep its submaps and take over when the owner's status has not been heard for liveliness_s.
  int replicas = 1;
  double liveliness_s = 3.0;
  // regions.*
  double region_size = 50.0;
  double region_margin = 3.0;
  // update.*
  // Training steps of the update that first publishes new submaps: small, so a scan reaches the clients
  // within a second (docs/benchmarks.md, "Submap-to-tile latency"); refinement makes up the rest.
  int update_iterations = 10;
  size_t replay_samples = 1'500'000;  // replay buffer per region
  int refine_iterations = 3000;       // a region keeps training while idle until it has had this many
  // Steps per refinement update (one tile published per chunk). A chunk gives way to new submaps every
  // RegionTrainer::kYieldSlice steps and goes on later, so a long one costs no latency; one chunk for
  // the whole refinement streams each region's refined map once.
  int refine_chunk = 3000;
  // Drafts: an update of new submaps that refinement will follow (the region has had fewer than
  // refine_iterations steps after it) trains only the continuous rows, so no code changes, and
  // publishes those rows to draft_mantissa_bits of binary16's 10 (coarsen_rows, dnmap/tile_delta.hpp):
  // clients get the new surface in a draft of a few bits per corner, and the refinement sends the codes
  // and exact rows once (docs/protocol.md, "Following a region"). Modes without continuous rows train
  // and publish every update in full.
  bool draft_freeze_codes = true;
  int draft_mantissa_bits = 2;
  // A draft re-sends a continuous row clients hold only once it moved by more than this in some
  // component (coarsen_rows): a scan that overlaps the last one moves every row of the region a little,
  // and the refinement sends them exactly anyway. New corners are always sent.
  double draft_tolerance = 0.2;
  // A continuous row (shine: feature row) clients hold is re-sent once it moved by more than this in
  // some component (settle_onto); 0 sends every change, exactly.
  double publish_tolerance = 0.0;
  // Accepted submaps sampled ahead on a worker thread, at most this many queued or ready (0: the
  // training thread samples each submap itself when it first trains a region it touches).
  int prefetch_submaps = 16;
  // A region or a submap whose update failed this many times in a row is quarantined: reported in the
  // status and left alone (a region until new submaps reach it, a submap for the server's run).
  int max_failures = 3;
  // Region trainers held in memory at once (each up to update.replay_samples samples, twice, plus its
  // map): beyond this the least recently used one is evicted (its replay saved to the store) and rebuilt
  // from the store when its region is updated again (docs/operations.md, "Trainers and memory").
  int max_trainers = 16;
  // store.* retention (docs/operations.md, "Retention and quota"): a region saves its replay once this
  // many submaps were fed to it since the last save, and a submap every region it touches has saved is
  // pruned (its points go; 0: never prune). Beyond quota_gb of live pages new submaps are refused.
  int absorb_submaps = 500;
  double store_quota_gb = 64.0;  // 0: no quota
  // bootstrap.*
  // "pretrained": serve from the first submap with server.model_file, or when that is empty the model
  // shipped in deploy/models; "joint": train the shared model on the first submaps (below).
  std::string bootstrap_mode = "pretrained";
  int bootstrap_submaps = 6;  // accepted submaps before the shared model is trained
  int bootstrap_iterations = 1500;
  double bootstrap_wait = 10.0;  // s after the first submap: bootstrap with what there is
  // limits.*
  SubmapLimits limits;
  // ros.* (docs/ros2.md): sensor_msgs/msg/PointCloud2 on rt/<cloud_topic>, posed by rt/<tf_topic> (or
  // rt/<odom_topic>) and rt/<tf_static_topic>; an empty cloud_topic turns it off.
  std::string ros_cloud_topic;
  std::string ros_tf_topic = "tf";
  std::string ros_tf_static_topic = "tf_static";
  // "tf": dynamic poses from ros_tf_topic; "odometry": from nav_msgs/msg/Odometry on ros_odom_topic
  // (header.frame_id -> child_frame_id, i.e. map_frame -> the robot's base), static mounts from tf_static.
  std::string ros_pose_source = "tf";
  std::string ros_odom_topic = "odom";
  std::string ros_map_frame = "map";
  std::string ros_robot_id = "ros2";
  // quota.*: each robot's submaps are metered by two token buckets (submaps and points), each holding
  // burst_s seconds of its rate; a submap beyond them is not answered (the robot re-sends it later), so a
  // robot that floods cannot starve the others. At most max_robots robot ids are served.
  struct Quota {
    double submaps_per_s = 20.0;
    double points_per_s = 5e6;
    double burst_s = 5.0;
    int max_robots = 256;
  } quota;

  PipelineConfig mapping;  // data.preprocess, sampling, model, train

  ServerConfig();
  void validate() const;
  // shards.ids as a shard map (unsharded when empty), and the shard that publishes the model.
  ShardMap shard_map() const;
  std::string model_authority_id() const;
};

// The server's sections, then the pipeline's keys over ServerConfig::mapping (dnmap/config_table.hpp).
const ConfigTable<ServerConfig>& server_config_table();

// Sets a key (server sections, or the pipeline's); throws dnmap::Error naming the key and its range.
void set_server_value(ServerConfig& config, const std::string& key, const std::string& value);
void apply_server_yaml(ServerConfig& config, const std::string& yaml_text, const std::string& source);
ServerConfig load_server_config(const std::filesystem::path& path);
// Every key, the pipeline's included, with its effective value; reads back to the same configuration.
std::string to_yaml(const ServerConfig& config);
// The server sections as Markdown tables (docs/configuration.md), then the mapping defaults it changes.
std::string to_markdown(const ServerConfig& config);

}  // namespace dnmap::server
