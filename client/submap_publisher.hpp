#pragma once
// Publishes a robot's submaps and makes sure each one reaches the server's store: every submap is
// re-sent until the server acknowledges it (DDS reliability alone can lose a first fragmented sample
// between vendors: docs/protocol.md), and rejections reach the caller with the server's reason.
#include <atomic>
#include <condition_variable>
#include <functional>
#include <map>
#include <mutex>
#include <thread>

#include "dnmap/messages.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap::client {

struct PublisherOptions {
  std::chrono::milliseconds resend_after{1500};  // re-send a submap not acknowledged by then
  size_t max_in_flight = 32;                     // publish() blocks while this many await an answer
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

  // Sends the submap (its robot_id is set to this robot's); the caller picks `submap.seq`, unique per
  // robot (re-using one makes the server answer "duplicate"). Blocks while max_in_flight are unanswered.
  void publish(msg::Submap submap);
  // Waits until every published submap has an answer; false on timeout.
  bool wait_all_answered(std::chrono::milliseconds timeout);
  PublisherStats stats() const;
  std::vector<Rejection> rejections() const;
  // Called from the publisher's thread with every answer.
  void on_ack(std::function<void(const msg::SubmapAck&)> callback);

 private:
  void loop();
  using Clock = std::chrono::steady_clock;
  struct Pending {
    msg::Submap submap;
    Clock::time_point sent;
  };
  std::string robot_id_;
  PublisherOptions options_;
  transport::Writer<msg::Submap> writer_;
  transport::Reader<msg::SubmapAck> acks_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::mutex write_mutex_;
  std::map<uint64_t, Pending> pending_;
  PublisherStats stats_;
  std::vector<Rejection> rejections_;
  std::function<void(const msg::SubmapAck&)> callback_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace dnmap::client
