#pragma once
// Shared by the wire tests: deterministic samples, vendor pairs, the participants of the binary.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "../test_domain.hpp"
#include "dnmap/submap.hpp"
#include "dnmap/transport/messages.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap::wiretest {

// This process's own domain (../test_domain.hpp): concurrent test runs do not cross-talk.
inline int test_domain() {
  return dds_test::reserve_domain();
}

// Pseudo-random bytes (splitmix64) so that a shifted or truncated copy cannot match by chance.
inline std::vector<uint8_t> pattern_bytes(size_t n, uint64_t seed) {
  std::vector<uint8_t> out(n);
  uint64_t x = seed * 0x9E3779B97F4A7C15ull + 1;
  for (size_t i = 0; i < n; i += 8) {
    uint64_t z = (x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    for (size_t b = 0; b < 8 && i + b < n; ++b) out[i + b] = static_cast<uint8_t>(z >> (8 * b));
  }
  return out;
}

struct Pair {
  transport::Vendor writer;
  transport::Vendor reader;
};

inline std::string pair_name(const testing::TestParamInfo<Pair>& info) {
  return std::string(transport::vendor_name(info.param.writer)) + "_to_" +
         transport::vendor_name(info.param.reader);
}

inline std::vector<Pair> all_pairs() {
  std::vector<Pair> pairs;
  for (const auto w : transport::available_vendors()) {
    for (const auto r : transport::available_vendors()) pairs.push_back({w, r});
  }
  return pairs;
}

// Two participants per vendor for the whole binary, like two processes: writers live on slot 0,
// readers on slot 1. A late joiner is a new reader. (Fast DDS gives every participant a fresh id
// within a process, and the loopback profile only probes the first 20 ids.)
class Participants : public testing::Environment {
 public:
  static transport::Participant& get(transport::Vendor vendor, int slot) {
    auto& p = all()[{vendor, slot}];
    if (!p)
      p = transport::Participant::create(
          transport::loopback_config(vendor, test_domain(), DNMAP_DDS_PROFILE_DIR));
    return *p;
  }
  // Before static destruction: the vendors' own singletons may be gone by then.
  void TearDown() override { all().clear(); }

 private:
  static std::map<std::pair<transport::Vendor, int>, std::unique_ptr<transport::Participant>>& all() {
    static std::map<std::pair<transport::Vendor, int>, std::unique_ptr<transport::Participant>> participants;
    return participants;
  }
};
inline const auto* const kParticipants = testing::AddGlobalTestEnvironment(new Participants);

inline transport::Participant& writer_side(transport::Vendor v) {
  return Participants::get(v, 0);
}
inline transport::Participant& reader_side(transport::Vendor v) {
  return Participants::get(v, 1);
}

inline msg::TileUpdate make_tile(int32_t x, int32_t y, uint64_t version, size_t bytes) {
  msg::TileUpdate t;
  t.region_x = x;
  t.region_y = y;
  t.tile_version = version;
  t.model_version = 100 + version;
  t.op = msg::TileOp::update;
  t.payload =
      pattern_bytes(bytes, static_cast<uint64_t>(x) * 7919 + static_cast<uint64_t>(y) * 104729 + version);
  return t;
}

// A submap whose point array is about `bytes` long, with intensities.
inline Submap make_submap(const std::string& robot, uint64_t seq, size_t bytes) {
  Submap s;
  s.robot_id = robot;
  s.sequence = seq;
  s.stamp = 1700000000.25 + static_cast<double>(seq);  // exact in binary: survives sec + nanosec
  s.frame_id = "lidar";
  s.position = {1.5 * static_cast<double>(seq), -2.0, 0.25};
  s.orientation = Eigen::Quaterniond(0.9238795325112867, 0.0, 0.0, 0.38268343236508984);
  const size_t n = bytes / 12;
  const auto raw = pattern_bytes(n * 3 * 2, seq + 17);
  s.points.resize(n);
  for (size_t i = 0; i < n * 3; ++i) {
    s.points[i / 3][static_cast<Eigen::Index>(i % 3)] =
        static_cast<float>(raw[2 * i] | (raw[2 * i + 1] << 8)) / 655.36f - 50.0f;
  }
  s.intensity.resize(n);
  for (size_t i = 0; i < n; ++i) s.intensity[i] = static_cast<float>(raw[i]) / 255.0f;
  return s;
}

inline bool same(const Submap& a, const Submap& b) {
  return a.robot_id == b.robot_id && a.sequence == b.sequence && a.stamp == b.stamp &&
         a.frame_id == b.frame_id && a.position == b.position &&
         a.orientation.coeffs() == b.orientation.coeffs() && a.points == b.points &&
         a.intensity == b.intensity;
}

inline bool same(const msg::TileUpdate& a, const msg::TileUpdate& b) {
  return a.region_x == b.region_x && a.region_y == b.region_y && a.tile_version == b.tile_version &&
         a.model_version == b.model_version && a.op == b.op && a.payload == b.payload;
}

}  // namespace dnmap::wiretest
