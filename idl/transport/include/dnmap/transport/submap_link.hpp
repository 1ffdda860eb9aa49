#pragma once
// The submap protocol on top of the transport (docs/protocol.md, "Submap delivery"): the robot
// keeps every submap until the server acknowledges it and re-sends it when the ack is late; the
// server validates, drops duplicates and acknowledges every copy it receives.
#include <chrono>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "dnmap/messages.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap::transport {

struct SubmapSenderConfig {
  std::chrono::milliseconds resend_after{1000};  // no ack this long after a send: send again
  size_t max_pending = 64;                       // submit() refuses more unacknowledged submaps
};

class SubmapSender {
 public:
  // Writes kSubmapTopic and reads kSubmapAckTopic of `participant`.
  SubmapSender(Participant& participant, std::string robot_id, SubmapSenderConfig config = {});

  // Stamps robot_id and the next sequence number, sends, and returns the sequence number.
  // Throws dnmap::Error when max_pending submaps are still unacknowledged.
  uint64_t submit(msg::Submap submap);
  // Takes this robot's acks and re-sends overdue submaps. Returns the acks taken (accepted,
  // duplicate and rejected all end a submap's wait; a rejected one is never re-sent).
  std::vector<msg::SubmapAck> poll();
  // Polls until nothing is pending or `timeout` passes; true when nothing is pending.
  bool flush(std::chrono::milliseconds timeout);

  size_t pending() const { return pending_.size(); }
  uint64_t resends() const { return resends_; }
  const std::string& robot_id() const { return robot_id_; }

 private:
  struct Pending {
    msg::Submap submap;
    std::chrono::steady_clock::time_point sent;
  };
  std::string robot_id_;
  SubmapSenderConfig config_;
  Writer<msg::Submap> writer_;
  Reader<msg::SubmapAck> acks_;
  std::map<uint64_t, Pending> pending_;
  uint64_t next_seq_ = 0;
  uint64_t resends_ = 0;
};

class SubmapReceiver {
 public:
  // Reads kSubmapTopic and writes kSubmapAckTopic of `participant`.
  explicit SubmapReceiver(Participant& participant, msg::SubmapLimits limits = {});

  // Takes every waiting submap, acknowledges each copy (accepted, duplicate or rejected with the
  // validation message) and returns the newly accepted ones in arrival order.
  std::vector<msg::Submap> poll();
  bool wait_for_data(std::chrono::milliseconds timeout) { return submaps_.wait_for_data(timeout); }
  const std::map<std::string, msg::RobotCounts>& counts() const { return counts_; }

 private:
  // Sequence numbers seen from one robot: all below `floor`, plus those in `above`.
  struct Seen {
    uint64_t floor = 0;
    std::set<uint64_t> above;
    bool contains(uint64_t seq) const { return seq < floor || above.count(seq) > 0; }
    void insert(uint64_t seq);
  };
  msg::SubmapLimits limits_;
  Reader<msg::Submap> submaps_;
  Writer<msg::SubmapAck> acks_;
  std::map<std::string, Seen> seen_;
  std::map<std::string, msg::RobotCounts> counts_;
};

}  // namespace dnmap::transport
