// Cyclone DDS 0.10 backend (C API). The only file (with its generated types) that sees Cyclone headers.
#include <dds/dds.h>

#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>
#include <vector>

#include "backends.hpp"
#include "cyclone_submap.hpp"
#include "dnmap.h"
#include "ros2.h"
#include "dnmap/submap.hpp"
#include "dnmap/types.hpp"

namespace dnmap::transport {
namespace {

static_assert(sizeof(Vec3f) == 3 * sizeof(float), "points cross the wire as packed floats");

[[noreturn]] void fail(const std::string& what, dds_return_t rc) {
  throw Error("cyclonedds: " + what + ": " + dds_strretcode(rc));
}
dds_entity_t check(dds_entity_t e, const std::string& what) {
  if (e < 0) fail(what, e);
  return e;
}

// ---- conversions between msg:: and the generated C structs ----------------------------------
// to(): the C struct borrows the plain struct's buffers (never freed by us, _release = false).
// from(): copies out of a loaned sample.

char* borrow(const std::string& s) {
  return const_cast<char*>(s.c_str());
}
template <class Seq, class V>
Seq borrow_seq(const V& v) {
  Seq seq{};
  seq._maximum = seq._length = static_cast<uint32_t>(v.size());
  seq._buffer = const_cast<typename V::value_type*>(v.data());
  seq._release = false;
  return seq;
}
template <class V, class Seq>
V copy_seq(const Seq& seq) {
  if (seq._length == 0 || seq._buffer == nullptr) return {};
  return V(seq._buffer, seq._buffer + seq._length);
}
std::string copy_str(const char* s) {
  return s ? std::string(s) : std::string();
}

template <class Plain>
struct CycloneType;

template <>
struct CycloneType<Submap> {
  using Wire = dnmap_msgs_Submap;
  static const dds_topic_descriptor_t* desc() { return &dnmap_msgs_Submap_desc; }
  struct Holder {
    Wire wire{};
  };
  static void to(const Submap& in, Holder& h) { cyclone_wire::submap_to_wire(in, h.wire); }
  static void from(const Wire& w, Submap& out) { cyclone_wire::submap_from_wire(w, out); }
};

template <>
struct CycloneType<msg::SubmapAck> {
  using Wire = dnmap_msgs_SubmapAck;
  static const dds_topic_descriptor_t* desc() { return &dnmap_msgs_SubmapAck_desc; }
  struct Holder {
    Wire wire{};
  };
  static void to(const msg::SubmapAck& in, Holder& h) {
    h.wire.robot_id = borrow(in.robot_id);
    h.wire.seq = in.seq;
    h.wire.status = static_cast<dnmap_msgs_AckStatus>(in.status);
    h.wire.reason = borrow(in.reason);
    h.wire.server_id = borrow(in.server_id);
    h.wire.owners = borrow(in.owners);
  }
  static void from(const Wire& w, msg::SubmapAck& out) {
    out.robot_id = copy_str(w.robot_id);
    out.seq = w.seq;
    out.status = static_cast<msg::AckStatus>(w.status);
    out.reason = copy_str(w.reason);
    out.server_id = copy_str(w.server_id);
    out.owners = copy_str(w.owners);
  }
};

template <>
struct CycloneType<msg::GlobalModel> {
  using Wire = dnmap_msgs_GlobalModel;
  static const dds_topic_descriptor_t* desc() { return &dnmap_msgs_GlobalModel_desc; }
  struct Holder {
    Wire wire{};
  };
  static void to(const msg::GlobalModel& in, Holder& h) {
    h.wire.model_id = borrow(in.model_id);
    h.wire.version = in.version;
    h.wire.payload = borrow_seq<dds_sequence_octet>(in.payload);
  }
  static void from(const Wire& w, msg::GlobalModel& out) {
    out.model_id = copy_str(w.model_id);
    out.version = w.version;
    out.payload = copy_seq<std::vector<uint8_t>>(w.payload);
  }
};

template <>
struct CycloneType<msg::TileUpdate> {
  using Wire = dnmap_msgs_TileUpdate;
  static const dds_topic_descriptor_t* desc() { return &dnmap_msgs_TileUpdate_desc; }
  struct Holder {
    Wire wire{};
  };
  static void to(const msg::TileUpdate& in, Holder& h) {
    h.wire.region_x = in.region_x;
    h.wire.region_y = in.region_y;
    h.wire.tile_version = in.tile_version;
    h.wire.model_version = in.model_version;
    h.wire.op = static_cast<dnmap_msgs_TileOp>(in.op);
    h.wire.payload = borrow_seq<dds_sequence_octet>(in.payload);
  }
  static void from(const Wire& w, msg::TileUpdate& out) {
    out.region_x = w.region_x;
    out.region_y = w.region_y;
    out.tile_version = w.tile_version;
    out.model_version = w.model_version;
    out.op = static_cast<msg::TileOp>(w.op);
    out.payload = copy_seq<std::vector<uint8_t>>(w.payload);
  }
};

// ROS 2's types (idl/ros2.idl).
std_msgs_msg_dds__Header_ borrow_header(const ros2::Header& in) {
  return {{in.stamp.sec, in.stamp.nanosec}, borrow(in.frame_id)};
}
ros2::Header copy_header(const std_msgs_msg_dds__Header_& w) {
  return {{w.stamp_.sec_, w.stamp_.nanosec_}, copy_str(w.frame_id_)};
}

template <>
struct CycloneType<ros2::PointCloud2> {
  using Wire = sensor_msgs_msg_dds__PointCloud2_;
  static const dds_topic_descriptor_t* desc() { return &sensor_msgs_msg_dds__PointCloud2__desc; }
  struct Holder {
    Wire wire{};
    std::vector<sensor_msgs_msg_dds__PointField_> fields;
  };
  static void to(const ros2::PointCloud2& in, Holder& h) {
    Wire& w = h.wire;
    w.header_ = borrow_header(in.header);
    w.height_ = in.height;
    w.width_ = in.width;
    h.fields.clear();
    for (const auto& f : in.fields) h.fields.push_back({borrow(f.name), f.offset, f.datatype, f.count});
    w.fields_ = borrow_seq<dds_sequence_sensor_msgs_msg_dds__PointField_>(h.fields);
    w.is_bigendian_ = in.is_bigendian;
    w.point_step_ = in.point_step;
    w.row_step_ = in.row_step;
    w.data_ = borrow_seq<dds_sequence_octet>(in.data);
    w.is_dense_ = in.is_dense;
  }
  static void from(const Wire& w, ros2::PointCloud2& out) {
    out.header = copy_header(w.header_);
    out.height = w.height_;
    out.width = w.width_;
    out.fields.clear();
    for (uint32_t i = 0; i < w.fields_._length; ++i) {
      const auto& f = w.fields_._buffer[i];
      out.fields.push_back({copy_str(f.name_), f.offset_, f.datatype_, f.count_});
    }
    out.is_bigendian = w.is_bigendian_;
    out.point_step = w.point_step_;
    out.row_step = w.row_step_;
    out.data = copy_seq<std::vector<uint8_t>>(w.data_);
    out.is_dense = w.is_dense_;
  }
};

template <>
struct CycloneType<ros2::TFMessage> {
  using Wire = tf2_msgs_msg_dds__TFMessage_;
  static const dds_topic_descriptor_t* desc() { return &tf2_msgs_msg_dds__TFMessage__desc; }
  struct Holder {
    Wire wire{};
    std::vector<geometry_msgs_msg_dds__TransformStamped_> transforms;
  };
  static void to(const ros2::TFMessage& in, Holder& h) {
    h.transforms.clear();
    for (const auto& t : in.transforms)
      h.transforms.push_back({borrow_header(t.header), borrow(t.child_frame_id),
                              {{t.translation.x(), t.translation.y(), t.translation.z()},
                               {t.rotation.x(), t.rotation.y(), t.rotation.z(), t.rotation.w()}}});
    h.wire.transforms_ = borrow_seq<dds_sequence_geometry_msgs_msg_dds__TransformStamped_>(h.transforms);
  }
  static void from(const Wire& w, ros2::TFMessage& out) {
    out.transforms.clear();
    for (uint32_t i = 0; i < w.transforms_._length; ++i) {
      const auto& c = w.transforms_._buffer[i];
      ros2::TransformStamped t;
      t.header = copy_header(c.header_);
      t.child_frame_id = copy_str(c.child_frame_id_);
      const auto& tr = c.transform_;
      t.translation = {tr.translation_.x_, tr.translation_.y_, tr.translation_.z_};
      t.rotation = Eigen::Quaterniond(tr.rotation_.w_, tr.rotation_.x_, tr.rotation_.y_, tr.rotation_.z_);
      out.transforms.push_back(std::move(t));
    }
  }
};

template <>
struct CycloneType<ros2::Odometry> {
  using Wire = nav_msgs_msg_dds__Odometry_;
  static const dds_topic_descriptor_t* desc() { return &nav_msgs_msg_dds__Odometry__desc; }
  struct Holder {
    Wire wire{};
  };
  static void to(const ros2::Odometry& in, Holder& h) {
    Wire& w = h.wire;
    w.header_ = borrow_header(in.header);
    w.child_frame_id_ = borrow(in.child_frame_id);
    w.pose_.pose_.position_ = {in.position.x(), in.position.y(), in.position.z()};
    w.pose_.pose_.orientation_ = {in.orientation.x(), in.orientation.y(), in.orientation.z(), in.orientation.w()};
    std::copy(in.pose_covariance.begin(), in.pose_covariance.end(), w.pose_.covariance_);
    w.twist_.twist_.linear_ = {in.linear.x(), in.linear.y(), in.linear.z()};
    w.twist_.twist_.angular_ = {in.angular.x(), in.angular.y(), in.angular.z()};
    std::copy(in.twist_covariance.begin(), in.twist_covariance.end(), w.twist_.covariance_);
  }
  static void from(const Wire& w, ros2::Odometry& out) {
    out.header = copy_header(w.header_);
    out.child_frame_id = copy_str(w.child_frame_id_);
    const auto& p = w.pose_.pose_;
    out.position = {p.position_.x_, p.position_.y_, p.position_.z_};
    out.orientation = Eigen::Quaterniond(p.orientation_.w_, p.orientation_.x_, p.orientation_.y_, p.orientation_.z_);
    std::copy(std::begin(w.pose_.covariance_), std::end(w.pose_.covariance_), out.pose_covariance.begin());
    const auto& t = w.twist_.twist_;
    out.linear = {t.linear_.x_, t.linear_.y_, t.linear_.z_};
    out.angular = {t.angular_.x_, t.angular_.y_, t.angular_.z_};
    std::copy(std::begin(w.twist_.covariance_), std::end(w.twist_.covariance_), out.twist_covariance.begin());
  }
};

template <>
struct CycloneType<ros2::Marker> {
  using Wire = visualization_msgs_msg_dds__Marker_;
  static const dds_topic_descriptor_t* desc() { return &visualization_msgs_msg_dds__Marker__desc; }
  struct Holder {
    Wire wire{};
    std::vector<geometry_msgs_msg_dds__Point_> points;
    std::vector<std_msgs_msg_dds__ColorRGBA_> colors;
  };
  static void to(const ros2::Marker& in, Holder& h) {
    Wire& w = h.wire;
    w = Wire{};
    w.header_ = borrow_header(in.header);
    w.ns_ = borrow(in.ns);
    w.id_ = in.id;
    w.type_ = in.type;
    w.action_ = in.action;
    w.pose_.position_ = {in.position.x(), in.position.y(), in.position.z()};
    w.pose_.orientation_ = {in.orientation.x(), in.orientation.y(), in.orientation.z(), in.orientation.w()};
    w.scale_ = {in.scale.x(), in.scale.y(), in.scale.z()};
    w.color_ = {in.color.r, in.color.g, in.color.b, in.color.a};
    w.lifetime_ = {in.lifetime.sec, in.lifetime.nanosec};
    w.frame_locked_ = in.frame_locked;
    h.points.clear();
    for (const Vec3d& p : in.points) h.points.push_back({p.x(), p.y(), p.z()});
    w.points_ = borrow_seq<dds_sequence_geometry_msgs_msg_dds__Point_>(h.points);
    h.colors.clear();
    for (const auto& c : in.colors) h.colors.push_back({c.r, c.g, c.b, c.a});
    w.colors_ = borrow_seq<dds_sequence_std_msgs_msg_dds__ColorRGBA_>(h.colors);
    static char empty[] = "";
    w.texture_resource_ = w.text_ = w.mesh_resource_ = w.mesh_file_.filename_ = empty;
    w.texture_.header_.frame_id_ = w.texture_.format_ = empty;
  }
  static void from(const Wire& w, ros2::Marker& out) {
    out.header = copy_header(w.header_);
    out.ns = copy_str(w.ns_);
    out.id = w.id_;
    out.type = w.type_;
    out.action = w.action_;
    out.position = {w.pose_.position_.x_, w.pose_.position_.y_, w.pose_.position_.z_};
    out.orientation = Eigen::Quaterniond(w.pose_.orientation_.w_, w.pose_.orientation_.x_, w.pose_.orientation_.y_,
                                         w.pose_.orientation_.z_);
    out.scale = {w.scale_.x_, w.scale_.y_, w.scale_.z_};
    out.color = {w.color_.r_, w.color_.g_, w.color_.b_, w.color_.a_};
    out.lifetime = {w.lifetime_.sec_, w.lifetime_.nanosec_};
    out.frame_locked = w.frame_locked_;
    out.points.clear();
    for (uint32_t i = 0; i < w.points_._length; ++i)
      out.points.emplace_back(w.points_._buffer[i].x_, w.points_._buffer[i].y_, w.points_._buffer[i].z_);
    out.colors.clear();
    for (uint32_t i = 0; i < w.colors_._length; ++i) {
      const auto& c = w.colors_._buffer[i];
      out.colors.push_back({c.r_, c.g_, c.b_, c.a_});
    }
  }
};

template <>
struct CycloneType<msg::ServerStatus> {
  using Wire = dnmap_msgs_ServerStatus;
  static const dds_topic_descriptor_t* desc() { return &dnmap_msgs_ServerStatus_desc; }
  struct Holder {
    Wire wire{};
    std::vector<dnmap_msgs_RobotCounts> robots;
    std::vector<dnmap_msgs_RegionWork> work;
    std::vector<dnmap_msgs_Quarantined> quarantined;
  };
  static void to(const msg::ServerStatus& in, Holder& h) {
    h.wire.server_id = borrow(in.server_id);
    h.wire.stamp = {in.stamp.sec, in.stamp.nanosec};
    h.robots.clear();
    for (const auto& r : in.robots) {
      const auto& q = r.last_orientation;
      h.robots.push_back({borrow(r.robot_id), r.submaps_accepted, r.submaps_duplicate, r.submaps_rejected,
                          r.points_accepted, r.last_seq,
                          {{r.last_position.x(), r.last_position.y(), r.last_position.z()},
                           {q.x(), q.y(), q.z(), q.w()}}});
    }
    h.wire.robots = borrow_seq<dds_sequence_dnmap_msgs_RobotCounts>(h.robots);
    h.wire.queue_depth = in.queue_depth;
    h.wire.training_rate = in.training_rate;
    h.wire.model_version = in.model_version;
    h.work.clear();
    for (const auto& w : in.work)
      h.work.push_back({w.region_x, w.region_y, w.oldest_unpublished_age_s, w.refine_iterations_left});
    h.wire.work = borrow_seq<dds_sequence_dnmap_msgs_RegionWork>(h.work);
    h.quarantined.clear();
    for (const auto& q : in.quarantined)
      h.quarantined.push_back({q.region_x, q.region_y, borrow(q.robot_id), q.seq, q.failures, borrow(q.reason)});
    h.wire.quarantined = borrow_seq<dds_sequence_dnmap_msgs_Quarantined>(h.quarantined);
    h.wire.shards = borrow(in.shards);
    h.wire.region_size = in.region_size;
    h.wire.region_margin = in.region_margin;
    h.wire.caught_up = in.caught_up;
    h.wire.handoffs = borrow(in.handoffs);
  }
  static void from(const Wire& w, msg::ServerStatus& out) {
    out.server_id = copy_str(w.server_id);
    out.stamp = {w.stamp.sec, w.stamp.nanosec};
    out.robots.clear();
    for (uint32_t i = 0; i < w.robots._length; ++i) {
      const auto& c = w.robots._buffer[i];
      const auto& p = c.last_pose;
      out.robots.push_back({copy_str(c.robot_id), c.submaps_accepted, c.submaps_duplicate, c.submaps_rejected,
                            c.points_accepted, c.last_seq, Vec3d(p.position.x, p.position.y, p.position.z),
                            Eigen::Quaterniond(p.orientation.w, p.orientation.x, p.orientation.y,
                                               p.orientation.z)});
    }
    out.queue_depth = w.queue_depth;
    out.training_rate = w.training_rate;
    out.model_version = w.model_version;
    out.work.clear();
    for (uint32_t i = 0; i < w.work._length; ++i) {
      const auto& c = w.work._buffer[i];
      out.work.push_back({c.region_x, c.region_y, c.oldest_unpublished_age_s, c.refine_iterations_left});
    }
    out.quarantined.clear();
    for (uint32_t i = 0; i < w.quarantined._length; ++i) {
      const auto& c = w.quarantined._buffer[i];
      out.quarantined.push_back({c.region_x, c.region_y, copy_str(c.robot_id), c.seq, c.failures, copy_str(c.reason)});
    }
    out.shards = copy_str(w.shards);
    out.region_size = w.region_size;
    out.region_margin = w.region_margin;
    out.caught_up = w.caught_up;
    out.handoffs = copy_str(w.handoffs);
  }
};

// ---- QoS ------------------------------------------------------------------------------------

dds_qos_t* make_qos(const TopicQos& qos, const ResolvedLimits& limits) {
  dds_qos_t* q = dds_create_qos();
  dds_qset_reliability(q, qos.reliable ? DDS_RELIABILITY_RELIABLE : DDS_RELIABILITY_BEST_EFFORT,
                       DDS_MSECS(qos.max_blocking.count()));
  const bool transient = qos.durability == Durability::transient_local;
  dds_qset_durability(q, transient ? DDS_DURABILITY_TRANSIENT_LOCAL : DDS_DURABILITY_VOLATILE);
  const dds_history_kind_t kind = qos.keep_all ? DDS_HISTORY_KEEP_ALL : DDS_HISTORY_KEEP_LAST;
  const int32_t depth = qos.keep_all ? 1 : qos.depth;
  dds_qset_history(q, kind, depth);
  dds_qset_resource_limits(q, limits.max_samples, limits.max_instances, limits.max_samples_per_instance);
  // Cyclone serves late joiners from the durability service history, not the writer's (dds.md).
  dds_qset_durability_service(q, 0, kind, depth, limits.max_samples, limits.max_instances,
                              limits.max_samples_per_instance);
  return q;
}

// ---- domains, participant, writers, readers -------------------------------------------------

// Cyclone allows one dds_create_domain per id and process: participants share it by count.
class DomainRegistry {
 public:
  static DomainRegistry& instance() {
    static DomainRegistry r;
    return r;
  }
  void acquire(dds_domainid_t id, const std::string& config_file) {
    std::lock_guard lock(mutex_);
    auto it = domains_.find(id);
    if (it != domains_.end()) {
      if (it->second.config != config_file) {
        throw Error("cyclonedds: domain " + std::to_string(id) + " already configured from " +
                    it->second.config + ", not " + config_file);
      }
      ++it->second.users;
      return;
    }
    // The configuration is handed over explicitly (a file URI, or what CYCLONEDDS_URI held when the
    // program chose it): Cyclone's own defaults never apply.
    const dds_entity_t handle =
        check(dds_create_domain(id, config_file.c_str()), "create_domain from " + config_file);
    domains_[id] = {handle, config_file, 1};
  }
  void release(dds_domainid_t id) {
    std::lock_guard lock(mutex_);
    auto it = domains_.find(id);
    if (it == domains_.end()) return;
    if (--it->second.users == 0) {
      dds_delete(it->second.handle);
      domains_.erase(it);
    }
  }

 private:
  struct Entry {
    dds_entity_t handle;
    std::string config;
    int users;
  };
  std::mutex mutex_;
  std::map<dds_domainid_t, Entry> domains_;
};

struct CycloneCore {
  dds_domainid_t domain_id = 0;
  bool domain_acquired = false;
  dds_entity_t participant = 0;
  bool secure = false;
  std::mutex mutex;
  std::map<std::string, std::pair<dds_entity_t, const dds_topic_descriptor_t*>> topics;
  // One publisher and one subscriber per set of partitions (the empty set: the default partition).
  std::map<std::vector<std::string>, dds_entity_t> publishers, subscribers;

  std::string denied_hint() const { return secure ? " (not allowed by this participant's permissions?)" : ""; }

  dds_entity_t group(const std::vector<std::string>& partitions, bool publisher) {
    std::lock_guard lock(mutex);
    auto& e = (publisher ? publishers : subscribers)[partitions];
    if (e > 0) return e;
    dds_qos_t* q = dds_create_qos();
    std::vector<const char*> names;
    for (const auto& p : partitions) names.push_back(p.c_str());
    if (!names.empty()) dds_qset_partition(q, static_cast<uint32_t>(names.size()), names.data());
    e = publisher ? dds_create_publisher(participant, q, nullptr) : dds_create_subscriber(participant, q, nullptr);
    dds_delete_qos(q);
    if (e < 0) {
      const dds_return_t rc = e;
      e = 0;
      fail(std::string("create_") + (publisher ? "publisher" : "subscriber") + denied_hint(), rc);
    }
    return e;
  }

  ~CycloneCore() {
    if (participant > 0) dds_delete(participant);  // and its publishers, subscribers, topics
    if (domain_acquired) DomainRegistry::instance().release(domain_id);
  }

  dds_entity_t topic(const std::string& name, const dds_topic_descriptor_t* desc) {
    std::lock_guard lock(mutex);
    auto it = topics.find(name);
    if (it != topics.end()) {
      if (it->second.second != desc) {
        throw Error("cyclonedds: topic " + name + " already carries " + it->second.second->m_typename);
      }
      return it->second.first;
    }
    const dds_entity_t t =
        check(dds_create_topic(participant, desc, name.c_str(), nullptr, nullptr), "create_topic " + name);
    topics[name] = {t, desc};
    return t;
  }
};

template <class Plain>
class CycloneWriter final : public detail::WriterImpl {
 public:
  CycloneWriter(std::shared_ptr<CycloneCore> core, const std::string& name, const TopicQos& qos)
      : core_(std::move(core)), topic_name_(name) {
    dds_qos_t* q = make_qos(qos, resolve_limits(qos, name));
    writer_ = dds_create_writer(core_->group(qos.partitions, true), core_->topic(name, CycloneType<Plain>::desc()),
                                q, nullptr);
    dds_delete_qos(q);
    check(writer_, "create_writer on " + name + core_->denied_hint());
  }
  ~CycloneWriter() override { dds_delete(writer_); }

  void write(const void* message) override {
    typename CycloneType<Plain>::Holder holder;
    CycloneType<Plain>::to(*static_cast<const Plain*>(message), holder);
    const dds_return_t rc = dds_write(writer_, &holder.wire);
    if (rc < 0) fail("write on topic " + topic_name_, rc);
  }
  MatchStatus match_status() override {
    dds_publication_matched_status_t s{};
    dds_get_publication_matched_status(writer_, &s);
    return {static_cast<int32_t>(s.current_count), static_cast<int32_t>(s.total_count), 0};
  }
  bool wait_for_acknowledgments(std::chrono::milliseconds timeout) override {
    return dds_wait_for_acks(writer_, DDS_MSECS(timeout.count())) == DDS_RETCODE_OK;
  }

 private:
  std::shared_ptr<CycloneCore> core_;
  std::string topic_name_;
  dds_entity_t writer_ = 0;
};

template <class Plain>
class CycloneReader final : public detail::ReaderImpl {
 public:
  CycloneReader(std::shared_ptr<CycloneCore> core, const std::string& name, const TopicQos& qos)
      : core_(std::move(core)) {
    dds_qos_t* q = make_qos(qos, resolve_limits(qos, name));
    reader_ = dds_create_reader(core_->group(qos.partitions, false),
                                core_->topic(name, CycloneType<Plain>::desc()), q, nullptr);
    dds_delete_qos(q);
    check(reader_, "create_reader on " + name + core_->denied_hint());
    waitset_ = check(dds_create_waitset(core_->participant), "create_waitset");
    condition_ = check(dds_create_readcondition(reader_, DDS_NOT_READ_SAMPLE_STATE), "create_readcondition");
    check(dds_waitset_attach(waitset_, condition_, 0), "waitset_attach");
  }
  ~CycloneReader() override {
    dds_delete(waitset_);
    dds_delete(reader_);  // also deletes the read condition
  }

  bool take(void* message, SampleOrigin* origin) override {
    for (;;) {
      void* samples[1] = {nullptr};
      dds_sample_info_t info[1];
      const dds_return_t n = dds_take(reader_, samples, info, 1, 1);
      if (n <= 0) return false;
      const bool valid = info[0].valid_data;
      if (valid && origin != nullptr) *origin = origin_of(info[0].publication_handle);
      try {
        if (valid) {
          CycloneType<Plain>::from(*static_cast<const typename CycloneType<Plain>::Wire*>(samples[0]),
                                   *static_cast<Plain*>(message));
        }
      } catch (...) {
        dds_return_loan(reader_, samples, n);  // a malformed sample is consumed, never leaked
        throw;
      }
      dds_return_loan(reader_, samples, n);
      if (valid) return true;  // otherwise an instance state change: look further
    }
  }
  bool wait_for_data(std::chrono::milliseconds timeout) override {
    return dds_waitset_wait(waitset_, nullptr, 0, DDS_MSECS(timeout.count())) > 0;
  }
  MatchStatus match_status() override {
    dds_subscription_matched_status_t s{};
    dds_get_subscription_matched_status(reader_, &s);
    return {static_cast<int32_t>(s.current_count), static_cast<int32_t>(s.total_count), 0};
  }

 private:
  // The partitions of the matched writer `handle` (as discovered), remembered per writer.
  SampleOrigin origin_of(dds_instance_handle_t handle) {
    if (auto it = origins_.find(handle); it != origins_.end()) return it->second;
    SampleOrigin o;
    if (dds_builtintopic_endpoint_t* ep = dds_get_matched_publication_data(reader_, handle)) {
      uint32_t n = 0;
      char** names = nullptr;
      o.known = true;
      if (ep->qos != nullptr && dds_qget_partition(ep->qos, &n, &names)) {
        for (uint32_t i = 0; i < n; ++i) {
          o.partitions.emplace_back(names[i]);
          dds_free(names[i]);
        }
        dds_free(names);
      }
      dds_builtintopic_free_endpoint(ep);
      origins_[handle] = o;  // a writer's partitions do not change after it matched (QoS is fixed)
    }
    return o;
  }

  std::shared_ptr<CycloneCore> core_;
  std::map<dds_instance_handle_t, SampleOrigin> origins_;
  dds_entity_t reader_ = 0;
  dds_entity_t waitset_ = 0;
  dds_entity_t condition_ = 0;
};

class CycloneParticipant final : public Participant {
 public:
  explicit CycloneParticipant(const ParticipantConfig& config)
      : Participant(Vendor::cyclonedds, config.domain_id, config.security.has_value()),
        core_(std::make_shared<CycloneCore>()) {
    if (config.cyclone_config.empty() && !std::filesystem::is_regular_file(config.profile_file)) {
      throw Error("cyclonedds: configuration file " + config.profile_file + " does not exist");
    }
    if (config.domain_id < 0 || config.domain_id > 230) {
      throw Error("cyclonedds: domain id " + std::to_string(config.domain_id) + " outside 0..230");
    }
    core_->domain_id = static_cast<dds_domainid_t>(config.domain_id);
    DomainRegistry::instance().acquire(
        core_->domain_id, config.cyclone_config.empty()
                              ? "file://" + std::filesystem::absolute(config.profile_file).string()
                              : config.cyclone_config);
    core_->domain_acquired = true;
    dds_qos_t* q = dds_create_qos();
    if (config.security) add_security(*config.security, q);
    core_->secure = config.security.has_value();
    core_->participant = dds_create_participant(core_->domain_id, q, nullptr);
    dds_delete_qos(q);
    check(core_->participant,
          config.security ? "create_participant with DDS-Security (check the identity, CA, governance and "
                            "permissions files, and that the certificate is not revoked)"
                          : "create_participant");
  }

 private:
  // The builtin plugins (docs/security.md), loaded from the paths CMake found; Cyclone takes file: URIs.
  static void add_security(const SecurityFiles& f, dds_qos_t* q) {
    if (!f.access_control) throw Error("cyclonedds: DDS-Security needs access control (its plugins come as a set)");
    const auto plugin = [&](const std::string& kind, const char* path, const std::string& name) {
      dds_qset_prop(q, ("dds.sec." + kind + ".library.path").c_str(), path);
      dds_qset_prop(q, ("dds.sec." + kind + ".library.init").c_str(), ("init_" + name).c_str());
      dds_qset_prop(q, ("dds.sec." + kind + ".library.finalize").c_str(), ("finalize_" + name).c_str());
    };
    plugin("auth", DNMAP_CYCLONE_SECURITY_AUTH, "authentication");
    plugin("access", DNMAP_CYCLONE_SECURITY_AC, "access_control");
    plugin("crypto", DNMAP_CYCLONE_SECURITY_CRYPTO, "crypto");
    const auto file = [&](const char* prop, const std::string& path) {
      dds_qset_prop(q, prop, ("file:" + path).c_str());
    };
    file("dds.sec.auth.identity_ca", f.identity_ca);
    file("dds.sec.auth.identity_certificate", f.identity_certificate);
    file("dds.sec.auth.private_key", f.private_key);
    if (!f.crl.empty()) file("org.eclipse.cyclonedds.sec.auth.crl", f.crl);
    file("dds.sec.access.permissions_ca", f.permissions_ca);
    file("dds.sec.access.governance", f.governance);
    file("dds.sec.access.permissions", f.permissions);
  }

 protected:
  std::unique_ptr<detail::WriterImpl> make_writer(MessageType type, const std::string& topic,
                                                  const TopicQos& qos) override {
    switch (type) {
      case MessageType::submap:
        return std::make_unique<CycloneWriter<Submap>>(core_, topic, qos);
      case MessageType::submap_ack:
        return std::make_unique<CycloneWriter<msg::SubmapAck>>(core_, topic, qos);
      case MessageType::global_model:
        return std::make_unique<CycloneWriter<msg::GlobalModel>>(core_, topic, qos);
      case MessageType::tile_update:
        return std::make_unique<CycloneWriter<msg::TileUpdate>>(core_, topic, qos);
      case MessageType::server_status:
        return std::make_unique<CycloneWriter<msg::ServerStatus>>(core_, topic, qos);
      case MessageType::ros_point_cloud:
        return std::make_unique<CycloneWriter<ros2::PointCloud2>>(core_, topic, qos);
      case MessageType::ros_tf:
        return std::make_unique<CycloneWriter<ros2::TFMessage>>(core_, topic, qos);
      case MessageType::ros_odometry:
        return std::make_unique<CycloneWriter<ros2::Odometry>>(core_, topic, qos);
      case MessageType::ros_marker:
        return std::make_unique<CycloneWriter<ros2::Marker>>(core_, topic, qos);
    }
    throw Error("cyclonedds: unknown message type");
  }
  std::unique_ptr<detail::ReaderImpl> make_reader(MessageType type, const std::string& topic,
                                                  const TopicQos& qos) override {
    switch (type) {
      case MessageType::submap:
        return std::make_unique<CycloneReader<Submap>>(core_, topic, qos);
      case MessageType::submap_ack:
        return std::make_unique<CycloneReader<msg::SubmapAck>>(core_, topic, qos);
      case MessageType::global_model:
        return std::make_unique<CycloneReader<msg::GlobalModel>>(core_, topic, qos);
      case MessageType::tile_update:
        return std::make_unique<CycloneReader<msg::TileUpdate>>(core_, topic, qos);
      case MessageType::server_status:
        return std::make_unique<CycloneReader<msg::ServerStatus>>(core_, topic, qos);
      case MessageType::ros_point_cloud:
        return std::make_unique<CycloneReader<ros2::PointCloud2>>(core_, topic, qos);
      case MessageType::ros_tf:
        return std::make_unique<CycloneReader<ros2::TFMessage>>(core_, topic, qos);
      case MessageType::ros_odometry:
        return std::make_unique<CycloneReader<ros2::Odometry>>(core_, topic, qos);
      case MessageType::ros_marker:
        return std::make_unique<CycloneReader<ros2::Marker>>(core_, topic, qos);
    }
    throw Error("cyclonedds: unknown message type");
  }

 private:
  std::shared_ptr<CycloneCore> core_;
};

}  // namespace

std::unique_ptr<Participant> make_cyclone_participant(const ParticipantConfig& config) {
  return std::make_unique<CycloneParticipant>(config);
}

}  // namespace dnmap::transport
