#include "dnmap/client/submap_publisher.hpp"

namespace dnmap::client {

using namespace std::chrono_literals;

SubmapPublisher::SubmapPublisher(transport::Participant& participant, std::string robot_id,
                                 PublisherOptions options)
    : sender_(participant, std::move(robot_id),
              transport::SubmapSenderConfig{options.resend_after, options.max_in_flight, options.resend_max,
                                            options.jitter}),
      options_(options) {
  if (sender_.robot_id().empty()) throw Error("a robot needs a non-empty robot id");
  thread_ = std::thread([this] { loop(); });
}

SubmapPublisher::~SubmapPublisher() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  queued_.notify_all();
  thread_.join();
}

void SubmapPublisher::on_ack(std::function<void(const msg::SubmapAck&)> callback) {
  std::lock_guard lock(mutex_);
  callback_ = std::move(callback);
}

void SubmapPublisher::publish(Submap submap) {
  {
    std::unique_lock lock(mutex_);
    changed_.wait(lock, [&] { return in_flight_locked() < options_.max_in_flight; });
    queue_.push_back(std::move(submap));
    ++stats_.published;
    stats_.in_flight = in_flight_locked();
  }
  queued_.notify_one();
}

bool SubmapPublisher::wait_all_answered(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  return changed_.wait_for(lock, timeout, [&] { return in_flight_locked() == 0; });
}

PublisherStats SubmapPublisher::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

std::vector<Rejection> SubmapPublisher::rejections() const {
  std::lock_guard lock(mutex_);
  return rejections_;
}

void SubmapPublisher::send_queued() {
  for (;;) {
    Submap next;
    {
      std::lock_guard lock(mutex_);
      if (queue_.empty()) return;
      next = std::move(queue_.front());
      queue_.pop_front();
      ++sending_;
    }
    bool sent = true;
    try {
      // A copy to the sender: a write that throws (the writer's history full) loses the sender's copy,
      // not this one.
      sender_.set_next_sequence(next.sequence);
      sender_.submit(next);
    } catch (const std::exception&) {
      sent = false;
    }
    std::lock_guard lock(mutex_);
    --sending_;
    if (!sent) {
      queue_.push_front(std::move(next));  // first again, tried at the next pass
      return;
    }
    sender_pending_ = sender_.pending();
  }
}

void SubmapPublisher::loop() {
  for (;;) {
    {
      std::unique_lock lock(mutex_);
      queued_.wait_for(lock, 10ms, [&] { return stop_ || !queue_.empty(); });
      if (stop_) return;
    }
    send_queued();
    std::vector<msg::SubmapAck> acks;
    acks = sender_.poll();  // re-sends overdue submaps: may block on the network, with no lock held
    std::function<void(const msg::SubmapAck&)> callback;
    {
      std::lock_guard lock(mutex_);
      for (const auto& a : acks) {
        if (a.status == msg::AckStatus::accepted) ++stats_.accepted;
        if (a.status == msg::AckStatus::duplicate) ++stats_.duplicate;
        if (a.status == msg::AckStatus::rejected) {
          ++stats_.rejected;
          rejections_.push_back({a.seq, a.reason});
        }
      }
      sender_pending_ = sender_.pending();
      stats_.resent = sender_.resends();
      stats_.in_flight = in_flight_locked();
      callback = callback_;
    }
    changed_.notify_all();
    if (callback)
      for (const auto& a : acks) callback(a);
  }
}

}  // namespace dnmap::client
