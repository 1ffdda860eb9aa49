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
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "dnmap/client/submap_publisher.hpp"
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

TEST(Shards, TwoShardsOnTwoHostsServeTheMapOneServerWould) {
  if (geteuid() != 0) GTEST_SKIP() << "needs root (ip netns)";
  const auto dir = fresh_dir("shards");
  std::vector<std::vector<Submap>> submaps;
  for (int r = 0; r < 3; ++r) submaps.push_back(thinned(r));  // before any namespace (dnmap sim runs here)
  uint64_t sent = 0;
  {
    std::ofstream points(dir / "points.txt");
    for (const auto& robot : submaps)
      for (const auto& s : robot) {
        ++sent;
        const auto world = server::world_points(s);
        for (size_t i = 0; i < world.size(); i += 97) points << world[i].x() << " " << world[i].y() << " " << world[i].z() << "\n";
      }
  }
  const ShardMap shards({"a", "b"});
  const RegionGrid grid(40.0, 3.0);  // ServerProcess's regions.size, the default margin

  // The oracle: one server alone, twice (the spread between two runs of the same server).
  std::vector<std::vector<Answer>> single;
  std::vector<std::set<RegionKey>> single_regions;
  for (int run_index = 0; run_index < 2; ++run_index) {
    const int domain = domain_for(60 + run_index);
    const auto store = dir / ("single" + std::to_string(run_index) + ".db");
    {
      ServerProcess server(store, "fastdds", domain, server_args({}), dir / ("single" + std::to_string(run_index) + ".log"));
      auto p = participant("cyclonedds", domain);
      ASSERT_EQ(publish_all(*p, submaps), sent);
      single.push_back(query(dir / "points.txt", "cyclonedds", domain, "", dir / ("single" + std::to_string(run_index) + ".out")));
      ASSERT_FALSE(single.back().empty()) << "see " << dir;
    }
    std::set<RegionKey> regions;
    for (const auto& t : Store(store).tiles()) regions.insert(t.region);
    single_regions.push_back(regions);
  }
  ASSERT_EQ(single_regions[0], single_regions[1]);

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
      transport::ParticipantConfig config;
      config.vendor = transport::Vendor::fastdds;
      config.domain_id = domain;
      config.profile_file = std::string(DNMAP_DDS_PROFILE_DIR) + "/fastdds-lan.xml";
      config.fastdds_profile = "lan";
      auto p = transport::Participant::create(config);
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
  ASSERT_EQ(single[1].size(), single[0].size());
  std::vector<double> spread, gap;
  size_t observed_single = 0, observed_sharded = 0;
  for (size_t i = 0; i < sharded.size(); ++i) {
    observed_single += single[0][i].observed;
    observed_sharded += sharded[i].observed;
    if (single[0][i].observed && single[1][i].observed) spread.push_back(std::abs(single[0][i].sdf - single[1][i].sdf));
    if (single[0][i].observed && sharded[i].observed) gap.push_back(std::abs(single[0][i].sdf - sharded[i].sdf));
  }
  const double n = static_cast<double>(sharded.size());
  std::printf("shards: %zu points, observed %.4f single / %.4f sharded; |sdf| difference median %.4f p90 %.4f "
              "(single vs single: median %.4f p90 %.4f)\n",
              sharded.size(), observed_single / n, observed_sharded / n, quantile(gap, 0.5), quantile(gap, 0.9),
              quantile(spread, 0.5), quantile(spread, 0.9));
  EXPECT_NEAR(observed_sharded / n, observed_single / n, 0.005);
  EXPECT_LE(quantile(gap, 0.5), 0.02);
  EXPECT_LE(quantile(gap, 0.9), 0.06);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace dnmap
