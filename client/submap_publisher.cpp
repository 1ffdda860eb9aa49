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
  stop_ = true;
  thread_.join();
}

void SubmapPublisher::on_ack(std::function<void(const msg::SubmapAck&)> callback) {
  std::lock_guard lock(mutex_);
  callback_ = std::move(callback);
}

void SubmapPublisher::publish(Submap submap) {
  std::unique_lock lock(mutex_);
  changed_.wait(lock, [&] { return sender_.pending() < options_.max_in_flight; });
  sender_.set_next_sequence(submap.sequence);
  sender_.submit(std::move(submap));
  ++stats_.published;
  stats_.in_flight = sender_.pending();
}

bool SubmapPublisher::wait_all_answered(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  return changed_.wait_for(lock, timeout, [&] { return sender_.pending() == 0; });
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
    std::vector<msg::SubmapAck> acks;
    std::function<void(const msg::SubmapAck&)> callback;
    {
      std::lock_guard lock(mutex_);
      try {
        acks = sender_.poll();
      } catch (const std::exception&) {
        // A re-send that could not be queued is tried again at the next poll.
      }
      for (const auto& a : acks) {
        if (a.status == msg::AckStatus::accepted) ++stats_.accepted;
        if (a.status == msg::AckStatus::duplicate) ++stats_.duplicate;
        if (a.status == msg::AckStatus::rejected) {
          ++stats_.rejected;
          rejections_.push_back({a.seq, a.reason});
        }
      }
      stats_.resent = sender_.resends();
      stats_.in_flight = sender_.pending();
      callback = callback_;
    }
    if (!acks.empty()) changed_.notify_all();
    if (callback)
      for (const auto& a : acks) callback(a);
    std::this_thread::sleep_for(acks.empty() ? 10ms : 0ms);
  }
}

}  // namespace dnmap::client
