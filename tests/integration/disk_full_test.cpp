// A full disk under a real server: its store on a small tmpfs the test mounts (root; skipped where mounting
// is not permitted). The server stops acknowledging with one clear log line and keeps running, the robots
// keep their submaps and back off, and once the filesystem is grown every submap is acknowledged and is in
// the store bit for bit.
#include <gtest/gtest.h>
#include <sys/mount.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>

#include "dnmap/client/submap_publisher.hpp"
#include "dnmap/server/store.hpp"
#include "process_util.hpp"

namespace dnmap {
namespace {

using namespace itest;
using namespace std::chrono_literals;

std::string read_text(const fs::path& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// Mounted for the test's lifetime.
class SmallDisk {
 public:
  SmallDisk(const fs::path& dir, const std::string& size) : dir_(dir) {
    fs::create_directories(dir);
    mounted_ = ::mount("tmpfs", dir.c_str(), "tmpfs", 0, ("size=" + size + ",mode=0700").c_str()) == 0;
    if (!mounted_) why_ = std::strerror(errno);
  }
  ~SmallDisk() {
    if (mounted_) ::umount2(dir_.c_str(), MNT_DETACH);
  }
  bool mounted() const { return mounted_; }
  const std::string& why() const { return why_; }
  bool grow(const std::string& size) {
    return ::mount("tmpfs", dir_.c_str(), "tmpfs", MS_REMOUNT, ("size=" + size + ",mode=0700").c_str()) == 0;
  }

 private:
  fs::path dir_;
  bool mounted_ = false;
  std::string why_;
};

bool wait_for(const std::function<bool()>& done, std::chrono::seconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!done()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(100ms);
  }
  return true;
}

TEST(ServerDiskFull, StopsAcknowledgingThenEverySubmapLandsWhenSpaceReturns) {
  const auto dir = fresh_dir("disk_full");
  struct Cleanup {
    fs::path dir;
    ~Cleanup() { fs::remove_all(dir); }  // after the unmount below
  } cleanup{dir};
  SmallDisk disk(dir / "disk", "1200k");
  if (!disk.mounted()) GTEST_SKIP() << "cannot mount a tmpfs here (" << disk.why() << "): needs root";
  std::vector<Submap> all;
  for (int r = 0; r < 3; ++r)
    for (auto& s : robot_submaps(r)) all.push_back(std::move(s));
  const int domain = domain_for(15);
  const fs::path log = dir / "server.log";  // not on the small disk
  {
    ServerProcess server(dir / "disk" / "map.db", "fastdds", domain, {}, log);
    auto p = participant("cyclonedds", domain);
    std::map<std::string, std::unique_ptr<client::SubmapPublisher>> robots;
    client::PublisherOptions po;
    po.resend_after = 300ms;
    po.resend_max = 2000ms;
    po.max_in_flight = 64;
    for (int r = 0; r < 3; ++r) {
      const std::string id = "robot_" + std::to_string(r);
      robots[id] = std::make_unique<client::SubmapPublisher>(*p, id, po);
    }
    for (const auto& s : all) robots[s.robot_id]->publish(s);
    const auto answered = [&] {
      uint64_t n = 0;
      for (auto& [id, r] : robots) n += r->stats().accepted + r->stats().duplicate + r->stats().rejected;
      return n;
    };
    ASSERT_TRUE(wait_for([&] { return read_text(log).find("store full:") != std::string::npos; }, 60s))
        << "the store never filled: " << log;
    // Full: nothing more is acknowledged (after the acks already on their way), the robots hold the rest
    // and re-send it, slowly.
    std::this_thread::sleep_for(1s);
    const uint64_t at_full = answered();
    uint64_t resent_before = 0;
    for (auto& [id, r] : robots) resent_before += r->stats().resent;
    std::this_thread::sleep_for(4s);
    EXPECT_TRUE(server.alive());
    EXPECT_LT(at_full, all.size());
    EXPECT_EQ(answered(), at_full) << "acknowledged while the disk was full";
    size_t held = 0, resent = 0;
    for (auto& [id, r] : robots) {
      held += r->stats().in_flight;
      resent += r->stats().resent;
      EXPECT_EQ(r->stats().rejected, 0u) << id;
    }
    EXPECT_EQ(held + answered(), all.size());
    // Without back-off each held submap would be re-sent every 0.3 s: 13 times in 4 s.
    EXPECT_LT(resent - resent_before, held * 6) << held << " submaps held";
    const std::string text = read_text(log);
    size_t lines = 0;
    for (size_t at = 0; (at = text.find("store full:", at)) != std::string::npos; ++at) ++lines;
    // Once per episode (a small transaction may still fit and end one), not once per copy.
    EXPECT_GE(lines, 1u);
    EXPECT_LT(lines, resent - resent_before) << "the full disk is reported per copy";

    ASSERT_TRUE(disk.grow("64m"));
    for (auto& [id, r] : robots) ASSERT_TRUE(r->wait_all_answered(60s)) << id << ", server log " << log;
    uint64_t accepted = 0;
    for (auto& [id, r] : robots) {
      accepted += r->stats().accepted + r->stats().duplicate;
      EXPECT_EQ(r->stats().rejected, 0u) << id;
    }
    EXPECT_EQ(accepted, all.size());
    EXPECT_TRUE(server.alive());
    EXPECT_TRUE(wait_for([&] { return read_text(log).find("store has space again") != std::string::npos; }, 10s));
    robots.clear();
    server.stop(SIGTERM);
  }
  server::Store store(dir / "disk" / "map.db");
  EXPECT_EQ(store.submap_count(), all.size());
  for (const auto& s : all) {
    const auto got = store.get_submap(s.robot_id, s.sequence);
    ASSERT_TRUE(got) << s.robot_id << "#" << s.sequence;
    EXPECT_EQ(got->points, s.points) << s.robot_id << "#" << s.sequence;
    EXPECT_EQ(got->position, s.position);
  }
}

}  // namespace
}  // namespace dnmap
