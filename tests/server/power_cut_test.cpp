// Power loss, not only kill -9: the store runs on a VFS that keeps what each file held at its last fsync
// (power_cut_vfs.hpp); the power goes at a random write or sync of a workload of submaps (through the
// server's ingest, which acknowledges only after the commit), re-sends, tiles and model swaps. What a disk
// could hold afterwards (everything unsynced lost, or torn: a random part of it written) is opened again,
// and the contract is the oracle: the store passes its integrity check, every submap acknowledged before
// the cut is there bit for bit, nothing else is, every region's generation counts its submaps, every
// region whose tile names an older model than the latest is dirty, and the robots' sequence state is back.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <map>
#include <random>
#include <set>

#include "dnmap/server/ingest.hpp"
#include "dnmap/server/store.hpp"
#include "power_cut_vfs.hpp"

namespace dnmap::server {
namespace {

namespace fs = std::filesystem;
using test::PowerCutVfs;

Submap random_submap(const std::string& robot, uint64_t seq, size_t n, std::mt19937& rng) {
  std::uniform_real_distribution<float> u(-12.f, 12.f);
  std::uniform_real_distribution<double> where(-60.0, 60.0);
  Submap s;
  s.robot_id = robot;
  s.sequence = seq;
  s.stamp = 1000.0 + static_cast<double>(seq) * 0.1;
  s.frame_id = "lidar";
  s.position = Vec3d(where(rng), where(rng), 1.5);
  s.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(where(rng) * 0.05, Vec3d::UnitZ()));
  for (size_t i = 0; i < n; ++i) s.points.emplace_back(u(rng), u(rng), 0.2f * u(rng));
  for (size_t i = 0; i < n; ++i) s.intensity.push_back(static_cast<float>(rng() % 256) / 255.0f);
  return s;
}

bool same_bits(const Submap& a, const Submap& b) {
  return a.robot_id == b.robot_id && a.sequence == b.sequence && a.stamp == b.stamp && a.frame_id == b.frame_id &&
         a.position == b.position && a.orientation.coeffs() == b.orientation.coeffs() && a.points == b.points &&
         a.intensity == b.intensity;
}

// What the workload was told succeeded before the cut.
struct Acknowledged {
  std::map<SubmapKey, Submap> sent;           // every submap offered (acknowledged or not)
  std::set<SubmapKey> acked;                  // answered accepted or duplicate
  std::map<RegionKey, uint64_t> tile_version;  // put_tile returned
  uint64_t model_version = 0;                  // install_model returned
};

const RegionGrid kGrid(40.0, 2.0);

// Submaps of three robots (a few large ones, so the log passes SQLite's checkpoint size), re-sends, tiles
// of dirty regions and model swaps, until `steps` are done or the power is gone.
// `swaps` (when given) receives the operation count before each model swap.
void workload(Store& store, const PowerCutVfs& vfs, uint32_t seed, int steps, Acknowledged& out,
              std::vector<uint64_t>* swaps = nullptr) {
  std::mt19937 rng(seed);
  Ingest ingest(store, kGrid, SubmapLimits{}, IngestQuota{1e9, 1e12, 1.0, 16});
  std::map<std::string, uint64_t> next_seq;
  uint64_t model = 0;
  try {
    for (int step = 0; step < steps && !vfs.cut(); ++step) {
      const int what = static_cast<int>(rng() % 20);
      if (what < 13 || out.sent.empty()) {
        const std::string robot = "robot_" + std::to_string(rng() % 3);
        const size_t n = rng() % 5 == 0 ? 40000 : 50 + rng() % 400;
        Submap s = random_submap(robot, next_seq[robot]++, n, rng);
        const SubmapKey key{robot, s.sequence};
        out.sent.emplace(key, s);
        const auto ack = ingest.handle(s);
        if (ack && ack->status == msg::AckStatus::accepted) out.acked.insert(key);
        if (ack) {
          EXPECT_NE(ack->status, msg::AckStatus::rejected) << ack->reason;
        }
      } else if (what < 16) {  // a re-send of something sent earlier
        auto it = std::next(out.sent.begin(), static_cast<long>(rng() % out.sent.size()));
        const auto ack = ingest.handle(it->second);
        if (ack && (ack->status == msg::AckStatus::accepted || ack->status == msg::AckStatus::duplicate))
          out.acked.insert(it->first);
      } else if (what < 19) {  // a trainer stores the tile of the stalest dirty region
        if (model == 0) continue;
        const auto dirty = store.dirty_regions();
        if (dirty.empty()) continue;
        const RegionState& r = dirty.front();
        std::vector<uint8_t> payload(200 + rng() % 3000);
        for (auto& b : payload) b = static_cast<uint8_t>(rng());
        store.put_tile({r.region, r.tile_version + 1, model, payload}, r.generation);
        out.tile_version[r.region] = r.tile_version + 1;
      } else {  // a new shared model
        std::vector<uint8_t> payload(1000 + rng() % 5000);
        for (auto& b : payload) b = static_cast<uint8_t>(rng());
        if (swaps) swaps->push_back(vfs.operations());
        store.install_model(model + 1, payload);
        out.model_version = ++model;
      }
    }
  } catch (const Error&) {
    ASSERT_TRUE(vfs.cut()) << "the store failed with the power on";
  }
}

void check_after_cut(const fs::path& db, const Acknowledged& a, const std::string& round) {
  SCOPED_TRACE(round);
  std::unique_ptr<Store> opened;
  ASSERT_NO_THROW(opened = std::make_unique<Store>(db, StoreOptions{60.0}));
  Store& store = *opened;
  // Every acknowledged submap is there, bit for bit; nothing is there that was not sent.
  for (const auto& key : a.acked) {
    const auto got = store.get_submap(key.robot_id, key.sequence);
    ASSERT_TRUE(got) << key.robot_id << "#" << key.sequence << " was acknowledged and is lost";
    EXPECT_TRUE(same_bits(*got, a.sent.at(key))) << key.robot_id << "#" << key.sequence;
  }
  std::map<std::string, uint64_t> max_seq;
  for (int64_t after = 0;;) {
    const auto page = store.submaps_after(after, 100);
    if (page.empty()) break;
    for (const auto& [arrival, key] : page) {
      after = arrival;
      const auto it = a.sent.find(key);
      ASSERT_NE(it, a.sent.end()) << key.robot_id << "#" << key.sequence << " was never sent";
      const auto got = store.get_submap(key.robot_id, key.sequence);
      ASSERT_TRUE(got);
      EXPECT_TRUE(same_bits(*got, it->second)) << key.robot_id << "#" << key.sequence;
      max_seq[key.robot_id] = std::max(max_seq[key.robot_id], key.sequence);
    }
  }
  // A submap and its regions' generations are one transaction.
  for (const auto& r : store.regions()) EXPECT_EQ(r.generation, store.submaps_in_region(r.region).size());
  // A model swap and the dirtying of every region are one transaction; acknowledged tiles are there.
  const auto model = store.latest_model();
  EXPECT_GE(model ? model->first : 0, a.model_version);
  for (const auto& [region, version] : a.tile_version) {
    const auto t = store.tile(region);
    ASSERT_TRUE(t) << "tile " << region.x << "," << region.y;
    EXPECT_GE(t->tile_version, version);
  }
  for (const auto& r : store.regions()) {
    const auto t = store.tile(r.region);
    if (t && model && t->model_version < model->first) {
      EXPECT_TRUE(r.dirty()) << "region " << r.region.x << "," << r.region.y << " keeps a tile of model v"
                             << t->model_version << " below v" << model->first << " and is not dirty";
    }
  }
  // The robots' sequence state comes back: every acknowledged submap is a duplicate, last_seq is the
  // highest stored sequence number.
  Ingest ingest(store, kGrid, SubmapLimits{}, IngestQuota{1e9, 1e12, 1.0, 16});
  const auto tallies = ingest.tallies();
  for (const auto& [robot, seq] : max_seq) {
    ASSERT_TRUE(tallies.count(robot)) << robot;
    EXPECT_EQ(tallies.at(robot).last_seq, seq) << robot;
  }
  for (const auto& key : a.acked) {
    const auto ack = ingest.handle(a.sent.at(key));
    ASSERT_TRUE(ack);
    EXPECT_EQ(ack->status, msg::AckStatus::duplicate) << key.robot_id << "#" << key.sequence;
  }
}

TEST(PowerCut, EveryAcknowledgedSubmapSurvivesAndTheStoreStaysConsistent) {
  const fs::path dir = fs::temp_directory_path() / ("dnmap_power_cut_" + std::to_string(::getpid()));
  constexpr int kSteps = 90;
  constexpr uint32_t kSeed = 20261216;
  // A run without a cut counts the workload's writes and syncs, and checks that it reaches a checkpoint
  // (the log is copied into the database file: the cut must be able to fall inside one).
  uint64_t total_ops = 0;
  std::vector<uint64_t> swaps;  // operation counts (from the open) where a model swap begins
  {
    fs::remove_all(dir);
    PowerCutVfs vfs;
    Acknowledged a;
    {
      Store store(dir / "live" / "map.db");
      const uint64_t at_open = vfs.operations();
      workload(store, vfs, kSeed, kSteps, a, &swaps);
      total_ops = vfs.operations() - at_open;
      for (auto& op : swaps) op -= at_open;
      ASSERT_GT(a.acked.size(), 30u);
      ASSERT_GT(a.model_version, 1u);
      ASSERT_FALSE(a.tile_version.empty());
      ASSERT_GT(vfs.syncs(), 60u);
      // The database file grows only when a checkpoint copies the log (4 MB by default) into it.
      EXPECT_GT(fs::file_size(dir / "live" / "map.db"), 3u << 20) << "no checkpoint: the workload is too small";
    }
  }
  std::mt19937 rng(kSeed);
  const int kRounds = 40;
  size_t acked_total = 0;
  for (int round = 0; round < kRounds; ++round) {
    fs::remove_all(dir);
    // Half the cuts anywhere, half within the first writes of a model swap (where a transaction split in
    // two would show); each kind with both losses.
    const auto loss = round % 4 < 2 ? PowerCutVfs::Loss::kTorn : PowerCutVfs::Loss::kEverythingUnsynced;
    const uint64_t cut = round % 2 ? swaps[rng() % swaps.size()] + 1 + rng() % 6
                                   : 1 + rng() % (total_ops - total_ops / 10);  // runs differ a little (clock)
    Acknowledged a;
    {
      PowerCutVfs vfs;
      {
        Store store(dir / "live" / "map.db");
        vfs.cut_after(cut);
        workload(store, vfs, kSeed, kSteps, a);
        ASSERT_TRUE(vfs.cut());
      }
      vfs.materialize(dir / "after", loss, rng);
    }
    acked_total += a.acked.size();
    check_after_cut(dir / "after" / "map.db", a,
                    "round " + std::to_string(round) + ": power cut at write/sync " + std::to_string(cut) + " of " +
                        std::to_string(total_ops) + (loss == PowerCutVfs::Loss::kTorn ? ", torn" : ", unsynced lost"));
    if (HasFatalFailure()) break;
  }
  EXPECT_GT(acked_total, static_cast<size_t>(kRounds) * 10) << "the cuts fell too early to test anything";
  fs::remove_all(dir);
}

}  // namespace
}  // namespace dnmap::server
