// Trainers evicted least-recently-used and rebuilt from the store (server.max_trainers, issue 16): the
// same submaps, sent in the same order, to a server holding every trainer and to one holding 2 of at
// least 5. Training is not bit-identical across an eviction (a rebuilt map is trained afresh on the stored
// replay up to the steps its predecessor had run), so the maps are compared by what they answer: the
// mean |SDF| the final tiles give at every scanned surface point (0 for a perfect map) must be as good
// with eviction as without, within a margin; every region's tile version only ever grows.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <regex>

#include "dnmap/baked_map.hpp"
#include "dnmap/client/submap_publisher.hpp"
#include "dnmap/neural_map.hpp"
#include "dnmap/server/ingest.hpp"
#include "dnmap/server/store.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/tile_delta.hpp"
#include "process_util.hpp"

namespace dnmap {
namespace {

using namespace itest;
using server::Store;

constexpr double kRegionSize = 40.0;

struct Served {
  double mean_abs_sdf = 0;  // over the observed surface points
  size_t points = 0, tiles = 0;
  std::string log;
};

// Sends every submap (robot after robot), waits until the server is idle, then scores its stored tiles.
Served serve(const std::string& name, int domain, const std::vector<std::string>& extra) {
  const auto dir = fresh_dir(name);
  std::vector<std::string> args = {
      "--set", "bootstrap.mode=pretrained",    "--set", "regions.size=40",
      "--set", "update.refine_iterations=200", "--set", "update.refine_chunk=200"};
  args.insert(args.end(), extra.begin(), extra.end());
  ServerProcess server(dir / "map.db", "fastdds", domain, args);
  auto p = participant("fastdds", domain);
  auto status = p->create_reader<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos());
  std::vector<Submap> all;
  for (int r = 0; r < 3; ++r)
    for (auto& s : robot_submaps(r)) all.push_back(std::move(s));
  for (int r = 0; r < 3; ++r) {
    client::SubmapPublisher robot(*p, "robot_" + std::to_string(r));
    for (const auto& s : all)
      if (s.robot_id == "robot_" + std::to_string(r)) robot.publish(s);
    EXPECT_TRUE(robot.wait_all_answered(90s));
    EXPECT_EQ(robot.stats().accepted, robot.stats().published);
  }
  // Idle: two status samples in a row with no dirty region and no refinement left.
  int idle = 0;
  const auto deadline = std::chrono::steady_clock::now() + 240s;
  while (idle < 2 && std::chrono::steady_clock::now() < deadline)
    if (auto s = status.take(500ms))
      idle = s->model_version > 0 && s->queue_depth == 0 && s->work.empty() ? idle + 1 : 0;
  EXPECT_EQ(idle, 2) << "the server did not become idle; log: " << (dir / "server.log");
  server.stop(SIGTERM);

  Served run;
  std::ifstream in(dir / "server.log");
  run.log.assign(std::istreambuf_iterator<char>(in), {});
  Store store(dir / "map.db");
  const auto model = store.latest_model();
  if (!model) {
    ADD_FAILURE() << "no shared model";
    return run;
  }
  const SharedModel shared = SharedModel::decode(model->second);
  const RegionGrid grid(kRegionSize, 0.0);
  std::map<RegionKey, BakedMap> maps;
  for (const auto& t : store.tiles())
    maps.emplace(t.region, apply_map_delta(nullptr, decode_tile(t.payload).body, shared));
  run.tiles = maps.size();
  double sum = 0;
  for (const auto& s : all) {
    const auto pts = server::world_points(s);
    std::map<RegionKey, std::vector<Vec3f>> by_region;
    for (const auto& q : pts) by_region[grid.key_of(q.x(), q.y())].push_back(q);
    for (const auto& [key, q] : by_region) {
      const auto m = maps.find(key);
      if (m == maps.end()) continue;
      std::vector<float> sdf(q.size());
      std::vector<uint8_t> seen(q.size());
      m->second.query(q, sdf, seen);
      for (size_t i = 0; i < q.size(); ++i)
        if (seen[i]) sum += std::abs(sdf[i]), ++run.points;
    }
  }
  run.mean_abs_sdf = run.points ? sum / static_cast<double>(run.points) : 1e9;
  fs::remove_all(dir);
  return run;
}

// Every "tile (x,y) vN" line of a server log: versions per region in the order they were published.
std::map<std::pair<int, int>, std::vector<uint64_t>> published_versions(const std::string& log) {
  std::map<std::pair<int, int>, std::vector<uint64_t>> out;
  const std::regex line(R"(\] tile \((-?\d+),(-?\d+)\) v(\d+) )");
  for (auto it = std::sregex_iterator(log.begin(), log.end(), line); it != std::sregex_iterator(); ++it)
    out[{std::stoi((*it)[1]), std::stoi((*it)[2])}].push_back(std::stoull((*it)[3]));
  return out;
}

size_t count(const std::string& log, const std::string& what) {
  size_t n = 0;
  for (size_t at = log.find(what); at != std::string::npos; at = log.find(what, at + 1)) ++n;
  return n;
}

TEST(TrainerEviction, TwoTrainersForFiveRegionsMapAsWellAsAllAndVersionsNeverGoBack) {
  const Served all = serve("evict_all", domain_for(31), {"--set", "server.max_trainers=100"});
  const Served two = serve("evict_two", domain_for(32), {"--set", "server.max_trainers=2"});
  ASSERT_GE(all.tiles, 5u) << "the city must span at least 5 regions for this test";
  EXPECT_EQ(two.tiles, all.tiles);
  EXPECT_EQ(count(all.log, "rebuilt from the store"), 0u);
  EXPECT_GT(count(two.log, "rebuilt from the store"), 0u) << "no trainer was evicted and rebuilt";
  EXPECT_GT(count(two.log, "saved (evicted)"), 0u);
  // Never more than 2 trainers in memory (the status line says how many).
  const std::regex held(R"((\d+) trainers in memory)");
  size_t samples = 0;
  for (auto it = std::sregex_iterator(two.log.begin(), two.log.end(), held); it != std::sregex_iterator();
       ++it, ++samples)
    EXPECT_LE(std::stoul((*it)[1]), 2u);
  EXPECT_GT(samples, 0u);
  for (const auto& [region, versions] : published_versions(two.log))
    for (size_t i = 1; i < versions.size(); ++i)
      EXPECT_GT(versions[i], versions[i - 1]) << "region " << region.first << "," << region.second;
  // As good as without eviction: within 8 % (and 1 mm) of its mean |SDF| at the scanned points (a rebuild
  // without the stored replay came out 24 % worse).
  EXPECT_GT(all.points, 10000u);
  EXPECT_GT(two.points, all.points * 9 / 10);
  EXPECT_LT(all.mean_abs_sdf, 0.15) << "the map without eviction is poor: the comparison means little";
  EXPECT_LT(two.mean_abs_sdf, all.mean_abs_sdf * 1.08 + 0.001)
      << "without eviction " << all.mean_abs_sdf << " m, with 2 trainers " << two.mean_abs_sdf << " m";
  std::printf(
      "mean |SDF| at the scanned points: all trainers %.5f m (%zu points), 2 trainers %.5f m (%zu points); "
      "%zu tiles; "
      "%zu rebuilds, %zu replays saved on eviction\n",
      all.mean_abs_sdf, all.points, two.mean_abs_sdf, two.points, all.tiles,
      count(two.log, "rebuilt from the store"), count(two.log, "saved (evicted)"));
}

}  // namespace
}  // namespace dnmap
