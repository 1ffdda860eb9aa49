#include "dnmap/transport/submap_link.hpp"

#include <thread>

namespace dnmap::transport {

SubmapSender::SubmapSender(Participant& participant, std::string robot_id, SubmapSenderConfig config)
    : robot_id_(std::move(robot_id)),
      config_(config),
      writer_(participant.create_writer<msg::Submap>(kSubmapTopic, submap_qos())),
      acks_(participant.create_reader<msg::SubmapAck>(kSubmapAckTopic, ack_qos())) {
  if (robot_id_.empty()) throw Error("SubmapSender: robot_id must not be empty");
}

uint64_t SubmapSender::submit(msg::Submap submap) {
  if (pending_.size() >= config_.max_pending) {
    throw Error("SubmapSender: " + std::to_string(pending_.size()) + " submaps of robot " + robot_id_ +
                " still unacknowledged (max_pending)");
  }
  submap.robot_id = robot_id_;
  submap.seq = next_seq_++;
  writer_.write(submap);
  const uint64_t seq = submap.seq;
  pending_.emplace(seq, Pending{std::move(submap), std::chrono::steady_clock::now()});
  return seq;
}

std::vector<msg::SubmapAck> SubmapSender::poll() {
  std::vector<msg::SubmapAck> taken;
  while (auto ack = acks_.take()) {
    if (ack->robot_id != robot_id_) continue;  // every robot reads every ack
    pending_.erase(ack->seq);
    taken.push_back(std::move(*ack));
  }
  const auto now = std::chrono::steady_clock::now();
  for (auto& [seq, p] : pending_) {
    if (now - p.sent < config_.resend_after) continue;
    writer_.write(p.submap);
    p.sent = now;
    ++resends_;
  }
  return taken;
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

void SubmapReceiver::Seen::insert(uint64_t seq) {
  above.insert(seq);
  // Keep the set small: fold the contiguous run at the bottom into `floor`.
  while (!above.empty() && *above.begin() == floor) {
    above.erase(above.begin());
    ++floor;
  }
}

SubmapReceiver::SubmapReceiver(Participant& participant, msg::SubmapLimits limits)
    : limits_(limits),
      submaps_(participant.create_reader<msg::Submap>(kSubmapTopic, submap_qos())),
      acks_(participant.create_writer<msg::SubmapAck>(kSubmapAckTopic, ack_qos())) {}

std::vector<msg::Submap> SubmapReceiver::poll() {
  std::vector<msg::Submap> accepted;
  while (auto s = submaps_.take()) {
    msg::SubmapAck ack{s->robot_id, s->seq, msg::AckStatus::accepted, ""};
    auto& counts = counts_[s->robot_id];
    counts.robot_id = s->robot_id;
    Seen& seen = seen_[s->robot_id];
    if (seen.contains(s->seq)) {
      ack.status = msg::AckStatus::duplicate;
      ack.reason = "seq " + std::to_string(s->seq) + " already received";
      ++counts.submaps_duplicate;
    } else if (auto error = msg::validate_submap(*s, limits_)) {
      ack.status = msg::AckStatus::rejected;
      ack.reason = std::move(*error);
      ++counts.submaps_rejected;
      seen.insert(s->seq);  // a re-sent copy gets "duplicate", not a second validation
    } else {
      seen.insert(s->seq);
      ++counts.submaps_accepted;
      counts.points_accepted += s->point_count();
      counts.last_seq = std::max(counts.last_seq, s->seq);
      accepted.push_back(std::move(*s));
    }
    acks_.write(ack);
  }
  return accepted;
}

}  // namespace dnmap::transport
