#include "dnmap/transport/transport.hpp"

#include <limits>
#include <thread>

#include "backends.hpp"
#include "dnmap/install_dirs.hpp"
#include "dnmap/types.hpp"

namespace dnmap::transport {

ParticipantConfig loopback_config(Vendor vendor, int domain_id, const std::string& profile_dir) {
  ParticipantConfig c;
  c.vendor = vendor;
  c.domain_id = domain_id;
  c.profile_file =
      profile_dir + (vendor == Vendor::fastdds ? "/fastdds-loopback.xml" : "/cyclonedds-loopback.xml");
  return c;
}

std::string default_profile_dir() {
  return data_dir("dds", DNMAP_DDS_PROFILE_DIR);
}

TopicQos map_qos() {
  TopicQos q;
  q.durability = Durability::transient_local;
  q.depth = 1;
  q.max_instances = 65536;  // regions of one map
  return q;
}

TopicQos delta_qos() {
  TopicQos q;
  q.durability = Durability::transient_local;
  q.depth = kDeltaDepth;
  q.max_instances = 65536;  // as the tiles (histories are allocated as they fill)
  return q;
}

TopicQos submap_qos() {
  TopicQos q;
  q.durability = Durability::transient_local;
  q.depth = 8;  // per robot; older unacknowledged submaps are re-sent by the robot
  q.max_instances = 256;
  return q;
}

TopicQos ack_qos() {
  TopicQos q;
  q.durability = Durability::transient_local;
  q.depth = 32;
  q.max_instances = 256;
  return q;
}

TopicQos ros_cloud_qos() {
  TopicQos q;
  q.reliable = false;  // matches best-effort and reliable writers (ROS 2's sensor QoS is best effort)
  q.durability = Durability::volatile_;
  q.depth = 5;
  q.max_instances = 1;
  return q;
}

TopicQos ros_tf_qos() {
  TopicQos q;
  q.durability = Durability::volatile_;
  q.depth = 100;
  q.max_instances = 1;
  return q;
}

TopicQos ros_odometry_qos() {
  TopicQos q;
  // Reliable, as ROS 2's default publisher QoS (diff-drive controllers, robot_localization): no pose sample
  // lost, so every cloud finds the two around its stamp. A best-effort odometry publisher does not match.
  q.durability = Durability::volatile_;
  q.depth = 100;  // 10 ms polls of a 100 Hz odometry never overflow it
  q.max_instances = 1;
  return q;
}

TopicQos ros_marker_qos() {
  TopicQos q;
  q.durability = Durability::transient_local;
  q.depth = 1000;
  q.max_instances = 1;
  return q;
}

TopicQos ros_tf_static_qos() {
  TopicQos q;
  q.durability = Durability::transient_local;
  q.depth = 1;
  q.keep_all = true;
  q.max_instances = 1;
  return q;
}

TopicQos status_qos() {
  TopicQos q;
  q.durability = Durability::transient_local;
  q.depth = 1;
  q.max_instances = 16;
  return q;
}

ResolvedLimits resolve_limits(const TopicQos& qos, const std::string& topic) {
  if (qos.max_instances <= 0) throw Error("topic " + topic + ": max_instances must be positive");
  if (qos.keep_all) {
    const int32_t samples = qos.max_samples > 0 ? qos.max_samples : 64;
    // Fast DDS wants every limit finite once max_samples is: share the samples among the keys.
    if (samples < qos.max_instances) {
      throw Error("topic " + topic + ": keep-all max_samples " + std::to_string(samples) +
                  " is below max_instances " + std::to_string(qos.max_instances));
    }
    return {samples, qos.max_instances, samples / qos.max_instances};
  }
  if (qos.depth <= 0) throw Error("topic " + topic + ": keep-last depth must be positive");
  const int64_t needed = static_cast<int64_t>(qos.max_instances) * qos.depth;
  if (needed > std::numeric_limits<int32_t>::max()) {
    throw Error("topic " + topic + ": max_instances * depth overflows");
  }
  // Fast DDS refuses a writer whose max_samples is below max_instances * depth.
  const int32_t samples = qos.max_samples > 0 ? qos.max_samples : static_cast<int32_t>(needed);
  if (samples < needed) {
    throw Error("topic " + topic + ": max_samples " + std::to_string(samples) +
                " is below max_instances * depth = " + std::to_string(needed));
  }
  return {samples, qos.max_instances, qos.depth};
}

bool wait_until(const std::function<bool()>& done, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    if (done()) return true;
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

}  // namespace dnmap::transport
