// libFuzzer: submap validation (check_submap) on submaps built from arbitrary bytes: any float
// bit pattern, any id bytes, any sizes. Accepted submaps must satisfy every documented invariant,
// checked here independently of the validator's code.
#include <fuzzer/FuzzedDataProvider.h>

#include <cmath>
#include <cstdlib>
#include <cstring>

#include "dnmap/submap.hpp"

using dnmap::Submap;

namespace {

float any_float(FuzzedDataProvider& in) {
  const uint32_t bits = in.ConsumeIntegral<uint32_t>();
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

double any_double(FuzzedDataProvider& in) {
  const uint64_t bits = in.ConsumeIntegral<uint64_t>();
  double d;
  std::memcpy(&d, &bits, sizeof d);
  return d;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzedDataProvider in(data, size);
  Submap s;
  s.robot_id = in.ConsumeRandomLengthString(200);
  s.frame_id = in.ConsumeRandomLengthString(200);
  s.sequence = in.ConsumeIntegral<uint64_t>();
  s.stamp = in.ConsumeBool() ? in.ConsumeFloatingPointInRange<double>(-10.0, 3e9) : any_double(in);
  for (int i = 0; i < 3; ++i)
    s.position[i] = in.ConsumeBool() ? any_double(in) : in.ConsumeFloatingPoint<double>();
  s.orientation.coeffs() << in.ConsumeFloatingPointInRange<double>(-1.5, 1.5),
      in.ConsumeFloatingPointInRange<double>(-1.5, 1.5), in.ConsumeFloatingPointInRange<double>(-1.5, 1.5),
      in.ConsumeBool() ? any_double(in) : in.ConsumeFloatingPointInRange<double>(-1.5, 1.5);
  s.points.resize(in.ConsumeIntegralInRange<size_t>(0, 1000));
  s.intensity.resize(in.ConsumeBool() ? s.points.size() + in.ConsumeIntegralInRange<size_t>(0, 1) : 0);
  for (auto& p : s.points) {
    for (int i = 0; i < 3; ++i)
      p[i] = in.ConsumeBool() ? any_float(in) : in.ConsumeFloatingPointInRange<float>(-50, 50);
  }
  for (auto& v : s.intensity) v = any_float(in);
  dnmap::SubmapLimits limits;
  limits.max_points = 800;

  if (dnmap::check_submap(s, limits).has_value()) return 0;
  if (s.robot_id.empty() || s.robot_id.size() > limits.max_robot_id_length) std::abort();
  if (s.points.empty() || s.points.size() > limits.max_points) std::abort();
  if (!s.intensity.empty() && s.intensity.size() != s.points.size()) std::abort();
  if (!std::isfinite(s.stamp) || !s.position.allFinite()) std::abort();
  if (s.stamp < 0.0 || s.stamp >= dnmap::kMaxSubmapStamp) std::abort();
  if (s.sequence > dnmap::kMaxSubmapSequence) std::abort();
  if (s.frame_id.size() > limits.max_frame_id_length) std::abort();
  for (const unsigned char c : s.robot_id + s.frame_id)
    if (c < 0x20 || c == 0x7f) std::abort();
  if (s.position.norm() > limits.max_distance_from_origin) std::abort();
  if (std::fabs(s.orientation.coeffs().norm() - 1.0) > limits.quaternion_tolerance) std::abort();
  for (const auto& p : s.points) {
    if (!p.allFinite() || p.norm() > limits.max_point_range * (1 + 1e-6)) std::abort();
  }
  for (const float v : s.intensity) {
    if (!std::isfinite(v)) std::abort();
  }
  (void)s.pose();  // a validated submap's pose is usable
  return 0;
}
