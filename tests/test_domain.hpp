#pragma once
// DDS domains for the tests: a domain belongs to one process at a time, so two test processes under
// `ctest -j`, the suites of two clones and a demo (deploy/demo.sh takes its domain the same way) never
// meet on one. Hashing the pid into a range did not hold: a test of one process once had its submaps
// acknowledged by another process's server on the same domain, and saw none of them itself.
//
// A domain is held by an flock on /tmp/dnmap-dds-domains/<domain>.lock, from the first call that takes it
// until the process ends (the descriptor is inherited by the processes a test starts, so a server a test
// left running still holds its domain). The fixed domains of the script tests (210..230) are outside.
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <filesystem>
#include <map>
#include <mutex>
#include <stdexcept>
#include <string>

namespace dnmap::dds_test {

inline constexpr int kFirst = 20, kLast = 209;

// A free domain of [kFirst, kLast], this process's own from now on; the same `salt` gives the same domain,
// another salt another one.
inline int reserve_domain(int salt = 0) {
  static std::mutex mutex;
  static std::map<int, int> held;  // salt -> domain
  const std::lock_guard<std::mutex> lock(mutex);
  if (const auto it = held.find(salt); it != held.end()) return it->second;
  const std::filesystem::path dir = "/tmp/dnmap-dds-domains";
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  // From a place of this pid's, so that back-to-back tests do not all reuse the same domain.
  const int span = kLast - kFirst + 1;
  for (int i = 0; i < span; ++i) {
    const int d = kFirst + static_cast<int>((::getpid() + i) % span);
    const std::string file = (dir / (std::to_string(d) + ".lock")).string();
    const int fd = ::open(file.c_str(), O_RDWR | O_CREAT, 0666);
    if (fd < 0) continue;
    if (::flock(fd, LOCK_EX | LOCK_NB) == 0) {  // kept open: the lock lasts as long as the process
      held[salt] = d;
      return d;
    }
    ::close(fd);
  }
  throw std::runtime_error("no free DDS test domain in [20, 209] (/tmp/dnmap-dds-domains)");
}

}  // namespace dnmap::dds_test
