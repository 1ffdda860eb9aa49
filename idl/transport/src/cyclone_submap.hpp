#pragma once
// A submap between ours (dnmap::Submap) and Cyclone DDS's generated C struct (dnmap_msgs_Submap): what the
// Cyclone backend writes (the struct borrows the submap's buffers, never freed by us) and how a received
// sample becomes a submap (copied out of the sample). Also compiled into the submap conversion fuzzer
// (tests/fuzz/submap_wire_cyclone.cpp), which feeds it samples Cyclone deserialized from bytes.
#include <cstring>
#include <string>

#include "dnmap.h"
#include "dnmap/submap.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap::transport::cyclone_wire {

static_assert(sizeof(Vec3f) == 3 * sizeof(float), "points cross the wire as packed floats");

inline std::string copy_str(const char* s) {
  return s ? std::string(s) : std::string();
}

inline void submap_to_wire(const Submap& in, dnmap_msgs_Submap& w) {
  w.robot_id = const_cast<char*>(in.robot_id.c_str());
  w.seq = in.sequence;
  const msg::Time t = msg::to_time(in.stamp);
  w.stamp = {t.sec, t.nanosec};
  w.frame_id = const_cast<char*>(in.frame_id.c_str());
  w.sensor_pose.position = {in.position.x(), in.position.y(), in.position.z()};
  w.sensor_pose.orientation = {in.orientation.x(), in.orientation.y(), in.orientation.z(),
                               in.orientation.w()};
  w.points._maximum = w.points._length = static_cast<uint32_t>(3 * in.points.size());
  w.points._buffer = in.points.empty() ? nullptr : const_cast<float*>(in.points.front().data());
  w.points._release = false;
  w.intensity._maximum = w.intensity._length = static_cast<uint32_t>(in.intensity.size());
  w.intensity._buffer = const_cast<float*>(in.intensity.data());
  w.intensity._release = false;
}

// Throws MalformedSubmap when the points are not x, y, z triples (or a sequence has no buffer); everything
// else is for check_submap (the server's ingest) to judge.
inline void submap_from_wire(const dnmap_msgs_Submap& w, Submap& out) {
  if (w.points._length % 3 != 0) {
    throw MalformedSubmap(copy_str(w.robot_id), w.seq,
                          "points has " + std::to_string(w.points._length) + " floats, not a multiple of 3");
  }
  if ((w.points._length > 0 && w.points._buffer == nullptr) ||
      (w.intensity._length > 0 && w.intensity._buffer == nullptr))
    throw MalformedSubmap(copy_str(w.robot_id), w.seq, "a sequence has a length but no data");
  out.robot_id = copy_str(w.robot_id);
  out.sequence = w.seq;
  out.stamp = msg::to_seconds({w.stamp.sec, w.stamp.nanosec});
  out.frame_id = copy_str(w.frame_id);
  out.position = {w.sensor_pose.position.x, w.sensor_pose.position.y, w.sensor_pose.position.z};
  out.orientation.coeffs() << w.sensor_pose.orientation.x, w.sensor_pose.orientation.y,
      w.sensor_pose.orientation.z, w.sensor_pose.orientation.w;
  out.points.resize(w.points._length / 3);
  if (!out.points.empty())
    std::memcpy(out.points.front().data(), w.points._buffer, sizeof(Vec3f) * out.points.size());
  out.intensity.assign(w.intensity._buffer, w.intensity._buffer + w.intensity._length);
}

}  // namespace dnmap::transport::cyclone_wire
