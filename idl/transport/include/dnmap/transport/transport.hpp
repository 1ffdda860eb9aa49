#pragma once
// The transport: one participant per process, typed writers and readers of the plain message
// structs (dnmap/messages.hpp, dnmap/submap.hpp), match status, acknowledgement waits. The DDS vendor is
// chosen at run time; no vendor header is reachable from here.
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "dnmap/submap.hpp"
#include "dnmap/transport/messages.hpp"
#include "dnmap/transport/ros2_messages.hpp"
#include "dnmap/types.hpp"

namespace dnmap::transport {

enum class Vendor { fastdds, cyclonedds };

// "fastdds" | "cyclonedds"; throws dnmap::Error naming the bad value and the enabled vendors.
Vendor parse_vendor(std::string_view name);
const char* vendor_name(Vendor vendor);
// The vendors this build was compiled with.
std::vector<Vendor> available_vendors();

// DDS-Security with the vendor's builtin plugins (docs/security.md): authentication (PKI-DH), access
// control (signed governance and permissions) and cryptography (AES-GCM-GMAC). Absolute paths of PEM files
// and S/MIME-signed XML documents.
struct SecurityFiles {
  std::string identity_ca, identity_certificate, private_key;
  std::string permissions_ca, governance, permissions;
  std::string crl;  // the identity CA's revocation list; empty: none
  // Fast DDS only, for tests that play an attacker: a participant that authenticates but skips its own
  // access control (and so presents no permissions to its peers).
  bool access_control = true;
};

// The files of `identity` in a folder laid out by deploy/security/dnmap-pki.sh (identity_ca.pem,
// permissions_ca.pem, governance.p7s, crl.pem when present, IDENTITY/{cert.pem,key.pem,permissions.p7s}).
// Throws dnmap::Error naming the first file that is missing or unreadable.
SecurityFiles security_files(const std::string& pki_dir, const std::string& identity);

struct ParticipantConfig {
  Vendor vendor = Vendor::fastdds;
  int domain_id = 0;
  // Fast DDS: XML profiles file, loaded explicitly, participant made from `fastdds_profile`; with an
  // empty `fastdds_profile` the file must be the one FASTRTPS_DEFAULT_PROFILES_FILE names (Fast DDS loads
  // it itself) and participants come from its default profile.
  // Cyclone DDS: XML configuration file handed to dds_create_domain, unless `cyclone_config` is set (a
  // configuration string as CYCLONEDDS_URI holds one: file URIs and/or inline XML).
  // Programs pick these by convention with resolve_dds() (dnmap/transport/dds_config.hpp).
  std::string profile_file;
  std::string fastdds_profile = "lo_only";
  std::string cyclone_config;
  std::optional<SecurityFiles> security;  // none: an unsecured participant (anyone on the domain)
};

// The project's loopback profile for `vendor` in `profile_dir` (deploy/dds).
ParticipantConfig loopback_config(Vendor vendor, int domain_id, const std::string& profile_dir);
// The folder of the shipped profiles: <prefix>/share/dnmap/dds of an install, else the source's deploy/dds.
std::string default_profile_dir();

enum class Durability { volatile_, transient_local };

struct TopicQos {
  bool reliable = true;
  Durability durability = Durability::transient_local;
  bool keep_all = false;  // otherwise keep the last `depth` samples per key
  int32_t depth = 1;
  int32_t max_instances = 4096;  // distinct keys a writer or reader holds
  int32_t max_samples = 0;       // 0: max_instances * depth (keep-last) or 64 (keep-all)
  // Fast DDS writers announce new data at this period, so acks arrive within about one period
  // (Cyclone DDS paces its heartbeats itself).
  std::chrono::milliseconds heartbeat{100};
  // How long a reliable write may block when the history is full before it fails.
  std::chrono::milliseconds max_blocking{10'000};
  // The endpoint's publisher or subscriber partitions; empty: the default partition. A reader's may be
  // patterns ("robot/*").
  std::vector<std::string> partitions;
};

// Presets (docs/protocol.md). Map topics: reliable, transient-local, the last sample of every key.
TopicQos map_qos();
// The tile delta stream: reliable, transient-local, the last kDeltaDepth deltas of every region, so a
// late joiner can continue from the region's latest snapshot (the server writes a snapshot at least
// every kDeltaDepth versions).
inline constexpr int32_t kDeltaDepth = 16;
TopicQos delta_qos();
// Submaps and acks: reliable, transient-local, a short per-robot history; completeness comes from
// the application-level acks and re-sends, not from DDS.
TopicQos submap_qos();
TopicQos ack_qos();
TopicQos status_qos();

// The resource limits both backends configure for `qos`, so a preset means the same on either side.
// Throws dnmap::Error naming `topic` when they are inconsistent.
struct ResolvedLimits {
  int32_t max_samples;
  int32_t max_instances;
  int32_t max_samples_per_instance;
};
ResolvedLimits resolve_limits(const TopicQos& qos, const std::string& topic);

// Topic names of the protocol.
inline constexpr const char* kSubmapTopic = "dnmap/submaps";
inline constexpr const char* kSubmapAckTopic = "dnmap/submap_acks";
inline constexpr const char* kModelTopic = "dnmap/model";
inline constexpr const char* kTileTopic = "dnmap/tiles";
inline constexpr const char* kTileDeltaTopic = "dnmap/tile_deltas";  // type TileUpdate, payload a delta
inline constexpr const char* kStatusTopic = "dnmap/status";
// On a secured domain robot ID writes its submaps in partition "robot/ID" only (its permissions allow no
// other), and the server takes the robot id from that partition (docs/security.md).
inline constexpr const char* kRobotPartitionPrefix = "robot/";

struct MatchStatus {
  int32_t current_count = 0;         // remote endpoints matched now
  int32_t total_count = 0;           // ever matched
  int32_t current_count_change = 0;  // since the previous match_status(): > 0 matched, < 0 unmatched
};

// Where a sample came from: the partitions its writer announced in discovery. On a secured participant the
// announcement is authenticated and was checked against the writer's signed permissions before it matched.
struct SampleOrigin {
  std::vector<std::string> partitions;
  bool known = false;  // false: the writer's discovery data was not at hand
};

enum class MessageType { submap, submap_ack, global_model, tile_update, server_status, ros_point_cloud, ros_tf,
                         ros_odometry, ros_marker };

template <class T>
struct MessageTraits;
template <>
struct MessageTraits<Submap> {
  static constexpr MessageType type = MessageType::submap;
};
// ROS 2's own types (idl/ros2.idl, type names sensor_msgs::msg::dds_::PointCloud2_ and
// tf2_msgs::msg::dds_::TFMessage_), on ROS 2's topic names: ros_topic("points") is "rt/points".
template <>
struct MessageTraits<ros2::PointCloud2> {
  static constexpr MessageType type = MessageType::ros_point_cloud;
};
template <>
struct MessageTraits<ros2::TFMessage> {
  static constexpr MessageType type = MessageType::ros_tf;
};
template <>  // visualization_msgs::msg::dds_::Marker_
struct MessageTraits<ros2::Marker> {
  static constexpr MessageType type = MessageType::ros_marker;
};
template <>  // nav_msgs::msg::dds_::Odometry_
struct MessageTraits<ros2::Odometry> {
  static constexpr MessageType type = MessageType::ros_odometry;
};
inline std::string ros_topic(const std::string& name) {
  return "rt/" + (name.starts_with("/") ? name.substr(1) : name);
}
// ROS 2's QoS for sensor data (best effort, keep last 5: a best-effort reader matches both best-effort
// and reliable publishers, as ROS 2's drivers use either) and for /tf and /tf_static (static: transient
// local, every transform kept).
TopicQos ros_cloud_qos();
TopicQos ros_tf_qos();
TopicQos ros_tf_static_qos();
// Odometry: reliable (ROS 2's default publisher QoS; a best-effort publisher does not match), keep last 100.
TopicQos ros_odometry_qos();
// Markers for RViz: reliable, transient-local, keep last 1000 (one per region), so RViz started later gets
// the whole map.
TopicQos ros_marker_qos();

template <>
struct MessageTraits<msg::SubmapAck> {
  static constexpr MessageType type = MessageType::submap_ack;
};
template <>
struct MessageTraits<msg::GlobalModel> {
  static constexpr MessageType type = MessageType::global_model;
};
template <>
struct MessageTraits<msg::TileUpdate> {
  static constexpr MessageType type = MessageType::tile_update;
};
template <>
struct MessageTraits<msg::ServerStatus> {
  static constexpr MessageType type = MessageType::server_status;
};

// A submap that arrived but cannot be represented (e.g. a point array that is not x, y, z
// triples). Thrown by Reader<Submap>::take(); the sample is consumed.
class MalformedSubmap : public Error {
 public:
  MalformedSubmap(std::string robot, uint64_t sequence, const std::string& why)
      : Error("submap " + robot + "#" + std::to_string(sequence) + ": " + why),
        robot_id(std::move(robot)),
        seq(sequence),
        reason(why) {}
  std::string robot_id;
  uint64_t seq;
  std::string reason;
};

// Fills current_count_change against the count seen at the previous call.
inline MatchStatus with_change(MatchStatus status, int32_t& last_count) {
  status.current_count_change = status.current_count - last_count;
  last_count = status.current_count;
  return status;
}

namespace detail {
// What a backend implements; the message pointers point at the msg:: struct of the endpoint's type.
class WriterImpl {
 public:
  virtual ~WriterImpl() = default;
  virtual void write(const void* message) = 0;
  virtual MatchStatus match_status() = 0;
  virtual bool wait_for_acknowledgments(std::chrono::milliseconds timeout) = 0;
};
class ReaderImpl {
 public:
  virtual ~ReaderImpl() = default;
  // False when nothing is waiting; fills `origin` when it is not null.
  virtual bool take(void* message, SampleOrigin* origin) = 0;
  virtual bool wait_for_data(std::chrono::milliseconds timeout) = 0;
  virtual MatchStatus match_status() = 0;
};
}  // namespace detail

template <class T>
class Writer {
 public:
  explicit Writer(std::unique_ptr<detail::WriterImpl> impl) : impl_(std::move(impl)) {}
  // Throws dnmap::Error when the sample could not be queued (e.g. history full past max_blocking).
  void write(const T& message) { impl_->write(&message); }
  MatchStatus match_status() { return with_change(impl_->match_status(), last_count_); }
  bool wait_matched(int32_t count, std::chrono::milliseconds timeout);
  // True when every matched reliable reader acknowledged every sample written so far.
  bool wait_for_acknowledgments(std::chrono::milliseconds timeout) {
    return impl_->wait_for_acknowledgments(timeout);
  }

 private:
  std::unique_ptr<detail::WriterImpl> impl_;
  int32_t last_count_ = 0;
};

template <class T>
class Reader {
 public:
  explicit Reader(std::unique_ptr<detail::ReaderImpl> impl) : impl_(std::move(impl)) {}
  std::optional<T> take() {
    T message;
    if (impl_->take(&message, nullptr)) return message;
    return std::nullopt;
  }
  // Also tells where the sample came from.
  std::optional<T> take(SampleOrigin& origin) {
    T message;
    origin = {};
    if (impl_->take(&message, &origin)) return message;
    return std::nullopt;
  }
  // Waits up to `timeout` for a sample and takes it.
  std::optional<T> take(std::chrono::milliseconds timeout);
  bool wait_for_data(std::chrono::milliseconds timeout) { return impl_->wait_for_data(timeout); }
  MatchStatus match_status() { return with_change(impl_->match_status(), last_count_); }
  bool wait_matched(int32_t count, std::chrono::milliseconds timeout);

 private:
  std::unique_ptr<detail::ReaderImpl> impl_;
  int32_t last_count_ = 0;
};

class Participant {
 public:
  virtual ~Participant() = default;
  // Throws dnmap::Error naming the vendor and what failed (missing profile, vendor not built, ...).
  static std::unique_ptr<Participant> create(const ParticipantConfig& config);

  Vendor vendor() const { return vendor_; }
  int domain_id() const { return domain_id_; }
  // True when the participant runs DDS-Security (authenticated, access-controlled, encrypted).
  bool secure() const { return secure_; }

  template <class T>
  Writer<T> create_writer(const std::string& topic, const TopicQos& qos) {
    return Writer<T>(make_writer(MessageTraits<T>::type, topic, qos));
  }
  template <class T>
  Reader<T> create_reader(const std::string& topic, const TopicQos& qos) {
    return Reader<T>(make_reader(MessageTraits<T>::type, topic, qos));
  }

 protected:
  Participant(Vendor vendor, int domain_id, bool secure)
      : vendor_(vendor), domain_id_(domain_id), secure_(secure) {}
  virtual std::unique_ptr<detail::WriterImpl> make_writer(MessageType type, const std::string& topic,
                                                          const TopicQos& qos) = 0;
  virtual std::unique_ptr<detail::ReaderImpl> make_reader(MessageType type, const std::string& topic,
                                                          const TopicQos& qos) = 0;

 private:
  Vendor vendor_;
  int domain_id_;
  bool secure_;
};

// Waits on match status by polling; both vendors update it from their own threads.
bool wait_until(const std::function<bool()>& done, std::chrono::milliseconds timeout);

template <class T>
bool Writer<T>::wait_matched(int32_t count, std::chrono::milliseconds timeout) {
  return wait_until([&] { return impl_->match_status().current_count >= count; }, timeout);
}

template <class T>
bool Reader<T>::wait_matched(int32_t count, std::chrono::milliseconds timeout) {
  return wait_until([&] { return impl_->match_status().current_count >= count; }, timeout);
}

template <class T>
std::optional<T> Reader<T>::take(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    if (auto m = take()) return m;
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return std::nullopt;
    impl_->wait_for_data(left);
  }
}

}  // namespace dnmap::transport
