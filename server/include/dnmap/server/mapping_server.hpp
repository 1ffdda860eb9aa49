#pragma once
// dnmap-server's core: ingest submaps from DDS, keep them durable, train one tile per region against one
// frozen shared model (decoder + component sets), publish tiles and the model. Thin over the store,
// the engine and the transport; the daemon (main.cpp) only parses the configuration and runs it.
#include <atomic>
#include <chrono>
#include <mutex>
#include <cstdio>
#include <deque>
#include <exception>
#include <map>
#include <memory>
#include <optional>
#include <set>

#include "dnmap/server/ingest.hpp"
#include "dnmap/server/lru_cache.hpp"
#include "dnmap/server/region_feeder.hpp"
#include "dnmap/server/region_trainer.hpp"
#include "dnmap/server/ros_ingest.hpp"
#include "dnmap/server/sample_prefetch.hpp"
#include "dnmap/server/server_config.hpp"
#include "dnmap/server/shard_peers.hpp"
#include "dnmap/server/store.hpp"
#include "dnmap/transport/submap_link.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap::server {

struct ServerCounters {
  uint64_t tiles_published = 0, tile_bytes_published = 0, models_published = 0;
  uint64_t snapshots_published = 0, deltas_published = 0, delta_bytes_published = 0;
  uint64_t training_iterations = 0;
};

// At most this many regions in ServerStatus::work (the most stale first; non-empty means not idle).
inline constexpr size_t kMaxStatusWork = 1000;
// At most this many entries in ServerStatus::quarantined, each reason at most kMaxQuarantineReason bytes.
inline constexpr size_t kMaxStatusQuarantined = 100;
inline constexpr size_t kMaxQuarantineReason = 200;
// Submaps the joint bootstrap examines per training-loop pass while it looks for usable ones.
inline constexpr size_t kBootstrapScanBatch = 64;
// The tile watch (docs/security.md, "Hostile input"): the server reads its own tile topics and answers a
// sample it did not write (a forger's, or another server's) by publishing its own current snapshot of that
// region again under a version that replaces the foreign one (a removal for a region it has no tile of),
// at most once per region per kReassertPeriod and for at most kMaxReassertPending regions at a time.
inline constexpr std::chrono::milliseconds kReassertPeriod{1000};
inline constexpr size_t kMaxReassertPending = 256;
inline constexpr size_t kWrittenHistory = 8;  // samples per region remembered as this server's own

class MappingServer {
 public:
  MappingServer(const ServerConfig& config, std::unique_ptr<transport::Participant> participant);
  ~MappingServer();

  // Serves until `stop` is set: the ingest thread answers submaps, this thread trains and publishes.
  void run(const std::atomic<bool>& stop);
  ServerCounters counters() const;

 private:
  void ingest_loop(const std::atomic<bool>& stop);
  std::optional<msg::SubmapAck> answer(const Submap& submap);
  void refused(const std::string& writer, const std::string& claimed, uint64_t seq, const std::string& why);
  void republish_stored();
  bool ensure_shared_model();
  void install_model_file();
  std::string model_file() const;
  void bootstrap_shared_model();
  // Samples the stored submaps the bootstrap has not examined yet (a batch per call), keeping the usable
  // ones (with surface samples) until bootstrap.submaps are found.
  void scan_bootstrap_submaps();
  // The region the training loop updates next: the most stale dirty one (of those about as stale, the one
  // with the most new submaps), else the first with refinement left, skipping quarantined regions and those
  // waiting out a back-off after a failure.
  struct Pick {
    RegionState state;
    int iterations = 0;
    bool refinement = false;  // idle refinement: yields to new submaps, publishes when its chunk is done
  };
  std::optional<Pick> next_region(const std::vector<std::pair<RegionState, uint64_t>>& refining);
  // Whether a dirty region is waiting that the training loop could take now (refinement yields to it).
  bool dirty_region_waiting();
  // Whether the loop may take `r` now: not quarantined (a quarantined region with new submaps leaves
  // quarantine when `take`), not waiting out a back-off.
  bool region_ready(const RegionState& r, std::chrono::steady_clock::time_point now, bool take);
  void note_failure(const RegionState& region, const SubmapKey* submap, const std::string& why);
  void publish_quarantine();  // the status's copy of what is quarantined
  // The tile watch: remembers what this server wrote; takes the samples on the tile topics (status thread)
  // and queues the regions with a foreign one; republishes them (training thread).
  void note_written(const msg::TileUpdate& update);
  void watch_tiles();
  void reassert_regions();
  void write_tile(transport::Writer<msg::TileUpdate>& topic, const msg::TileUpdate& update);
  void publish_model(uint64_t version, const std::vector<uint8_t>& payload);
  // Makes `shared` (encoded: `payload`) the model the tiles train against as `version`: stored with every
  // region dirty (one transaction), trainers rebuilt; published too unless this shard follows the model
  // authority.
  void adopt_model(uint64_t version, const std::vector<uint8_t>& payload, const SharedModel& shared,
                   const std::string& source);
  // A shard that is not the model authority (docs/scaling.md): takes the authority's newer model versions
  // from the model topic, refusing with a log line one that does not decode or does not fit model.*.
  void follow_model();
  // One tile update of `region`: replay its new submaps, train, bake, store, publish. A refinement
  // update that yields to a dirty region before its steps are done publishes nothing: the steps it ran
  // stay in the trainer and go out with the region's next tile.
  void update_region(const RegionState& state, int iterations, bool refinement);
  RegionTrainer& trainer_for(const RegionKey& region);
  // A submap's samples split by the regions it touches (the prefetch worker's job, or the training
  // thread's when the worker did not have it).
  RegionSamples sample_regions(const SubmapKey& key, const Submap& submap) const;
  void publish_status(double iterations_per_s);
  // The regions that still have idle refinement to run, with the steps left, in the store's order;
  // also recorded for the status (training thread).
  std::vector<std::pair<RegionState, uint64_t>> refinement_left();
  void status_loop(const std::atomic<bool>& stop);
  void log_latency(const RegionKey& region, uint64_t tile_version);

  ServerConfig config_;
  ShardMap shards_;         // shards.ids (unsharded: every region is this server's)
  std::string authority_;   // the shard that publishes the shared model (this server when unsharded)
  bool follows_model_ = false;  // sharded and not the authority: the model comes from the model topic
  // Which shard serves which region now (shards.replicas > 1: liveliness from the status topic).
  std::shared_ptr<ShardPeers> peers_;
  Store store_;
  RegionGrid grid_;
  Ingest ingest_;
  RegionTrainingConfig training_;
  std::unique_ptr<transport::Participant> participant_;
  transport::SubmapReceiver receiver_;  // answers every copy through ingest_
  transport::Writer<msg::TileUpdate> tiles_;
  transport::Writer<msg::TileUpdate> deltas_;
  transport::Writer<msg::GlobalModel> models_;
  transport::Writer<msg::ServerStatus> status_;
  // ROS 2 clouds and transforms (ros.cloud_topic), read by the ingest thread.
  struct Ros {
    RosIngest ingest;
    transport::Reader<ros2::PointCloud2> clouds;
    transport::Reader<ros2::TFMessage> tf_static;
    std::optional<transport::Reader<ros2::TFMessage>> tf;    // ros.pose_source tf
    std::optional<transport::Reader<ros2::Odometry>> odom;   // ros.pose_source odometry
  };
  std::unique_ptr<Ros> ros_;
  void poll_ros();
  std::optional<transport::Reader<msg::GlobalModel>> model_feed_;  // follows_model_: the authority's model
  // shards.replicas > 1 (docs/scaling.md, "A standby per region"): the other shards' statuses (their
  // liveliness), and the hand-off of submaps taken while a holder was down: written on the submap topic
  // under their robot ids, answered by the returning holder on the ack topic (status thread).
  struct Replication {
    transport::Reader<msg::ServerStatus> statuses;
    transport::Writer<Submap> handoff;
    transport::Reader<msg::SubmapAck> answers;
    std::map<std::pair<std::string, SubmapKey>, std::chrono::steady_clock::time_point> sent;  // last copy
    std::chrono::steady_clock::time_point last_round{};
    std::set<std::string> pending;  // the shards with hand-offs at the last round (answers are matched here)
  };
  std::unique_ptr<Replication> replication_;
  void hand_off();         // status thread: one round of hand-offs, and the answers to them
  void republish_served();  // training thread: once caught up, the stored tiles of the regions it serves
  bool republished_ = false;  // training thread: republish_served ran since this shard was last caught up
  // The highest tile version seen on the tile topics per held region (guarded by watch_mutex_): a shard
  // that takes a region over publishes above it.
  std::map<RegionKey, uint64_t> topic_version_;
  uint64_t next_version(const RegionState& state);
  bool region_dirty(const RegionKey& key) const;
  size_t served_dirty() const;  // dirty regions this shard serves now (the status line's count)
  uint64_t refused_model_version_ = 0;  // the last authority model version refused (logged once)
  transport::Reader<msg::TileUpdate> watch_tiles_;
  transport::Reader<msg::TileUpdate> watch_deltas_;
  struct Written {
    uint64_t version;
    uint32_t crc;  // CRC-32C of the payload
  };
  std::mutex watch_mutex_;
  std::map<RegionKey, std::deque<Written>> written_;  // guarded by watch_mutex_; the regions it published
  std::map<RegionKey, uint64_t> reassert_;            // guarded by watch_mutex_: region -> foreign version
  std::map<RegionKey, std::chrono::steady_clock::time_point> reasserted_;  // training thread; bounded below
  uint64_t foreign_tiles_ = 0;                                             // guarded by watch_mutex_

  std::optional<SharedModel> shared_;
  std::atomic<uint64_t> model_version_{0};
  struct Region {
    std::unique_ptr<RegionTrainer> trainer;
    std::set<SubmapKey> replayed;
    std::vector<std::pair<SubmapKey, double>> unpublished;  // fed since the last tile, with their stamps
    // The last published version as clients hold it: the base of the next delta.
    std::shared_ptr<const BakedMap> published;
    uint64_t published_version = 0, published_model = 0;
    int chain = 0;  // deltas since the region's last snapshot
    uint64_t catch_up_to = 0;  // a rebuilt trainer trains up to the steps the evicted one had run
  };
  // Trainers and memory (docs/operations.md): the regions held in memory (server.max_trainers), the
  // least recently used evicted; a region is rebuilt from its stored replay and unabsorbed submaps.
  void evicted(const RegionKey& key, Region& region);
  // Saves the region's replay to the store, absorbing the submaps fed to it (they may then be pruned).
  void save_replay(const RegionKey& key, Region& region, const char* why);
  // After a region's tile: its replay is saved once store.absorb_submaps were fed, or when over the quota.
  void retain(const RegionKey& key, Region& region);
  // Publishes `baked` as `version` of the region: a delta against the last published version when there
  // is one and it is clearly smaller, else a snapshot (and a snapshot at least every kDeltaDepth versions,
  // so the delta stream's history always reaches back to the latest snapshot). Returns the snapshot
  // envelope (stored, with `generation`, before anything is written) and the bytes written.
  // A `draft` (is_draft) has its continuous rows coarsened first (coarsen_rows with update.draft_mantissa_bits
  // and update.draft_tolerance).
  std::pair<TileRecord, size_t> publish_tile(const RegionKey& key, uint64_t version, uint64_t generation,
                                             BakedMap baked, bool draft);
  // Runs on this thread whatever the feeder still holds for `region` (waiting for what it runs now), so that
  // the training thread may touch the region's trainer.
  void claim(const RegionKey& region);
  // Whether an update of `steps` steps on `trainer` is a draft (ServerConfig::draft_freeze_codes).
  bool is_draft(const RegionTrainer& trainer, bool refinement, int steps) const;
  LruCache<RegionKey, Region> regions_;
  // The other regions' shares of an update's submaps, fed on two threads while the update's region
  // trains (update_region). Declared after regions_: it ends, finishing what it runs, before they go.
  RegionFeeder feeder_;
  std::map<RegionKey, uint64_t> replay_steps_;  // steps of each region's trainer when last saved or evicted
  // Submaps fed to an evicted trainer that no tile has published yet (their latency is logged later).
  std::map<RegionKey, std::vector<std::pair<SubmapKey, double>>> evicted_unpublished_;
  std::atomic<uint64_t> trainers_resident_{0}, trainers_evicted_{0}, trainers_rebuilt_{0};
  // Failures in a row (training thread). A region's entry ends with its next successful update; a region
  // at update.max_failures is quarantined until a submap reaches it (its generation grows), a submap for
  // the server's run. Failures while sampling one submap count against the submap, not its region.
  struct Failures {
    uint32_t count = 0;
    std::string reason;
    uint64_t generation = 0;                    // the region's generation when quarantined
    std::chrono::steady_clock::time_point retry;  // back-off: not picked again before this
    bool quarantined = false;
  };
  std::map<RegionKey, Failures> region_failures_;
  std::map<SubmapKey, std::pair<RegionKey, Failures>> submap_failures_;
  std::vector<msg::Quarantined> quarantine_;  // guarded by counters_mutex_: what the status reports
  // The joint bootstrap's search for usable submaps (training thread).
  struct BootstrapPick {
    int64_t cursor = 0;  // the store's arrival number of the last submap examined
    std::vector<SubmapKey> usable;
    SampleSet samples;
    size_t unusable = 0;
    double first_usable = 0.0;  // unix seconds
  } bootstrap_;
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> latency_log_{nullptr, &std::fclose};
  mutable std::mutex counters_mutex_;
  ServerCounters counters_;
  std::vector<msg::RegionWork> refinement_left_;  // guarded by counters_mutex_: regions still to refine
  std::atomic<uint64_t> steps_run_{0};            // every optimisation step, counted as it runs
  const std::atomic<bool>* stopping_ = nullptr;   // run()'s stop flag: a refinement chunk yields to it
  bool store_full_logged_ = false;                // training thread: paused on a full store, said once
  // Last member: its worker (which reads training_) stops first.
  std::unique_ptr<SamplePrefetch> prefetch_;
  std::vector<double> recent_latencies_;  // submap stamp to first tile, the last kLatencyWindow (guarded
  size_t latency_next_ = 0;               // by counters_mutex_), for the status log's p50 / p95
};

// The participant the configuration asks for, in the loopback profiles of `dds.profile_dir`.
std::unique_ptr<transport::Participant> make_participant(const ServerConfig& config);

}  // namespace dnmap::server
