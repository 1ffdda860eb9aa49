// The robot's SubmapPublisher when a DDS write blocks. Behind a link that lost its carrier at the far end
// (the other end's `ip link set down`, a Wi-Fi link out of range), packets queue at the stopped device until
// the socket's buffer is full, and then a write blocks in sendmsg, for seconds (docs/operations.md). Here
// the robot's submap writer is gated: while the gate is shut every write blocks, as it would then. The
// caller of publish() (a robot's sensor loop) must not block with it.
#include <gtest/gtest.h>

#include <atomic>
#include <condition_variable>
#include <mutex>
#include <set>
#include <thread>

#include "dnmap/client/submap_publisher.hpp"
#include "dnmap/transport/submap_link.hpp"
#include "wire_test_util.hpp"

namespace dnmap::transport {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

// Shut: every write waits in pass() until opened, or at most `limit` after the shutting (so a publisher
// that writes in its caller's thread fails the test instead of hanging it).
class Gate {
 public:
  void shut(std::chrono::milliseconds limit = 8000ms) {
    std::lock_guard lock(mutex_);
    open_ = false;
    reopen_at_ = Clock::now() + limit;
  }
  void open() {
    {
      std::lock_guard lock(mutex_);
      open_ = true;
    }
    changed_.notify_all();
  }
  void pass() {
    std::unique_lock lock(mutex_);
    ++waiting_;
    changed_.notify_all();
    changed_.wait_until(lock, reopen_at_, [&] { return open_; });
    --waiting_;
    ++passed_;
  }
  // Waits until a write is blocked at the gate.
  bool wait_blocked(std::chrono::milliseconds timeout) {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, timeout, [&] { return waiting_ > 0; });
  }
  int passed() {
    std::lock_guard lock(mutex_);
    return passed_;
  }

 private:
  std::mutex mutex_;
  std::condition_variable changed_;
  bool open_ = true;
  Clock::time_point reopen_at_;
  int waiting_ = 0, passed_ = 0;
};

class GatedSubmapWriter : public detail::WriterImpl {
 public:
  GatedSubmapWriter(Writer<Submap> inner, Gate& gate) : inner_(std::move(inner)), gate_(gate) {}
  void write(const void* message) override {
    gate_.pass();
    inner_.write(*static_cast<const Submap*>(message));
  }
  MatchStatus match_status() override { return inner_.match_status(); }
  bool wait_for_acknowledgments(std::chrono::milliseconds timeout) override {
    return inner_.wait_for_acknowledgments(timeout);
  }

 private:
  Writer<Submap> inner_;
  Gate& gate_;
};

class AckReader : public detail::ReaderImpl {
 public:
  explicit AckReader(Reader<msg::SubmapAck> inner) : inner_(std::move(inner)) {}
  bool take(void* message, SampleOrigin* origin) override {
    auto m = origin ? inner_.take(*origin) : inner_.take();
    if (!m) return false;
    *static_cast<msg::SubmapAck*>(message) = std::move(*m);
    return true;
  }
  bool wait_for_data(std::chrono::milliseconds timeout) override { return inner_.wait_for_data(timeout); }
  MatchStatus match_status() override { return inner_.match_status(); }

 private:
  Reader<msg::SubmapAck> inner_;
};

// A real participant whose submap writes pass the gate; it makes what a SubmapSender needs, nothing else.
class GatedParticipant : public Participant {
 public:
  GatedParticipant(Participant& inner, Gate& gate)
      : Participant(inner.vendor(), inner.domain_id(), inner.secure()), inner_(inner), gate_(gate) {}

 protected:
  std::unique_ptr<detail::WriterImpl> make_writer(MessageType type, const std::string& topic,
                                                  const TopicQos& qos) override {
    if (type != MessageType::submap) throw Error("GatedParticipant writes submaps only");
    return std::make_unique<GatedSubmapWriter>(inner_.create_writer<Submap>(topic, qos), gate_);
  }
  std::unique_ptr<detail::ReaderImpl> make_reader(MessageType type, const std::string& topic,
                                                  const TopicQos& qos) override {
    if (type != MessageType::submap_ack) throw Error("GatedParticipant reads acks only");
    return std::make_unique<AckReader>(inner_.create_reader<msg::SubmapAck>(topic, qos));
  }

 private:
  Participant& inner_;
  Gate& gate_;
};

class PublisherOverABlockedLink : public testing::TestWithParam<wiretest::Pair> {};

// While the writer blocks, publish() returns at once (it used to write in the caller's thread, under the
// lock the re-sends also held), stats() answers, and back-pressure still holds at max_in_flight. Once the
// writes go through again, every submap is answered exactly once and in the caller's sequence numbers.
TEST_P(PublisherOverABlockedLink, PublishNeverWaitsForTheNetworkAndEverySubmapLandsAfterwards) {
  Participant& server = wiretest::reader_side(GetParam().reader);
  const std::string id = "gated_" + std::string(vendor_name(GetParam().writer)) + "_" +
                         vendor_name(GetParam().reader) + "_" + std::to_string(getpid());
  std::mutex seen_mutex;
  std::multiset<uint64_t> seen;
  SubmapReceiver receiver(server, [&](const Submap& s) -> std::optional<msg::SubmapAck> {
    if (s.robot_id != id) return std::nullopt;
    std::lock_guard lock(seen_mutex);
    const bool first = seen.count(s.sequence) == 0;
    seen.insert(s.sequence);
    return msg::SubmapAck{"", 0, first ? msg::AckStatus::accepted : msg::AckStatus::duplicate, "", "", ""};
  });
  struct Serving {  // the server's ingest thread, stopped and joined however the test ends
    std::atomic<bool> stop{false};
    std::thread thread;
    ~Serving() {
      stop = true;
      if (thread.joinable()) thread.join();
    }
  } serving;
  serving.thread = std::thread([&] {
    while (!serving.stop) {
      receiver.wait_for_data(20ms);
      receiver.poll();
    }
  });

  Gate gate;
  GatedParticipant robot(wiretest::writer_side(GetParam().writer), gate);
  client::PublisherOptions options;
  options.resend_after = 300ms;
  options.resend_max = 1200ms;
  options.max_in_flight = 6;
  client::SubmapPublisher publisher(robot, id, options);
  // A first submap through an open link: the server is matched and answering.
  publisher.publish(wiretest::make_submap(id, 100, 20'000));
  ASSERT_TRUE(publisher.wait_all_answered(20s)) << "no answer with the link up";

  gate.shut();
  const uint64_t kDuringCut = options.max_in_flight;  // up to max_in_flight: none of these may wait
  double slowest_ms = 0;
  for (uint64_t i = 0; i < kDuringCut; ++i) {
    const auto t0 = Clock::now();
    publisher.publish(wiretest::make_submap(id, 101 + i, 20'000));
    slowest_ms = std::max(slowest_ms, std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    if (i == 0) {
      EXPECT_TRUE(gate.wait_blocked(5s)) << "no write blocked at the gate";
    }
  }
  std::printf("publish() during the cut: slowest %.2f ms\n", slowest_ms);
  EXPECT_LT(slowest_ms, 200.0) << "publish() waited for a blocked write";
  const auto t0 = Clock::now();
  const auto stats = publisher.stats();
  EXPECT_LT(Clock::now() - t0, 200ms) << "stats() waited for a blocked write";
  EXPECT_EQ(stats.published, 1 + kDuringCut);
  EXPECT_EQ(stats.in_flight, kDuringCut);
  EXPECT_FALSE(publisher.wait_all_answered(300ms));

  // One more: max_in_flight submaps await an answer, so this publish() waits, until answers free room.
  std::atomic<bool> extra_done{false};
  std::thread extra([&] {
    publisher.publish(wiretest::make_submap(id, 101 + kDuringCut, 20'000));
    extra_done = true;
  });
  std::this_thread::sleep_for(1500ms);  // a cut of about 2 s in all
  EXPECT_FALSE(extra_done) << "no back-pressure: more than max_in_flight submaps in flight";
  gate.open();
  extra.join();
  EXPECT_TRUE(publisher.wait_all_answered(30s)) << "submaps still unanswered after the link came back";
  const auto after = publisher.stats();
  EXPECT_EQ(after.published, 2 + kDuringCut);
  EXPECT_EQ(after.accepted, 2 + kDuringCut);
  EXPECT_EQ(after.in_flight, 0u);
  EXPECT_TRUE(publisher.rejections().empty());
  std::lock_guard lock(seen_mutex);
  for (uint64_t seq = 100; seq <= 101 + kDuringCut; ++seq) EXPECT_GE(seen.count(seq), 1u) << "seq " << seq;
  std::printf("writes through the gate: %d, re-sends: %llu\n", gate.passed(),
              static_cast<unsigned long long>(after.resent));
}

// Each vendor as the robot's (Cyclone DDS is the one whose writes were seen blocking), to a server of its own.
std::vector<wiretest::Pair> robot_on_every_vendor() {
  std::vector<wiretest::Pair> pairs;
  for (const auto v : available_vendors()) pairs.push_back({v, v});
  return pairs;
}
INSTANTIATE_TEST_SUITE_P(Vendors, PublisherOverABlockedLink, testing::ValuesIn(robot_on_every_vendor()),
                         wiretest::pair_name);

}  // namespace
}  // namespace dnmap::transport
