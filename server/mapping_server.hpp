#pragma once
// dnmap-server's core: ingest submaps from DDS, keep them durable, train one tile per region against one
// frozen shared model (decoder + component sets), publish tiles and the model. Thin over the store,
// the engine and the transport; the daemon (main.cpp) only parses the configuration and runs it.
#include <atomic>
#include <mutex>
#include <cstdio>
#include <map>
#include <memory>
#include <optional>
#include <set>

#include "dnmap/transport/submap_link.hpp"
#include "dnmap/transport/transport.hpp"
#include "ingest.hpp"
#include "region_trainer.hpp"
#include "sample_prefetch.hpp"
#include "server_config.hpp"
#include "store.hpp"
#include "ros_ingest.hpp"

namespace dnmap::server {

struct ServerCounters {
  uint64_t tiles_published = 0, tile_bytes_published = 0, models_published = 0;
  uint64_t snapshots_published = 0, deltas_published = 0, delta_bytes_published = 0;
  uint64_t training_iterations = 0;
};

// At most this many regions in ServerStatus::work (the most stale first; non-empty means not idle).
inline constexpr size_t kMaxStatusWork = 1000;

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
  void publish_model(uint64_t version, const std::vector<uint8_t>& payload);
  // One tile update of `region`: replay its new submaps, train, bake, store, publish.
  void update_region(const RegionState& state, int iterations);
  RegionTrainer& trainer_for(const RegionKey& region);
  void publish_status(double iterations_per_s);
  // The regions that still have idle refinement to run, with the steps left, in the store's order;
  // also recorded for the status (training thread).
  std::vector<std::pair<RegionState, uint64_t>> refinement_left();
  void status_loop(const std::atomic<bool>& stop);
  void log_latency(const RegionKey& region, uint64_t tile_version);

  ServerConfig config_;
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
    transport::Reader<ros2::TFMessage> tf, tf_static;
  };
  std::unique_ptr<Ros> ros_;
  void poll_ros();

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
  };
  // Publishes `baked` as `version` of the region: a delta against the last published version when there
  // is one and it is clearly smaller, else a snapshot (and a snapshot at least every kDeltaDepth versions,
  // so the delta stream's history always reaches back to the latest snapshot). Returns the snapshot
  // envelope (stored, with `generation`, before anything is written) and the bytes written.
  std::pair<TileRecord, size_t> publish_tile(const RegionKey& key, uint64_t version, uint64_t generation,
                                             BakedMap baked);
  std::map<RegionKey, Region> regions_;
  std::atomic<double> first_submap_time_{0.0};
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> latency_log_{nullptr, &std::fclose};
  mutable std::mutex counters_mutex_;
  ServerCounters counters_;
  std::vector<msg::RegionWork> refinement_left_;  // guarded by counters_mutex_: regions still to refine
  std::atomic<uint64_t> steps_run_{0};            // every optimisation step, counted as it runs
  // Last member: its worker (which reads training_) stops first.
  std::unique_ptr<SamplePrefetch> prefetch_;
  std::vector<double> recent_latencies_;  // submap stamp to first tile, the last kLatencyWindow (guarded
  size_t latency_next_ = 0;               // by counters_mutex_), for the status log's p50 / p95
};

// The participant the configuration asks for, in the loopback profiles of `dds.profile_dir`.
std::unique_ptr<transport::Participant> make_participant(const ServerConfig& config);

}  // namespace dnmap::server
