#include "dnmap/server/store.hpp"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <random>
#include <thread>

namespace dnmap::server {
namespace {

std::filesystem::path fresh_dir(const std::string& name) {
  auto dir =
      std::filesystem::temp_directory_path() / ("dnmap_store_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

Submap make_submap(const std::string& robot, uint64_t seq, size_t n = 100) {
  Submap s;
  s.robot_id = robot;
  s.sequence = seq;
  s.stamp = 0.1 * static_cast<double>(seq);
  s.frame_id = "velodyne";
  s.position = Vec3d(1.0 * static_cast<double>(seq), 2.0, 0.5);
  s.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Vec3d::UnitZ()));
  std::mt19937 rng(static_cast<unsigned>(seq));
  std::uniform_real_distribution<float> u(-20.f, 20.f);
  for (size_t i = 0; i < n; ++i) s.points.emplace_back(u(rng), u(rng), u(rng));
  s.intensity.assign(n, 0.25f);
  return s;
}

TEST(Store, SubmapRoundTripAndDuplicates) {
  const auto dir = fresh_dir("rt");
  Store store(dir / "map.db");
  const Submap a = make_submap("robot_a", 7);
  EXPECT_EQ(store.put_submap(a, {{0, 0}, {1, 0}}), Store::PutResult::kInserted);
  EXPECT_EQ(store.put_submap(a, {{0, 0}, {1, 0}}), Store::PutResult::kDuplicate);
  EXPECT_EQ(store.submap_count(), 1u);
  auto got = store.get_submap("robot_a", 7);
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->points, a.points);
  EXPECT_EQ(got->intensity, a.intensity);
  EXPECT_EQ(got->position, a.position);
  EXPECT_EQ(got->orientation.coeffs(), a.orientation.coeffs());
  EXPECT_EQ(got->stamp, a.stamp);
  EXPECT_EQ(got->frame_id, a.frame_id);
  EXPECT_FALSE(store.get_submap("robot_a", 8).has_value());
  EXPECT_EQ(store.submaps_in_region({1, 0}).size(), 1u);
  EXPECT_TRUE(store.submaps_in_region({5, 5}).empty());
  EXPECT_EQ(store.regions_of("robot_a", 7), (std::vector<RegionKey>{{0, 0}, {1, 0}}));
  EXPECT_TRUE(store.regions_of("robot_a", 8).empty());
  // The duplicate did not bump the regions a second time.
  for (const auto& r : store.regions()) EXPECT_EQ(r.generation, 1u);
  std::filesystem::remove_all(dir);
}

TEST(Store, DirtyRegionsFollowGenerations) {
  const auto dir = fresh_dir("dirty");
  Store store(dir / "map.db");
  store.put_submap(make_submap("r", 1), {{0, 0}});
  store.put_submap(make_submap("r", 2), {{0, 0}, {0, 1}});
  auto dirty = store.dirty_regions();
  ASSERT_EQ(dirty.size(), 2u);
  const auto g00 = std::find_if(dirty.begin(), dirty.end(), [](auto& r) {
    return r.region == RegionKey{0, 0};
  });
  ASSERT_NE(g00, dirty.end());
  EXPECT_EQ(g00->generation, 2u);
  EXPECT_EQ(dirty.front().region, (RegionKey{0, 0}));  // dirty since the first submap: most stale first

  // A tile trained on generation 1 leaves region (0,0) dirty: a later submap is not in it yet.
  store.put_tile({{0, 0}, 1, 1, {1, 2, 3}}, 1);
  dirty = store.dirty_regions();
  EXPECT_EQ(dirty.size(), 2u);
  store.put_tile({{0, 0}, 2, 1, {4, 5, 6}}, 2);
  dirty = store.dirty_regions();
  ASSERT_EQ(dirty.size(), 1u);
  EXPECT_EQ(dirty[0].region, (RegionKey{0, 1}));
  auto t = store.tile({0, 0});
  ASSERT_TRUE(t.has_value());
  EXPECT_EQ(t->tile_version, 2u);
  EXPECT_EQ(t->payload, (std::vector<uint8_t>{4, 5, 6}));
  std::filesystem::remove_all(dir);
}

TEST(Store, ModelsAndReopen) {
  const auto dir = fresh_dir("reopen");
  {
    Store store(dir / "map.db");
    EXPECT_FALSE(store.latest_model().has_value());
    store.put_model(1, {9, 9});
    store.put_model(2, {8});
    store.put_submap(make_submap("r", 3), {{2, 2}});
  }
  Store store(dir / "map.db");
  auto m = store.latest_model();
  ASSERT_TRUE(m.has_value());
  EXPECT_EQ(m->first, 2u);
  EXPECT_EQ(m->second, std::vector<uint8_t>{8});
  EXPECT_TRUE(store.has_submap("r", 3));
  EXPECT_EQ(store.robot_counts().size(), 1u);
  std::filesystem::remove_all(dir);
}

TEST(Store, RejectsAFileThatIsNotADatabase) {
  const auto dir = fresh_dir("garbage");
  {
    std::FILE* f = std::fopen((dir / "map.db").c_str(), "wb");
    const char junk[] = "this is not an sqlite database, just some bytes that fill the header........";
    std::fwrite(junk, 1, sizeof(junk), f);
    std::fclose(f);
  }
  EXPECT_THROW(Store(dir / "map.db"), Error);
  std::filesystem::remove_all(dir);
}

// A store whose pages were damaged (a disk error, a copy cut short) is refused at open, naming the file and
// the recovery, instead of serving from it.
TEST(Store, RefusesACorruptStoreNamingTheFileAndTheRecovery) {
  const auto dir = fresh_dir("corrupt");
  const auto db = dir / "map.db";
  {
    Store store(db);
    for (uint64_t seq = 0; seq < 300; ++seq) store.put_submap(make_submap("r", seq, 100), {{0, 0}});
  }  // closing checkpoints the log into the database file
  ASSERT_FALSE(std::filesystem::exists(dir / "map.db-wal"));
  const auto size = std::filesystem::file_size(db);
  ASSERT_GT(size, 60u * 4096);
  {
    std::FILE* f = std::fopen(db.c_str(), "r+b");
    ASSERT_NE(f, nullptr);
    const std::vector<unsigned char> junk(4096, 0x5a);
    for (size_t page = 10; page * 4096 + 4096 <= size; page += 9) {  // pages of the submaps' tables
      std::fseek(f, static_cast<long>(page * 4096), SEEK_SET);
      std::fwrite(junk.data(), 1, junk.size(), f);
    }
    std::fclose(f);
  }
  try {
    Store store(db);
    FAIL() << "a corrupt store was opened";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(db.string()), std::string::npos) << what;
    EXPECT_NE(what.find("corrupt"), std::string::npos) << what;
    EXPECT_NE(what.find("docs/operations.md"), std::string::npos) << what;
  }
  std::filesystem::remove_all(dir);
}

// A model swap dirties every region with it; a store where a server stored the new model and crashed
// before dirtying the regions (two commits, as servers before this one did) is repaired at open.
TEST(Store, AModelSwapDirtiesEveryRegionAndAHalfDoneOneIsRepairedAtOpen) {
  const auto dir = fresh_dir("swap");
  const auto train_all = [](Store& store, uint64_t model) {
    for (const auto& r : store.dirty_regions())
      store.put_tile({r.region, r.tile_version + 1, model, {1, 2, 3}}, r.generation);
    EXPECT_TRUE(store.dirty_regions().empty());
  };
  {
    Store store(dir / "a.db");
    store.put_submap(make_submap("r", 1), {{0, 0}, {1, 0}});
    store.put_submap(make_submap("r", 2), {{1, 0}, {2, 2}});
    store.install_model(1, {1});
    train_all(store, 1);
    store.install_model(2, {2});
    EXPECT_EQ(store.latest_model()->first, 2u);
    EXPECT_EQ(store.dirty_regions().size(), 3u);
    train_all(store, 2);
  }
  {
    Store store(dir / "b.db");
    store.put_submap(make_submap("r", 1), {{0, 0}, {1, 0}});
    store.put_model(1, {1});
    train_all(store, 1);
    store.put_model(2, {2});  // and the power went before mark_all_dirty()
    EXPECT_TRUE(store.dirty_regions().empty());
  }
  Store store(dir / "b.db");
  EXPECT_EQ(store.dirty_regions().size(), 2u) << "tiles of model v1 under model v2 were left clean";
  train_all(store, 2);
  std::filesystem::remove_all(dir);
}

TEST(Store, RobotCountsHoldTheLastSequenceAndItsPose) {
  const auto dir = fresh_dir("robots");
  Store store(dir / "map.db");
  for (uint64_t seq : {5u, 2u, 9u, 7u}) store.put_submap(make_submap("a", seq, 10 + seq), {{0, 0}});
  store.put_submap(make_submap("b", 3, 4), {{0, 0}});
  const auto counts = store.robot_counts();
  ASSERT_EQ(counts.size(), 2u);
  EXPECT_EQ(counts[0].robot_id, "b");  // the most recent arrival first
  const auto& a = counts[1];
  EXPECT_EQ(a.robot_id, "a");
  EXPECT_EQ(a.accepted, 4u);
  EXPECT_EQ(a.max_sequence, 9u);
  EXPECT_EQ(a.points, 15u + 12u + 19u + 17u);
  const Submap nine = make_submap("a", 9, 19);
  EXPECT_EQ(a.last_position, nine.position);
  EXPECT_EQ(a.last_orientation.coeffs(), nine.orientation.coeffs());
  EXPECT_EQ(store.robot_counts(1).size(), 1u);
  std::filesystem::remove_all(dir);
}

// The server writes submaps (ingest thread), tiles (training thread) and reads status concurrently.
TEST(Store, ConcurrentWritersDoNotInterleaveTransactions) {
  const auto dir = fresh_dir("threads");
  Store store(dir / "map.db");
  std::atomic<bool> failed{false};
  std::thread ingest([&] {
    try {
      for (uint64_t s = 0; s < 60; ++s)
        store.put_submap(make_submap("r", s, 50), {{static_cast<int32_t>(s % 4), 0}});
    } catch (const std::exception&) {
      failed = true;
    }
  });
  std::thread train([&] {
    try {
      for (uint64_t v = 1; v <= 60; ++v) {
        store.put_tile({{static_cast<int32_t>(v % 4), 0}, v, 1, std::vector<uint8_t>(100, 7)}, v / 2);
        store.dirty_regions();
      }
    } catch (const std::exception&) {
      failed = true;
    }
  });
  ingest.join();
  train.join();
  EXPECT_FALSE(failed);
  EXPECT_EQ(store.submap_count(), 60u);
  EXPECT_EQ(store.tiles().size(), 4u);
  std::filesystem::remove_all(dir);
}

// The durability contract: whatever put_submap() returned for before a kill -9 is there after a reopen.
TEST(Store, KillNineLosesNothingAcknowledged) {
  const auto dir = fresh_dir("kill");
  for (int round = 0; round < 3; ++round) {
    int fds[2];
    ASSERT_EQ(::pipe(fds), 0);
    const pid_t child = ::fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      ::close(fds[0]);
      Store store(dir / "map.db");
      for (uint64_t seq = 0;; ++seq) {
        const auto robot = "robot_" + std::to_string(round);
        store.put_submap(make_submap(robot, seq, 2000), {{static_cast<int32_t>(seq % 3), 0}});
        if (::write(fds[1], &seq, sizeof(seq)) != sizeof(seq)) ::_exit(3);  // the "acknowledgement"
      }
    }
    ::close(fds[1]);
    uint64_t acked = 0, seq = 0;
    bool any = false;
    const auto deadline = 20 + 15 * round;  // acknowledgements to wait for before the kill
    while (::read(fds[0], &seq, sizeof(seq)) == sizeof(seq)) {
      acked = seq;
      any = true;
      if (seq >= static_cast<uint64_t>(deadline)) break;
    }
    ::kill(child, SIGKILL);
    int status = 0;
    ::waitpid(child, &status, 0);
    ::close(fds[0]);
    ASSERT_TRUE(any);
    Store store(dir / "map.db");
    for (uint64_t s = 0; s <= acked; ++s)
      ASSERT_TRUE(store.has_submap("robot_" + std::to_string(round), s)) << "round " << round << " seq " << s;
  }
  std::filesystem::remove_all(dir);
}

// The pick of the training thread: of the regions about as stale as the most stale ready one, the one with
// the most new submaps; the window bounds how long the most stale one waits.
TEST(MostUrgent, MostNewSubmapsAmongTheEquallyStale) {
  auto region = [](int x, uint64_t fresh, double since) {
    RegionState r;
    r.region = {x, 0};
    r.trained_generation = 10;
    r.generation = 10 + fresh;
    r.dirty_since = since;
    return r;
  };
  const auto all = [](const RegionState&) { return true; };
  // Most stale first, as Store::dirty_regions gives them.
  const std::vector<RegionState> dirty = {region(1, 1, 100.00), region(2, 4, 100.05), region(3, 2, 100.20),
                                          region(4, 9, 100.40)};
  EXPECT_EQ(most_urgent(dirty, 0.25, all)->region.x, 2);  // 4 new submaps, within the window
  EXPECT_EQ(most_urgent(dirty, 0.0, all)->region.x, 1);   // no window: the most stale
  EXPECT_EQ(most_urgent(dirty, 1.0, all)->region.x, 4);
  // Not ready (quarantined, backing off): left out, and the window starts at the first ready one.
  const auto not_1_or_2 = [](const RegionState& r) { return r.region.x > 2; };
  EXPECT_EQ(most_urgent(dirty, 0.25, not_1_or_2)->region.x, 4);
  const auto not_2 = [](const RegionState& r) { return r.region.x != 2; };
  EXPECT_EQ(most_urgent(dirty, 0.25, not_2)->region.x, 3);
  // A tie goes to the more stale.
  const std::vector<RegionState> tie = {region(5, 3, 100.0), region(6, 3, 100.1)};
  EXPECT_EQ(most_urgent(tie, 0.25, all)->region.x, 5);
  EXPECT_EQ(most_urgent(tie, 0.25, [](const RegionState&) { return false; }), nullptr);
  EXPECT_EQ(most_urgent({}, 0.25, all), nullptr);
}

}  // namespace
}  // namespace dnmap::server
