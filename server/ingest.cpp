#include "ingest.hpp"

namespace dnmap::server {

const char* to_string(AckStatus s) {
  switch (s) {
    case AckStatus::kAccepted: return "accepted";
    case AckStatus::kDuplicate: return "duplicate";
    case AckStatus::kRejected: return "rejected";
  }
  return "unknown";
}

Ingest::Ingest(Store& store, const RegionGrid& grid, const SubmapLimits& limits)
    : store_(store), grid_(grid), limits_(limits) {}

Ack Ingest::handle(const Submap& s) {
  Ack ack{s.robot_id, s.sequence, AckStatus::kRejected, ""};
  std::lock_guard lock(mutex_);
  // Tally under a bounded key: a rejected submap may carry a garbage robot id.
  const std::string tally_key = s.robot_id.empty() || s.robot_id.size() > limits_.max_robot_id_length
                                    ? std::string("<invalid>")
                                    : s.robot_id;
  if (auto why = check_submap(s, limits_)) {
    ack.reason = *why;
    ++tallies_[tally_key].rejected;
    return ack;
  }
  try {
    std::vector<Vec3f> world;
    world.reserve(s.points.size());
    const Eigen::Isometry3f pose = s.pose().cast<float>();
    for (const auto& p : s.points) world.push_back(pose * p);
    const auto regions = grid_.regions_covering(world);
    if (store_.put_submap(s, regions) == Store::PutResult::kDuplicate) {
      ack.status = AckStatus::kDuplicate;
      ack.reason = "already stored";
      ++tallies_[tally_key].duplicate;
    } else {
      ack.status = AckStatus::kAccepted;
      ++tallies_[tally_key].accepted;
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
