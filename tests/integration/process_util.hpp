#pragma once
// What the multi-process tests share: a small simulated city (made once per test binary), its robots'
// submaps, a dnmap-server child process on a DDS domain of the test's own, participants on the loopback
// profiles, fresh folders.
#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <thread>

#include "../test_domain.hpp"
#include "dnmap/dataset.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap::itest {


using namespace std::chrono_literals;
namespace fs = std::filesystem;

inline const fs::path kBin = DNMAP_BINARY_DIR;

// This process's own domain for `salt` (../test_domain.hpp).
inline int domain_for(int salt) {
  return dds_test::reserve_domain(salt);
}

// One small simulated city, shared by the tests of this binary.
inline const fs::path& city() {
  static const fs::path dir = [] {
    fs::path d = fs::temp_directory_path() / ("dnmap_itest_city_" + std::to_string(getpid()));
    fs::remove_all(d);
    const std::string cmd = (kBin / "core/dnmap").string() + " sim --out " + d.string() +
                            " --robots 3 --scans 6 --beams 32 --columns 512 --blocks 2 --seed 3 > /dev/null";
    if (std::system(cmd.c_str()) != 0) throw std::runtime_error("dnmap sim failed: " + cmd);
    return d;
  }();
  return dir;
}

inline std::vector<Submap> robot_submaps(int robot) {
  const Dataset data = Dataset::open(city() / ("robot_" + std::to_string(robot)));
  std::vector<Submap> out;
  for (size_t i = 0; i < data.size(); ++i) {
    const Scan scan = data.load(i);
    Submap s;
    s.robot_id = "robot_" + std::to_string(robot);
    s.sequence = static_cast<uint64_t>(data.frame_index(i));
    s.stamp = 100.0 + static_cast<double>(i);
    s.frame_id = "lidar";
    s.position = scan.pose.translation();
    s.orientation = Eigen::Quaterniond(scan.pose.linear());
    s.points = scan.points;
    out.push_back(std::move(s));
  }
  return out;
}

// Moves the calling thread (and the threads it starts later) into the network namespace `name`
// (/var/run/netns/NAME, made by `ip netns add`); false when it cannot.
inline bool enter_netns(const std::string& name) {
  const int fd = ::open(("/var/run/netns/" + name).c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool ok = ::setns(fd, CLONE_NEWNET) == 0;
  ::close(fd);
  return ok;
}

class ServerProcess {
 public:
  // The server's stderr goes to `log`, by default server.log beside the store. With `netns` it runs in
  // that network namespace, without the loopback profiles' variables (pass its --dds-profile in `extra`).
  ServerProcess(const fs::path& store, const std::string& vendor, int domain,
                std::vector<std::string> extra = {}, const fs::path& log_file = {},
                const std::string& netns = {}) {
    pid_ = ::fork();
    if (pid_ == 0) {
      const std::string exe = (kBin / "server/dnmap-server").string();
      const std::string log = (log_file.empty() ? store.parent_path() / "server.log" : log_file).string();
      if (!std::freopen(log.c_str(), "a", stderr)) ::_exit(126);
      if (!netns.empty()) {
        if (!enter_netns(netns)) ::_exit(125);
        ::unsetenv("FASTRTPS_DEFAULT_PROFILES_FILE");
        ::unsetenv("CYCLONEDDS_URI");
      }
      const std::string d = std::to_string(domain);
      std::vector<std::string> a = {exe,
                                    "--store",
                                    store.string(),
                                    "--vendor",
                                    vendor,
                                    "--domain",
                                    d,
                                    "--set",
                                    "bootstrap.mode=joint",  // these tests cover the joint bootstrap
                                    "--set",
                                    "bootstrap.submaps=3",
                                    "--set",
                                    "bootstrap.iterations=150",
                                    "--set",
                                    "update.iterations=20",
                                    "--set",
                                    "update.refine_iterations=0",
                                    "--set",
                                    "regions.size=40",
                                    "--set",
                                    "server.status_period=0.5",
                                    "--set",
                                    "train.batch=2048"};
      a.insert(a.end(), extra.begin(), extra.end());
      std::vector<char*> argv;
      for (auto& s : a) argv.push_back(s.data());
      argv.push_back(nullptr);
      ::execv(exe.c_str(), argv.data());
      ::_exit(127);
    }
  }
  ~ServerProcess() { stop(SIGTERM); }
  void stop(int sig) {
    if (pid_ <= 0) return;
    ::kill(pid_, sig);
    int status = 0;
    for (int i = 0; i < 200 && ::waitpid(pid_, &status, WNOHANG) == 0; ++i) std::this_thread::sleep_for(50ms);
    if (::waitpid(pid_, &status, WNOHANG) == 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, &status, 0);
    }
    pid_ = -1;
  }
  bool alive() const { return pid_ > 0 && ::kill(pid_, 0) == 0; }

 private:
  pid_t pid_ = -1;
};

inline std::unique_ptr<transport::Participant> participant(const std::string& vendor, int domain) {
  return transport::Participant::create(
      transport::loopback_config(transport::parse_vendor(vendor), domain, DNMAP_DDS_PROFILE_DIR));
}

// A participant on the shipped LAN profile of `vendor` (deploy/dds/*-lan.xml), for a thread inside one of a
// test's network namespaces.
inline std::unique_ptr<transport::Participant> lan_participant(transport::Vendor vendor, int domain) {
  transport::ParticipantConfig config;
  config.vendor = vendor;
  config.domain_id = domain;
  if (vendor == transport::Vendor::cyclonedds) {
    config.profile_file = std::string(DNMAP_DDS_PROFILE_DIR) + "/cyclonedds-lan.xml";
  } else {
    config.profile_file = std::string(DNMAP_DDS_PROFILE_DIR) + "/fastdds-lan.xml";
    config.fastdds_profile = "lan";
  }
  return transport::Participant::create(config);
}

inline fs::path fresh_dir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("dnmap_itest_" + name + "_" + std::to_string(getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

}  // namespace dnmap::itest
