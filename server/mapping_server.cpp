#include "dnmap/server/mapping_server.hpp"

#include "dnmap/cli/progress.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <limits>
#include <thread>

#include "dnmap/crc32c.hpp"
#include "dnmap/install_dirs.hpp"
#include "dnmap/server/latency_log.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"
#include "dnmap/tile_map.hpp"
#include "dnmap/transport/dds_config.hpp"

namespace dnmap::server {
namespace {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

double unix_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// Tiles are made by make_tile (dnmap/tile_map.hpp): map deltas naming the shared model version
// (docs/protocol.md, "Map delta body"), a snapshot being the delta from nothing.
// A delta is sent only when it is below this share of the snapshot: otherwise the snapshot costs little
// more and also serves late joiners.
constexpr double kDeltaMaxShare = 0.7;
// Submap-to-tile latencies the status log summarises (the most recent ones).
constexpr size_t kLatencyWindow = 512;
// The feeder's threads, and the samples its queued shares may hold (about 16 regions' shares of a 64-beam
// scan; each share also keeps the rest of its submap's samples until it runs): beyond that the training
// thread feeds a share itself.
constexpr size_t kFeederThreads = 2;
constexpr size_t kFeederMaxSamples = size_t{8} << 20;
// Below the training thread, the prefetch worker and ingest: the feeder uses the CPU they leave (a share it
// has not fed when its region comes up is fed by the training thread then).
constexpr int kFeederNice = 10;
// Dirty regions whose oldest new submap is at most this much younger than the most stale one's count as
// equally stale (most_urgent): half a robot's scan period at 2 Hz.
constexpr double kStaleWindow = 0.25;
// The pre-trained shared model in deploy/models (made by deploy/make-shared-model.sh).
constexpr const char* kShippedModel = "shared-model.dnsm";

void log_line(const std::string& text) {
  std::fprintf(stderr, "[dnmap-server] %s\n", text.c_str());
  std::fflush(stderr);
}

// An update that failed on one submap (reading or sampling it, or feeding its samples): counted against
// the submap, so that one bad submap does not quarantine the regions it touches.
class SubmapFailure : public std::runtime_error {
 public:
  SubmapFailure(SubmapKey submap, const std::string& why) : std::runtime_error(why), key(std::move(submap)) {}
  SubmapKey key;
};

std::string clip(std::string text, size_t n) {
  if (text.size() > n) text.resize(n);
  return text;
}

}  // namespace

std::unique_ptr<transport::Participant> make_participant(const ServerConfig& config) {
  transport::DdsOptions o;
  o.vendor = transport::parse_vendor(config.vendor);
  if (config.domain >= 0) o.domain = config.domain;
  o.profile = config.profile;
  o.profile_dir = config.profile_dir;
  if (config.security) {
    o.security_dir = config.security_dir;
    o.identity = config.security_identity;
  }
  std::optional<transport::ResolvedDds> dds;
  try {
    dds = transport::resolve_dds(o, transport::DdsEnvironment::current(), "dds.profile");
  } catch (const Error& e) {
    if (!config.security) throw;
    throw Error(std::string("config keys dds.* / security.dir / security.identity: ") + e.what());
  }
  log_line(dds->describe());
  return transport::Participant::create(dds->config);
}

MappingServer::MappingServer(const ServerConfig& config, std::unique_ptr<transport::Participant> participant)
    : config_(config),
      shards_(config.shard_map()),
      authority_(config.model_authority_id()),
      follows_model_(shards_.sharded() && authority_ != config.id),
      store_(config.store, StoreOptions{config.store_check_s}),
      grid_(config.region_size, config.region_margin),
      ingest_(store_, grid_, config.limits,
              IngestQuota{config.quota.submaps_per_s, config.quota.points_per_s, config.quota.burst_s,
                          static_cast<size_t>(std::max(1, config.quota.max_robots)),
                          static_cast<uint64_t>(std::max(0.0, config.store_quota_gb) * 1e9)}),
      participant_(std::move(participant)),
      receiver_(
          *participant_, [this](const Submap& s) { return answer(s); },
          [this](const std::string& writer, const std::string& claimed, uint64_t seq,
                 const std::string& why) { refused(writer, claimed, seq, why); }),
      tiles_(participant_->create_writer<msg::TileUpdate>(transport::kTileTopic, transport::map_qos())),
      deltas_(
          participant_->create_writer<msg::TileUpdate>(transport::kTileDeltaTopic, transport::delta_qos())),
      models_(participant_->create_writer<msg::GlobalModel>(transport::kModelTopic, transport::map_qos())),
      status_(
          participant_->create_writer<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos())),
      watch_tiles_(participant_->create_reader<msg::TileUpdate>(transport::kTileTopic, transport::map_qos())),
      watch_deltas_(
          participant_->create_reader<msg::TileUpdate>(transport::kTileDeltaTopic, transport::delta_qos())),
      regions_(static_cast<size_t>(std::max(1, config.max_trainers)),
               [this](const RegionKey& key, Region& region) { evicted(key, region); }),
      feeder_(kFeederThreads, kFeederMaxSamples, kFeederNice) {
  config_.validate();
  peers_ = std::make_shared<ShardPeers>(config_.id, shards_, static_cast<size_t>(config_.replicas),
                                        config_.liveliness_s);
  ingest_.set_sharding(peers_);
  if (shards_.sharded() && peers_->replicated())
    replication_.reset(new Replication{
        participant_->create_reader<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos()),
        participant_->create_writer<Submap>(transport::kSubmapTopic, transport::submap_qos()),
        participant_->create_reader<msg::SubmapAck>(transport::kSubmapAckTopic, transport::ack_qos()),
        {},
        {},
        {}});
  if (follows_model_)
    model_feed_.emplace(participant_->create_reader<msg::GlobalModel>(transport::kModelTopic, transport::map_qos()));
  if (shards_.sharded())
    log_line("shard " + config_.id + " of " + shards_.to_string() + ", " + std::to_string(config_.replicas) +
             " holder(s) per region" +
             (follows_model_ ? ", following the model of " + authority_ : ", the model authority"));
  training_.model = config_.mapping.model;
  training_.train = config_.mapping.train;
  training_.preprocess = config_.mapping.data.preprocess;
  training_.sampling = config_.mapping.sampling_config();
  training_.max_samples = config_.replay_samples;
  for (const auto& [region, steps] : store_.replay_iterations()) replay_steps_[region] = steps;
  prefetch_ = std::make_unique<SamplePrefetch>(
      [this](const SubmapKey& key, const Submap& s) { return sample_regions(key, s); },
      static_cast<size_t>(config_.prefetch_submaps));
  if (!config_.latency_log.empty()) {
    latency_log_.reset(std::fopen(config_.latency_log.c_str(), "a"));
    if (!latency_log_)
      throw Error("server.latency_log: cannot open '" + config_.latency_log + "' for appending");
  }
  if (!config_.ros_cloud_topic.empty()) {
    RosIngestConfig rc;
    rc.robot_id = config_.ros_robot_id;
    rc.map_frame = config_.ros_map_frame;
    rc.max_points = config_.limits.max_points;
    ros_.reset(new Ros{RosIngest(rc),
                       participant_->create_reader<ros2::PointCloud2>(transport::ros_topic(config_.ros_cloud_topic),
                                                                      transport::ros_cloud_qos()),
                       participant_->create_reader<ros2::TFMessage>(transport::ros_topic(config_.ros_tf_static_topic),
                                                                    transport::ros_tf_static_qos()),
                       std::nullopt, std::nullopt});
    const bool odometry = config_.ros_pose_source == "odometry";
    const std::string pose_topic = transport::ros_topic(odometry ? config_.ros_odom_topic : config_.ros_tf_topic);
    if (odometry)
      ros_->odom.emplace(participant_->create_reader<ros2::Odometry>(pose_topic, transport::ros_odometry_qos()));
    else
      ros_->tf.emplace(participant_->create_reader<ros2::TFMessage>(pose_topic, transport::ros_tf_qos()));
    log_line("ros: clouds from " + transport::ros_topic(config_.ros_cloud_topic) + " posed in " +
             config_.ros_map_frame + " by " + pose_topic + (odometry ? " (odometry)" : "") + " and " +
             transport::ros_topic(config_.ros_tf_static_topic) + ", stored as robot " + config_.ros_robot_id);
  }
}

MappingServer::~MappingServer() = default;

ServerCounters MappingServer::counters() const {
  std::lock_guard lock(counters_mutex_);
  return counters_;
}

std::optional<msg::SubmapAck> MappingServer::answer(const Submap& submap) {
  auto ack = ingest_.handle(submap);
  if (!ack) return ack;
  if (ack->status == msg::AckStatus::accepted && prefetch_)
    prefetch_->offer({submap.robot_id, submap.sequence}, std::make_shared<const Submap>(submap));
  log_line(ack->robot_id + " seq " + std::to_string(ack->seq) + " " +
           (ack->status == msg::AckStatus::accepted    ? "accepted"
            : ack->status == msg::AckStatus::duplicate ? "duplicate"
                                                       : "rejected: " + ack->reason));
  return ack;
}

// A submap whose writer is not the robot it names (secured domains): never stored, never acknowledged,
// counted as rejected for the writer (when it is a known robot).
void MappingServer::refused(const std::string& writer, const std::string& claimed, uint64_t seq,
                            const std::string& why) {
  if (!writer.empty()) ingest_.count_refused(writer);
  // The claimed id (in `why` too) is the writer's text: printable and bounded in the log.
  const auto printable = [](std::string text, size_t most) {
    text.resize(std::min(text.size(), most));
    for (char& c : text)
      if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = '?';
    return text;
  };
  log_line("refused a submap naming " + printable(claimed, 64) + " seq " + std::to_string(seq) + ": " +
           printable(why, 200));
}

void MappingServer::poll_ros() {
  while (auto m = ros_->tf_static.take()) ros_->ingest.add_tf(*m, true);
  if (ros_->tf)
    while (auto m = ros_->tf->take()) ros_->ingest.add_tf(*m, false);
  if (ros_->odom)
    while (auto m = ros_->odom->take()) {
      try {
        ros_->ingest.add_odometry(*m);
      } catch (const Error& e) {
        log_line(std::string("ros: ") + e.what());
      }
    }
  while (auto m = ros_->clouds.take()) ros_->ingest.add_cloud(std::move(*m), unix_now());
  std::vector<std::string> dropped;
  for (const Submap& s : ros_->ingest.ready(unix_now(), dropped)) answer(s);  // no ack: ROS 2 has none
  for (const auto& d : dropped) log_line("ros: dropped " + d);
}

void MappingServer::ingest_loop(const std::atomic<bool>& stop) {
  while (!stop) {
    const bool submaps = receiver_.wait_for_data(ros_ ? 10ms : 50ms);
    if (ros_) {
      try {
        poll_ros();
      } catch (const std::exception& e) {
        log_line(std::string("ros: ") + e.what());
      }
    }
    if (!submaps) continue;
    try {
      receiver_.poll();
    } catch (const std::exception& e) {
      // An ack that could not be written is repaired by the robot's re-send (answered as a duplicate).
      log_line(std::string("ingest: ") + e.what());
    }
  }
}

void MappingServer::publish_model(uint64_t version, const std::vector<uint8_t>& payload) {
  models_.write(msg::GlobalModel{config_.id, version, payload});
  std::lock_guard lock(counters_mutex_);
  ++counters_.models_published;
}

void MappingServer::republish_stored() {
  if (auto model = store_.latest_model()) {
    shared_ = SharedModel::decode(model->second);
    model_version_ = model->first;
    if (!follows_model_) publish_model(model->first, model->second);
  }
  size_t n = 0, bytes = 0;
  // With standbys the stored tiles wait until this shard is caught up and serves them (republish_served):
  // another holder may have published newer versions of them meanwhile.
  const auto stored = replication_ ? std::vector<TileRecord>{} : store_.tiles();
  cli::ProgressBar progress("[dnmap-server] republish tiles", static_cast<long>(stored.size()), !stored.empty());
  for (const auto& t : stored) {
    write_tile(tiles_, msg::TileUpdate{t.region.x, t.region.y, t.tile_version, t.model_version, msg::TileOp::update,
                                       t.payload});
    ++n;
    bytes += t.payload.size();
    progress.update(static_cast<long>(n));
  }
  progress.finish();
  if (model_version_ || n)
    log_line("republished model v" + std::to_string(model_version_) + " and " + std::to_string(n) +
             " tiles (" + std::to_string(bytes / 1024) + " kB) from " + config_.store);
  if (!follows_model_ && !model_file().empty()) install_model_file();
}

// server.model_file, or with bootstrap.mode pretrained and no file named, the model shipped with the server.
std::string MappingServer::model_file() const {
  if (!config_.model_file.empty() || config_.bootstrap_mode != "pretrained") return config_.model_file;
  return data_dir("models", DNMAP_MODEL_DIR) + "/" + kShippedModel;
}

// A shared model trained elsewhere (server.model_file). When it differs from the stored one it becomes a
// new version: every region is dirty again, and each tile is re-trained against it and republished
// naming it; until then the published tiles keep naming the version they were trained with.
void MappingServer::install_model_file() {
  const std::string file = model_file();
  const auto t0 = std::chrono::steady_clock::now();
  log_line("loading shared model " + file);
  const auto shared = load_shared_model(file);
  log_line("shared model read in " +
           std::to_string(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()).substr(0, 4) +
           " s");
  try {
    NeuralMap(training_.model).set_shared_model(shared);  // refuses a model of another mode, D, B or width
  } catch (const Error& e) {
    throw Error(file + ": " + e.what() +
                (config_.model_file.empty()
                     ? " (the shipped model fits the default model.* keys: set server.model_file or "
                       "bootstrap.mode=joint)"
                     : ""));
  }
  const auto payload = shared.encode();
  const auto stored = store_.latest_model();
  if (stored && stored->second == payload) return;
  adopt_model(stored ? stored->first + 1 : 1, payload, shared, "loaded from " + file);
}

void MappingServer::adopt_model(uint64_t version, const std::vector<uint8_t>& payload, const SharedModel& shared,
                                const std::string& source) {
  const bool replaces = store_.latest_model().has_value();
  store_.install_model(version, payload);  // the model and every region dirty: one transaction
  shared_ = shared;
  model_version_ = version;
  feeder_.discard();  // what it holds feeds trainers that go now (their submaps are fed again)
  regions_.clear();  // trainers were built on the previous shared model (their data is in the store)
  evicted_unpublished_.clear();
  trainers_resident_ = 0;
  if (!follows_model_) publish_model(version, payload);
  log_line("shared model v" + std::to_string(version) + " " + source +
           (replaces ? ": every tile is re-trained against it" : ""));
}

void MappingServer::follow_model() {
  while (auto m = model_feed_->take()) {
    if (m->model_id != authority_ || m->version <= model_version_ || m->version == refused_model_version_) continue;
    try {
      SharedModel shared = SharedModel::decode(m->payload);
      NeuralMap(training_.model).set_shared_model(shared);  // refuses a model of another mode, D, B or width
      adopt_model(m->version, m->payload, shared, "from the model authority " + authority_);
    } catch (const std::exception& e) {
      refused_model_version_ = m->version;
      log_line("shared model v" + std::to_string(m->version) + " of the model authority " + authority_ +
               " refused (this shard keeps " +
               (model_version_ ? "v" + std::to_string(model_version_.load()) : std::string("waiting")) +
               "): " + e.what());
    }
  }
}

bool MappingServer::ensure_shared_model() {
  if (follows_model_) {
    follow_model();
    return shared_.has_value();
  }
  if (shared_) return true;
  scan_bootstrap_submaps();
  const auto& pick = bootstrap_;
  const bool waited = pick.first_usable > 0.0 && unix_now() - pick.first_usable > config_.bootstrap_wait;
  if (pick.usable.size() >= static_cast<size_t>(config_.bootstrap_submaps) || (!pick.usable.empty() && waited)) {
    bootstrap_shared_model();
    return true;
  }
  return false;
}

// The bootstrap trains on the first usable submaps in arrival order: a submap whose points all lie beyond
// the mapping range (they pass the submap limits, but preprocessing crops them) gives no samples and is
// skipped, so a few crafted submaps cannot stop the server from ever training.
void MappingServer::scan_bootstrap_submaps() {
  auto& pick = bootstrap_;
  const auto want = static_cast<size_t>(config_.bootstrap_submaps);
  if (pick.usable.size() >= want) return;
  for (const auto& [arrival, key] : store_.submaps_after(pick.cursor, kBootstrapScanBatch)) {
    pick.cursor = arrival;
    SampleSet samples;
    std::string why = "no samples within the mapping range";
    try {
      if (const auto submap = store_.get_submap(key.robot_id, key.sequence))
        samples = sample_submap(*submap, training_.preprocess, training_.sampling);
    } catch (const std::exception& e) {
      why = e.what();
    }
    if (std::none_of(samples.begin(), samples.end(), [](const RaySample& x) { return x.near_surface != 0; })) {
      ++pick.unusable;
      log_line("bootstrap: skips " + key.robot_id + "#" + std::to_string(key.sequence) + ": " + why);
      continue;
    }
    pick.samples.insert(pick.samples.end(), samples.begin(), samples.end());
    pick.usable.push_back(key);
    if (pick.first_usable == 0.0) pick.first_usable = unix_now();
    if (pick.usable.size() >= want) break;
  }
}

// Joint training of every parameter on the first usable submaps (all regions), then the decoder and
// component sets are frozen for good: every tile names this version (paper Sec. 5.3 trains them elsewhere).
void MappingServer::bootstrap_shared_model() {
  const auto start = Clock::now();
  NeuralMap map(training_.model);
  const SampleSet& samples = bootstrap_.samples;
  std::vector<Vec3f> surface;
  for (const auto& s : samples)
    if (s.near_surface) surface.push_back(s.position());
  map.allocate(surface);
  TrainConfig tc = training_.train;
  tc.freeze_shared = false;
  Trainer trainer(map, tc);
  trainer.set_samples(samples);
  const TrainStats stats = trainer.train(config_.bootstrap_iterations, [this](const TrainStats&) { ++steps_run_; });
  shared_ = map.shared_model();
  model_version_ = 1;
  const auto payload = shared_->encode();
  store_.put_model(model_version_, payload);
  publish_model(model_version_, payload);
  {
    std::lock_guard lock(counters_mutex_);
    counters_.training_iterations += static_cast<uint64_t>(config_.bootstrap_iterations);
  }
  char line[320];
  std::snprintf(line, sizeof(line),
                "shared model v1 bootstrapped from %zu submaps (%zu skipped: no samples; %zu samples, %d it, loss "
                "%.4f) in %.1f s",
                bootstrap_.usable.size(), bootstrap_.unusable, samples.size(), config_.bootstrap_iterations, stats.loss,
                seconds_since(start));
  log_line(line);
  SampleSet().swap(bootstrap_.samples);
}

RegionSamples MappingServer::sample_regions(const SubmapKey& key, const Submap& submap) const {
  return split_by_region(sample_submap(submap, training_.preprocess, training_.sampling),
                         store_.regions_of(key.robot_id, key.sequence), grid_);
}

// A region's trainer, made when it is not in memory (evicting the least recently used one beyond
// server.max_trainers): from the region's stored replay when it has one, then its unabsorbed submaps are
// fed by update_region, and its first update trains up to the steps the evicted trainer had run.
RegionTrainer& MappingServer::trainer_for(const RegionKey& region) {
  if (!regions_.find(region) && regions_.size() >= regions_.capacity())
    if (const RegionKey* victim = regions_.least_recent()) claim(*victim);  // evicted below
  auto& r = regions_[region];
  if (r.trainer) return *r.trainer;
  auto trainer =
      std::make_unique<RegionTrainer>(region, grid_.bounds_with_margin(region), training_, &*shared_);
  const auto replay = store_.replay(region);  // throws for a corrupt one: the region's update fails
  if (replay) trainer->restore({replay->samples, replay->seen, replay->iterations});
  const auto steps = replay_steps_.find(region);
  r.catch_up_to = steps == replay_steps_.end() ? 0 : steps->second;
  if (auto pending = evicted_unpublished_.find(region); pending != evicted_unpublished_.end()) {
    r.unpublished = std::move(pending->second);
    evicted_unpublished_.erase(pending);
  }
  r.trainer = std::move(trainer);
  trainers_resident_ = regions_.size();
  if (replay || r.catch_up_to > 0) {
    ++trainers_rebuilt_;
    log_line("trainer (" + std::to_string(region.x) + "," + std::to_string(region.y) +
             ") rebuilt from the store: " + std::to_string(replay ? replay->samples.size() : 0) +
             " replay samples, then its unabsorbed submaps; " + std::to_string(r.catch_up_to) +
             " steps to catch up (" + std::to_string(regions_.size()) + " of " +
             std::to_string(regions_.capacity()) + " trainers in memory)");
  }
  return *r.trainer;
}

void MappingServer::save_replay(const RegionKey& key, Region& r, const char* why) {
  const auto start = Clock::now();
  RegionReplay replay = r.trainer->replay();
  const std::vector<SubmapKey> absorbed(r.replayed.begin(), r.replayed.end());
  const size_t samples = replay.samples.size();
  uint64_t& steps = replay_steps_[key];
  steps = std::max(steps, replay.iterations);  // a rebuilt trainer that has not caught up keeps the count
  const size_t pruned = store_.put_replay(key, {std::move(replay.samples), replay.seen, steps}, absorbed);
  r.replayed.clear();  // absorbed: the store no longer lists them for the region
  char line[256];
  std::snprintf(line, sizeof(line),
                "replay (%d,%d) saved (%s): %zu samples, %zu submaps absorbed, %zu pruned, %.2f s", key.x,
                key.y, why, samples, absorbed.size(), pruned, seconds_since(start));
  log_line(line);
}

// Eviction loses nothing: with pruning on, the replay is saved (absorbing what was fed); with it off, or
// when the save fails, every submap fed since the last save is still stored unabsorbed and is fed again.
void MappingServer::evicted(const RegionKey& key, Region& r) {
  ++trainers_evicted_;
  trainers_resident_ = regions_.size();
  if (!r.unpublished.empty()) evicted_unpublished_[key] = std::move(r.unpublished);
  if (!r.trainer) return;
  uint64_t& steps = replay_steps_[key];
  const bool trained_more = r.trainer->iterations() > steps;  // the stored steps count is behind
  steps = std::max(steps, r.trainer->iterations());
  if (config_.absorb_submaps == 0) return;
  try {
    if (!r.replayed.empty() || trained_more) save_replay(key, r, "evicted");
  } catch (const std::exception& e) {
    log_line(
        "trainer (" + std::to_string(key.x) + "," + std::to_string(key.y) +
        ") evicted without saving its replay (its submaps stay in the store and are fed again): " + e.what());
  }
}

void MappingServer::retain(const RegionKey& key, Region& r) {
  if (config_.absorb_submaps == 0 || !r.trainer) return;
  const uint64_t quota = static_cast<uint64_t>(config_.store_quota_gb * 1e9);
  const bool over = quota > 0 && store_.used_bytes() >= quota;
  if (!over && r.replayed.size() < static_cast<size_t>(config_.absorb_submaps)) return;
  save_replay(key, r, over ? "the store is at its quota" : "store.absorb_submaps fed");
  if (!over) return;
  // At the quota every region in memory saves what it was fed: what they absorbed is pruned.
  feeder_.drain();
  regions_.for_each([&](const RegionKey& k, Region& other) {
    if (k != key && other.trainer && !other.replayed.empty())
      save_replay(k, other, "the store is at its quota");
  });
}

void MappingServer::update_region(const RegionState& state, int iterations, bool refinement) {
  const auto start = Clock::now();
  claim(state.region);  // the shares of earlier updates' submaps the feeder has not fed yet
  RegionTrainer& trainer = trainer_for(state.region);
  Region* const own = &regions_[state.region];
  size_t added = 0;
  double sample_s = 0.0;  // of replay_s: sampling the submaps (or waiting for the prefetch worker)
  for (const auto& key : store_.submaps_in_region(state.region)) {
    // A long backlog (the server behind its robots) gives way to stop: what was fed stays unabsorbed.
    if (stopping_ && *stopping_) return;
    if (own->replayed.count(key)) continue;
    if (auto f = submap_failures_.find(key); f != submap_failures_.end() && f->second.second.quarantined) continue;
    try {
      // Sample a submap once and feed every region it touches, so a scan spanning many regions is
      // preprocessed and sampled once, not once per region; mostly the prefetch worker has done it.
      const auto sample_start = Clock::now();
      auto ready = prefetch_ ? prefetch_->take(key) : nullptr;
      if (!ready) {
        const auto submap = store_.get_submap(key.robot_id, key.sequence);
        if (!submap) continue;
        ready = std::make_shared<const SamplePrefetch::Sampled>(
            SamplePrefetch::Sampled{sample_regions(key, *submap), submap->stamp});
      }
      sample_s += seconds_since(sample_start);
      for (const auto& [region, samples] : ready->regions) {
        if (region == state.region) {
          trainer.add_samples(samples);
          continue;
        }
        // Regions in memory take the samples too, and so do new ones while there is room (so nothing is
        // evicted here and the pointers stay valid); a region that would evict another takes them when it
        // is updated itself (from the store).
        Region* r = regions_.find(region);
        if ((!r || !r->trainer) && regions_.size() < regions_.capacity()) {
          trainer_for(region);
          r = regions_.find(region);
        }
        if (!r || !r->trainer) continue;
        // The other regions take their shares on the feeder while this one trains, bakes and publishes:
        // the update's first tile does not wait for them. (Their replayed sets are the feeder's now: the
        // share checks it there.) A share that fails is only logged: the region feeds that submap again
        // at its own update, where a failure counts against the submap.
        auto share = [r, where = region, key, ready, part = &samples] {  // (clang 14 captures no binding)
          if (r->replayed.count(key)) return;
          try {
            r->trainer->add_samples(*part);
            r->replayed.insert(key);
            r->unpublished.push_back({key, ready->stamp});
          } catch (const std::exception& e) {
            log_line("feeding (" + std::to_string(where.x) + "," + std::to_string(where.y) + ") with submap " +
                     key.robot_id + "#" + std::to_string(key.sequence) +
                     " failed (the region feeds it again at its own update): " + e.what());
          }
        };
        if (!feeder_.try_post(region, share, samples.size())) {
          claim(region);  // the feeder is full: fed here, after what it holds of the region
          share();
        }
      }
      own->replayed.insert(key);
      own->unpublished.push_back({key, ready->stamp});
    } catch (const std::exception& e) {
      throw SubmapFailure(key, e.what());
    }
    submap_failures_.erase(key);
    ++added;
  }
  if (trainer.num_samples() == 0) {
    // Only the margin of this region was touched and no sample landed in it: nothing to map yet.
    store_.mark_trained(state.region, state.generation);
    return;
  }
  const double replay_s = seconds_since(start);
  auto mark = Clock::now();
  // A rebuilt trainer first trains up to the steps its evicted predecessor had run (so that its tile is
  // no worse than the one clients hold), then the update's own steps.
  int catch_up = 0;
  if (const uint64_t goal = regions_[state.region].catch_up_to; goal > trainer.iterations())
    catch_up = static_cast<int>(std::min<uint64_t>(goal - trainer.iterations(),
                                                   static_cast<uint64_t>(std::numeric_limits<int>::max() - iterations)));
  const bool draft = is_draft(trainer, refinement, catch_up + iterations);
  RegionTrainer::Run run;
  if (catch_up > 0 && draft) {  // the catch-up trains the codes as its predecessor did
    run = trainer.train(catch_up, [this] { ++steps_run_; });
    catch_up = 0;
  }
  const int own_steps = run.steps;
  iterations += catch_up;
  {
    // Thawed again however the steps end (a failed update must not leave the next one frozen).
    struct Frozen {
      RegionTrainer& t;
      ~Frozen() { t.set_codes_frozen(false); }
    } frozen{trainer};
    trainer.set_codes_frozen(draft && config_.draft_freeze_codes);
    run = trainer.train(iterations, [this] { ++steps_run_; },
                        refinement ? std::function<bool()>([this] { return (stopping_ && *stopping_) || dirty_region_waiting(); })
                                   : std::function<bool()>());
  }
  iterations += own_steps;
  run.steps += own_steps;
  const double loss = run.loss;
  const double train_s = seconds_since(mark);
  {
    std::lock_guard lock(counters_mutex_);
    counters_.training_iterations += static_cast<uint64_t>(run.steps);
  }
  if (run.steps < iterations) {
    char line[160];
    std::snprintf(line, sizeof(line), "refinement of (%d,%d) paused after %d of %d steps (%.2f s): new submaps first (or stopping)",
                  state.region.x, state.region.y, run.steps, iterations, train_s);
    log_line(line);
    return;
  }
  mark = Clock::now();
  BakedMap baked = trainer.bake();
  const double bake_s = seconds_since(mark);
  mark = Clock::now();
  const auto [record, sent] = publish_tile(state.region, next_version(state), state.generation, std::move(baked), draft);
  const double publish_s = seconds_since(mark);
  log_latency(state.region, record.tile_version);
  const Region& published = regions_[state.region];
  char line[384];
  std::snprintf(
      line, sizeof(line),
      "tile (%d,%d) v%llu model v%llu: +%zu submaps, %zu samples, %d it (loss %.4f), %s%s %.1f kB of %.1f kB, "
      "%.2f s (replay %.2f of which sampling %.2f, train %.2f, bake %.2f, encode+store+publish %.2f)",
      state.region.x, state.region.y, static_cast<unsigned long long>(record.tile_version),
      static_cast<unsigned long long>(model_version_), added, trainer.num_samples(), iterations, loss,
      draft ? "draft " : "", published.chain > 0 ? "delta" : "snapshot", static_cast<double>(sent) / 1024.0,
      static_cast<double>(record.payload.size()) / 1024.0, seconds_since(start), replay_s, sample_s, train_s, bake_s,
      publish_s);
  log_line(line);
  retain(state.region, regions_[state.region]);
}

void MappingServer::claim(const RegionKey& region) {
  for (auto& share : feeder_.claim(region)) share();
}

bool MappingServer::is_draft(const RegionTrainer& trainer, bool refinement, int steps) const {
  // Only where refinement follows (it tops a region up to refine_iterations): a region past that keeps
  // whatever its updates publish, so those train and publish in full.
  return !refinement && config_.mapping.model.has_continuous() &&
         trainer.iterations() + static_cast<uint64_t>(steps) < static_cast<uint64_t>(config_.refine_iterations);
}

std::pair<TileRecord, size_t> MappingServer::publish_tile(const RegionKey& key, uint64_t version,
                                                          uint64_t generation, BakedMap baked, bool draft) {
  Region& r = regions_[key];
  const uint64_t model = model_version_;
  // The base clients hold: this shard's last version, unless another holder published since.
  const BakedMap* base =
      r.published && r.published_model == model && r.published_version + 1 == version ? r.published.get() : nullptr;
  if (base && config_.publish_tolerance > 0.0)
    baked = settle_onto(*base, baked, static_cast<float>(config_.publish_tolerance));
  if (draft)
    baked = coarsen_rows(base, baked, config_.draft_mantissa_bits, static_cast<float>(config_.draft_tolerance));
  TileHeader header;
  header.region_x = key.x;
  header.region_y = key.y;
  header.tile_version = version;
  header.model_version = model;
  // The snapshot (stored, and sent unless the delta is small) and the delta are encoded on two threads.
  std::vector<uint8_t> delta;
  std::exception_ptr delta_failed;
  std::thread delta_encoder;
  if (r.published && r.published_model == model && r.published_version + 1 == version &&
      r.chain + 1 < transport::kDeltaDepth)
    delta_encoder = std::thread([&] {
      try {
        delta = make_tile(header, baked, r.published.get());
      } catch (...) {
        delta_failed = std::current_exception();
      }
    });
  std::vector<uint8_t> snapshot;
  try {
    snapshot = make_tile(header, baked);
  } catch (...) {
    if (delta_encoder.joinable()) delta_encoder.join();
    throw;
  }
  if (delta_encoder.joinable()) delta_encoder.join();
  if (delta_failed) {
    try {
      std::rethrow_exception(delta_failed);
    } catch (const Error&) {
      // Not an extension of the published version (cannot happen while leaves only grow): a snapshot.
      delta.clear();
    }
  }
  if (delta.size() >= kDeltaMaxShare * static_cast<double>(snapshot.size())) delta.clear();
  TileRecord record{key, version, model, snapshot};
  store_.put_tile(record, generation);  // durable before any client sees the version
  const bool is_delta = !delta.empty();
  const auto& payload = is_delta ? delta : snapshot;
  write_tile(is_delta ? deltas_ : tiles_, msg::TileUpdate{key.x, key.y, version, model, msg::TileOp::update, payload});
  r.chain = is_delta ? r.chain + 1 : 0;
  r.published = std::make_shared<const BakedMap>(std::move(baked));
  r.published_version = version;
  r.published_model = model;
  {
    std::lock_guard lock(counters_mutex_);
    ++counters_.tiles_published;
    counters_.tile_bytes_published += payload.size();
    ++(is_delta ? counters_.deltas_published : counters_.snapshots_published);
    if (is_delta) counters_.delta_bytes_published += payload.size();
  }
  return {std::move(record), payload.size()};
}

// One JSON line per submap a published tile includes for the first time: the submap's stamp (the robot
// sets it at publication) and the tile's publication time, both unix seconds (docs/benchmarks.md).
void MappingServer::log_latency(const RegionKey& region, uint64_t tile_version) {
  auto& pending = regions_[region].unpublished;
  {
    const double now = unix_now();
    std::lock_guard lock(counters_mutex_);
    for (const auto& entry : pending) {
      const double latency = now - entry.second;
      if (recent_latencies_.size() < kLatencyWindow) {
        recent_latencies_.push_back(latency);
      } else {
        recent_latencies_[latency_next_] = latency;
        latency_next_ = (latency_next_ + 1) % kLatencyWindow;
      }
    }
  }
  if (latency_log_) {
    const double now = unix_now();
    for (const auto& [key, stamp] : pending)
      std::fprintf(latency_log_.get(), "%s\n",
                   latency_line({key.robot_id, key.sequence, region, tile_version, stamp, now}).c_str());
    std::fflush(latency_log_.get());
  }
  pending.clear();
}

void MappingServer::publish_status(double iterations_per_s) {
  msg::ServerStatus status;
  status.server_id = config_.id;
  const double now = unix_now();
  status.stamp.sec = static_cast<int32_t>(now);
  status.stamp.nanosec = static_cast<uint32_t>((now - std::floor(now)) * 1e9);
  for (const auto& [robot, t] : ingest_.tallies())
    status.robots.push_back(
        {robot, t.accepted, t.duplicate, t.rejected, t.points, t.last_seq, t.last_position, t.last_orientation});
  std::vector<msg::RegionWork> refining;
  {
    std::lock_guard lock(counters_mutex_);
    refining = refinement_left_;
    status.quarantined = quarantine_;
  }
  // A quarantined region is neither queued nor work: a client waiting for the server to be idle is told
  // about it in `quarantined` instead of waiting for good.
  std::set<RegionKey> left_alone;
  for (const auto& q : status.quarantined)
    if (q.robot_id.empty()) left_alone.insert({q.region_x, q.region_y});
  std::vector<RegionState> dirty;
  // Only the regions this shard serves now: a standby's are its owner's work.
  for (auto& r : store_.dirty_regions())  // most stale first
    if (!left_alone.count(r.region) && peers_->serves(r.region)) dirty.push_back(std::move(r));
  std::erase_if(refining, [&](const msg::RegionWork& w) {
    return left_alone.count({w.region_x, w.region_y}) > 0 || !peers_->serves({w.region_x, w.region_y});
  });
  status.queue_depth = static_cast<uint32_t>(dirty.size());
  status.training_rate = iterations_per_s;
  status.model_version = model_version_.load();
  // Dirty regions first (with their refinement left, if any), then the regions only left to refine.
  std::map<RegionKey, uint32_t> left;
  for (const auto& w : refining) left[{w.region_x, w.region_y}] = w.refine_iterations_left;
  for (const auto& r : dirty) {
    const auto it = left.find(r.region);
    status.work.push_back({r.region.x, r.region.y, r.dirty_since > 0.0 ? std::max(0.0, now - r.dirty_since) : 0.0,
                           it == left.end() ? 0u : it->second});
    if (it != left.end()) left.erase(it);
  }
  for (const auto& w : refining)
    if (left.count({w.region_x, w.region_y})) status.work.push_back(w);
  // Bounded, so the status stays one small sample however large the map: the most urgent entries.
  if (status.work.size() > kMaxStatusWork) status.work.resize(kMaxStatusWork);
  status.shards = shards_.to_string();
  status.region_size = config_.region_size;
  status.region_margin = config_.region_margin;
  status.caught_up = peers_->caught_up();
  if (replication_) status.handoffs = format_handoffs(store_.handoff_counts());
  status_.write(status);
}

std::vector<std::pair<RegionState, uint64_t>> MappingServer::refinement_left() {
  std::vector<std::pair<RegionState, uint64_t>> left;
  std::vector<msg::RegionWork> work;
  const auto want = static_cast<uint64_t>(config_.refine_iterations);
  for (const auto& r : store_.regions()) {
    if (r.tile_version == 0) continue;
    const Region* in_memory = regions_.find(r.region);
    const auto saved = replay_steps_.find(r.region);
    // A rebuilt trainer still owing its catch-up counts as its predecessor had (update_region adds it).
    const uint64_t done = in_memory && in_memory->trainer
                              ? std::max(in_memory->trainer->iterations(), in_memory->catch_up_to)
                          : saved != replay_steps_.end() ? saved->second
                                                         : 0;
    if (done >= want) continue;
    left.emplace_back(r, want - done);
    work.push_back({r.region.x, r.region.y, 0.0, static_cast<uint32_t>(std::min<uint64_t>(want - done, std::numeric_limits<uint32_t>::max()))});
  }
  std::lock_guard lock(counters_mutex_);
  refinement_left_ = std::move(work);
  return left;
}

void MappingServer::status_loop(const std::atomic<bool>& stop) {
  auto last = Clock::now();
  uint64_t last_steps = steps_run_;
  std::map<std::string, uint64_t> throttled_logged;  // bounded like the tallies (quota.max_robots)
  while (!stop) {
    std::this_thread::sleep_for(20ms);
    try {
      watch_tiles();
    } catch (const std::exception& e) {
      log_line(std::string("tile watch: ") + e.what());
    }
    if (replication_) {
      try {
        while (auto peer = replication_->statuses.take())
          peers_->heard(peer->server_id, peer->caught_up, peer->handoffs);
        hand_off();
      } catch (const std::exception& e) {
        log_line(std::string("hand-off: ") + e.what());
      }
    }
    if (seconds_since(last) < config_.status_period) continue;
    const auto c = counters();
    const uint64_t steps = steps_run_;  // counted as they run: a long refinement step shows its rate
    const double rate = static_cast<double>(steps - last_steps) / seconds_since(last);
    last = Clock::now();
    last_steps = steps;
    try {
      publish_status(rate);
      std::vector<double> lat;
      {
        std::lock_guard lock(counters_mutex_);
        lat = recent_latencies_;
      }
      std::sort(lat.begin(), lat.end());
      const SamplePrefetch::Stats pf = prefetch_ ? prefetch_->stats() : SamplePrefetch::Stats{};
      auto pct = [&](double p) { return lat.empty() ? 0.0 : lat[std::min(lat.size() - 1, size_t(p * lat.size()))]; };
      char line[600];
      std::snprintf(
          line, sizeof(line),
          "status: %llu submaps stored, %zu dirty regions, %.0f it/s, %llu tiles (%llu snapshots, %llu "
          "deltas; "
          "%llu kB) published, latency p50 %.2f s p95 %.2f s (last %zu submaps), prefetched %llu of %llu "
          "sampled; "
          "%llu trainers in memory (%llu evicted, %llu rebuilt), store %.1f MB live, %llu submaps pruned",
          static_cast<unsigned long long>(store_.submap_count()), served_dirty(), rate,
          static_cast<unsigned long long>(c.tiles_published),
          static_cast<unsigned long long>(c.snapshots_published),
          static_cast<unsigned long long>(c.deltas_published),
          static_cast<unsigned long long>(c.tile_bytes_published / 1024), pct(0.5), pct(0.95), lat.size(),
          static_cast<unsigned long long>(pf.hits), static_cast<unsigned long long>(pf.hits + pf.misses),
          static_cast<unsigned long long>(trainers_resident_.load()),
          static_cast<unsigned long long>(trainers_evicted_.load()),
          static_cast<unsigned long long>(trainers_rebuilt_.load()),
          static_cast<double>(store_.used_bytes()) / 1e6,
          static_cast<unsigned long long>(store_.pruned_count()));
      log_line(line);
      // Robots over their quota since the previous status (their submaps were not answered).
      for (const auto& [robot, t] : ingest_.tallies()) {
        uint64_t& seen = throttled_logged[robot];
        const bool other = robot == kInvalidRobot || robot == kOtherRobots;
        const uint64_t now_count = other ? t.rejected : t.throttled;
        if (now_count > seen)
          log_line("quota: " + std::to_string(now_count - seen) + " submaps not answered: " +
                   (robot == kInvalidRobot  ? std::string("invalid robot id")
                    : robot == kOtherRobots ? "robot ids beyond quota.max_robots"
                                            : robot + " over its quota (re-sent later)"));
        seen = now_count;
      }
    } catch (const std::exception& e) {
      log_line(std::string("status: ") + e.what());
    }
  }
}

void MappingServer::run(const std::atomic<bool>& stop) {
  stopping_ = &stop;
  republish_stored();
  std::atomic<bool> ingest_stop{false};
  std::thread ingest([&] { ingest_loop(ingest_stop); });
  // The ingest thread holds references into this object: it ends before run() returns, error or not.
  struct Joiner {
    std::atomic<bool>& flag;
    std::thread& thread;
    ~Joiner() {
      flag = true;
      thread.join();
    }
  } joiner{ingest_stop, ingest};
  // Status on its own thread, so it keeps its period while a long training step runs.
  std::thread status([&] { status_loop(ingest_stop); });
  Joiner status_joiner{ingest_stop, status};
  while (!stop) {
    bool worked = false;
    try {
      republish_served();
      reassert_regions();
      if (ensure_shared_model()) {
        const auto refining = refinement_left();  // also what the status reports
        if (const auto next = next_region(refining)) {
          const RegionState& region = next->state;
          try {
            update_region(region, next->iterations, next->refinement);
            if (auto it = region_failures_.find(region.region); it != region_failures_.end()) {
              region_failures_.erase(it);
              publish_quarantine();
            }
          } catch (const StoreFull&) {
            throw;  // not the region's fault: the pause below, no quarantine
          } catch (const SubmapFailure& e) {
            note_failure(region, &e.key, e.what());
          } catch (const std::exception& e) {
            note_failure(region, nullptr, e.what());
          }
          worked = true;
        }
      }
    } catch (const StoreFull& e) {
      if (!store_full_logged_) log_line(std::string("training paused, the store is full: ") + e.what());
      store_full_logged_ = true;
      std::this_thread::sleep_for(1s);
      continue;
    } catch (const std::exception& e) {
      // Whatever the data did, the server keeps ingesting and tries again after a pause; stored submaps are
      // never lost.
      log_line(std::string("training: ") + e.what() + "; retrying in 1 s");
      std::this_thread::sleep_for(1s);
    }
    if (worked && store_full_logged_) {
      log_line("training resumed: the store has space again");
      store_full_logged_ = false;
    }
    if (!worked) std::this_thread::sleep_for(20ms);
  }
}

void MappingServer::write_tile(transport::Writer<msg::TileUpdate>& topic, const msg::TileUpdate& update) {
  note_written(update);  // before the write: the watch may see the sample at once
  topic.write(update);
}

void MappingServer::note_written(const msg::TileUpdate& u) {
  std::lock_guard lock(watch_mutex_);
  auto& history = written_[{u.region_x, u.region_y}];
  history.push_back({u.tile_version, crc32c(u.payload)});
  while (history.size() > kWrittenHistory) history.pop_front();
}

// A sample on the tile topics that is not one of the last ones this server wrote for its region (same
// version, same payload) is foreign: the region is queued for republication.
void MappingServer::watch_tiles() {
  for (auto* reader : {&watch_tiles_, &watch_deltas_})
    while (auto u = reader->take()) {
      const RegionKey key{u->region_x, u->region_y};
      if (!peers_->holds(key)) continue;  // another shard's region: its own watch answers forgers
      const uint32_t crc = crc32c(u->payload);
      std::lock_guard lock(watch_mutex_);
      if (replication_) {
        uint64_t& seen = topic_version_[key];
        seen = std::max(seen, u->tile_version);
        if (!peers_->serves(key)) continue;  // the holder serving it now writes it
      }
      const auto it = written_.find(key);
      const bool own = it != written_.end() && std::any_of(it->second.begin(), it->second.end(), [&](const Written& w) {
                         return w.version == u->tile_version && w.crc == crc;
                       });
      if (own) continue;
      ++foreign_tiles_;
      if (reassert_.size() < kMaxReassertPending || reassert_.count(key)) {
        uint64_t& v = reassert_[key];
        v = std::max(v, u->tile_version);
      }
    }
}

// Republishes the regions with a foreign tile (training thread): the stored snapshot again, under the
// next version, or past the foreign one when that lies just ahead (so that it is not stale against it,
// dnmap::tile_version_is_stale); a removal where this server has no tile.
void MappingServer::reassert_regions() {
  std::map<RegionKey, uint64_t> due;
  const auto now = Clock::now();
  {
    std::lock_guard lock(watch_mutex_);
    for (auto it = reassert_.begin(); it != reassert_.end();) {
      auto last = reasserted_.find(it->first);
      if (last != reasserted_.end() && now - last->second < kReassertPeriod) {
        ++it;
        continue;
      }
      due.insert(*it);
      it = reassert_.erase(it);
    }
  }
  for (const auto& [key, foreign] : due) {
    reasserted_[key] = now;
    const std::string where = "(" + std::to_string(key.x) + "," + std::to_string(key.y) + ")";
    const auto stored = store_.tile(key);
    // With standbys a foreign version is usually another holder's last one (written before this shard took
    // the region back, or over): this shard's next update publishes above it from everything it holds,
    // and a stored map that is current goes out again above it now. Never a removal: the other holder's
    // map is a real one.
    if (replication_ && (!stored || region_dirty(key))) continue;
    if (!stored) {
      write_tile(tiles_, msg::TileUpdate{key.x, key.y, std::max<uint64_t>(foreign, 1), 0, msg::TileOp::remove, {}});
      log_line("tile watch: a tile of region " + where + " v" + std::to_string(foreign) +
               " this server did not write (no map here): removed");
      continue;
    }
    uint64_t version = stored->tile_version + 1;
    if (foreign >= version && foreign - version < kTileStaleWindow && foreign < UINT64_MAX) version = foreign + 1;
    if (replication_) version = next_version(RegionState{key, 0, 0, stored->tile_version, 0.0});
    DecodedTile tile = decode_tile(stored->payload);
    TileHeader header = tile.header;
    header.tile_version = version;
    const TileRecord record{key, version, stored->model_version, encode_tile(header, tile.body)};
    store_.replace_tile(record);
    write_tile(tiles_, msg::TileUpdate{key.x, key.y, version, record.model_version, msg::TileOp::update, record.payload});
    if (Region* r = regions_.find(key)) {
      r->published_version = version;
      r->chain = 0;
    }
    log_line("tile watch: a tile of region " + where + " v" + std::to_string(foreign) +
             " this server did not write: its map republished as v" + std::to_string(version));
  }
  while (reasserted_.size() > kMaxReassertPending) {  // bounded: the oldest republication goes
    auto oldest = std::min_element(reasserted_.begin(), reasserted_.end(),
                                   [](const auto& a, const auto& b) { return a.second < b.second; });
    reasserted_.erase(oldest);
  }
}

// Dirty regions first (most stale first), then idle refinement in the store's order (larger steps than on
// ingest: fewer tile versions to stream for the same training).
bool MappingServer::region_ready(const RegionState& r, Clock::time_point now, bool take) {
  if (!peers_->serves(r.region)) return false;  // a standby's region, or one its holder is catching up on
  auto it = region_failures_.find(r.region);
  if (it == region_failures_.end()) return true;
  if (it->second.quarantined) {
    if (r.generation <= it->second.generation) return false;
    if (!take) return true;
    log_line("region (" + std::to_string(r.region.x) + "," + std::to_string(r.region.y) +
             ") leaves quarantine: new submaps reached it");
    region_failures_.erase(it);
    publish_quarantine();
    return true;
  }
  return now >= it->second.retry;
}

bool MappingServer::dirty_region_waiting() {
  const auto now = Clock::now();
  for (const auto& r : store_.dirty_regions())
    if (region_ready(r, now, false)) return true;
  return false;
}

std::optional<MappingServer::Pick> MappingServer::next_region(
    const std::vector<std::pair<RegionState, uint64_t>>& refining) {
  const auto now = Clock::now();
  auto ready = [&](const RegionState& r) { return region_ready(r, now, true); };
  const auto dirty = store_.dirty_regions();  // most stale first
  const RegionState* pick =
      most_urgent(dirty, kStaleWindow, [&](const RegionState& r) { return region_ready(r, now, false); });
  if (pick && ready(*pick)) return Pick{*pick, config_.update_iterations, false};
  for (const auto& [r, left] : refining)
    if (ready(r))
      return Pick{r, static_cast<int>(std::min<uint64_t>(left, static_cast<uint64_t>(config_.refine_chunk))), true};
  return std::nullopt;
}

void MappingServer::note_failure(const RegionState& state, const SubmapKey* submap, const std::string& why) {
  const auto K = static_cast<uint32_t>(config_.max_failures);
  const std::string where = "(" + std::to_string(state.region.x) + "," + std::to_string(state.region.y) + ")";
  const auto now = Clock::now();
  if (submap) {
    auto& [region, f] = submap_failures_[*submap];
    region = state.region;
    ++f.count;
    f.reason = clip(why, kMaxQuarantineReason);
    f.quarantined = f.count >= K;
    log_line("training " + where + ": submap " + submap->robot_id + "#" + std::to_string(submap->sequence) +
             " failed (" + std::to_string(f.count) + " of " + std::to_string(K) + "): " + why +
             (f.quarantined ? "; quarantined: the region trains without it" : ""));
    region_failures_[state.region].retry = now + 1s;  // a short pause for the region, not counted against it
  } else {
    auto& f = region_failures_[state.region];
    ++f.count;
    f.reason = clip(why, kMaxQuarantineReason);
    f.retry = now + std::chrono::seconds(1 << std::min<uint32_t>(f.count - 1, 6));  // 1 s, 2 s, ... 64 s
    f.quarantined = f.count >= K;
    f.generation = state.generation;
    log_line("training " + where + ": update failed (" + std::to_string(f.count) + " of " + std::to_string(K) +
             "): " + why + (f.quarantined ? "; quarantined until new submaps reach it, the other regions train on"
                                          : "; the other regions go first"));
  }
  publish_quarantine();
}

void MappingServer::publish_quarantine() {
  std::vector<msg::Quarantined> q;
  for (const auto& [region, f] : region_failures_)
    if (f.quarantined && q.size() < kMaxStatusQuarantined) q.push_back({region.x, region.y, "", 0, f.count, f.reason});
  for (const auto& [key, entry] : submap_failures_) {
    const auto& [region, f] = entry;
    if (f.quarantined && q.size() < kMaxStatusQuarantined)
      q.push_back({region.x, region.y, key.robot_id, key.sequence, f.count, f.reason});
  }
  std::lock_guard lock(counters_mutex_);
  quarantine_ = std::move(q);
}

// The version after the region's stored one, and with standbys after the highest one seen on the tile
// topics (another holder's, while it served the region), unless that lies absurdly far ahead (a forger's).
uint64_t MappingServer::next_version(const RegionState& state) {
  uint64_t version = state.tile_version + 1;
  if (!replication_) return version;
  std::lock_guard lock(watch_mutex_);
  const auto it = topic_version_.find(state.region);
  if (it != topic_version_.end() && it->second >= version && it->second - state.tile_version < (uint64_t{1} << 40))
    version = it->second + 1;
  return version;
}

size_t MappingServer::served_dirty() const {
  size_t n = 0;
  for (const auto& r : store_.dirty_regions()) n += peers_->serves(r.region);
  return n;
}

bool MappingServer::region_dirty(const RegionKey& key) const {
  for (const auto& r : store_.dirty_regions())
    if (r.region == key) return true;
  return false;
}

// Once caught up (again), the stored tiles of the regions this shard serves: as stored when no holder
// published a newer version meanwhile, above the newest one when the stored map is current, and none when
// new submaps wait (the update publishes).
void MappingServer::republish_served() {
  if (!replication_) return;
  if (!peers_->caught_up()) {
    republished_ = false;
    return;
  }
  if (republished_) return;
  republished_ = true;
  size_t same = 0, above = 0;
  for (const auto& t : store_.tiles()) {
    if (!peers_->serves(t.region)) continue;
    uint64_t seen = 0;
    {
      std::lock_guard lock(watch_mutex_);
      const auto it = topic_version_.find(t.region);
      if (it != topic_version_.end()) seen = it->second;
    }
    if (seen <= t.tile_version) {
      write_tile(tiles_, msg::TileUpdate{t.region.x, t.region.y, t.tile_version, t.model_version, msg::TileOp::update,
                                         t.payload});
      ++same;
    } else if (!region_dirty(t.region)) {
      std::lock_guard lock(watch_mutex_);
      reassert_[t.region] = std::max(reassert_[t.region], seen);
      ++above;
    }
  }
  log_line("caught up: serving again; " + std::to_string(same) + " stored tiles republished, " +
           std::to_string(above) + " to go out above another holder's version");
}

// One round of hand-offs (status thread, about once a second): the answers of the returning holders end
// their entries; every entry of a holder that is up and was not sent in the last 2 s is sent again.
void MappingServer::hand_off() {
  if (!replication_) return;
  Replication& h = *replication_;
  // Every 20 ms: the answers, matched against the shards that had hand-offs at the last round (the store
  // is read only then: this runs on the status thread, which must keep its period).
  while (auto a = h.answers.take()) {
    if (a->server_id.empty() || !h.pending.count(a->server_id)) continue;
    if (a->status != msg::AckStatus::accepted && a->status != msg::AckStatus::duplicate) continue;
    const SubmapKey key{a->robot_id, a->seq};
    store_.remove_handoff(a->server_id, key);
    h.sent.erase({a->server_id, key});
  }
  const auto now = Clock::now();
  if (now - h.last_round < 1s) return;
  h.last_round = now;
  const auto counts = store_.handoff_counts();
  h.pending.clear();
  for (const auto& [shard, n] : counts)
    if (n > 0) h.pending.insert(shard);
  for (const auto& [shard, n] : counts) {
    if (n == 0 || !peers_->up(shard)) continue;
    size_t written = 0;
    for (const auto& key : store_.handoffs(shard, 64)) {
      auto& last = h.sent[{shard, key}];
      if (last != Clock::time_point{} && now - last < 2s) continue;
      const auto submap = store_.get_submap(key.robot_id, key.sequence);
      if (!submap) {  // pruned before it was recorded: nothing to hand over
        store_.remove_handoff(shard, key);
        continue;
      }
      h.handoff.write(*submap);
      last = now;
      ++written;
    }
    if (written) log_line("hand-off: " + std::to_string(written) + " of " + std::to_string(n) + " submaps sent to " + shard);
  }
  while (h.sent.size() > 4096) h.sent.erase(h.sent.begin());  // bounded: an entry sent again is re-added
}

}  // namespace dnmap::server
