// Fast DDS 2.9 backend. The only file (with its generated types) that sees Fast DDS headers.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/DomainParticipantListener.hpp>
#include <fastdds/rtps/builtin/data/WriterProxyData.h>
#include <fastdds/rtps/writer/WriterDiscoveryInfo.h>
#include <fastdds/dds/log/Log.hpp>
#include <fastdds/dds/log/StdoutErrConsumer.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastdds/rtps/transport/test_UDPv4TransportDescriptor.h>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <map>
#include <mutex>
#include <random>
#include <set>

#include "backends.hpp"
#include "dnmap/transport/dds_config.hpp"
#include "dnmap/transport/fault_injection.hpp"
#include "dnmap/submap.hpp"
#include "dnmap/types.hpp"
#include "dnmapPubSubTypes.h"
#include "fastdds_submap.hpp"
#include "ros2PubSubTypes.h"

namespace dnmap::transport {
namespace {

namespace fdds = eprosima::fastdds::dds;
static_assert(sizeof(Vec3f) == 3 * sizeof(float), "points cross the wire as packed floats");
using eprosima::fastrtps::Duration_t;
using eprosima::fastrtps::types::ReturnCode_t;

Duration_t to_duration(std::chrono::milliseconds ms) {
  return Duration_t(static_cast<int32_t>(ms.count() / 1000),
                    static_cast<uint32_t>((ms.count() % 1000) * 1'000'000));
}

// ---- conversions between msg:: and the generated classes --------------------------------------

void to_wire(const msg::Time& in, dnmap_msgs::Time& out) {
  out.sec(in.sec);
  out.nanosec(in.nanosec);
}
msg::Time from_wire(const dnmap_msgs::Time& in) {
  return {in.sec(), in.nanosec()};
}

template <class Plain>
struct FastType;

template <>
struct FastType<Submap> {
  using Wire = dnmap_msgs::Submap;
  using PubSub = dnmap_msgs::SubmapPubSubType;
  static void to(const Submap& in, Wire& out) { fastdds_wire::submap_to_wire(in, out); }
  static void from(Wire& in, Submap& out) { fastdds_wire::submap_from_wire(in, out); }
};

template <>
struct FastType<msg::SubmapAck> {
  using Wire = dnmap_msgs::SubmapAck;
  using PubSub = dnmap_msgs::SubmapAckPubSubType;
  static void to(const msg::SubmapAck& in, Wire& out) {
    out.robot_id(in.robot_id);
    out.seq(in.seq);
    out.status(static_cast<dnmap_msgs::AckStatus>(in.status));
    out.reason(in.reason);
    out.server_id(in.server_id);
    out.owners(in.owners);
  }
  static void from(Wire& in, msg::SubmapAck& out) {
    out.robot_id = std::move(in.robot_id());
    out.seq = in.seq();
    out.status = static_cast<msg::AckStatus>(in.status());
    out.reason = std::move(in.reason());
    out.server_id = std::move(in.server_id());
    out.owners = std::move(in.owners());
  }
};

template <>
struct FastType<msg::GlobalModel> {
  using Wire = dnmap_msgs::GlobalModel;
  using PubSub = dnmap_msgs::GlobalModelPubSubType;
  static void to(const msg::GlobalModel& in, Wire& out) {
    out.model_id(in.model_id);
    out.version(in.version);
    out.payload(in.payload);
  }
  static void from(Wire& in, msg::GlobalModel& out) {
    out.model_id = std::move(in.model_id());
    out.version = in.version();
    out.payload = std::move(in.payload());
  }
};

template <>
struct FastType<msg::TileUpdate> {
  using Wire = dnmap_msgs::TileUpdate;
  using PubSub = dnmap_msgs::TileUpdatePubSubType;
  static void to(const msg::TileUpdate& in, Wire& out) {
    out.region_x(in.region_x);
    out.region_y(in.region_y);
    out.tile_version(in.tile_version);
    out.model_version(in.model_version);
    out.op(static_cast<dnmap_msgs::TileOp>(in.op));
    out.payload(in.payload);
  }
  static void from(Wire& in, msg::TileUpdate& out) {
    out.region_x = in.region_x();
    out.region_y = in.region_y();
    out.tile_version = in.tile_version();
    out.model_version = in.model_version();
    out.op = static_cast<msg::TileOp>(in.op());
    out.payload = std::move(in.payload());
  }
};

// ROS 2's types (idl/ros2.idl).
namespace rosw {
using HeaderW = std_msgs::msg::dds_::Header_;
void to(const ros2::Header& in, HeaderW& out) {
  out.stamp_().sec_(in.stamp.sec);
  out.stamp_().nanosec_(in.stamp.nanosec);
  out.frame_id_(in.frame_id);
}
ros2::Header from(HeaderW& in) {
  return {{in.stamp_().sec_(), in.stamp_().nanosec_()}, std::move(in.frame_id_())};
}
}  // namespace rosw

template <>
struct FastType<ros2::PointCloud2> {
  using Wire = sensor_msgs::msg::dds_::PointCloud2_;
  using PubSub = sensor_msgs::msg::dds_::PointCloud2_PubSubType;
  static void to(const ros2::PointCloud2& in, Wire& out) {
    rosw::to(in.header, out.header_());
    out.height_(in.height);
    out.width_(in.width);
    out.fields_().clear();
    for (const auto& f : in.fields) {
      sensor_msgs::msg::dds_::PointField_ w;
      w.name_(f.name);
      w.offset_(f.offset);
      w.datatype_(f.datatype);
      w.count_(f.count);
      out.fields_().push_back(std::move(w));
    }
    out.is_bigendian_(in.is_bigendian);
    out.point_step_(in.point_step);
    out.row_step_(in.row_step);
    out.data_(in.data);
    out.is_dense_(in.is_dense);
  }
  static void from(Wire& in, ros2::PointCloud2& out) {
    out.header = rosw::from(in.header_());
    out.height = in.height_();
    out.width = in.width_();
    out.fields.clear();
    for (auto& f : in.fields_()) out.fields.push_back({std::move(f.name_()), f.offset_(), f.datatype_(), f.count_()});
    out.is_bigendian = in.is_bigendian_();
    out.point_step = in.point_step_();
    out.row_step = in.row_step_();
    out.data = std::move(in.data_());
    out.is_dense = in.is_dense_();
  }
};

template <>
struct FastType<ros2::TFMessage> {
  using Wire = tf2_msgs::msg::dds_::TFMessage_;
  using PubSub = tf2_msgs::msg::dds_::TFMessage_PubSubType;
  static void to(const ros2::TFMessage& in, Wire& out) {
    out.transforms_().clear();
    for (const auto& t : in.transforms) {
      geometry_msgs::msg::dds_::TransformStamped_ w;
      rosw::to(t.header, w.header_());
      w.child_frame_id_(t.child_frame_id);
      auto& tr = w.transform_();
      tr.translation_().x_(t.translation.x());
      tr.translation_().y_(t.translation.y());
      tr.translation_().z_(t.translation.z());
      tr.rotation_().x_(t.rotation.x());
      tr.rotation_().y_(t.rotation.y());
      tr.rotation_().z_(t.rotation.z());
      tr.rotation_().w_(t.rotation.w());
      out.transforms_().push_back(std::move(w));
    }
  }
  static void from(Wire& in, ros2::TFMessage& out) {
    out.transforms.clear();
    for (auto& w : in.transforms_()) {
      ros2::TransformStamped t;
      t.header = rosw::from(w.header_());
      t.child_frame_id = std::move(w.child_frame_id_());
      const auto& tr = w.transform_();
      t.translation = {tr.translation_().x_(), tr.translation_().y_(), tr.translation_().z_()};
      t.rotation = Eigen::Quaterniond(tr.rotation_().w_(), tr.rotation_().x_(), tr.rotation_().y_(),
                                      tr.rotation_().z_());
      out.transforms.push_back(std::move(t));
    }
  }
};

template <>
struct FastType<ros2::Odometry> {
  using Wire = nav_msgs::msg::dds_::Odometry_;
  using PubSub = nav_msgs::msg::dds_::Odometry_PubSubType;
  static void to(const ros2::Odometry& in, Wire& out) {
    rosw::to(in.header, out.header_());
    out.child_frame_id_(in.child_frame_id);
    auto& pose = out.pose_().pose_();
    pose.position_().x_(in.position.x());
    pose.position_().y_(in.position.y());
    pose.position_().z_(in.position.z());
    pose.orientation_().x_(in.orientation.x());
    pose.orientation_().y_(in.orientation.y());
    pose.orientation_().z_(in.orientation.z());
    pose.orientation_().w_(in.orientation.w());
    out.pose_().covariance_(in.pose_covariance);
    auto& twist = out.twist_().twist_();
    twist.linear_().x_(in.linear.x());
    twist.linear_().y_(in.linear.y());
    twist.linear_().z_(in.linear.z());
    twist.angular_().x_(in.angular.x());
    twist.angular_().y_(in.angular.y());
    twist.angular_().z_(in.angular.z());
    out.twist_().covariance_(in.twist_covariance);
  }
  static void from(Wire& in, ros2::Odometry& out) {
    out.header = rosw::from(in.header_());
    out.child_frame_id = std::move(in.child_frame_id_());
    const auto& pose = in.pose_().pose_();
    out.position = {pose.position_().x_(), pose.position_().y_(), pose.position_().z_()};
    out.orientation = Eigen::Quaterniond(pose.orientation_().w_(), pose.orientation_().x_(),
                                         pose.orientation_().y_(), pose.orientation_().z_());
    out.pose_covariance = in.pose_().covariance_();
    const auto& twist = in.twist_().twist_();
    out.linear = {twist.linear_().x_(), twist.linear_().y_(), twist.linear_().z_()};
    out.angular = {twist.angular_().x_(), twist.angular_().y_(), twist.angular_().z_()};
    out.twist_covariance = in.twist_().covariance_();
  }
};

template <>
struct FastType<ros2::Marker> {
  using Wire = visualization_msgs::msg::dds_::Marker_;
  using PubSub = visualization_msgs::msg::dds_::Marker_PubSubType;
  static std_msgs::msg::dds_::ColorRGBA_ color(const ros2::ColorRGBA& c) {
    std_msgs::msg::dds_::ColorRGBA_ w;
    w.r_(c.r);
    w.g_(c.g);
    w.b_(c.b);
    w.a_(c.a);
    return w;
  }
  static void to(const ros2::Marker& in, Wire& out) {
    rosw::to(in.header, out.header_());
    out.ns_(in.ns);
    out.id_(in.id);
    out.type_(in.type);
    out.action_(in.action);
    out.pose_().position_().x_(in.position.x());
    out.pose_().position_().y_(in.position.y());
    out.pose_().position_().z_(in.position.z());
    out.pose_().orientation_().x_(in.orientation.x());
    out.pose_().orientation_().y_(in.orientation.y());
    out.pose_().orientation_().z_(in.orientation.z());
    out.pose_().orientation_().w_(in.orientation.w());
    out.scale_().x_(in.scale.x());
    out.scale_().y_(in.scale.y());
    out.scale_().z_(in.scale.z());
    out.color_(color(in.color));
    out.lifetime_().sec_(in.lifetime.sec);
    out.lifetime_().nanosec_(in.lifetime.nanosec);
    out.frame_locked_(in.frame_locked);
    out.points_().clear();
    out.points_().reserve(in.points.size());
    for (const Vec3d& p : in.points) {
      geometry_msgs::msg::dds_::Point_ w;
      w.x_(p.x());
      w.y_(p.y());
      w.z_(p.z());
      out.points_().push_back(w);
    }
    out.colors_().clear();
    for (const auto& c : in.colors) out.colors_().push_back(color(c));
  }
  static void from(Wire& in, ros2::Marker& out) {
    out.header = rosw::from(in.header_());
    out.ns = std::move(in.ns_());
    out.id = in.id_();
    out.type = in.type_();
    out.action = in.action_();
    const auto& p = in.pose_();
    out.position = {p.position_().x_(), p.position_().y_(), p.position_().z_()};
    out.orientation = Eigen::Quaterniond(p.orientation_().w_(), p.orientation_().x_(), p.orientation_().y_(),
                                         p.orientation_().z_());
    out.scale = {in.scale_().x_(), in.scale_().y_(), in.scale_().z_()};
    out.color = {in.color_().r_(), in.color_().g_(), in.color_().b_(), in.color_().a_()};
    out.lifetime = {in.lifetime_().sec_(), in.lifetime_().nanosec_()};
    out.frame_locked = in.frame_locked_();
    out.points.clear();
    out.points.reserve(in.points_().size());
    for (const auto& w : in.points_()) out.points.emplace_back(w.x_(), w.y_(), w.z_());
    out.colors.clear();
    for (const auto& c : in.colors_()) out.colors.push_back({c.r_(), c.g_(), c.b_(), c.a_()});
  }
};

template <>
struct FastType<msg::ServerStatus> {
  using Wire = dnmap_msgs::ServerStatus;
  using PubSub = dnmap_msgs::ServerStatusPubSubType;
  static void to(const msg::ServerStatus& in, Wire& out) {
    out.server_id(in.server_id);
    to_wire(in.stamp, out.stamp());
    out.robots().clear();
    for (const auto& r : in.robots) {
      dnmap_msgs::RobotCounts c;
      c.robot_id(r.robot_id);
      c.submaps_accepted(r.submaps_accepted);
      c.submaps_duplicate(r.submaps_duplicate);
      c.submaps_rejected(r.submaps_rejected);
      c.points_accepted(r.points_accepted);
      c.last_seq(r.last_seq);
      c.last_pose().position().x(r.last_position.x());
      c.last_pose().position().y(r.last_position.y());
      c.last_pose().position().z(r.last_position.z());
      c.last_pose().orientation().x(r.last_orientation.x());
      c.last_pose().orientation().y(r.last_orientation.y());
      c.last_pose().orientation().z(r.last_orientation.z());
      c.last_pose().orientation().w(r.last_orientation.w());
      out.robots().push_back(std::move(c));
    }
    out.queue_depth(in.queue_depth);
    out.training_rate(in.training_rate);
    out.model_version(in.model_version);
    out.work().clear();
    for (const auto& w : in.work) {
      dnmap_msgs::RegionWork c;
      c.region_x(w.region_x);
      c.region_y(w.region_y);
      c.oldest_unpublished_age_s(w.oldest_unpublished_age_s);
      c.refine_iterations_left(w.refine_iterations_left);
      out.work().push_back(c);
    }
    out.quarantined().clear();
    for (const auto& q : in.quarantined) {
      dnmap_msgs::Quarantined c;
      c.region_x(q.region_x);
      c.region_y(q.region_y);
      c.robot_id(q.robot_id);
      c.seq(q.seq);
      c.failures(q.failures);
      c.reason(q.reason);
      out.quarantined().push_back(std::move(c));
    }
    out.shards(in.shards);
    out.region_size(in.region_size);
    out.region_margin(in.region_margin);
    out.caught_up(in.caught_up);
    out.handoffs(in.handoffs);
  }
  static void from(Wire& in, msg::ServerStatus& out) {
    out.server_id = std::move(in.server_id());
    out.stamp = from_wire(in.stamp());
    out.robots.clear();
    for (auto& c : in.robots()) {
      const auto& p = c.last_pose();
      out.robots.push_back({std::move(c.robot_id()), c.submaps_accepted(), c.submaps_duplicate(),
                            c.submaps_rejected(), c.points_accepted(), c.last_seq(),
                            Vec3d(p.position().x(), p.position().y(), p.position().z()),
                            Eigen::Quaterniond(p.orientation().w(), p.orientation().x(), p.orientation().y(),
                                               p.orientation().z())});
    }
    out.queue_depth = in.queue_depth();
    out.training_rate = in.training_rate();
    out.model_version = in.model_version();
    out.work.clear();
    for (const auto& c : in.work())
      out.work.push_back({c.region_x(), c.region_y(), c.oldest_unpublished_age_s(), c.refine_iterations_left()});
    out.quarantined.clear();
    for (auto& c : in.quarantined())
      out.quarantined.push_back(
          {c.region_x(), c.region_y(), std::move(c.robot_id()), c.seq(), c.failures(), std::move(c.reason())});
    out.shards = std::move(in.shards());
    out.region_size = in.region_size();
    out.region_margin = in.region_margin();
    out.caught_up = in.caught_up();
    out.handoffs = std::move(in.handoffs());
  }
};

// ---- QoS ------------------------------------------------------------------------------------

template <class Q>
void apply_common(const TopicQos& qos, const ResolvedLimits& limits, Q& q) {
  q.reliability().kind = qos.reliable ? fdds::RELIABLE_RELIABILITY_QOS : fdds::BEST_EFFORT_RELIABILITY_QOS;
  q.reliability().max_blocking_time = to_duration(qos.max_blocking);
  q.durability().kind = qos.durability == Durability::transient_local ? fdds::TRANSIENT_LOCAL_DURABILITY_QOS
                                                                      : fdds::VOLATILE_DURABILITY_QOS;
  q.history().kind = qos.keep_all ? fdds::KEEP_ALL_HISTORY_QOS : fdds::KEEP_LAST_HISTORY_QOS;
  q.history().depth = qos.keep_all ? 1 : qos.depth;
  q.resource_limits().max_samples = limits.max_samples;
  q.resource_limits().max_instances = limits.max_instances;
  q.resource_limits().max_samples_per_instance = limits.max_samples_per_instance;
  // Preallocate little: samples are multi-megabyte and grow on demand.
  q.resource_limits().allocated_samples = std::min<int32_t>(16, limits.max_samples);
  q.endpoint().history_memory_policy = eprosima::fastrtps::rtps::PREALLOCATED_WITH_REALLOC_MEMORY_MODE;
}

// ---- participant, writers, readers ----------------------------------------------------------

// The partitions every discovered remote writer announced, by its GUID: where a sample came from (Fast DDS
// 2.9 does not implement DataReader::get_matched_publication_data).
class WriterPartitions final : public fdds::DomainParticipantListener {
 public:
  void on_publisher_discovery(fdds::DomainParticipant*, eprosima::fastrtps::rtps::WriterDiscoveryInfo&& info) override {
    using Status = eprosima::fastrtps::rtps::WriterDiscoveryInfo::DISCOVERY_STATUS;
    std::lock_guard lock(mutex_);
    if (info.status == Status::REMOVED_WRITER) {
      partitions_.erase(info.info.guid());
    } else {
      partitions_[info.info.guid()] = info.info.m_qos.m_partition.names();
    }
  }
  std::optional<std::vector<std::string>> find(const eprosima::fastrtps::rtps::GUID_t& writer) const {
    std::lock_guard lock(mutex_);
    const auto it = partitions_.find(writer);
    if (it == partitions_.end()) return std::nullopt;
    return it->second;
  }

 private:
  mutable std::mutex mutex_;
  std::map<eprosima::fastrtps::rtps::GUID_t, std::vector<std::string>> partitions_;
};

// The vendor entities, shared by the participant and its endpoints so that an endpoint that
// outlives its Participant object still deletes itself safely.
struct FastCore {
  std::mutex mutex;
  std::set<std::string> registered;
  WriterPartitions writers;  // outlives the participant it listens to (declared before it is deleted)
  fdds::DomainParticipant* participant = nullptr;
  // One publisher and one subscriber per set of partitions (the empty set: the default partition).
  std::map<std::vector<std::string>, fdds::Publisher*> publishers;
  std::map<std::vector<std::string>, fdds::Subscriber*> subscribers;
  bool secure = false;

  ~FastCore() {
    if (participant == nullptr) return;
    participant->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant);
  }

  fdds::Publisher* publisher(const std::vector<std::string>& partitions) {
    return group(publishers, partitions, fdds::PUBLISHER_QOS_DEFAULT, "publisher",
                 [this](const fdds::PublisherQos& q) { return participant->create_publisher(q); });
  }
  fdds::Subscriber* subscriber(const std::vector<std::string>& partitions) {
    return group(subscribers, partitions, fdds::SUBSCRIBER_QOS_DEFAULT, "subscriber",
                 [this](const fdds::SubscriberQos& q) { return participant->create_subscriber(q); });
  }
  template <class Group, class Qos, class Create>
  Group* group(std::map<std::vector<std::string>, Group*>& groups, const std::vector<std::string>& partitions,
               Qos qos, const char* what, const Create& create) {
    std::lock_guard lock(mutex);
    auto& g = groups[partitions];
    if (g == nullptr) {
      for (const auto& name : partitions) qos.partition().push_back(name.c_str());
      g = create(qos);
      if (g == nullptr) throw Error(std::string("fastdds: cannot create a ") + what + denied_hint());
    }
    return g;
  }
  std::string denied_hint() const {
    return secure ? " (not allowed by this participant's permissions?)" : "";
  }

  // One Topic per name per participant, shared by its writers and readers.
  template <class Plain>
  fdds::Topic* topic(const std::string& name) {
    std::lock_guard lock(mutex);
    fdds::TypeSupport type(new fastdds_wire::Guarded<typename FastType<Plain>::PubSub>());
    const std::string type_name = type.get_type_name();
    if (registered.insert(type_name).second) {
      if (type.register_type(participant) != ReturnCode_t::RETCODE_OK) {
        throw Error("fastdds: cannot register type " + type_name);
      }
    }
    if (auto* existing = participant->lookup_topicdescription(name)) {
      if (existing->get_type_name() != type_name) {
        throw Error("fastdds: topic " + name + " already carries " + existing->get_type_name() + ", not " +
                    type_name);
      }
      return static_cast<fdds::Topic*>(existing);
    }
    fdds::Topic* t = participant->create_topic(name, type_name, fdds::TOPIC_QOS_DEFAULT);
    if (t == nullptr) throw Error("fastdds: cannot create topic " + name + denied_hint());
    return t;
  }
};

template <class Plain>
class FastWriter final : public detail::WriterImpl {
 public:
  FastWriter(std::shared_ptr<FastCore> core, const std::string& name, const TopicQos& qos)
      : core_(std::move(core)), topic_name_(name) {
    const ResolvedLimits limits = resolve_limits(qos, name);
    fdds::DataWriterQos wqos = fdds::DATAWRITER_QOS_DEFAULT;
    apply_common(qos, limits, wqos);
    // Fast DDS heartbeats only periodically after the last write: acks wait for the next one.
    wqos.reliable_writer_qos().times.heartbeatPeriod = to_duration(qos.heartbeat);
    publisher_ = core_->publisher(qos.partitions);
    writer_ = publisher_->create_datawriter(core_->topic<Plain>(name), wqos);
    if (writer_ == nullptr) throw Error("fastdds: cannot create a writer on topic " + name + core_->denied_hint());
  }
  ~FastWriter() override { publisher_->delete_datawriter(writer_); }

  void write(const void* message) override {
    typename FastType<Plain>::Wire wire;
    FastType<Plain>::to(*static_cast<const Plain*>(message), wire);
    if (!writer_->write(&wire))
      throw Error("fastdds: write on topic " + topic_name_ + " failed (history full?)");
  }
  MatchStatus match_status() override {
    fdds::PublicationMatchedStatus s;
    writer_->get_publication_matched_status(s);
    return {s.current_count, s.total_count, 0};
  }
  bool wait_for_acknowledgments(std::chrono::milliseconds timeout) override {
    return writer_->wait_for_acknowledgments(to_duration(timeout)) == ReturnCode_t::RETCODE_OK;
  }

 private:
  std::shared_ptr<FastCore> core_;
  std::string topic_name_;
  fdds::Publisher* publisher_ = nullptr;
  fdds::DataWriter* writer_ = nullptr;
};

template <class Plain>
class FastReader final : public detail::ReaderImpl {
 public:
  FastReader(std::shared_ptr<FastCore> core, const std::string& name, const TopicQos& qos)
      : core_(std::move(core)), topic_name_(name) {
    const ResolvedLimits limits = resolve_limits(qos, name);
    fdds::DataReaderQos rqos = fdds::DATAREADER_QOS_DEFAULT;
    apply_common(qos, limits, rqos);
    subscriber_ = core_->subscriber(qos.partitions);
    reader_ = subscriber_->create_datareader(core_->topic<Plain>(name), rqos);
    if (reader_ == nullptr) throw Error("fastdds: cannot create a reader on topic " + name + core_->denied_hint());
  }
  ~FastReader() override { subscriber_->delete_datareader(reader_); }

  bool take(void* message, SampleOrigin* origin) override {
    typename FastType<Plain>::Wire wire;
    fdds::SampleInfo info;
    for (;;) {
      fastdds_wire::undecodable_sample() = false;
      if (reader_->take_next_sample(&wire, &info) != ReturnCode_t::RETCODE_OK) break;
      if (!info.valid_data) continue;  // instance state changes carry no data
      if (fastdds_wire::undecodable_sample()) {  // taken, so it is gone; nothing to answer
        std::fprintf(stderr, "[dnmap transport] fastdds: dropped an undecodable sample on %s\n",
                     topic_name_.c_str());
        continue;
      }
      if (origin != nullptr) {
        const auto partitions = core_->writers.find(info.sample_identity.writer_guid());
        origin->known = partitions.has_value();
        origin->partitions = partitions.value_or(std::vector<std::string>{});
      }
      FastType<Plain>::from(wire, *static_cast<Plain*>(message));
      return true;
    }
    return false;
  }
  bool wait_for_data(std::chrono::milliseconds timeout) override {
    return reader_->wait_for_unread_message(to_duration(timeout));
  }
  MatchStatus match_status() override {
    fdds::SubscriptionMatchedStatus s;
    reader_->get_subscription_matched_status(s);
    return {s.current_count, s.total_count, 0};
  }

 private:
  std::shared_ptr<FastCore> core_;
  std::string topic_name_;
  fdds::Subscriber* subscriber_ = nullptr;
  fdds::DataReader* reader_ = nullptr;
};

// ---- test-time loss injection (dnmap/transport/fault_injection.hpp) ---------------------------

std::atomic<uint64_t> g_injected_messages{0}, g_injected_dropped{0};

// The drop probability kFastddsDropPercentVariable asks for; 0: off.
double requested_drop_probability() {
  const char* v = std::getenv(kFastddsDropPercentVariable);
  if (v == nullptr || *v == '\0') return 0.0;
  char* end = nullptr;
  const double percent = std::strtod(v, &end);
  if (end == v || *end != '\0' || !std::isfinite(percent) || percent < 0.0 || percent > 100.0)
    throw Error(std::string(kFastddsDropPercentVariable) +
                " (a test fault injector) must be a percentage in [0, 100], got '" + v + "'");
  return percent / 100.0;
}

// One participant's injector: a Bernoulli draw per outgoing RTPS message (per destination), counted.
struct LossInjector {
  explicit LossInjector(double p) : probability(p), rng(std::random_device{}()) {}
  bool drop() {
    bool dropped;
    {
      std::lock_guard lock(mutex);
      dropped = std::bernoulli_distribution(probability)(rng);
    }
    ++messages;
    ++g_injected_messages;
    if (dropped) ++this->dropped, ++g_injected_dropped;
    return dropped;
  }
  const double probability;
  std::mutex mutex;
  std::minstd_rand rng;
  std::atomic<uint64_t> messages{0}, dropped{0};
};

// Replaces every UDPv4 transport of `pqos` (all of them: the built-in ones when it names none) with Fast
// DDS's test transport on the same settings, dropping through `injector`. Other transports (shared
// memory) are refused: loss on them would not be loss on a network.
void inject_loss(fdds::DomainParticipantQos& pqos, const std::shared_ptr<LossInjector>& injector) {
  namespace frtps = eprosima::fastdds::rtps;
  auto& transports = pqos.transport().user_transports;
  if (pqos.transport().use_builtin_transports) {
    transports.push_back(std::make_shared<frtps::UDPv4TransportDescriptor>());
    pqos.transport().use_builtin_transports = false;
  }
  for (auto& t : transports) {
    const auto udp = std::dynamic_pointer_cast<frtps::UDPv4TransportDescriptor>(t);
    if (!udp)
      throw Error(std::string(kFastddsDropPercentVariable) +
                  " needs UDPv4 transports only (the profile has another)");
    auto test = std::make_shared<frtps::test_UDPv4TransportDescriptor>();
    test->sendBufferSize = udp->sendBufferSize;
    test->receiveBufferSize = udp->receiveBufferSize;
    test->interfaceWhiteList = udp->interfaceWhiteList;
    test->maxMessageSize = udp->maxMessageSize;
    test->maxInitialPeersRange = udp->maxInitialPeersRange;
    test->TTL = udp->TTL;
    test->messages_filter_ = [injector](eprosima::fastrtps::rtps::CDRMessage_t&) { return injector->drop(); };
    t = test;
  }
}

// Fast DDS logs (e.g. its XML parser's errors about a FASTRTPS_DEFAULT_PROFILES_FILE) go to stdout by
// default, where our tools print JSON: every kind goes to stderr instead. Before the factory exists, which
// parses that file when first created.
void log_to_stderr() {
  static std::once_flag once;
  std::call_once(once, [] {
    fdds::Log::ClearConsumers();
    auto consumer = std::make_unique<fdds::StdoutErrConsumer>();
    consumer->stderr_threshold(fdds::Log::Kind::Info);
    fdds::Log::RegisterConsumer(std::move(consumer));
  });
}

class FastParticipant final : public Participant {
 public:
  explicit FastParticipant(const ParticipantConfig& config)
      : Participant(Vendor::fastdds, config.domain_id, config.security.has_value()),
        core_(std::make_shared<FastCore>()) {
    log_to_stderr();
    if (!std::filesystem::is_regular_file(config.profile_file)) {
      throw Error("fastdds: profile file " + config.profile_file + " does not exist");
    }
    auto* factory = fdds::DomainParticipantFactory::get_instance();
    fdds::DomainParticipantQos pqos;
    std::string source;
    const char* env_file = std::getenv("FASTRTPS_DEFAULT_PROFILES_FILE");
    if (config.fastdds_profile.empty() && env_file != nullptr && config.profile_file == env_file) {
      // The file Fast DDS loads itself: its default participant profile is the default QoS.
      factory->load_profiles();
      factory->get_default_participant_qos(pqos);
      source = "the default profile of " + config.profile_file;
    } else {
      const std::string profile = config.fastdds_profile.empty()
                                      ? fastdds_participant_profile(config.profile_file)
                                      : config.fastdds_profile;
      // Loaded explicitly: without it Fast DDS would use its default (multicast, all interfaces).
      if (factory->load_XML_profiles_file(config.profile_file) != ReturnCode_t::RETCODE_OK) {
        throw Error("fastdds: cannot load profile file " + config.profile_file);
      }
      if (factory->get_participant_qos_from_profile(profile, pqos) != ReturnCode_t::RETCODE_OK) {
        throw Error("fastdds: no participant profile '" + profile + "' in " + config.profile_file);
      }
      source = "profile '" + profile + "' in " + config.profile_file;
    }
    if (config.security) add_security(*config.security, pqos);
    if (const double p = requested_drop_probability(); p > 0.0) {
      loss_ = std::make_shared<LossInjector>(p);
      inject_loss(pqos, loss_);
      std::fprintf(stderr,
                   "[dnmap transport] fastdds: TEST FAULT INJECTION (%s): dropping each outgoing RTPS "
                   "message with probability %.3f\n",
                   kFastddsDropPercentVariable, p);
    }
    core_->secure = config.security.has_value();
    // Discovery callbacks only (where a sample came from); statuses are polled.
    core_->participant =
        factory->create_participant(config.domain_id, pqos, &core_->writers, fdds::StatusMask::none());
    if (core_->participant == nullptr) {
      throw Error("fastdds: no participant from " + source +
                  (config.security ? " with DDS-Security: check the identity, CA, governance and permissions "
                                     "files (and that the certificate is not revoked; Fast DDS logged why above)"
                                   : ""));
    }
  }

  ~FastParticipant() override {
    if (loss_)
      std::fprintf(stderr,
                   "[dnmap transport] fastdds: fault injection dropped %llu of %llu outgoing RTPS messages\n",
                   static_cast<unsigned long long>(loss_->dropped.load()),
                   static_cast<unsigned long long>(loss_->messages.load()));
  }

 private:
  // The builtin plugins (docs/security.md); Fast DDS takes file:// URIs.
  static void add_security(const SecurityFiles& f, fdds::DomainParticipantQos& pqos) {
    auto& props = pqos.properties().properties();
    const auto set = [&](const std::string& name, const std::string& value) { props.emplace_back(name, value); };
    const std::string auth = "dds.sec.auth.builtin.PKI-DH.";
    set("dds.sec.auth.plugin", "builtin.PKI-DH");
    set(auth + "identity_ca", "file://" + f.identity_ca);
    set(auth + "identity_certificate", "file://" + f.identity_certificate);
    set(auth + "private_key", "file://" + f.private_key);
    if (!f.crl.empty()) set(auth + "identity_crl", "file://" + f.crl);
    if (f.access_control) {
      const std::string access = "dds.sec.access.builtin.Access-Permissions.";
      set("dds.sec.access.plugin", "builtin.Access-Permissions");
      set(access + "permissions_ca", "file://" + f.permissions_ca);
      set(access + "governance", "file://" + f.governance);
      set(access + "permissions", "file://" + f.permissions);
    }
    set("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");
  }

 protected:
  std::unique_ptr<detail::WriterImpl> make_writer(MessageType type, const std::string& topic,
                                                  const TopicQos& qos) override {
    switch (type) {
      case MessageType::submap:
        return std::make_unique<FastWriter<Submap>>(core_, topic, qos);
      case MessageType::submap_ack:
        return std::make_unique<FastWriter<msg::SubmapAck>>(core_, topic, qos);
      case MessageType::global_model:
        return std::make_unique<FastWriter<msg::GlobalModel>>(core_, topic, qos);
      case MessageType::tile_update:
        return std::make_unique<FastWriter<msg::TileUpdate>>(core_, topic, qos);
      case MessageType::server_status:
        return std::make_unique<FastWriter<msg::ServerStatus>>(core_, topic, qos);
      case MessageType::ros_point_cloud:
        return std::make_unique<FastWriter<ros2::PointCloud2>>(core_, topic, qos);
      case MessageType::ros_tf:
        return std::make_unique<FastWriter<ros2::TFMessage>>(core_, topic, qos);
      case MessageType::ros_odometry:
        return std::make_unique<FastWriter<ros2::Odometry>>(core_, topic, qos);
      case MessageType::ros_marker:
        return std::make_unique<FastWriter<ros2::Marker>>(core_, topic, qos);
    }
    throw Error("fastdds: unknown message type");
  }
  std::unique_ptr<detail::ReaderImpl> make_reader(MessageType type, const std::string& topic,
                                                  const TopicQos& qos) override {
    switch (type) {
      case MessageType::submap:
        return std::make_unique<FastReader<Submap>>(core_, topic, qos);
      case MessageType::submap_ack:
        return std::make_unique<FastReader<msg::SubmapAck>>(core_, topic, qos);
      case MessageType::global_model:
        return std::make_unique<FastReader<msg::GlobalModel>>(core_, topic, qos);
      case MessageType::tile_update:
        return std::make_unique<FastReader<msg::TileUpdate>>(core_, topic, qos);
      case MessageType::server_status:
        return std::make_unique<FastReader<msg::ServerStatus>>(core_, topic, qos);
      case MessageType::ros_point_cloud:
        return std::make_unique<FastReader<ros2::PointCloud2>>(core_, topic, qos);
      case MessageType::ros_tf:
        return std::make_unique<FastReader<ros2::TFMessage>>(core_, topic, qos);
      case MessageType::ros_odometry:
        return std::make_unique<FastReader<ros2::Odometry>>(core_, topic, qos);
      case MessageType::ros_marker:
        return std::make_unique<FastReader<ros2::Marker>>(core_, topic, qos);
    }
    throw Error("fastdds: unknown message type");
  }

 private:
  std::shared_ptr<FastCore> core_;
  std::shared_ptr<LossInjector> loss_;  // null: no fault injection (always, outside tests)
};

}  // namespace

std::unique_ptr<Participant> make_fastdds_participant(const ParticipantConfig& config) {
  return std::make_unique<FastParticipant>(config);
}

InjectedLoss fastdds_injected_loss() {
  return {g_injected_messages.load(), g_injected_dropped.load()};
}

}  // namespace dnmap::transport
