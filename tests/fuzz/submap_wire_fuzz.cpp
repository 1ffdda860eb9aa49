// libFuzzer: the submaps the server receives, from the bytes up. The first byte picks a vendor (even: Fast
// DDS, odd: Cyclone DDS); the rest is a sample's serialized payload as it arrives (encapsulation header,
// XCDR1), deserialized by that vendor's own code into its generated type, converted into our submap by the
// backend's conversion, then validated by check_submap as the server's ingest does. Malformed lengths and
// counts, truncations, any float bits (NaN, infinities) and any strings must end in a refusal, never a crash;
// the two halves (submap_wire_*.cpp) check the conversion against the sample; an accepted submap is checked
// here against the validator's documented guarantees. Seeds: real submaps serialized by each vendor.
#include <cmath>
#include <cstdlib>
#include <cstring>

#include "dnmap/submap.hpp"
#include "fuzz_seeds.hpp"
#include "submap_wire.hpp"

namespace {

std::vector<dnmap::Submap> seed_submaps() {
  dnmap::Submap s;
  s.robot_id = "robot_0";
  s.frame_id = "lidar";
  s.sequence = 7;
  s.stamp = 1.7e9 + 0.25;
  s.position = {12.5, -3.0, 1.8};
  s.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()));
  s.points = dnmap::fuzz::sphere(40, 8.0f, dnmap::Vec3f(1.0f, 2.0f, 0.5f));
  dnmap::Submap with_intensity = s;
  with_intensity.sequence = 8;
  for (size_t i = 0; i < s.points.size(); ++i)
    with_intensity.intensity.push_back(0.01f * static_cast<float>(i));
  dnmap::Submap hostile = s;  // a NaN point, an infinite pose: refused by validation, after conversion
  hostile.points[3].y() = std::nanf("");
  hostile.position.x() = INFINITY;
  dnmap::Submap empty;
  empty.robot_id = "r";
  return {s, with_intensity, hostile, empty};
}

}  // namespace

// Writes the seeds when DNMAP_FUZZ_SEEDS names a folder (then exits).
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  std::vector<std::vector<uint8_t>> seeds;
  for (const auto& s : seed_submaps()) {
#ifdef DNMAP_FUZZ_FASTDDS
    for (auto p : dnmap::fuzz::fastdds_payloads(s)) {
      p.insert(p.begin(), 0);
      seeds.push_back(std::move(p));
    }
#endif
#ifdef DNMAP_FUZZ_CYCLONEDDS
    for (auto p : dnmap::fuzz::cyclone_payloads(s)) {
      p.insert(p.begin(), 1);
      seeds.push_back(std::move(p));
    }
#endif
  }
  dnmap::fuzz::write_seeds_if_asked(seeds, "submap_wire");
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::span<const uint8_t> payload(data + 1, size - 1);
  std::optional<dnmap::Submap> s;
  if (data[0] % 2 == 0) {
#ifdef DNMAP_FUZZ_FASTDDS
    s = dnmap::fuzz::fastdds_received_submap(payload);
#endif
  } else {
#ifdef DNMAP_FUZZ_CYCLONEDDS
    s = dnmap::fuzz::cyclone_received_submap(payload);
#endif
  }
  if (!s) return 0;
  const dnmap::SubmapLimits limits;
  if (dnmap::check_submap(*s, limits).has_value()) return 0;
  // Accepted: what the server then relies on.
  if (s->robot_id.empty() || s->points.empty() || s->points.size() > limits.max_points) std::abort();
  if (!s->intensity.empty() && s->intensity.size() != s->points.size()) std::abort();
  if (!std::isfinite(s->stamp) || !s->position.allFinite()) std::abort();
  for (const auto& p : s->points)
    if (!p.allFinite()) std::abort();
  (void)s->pose();
  return 0;
}
