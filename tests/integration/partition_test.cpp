// A broken link: a dnmap-server in one network namespace, three robots and a tile follower (this test's
// process, on the other vendor) in another, for both pairings (server on Fast DDS, robots on Cyclone DDS,
// and the reverse), joined by a veth pair and the shipped LAN profiles
// (multicast discovery on the link). The link is cut for 30 s while two robots keep submitting, then
// restored: every submap is acknowledged and stored, the follower ends on the server's final tiles bit for
// bit, and the re-sends during the cut back off exponentially with jitter, measured on every copy the
// robots wrote (a reader of the submap topic beside them). Needs root (ip netns); skipped without.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <map>
#include <mutex>
#include <thread>

#include "dnmap/transport/submap_link.hpp"
#include "process_util.hpp"
#include "tile_compare.hpp"

namespace dnmap {
namespace {

using namespace itest;
using Clock = std::chrono::steady_clock;

constexpr auto kCut = 30s;
constexpr auto kResendAfter = 1000ms;
constexpr auto kResendMax = 8000ms;
constexpr double kJitter = 0.5;

bool run(const std::string& command) {
  return std::system((command + " >/dev/null 2>&1").c_str()) == 0;
}

// Two namespaces of this test's own joined by a veth pair, 192.0.2.1 (server side) and 192.0.2.2, with the
// multicast route discovery needs; removed again by the destructor.
class VethLink {
 public:
  VethLink()
      : a_("dnmap_part_a_" + std::to_string(getpid())), b_("dnmap_part_b_" + std::to_string(getpid())) {
    va_ = "vpa" + std::to_string(getpid());
    vb_ = "vpb" + std::to_string(getpid());
    if (!run("ip netns add " + a_)) return;
    made_ = run("ip netns add " + b_) &&
            run("ip link add " + va_ + " netns " + a_ + " type veth peer name " + vb_ + " netns " + b_) &&
            configure(a_, va_, "192.0.2.1") && configure(b_, vb_, "192.0.2.2");
  }
  ~VethLink() {
    run("ip netns del " + a_);
    run("ip netns del " + b_);
  }
  bool made() const { return made_; }
  const std::string& server_side() const { return a_; }
  const std::string& robot_side() const { return b_; }
  // Both ends down: every packet is refused at once (no route), as on a link that drops them. Down at one
  // end only, the other loses its carrier and its packets queue behind the stopped device until the
  // sockets' buffers are full: then the vendors' sends block (docs/operations.md, "Lossy and broken links").
  bool cut() {
    return run("ip -n " + a_ + " link set " + va_ + " down") &&
           run("ip -n " + b_ + " link set " + vb_ + " down");
  }
  // Up again; the multicast routes went with the link and come back by hand.
  bool restore() {
    return run("ip -n " + a_ + " link set " + va_ + " up") &&
           run("ip -n " + b_ + " link set " + vb_ + " up") &&
           run("ip -n " + a_ + " route replace 224.0.0.0/4 dev " + va_) &&
           run("ip -n " + b_ + " route replace 224.0.0.0/4 dev " + vb_);
  }

 private:
  static bool configure(const std::string& ns, const std::string& dev, const std::string& addr) {
    return run("ip -n " + ns + " link set lo up") &&
           run("ip -n " + ns + " addr add " + addr + "/24 dev " + dev) &&
           run("ip -n " + ns + " link set " + dev + " up multicast on") &&
           run("ip -n " + ns + " route replace 224.0.0.0/4 dev " + dev);
  }
  std::string a_, b_, va_, vb_;
  bool made_ = false;
};

// The re-sends that delay k (0: after the first send) allows: [d, d * (1 + jitter)) for
// d = min(resend_max, resend_after * 2^k).
double nominal_delay_s(size_t k) {
  const double d = std::chrono::duration<double>(kResendAfter).count() * std::ldexp(1.0, static_cast<int>(k));
  return std::min(d, std::chrono::duration<double>(kResendMax).count());
}

// How many re-sends a submap pending for `t` seconds gets at least (every delay at its longest) and at
// most (every delay at its shortest).
size_t resends_within(double t, bool at_most) {
  size_t n = 0;
  double elapsed = 0;
  for (;;) {
    elapsed += nominal_delay_s(n) * (at_most ? 1.0 : 1.0 + kJitter);
    if (elapsed > t) return n;
    ++n;
  }
}

std::vector<Submap> thinned(int robot) {
  std::vector<Submap> out = robot_submaps(robot);
  for (auto& s : out) {  // every 4th point: the test is about delivery, and this keeps it quick
    std::vector<Vec3f> kept;
    for (size_t i = 0; i < s.points.size(); i += 4) kept.push_back(s.points[i]);
    s.points = std::move(kept);
  }
  return out;
}

// The server on one vendor, the robots and the follower on the other: both pairings.
struct Sides {
  std::string server;
  transport::Vendor robots;
};

class Partition : public testing::TestWithParam<Sides> {};

TEST_P(Partition, ThirtySecondsCutThenEverySubmapArrivesAndTheFollowerCatchesUp) {
  if (geteuid() != 0) GTEST_SKIP() << "needs root (ip netns)";
  VethLink link;
  if (!link.made()) GTEST_SKIP() << "cannot make network namespaces and a veth pair here";
  const auto dir = fresh_dir("partition_" + GetParam().server);
  const int domain = domain_for(GetParam().server == "fastdds" ? 43 : 44);
  std::vector<std::vector<Submap>> submaps;
  for (int r = 0; r < 3; ++r) submaps.push_back(thinned(r));  // before entering the namespace (dnmap sim)

  ServerProcess server(dir / "map.db", GetParam().server, domain, {"--dds-profile", "lan"}, {}, link.server_side());
  const int home = ::open("/proc/self/ns/net", O_RDONLY | O_CLOEXEC);
  ASSERT_GE(home, 0);
  ASSERT_TRUE(enter_netns(link.robot_side()));
  struct Home {
    int fd;
    ~Home() {
      if (::setns(fd, CLONE_NEWNET) != 0) std::abort();  // the rest of the process must not stay inside
      ::close(fd);
    }
  } go_home{home};

  auto p = lan_participant(GetParam().robots, domain);
  auto follower = std::make_unique<client::TileFollower>(*p, RegionGrid(40.0, 0.0));
  // Every copy the robots write, as it is written (local delivery): the re-sends' own timeline.
  transport::TopicQos sniff = transport::submap_qos();
  sniff.durability = transport::Durability::volatile_;
  sniff.keep_all = true;
  sniff.max_samples = 4096;
  auto copies_reader = p->create_reader<Submap>(transport::kSubmapTopic, sniff);
  const auto start = Clock::now();
  const auto now_s = [&] { return std::chrono::duration<double>(Clock::now() - start).count(); };
  std::mutex copies_mutex;
  std::map<std::pair<std::string, uint64_t>, std::vector<double>> copies;  // seconds since start
  std::atomic<bool> stop{false};
  std::thread sniffer([&] {  // a thread of its own, so a robot's blocked write does not delay the times
    while (!stop)
      if (auto s = copies_reader.take(100ms)) {
        std::lock_guard lock(copies_mutex);
        copies[{s->robot_id, s->sequence}].push_back(now_s());
      }
  });
  struct StopSniffer {
    std::atomic<bool>& stop;
    std::thread& thread;
    ~StopSniffer() {
      stop = true;
      thread.join();
    }
  } stop_sniffer{stop, sniffer};
  std::vector<std::unique_ptr<transport::SubmapSender>> robots;
  for (int r = 0; r < 3; ++r)
    robots.push_back(std::make_unique<transport::SubmapSender>(
        *p, "robot_" + std::to_string(r),
        transport::SubmapSenderConfig{kResendAfter, 64, kResendMax, kJitter}));
  // Intervals in which the robots' writes blocked (Cyclone holds a writer whose reliable reader stopped
  // acknowledging, until it declares the reader's participant gone): re-sends cannot leave then.
  std::vector<std::pair<double, double>> blocked;
  const auto timed = [&](const auto& call) {
    const double t0 = now_s();
    call();
    if (const double t1 = now_s(); t1 - t0 > 0.05) blocked.emplace_back(t0, t1);
  };
  const auto stalled = [&](double a, double b) {
    double s = 0;
    for (const auto& [t0, t1] : blocked) s += std::max(0.0, std::min(b, t1) - std::max(a, t0));
    return s;
  };
  const auto pump = [&] {
    for (auto& r : robots) timed([&] { r->poll(); });
    std::this_thread::sleep_for(5ms);
  };
  const auto pending = [&] {
    size_t n = 0;
    for (auto& r : robots) n += r->pending();
    return n;
  };
  const auto pump_until_delivered = [&](std::chrono::seconds limit) {
    const auto until = Clock::now() + limit;
    while (pending() > 0 && Clock::now() < until) pump();
    return pending() == 0;
  };

  // Connected: robot 0's submaps, all answered (discovery across the link first).
  for (auto& s : submaps[0]) robots[0]->submit(s);
  ASSERT_TRUE(pump_until_delivered(90s)) << "before the cut; server log: " << (dir / "server.log");
  uint64_t resends_before = 0;
  for (auto& r : robots) resends_before += r->resends();

  // Cut for 30 s; robots 1 and 2 submit one submap a second for the first 12 s of it.
  ASSERT_TRUE(link.cut());
  const double cut_at = now_s();
  std::map<std::pair<std::string, uint64_t>, double> submitted_at;
  for (size_t i = 0; i < 12; ++i) {
    auto& robot = robots[1 + i % 2];
    uint64_t seq = 0;
    timed([&] { seq = robot->submit(submaps[1 + i % 2][i / 2]); });
    submitted_at[{robot->robot_id(), seq}] = now_s();
    const double next = cut_at + static_cast<double>(i + 1);
    while (now_s() < next) pump();
  }
  while (now_s() < cut_at + std::chrono::duration<double>(kCut).count()) pump();
  uint64_t resends_cut = 0;
  for (auto& r : robots) resends_cut += r->resends();
  resends_cut -= resends_before;
  EXPECT_EQ(pending(), 12u) << "answers crossed a cut link";
  ASSERT_TRUE(link.restore());
  const double restored_at = now_s();
  ASSERT_TRUE(pump_until_delivered(120s)) << "after the cut; server log: " << (dir / "server.log");
  const double delivered_after = now_s() - restored_at;

  // Every submap is stored.
  server::Store store(dir / "map.db");
  for (int r = 0; r < 3; ++r)
    for (size_t i = 0; i < (r == 0 ? submaps[0].size() : 6); ++i)
      EXPECT_TRUE(store.has_submap("robot_" + std::to_string(r), i)) << "robot_" << r << " #" << i;

  // The re-sends during the cut, copy by copy: gap k lies in [d_k, d_k * (1 + jitter)) (plus the polling
  // period and the time writes were blocked), d_k doubling from resend_after up to resend_max; the jitter
  // spreads the gaps no block stretched uniformly over [0, jitter).
  const double slack = 0.1;
  std::vector<double> stretch;  // gap / d_k - 1
  size_t copies_in_cut = 0, fixed_period = 0, at_least = 0, at_most = 0;
  double blocked_s = 0;
  for (const auto& [t0, t1] : blocked) blocked_s += t1 - t0;
  auto seen = [&] {
    std::lock_guard lock(copies_mutex);
    return copies;
  }();
  for (const auto& [key, t0] : submitted_at) {
    const auto& c = seen[key];
    ASSERT_FALSE(c.empty()) << key.first << " #" << key.second << ": its first write was not seen";
    const double pending_for = restored_at - t0;
    at_least += resends_within(pending_for - stalled(t0, restored_at) - slack, false);
    at_most += resends_within(pending_for + slack, true);
    fixed_period += static_cast<size_t>(pending_for / std::chrono::duration<double>(kResendAfter).count());
    for (size_t k = 0; k + 1 < c.size() && c[k + 1] < restored_at; ++k) {
      ++copies_in_cut;
      const double gap = c[k + 1] - c[k], d = nominal_delay_s(k), held = stalled(c[k], c[k + 1]);
      EXPECT_GE(gap, d - 0.01) << key.first << " #" << key.second << " re-send " << k + 1;
      EXPECT_LT(gap, d * (1 + kJitter) + slack + held)
          << key.first << " #" << key.second << " re-send " << k + 1;
      if (held == 0) stretch.push_back(gap / d - 1);
    }
  }
  EXPECT_EQ(copies_in_cut, resends_cut) << "the copies seen are the re-sends counted";
  EXPECT_GE(resends_cut, at_least);
  EXPECT_LE(resends_cut, at_most);
  double lo = 0, hi = 0, mean = 0;
  if (!stretch.empty()) {
    const auto [min_at, max_at] = std::minmax_element(stretch.begin(), stretch.end());
    lo = *min_at;
    hi = *max_at;
    for (double x : stretch) mean += x / static_cast<double>(stretch.size());
  }
  std::printf(
      "partition: %.0f s cut, 12 submaps submitted during it, %llu re-sent during it (backoff bounds "
      "%zu-%zu; a fixed %lld ms period: %zu), writes blocked %.1f s of it; gaps no block stretched: %zu, "
      "stretch %.2f-%.2f, mean %.2f\n",
      std::chrono::duration<double>(kCut).count(), static_cast<unsigned long long>(resends_cut), at_least,
      at_most, static_cast<long long>(kResendAfter.count()), fixed_period, blocked_s, stretch.size(), lo, hi,
      mean);
  // Uniform stretches over [0, 0.5): with 8 or more, a range below 0.15 or a mean off by 0.15 is rarer
  // than 1 in 300.
  ASSERT_GE(stretch.size(), 8u);
  EXPECT_GT(hi - lo, 0.15) << "re-send delays are not spread by the jitter";
  EXPECT_NEAR(mean, kJitter / 2, 0.15) << "the jitter is not uniform over [0, " << kJitter << ")";

  // The follower catches up with the server's final tiles.
  for (int i = 0; i < 1800 && !(store.dirty_regions().empty() && !store.tiles().empty()); ++i)
    std::this_thread::sleep_for(100ms);
  ASSERT_TRUE(store.dirty_regions().empty()) << "server log: " << (dir / "server.log");
  std::string why;
  size_t tiles = 0;
  for (int i = 0; i < 1200 && (tiles = identical_tiles(*follower, store, why)) == 0; ++i)
    std::this_thread::sleep_for(100ms);
  ASSERT_GT(tiles, 0u) << "the follower did not catch up: " << why;
  const double caught_up_after = now_s() - restored_at;
  std::printf(
      "partition: every submap acknowledged %.1f s after the restore, %zu tiles identical to the "
      "server's after %.1f s\n",
      delivered_after, tiles, caught_up_after);
  robots.clear();
  follower.reset();
  p.reset();
  server.stop(SIGTERM);
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Vendors, Partition,
                         testing::Values(Sides{"fastdds", transport::Vendor::cyclonedds},
                                         Sides{"cyclonedds", transport::Vendor::fastdds}),
                         [](const testing::TestParamInfo<Sides>& p) { return p.param.server + "_server"; });

}  // namespace
}  // namespace dnmap
