#pragma once
// What the Fast DDS backend does with received bytes: the generated types' deserializers, guarded, and a
// submap between ours (dnmap::Submap) and Fast DDS's generated class (dnmap_msgs::Submap). Also compiled
// into the submap conversion fuzzer (tests/fuzz/submap_wire_fastdds.cpp), which feeds it arbitrary bytes.
#include <cstring>
#include <exception>
#include <string>

#include "dnmap/submap.hpp"
#include "dnmap/transport/transport.hpp"
#include "dnmapPubSubTypes.h"

namespace dnmap::transport::fastdds_wire {

static_assert(sizeof(Vec3f) == 3 * sizeof(float), "points cross the wire as packed floats");

// Set on this thread when a Guarded deserializer met bytes it could not decode; the backend's reader clears
// it before each take and drops the sample when it is set.
inline bool& undecodable_sample() {
  thread_local bool failed = false;
  return failed;
}

// fastddsgen's deserialize catches only a short buffer: a bad encapsulation (fastcdr's BadParamException)
// escapes it, and Fast DDS 2.9 calls it inside DataReader::take without catching, leaving the sample in the
// history to throw again at every take (one such sample from anyone on the domain would stop the server's
// ingest). Guarded<T> refuses any undecodable payload instead.
template <class PubSub>
class Guarded : public PubSub {
 public:
  bool deserialize(eprosima::fastrtps::rtps::SerializedPayload_t* payload, void* data) override {
    bool ok = false;
    try {
      ok = PubSub::deserialize(payload, data);
    } catch (const std::exception&) {
      ok = false;
    }
    if (!ok) undecodable_sample() = true;
    return ok;
  }
};

inline void submap_to_wire(const Submap& in, dnmap_msgs::Submap& out) {
  out.robot_id(in.robot_id);
  out.seq(in.sequence);
  const msg::Time t = msg::to_time(in.stamp);
  out.stamp().sec(t.sec);
  out.stamp().nanosec(t.nanosec);
  out.frame_id(in.frame_id);
  auto& pose = out.sensor_pose();
  pose.position().x(in.position.x());
  pose.position().y(in.position.y());
  pose.position().z(in.position.z());
  pose.orientation().x(in.orientation.x());
  pose.orientation().y(in.orientation.y());
  pose.orientation().z(in.orientation.z());
  pose.orientation().w(in.orientation.w());
  out.points().resize(3 * in.points.size());
  if (!in.points.empty())
    std::memcpy(out.points().data(), in.points.front().data(), sizeof(Vec3f) * in.points.size());
  out.intensity(in.intensity);
}

// Moves the sample's buffers into `out`. Throws MalformedSubmap when the points are not x, y, z triples;
// everything else is for check_submap (the server's ingest) to judge.
inline void submap_from_wire(dnmap_msgs::Submap& in, Submap& out) {
  if (in.points().size() % 3 != 0) {
    throw MalformedSubmap(
        in.robot_id(), in.seq(),
        "points has " + std::to_string(in.points().size()) + " floats, not a multiple of 3");
  }
  out.robot_id = std::move(in.robot_id());
  out.sequence = in.seq();
  out.stamp = msg::to_seconds({in.stamp().sec(), in.stamp().nanosec()});
  out.frame_id = std::move(in.frame_id());
  const auto& pose = in.sensor_pose();
  out.position = {pose.position().x(), pose.position().y(), pose.position().z()};
  out.orientation.coeffs() << pose.orientation().x(), pose.orientation().y(), pose.orientation().z(),
      pose.orientation().w();
  out.points.resize(in.points().size() / 3);
  if (!out.points.empty())
    std::memcpy(out.points.front().data(), in.points().data(), sizeof(Vec3f) * out.points.size());
  out.intensity = std::move(in.intensity());
}

}  // namespace dnmap::transport::fastdds_wire
