// Shards on several "hosts" (docs/scaling.md): network namespaces of this test's own, each joined to a
// switch namespace (a Linux bridge) by a veth pair, talking over the shipped LAN profiles (multicast
// discovery on 192.0.2.0/24, a documentation range that exists only inside them). Two dnmap-server shards
// (one Fast DDS, one Cyclone DDS) serve one map; three robots publish from a third host, a dnmap-client in
// a fourth queries the whole map. The oracle: the same submaps mapped by one server alone (loopback):
// every region appears once, from its owner, and the SDF at the surface agrees within the run-to-run spread
// of one server, though one shard is killed (-9) mid-run and restarted. Needs root (ip netns); skipped
// without.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <mutex>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <thread>

#include "dnmap/client/submap_publisher.hpp"
#include "dnmap/client/tile_follower.hpp"
#include "dnmap/server/ingest.hpp"
#include "dnmap/server/store.hpp"
#include "dnmap/shard_map.hpp"
#include "process_util.hpp"

namespace dnmap {
namespace {

using namespace itest;
using server::Store;

bool run(const std::string& command) { return std::system((command + " >/dev/null 2>&1").c_str()) == 0; }

// Hosts on one switched LAN: a namespace holding a bridge, and one namespace per host with a veth pair to
// it, 192.0.2.(10 + i)/24 and the multicast route discovery needs. Removed by the destructor.
class Lan {
 public:
  explicit Lan(const std::vector<std::string>& hosts) : tag_(std::to_string(getpid())) {
    sw_ = "dnmap_sw_" + tag_;
    if (!run("ip netns add " + sw_)) return;
    made_ = run("ip -n " + sw_ + " link add br0 type bridge") &&
            run("ip -n " + sw_ + " link set br0 type bridge mcast_snooping 0") &&
            run("ip -n " + sw_ + " link set br0 up") && run("ip -n " + sw_ + " link set lo up");
    for (size_t i = 0; made_ && i < hosts.size(); ++i) {
      const std::string ns = "dnmap_" + hosts[i] + "_" + tag_;
      const std::string inside = "h" + std::to_string(i) + "_" + tag_, outside = "s" + std::to_string(i) + "_" + tag_;
      const std::string addr = "192.0.2." + std::to_string(10 + i);
      made_ = run("ip netns add " + ns) &&
              run("ip link add " + inside + " netns " + ns + " type veth peer name " + outside + " netns " + sw_) &&
              run("ip -n " + sw_ + " link set " + outside + " master br0") &&
              run("ip -n " + sw_ + " link set " + outside + " up") && run("ip -n " + ns + " link set lo up") &&
              run("ip -n " + ns + " addr add " + addr + "/24 dev " + inside) &&
              run("ip -n " + ns + " link set " + inside + " up multicast on") &&
              run("ip -n " + ns + " route replace 224.0.0.0/4 dev " + inside);
      namespaces_[hosts[i]] = ns;
    }
  }
  ~Lan() {
    for (const auto& [host, ns] : namespaces_) run("ip netns del " + ns);
    run("ip netns del " + sw_);
  }
  bool made() const { return made_; }
  const std::string& ns(const std::string& host) const { return namespaces_.at(host); }

 private:
  std::string tag_, sw_;
  std::map<std::string, std::string> namespaces_;
  bool made_ = false;
};

// Runs the calling thread in `ns` until the object goes (a participant made meanwhile keeps its sockets
// there).
class InNamespace {
 public:
  explicit InNamespace(const std::string& ns) : home_(::open("/proc/self/ns/net", O_RDONLY | O_CLOEXEC)) {
    entered_ = home_ >= 0 && enter_netns(ns);
  }
  ~InNamespace() {
    if (home_ >= 0 && ::setns(home_, CLONE_NEWNET) != 0) std::abort();  // the rest must not stay inside
    if (home_ >= 0) ::close(home_);
  }
  bool entered() const { return entered_; }

 private:
  int home_;
  bool entered_ = false;
};

std::vector<Submap> thinned(int robot) {
  std::vector<Submap> out = robot_submaps(robot);
  for (auto& s : out) {  // every 2nd point: quicker, and still every surface of the city
    std::vector<Vec3f> kept;
    for (size_t i = 0; i < s.points.size(); i += 2) kept.push_back(s.points[i]);
    s.points = std::move(kept);
  }
  return out;
}

// The servers' shared settings: the shipped model (the same decoder for every run), some refinement so
// that a region's map does not hang on the order its submaps came in.
std::vector<std::string> server_args(std::vector<std::string> more) {
  std::vector<std::string> a = {"--set", "bootstrap.mode=pretrained", "--set", "update.refine_iterations=300",
                                "--set", "update.refine_chunk=300"};
  a.insert(a.end(), more.begin(), more.end());
  return a;
}

// Publishes every robot's submaps on `p` and waits for all answers; returns how many were accepted.
uint64_t publish_all(transport::Participant& p, const std::vector<std::vector<Submap>>& submaps) {
  std::vector<std::unique_ptr<client::SubmapPublisher>> robots;
  for (size_t r = 0; r < submaps.size(); ++r)
    robots.push_back(std::make_unique<client::SubmapPublisher>(p, "robot_" + std::to_string(r)));
  for (size_t r = 0; r < submaps.size(); ++r)
    for (const auto& s : submaps[r]) robots[r]->publish(s);
  uint64_t accepted = 0;
  for (auto& r : robots) {
    if (!r->wait_all_answered(180s)) return accepted;
    accepted += r->stats().accepted;
  }
  return accepted;
}

struct Answer {
  float sdf = 0;
  bool observed = false;
};

// `dnmap-client query --wait-idle` at `points` (a file), in `ns` when given; one answer per point.
std::vector<Answer> query(const fs::path& points, const std::string& vendor, int domain, const std::string& ns,
                          const fs::path& out) {
  std::string cmd = (kBin / "client/dnmap-client").string() + " query -q --wait-idle --settle 3 --timeout 240 --points " +
                    points.string() + " --vendor " + vendor + " --domain " + std::to_string(domain);
  if (!ns.empty())
    cmd = "env -u FASTRTPS_DEFAULT_PROFILES_FILE -u CYCLONEDDS_URI ip netns exec " + ns + " " + cmd + " --dds-profile lan";
  cmd += " > " + out.string() + " 2> " + out.string() + ".log";
  std::vector<Answer> answers;
  if (std::system(cmd.c_str()) != 0) return answers;
  std::ifstream in(out);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    float x, y, z, d, gx, gy, gz;
    int o;
    if (ls >> x >> y >> z >> d >> gx >> gy >> gz >> o) answers.push_back({d, o != 0});
  }
  return answers;
}

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(q * static_cast<double>(v.size() - 1))];
}

// The oracle: one server alone (loopback), `runs` times, from the same submaps: its answers at the points
// of `dir`/points.txt and its regions; made once for this test binary (the first call's `runs`).
struct Oracle {
  std::vector<std::vector<Answer>> single;
  std::vector<std::set<RegionKey>> single_regions;
};
const Oracle& oracle(const std::vector<std::vector<Submap>>& submaps, uint64_t sent, const fs::path& dir, int runs) {
  static const Oracle made = [&] {
    Oracle o;
    for (int run_index = 0; run_index < runs; ++run_index) {
      const int domain = domain_for(60 + run_index);
      const auto store = dir / ("single" + std::to_string(run_index) + ".db");
      {
        ServerProcess server(store, "fastdds", domain, server_args({}), dir / ("single" + std::to_string(run_index) + ".log"));
        auto p = participant("cyclonedds", domain);
        if (publish_all(*p, submaps) != sent) throw std::runtime_error("the single server lost submaps: see " + dir.string());
        o.single.push_back(query(dir / "points.txt", "cyclonedds", domain, "", dir / ("single" + std::to_string(run_index) + ".out")));
        if (o.single.back().empty()) throw std::runtime_error("the single server's map did not come: see " + dir.string());
      }
      std::set<RegionKey> regions;
      for (const auto& t : Store(store).tiles()) regions.insert(t.region);
      o.single_regions.push_back(regions);
    }
    return o;
  }();
  return made;
}

// The surface points (every 97th point of every submap, in the map frame) to `path`; the submap count.
uint64_t write_points(const std::vector<std::vector<Submap>>& submaps, const fs::path& path) {
  uint64_t sent = 0;
  std::ofstream points(path);
  for (const auto& robot : submaps)
    for (const auto& s : robot) {
      ++sent;
      const auto world = server::world_points(s);
      for (size_t i = 0; i < world.size(); i += 97) points << world[i].x() << " " << world[i].y() << " " << world[i].z() << "\n";
    }
  return sent;
}

// |sdf| differences at the points observed in both (median, 90th percentile), and the shares observed.
struct Agreement {
  double median = NAN, p90 = NAN, observed_a = 0, observed_b = 0;
};
Agreement agreement(const std::vector<Answer>& a, const std::vector<Answer>& b) {
  Agreement out;
  std::vector<double> d;
  for (size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    out.observed_a += a[i].observed;
    out.observed_b += b[i].observed;
    if (a[i].observed && b[i].observed) d.push_back(std::abs(a[i].sdf - b[i].sdf));
  }
  out.observed_a /= static_cast<double>(std::max<size_t>(1, a.size()));
  out.observed_b /= static_cast<double>(std::max<size_t>(1, b.size()));
  out.median = quantile(d, 0.5);
  out.p90 = quantile(d, 0.9);
  return out;
}

TEST(Shards, TwoShardsOnTwoHostsServeTheMapOneServerWould) {
  if (geteuid() != 0) GTEST_SKIP() << "needs root (ip netns)";
  const auto dir = fresh_dir("shards");
  std::vector<std::vector<Submap>> submaps;
  for (int r = 0; r < 3; ++r) submaps.push_back(thinned(r));  // before any namespace (dnmap sim runs here)
  const uint64_t sent = write_points(submaps, dir / "points.txt");
  const ShardMap shards({"a", "b"});
  const RegionGrid grid(40.0, 3.0);  // ServerProcess's regions.size, the default margin

  // One oracle run in the suite; DNMAP_SHARD_ORACLE_RUNS=2 adds a second, for the spread of one server
  // against itself (median 0-1.4 cm, p90 0-4.2 cm: docs/scaling.md) and the same regions both times.
  const char* runs_env = std::getenv("DNMAP_SHARD_ORACLE_RUNS");
  const int runs = runs_env && std::string(runs_env) == "2" ? 2 : 1;
  const auto& [single, single_regions] = oracle(submaps, sent, dir, runs);
  ASSERT_GE(single.size(), 1u);
  if (single_regions.size() > 1) {
    ASSERT_EQ(single_regions[0], single_regions[1]);
  }
  // Two shards on two hosts, robots on a third, the client on a fourth.
  Lan lan({"shard_a", "shard_b", "robots", "client"});
  if (!lan.made()) GTEST_SKIP() << "cannot make network namespaces, a bridge and veth pairs here";
  const int domain = domain_for(62);
  std::vector<Answer> sharded;
  {
    const std::vector<std::string> lan_profile = {"--dds-profile", "lan", "--set", "shards.ids=a,b"};
    auto args_a = server_args(lan_profile), args_b = server_args(lan_profile);
    args_a.insert(args_a.end(), {"--set", "server.id=a"});
    args_b.insert(args_b.end(), {"--set", "server.id=b"});
    ServerProcess a(dir / "a.db", "fastdds", domain, args_a, dir / "a.log", lan.ns("shard_a"));
    auto b = std::make_unique<ServerProcess>(dir / "b.db", "cyclonedds", domain, args_b, dir / "b.log", lan.ns("shard_b"));
    {
      InNamespace robots(lan.ns("robots"));
      ASSERT_TRUE(robots.entered());
      auto p = lan_participant(transport::Vendor::fastdds, domain);
      std::vector<std::unique_ptr<client::SubmapPublisher>> publishers;
      for (size_t r = 0; r < submaps.size(); ++r)
        publishers.push_back(std::make_unique<client::SubmapPublisher>(*p, "robot_" + std::to_string(r)));
      for (size_t r = 0; r < submaps.size(); ++r)
        for (const auto& s : submaps[r]) publishers[r]->publish(s);
      // Shard b is killed (-9) once some submaps are safe, and comes back from its store 3 s later: the
      // robots keep what b has not answered and re-send it; nothing is lost.
      const auto until = std::chrono::steady_clock::now() + 60s;
      auto accepted = [&] {  // safe: the last owner's answer was accepted, or duplicate (b held it already)
        uint64_t n = 0;
        for (auto& pub : publishers) n += pub->stats().accepted + pub->stats().duplicate;
        return n;
      };
      while (accepted() < 4 && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(20ms);
      b->stop(SIGKILL);
      b.reset();
      std::this_thread::sleep_for(3s);
      b = std::make_unique<ServerProcess>(dir / "b.db", "cyclonedds", domain, args_b, dir / "b.log", lan.ns("shard_b"));
      for (auto& pub : publishers) EXPECT_TRUE(pub->wait_all_answered(180s)) << "logs in " << dir;
      EXPECT_EQ(accepted(), sent) << "logs in " << dir;
    }
    sharded = query(dir / "points.txt", "cyclonedds", domain, lan.ns("client"), dir / "sharded.out");
    ASSERT_FALSE(sharded.empty()) << "see " << dir / "sharded.out.log";
    EXPECT_TRUE(a.alive());
    EXPECT_TRUE(b->alive());
  }

  // Each shard stored exactly its regions of every submap, and published tiles of its regions only.
  const Store store_a(dir / "a.db"), store_b(dir / "b.db");
  for (const auto& robot : submaps)
    for (const auto& s : robot) {
      const auto regions = grid.regions_covering(server::world_points(s));
      for (const auto& [self, store] : {std::pair{"a", &store_a}, std::pair{"b", &store_b}}) {
        std::vector<RegionKey> mine;
        for (const auto& r : regions)
          if (shards.owner(r) == self) mine.push_back(r);
        EXPECT_EQ(store->has_submap(s.robot_id, s.sequence), !mine.empty()) << self;
        EXPECT_EQ(store->regions_of(s.robot_id, s.sequence), mine) << self << " " << s.robot_id << "/" << s.sequence;
      }
    }
  std::set<RegionKey> union_regions;
  size_t per_shard[2] = {0, 0};
  for (const auto& [i, store] : {std::pair{0, &store_a}, std::pair{1, &store_b}})
    for (const auto& t : store->tiles()) {
      EXPECT_EQ(shards.owner(t.region), i == 0 ? "a" : "b");
      EXPECT_TRUE(union_regions.insert(t.region).second) << "region published by both shards";
      ++per_shard[i];
    }
  EXPECT_GT(per_shard[0], 0u);
  EXPECT_GT(per_shard[1], 0u);
  EXPECT_EQ(union_regions, single_regions[0]);
  // One model, the authority's (a, the first id): b stored what a published.
  ASSERT_TRUE(store_a.latest_model() && store_b.latest_model());
  EXPECT_EQ(store_a.latest_model()->first, store_b.latest_model()->first);
  EXPECT_TRUE(store_a.latest_model()->second == store_b.latest_model()->second);

  // The SDF at the surface points: sharded against single, beside single against single.
  ASSERT_EQ(sharded.size(), single[0].size());
  const Agreement g = agreement(single[0], sharded);
  const Agreement spread = single.size() > 1 ? agreement(single[0], single[1]) : Agreement{};
  std::printf("shards: %zu points, observed %.4f single / %.4f sharded; |sdf| difference median %.4f p90 %.4f "
              "(single vs single: median %.4f p90 %.4f)\n",
              sharded.size(), g.observed_a, g.observed_b, g.median, g.p90, spread.median, spread.p90);
  EXPECT_NEAR(g.observed_b, g.observed_a, 0.005);
  EXPECT_LE(g.median, 0.025);
  EXPECT_LE(g.p90, 0.075);
  fs::remove_all(dir);
}

// A standby per region (shards.replicas 2, docs/scaling.md): both shards hold every region, each serves
// the regions it owns. Shard a is killed (-9) after robot 0's submaps: b takes a's regions over within a
// bounded time, robot 1's submaps are safe with b alone, and a client's versions only ever go up. a comes
// back from its store: b hands it robot 1's submaps, a serves its regions again once it holds them, above
// b's versions; robot 2's submaps reach both. Both stores end with every submap, and the map agrees with
// one server's as in the test above.
TEST(Shards, AStandbyTakesOverAndTheOwnerComesBackWithNothingLost) {
  if (geteuid() != 0) GTEST_SKIP() << "needs root (ip netns)";
  const auto dir = fresh_dir("failover");
  std::vector<std::vector<Submap>> submaps;
  for (int r = 0; r < 3; ++r) submaps.push_back(thinned(r));
  const uint64_t sent = write_points(submaps, dir / "points.txt");
  const auto& truth = oracle(submaps, sent, dir, 1);  // one run: the spread is the test above's
  const ShardMap shards({"a", "b"});
  const RegionGrid grid(40.0, 3.0);
  Lan lan({"shard_a", "shard_b", "robots", "client"});
  if (!lan.made()) GTEST_SKIP() << "cannot make network namespaces, a bridge and veth pairs here";
  const int domain = domain_for(63);
  const std::vector<std::string> common = {"--dds-profile", "lan", "--set", "shards.ids=a,b", "--set",
                                           "shards.replicas=2", "--set", "shards.liveliness_s=3"};
  auto args_a = server_args(common), args_b = server_args(common);
  args_a.insert(args_a.end(), {"--set", "server.id=a"});
  args_b.insert(args_b.end(), {"--set", "server.id=b"});
  auto a = std::make_unique<ServerProcess>(dir / "a.db", "fastdds", domain, args_a, dir / "a.log", lan.ns("shard_a"));
  ServerProcess b(dir / "b.db", "cyclonedds", domain, args_b, dir / "b.log", lan.ns("shard_b"));

  // The client: a follower in its own namespace, watched every 50 ms: no region's version ever goes down.
  std::unique_ptr<transport::Participant> client_p;
  {
    InNamespace in(lan.ns("client"));
    ASSERT_TRUE(in.entered());
    client_p = lan_participant(transport::Vendor::cyclonedds, domain);
  }
  client::TileFollower follower(*client_p, grid);
  auto statuses = client_p->create_reader<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos());
  std::mutex held_mutex;
  std::map<RegionKey, uint64_t> held;  // the highest version the follower held
  std::vector<std::string> regressions;
  std::optional<std::chrono::steady_clock::time_point> killed;  // guarded by held_mutex
  std::map<RegionKey, double> changed_after_kill;               // seconds after the kill of a region's first new version
  std::atomic<bool> stop{false};
  std::thread watcher([&] {
    while (!stop) {
      const auto snap = follower.tiles().snapshot();
      std::lock_guard lock(held_mutex);
      for (const auto& [region, tile] : *snap) {
        uint64_t& h = held[region];
        if (tile.tile_version < h)
          regressions.push_back("(" + std::to_string(region.x) + "," + std::to_string(region.y) + ") v" +
                                std::to_string(h) + " -> v" + std::to_string(tile.tile_version));
        if (tile.tile_version > h && killed && !changed_after_kill.count(region))
          changed_after_kill[region] =
              std::chrono::duration<double>(std::chrono::steady_clock::now() - *killed).count();
        h = std::max(h, tile.tile_version);
      }
      std::this_thread::sleep_for(50ms);
    }
  });
  struct Join {
    std::atomic<bool>& stop;
    std::thread& t;
    ~Join() {
      stop = true;
      t.join();
    }
  } join{stop, watcher};
  const auto held_version = [&](const RegionKey& r) {
    std::lock_guard lock(held_mutex);
    const auto it = held.find(r);
    return it == held.end() ? uint64_t{0} : it->second;
  };

  InNamespace robots_ns(lan.ns("robots"));
  ASSERT_TRUE(robots_ns.entered());
  auto p = lan_participant(transport::Vendor::fastdds, domain);
  const auto publish = [&](int robot) {
    client::SubmapPublisher pub(*p, "robot_" + std::to_string(robot));
    for (const auto& s : submaps[static_cast<size_t>(robot)]) pub.publish(s);
    const bool answered = pub.wait_all_answered(120s);
    return answered ? pub.stats().accepted + pub.stats().duplicate : 0;
  };
  // Both shards up and caught up (they have heard each other) before the first submap.
  std::map<std::string, msg::ServerStatus> last;
  for (int i = 0; i < 600 && !(last.count("a") && last["a"].caught_up && last.count("b") && last["b"].caught_up); ++i) {
    while (auto st = statuses.take()) last[st->server_id] = *st;
    std::this_thread::sleep_for(100ms);
  }
  ASSERT_TRUE(last.count("a") && last["a"].caught_up && last.count("b") && last["b"].caught_up) << "logs in " << dir;
  ASSERT_EQ(publish(0), submaps[0].size()) << "logs in " << dir;
  // The regions robot 1's submaps feed that a owns: b must take them over.
  std::set<RegionKey> taken;
  for (const auto& s : submaps[1])
    for (const auto& r : grid.regions_covering(server::world_points(s)))
      if (shards.owner(r) == "a") taken.insert(r);
  ASSERT_FALSE(taken.empty());
  a->stop(SIGKILL);
  a.reset();
  {
    std::lock_guard lock(held_mutex);
    killed = std::chrono::steady_clock::now();
  }
  ASSERT_EQ(publish(1), submaps[1].size()) << "robot 1's submaps were not safe with b alone; logs in " << dir;
  // b serves a's regions: each taken region that gets a map shows a new version within the bound. (A
  // region only the margin of robot 1's scans reaches may get no map at all.)
  const auto all_changed = [&] {
    std::lock_guard lock(held_mutex);
    for (const auto& r : taken)
      if (held.count(r) && !changed_after_kill.count(r)) return false;
    return true;
  };
  while (!all_changed() && std::chrono::steady_clock::now() - *killed < 20s) std::this_thread::sleep_for(100ms);
  std::this_thread::sleep_for(1s);  // a region whose first tile is still on its way
  double takeover_s = 0;
  size_t taken_over = 0;
  {
    std::lock_guard lock(held_mutex);
    for (const auto& r : taken) {
      if (!held.count(r)) continue;
      const auto it = changed_after_kill.find(r);
      ASSERT_NE(it, changed_after_kill.end()) << "b did not publish a's region " << r.x << "," << r.y << "; logs in " << dir;
      takeover_s = std::max(takeover_s, it->second);
      ++taken_over;
    }
  }
  ASSERT_GT(taken_over, 0u) << "no region of a's that robot 1 reached has a map; logs in " << dir;
  EXPECT_LT(takeover_s, 20.0) << "liveliness 3 s, then b's first update of each";
  // b took robot 1's submaps alone and holds them for a (every region has both shards as holders).
  last.clear();
  std::string pending_for_a;
  for (int i = 0; i < 100 && pending_for_a.empty(); ++i) {
    while (auto st = statuses.take()) last[st->server_id] = *st;
    if (last.count("b")) pending_for_a = last["b"].handoffs;
    std::this_thread::sleep_for(100ms);
  }
  EXPECT_EQ(pending_for_a, "a:" + std::to_string(submaps[1].size()));

  // a comes back: it is caught up once b has handed it robot 1's submaps, and serves again.
  a = std::make_unique<ServerProcess>(dir / "a.db", "fastdds", domain, args_a, dir / "a.log", lan.ns("shard_a"));
  const auto back = std::chrono::steady_clock::now();
  double caught_up_s = -1;
  last.clear();
  while (std::chrono::steady_clock::now() - back < 90s) {
    while (auto st = statuses.take()) last[st->server_id] = *st;
    if (last.count("a") && last.count("b") && last["a"].caught_up && last["b"].handoffs.empty() &&
        std::chrono::steady_clock::now() - back > 4s) {
      caught_up_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - back).count();
      break;
    }
    std::this_thread::sleep_for(100ms);
  }
  ASSERT_GE(caught_up_s, 0) << "a did not catch up; logs in " << dir;
  ASSERT_EQ(publish(2), submaps[2].size()) << "logs in " << dir;

  const auto answers = query(dir / "points.txt", "cyclonedds", domain, lan.ns("client"), dir / "failover.out");
  ASSERT_FALSE(answers.empty()) << "see " << dir / "failover.out.log";
  EXPECT_TRUE(a->alive());
  EXPECT_TRUE(b.alive());
  a->stop(SIGTERM);
  b.stop(SIGTERM);
  {
    std::lock_guard lock(held_mutex);
    EXPECT_TRUE(regressions.empty()) << regressions.size() << " regressions, the first " << regressions.front();
  }
  EXPECT_EQ(follower.stats().tiles_rejected, 0u) << follower.stats().last_error;
  // Both stores hold every submap (every region has both shards as holders), and each shard's stored tiles
  // are of regions it served.
  const Store store_a(dir / "a.db"), store_b(dir / "b.db");
  for (const auto& robot : submaps)
    for (const auto& s : robot) {
      EXPECT_TRUE(store_a.has_submap(s.robot_id, s.sequence)) << "a lacks " << s.robot_id << "/" << s.sequence;
      EXPECT_TRUE(store_b.has_submap(s.robot_id, s.sequence)) << "b lacks " << s.robot_id << "/" << s.sequence;
    }
  EXPECT_TRUE(store_b.handoff_counts().empty());
  // The final version of each region is its owner's: a's stored version of its regions is the client's.
  for (const auto& t : store_a.tiles())
    if (shards.owner(t.region) == "a") {
      EXPECT_EQ(held_version(t.region), t.tile_version) << t.region.x << "," << t.region.y;
    }
  const Agreement g = agreement(truth.single[0], answers);
  const Agreement spread = truth.single.size() > 1 ? agreement(truth.single[0], truth.single[1]) : Agreement{};
  std::printf("failover: b took a's %zu regions over, the last %.1f s after the kill; a caught up %.1f s after its restart; "
              "observed %.4f single / %.4f failover; |sdf| difference median %.4f p90 %.4f (single vs single: "
              "median %.4f p90 %.4f)\n",
              taken_over, takeover_s, caught_up_s, g.observed_a, g.observed_b, g.median, g.p90, spread.median,
              spread.p90);
  EXPECT_NEAR(g.observed_b, g.observed_a, 0.005);
  EXPECT_LE(g.median, 0.025);
  EXPECT_LE(g.p90, 0.075);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace dnmap
