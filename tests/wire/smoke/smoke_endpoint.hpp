// One endpoint per DDS vendor for the foundation smoke test: a writer on one topic, a reader on
// another, over the loopback profiles. Vendor headers stay in the .cpp files (their generated
// headers share file names).
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace dnmap::smoke {

struct Hello {
  int32_t id = 0;
  std::string text;
  std::vector<uint8_t> payload;
};

class Endpoint {
 public:
  virtual ~Endpoint() = default;
  // True once the writer has matched a reader and the reader has matched a writer.
  virtual bool wait_matched(std::chrono::milliseconds timeout) = 0;
  virtual void write(const Hello& sample) = 0;
  virtual std::optional<Hello> take(std::chrono::milliseconds timeout) = 0;
};

// profile_dir holds fastdds-loopback.xml and cyclonedds-loopback.xml; both are loaded explicitly,
// so the endpoints never fall back to the vendors' default network settings.
std::unique_ptr<Endpoint> make_fastdds_endpoint(int domain, const std::string& profile_dir,
                                                const std::string& write_topic,
                                                const std::string& read_topic);
std::unique_ptr<Endpoint> make_cyclone_endpoint(int domain, const std::string& profile_dir,
                                                const std::string& write_topic,
                                                const std::string& read_topic);

}  // namespace dnmap::smoke
