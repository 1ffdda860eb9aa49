#include "ingest.hpp"

#include <cstdio>

namespace dnmap::server {

std::vector<Vec3f> world_points(const Submap& s) {
  const Eigen::Isometry3f pose = s.pose().cast<float>();
  std::vector<Vec3f> out(s.points.size());
  for (size_t i = 0; i < out.size(); ++i) out[i] = pose * s.points[i];
  return out;
}

Ingest::Ingest(Store& store, const RegionGrid& grid, const SubmapLimits& limits)
    : store_(store), grid_(grid), limits_(limits) {}

std::optional<msg::SubmapAck> Ingest::handle(const Submap& s) {
  msg::SubmapAck ack{s.robot_id, s.sequence, msg::AckStatus::rejected, ""};
  std::lock_guard lock(mutex_);
  // Tally under a bounded key: a rejected submap may carry a garbage robot id.
  const auto why = check_submap(s, limits_);
  const std::string tally_key = why && why->rfind("robot id", 0) == 0 ? std::string("<invalid>") : s.robot_id;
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
      auto& t = tallies_[tally_key];
      ++t.accepted;
      t.points += s.points.size();
      if (t.accepted == 1 || s.sequence >= t.last_seq) {
        t.last_position = s.position;
        t.last_orientation = s.orientation;
      }
      t.last_seq = std::max(t.last_seq, s.sequence);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr,
                 "[dnmap-server] could not store %s/%llu, not acknowledged (the robot re-sends): %s\n",
                 s.robot_id.c_str(), static_cast<unsigned long long>(s.sequence), e.what());
    return std::nullopt;
  }
  return ack;
}

void Ingest::count_refused(const std::string& robot) {
  std::lock_guard lock(mutex_);
  ++tallies_[robot].rejected;
}

std::map<std::string, RobotTally> Ingest::tallies() const {
  std::lock_guard lock(mutex_);
  return tallies_;
}

}  // namespace dnmap::server
