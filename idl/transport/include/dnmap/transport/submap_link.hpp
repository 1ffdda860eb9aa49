#pragma once
// The submap protocol on top of the transport (docs/protocol.md, "Submap delivery"): the robot
// keeps every submap until the server acknowledges it and re-sends it when the ack is late; the
// server answers every copy it receives, so a lost ack is repaired by the next re-send.
#include <chrono>
#include <functional>
#include <map>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "dnmap/submap.hpp"
#include "dnmap/transport/messages.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap::transport {

// Re-sends back off: a submap not acknowledged resend_after after its send is sent again, then after
// twice that, four times, ... up to resend_max, each delay stretched by a random factor in [1, 1 + jitter)
// so robots that lost the server together do not re-send together (a full disk, a restart).
struct SubmapSenderConfig {
  std::chrono::milliseconds resend_after{1000};  // no ack this long after a send: send again
  size_t max_pending = 64;                       // submit() refuses more unacknowledged submaps
  std::chrono::milliseconds resend_max{15000};   // the delays double up to this
  double jitter = 0.5;                           // each delay times 1 + jitter * U[0, 1)
};

// The delay before re-send number `attempt` + 1 of a submap (attempt 0: after the first send) for a
// uniform draw `u` in [0, 1): min(resend_max, resend_after * 2^attempt) * (1 + jitter * u).
std::chrono::milliseconds resend_delay(const SubmapSenderConfig& config, uint32_t attempt, double u);

// Robot side.
class SubmapSender {
 public:
  // Writes kSubmapTopic and reads kSubmapAckTopic of `participant`; on a secured participant it writes in
  // partition robot/ROBOT_ID (the only one the robot's permissions allow), so `robot_id` must then be a
  // plain name (no wildcard, no '/').
  SubmapSender(Participant& participant, std::string robot_id, SubmapSenderConfig config = {});

  // Stamps robot_id and the next sequence number (0, 1, ...), sends, and returns the sequence
  // number. Throws dnmap::Error when max_pending submaps are unacknowledged.
  uint64_t submit(Submap submap);
  // Takes this robot's acks and re-sends overdue submaps (a re-send the writer cannot queue is tried at the
  // next poll; poll does not throw for it). Returns the acks that ended a wait: accepted,
  // duplicate and rejected all do (a rejected one is never re-sent); an answer for a submap no longer
  // pending (a re-send's, after the first ack) is dropped. With shards (an ack names the submap's owners,
  // docs/scaling.md) a submap waits until every owner on the latest list of one answering owner accepted it
  // (or holds it: a duplicate), and the ack returned is the last owner's. (Owners' lists differ while the
  // shards' views of who is up differ: one owner's whole list holding the submap is what makes it safe.)
  std::vector<msg::SubmapAck> poll();
  // Polls until nothing is pending or `timeout` passes; true when nothing is pending.
  bool flush(std::chrono::milliseconds timeout);

  // A robot that restarts continues after the last sequence number the server holds.
  void set_next_sequence(uint64_t seq) { next_seq_ = seq; }
  size_t pending() const { return pending_.size(); }
  uint64_t resends() const { return resends_; }
  const std::string& robot_id() const { return robot_id_; }

 private:
  struct Pending {
    Submap submap;
    std::chrono::steady_clock::time_point due;  // of the next re-send
    uint32_t attempts = 0;                      // re-sends so far
    std::map<std::string, std::vector<std::string>> owners;  // shards: each answering owner's latest list
    std::set<std::string> stored;                            // the owners that hold it
  };
  // Whether `ack` ends the wait of `p` (a shard's ack ends it once every owner named holds the submap).
  static bool ends_wait(Pending& p, const msg::SubmapAck& ack);
  std::chrono::steady_clock::time_point next_due(std::chrono::steady_clock::time_point now, uint32_t attempts);
  std::string robot_id_;
  SubmapSenderConfig config_;
  Writer<Submap> writer_;
  Reader<msg::SubmapAck> acks_;
  std::map<uint64_t, Pending> pending_;
  uint64_t next_seq_ = 0;
  uint64_t resends_ = 0;
  std::minstd_rand jitter_rng_;
};

// The robot id a secured writer may write as: ROBOT_ID of its only partition robot/ROBOT_ID; nullopt when
// the origin names no single robot partition.
std::optional<std::string> robot_of_origin(const SampleOrigin& origin);
// Whether `robot_id` can name a robot partition (non-empty, no '/', no partition wildcard * ? [ ] \).
bool is_partition_name(const std::string& robot_id);

// Server side: hands every received copy to `handler` (validation, de-duplication, storage: the
// server's ingest) and publishes its answer. The ack's robot id and sequence number are always
// the submap's, whatever the handler fills in. A handler that cannot decide now (e.g. the store
// failed) returns nullopt: no ack is sent and the robot re-sends later.
// On a secured participant the identity is bound to the data: it reads the robot partitions (robot/*) and a
// submap whose robot_id is not the robot of the partition it came in is refused before the handler, with
// no ack (an ack would end the named robot's own wait); `refused` hears of it.
class SubmapReceiver {
 public:
  using Handler = std::function<std::optional<msg::SubmapAck>(const Submap&)>;
  // The robot the writer is (empty when unknown), the submap's claimed robot id and sequence, and why.
  using RefusalHandler = std::function<void(const std::string& writer_robot, const std::string& claimed_robot,
                                            uint64_t seq, const std::string& why)>;
  // Reads kSubmapTopic and writes kSubmapAckTopic of `participant`.
  SubmapReceiver(Participant& participant, Handler handler, RefusalHandler refused = nullptr);

  // Handles every submap waiting when it is called, one robot after another (round robin); returns how
  // many. A malformed one is rejected without the handler.
  size_t poll();
  bool wait_for_data(std::chrono::milliseconds timeout) { return submaps_.wait_for_data(timeout); }

 private:
  // Nullopt when the submap may pass to the handler; else why it is refused (secured participants only).
  std::optional<std::string> refusal(const SampleOrigin& origin, const std::string& claimed_robot) const;
  // One taken sample: a submap for the handler, or one that did not convert (answered rejected).
  void handle(const std::optional<Submap>& submap, const SampleOrigin& origin,
              const std::optional<MalformedSubmap>& malformed);

  Handler handler_;
  RefusalHandler refused_;
  bool bind_identity_;
  Reader<Submap> submaps_;
  Writer<msg::SubmapAck> acks_;
};

}  // namespace dnmap::transport
