#include "ingest.hpp"

namespace dnmap::server {

Pose sensor_pose(const msg::Submap& s) {
  const auto& q = s.sensor_pose.orientation;
  Pose p = Pose::Identity();
  p.linear() = Eigen::Quaterniond(q[3], q[0], q[1], q[2]).normalized().toRotationMatrix();
  p.translation() = Vec3d(s.sensor_pose.position[0], s.sensor_pose.position[1], s.sensor_pose.position[2]);
  return p;
}

std::vector<Vec3f> world_points(const msg::Submap& s) {
  const Eigen::Isometry3f pose = sensor_pose(s).cast<float>();
  std::vector<Vec3f> out(s.point_count());
  for (size_t i = 0; i < out.size(); ++i) out[i] = pose * Vec3f(s.points[3 * i], s.points[3 * i + 1], s.points[3 * i + 2]);
  return out;
}

Ingest::Ingest(Store& store, const RegionGrid& grid, const msg::SubmapLimits& limits)
    : store_(store), grid_(grid), limits_(limits) {}

msg::SubmapAck Ingest::handle(const msg::Submap& s) {
  msg::SubmapAck ack{s.robot_id, s.seq, msg::AckStatus::rejected, ""};
  std::lock_guard lock(mutex_);
  // Tally under a bounded key: a rejected submap may carry a garbage robot id.
  const auto why = msg::validate_submap(s, limits_);
  const std::string tally_key = why && why->rfind("robot_id", 0) == 0 ? std::string("<invalid>") : s.robot_id;
  if (why) {
    ack.reason = *why;
    ++tallies_[tally_key].rejected;
    return ack;
  }
  try {
    const auto regions = grid_.regions_covering(world_points(s));
    if (store_.put_submap(s, regions) == Store::PutResult::kDuplicate) {
      ack.status = msg::AckStatus::duplicate;
      ack.reason = "already stored";
      ++tallies_[tally_key].duplicate;
    } else {
      ack.status = msg::AckStatus::accepted;
      ++tallies_[tally_key].accepted;
      tallies_[tally_key].points += s.point_count();
      tallies_[tally_key].last_seq = std::max(tallies_[tally_key].last_seq, s.seq);
    }
  } catch (const std::exception& e) {
    ack.reason = std::string("server could not store the submap, re-send later: ") + e.what();
    ++tallies_[tally_key].rejected;
  }
  return ack;
}

std::map<std::string, RobotTally> Ingest::tallies() const {
  std::lock_guard lock(mutex_);
  return tallies_;
}

}  // namespace dnmap::server
