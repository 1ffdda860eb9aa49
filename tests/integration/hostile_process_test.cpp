// Forged and hostile input with security off, against a real dnmap-server process and a following client
// (docs/security.md, "Hostile input"): forged tiles (a bomb, a tile of version 2^64 - 1, an unversioned
// and a versioned removal) published by a participant of the test's own leave the client serving the
// server's map; a robot that floods is throttled while the others are answered in bounded time; six
// crafted submaps first in line do not stop the joint bootstrap; a region whose update keeps failing is
// quarantined and the other regions are still trained.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <atomic>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <set>

#include "../core/growing_map.hpp"
#include "dnmap/baked_map.hpp"
#include "dnmap/client/submap_publisher.hpp"
#include "dnmap/client/tile_follower.hpp"
#include "dnmap/server/ingest.hpp"
#include "dnmap/server/store.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"
#include "process_util.hpp"

namespace dnmap {
namespace {

using namespace itest;
using server::Store;
using Clock = std::chrono::steady_clock;
constexpr uint64_t kMax = std::numeric_limits<uint64_t>::max();

std::string log_of(const fs::path& dir) {
  std::ifstream in(dir / "server.log");
  return std::string(std::istreambuf_iterator<char>(in), {});
}

long peak_rss_kb() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stol(line.substr(6));
  return 0;
}

bool wait_for(const std::function<bool()>& done, std::chrono::seconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (Clock::now() < deadline) {
    if (done()) return true;
    std::this_thread::sleep_for(100ms);
  }
  return done();
}

void publish_all(transport::Participant& p, std::vector<int> robots = {0, 1, 2}) {
  std::vector<std::unique_ptr<client::SubmapPublisher>> pubs;
  for (int r : robots) {
    pubs.push_back(std::make_unique<client::SubmapPublisher>(p, "robot_" + std::to_string(r)));
    for (auto& s : robot_submaps(r)) pubs.back()->publish(s);
  }
  for (auto& pub : pubs) {
    ASSERT_TRUE(pub->wait_all_answered(120s));
    EXPECT_EQ(pub->stats().rejected, 0u);
  }
}

bool idle(Store& store) {
  return store.dirty_regions().empty() && !store.tiles().empty();
}

// The follower holds every stored tile at its stored version (the server's map, as the server stores it).
bool holds_stored_versions(const client::TileFollower& f, Store& store) {
  const auto snap = f.tiles().snapshot();
  for (const auto& t : store.tiles()) {
    const auto it = snap->find(t.region);
    if (it == snap->end() || it->second.tile_version != t.tile_version) return false;
  }
  return true;
}

// ... and each bit for bit the map the store's snapshot decodes to.
void expect_serving_stored_map(const client::TileFollower& f, Store& store) {
  const SharedModel shared = SharedModel::decode(store.latest_model()->second);
  const auto snap = f.tiles().snapshot();
  for (const auto& t : store.tiles()) {
    const auto it = snap->find(t.region);
    ASSERT_NE(it, snap->end()) << t.region.x << "," << t.region.y;
    const auto held = std::dynamic_pointer_cast<const BakedMap>(it->second.field);
    ASSERT_TRUE(held);
    EXPECT_EQ(encode_map(*held), encode_map(apply_map_delta(nullptr, decode_tile(t.payload).body, shared)))
        << "region " << t.region.x << "," << t.region.y;
  }
}

// A snapshot body (map delta, base 0) claiming 4 million leaves in 64 KiB, in an envelope for `u`'s region.
msg::TileUpdate bomb_like(const msg::TileUpdate& u, uint64_t version) {
  const DecodedTile real = decode_tile(u.payload);
  const std::vector<uint8_t> body = testing_support::bomb_snapshot_body(real.body);
  TileHeader h = real.header;
  h.tile_version = version;
  return {u.region_x, u.region_y, version, u.model_version, msg::TileOp::update, encode_tile(h, body)};
}

// Another region's stored snapshot as region (x, y), version `version`: a valid map, the wrong one.
msg::TileUpdate foreign_map(const server::TileRecord& other, int32_t x, int32_t y, uint64_t version) {
  const DecodedTile t = decode_tile(other.payload);
  TileHeader h = t.header;
  h.region_x = x;
  h.region_y = y;
  h.tile_version = version;
  return {x, y, version, other.model_version, msg::TileOp::update, encode_tile(h, t.body)};
}

TEST(HostileProcess, ForgedTilesLeaveTheClientOnTheServersMap) {
  const auto dir = fresh_dir("forged");
  const int domain = domain_for(11);
  ServerProcess server(dir / "map.db", "fastdds", domain);
  auto p = participant("cyclonedds", domain);
  client::TileFollower follower(*p, RegionGrid(40.0, 0.0));
  publish_all(*p);
  Store store(dir / "map.db");
  ASSERT_TRUE(wait_for([&] { return idle(store); }, 120s)) << "server log: " << dir / "server.log";
  ASSERT_TRUE(wait_for([&] { return holds_stored_versions(follower, store); }, 60s));
  const auto stored = store.tiles();
  ASSERT_GE(stored.size(), 2u);
  const server::TileRecord target = stored[0], other = stored[1];
  const RegionKey key = target.region;
  auto forger = participant("fastdds", domain);  // a participant of its own, as another process would be
  auto forged_tiles = forger->create_writer<msg::TileUpdate>(transport::kTileTopic, transport::map_qos());
  // Both readers of the tile topic, the server's watch and the follower: matched to the server's watch
  // alone, the forger's first tile could reach the follower only after the server had answered it with a
  // higher version, and be dropped there as stale instead of refused.
  ASSERT_TRUE(forged_tiles.wait_matched(2, 20s));
  auto received = [&] { return follower.stats().snapshots_received; };
  auto version_of = [&](const RegionKey& k) { return store.tile(k)->tile_version; };

  // 1. A bomb: refused, nothing allocated for it, the held map stays.
  const long rss_before = peak_rss_kb();
  uint64_t seen = received(), rejected = follower.stats().tiles_rejected;
  forged_tiles.write(bomb_like(
      msg::TileUpdate{key.x, key.y, target.tile_version, target.model_version, msg::TileOp::update, target.payload},
      target.tile_version + 1));
  ASSERT_TRUE(wait_for([&] { return received() > seen && follower.stats().tiles_rejected > rejected; }, 30s));
  EXPECT_NE(follower.stats().last_error.find("map delta"), std::string::npos) << follower.stats().last_error;
  EXPECT_LT(peak_rss_kb() - rss_before, 200 * 1024) << "peak RSS grew by " << peak_rss_kb() - rss_before << " kB";
  ASSERT_TRUE(wait_for([&] { return holds_stored_versions(follower, store); }, 30s));

  // 2. Version 2^64 - 1 with another region's map: the server's own map replaces it.
  uint64_t before = version_of(key);
  forged_tiles.write(foreign_map(other, key.x, key.y, kMax));
  ASSERT_TRUE(wait_for([&] { return version_of(key) > before && holds_stored_versions(follower, store); }, 30s))
      << "the client still holds v" << follower.tiles().snapshot()->at(key).tile_version << "; server log "
      << dir / "server.log";

  // 3. An unversioned removal: refused, the region stays held throughout.
  seen = received();
  rejected = follower.stats().tiles_rejected;
  forged_tiles.write(msg::TileUpdate{key.x, key.y, 0, 0, msg::TileOp::remove, {}});
  // The server answers the removal too: wait for the refusal, not for the first sample to arrive.
  EXPECT_TRUE(wait_for([&] { return received() > seen && follower.stats().tiles_rejected > rejected; }, 30s));
  EXPECT_TRUE(follower.tiles().snapshot()->count(key)) << "an unversioned removal removed the region";

  // 4. A removal naming the held version applies (it could be the server's), and the server restores it.
  before = version_of(key);
  forged_tiles.write(msg::TileUpdate{key.x, key.y, kMax, 0, msg::TileOp::remove, {}});
  ASSERT_TRUE(wait_for([&] { return version_of(key) > before && holds_stored_versions(follower, store); }, 30s));

  expect_serving_stored_map(follower, store);
  EXPECT_TRUE(server.alive());
  EXPECT_NE(log_of(dir).find("tile watch"), std::string::npos);
  server.stop(SIGTERM);
  fs::remove_all(dir);
}

// A robot that writes submaps as fast as it can for 5 s (no acks awaited) while three robots publish
// theirs: the flooder gets no more than its quota stored, the others are all answered promptly.
TEST(HostileProcess, AFloodingRobotIsThrottledAndTheOthersAreServed) {
  const auto dir = fresh_dir("flood");
  const int domain = domain_for(12);
  ServerProcess server(dir / "map.db", "cyclonedds", domain);
  auto p = participant("fastdds", domain);
  auto flood = participant("cyclonedds", domain);
  auto writer = flood->create_writer<Submap>(transport::kSubmapTopic, transport::submap_qos());
  ASSERT_TRUE(writer.wait_matched(1, 20s));
  Submap junk;
  junk.robot_id = "flooder";
  junk.frame_id = "lidar";
  junk.stamp = 1.0;
  junk.position = Vec3d(400.0, 400.0, 1.5);
  for (int i = 0; i < 2000; ++i)
    junk.points.push_back(Vec3f(5.0f + 0.01f * static_cast<float>(i), 2.0f, -1.0f));
  std::atomic<uint64_t> written{0};
  const auto flood_start = Clock::now();
  std::thread flooder([&] {
    while (Clock::now() - flood_start < 5s) {
      junk.sequence = written;
      writer.write(junk);
      ++written;
      std::this_thread::sleep_for(std::chrono::microseconds(300));
    }
  });
  std::this_thread::sleep_for(500ms);
  // The honest robots, during the flood: every submap answered, none late.
  std::mutex m;
  std::map<std::pair<std::string, uint64_t>, Clock::time_point> sent;
  double worst_s = 0.0;
  std::vector<std::unique_ptr<client::SubmapPublisher>> robots;
  for (int r = 0; r < 3; ++r) {
    robots.push_back(std::make_unique<client::SubmapPublisher>(*p, "robot_" + std::to_string(r)));
    robots.back()->on_ack([&](const msg::SubmapAck& a) {
      std::lock_guard lock(m);
      const auto it = sent.find({a.robot_id, a.seq});
      if (it != sent.end()) worst_s = std::max(worst_s, std::chrono::duration<double>(Clock::now() - it->second).count());
    });
  }
  for (int r = 0; r < 3; ++r)
    for (auto& s : robot_submaps(r)) {
      {
        std::lock_guard lock(m);
        sent[{s.robot_id, s.sequence}] = Clock::now();
      }
      robots[static_cast<size_t>(r)]->publish(s);
    }
  for (auto& r : robots) ASSERT_TRUE(r->wait_all_answered(60s)) << "server log: " << dir / "server.log";
  flooder.join();  // the flood runs its 5 s
  const double flood_s = std::chrono::duration<double>(Clock::now() - flood_start).count();
  for (auto& r : robots) EXPECT_EQ(r->stats().accepted, robot_submaps(0).size());
  EXPECT_LT(worst_s, 10.0) << "an honest robot's submap waited " << worst_s << " s for its answer";
  std::this_thread::sleep_for(1s);  // what the server took last is stored
  Store store(dir / "map.db");
  uint64_t flooder_stored = 0;
  for (const auto& c : store.robot_counts())
    if (c.robot_id == "flooder") flooder_stored = c.accepted;
  // The default quota: 20 submaps/s with a burst of 5 s (server_config.hpp, quota.*).
  const double bound = 20.0 * 5.0 + 20.0 * (flood_s + 2.0);
  std::printf("flood: %llu submaps written in %.1f s, %llu stored (bound %.0f); slowest honest answer %.2f s\n",
              static_cast<unsigned long long>(written.load()), flood_s, static_cast<unsigned long long>(flooder_stored),
              bound, worst_s);
  EXPECT_LE(static_cast<double>(flooder_stored), bound)
      << written << " written in " << flood_s << " s, " << flooder_stored << " stored";
  EXPECT_GT(flooder_stored, 0u);
  // The honest robots' regions are mapped.
  client::TileFollower follower(*p, RegionGrid(40.0, 0.0));
  EXPECT_TRUE(follower.wait_until([](const client::FollowStats& s) { return s.tiles_installed >= 2; }, 120s));
  EXPECT_TRUE(server.alive());
  server.stop(SIGTERM);
  fs::remove_all(dir);
}

// Six submaps whose points all lie beyond the mapping range (valid: within the 300 m point limit), from
// a robot whose id sorts first, arrive before any other: the joint bootstrap skips them.
TEST(HostileProcess, SixCraftedSubmapsDoNotStopTheBootstrap) {
  const auto dir = fresh_dir("poison");
  const int domain = domain_for(13);
  ServerProcess server(dir / "map.db", "fastdds", domain, {"--set", "bootstrap.submaps=6"});
  auto p = participant("cyclonedds", domain);
  {
    client::SubmapPublisher poison(*p, "aaa_poison");
    for (uint64_t i = 0; i < 6; ++i) {
      Submap s;
      s.sequence = i;
      s.stamp = 10.0 + static_cast<double>(i);
      s.position = Vec3d(0.0, 0.0, 1.5);
      for (int k = 0; k < 5000; ++k) {
        const float a = 0.001f * static_cast<float>(k);
        s.points.push_back(Vec3f(150.0f * std::cos(a), 150.0f * std::sin(a), -1.5f));
      }
      poison.publish(s);
    }
    ASSERT_TRUE(poison.wait_all_answered(60s));
    EXPECT_EQ(poison.stats().accepted, 6u);
  }
  client::TileFollower follower(*p, RegionGrid(40.0, 0.0));
  publish_all(*p);
  EXPECT_TRUE(follower.wait_until([](const client::FollowStats& s) { return s.tiles_installed >= 2; }, 180s))
      << "server log: " << dir / "server.log";
  Store store(dir / "map.db");
  EXPECT_TRUE(store.latest_model().has_value());
  server.stop(SIGTERM);
  fs::remove_all(dir);
}

// The first region to train fails every time (its tile cannot be stored: a trigger in the store refuses
// it, as a full disk or a corrupt page would): it is quarantined after update.max_failures tries and
// reported in the status, the other regions are trained and published.
TEST(HostileProcess, ARegionThatKeepsFailingIsQuarantinedAndTheOthersTrain) {
  const auto dir = fresh_dir("quarantine");
  const int domain = domain_for(14);
  ServerProcess server(dir / "map.db", "cyclonedds", domain);
  auto p = participant("fastdds", domain);
  auto status = p->create_reader<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos());
  RegionKey bad;
  {
    client::SubmapPublisher first(*p, "robot_0");
    first.publish(robot_submaps(0).front());
    ASSERT_TRUE(first.wait_all_answered(60s));
    Store store(dir / "map.db");
    const auto dirty = store.dirty_regions();  // before the bootstrap (3 submaps): nothing trained yet
    ASSERT_FALSE(dirty.empty());
    bad = dirty.front().region;  // the most stale: the first the server trains
  }
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open((dir / "map.db").c_str(), &db), SQLITE_OK);
    sqlite3_busy_timeout(db, 5000);
    const std::string sql = "CREATE TRIGGER poison BEFORE INSERT ON tiles WHEN NEW.rx = " + std::to_string(bad.x) +
                            " AND NEW.ry = " + std::to_string(bad.y) + " BEGIN SELECT RAISE(ABORT, 'poisoned'); END";
    char* err = nullptr;
    ASSERT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK) << (err ? err : "");
    sqlite3_close(db);
  }
  client::TileFollower follower(*p, RegionGrid(40.0, 0.0));
  publish_all(*p);
  EXPECT_TRUE(follower.wait_until([](const client::FollowStats& s) { return s.tiles_installed >= 2; }, 180s))
      << "no other region was published; server log: " << dir / "server.log";
  EXPECT_FALSE(follower.tiles().snapshot()->count(bad));
  // The status reports the quarantined region, and does not count it as work: the server becomes idle.
  bool reported = false, idle_status = false;
  const auto deadline = Clock::now() + 120s;
  while (Clock::now() < deadline && !(reported && idle_status))
    if (auto s = status.take(500ms)) {
      for (const auto& q : s->quarantined)
        reported |= q.robot_id.empty() && q.region_x == bad.x && q.region_y == bad.y && q.failures >= 3 &&
                    q.reason.find("poisoned") != std::string::npos;
      idle_status = reported && s->queue_depth == 0 && s->work.empty();
    }
  EXPECT_TRUE(reported) << "server log: " << dir / "server.log";
  EXPECT_TRUE(idle_status);
  EXPECT_NE(log_of(dir).find("quarantined"), std::string::npos);
  EXPECT_TRUE(server.alive());
  server.stop(SIGTERM);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace dnmap
