#pragma once
// A robot's submap publisher for applications: the transport's SubmapSender (keep every submap until
// the server answers, re-send when the answer is late, backing off) driven by a thread of its own, with blocking
// back-pressure, statistics, and the server's rejections and their reasons handed to the caller.
// Only that thread writes to DDS. A write can block for seconds (a link that lost its carrier at the far
// end fills the socket's buffer: docs/operations.md), and the caller's sensor loop must not block with it:
// publish() queues the submap and returns; it blocks only for the back-pressure of max_in_flight.
#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>

#include "dnmap/transport/submap_link.hpp"

namespace dnmap::client {

struct PublisherOptions {
  std::chrono::milliseconds resend_after{1500};  // re-send a submap not answered by then
  size_t max_in_flight = 32;                     // publish() blocks while this many await an answer
  // Later re-sends back off: twice the delay each time up to resend_max, stretched by a random factor in
  // [1, 1 + jitter) (transport::SubmapSenderConfig).
  std::chrono::milliseconds resend_max{15000};
  double jitter = 0.5;
};

struct PublisherStats {
  uint64_t published = 0, resent = 0, accepted = 0, duplicate = 0, rejected = 0;
  size_t in_flight = 0;
};

struct Rejection {
  uint64_t seq;
  std::string reason;
};

class SubmapPublisher {
 public:
  SubmapPublisher(transport::Participant& participant, std::string robot_id, PublisherOptions options = {});
  ~SubmapPublisher();
  SubmapPublisher(const SubmapPublisher&) = delete;
  SubmapPublisher& operator=(const SubmapPublisher&) = delete;

  // Sends the submap under this robot's id with the caller's `submap.sequence` (unique per robot; a
  // re-used one is answered "duplicate"): queues it for the publisher's thread and returns. Blocks while
  // max_in_flight submaps (queued or sent) await an answer, never on the network.
  void publish(Submap submap);
  // Waits until every published submap has an answer; false on timeout.
  bool wait_all_answered(std::chrono::milliseconds timeout);
  PublisherStats stats() const;
  std::vector<Rejection> rejections() const;
  // Called from the publisher's thread with every answer.
  void on_ack(std::function<void(const msg::SubmapAck&)> callback);

 private:
  void loop();
  // Hands the queued submaps to the sender, each written outside the lock; stops at a write that throws
  // (the submap stays first in the queue for the next pass). The publisher's thread only.
  void send_queued();
  size_t in_flight_locked() const { return queue_.size() + sending_ + sender_pending_; }
  mutable std::mutex mutex_;
  std::condition_variable changed_;  // an answer came, or the queue shrank
  std::condition_variable queued_;   // publish() queued a submap (or the destructor stops)
  std::deque<Submap> queue_;         // guarded by mutex_: published, not yet handed to the sender
  size_t sending_ = 0;               // guarded by mutex_: taken from the queue, being written
  size_t sender_pending_ = 0;        // guarded by mutex_: the sender's unanswered count at its last poll
  transport::SubmapSender sender_;   // the publisher's thread alone uses it (after the constructor)
  PublisherOptions options_;
  PublisherStats stats_;
  std::vector<Rejection> rejections_;
  std::function<void(const msg::SubmapAck&)> callback_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace dnmap::client
