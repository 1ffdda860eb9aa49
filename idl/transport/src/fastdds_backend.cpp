// Fast DDS 2.9 backend. The only file (with its generated types) that sees Fast DDS headers.
#include <cstring>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <filesystem>
#include <mutex>
#include <set>

#include "backends.hpp"
#include "dnmap/submap.hpp"
#include "dnmap/types.hpp"
#include "dnmapPubSubTypes.h"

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
  static void to(const Submap& in, Wire& out) {
    out.robot_id(in.robot_id);
    out.seq(in.sequence);
    to_wire(msg::to_time(in.stamp), out.stamp());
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
  static void from(Wire& in, Submap& out) {
    if (in.points().size() % 3 != 0) {
      throw MalformedSubmap(
          in.robot_id(), in.seq(),
          "points has " + std::to_string(in.points().size()) + " floats, not a multiple of 3");
    }
    out.robot_id = std::move(in.robot_id());
    out.sequence = in.seq();
    out.stamp = msg::to_seconds(from_wire(in.stamp()));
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
  }
  static void from(Wire& in, msg::SubmapAck& out) {
    out.robot_id = std::move(in.robot_id());
    out.seq = in.seq();
    out.status = static_cast<msg::AckStatus>(in.status());
    out.reason = std::move(in.reason());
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

// The vendor entities, shared by the participant and its endpoints so that an endpoint that
// outlives its Participant object still deletes itself safely.
struct FastCore {
  std::mutex mutex;
  std::set<std::string> registered;
  fdds::DomainParticipant* participant = nullptr;
  fdds::Publisher* publisher = nullptr;
  fdds::Subscriber* subscriber = nullptr;

  ~FastCore() {
    if (participant == nullptr) return;
    participant->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant);
  }

  // One Topic per name per participant, shared by its writers and readers.
  template <class Plain>
  fdds::Topic* topic(const std::string& name) {
    std::lock_guard lock(mutex);
    fdds::TypeSupport type(new typename FastType<Plain>::PubSub());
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
    if (t == nullptr) throw Error("fastdds: cannot create topic " + name);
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
    writer_ = core_->publisher->create_datawriter(core_->topic<Plain>(name), wqos);
    if (writer_ == nullptr) throw Error("fastdds: cannot create a writer on topic " + name);
  }
  ~FastWriter() override { core_->publisher->delete_datawriter(writer_); }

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
  fdds::DataWriter* writer_ = nullptr;
};

template <class Plain>
class FastReader final : public detail::ReaderImpl {
 public:
  FastReader(std::shared_ptr<FastCore> core, const std::string& name, const TopicQos& qos)
      : core_(std::move(core)) {
    const ResolvedLimits limits = resolve_limits(qos, name);
    fdds::DataReaderQos rqos = fdds::DATAREADER_QOS_DEFAULT;
    apply_common(qos, limits, rqos);
    reader_ = core_->subscriber->create_datareader(core_->topic<Plain>(name), rqos);
    if (reader_ == nullptr) throw Error("fastdds: cannot create a reader on topic " + name);
  }
  ~FastReader() override { core_->subscriber->delete_datareader(reader_); }

  bool take(void* message) override {
    typename FastType<Plain>::Wire wire;
    fdds::SampleInfo info;
    while (reader_->take_next_sample(&wire, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;  // instance state changes carry no data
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
  fdds::DataReader* reader_ = nullptr;
};

class FastParticipant final : public Participant {
 public:
  explicit FastParticipant(const ParticipantConfig& config)
      : Participant(Vendor::fastdds, config.domain_id), core_(std::make_shared<FastCore>()) {
    if (!std::filesystem::is_regular_file(config.profile_file)) {
      throw Error("fastdds: profile file " + config.profile_file + " does not exist");
    }
    auto* factory = fdds::DomainParticipantFactory::get_instance();
    // Loaded explicitly: without it Fast DDS would use its default (multicast, all interfaces).
    if (factory->load_XML_profiles_file(config.profile_file) != ReturnCode_t::RETCODE_OK) {
      throw Error("fastdds: cannot load profile file " + config.profile_file);
    }
    core_->participant = factory->create_participant_with_profile(config.domain_id, config.fastdds_profile);
    if (core_->participant == nullptr) {
      throw Error("fastdds: no participant from profile '" + config.fastdds_profile + "' in " +
                  config.profile_file);
    }
    core_->publisher = core_->participant->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
    core_->subscriber = core_->participant->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
    if (core_->publisher == nullptr || core_->subscriber == nullptr) {
      throw Error("fastdds: cannot create publisher/subscriber");
    }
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
    }
    throw Error("fastdds: unknown message type");
  }

 private:
  std::shared_ptr<FastCore> core_;
};

}  // namespace

std::unique_ptr<Participant> make_fastdds_participant(const ParticipantConfig& config) {
  return std::make_unique<FastParticipant>(config);
}

}  // namespace dnmap::transport
