#include "dnmap/server/ros_ingest.hpp"

#include <bit>
#include <cmath>
#include <cstring>

#include "dnmap/types.hpp"

namespace dnmap::server {
namespace {

size_t type_size(uint8_t datatype) {
  switch (datatype) {
    case ros2::PointField::INT8:
    case ros2::PointField::UINT8: return 1;
    case ros2::PointField::INT16:
    case ros2::PointField::UINT16: return 2;
    case ros2::PointField::INT32:
    case ros2::PointField::UINT32:
    case ros2::PointField::FLOAT32: return 4;
    case ros2::PointField::FLOAT64: return 8;
    default: return 0;
  }
}

// One numeric field of a point, as a double, in the cloud's byte order.
double read_value(const uint8_t* p, uint8_t datatype, bool swap) {
  uint8_t b[8];
  const size_t n = type_size(datatype);
  std::memcpy(b, p, n);
  if (swap)
    for (size_t i = 0; i < n / 2; ++i) std::swap(b[i], b[n - 1 - i]);
  switch (datatype) {
    case ros2::PointField::INT8: { int8_t v; std::memcpy(&v, b, 1); return v; }
    case ros2::PointField::UINT8: return b[0];
    case ros2::PointField::INT16: { int16_t v; std::memcpy(&v, b, 2); return v; }
    case ros2::PointField::UINT16: { uint16_t v; std::memcpy(&v, b, 2); return v; }
    case ros2::PointField::INT32: { int32_t v; std::memcpy(&v, b, 4); return v; }
    case ros2::PointField::UINT32: { uint32_t v; std::memcpy(&v, b, 4); return v; }
    case ros2::PointField::FLOAT32: { float v; std::memcpy(&v, b, 4); return v; }
    default: { double v; std::memcpy(&v, b, 8); return v; }
  }
}

const ros2::PointField* find_field(const ros2::PointCloud2& c, const std::string& name) {
  for (const auto& f : c.fields)
    if (f.name == name) return &f;
  return nullptr;
}

// A field's bytes must lie inside the point.
void check_field(const ros2::PointField& f, uint32_t point_step) {
  const size_t size = type_size(f.datatype);
  if (size == 0) throw Error("point cloud field '" + f.name + "' has unknown datatype " + std::to_string(f.datatype));
  if (static_cast<size_t>(f.offset) + size > point_step)
    throw Error("point cloud field '" + f.name + "' at offset " + std::to_string(f.offset) + " (" +
                std::to_string(size) + " bytes) lies past point_step " + std::to_string(point_step));
}

Pose compose(const Pose& a, const Pose& b) {
  return a * b;
}

}  // namespace

DecodedCloud decode_point_cloud(const ros2::PointCloud2& c, size_t max_points) {
  const ros2::PointField* axis[3] = {find_field(c, "x"), find_field(c, "y"), find_field(c, "z")};
  for (int k = 0; k < 3; ++k) {
    if (axis[k] == nullptr) throw Error(std::string("point cloud has no '") + "xyz"[k] + "' field");
    if (axis[k]->datatype != ros2::PointField::FLOAT32 && axis[k]->datatype != ros2::PointField::FLOAT64)
      throw Error("point cloud field '" + axis[k]->name + "' is not FLOAT32 or FLOAT64");
  }
  if (c.point_step == 0) throw Error("point cloud has point_step 0");
  for (const auto* f : axis) check_field(*f, c.point_step);
  const ros2::PointField* intensity = find_field(c, "intensity");
  if (intensity != nullptr) check_field(*intensity, c.point_step);
  const uint64_t count = static_cast<uint64_t>(c.width) * c.height;
  if (count > max_points)
    throw Error("point cloud has " + std::to_string(count) + " points, more than " + std::to_string(max_points));
  if (c.height > 0 && static_cast<uint64_t>(c.row_step) < static_cast<uint64_t>(c.width) * c.point_step)
    throw Error("point cloud row_step " + std::to_string(c.row_step) + " is less than width x point_step");
  if (static_cast<uint64_t>(c.row_step) * c.height > c.data.size())
    throw Error("point cloud data has " + std::to_string(c.data.size()) + " bytes, less than row_step x height = " +
                std::to_string(static_cast<uint64_t>(c.row_step) * c.height));
  const bool swap = c.is_bigendian != (std::endian::native == std::endian::big);
  DecodedCloud out;
  out.points.reserve(count);
  if (intensity) out.intensity.reserve(count);
  for (uint32_t row = 0; row < c.height; ++row)
    for (uint32_t col = 0; col < c.width; ++col) {
      const uint8_t* p = c.data.data() + static_cast<size_t>(row) * c.row_step + static_cast<size_t>(col) * c.point_step;
      const Vec3d v(read_value(p + axis[0]->offset, axis[0]->datatype, swap),
                    read_value(p + axis[1]->offset, axis[1]->datatype, swap),
                    read_value(p + axis[2]->offset, axis[2]->datatype, swap));
      if (!v.allFinite()) {
        ++out.dropped_nonfinite;
        continue;
      }
      out.points.push_back(v.cast<float>());
      if (intensity) out.intensity.push_back(static_cast<float>(read_value(p + intensity->offset, intensity->datatype, swap)));
    }
  return out;
}

void TfBuffer::add(const ros2::TransformStamped& t, bool is_static) {
  if (t.child_frame_id.empty() || t.header.frame_id.empty() || t.child_frame_id == t.header.frame_id) return;
  if (!t.translation.allFinite() || !t.rotation.coeffs().allFinite() || t.rotation.norm() < 1e-6) return;
  Edge& e = edges_[t.child_frame_id];
  const Sample s{t.header.stamp.seconds(), t.translation, t.rotation.normalized()};
  if (e.parent != t.header.frame_id || e.is_static != is_static) {  // a new parent: a new history
    e = Edge{t.header.frame_id, is_static, {}};
  }
  if (is_static) {
    e.samples.assign(1, s);
    return;
  }
  auto it = e.samples.end();
  while (it != e.samples.begin() && std::prev(it)->time > s.time) --it;
  if (it != e.samples.begin() && std::prev(it)->time == s.time) {
    *std::prev(it) = s;
  } else {
    e.samples.insert(it, s);
  }
  while (e.samples.size() > 2 && e.samples.back().time - e.samples.front().time > history_s_) e.samples.pop_front();
}

TfBuffer::Status TfBuffer::edge_at(const Edge& e, double time, Pose& out) const {
  const auto make = [](const Vec3d& t, const Eigen::Quaterniond& q) {
    Pose p = Pose::Identity();
    p.linear() = q.toRotationMatrix();
    p.translation() = t;
    return p;
  };
  if (e.is_static) {
    out = make(e.samples.front().translation, e.samples.front().rotation);
    return Status::ok;
  }
  if (e.samples.empty() || time > e.samples.back().time) return Status::wait;
  if (time < e.samples.front().time) return Status::never;
  auto hi = e.samples.begin();
  while (hi->time < time) ++hi;
  if (hi->time == time || hi == e.samples.begin()) {
    out = make(hi->translation, hi->rotation);
    return Status::ok;
  }
  const Sample& lo = *std::prev(hi);
  const double a = (time - lo.time) / (hi->time - lo.time);
  out = make((1 - a) * lo.translation + a * hi->translation, lo.rotation.slerp(a, hi->rotation));
  return Status::ok;
}

TfBuffer::Status TfBuffer::lookup(const std::string& target, const std::string& frame, double time, Pose& out) const {
  Pose pose = Pose::Identity();  // frame in the current ancestor
  std::string at = frame;
  for (size_t depth = 0; at != target; ++depth) {
    const auto it = edges_.find(at);
    if (it == edges_.end() || depth > 64) return Status::wait;  // not connected (yet), or a loop
    Pose step;
    const Status s = edge_at(it->second, time, step);
    if (s != Status::ok) return s;
    pose = compose(step, pose);
    at = it->second.parent;
  }
  out = pose;
  return Status::ok;
}

void RosIngest::add_tf(const ros2::TFMessage& message, bool is_static) {
  for (const auto& t : message.transforms) tf_.add(t, is_static);
}

void RosIngest::add_odometry(const ros2::Odometry& odometry) {
  const auto& o = odometry;
  if (o.header.frame_id.empty() || o.child_frame_id.empty() || o.header.frame_id == o.child_frame_id)
    throw Error("odometry: header.frame_id and child_frame_id must name two frames (got '" + o.header.frame_id +
                "' and '" + o.child_frame_id + "')");
  if (!o.position.allFinite() || !o.orientation.coeffs().allFinite() || o.orientation.norm() < 1e-6)
    throw Error("odometry: the pose of " + o.child_frame_id + " is not finite or its rotation is zero");
  ros2::TransformStamped t;
  t.header = o.header;
  t.child_frame_id = o.child_frame_id;
  t.translation = o.position;
  t.rotation = o.orientation.normalized();
  tf_.add(t, false);
}

void RosIngest::add_cloud(ros2::PointCloud2 cloud, double now) {
  waiting_.push_back({std::move(cloud), now});
}

std::vector<Submap> RosIngest::ready(double now, std::vector<std::string>& dropped) {
  std::vector<Submap> out;
  const auto name = [](const ros2::PointCloud2& c) {
    return "cloud " + c.header.frame_id + " @ " + std::to_string(c.header.stamp.seconds());
  };
  while (waiting_.size() > config_.max_waiting) {
    dropped.push_back(name(waiting_.front().cloud) + ": more than " + std::to_string(config_.max_waiting) +
                      " clouds wait for their transform");
    waiting_.pop_front();
  }
  for (auto it = waiting_.begin(); it != waiting_.end();) {
    const ros2::PointCloud2& c = it->cloud;
    Pose pose;
    const TfBuffer::Status s = tf_.lookup(config_.map_frame, c.header.frame_id, c.header.stamp.seconds(), pose);
    if (s == TfBuffer::Status::wait && now - it->arrived <= config_.max_wait_s) {
      ++it;
      continue;
    }
    if (s != TfBuffer::Status::ok) {
      dropped.push_back(name(c) + ": no transform from " + config_.map_frame + " at its stamp (" +
                        (s == TfBuffer::Status::never ? "older than the transforms kept" : "waited too long") + ")");
      it = waiting_.erase(it);
      continue;
    }
    try {
      DecodedCloud d = decode_point_cloud(c, config_.max_points);
      Submap m;
      m.robot_id = config_.robot_id;
      m.sequence = static_cast<uint64_t>(std::max<int64_t>(0, c.header.stamp.sec)) * 1'000'000ull + c.header.stamp.nanosec / 1000;
      m.stamp = c.header.stamp.seconds();
      m.frame_id = c.header.frame_id;
      m.position = pose.translation();
      m.orientation = Eigen::Quaterniond(pose.linear()).normalized();
      m.points = std::move(d.points);
      m.intensity = std::move(d.intensity);
      out.push_back(std::move(m));
    } catch (const Error& e) {
      dropped.push_back(name(c) + ": " + e.what());
    }
    it = waiting_.erase(it);
  }
  return out;
}

}  // namespace dnmap::server
