// The server as a real process: three simulated robots (the benchmark city) and a subscriber talk to
// it over DDS (loopback profiles, a domain of this test's own); duplicates and malformed submaps are
// answered while it keeps serving; kill -9 during ingest and restart, repeated, loses nothing that was
// acknowledged, and the republished tiles are byte-identical to the stored ones. Both vendors serve.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <thread>

#include "dnmap/baked_map.hpp"
#include "dnmap/client/submap_publisher.hpp"
#include "dnmap/client/tile_follower.hpp"
#include "dnmap/dataset.hpp"
#include "dnmap/half.hpp"
#include "dnmap/neural_map.hpp"
#include "dnmap/server/store.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"
#include "process_util.hpp"

namespace dnmap {
namespace {

using server::Store;
using namespace itest;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

struct Pair {
  std::string server, robots;
};

class ServerProcessTest : public ::testing::TestWithParam<Pair> {};

TEST_P(ServerProcessTest, ThreeRobotsDuplicatesMalformedAndASubscriber) {
  const auto dir = fresh_dir("serve_" + GetParam().server);
  const int domain = domain_for(GetParam().server == "fastdds" ? 1 : 2);
  ServerProcess server(dir / "map.db", GetParam().server, domain);
  auto p = participant(GetParam().robots, domain);
  client::TileFollower follower(*p, RegionGrid(40.0, 0.0));
  std::vector<std::unique_ptr<client::SubmapPublisher>> robots;
  size_t sent = 0;
  for (int r = 0; r < 3; ++r)
    robots.push_back(std::make_unique<client::SubmapPublisher>(*p, "robot_" + std::to_string(r)));
  for (int r = 0; r < 3; ++r)
    for (auto& s : robot_submaps(r)) {
      robots[static_cast<size_t>(r)]->publish(s);
      ++sent;
    }
  for (auto& r : robots) ASSERT_TRUE(r->wait_all_answered(90s)) << "server log: " << (dir / "server.log");
  uint64_t accepted = 0;
  for (auto& r : robots) {
    accepted += r->stats().accepted;
    EXPECT_EQ(r->stats().rejected, 0u);
  }
  EXPECT_EQ(accepted, sent);

  // A re-sent submap is a duplicate; a malformed one is rejected with its reason; the server serves on.
  auto again = robot_submaps(0).front();
  robots[0]->publish(again);
  auto bad = robot_submaps(0).back();
  bad.sequence = 1000;
  bad.points[1].y() = std::nanf("");
  robots[0]->publish(bad);
  auto bad_pose = robot_submaps(0).back();
  bad_pose.sequence = 1001;
  bad_pose.orientation.coeffs() << 0, 0, 0, 3;
  robots[0]->publish(bad_pose);
  ASSERT_TRUE(robots[0]->wait_all_answered(30s));
  EXPECT_EQ(robots[0]->stats().duplicate, 1u);
  const auto rej = robots[0]->rejections();
  ASSERT_EQ(rej.size(), 2u);
  EXPECT_NE(rej[0].reason.find("point 1 is not finite"), std::string::npos) << rej[0].reason;
  EXPECT_NE(rej[1].reason.find("unit quaternion"), std::string::npos) << rej[1].reason;
  EXPECT_TRUE(server.alive());

  // The subscriber receives decodable tiles of the regions the robots saw.
  ASSERT_TRUE(follower.wait_until([](const client::FollowStats& s) { return s.tiles_installed >= 2; }, 120s))
      << "server log: " << (dir / "server.log");
  EXPECT_EQ(follower.stats().tiles_rejected, 0u) << follower.stats().last_error;
  server.stop(SIGTERM);
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Vendors, ServerProcessTest,
                         ::testing::Values(Pair{"fastdds", "cyclonedds"}, Pair{"cyclonedds", "fastdds"}),
                         [](const auto& param_info) { return param_info.param.server + "_server"; });

TEST(ServerKillNine, NothingAcknowledgedIsLostAndTilesRepublishIdentically) {
  const auto dir = fresh_dir("kill");
  const int domain = domain_for(3);
  auto p = participant("fastdds", domain);
  std::map<std::string, std::set<uint64_t>> acked;
  std::mutex acked_mutex;
  std::vector<Submap> all;
  for (int r = 0; r < 3; ++r)
    for (auto& s : robot_submaps(r)) all.push_back(std::move(s));
  size_t next = 0, acked_before = 0;
  for (int round = 0; round < 3; ++round) {
    ServerProcess server(dir / "map.db", "cyclonedds", domain);
    client::PublisherOptions po;
    po.resend_after = 700ms;
    std::map<std::string, std::unique_ptr<client::SubmapPublisher>> robots;
    for (int r = 0; r < 3; ++r) {
      const std::string id = "robot_" + std::to_string(r);
      robots[id] = std::make_unique<client::SubmapPublisher>(*p, id, po);
      robots[id]->on_ack([&](const msg::SubmapAck& a) {
        if (a.status != msg::AckStatus::rejected) {
          std::lock_guard lock(acked_mutex);
          acked[a.robot_id].insert(a.seq);
        }
      });
    }
    // Send a third of the submaps, plus everything again (re-sends are idempotent), and kill the server
    // while it is ingesting.
    const size_t end = std::min(all.size(), next + all.size() / 3 + 1);
    for (size_t i = 0; i < end; ++i) robots[all[i].robot_id]->publish(all[i]);
    next = end;
    std::this_thread::sleep_for(std::chrono::milliseconds(1500 + 700 * round));
    server.stop(SIGKILL);
    robots.clear();
    Store store(dir / "map.db");
    std::lock_guard lock(acked_mutex);
    size_t total = 0;
    for (const auto& [robot, seqs] : acked) {
      total += seqs.size();
      for (uint64_t s : seqs)
        ASSERT_TRUE(store.has_submap(robot, s)) << robot << " " << s << " round " << round;
    }
    EXPECT_GT(total, acked_before) << "round " << round << " was killed before anything was acknowledged";
    acked_before = total;
  }
  // Restart once more and let it finish: every submap is acknowledged, and the tiles a late subscriber
  // receives are the stored ones, byte for byte.
  {
    ServerProcess server(dir / "map.db", "fastdds", domain);
    std::map<std::string, std::unique_ptr<client::SubmapPublisher>> robots;
    for (int r = 0; r < 3; ++r) {
      const std::string id = "robot_" + std::to_string(r);
      robots[id] = std::make_unique<client::SubmapPublisher>(*p, id);
    }
    for (const auto& s : all) robots[s.robot_id]->publish(s);
    for (auto& [id, r] : robots) {
      ASSERT_TRUE(r->wait_all_answered(90s));
      EXPECT_EQ(r->stats().rejected, 0u);
    }
    // Wait until the server has no dirty region left.
    Store reader(dir / "map.db");
    for (int i = 0; i < 1200 && !(reader.dirty_regions().empty() && !reader.tiles().empty()); ++i)
      std::this_thread::sleep_for(100ms);
    ASSERT_TRUE(reader.dirty_regions().empty()) << "server log: " << (dir / "server.log");
    server.stop(SIGKILL);
  }
  {
    ServerProcess server(dir / "map.db", "cyclonedds", domain);
    auto late = participant("fastdds", domain);
    auto tiles = late->create_reader<msg::TileUpdate>(transport::kTileTopic, transport::map_qos());
    Store store(dir / "map.db");
    const auto stored = store.tiles();
    ASSERT_FALSE(stored.empty());
    std::map<RegionKey, std::vector<uint8_t>> got;
    const auto deadline = std::chrono::steady_clock::now() + 60s;
    while (got.size() < stored.size() && std::chrono::steady_clock::now() < deadline)
      if (auto t = tiles.take(200ms)) got[{t->region_x, t->region_y}] = t->payload;
    ASSERT_EQ(got.size(), stored.size());
    for (const auto& t : stored) EXPECT_EQ(got[t.region], t.payload) << t.region.x << "," << t.region.y;
    EXPECT_EQ(store.submap_count(), all.size());
  }
  fs::remove_all(dir);
}

// A shared model from a file that differs from the stored one becomes version 2: every tile is re-trained
// against it and republished naming it, and a late subscriber receives model v2 and only v2 tiles.
TEST(ServerModelVersion, ANewModelRetrainsAndRepublishesEveryTile) {
  const auto dir = fresh_dir("model");
  const int domain = domain_for(4);
  auto p = participant("fastdds", domain);
  {
    ServerProcess server(dir / "map.db", "fastdds", domain);
    std::map<std::string, std::unique_ptr<client::SubmapPublisher>> robots;
    for (int r = 0; r < 3; ++r)
      for (auto& s : robot_submaps(r)) {
        auto& pub = robots[s.robot_id];
        if (!pub) pub = std::make_unique<client::SubmapPublisher>(*p, s.robot_id);
        pub->publish(s);
      }
    for (auto& [id, r] : robots) ASSERT_TRUE(r->wait_all_answered(90s));
    Store reader(dir / "map.db");
    for (int i = 0; i < 1200 && !(reader.dirty_regions().empty() && !reader.tiles().empty()); ++i)
      std::this_thread::sleep_for(100ms);
    ASSERT_TRUE(reader.dirty_regions().empty());
    server.stop(SIGTERM);
  }
  // A "model trained elsewhere": the bootstrapped one with its decoder's output bias moved.
  Store store(dir / "map.db");
  const auto v1 = store.latest_model();
  ASSERT_TRUE(v1.has_value());
  ASSERT_EQ(v1->first, 1u);
  SharedModel shared = SharedModel::decode(v1->second);
  shared.decoder.back() += 0.25f;
  save_shared_model(dir / "global.model", shared);
  const size_t tiles = store.tiles().size();
  ASSERT_GT(tiles, 0u);
  ServerProcess server(dir / "map.db", "cyclonedds", domain,
                       {"--set", "server.model_file=" + (dir / "global.model").string()});
  bool all_v2 = false;
  for (int i = 0; i < 1200 && !all_v2; ++i) {
    std::this_thread::sleep_for(100ms);
    const auto stored = store.tiles();
    all_v2 = store.dirty_regions().empty() &&
             std::all_of(stored.begin(), stored.end(), [](auto& t) { return t.model_version == 2; });
  }
  ASSERT_TRUE(all_v2) << "server log: " << (dir / "server.log");
  EXPECT_EQ(store.latest_model()->first, 2u);
  EXPECT_EQ(SharedModel::decode(store.latest_model()->second).decoder, shared.decoder);
  auto late = participant("fastdds", domain);
  client::TileFollower follower(*late, RegionGrid(40.0, 0.0));
  ASSERT_TRUE(follower.wait_until(
      [&](const client::FollowStats& s) { return s.model_version == 2 && s.tiles_installed >= tiles; }, 60s));
  for (const auto& [key, entry] : *follower.tiles().snapshot()) EXPECT_EQ(entry.model_version, 2u);
  EXPECT_EQ(follower.stats().tiles_rejected, 0u);

  // The client answers exactly what the server's stored tiles answer: for points in each region's
  // allocated leaves, the follower's tile set and the decoded stored tile give the same bits.
  const RegionGrid grid(40.0, 0.0);
  size_t compared = 0;
  for (const auto& t : store.tiles()) {
    const BakedMap server_map = apply_map_delta(nullptr, decode_tile(t.payload).body, shared);
    std::vector<Vec3f> pts;
    server_map.for_each_leaf([&](const Vec3i& v) {
      const Vec3f c = (v.cast<float>() + Vec3f(0.3f, 0.5f, 0.7f)) * server_map.leaf_size();
      if (pts.size() < 2000 && grid.key_of(c.x(), c.y()) == t.region) pts.push_back(c);
    });
    std::vector<float> a(pts.size()), b(pts.size());
    std::vector<Vec3f> ga(pts.size()), gb(pts.size());
    std::vector<uint8_t> oa(pts.size()), ob(pts.size());
    server_map.query_gradient(pts, a, ga, oa);
    follower.tiles().query_gradient(pts, b, gb, ob);
    for (size_t i = 0; i < pts.size(); ++i) {
      ASSERT_EQ(a[i], b[i]) << "region " << t.region.x << "," << t.region.y;
      ASSERT_EQ(ga[i], gb[i]);
      ASSERT_EQ(oa[i], ob[i]);
    }
    compared += pts.size();
  }
  EXPECT_GT(compared, 1000u);
  server.stop(SIGTERM);
  fs::remove_all(dir);
}

// A long idle refinement gives way to new submaps: robot 0's regions are published, then refine in one
// chunk of a million steps (an hour here). Robot 1's submaps, sent then, must still be trained and
// published within seconds, and the server must still stop at once on SIGTERM; a chunk that ran to its end
// before looking (as it did) would hold both for the hour.
TEST(ServerRefinement, ALongRefinementYieldsToNewSubmapsAndToStop) {
  const auto dir = fresh_dir("refine");
  const int domain = domain_for(15);
  auto p = participant("fastdds", domain);
  ServerProcess server(dir / "map.db", "fastdds", domain,
                       {"--set", "update.refine_iterations=1000000", "--set", "update.refine_chunk=1000000"});
  Store store(dir / "map.db");
  auto send = [&](int robot) {
    client::SubmapPublisher pub(*p, "robot_" + std::to_string(robot));
    for (auto& s : robot_submaps(robot)) pub.publish(s);
    return pub.wait_all_answered(90s);
  };
  auto wait_all_published = [&](std::chrono::seconds limit) {
    const auto until = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < until) {
      if (store.dirty_regions().empty() && !store.tiles().empty()) return true;
      std::this_thread::sleep_for(50ms);
    }
    return false;
  };
  ASSERT_TRUE(send(0));
  ASSERT_TRUE(wait_all_published(120s)) << "server log: " << (dir / "server.log");
  std::this_thread::sleep_for(1s);  // refinement of robot 0's regions is under way
  const size_t before = store.regions().size();
  ASSERT_TRUE(send(1));
  const auto sent = std::chrono::steady_clock::now();
  ASSERT_TRUE(wait_all_published(30s)) << "robot 1's submaps waited behind the refinement; server log: "
                                       << (dir / "server.log");
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - sent).count();
  EXPECT_GT(store.regions().size(), before) << "robot 1 reached regions of its own";
  std::ifstream log(dir / "server.log");
  const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("paused after"), std::string::npos);
  const auto t0 = std::chrono::steady_clock::now();
  server.stop(SIGTERM);  // SIGKILL after 10 s
  const double stopping = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(stopping, 5.0) << "a refinement chunk held the stop";
  std::printf("robot 1 published %.2f s after its submaps were answered; stopped in %.2f s\n", waited, stopping);
  fs::remove_all(dir);
}

// Drafts (docs/protocol.md, "Following a region"): after one submap every region it reaches publishes a
// draft as v1 (its codes untrained, so each is its corner's initial code; its continuous rows kept to
// update.draft_mantissa_bits), then the refinement publishes v2 with trained codes and exact rows.
TEST(ServerDrafts, AFirstVersionIsADraftAndTheRefinementTrainsCodesAndExactRows) {
  const auto dir = fresh_dir("drafts");
  const int domain = domain_for(16);
  auto p = participant("fastdds", domain);
  ServerProcess server(dir / "map.db", "fastdds", domain,
                       {"--set", "update.refine_iterations=300", "--set", "update.refine_chunk=300"});
  Store store(dir / "map.db");
  client::SubmapPublisher pub(*p, "robot_0");
  pub.publish(robot_submaps(0).front());
  ASSERT_TRUE(pub.wait_all_answered(60s));
  // Every stored version seen, polled more often than a region's versions follow each other.
  std::map<RegionKey, std::map<uint64_t, std::vector<uint8_t>>> seen;
  const auto until = std::chrono::steady_clock::now() + 120s;
  auto refined = [&] {
    if (seen.empty() || !store.dirty_regions().empty()) return false;
    for (const auto& [region, versions] : seen)
      if (!versions.count(2)) return false;
    return true;
  };
  while (!refined() && std::chrono::steady_clock::now() < until) {
    for (const auto& t : store.tiles()) seen[t.region].emplace(t.tile_version, t.payload);
    std::this_thread::sleep_for(10ms);
  }
  ASSERT_TRUE(refined()) << "server log: " << (dir / "server.log");
  const auto model = store.latest_model();
  ASSERT_TRUE(model);
  const SharedModel shared = SharedModel::decode(model->second);
  size_t regions = 0;
  for (const auto& [region, versions] : seen) {
    SCOPED_TRACE("region " + std::to_string(region.x) + "," + std::to_string(region.y));
    ASSERT_TRUE(versions.count(1)) << "v1 was replaced before it was seen";
    const BakedMap draft = apply_map_delta(nullptr, decode_tile(versions.at(1)).body, shared);
    const BakedMap final_map = apply_map_delta(nullptr, decode_tile(versions.at(2)).body, shared);
    const ModelConfig& c = draft.config();
    size_t codes = 0, initial_in_draft = 0, initial_in_final = 0;
    for (int l = 0; l < c.feature_levels; ++l) {
      const auto& keys = draft.octree().corner_keys(l);
      for (size_t r = 0; r < keys.size(); ++r, ++codes) {
        initial_in_draft += draft.code(l, r) == initial_code(c, l, keys[r]);
        initial_in_final += final_map.code(l, r) == initial_code(c, l, keys[r]);
      }
    }
    EXPECT_EQ(initial_in_draft, codes);
    EXPECT_LT(initial_in_final, codes * 9 / 10) << "the refinement trained few codes";
    size_t fine_draft = 0, fine_final = 0;
    for (const float x : draft.continuous()) fine_draft += (float_to_half(x) & 0xff) != 0;  // 2 of 10 bits
    for (const float x : final_map.continuous()) fine_final += (float_to_half(x) & 0xff) != 0;
    EXPECT_EQ(fine_draft, 0u);
    EXPECT_GT(fine_final, final_map.continuous().size() / 2);
    EXPECT_LT(versions.at(1).size(), versions.at(2).size() * 3 / 4) << "a draft costs less than the refined map";
    ++regions;
  }
  EXPECT_GT(regions, 0u);
  std::ifstream log(dir / "server.log");
  const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find(" v1 model "), std::string::npos);
  EXPECT_NE(text.find("draft snapshot"), std::string::npos);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace dnmap
