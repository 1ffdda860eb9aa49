// libFuzzer: submap validation on submaps built from arbitrary bytes (any float bit pattern, any
// id bytes, any sizes). Accepted submaps must satisfy every documented invariant.
#include <fuzzer/FuzzedDataProvider.h>

#include <cmath>
#include <cstdlib>
#include <cstring>

#include "dnmap/messages.hpp"

using dnmap::msg::Submap;

namespace {

float any_float(FuzzedDataProvider& in) {
  const uint32_t bits = in.ConsumeIntegral<uint32_t>();
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzedDataProvider in(data, size);
  Submap s;
  s.robot_id = in.ConsumeRandomLengthString(200);
  s.frame_id = in.ConsumeRandomLengthString(200);
  s.seq = in.ConsumeIntegral<uint64_t>();
  s.stamp = {in.ConsumeIntegral<int32_t>(), in.ConsumeIntegral<uint32_t>()};
  for (auto& p : s.sensor_pose.position) p = in.ConsumeFloatingPoint<double>();
  for (auto& q : s.sensor_pose.orientation) q = in.ConsumeFloatingPointInRange<double>(-1.5, 1.5);
  s.points.resize(in.ConsumeIntegralInRange<size_t>(0, 3000));
  s.intensity.resize(in.ConsumeBool() ? s.points.size() / 3 + in.ConsumeIntegralInRange<size_t>(0, 1) : 0);
  for (auto& p : s.points)
    p = in.ConsumeBool() ? any_float(in) : in.ConsumeFloatingPointInRange<float>(-50, 50);
  for (auto& v : s.intensity) v = any_float(in);
  dnmap::msg::SubmapLimits limits;
  limits.max_points = 800;

  if (dnmap::msg::validate_submap(s, limits).has_value()) return 0;
  // Accepted: check the invariants independently of the validator's code.
  if (s.robot_id.empty() || s.points.size() % 3 != 0 || s.points.empty()) std::abort();
  if (s.points.size() / 3 > limits.max_points) std::abort();
  if (!s.intensity.empty() && s.intensity.size() != s.points.size() / 3) std::abort();
  for (const float p : s.points) {
    if (!std::isfinite(p) || std::fabs(p) > limits.max_range) std::abort();
  }
  for (const float v : s.intensity) {
    if (!std::isfinite(v)) std::abort();
  }
  double n2 = 0;
  for (const double q : s.sensor_pose.orientation) n2 += q * q;
  if (std::fabs(std::sqrt(n2) - 1.0) > limits.quaternion_tolerance) std::abort();
  return 0;
}
