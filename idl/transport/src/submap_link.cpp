#include "dnmap/transport/submap_link.hpp"

namespace dnmap::transport {

SubmapSender::SubmapSender(Participant& participant, std::string robot_id, SubmapSenderConfig config)
    : robot_id_(std::move(robot_id)),
      config_(config),
      writer_(participant.create_writer<Submap>(kSubmapTopic, submap_qos())),
      acks_(participant.create_reader<msg::SubmapAck>(kSubmapAckTopic, ack_qos())) {
  if (robot_id_.empty()) throw Error("SubmapSender: robot_id must not be empty");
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

SubmapReceiver::SubmapReceiver(Participant& participant, Handler handler)
    : handler_(std::move(handler)),
      submaps_(participant.create_reader<Submap>(kSubmapTopic, submap_qos())),
      acks_(participant.create_writer<msg::SubmapAck>(kSubmapAckTopic, ack_qos())) {
  if (!handler_) throw Error("SubmapReceiver: a handler is required");
}

size_t SubmapReceiver::poll() {
  size_t handled = 0;
  for (;;) {
    std::optional<msg::SubmapAck> ack;
    try {
      auto s = submaps_.take();
      if (!s) break;
      ack = handler_(*s);
      if (ack) {
        ack->robot_id = s->robot_id;
        ack->seq = s->sequence;
      }
    } catch (const MalformedSubmap& e) {
      ack = msg::SubmapAck{e.robot_id, e.seq, msg::AckStatus::rejected, e.reason};
    }
    if (ack) acks_.write(*ack);
    ++handled;
  }
  return handled;
}

}  // namespace dnmap::transport
