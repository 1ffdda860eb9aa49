#include "dnmap/server/ingest.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <set>

namespace dnmap::server {

std::vector<Vec3f> world_points(const Submap& s) {
  const Eigen::Isometry3f pose = s.pose().cast<float>();
  std::vector<Vec3f> out(s.points.size());
  for (size_t i = 0; i < out.size(); ++i) out[i] = pose * s.points[i];
  return out;
}

Ingest::Ingest(Store& store, const RegionGrid& grid, const SubmapLimits& limits, const IngestQuota& quota,
               Clock clock)
    : store_(store), grid_(grid), limits_(limits), quota_(quota), clock_(std::move(clock)) {
  if (!clock_)
    clock_ = [] {
      return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
    };
  // After a restart the robots' tallies start from what the store holds: the status keeps reporting each
  // robot's last_seq (a restarting robot continues after it) and its latest pose. The robots with the most
  // recent submaps, at most max_robots of them (the tallies stay bounded).
  for (const auto& c : store_.robot_counts(quota_.max_robots)) {
    auto& t = tallies_[c.robot_id];
    t.accepted = c.accepted;
    t.points = c.points;
    t.last_seq = c.max_sequence;
    t.last_position = c.last_position;
    t.last_orientation = c.last_orientation;
  }
}

bool Ingest::take_quota(const std::string& robot, size_t points) {
  const double now = clock_();
  auto [it, fresh] = buckets_.try_emplace(robot);
  Bucket& b = it->second;
  const double cap_submaps = quota_.submaps_per_s * quota_.burst_s, cap_points = quota_.points_per_s * quota_.burst_s;
  if (fresh) {
    b = {cap_submaps, cap_points, now};
  } else {
    const double dt = std::max(0.0, now - b.last);
    b.submaps = std::min(cap_submaps, b.submaps + dt * quota_.submaps_per_s);
    b.points = std::min(cap_points, b.points + dt * quota_.points_per_s);
    b.last = now;
  }
  // A submap above limits.max_points is rejected below; it costs what the largest acceptable one does.
  const double cost = static_cast<double>(std::min(points, limits_.max_points));
  if (b.submaps < 1.0 || b.points < cost) return false;
  b.submaps -= 1.0;
  b.points -= cost;
  return true;
}

void Ingest::set_sharding(std::shared_ptr<const ShardPeers> peers) {
  std::lock_guard lock(mutex_);
  if (peers && peers->map().sharded() && !peers->map().contains(peers->self()))
    throw Error("server " + peers->self() + " is not one of the shards " + peers->map().to_string());
  self_ = peers ? peers->self() : std::string();
  peers_ = std::move(peers);
}

std::optional<msg::SubmapAck> Ingest::handle(const Submap& s) {
  msg::SubmapAck ack{s.robot_id, s.sequence, msg::AckStatus::rejected, "", self_, ""};
  std::lock_guard lock(mutex_);
  // The robot id first (cheap, bounded): the tally and the quota are kept under it.
  // Neither is answered: an ack is keyed by the robot id, and every distinct key takes one of the ack
  // topic's instances (transport::ack_qos, as many as quota.max_robots by default).
  if (check_robot_id(s.robot_id, limits_)) {
    ++tallies_[kInvalidRobot].rejected;
    return std::nullopt;
  }
  if (!buckets_.count(s.robot_id) && buckets_.size() >= quota_.max_robots) {
    ++tallies_[kOtherRobots].rejected;
    return std::nullopt;
  }
  const std::string& tally_key = s.robot_id;
  if (!take_quota(tally_key, s.points.size())) {
    ++tallies_[tally_key].throttled;
    return std::nullopt;
  }
  const auto why = check_submap(s, limits_);
  if (why) {
    ack.reason = *why;
    ++tallies_[tally_key].rejected;
    return ack;
  }
  // The regions it feeds; with shards, those this shard holds (none: another shard's submap), the shards
  // it must reach, and the holders that are down (it is handed to them when they return).
  auto regions = grid_.regions_covering(world_points(s));
  std::vector<std::string> handoff_to;
  if (peers_ && peers_->map().sharded()) {
    std::set<std::string> owners, down;
    std::vector<RegionKey> mine;
    for (const auto& r : regions) {
      for (auto& h : peers_->must_hold(r)) owners.insert(std::move(h));
      if (!peers_->holds(r)) continue;
      mine.push_back(r);
      for (auto& d : peers_->down(r)) down.insert(std::move(d));
    }
    for (const auto& owner : owners) ack.owners += (ack.owners.empty() ? "" : ",") + owner;
    regions = std::move(mine);
    handoff_to.assign(down.begin(), down.end());
    if (regions.empty()) {
      ++tallies_[tally_key].not_owned;
      return std::nullopt;
    }
  }
  try {
    if (quota_.max_store_bytes > 0 && !store_.has_submap(s.robot_id, s.sequence)) {
      const uint64_t used = store_.used_bytes();
      if (used >= quota_.max_store_bytes) {
        char reason[240];
        std::snprintf(
            reason, sizeof(reason),
            "%s: the store holds %.2f GB of its %.2f GB (store.quota_gb); refused, not stored: keep the "
            "submap or drop it, the server prunes absorbed submaps and frees space as it trains",
            kStoreQuotaReason, static_cast<double>(used) / 1e9,
            static_cast<double>(quota_.max_store_bytes) / 1e9);
        ack.reason = reason;
        auto& t = tallies_[tally_key];
        ++t.rejected;
        ++t.over_store_quota;
        if (over_quota_++ == 0)
          std::fprintf(stderr, "[dnmap-server] %s (first: %s/%llu)\n", reason, s.robot_id.c_str(),
                       static_cast<unsigned long long>(s.sequence));
        return ack;
      }
      if (over_quota_ > 0) {
        std::fprintf(stderr,
                     "[dnmap-server] store below its quota again: accepting submaps (%llu were refused)\n",
                     static_cast<unsigned long long>(over_quota_));
        over_quota_ = 0;
      }
    }
    if (store_.put_submap(s, regions, handoff_to) == Store::PutResult::kDuplicate) {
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
  } catch (const StoreFull& e) {
    // Once per episode, not once per copy: every robot re-sends while the disk stays full.
    if (full_unanswered_++ == 0)
      std::fprintf(stderr,
                   "[dnmap-server] store full: %s/%llu and every later submap are not acknowledged until space "
                   "returns (robots keep them and re-send): %s\n",
                   s.robot_id.c_str(), static_cast<unsigned long long>(s.sequence), e.what());
    return std::nullopt;
  } catch (const std::exception& e) {
    std::fprintf(stderr,
                 "[dnmap-server] could not store %s/%llu, not acknowledged (the robot re-sends): %s\n",
                 s.robot_id.c_str(), static_cast<unsigned long long>(s.sequence), e.what());
    return std::nullopt;
  }
  if (full_unanswered_ > 0) {
    std::fprintf(stderr,
                 "[dnmap-server] store has space again: acknowledging submaps (%llu copies went unanswered while "
                 "it was full)\n",
                 static_cast<unsigned long long>(full_unanswered_));
    full_unanswered_ = 0;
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
