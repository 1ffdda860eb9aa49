#include "submap_publisher.hpp"

namespace dnmap::client {

using namespace std::chrono_literals;

SubmapPublisher::SubmapPublisher(transport::Participant& participant, std::string robot_id, PublisherOptions options)
    : robot_id_(std::move(robot_id)),
      options_(options),
      writer_(participant.create_writer<msg::Submap>(transport::kSubmapTopic, transport::submap_qos())),
      acks_(participant.create_reader<msg::SubmapAck>(transport::kSubmapAckTopic, transport::ack_qos())) {
  if (robot_id_.empty()) throw Error("a robot needs a non-empty robot id");
  thread_ = std::thread([this] { loop(); });
}

SubmapPublisher::~SubmapPublisher() {
  stop_ = true;
  thread_.join();
}

void SubmapPublisher::on_ack(std::function<void(const msg::SubmapAck&)> callback) {
  std::lock_guard lock(mutex_);
  callback_ = std::move(callback);
}

void SubmapPublisher::publish(msg::Submap submap) {
  submap.robot_id = robot_id_;
  {
    std::unique_lock lock(mutex_);
    changed_.wait(lock, [&] { return pending_.size() < options_.max_in_flight || stop_; });
    pending_[submap.seq] = {submap, Clock::now()};
    ++stats_.published;
    stats_.in_flight = pending_.size();
  }
  std::lock_guard w(write_mutex_);
  writer_.write(submap);
}

bool SubmapPublisher::wait_all_answered(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  return changed_.wait_for(lock, timeout, [&] { return pending_.empty(); });
}

PublisherStats SubmapPublisher::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

std::vector<Rejection> SubmapPublisher::rejections() const {
  std::lock_guard lock(mutex_);
  return rejections_;
}

void SubmapPublisher::loop() {
  while (!stop_) {
    if (acks_.wait_for_data(50ms)) {
      while (auto ack = acks_.take()) {
        if (ack->robot_id != robot_id_) continue;  // every robot's answers share the topic
        std::function<void(const msg::SubmapAck&)> callback;
        {
          std::lock_guard lock(mutex_);
          if (!pending_.erase(ack->seq)) continue;  // an answer to a re-send already answered
          if (ack->status == msg::AckStatus::accepted) ++stats_.accepted;
          if (ack->status == msg::AckStatus::duplicate) ++stats_.duplicate;
          if (ack->status == msg::AckStatus::rejected) {
            ++stats_.rejected;
            rejections_.push_back({ack->seq, ack->reason});
          }
          stats_.in_flight = pending_.size();
          callback = callback_;
        }
        changed_.notify_all();
        if (callback) callback(*ack);
      }
    }
    // Re-send what has waited too long (the server answers a stored one as a duplicate).
    std::vector<msg::Submap> overdue;
    {
      std::lock_guard lock(mutex_);
      const auto now = Clock::now();
      for (auto& [seq, p] : pending_)
        if (now - p.sent > options_.resend_after) {
          overdue.push_back(p.submap);
          p.sent = now;
          ++stats_.resent;
        }
    }
    for (const auto& s : overdue) {
      try {
        std::lock_guard w(write_mutex_);
        writer_.write(s);
      } catch (const std::exception&) {
        // History full or no reader yet: the next round tries again.
      }
    }
  }
}

}  // namespace dnmap::client
