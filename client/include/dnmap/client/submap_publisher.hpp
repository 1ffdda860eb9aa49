#pragma once
// A robot's submap publisher for applications: the transport's SubmapSender (keep every submap until
// the server answers, re-send when the answer is late, backing off) driven by a thread of its own, with blocking
// back-pressure, statistics, and the server's rejections and their reasons handed to the caller.
#include <atomic>
#include <condition_variable>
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
  // re-used one is answered "duplicate"). Blocks while max_in_flight submaps await an answer.
  void publish(Submap submap);
  // Waits until every published submap has an answer; false on timeout.
  bool wait_all_answered(std::chrono::milliseconds timeout);
  PublisherStats stats() const;
  std::vector<Rejection> rejections() const;
  // Called from the publisher's thread with every answer.
  void on_ack(std::function<void(const msg::SubmapAck&)> callback);

 private:
  void loop();
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  transport::SubmapSender sender_;  // guarded by mutex_
  PublisherOptions options_;
  PublisherStats stats_;
  std::vector<Rejection> rejections_;
  std::function<void(const msg::SubmapAck&)> callback_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace dnmap::client
