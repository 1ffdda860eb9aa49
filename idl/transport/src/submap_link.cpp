#include "dnmap/transport/submap_link.hpp"

#include <algorithm>
#include <cmath>
#include <exception>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "dnmap/shard_map.hpp"

namespace dnmap::transport {
namespace {

// The submap topic's QoS for a robot: in its own partition on a secured participant.
TopicQos sender_qos(const Participant& participant, const std::string& robot_id) {
  TopicQos q = submap_qos();
  if (participant.secure()) {
    if (!is_partition_name(robot_id))
      throw Error("SubmapSender: robot id '" + robot_id +
                  "' cannot name a DDS partition (no '/', '*', '?', '[', ']' or '\\' on a secured domain)");
    q.partitions = {kRobotPartitionPrefix + robot_id};
  }
  return q;
}

TopicQos receiver_qos(const Participant& participant) {
  TopicQos q = submap_qos();
  if (participant.secure()) q.partitions = {std::string(kRobotPartitionPrefix) + "*"};
  return q;
}

}  // namespace

bool is_partition_name(const std::string& robot_id) {
  return !robot_id.empty() && robot_id.find_first_of("/*?[]\\") == std::string::npos;
}

std::optional<std::string> robot_of_origin(const SampleOrigin& origin) {
  if (!origin.known || origin.partitions.size() != 1) return std::nullopt;
  const std::string& p = origin.partitions.front();
  const std::string prefix = kRobotPartitionPrefix;
  if (p.compare(0, prefix.size(), prefix) != 0) return std::nullopt;
  std::string robot = p.substr(prefix.size());
  if (!is_partition_name(robot)) return std::nullopt;
  return robot;
}

std::chrono::milliseconds resend_delay(const SubmapSenderConfig& c, uint32_t attempt, double u) {
  const double base = static_cast<double>(c.resend_after.count());
  const double cap = static_cast<double>(c.resend_max.count());
  const double d = std::min(cap, base * std::ldexp(1.0, static_cast<int>(std::min<uint32_t>(attempt, 60))));
  return std::chrono::milliseconds(static_cast<int64_t>(d * (1.0 + c.jitter * std::clamp(u, 0.0, 1.0))));
}

namespace {
const SubmapSenderConfig& checked(const SubmapSenderConfig& c) {
  if (c.resend_after.count() <= 0 || c.resend_max < c.resend_after || c.resend_max > std::chrono::hours(24))
    throw Error("SubmapSender: resend_after must be positive and at most resend_max (at most a day), got " +
                std::to_string(c.resend_after.count()) + " ms and " + std::to_string(c.resend_max.count()) + " ms");
  if (!(c.jitter >= 0.0 && c.jitter <= 1.0))
    throw Error("SubmapSender: jitter must lie in [0, 1], got " + std::to_string(c.jitter));
  return c;
}
}  // namespace

SubmapSender::SubmapSender(Participant& participant, std::string robot_id, SubmapSenderConfig config)
    : robot_id_(std::move(robot_id)),
      config_(checked(config)),
      writer_(participant.create_writer<Submap>(kSubmapTopic, sender_qos(participant, robot_id_))),
      acks_(participant.create_reader<msg::SubmapAck>(kSubmapAckTopic, ack_qos())),
      jitter_rng_(static_cast<std::minstd_rand::result_type>(std::random_device{}() ^
                                                               std::hash<std::string>{}(robot_id_))) {
  if (robot_id_.empty()) throw Error("SubmapSender: robot_id must not be empty");
}

std::chrono::steady_clock::time_point SubmapSender::next_due(std::chrono::steady_clock::time_point now,
                                                             uint32_t attempts) {
  const double u = std::uniform_real_distribution<double>(0.0, 1.0)(jitter_rng_);
  return now + resend_delay(config_, attempts, u);
}

uint64_t SubmapSender::submit(Submap submap) {
  if (pending_.size() >= config_.max_pending) {
    throw Error("SubmapSender: " + std::to_string(pending_.size()) + " submaps of robot " + robot_id_ +
                " still unacknowledged (max_pending)");
  }
  submap.robot_id = robot_id_;
  submap.sequence = next_seq_;
  writer_.write(submap);
  ++next_seq_;
  const uint64_t seq = submap.sequence;
  pending_.emplace(seq, Pending{std::move(submap), next_due(std::chrono::steady_clock::now(), 0), 0, {}, {}});
  return seq;
}

std::vector<msg::SubmapAck> SubmapSender::poll() {
  std::vector<msg::SubmapAck> taken;
  while (auto ack = acks_.take()) {
    if (ack->robot_id != robot_id_) continue;  // every robot reads every ack
    // A second answer (to a re-send that crossed the first ack) ends nothing: not counted twice.
    const auto it = pending_.find(ack->seq);
    if (it == pending_.end() || !ends_wait(it->second, *ack)) continue;
    pending_.erase(it);
    taken.push_back(std::move(*ack));
  }
  for (auto& [seq, p] : pending_) {
    if (std::chrono::steady_clock::now() < p.due) continue;
    try {
      writer_.write(p.submap);
    } catch (const Error&) {
      break;  // the writer's history is full: this one and the rest stay due, for the next poll; the
              // answers taken above are returned (a throw here used to lose them, rejections with them)
    }
    // The next delay counts from when this copy left: a write that blocked (a socket buffer full behind a
    // link that lost its carrier) must not leave the next re-sends already due, a burst, not a back-off.
    p.due = next_due(std::chrono::steady_clock::now(), ++p.attempts);
    ++resends_;
  }
  return taken;
}

bool SubmapSender::ends_wait(Pending& p, const msg::SubmapAck& ack) {
  if (ack.status == msg::AckStatus::rejected) return true;  // invalid for every shard alike
  if (ack.owners.empty()) return true;                      // one server owns every region
  std::vector<std::string> owners;
  try {
    owners = ShardMap::parse(ack.owners).shards();
  } catch (const Error&) {
    return false;  // a list no shard would write: ignored, the submap keeps waiting for a sound answer
  }
  if (ack.server_id.empty() || std::find(owners.begin(), owners.end(), ack.server_id) == owners.end())
    return false;  // an answer from no owner it names holds nothing for this robot
  p.stored.insert(ack.server_id);
  if (p.owners.size() < ShardMap::kMaxShards || p.owners.count(ack.server_id)) p.owners[ack.server_id] = owners;
  for (const auto& [server, list] : p.owners)
    if (std::all_of(list.begin(), list.end(), [&](const std::string& o) { return p.stored.count(o) > 0; }))
      return true;
  return false;
}

bool SubmapSender::flush(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    poll();
    if (pending_.empty()) return true;
    if (std::chrono::steady_clock::now() >= deadline) return false;
    acks_.wait_for_data(std::chrono::milliseconds(20));
  }
}

SubmapReceiver::SubmapReceiver(Participant& participant, Handler handler, RefusalHandler refused)
    : handler_(std::move(handler)),
      refused_(std::move(refused)),
      bind_identity_(participant.secure()),
      submaps_(participant.create_reader<Submap>(kSubmapTopic, receiver_qos(participant))),
      acks_(participant.create_writer<msg::SubmapAck>(kSubmapAckTopic, ack_qos())) {
  if (!handler_) throw Error("SubmapReceiver: a handler is required");
}

std::optional<std::string> SubmapReceiver::refusal(const SampleOrigin& origin,
                                                   const std::string& claimed_robot) const {
  if (!bind_identity_) return std::nullopt;
  if (!origin.known) return std::string("the writer's discovery data is not at hand yet");
  const auto writer = robot_of_origin(origin);
  if (!writer) return std::string("the writer is in no single robot partition");
  if (*writer != claimed_robot) return "robot " + *writer + " wrote as robot " + claimed_robot;
  return std::nullopt;
}

size_t SubmapReceiver::poll() {
  // What the reader holds now first, then handled one robot after another. Taken and handled one at a
  // time, the robot whose samples the vendor returns first (both go by instance) was served again and
  // again while submaps kept arriving, and the others' samples were overwritten in the reader's keep-last
  // history and re-sent, over and over (8 robots at 10 Hz: 52 to 1656 accepted each). The batch is
  // bounded by the reader's own history (max_instances x depth), so the loop ends even while robots send.
  struct Taken {
    std::optional<Submap> submap;
    SampleOrigin origin;
    std::optional<MalformedSubmap> malformed;
    const std::string& robot() const { return submap ? submap->robot_id : malformed->robot_id; }
  };
  const TopicQos qos = submap_qos();
  const size_t bound = static_cast<size_t>(qos.max_instances) * static_cast<size_t>(qos.depth);
  std::vector<Taken> batch;
  while (batch.size() < bound) {
    Taken t;
    try {
      t.submap = submaps_.take(t.origin);
      if (!t.submap) break;
    } catch (const MalformedSubmap& e) {
      t.malformed = e;
    }
    batch.push_back(std::move(t));
  }
  // Round robin over the robots in the order they first appear, each robot's own in the order taken.
  std::vector<std::vector<size_t>> queues;
  std::map<std::string, size_t> queue_of;
  for (size_t i = 0; i < batch.size(); ++i) {
    auto [it, fresh] = queue_of.try_emplace(batch[i].robot(), queues.size());
    if (fresh) queues.emplace_back();
    queues[it->second].push_back(i);
  }
  // A submap whose handling throws (the store refused a write) stays unanswered, so its robot re-sends
  // it; the rest of the batch is still handled, and the first error is passed on after them.
  std::exception_ptr first_error;
  size_t handled = 0;
  for (size_t round = 0; handled < batch.size(); ++round)
    for (const auto& queue : queues)
      if (round < queue.size()) {
        const Taken& t = batch[queue[round]];
        ++handled;
        try {
          handle(t.submap, t.origin, t.malformed);
        } catch (...) {
          if (!first_error) first_error = std::current_exception();
        }
      }
  if (first_error) std::rethrow_exception(first_error);
  return handled;
}

void SubmapReceiver::handle(const std::optional<Submap>& submap, const SampleOrigin& origin,
                            const std::optional<MalformedSubmap>& malformed) {
  std::optional<msg::SubmapAck> ack;
  const std::string& claimed = submap ? submap->robot_id : malformed->robot_id;
  const uint64_t seq = submap ? submap->sequence : malformed->seq;
  const std::optional<std::string> refused = refusal(origin, claimed);
  if (!refused) {
    if (submap) {
      ack = handler_(*submap);
      if (ack) {
        ack->robot_id = submap->robot_id;
        ack->seq = submap->sequence;
      }
    } else {
      ack = msg::SubmapAck{malformed->robot_id, malformed->seq, msg::AckStatus::rejected, malformed->reason, "", ""};
    }
  }
  if (refused && refused_) refused_(robot_of_origin(origin).value_or(""), claimed, seq, *refused);
  if (ack) acks_.write(*ack);
}

}  // namespace dnmap::transport
