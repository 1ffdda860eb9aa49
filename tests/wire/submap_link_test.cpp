// The submap protocol between a robot (SubmapSender) and a server (SubmapReceiver) for every
// vendor pair: each submap is integrated exactly once, invalid ones are rejected with a reason,
// and lost deliveries are recovered by re-sending.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <limits>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include "dnmap/transport/submap_link.hpp"
#include "wire_test_util.hpp"

namespace dnmap::transport {
namespace {

using namespace std::chrono_literals;
using wiretest::all_pairs;
using wiretest::make_submap;
using wiretest::Pair;
using wiretest::pair_name;

class SubmapLink : public testing::TestWithParam<Pair> {
 protected:
  // The robot writes, the server reads; each test uses its own robot id.
  Participant& robot() { return wiretest::writer_side(GetParam().writer); }
  Participant& server() { return wiretest::reader_side(GetParam().reader); }
  std::string robot_id(const char* test) const {
    // The pid too: another test process may share the domain (pid % 200) and the fixed topics.
    return std::string(test) + "_" + vendor_name(GetParam().writer) + "_" + vendor_name(GetParam().reader) +
           "_" + std::to_string(getpid());
  }
};

// A stand-in for the server's ingest: validation by check_submap, de-duplication in memory.
struct TestIngest {
  std::string robot;
  std::map<uint64_t, int> integrated;
  std::set<uint64_t> seen;
  std::optional<msg::SubmapAck> operator()(const Submap& s) {
    if (s.robot_id != robot) return std::nullopt;  // not this test's robot
    if (!seen.insert(s.sequence).second)
      return msg::SubmapAck{"", 0, msg::AckStatus::duplicate, "already received", "", ""};
    if (auto why = check_submap(s, {})) return msg::SubmapAck{"", 0, msg::AckStatus::rejected, *why, "", ""};
    ++integrated[s.sequence];
    return msg::SubmapAck{"", 0, msg::AckStatus::accepted, "", "", ""};
  }
};

TEST_P(SubmapLink, EverySubmapIntegratedOnceAndInvalidOnesRejected) {
  TestIngest ingest{robot_id("once"), {}, {}};
  SubmapReceiver receiver(server(), [&](const Submap& s) { return ingest(s); });
  SubmapSender sender(robot(), ingest.robot, {300ms, 64});
  constexpr int kCount = 6, kBad = 4;
  for (int i = 0; i < kCount; ++i) {
    Submap s = make_submap("ignored", 99, 200'000);  // the sender stamps id and sequence
    if (i == kBad) s.points[5].y() = std::numeric_limits<float>::quiet_NaN();
    EXPECT_EQ(sender.submit(std::move(s)), static_cast<uint64_t>(i));
  }
  std::vector<msg::SubmapAck> acks;
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while (sender.pending() > 0 && std::chrono::steady_clock::now() < deadline) {
    receiver.wait_for_data(20ms);
    receiver.poll();
    for (auto& a : sender.poll()) acks.push_back(std::move(a));
  }
  EXPECT_EQ(sender.pending(), 0u);
  ASSERT_EQ(ingest.integrated.size(), static_cast<size_t>(kCount - 1));
  for (const auto& [seq, times] : ingest.integrated) {
    EXPECT_NE(seq, static_cast<uint64_t>(kBad));
    EXPECT_EQ(times, 1) << "seq " << seq;
  }
  bool saw_reject = false;
  for (const auto& a : acks) {
    EXPECT_EQ(a.robot_id, sender.robot_id());  // filled in by the receiver, not the handler
    if (a.seq == kBad && a.status == msg::AckStatus::rejected) {
      saw_reject = true;
      EXPECT_NE(a.reason.find("point 5 is not finite"), std::string::npos) << a.reason;
    }
  }
  EXPECT_TRUE(saw_reject);
}

TEST_P(SubmapLink, LostDeliveriesAreResent) {
  // A server that silently drops the first copy of every submap, as a lost sample would, and
  // acknowledges the second.
  auto submaps = server().create_reader<Submap>(kSubmapTopic, submap_qos());
  auto acks = server().create_writer<msg::SubmapAck>(kSubmapAckTopic, ack_qos());
  SubmapSender sender(robot(), robot_id("lossy"), {200ms, 64});
  const std::string id = sender.robot_id();
  constexpr uint64_t kCount = 4;
  for (uint64_t i = 0; i < kCount; ++i) sender.submit(make_submap(id, 0, 50'000));
  std::map<uint64_t, int> copies;
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while (sender.pending() > 0 && std::chrono::steady_clock::now() < deadline) {
    if (auto s = submaps.take(20ms)) {
      if (s->robot_id != id) continue;
      if (++copies[s->sequence] >= 2) acks.write({id, s->sequence, msg::AckStatus::accepted, "", "", ""});
    }
    sender.poll();
  }
  EXPECT_EQ(sender.pending(), 0u);
  EXPECT_GE(sender.resends(), kCount);
  ASSERT_EQ(copies.size(), kCount);
  for (const auto& [seq, n] : copies) EXPECT_GE(n, 2) << "seq " << seq;
}

// Shards (docs/scaling.md): a submap feeding regions of shards a and b waits for both; an answer from a
// server its acks do not name, or a second answer of a, ends nothing. A submap that only a owns is done at
// a's answer; one whose owners list each other differently is done once one owner's whole list holds it.
TEST_P(SubmapLink, AShardedSubmapWaitsForEveryOwner) {
  auto submaps = server().create_reader<Submap>(kSubmapTopic, submap_qos());
  auto acks = server().create_writer<msg::SubmapAck>(kSubmapAckTopic, ack_qos());
  SubmapSender sender(robot(), robot_id("shards"), {200ms, 64});
  const std::string id = sender.robot_id();
  const uint64_t both = sender.submit(make_submap(id, 0, 1'000));
  const uint64_t only_a = sender.submit(make_submap(id, 0, 1'000));
  const auto ack = [&](uint64_t seq, const char* server, const char* owners) {
    acks.write({id, seq, msg::AckStatus::accepted, "", server, owners});
  };
  // Both submaps must have arrived, and the robot's ack reader must have matched the answers' writer.
  std::set<uint64_t> arrived;
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while (arrived.size() < 2 && std::chrono::steady_clock::now() < deadline)
    if (auto s = submaps.take(20ms); s && s->robot_id == id) arrived.insert(s->sequence);
  ASSERT_EQ(arrived.size(), 2u);
  ASSERT_TRUE(acks.wait_matched(1, 10s)) << "the robot's ack reader never matched";
  ack(both, "a", "a,b");
  ack(both, "a", "a,b");
  ack(both, "c", "a,b");  // no owner of it
  ack(only_a, "a", "a");
  std::vector<msg::SubmapAck> ended;
  auto poll_for = [&](std::chrono::milliseconds span) {
    const auto until = std::chrono::steady_clock::now() + span;
    while (std::chrono::steady_clock::now() < until) {
      for (auto& a : sender.poll()) ended.push_back(std::move(a));
      std::this_thread::sleep_for(10ms);
    }
  };
  // Until an answer ends a submap (discovery and delivery take their time beside other tests), then a
  // little longer: the acks of one writer arrive in order, so every answer above has been taken by then.
  const auto poll_until = [&](std::size_t count) {
    const auto until = std::chrono::steady_clock::now() + 15s;
    while (ended.size() < count && std::chrono::steady_clock::now() < until) poll_for(20ms);
    poll_for(300ms);
  };
  poll_until(1);
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_EQ(ended[0].seq, only_a);
  EXPECT_EQ(sender.pending(), 1u) << "the submap both shards own waits for b";
  ack(both, "b", "a,b");
  poll_until(2);
  ASSERT_EQ(ended.size(), 2u);
  EXPECT_EQ(ended[1].seq, both);
  EXPECT_EQ(ended[1].server_id, "b");
  EXPECT_EQ(sender.pending(), 0u);
  // With standbys (shards.replicas 2) the owners' views of who is up may differ: a still counts b, b
  // already counts a as down and takes the submap alone (handing it to a later). b's whole list holds it:
  // safe.
  const uint64_t views = sender.submit(make_submap(id, 0, 1'000));
  arrived.clear();
  while (arrived.empty() && std::chrono::steady_clock::now() < deadline + 20s)
    if (auto s = submaps.take(20ms); s && s->robot_id == id && s->sequence == views) arrived.insert(s->sequence);
  ack(views, "a", "a,c");
  poll_for(500ms);
  EXPECT_EQ(ended.size(), 2u) << "a's list waits for c";
  ack(views, "b", "b");
  poll_until(3);
  ASSERT_EQ(ended.size(), 3u);
  EXPECT_EQ(ended[2].seq, views);
  EXPECT_EQ(ended[2].server_id, "b") << "a's answer, taken before b's, must not have ended it";
  EXPECT_EQ(sender.pending(), 0u);
}

// Robots flooding an ingest slower than their sum (a store write per submap) each get a share of it: none
// waits behind the others for as long as submaps keep coming. The soak's 8 robots at 10 Hz once ranged
// from 52 to 1656 accepted submaps each (docs/benchmarks.md, "Soak").
TEST_P(SubmapLink, ASlowIngestServesEveryRobotItsShare) {
  constexpr int kRobots = 4;
  std::vector<std::string> ids;
  for (int r = 0; r < kRobots; ++r) ids.push_back(robot_id("fair") + "_" + std::to_string(r));
  std::mutex mutex;
  std::map<std::string, std::set<uint64_t>> accepted;
  SubmapReceiver receiver(server(), [&](const Submap& s) -> std::optional<msg::SubmapAck> {
    if (std::find(ids.begin(), ids.end(), s.robot_id) == ids.end()) return std::nullopt;
    std::this_thread::sleep_for(8ms);  // the store's write and fsync
    std::lock_guard lock(mutex);
    const bool fresh = accepted[s.robot_id].insert(s.sequence).second;
    return msg::SubmapAck{"", 0, fresh ? msg::AckStatus::accepted : msg::AckStatus::duplicate, "", "", ""};
  });
  std::atomic<bool> stop{false};
  std::thread ingest([&] {
    while (!stop)
      if (receiver.wait_for_data(20ms)) receiver.poll();
  });
  std::vector<std::unique_ptr<SubmapSender>> senders;
  for (const auto& id : ids) senders.push_back(std::make_unique<SubmapSender>(robot(), id, SubmapSenderConfig{200ms, 16}));
  const auto until = std::chrono::steady_clock::now() + 5s;
  while (std::chrono::steady_clock::now() < until) {
    for (auto& sender : senders) {
      while (sender->pending() < 16) sender->submit(make_submap("ignored", 0, 2'000));
      sender->poll();
    }
    std::this_thread::sleep_for(2ms);
  }
  stop = true;
  ingest.join();
  std::lock_guard lock(mutex);
  size_t least = std::numeric_limits<size_t>::max(), most = 0, total = 0;
  std::string counts;
  for (const auto& id : ids) {
    const size_t n = accepted[id].size();
    least = std::min(least, n), most = std::max(most, n), total += n;
    counts += " " + std::to_string(n);
  }
  std::printf("accepted per robot:%s\n", counts.c_str());
  EXPECT_GT(total, 100u) << "accepted per robot:" << counts;
  EXPECT_GE(least * 2, most) << "accepted per robot:" << counts;
}

INSTANTIATE_TEST_SUITE_P(Pairs, SubmapLink, testing::ValuesIn(all_pairs()), pair_name);

TEST(SubmapBackoff, DelaysDoubleUpToTheCapStretchedByTheJitter) {
  const SubmapSenderConfig c{100ms, 64, 1000ms, 0.5};
  EXPECT_EQ(resend_delay(c, 0, 0.0), 100ms);
  EXPECT_EQ(resend_delay(c, 1, 0.0), 200ms);
  EXPECT_EQ(resend_delay(c, 3, 0.0), 800ms);
  EXPECT_EQ(resend_delay(c, 4, 0.0), 1000ms);  // capped
  EXPECT_EQ(resend_delay(c, 1000, 0.0), 1000ms);
  EXPECT_EQ(resend_delay(c, 0, 0.5), 125ms);
  EXPECT_EQ(resend_delay(c, 2, 0.999), 599ms);
  EXPECT_EQ(resend_delay(c, 9, 0.5), 1250ms);
  EXPECT_EQ(resend_delay({100ms, 64, 1000ms, 0.0}, 2, 0.9), 400ms);
  auto& p = wiretest::writer_side(available_vendors().front());
  EXPECT_THROW(SubmapSender(p, "r", {100ms, 64, 50ms, 0.5}), Error);
  EXPECT_THROW(SubmapSender(p, "r", {0ms, 64, 50ms, 0.5}), Error);
  EXPECT_THROW(SubmapSender(p, "r", {100ms, 64, 1000ms, 1.5}), Error);
}

// A server that never answers (down, or its disk full): the copies of one submap come further and further
// apart, and submaps sent together are re-sent at scattered times, not all at once.
TEST(SubmapBackoff, ASenderWithoutAnswersBacksOffWithJitter) {
  const Vendor v = available_vendors().front();
  auto submaps = wiretest::reader_side(v).create_reader<Submap>(kSubmapTopic, submap_qos());
  const std::string one = "backoff_one_" + std::to_string(getpid()), many = "backoff_many_" + std::to_string(getpid());
  SubmapSender a(wiretest::writer_side(v), one, {40ms, 64, 640ms, 0.5});
  SubmapSender b(wiretest::writer_side(v), many, {200ms, 64, 10000ms, 1.0});
  std::this_thread::sleep_for(300ms);  // matched before the first write
  const auto start = std::chrono::steady_clock::now();
  a.submit(make_submap(one, 0, 100));
  constexpr int kMany = 20;
  for (int i = 0; i < kMany; ++i) b.submit(make_submap(many, 0, 100));
  std::vector<double> copies_of_one;                   // arrival times, s after the first send
  std::map<uint64_t, std::vector<double>> copies_of_many;
  const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  while (elapsed() < 2.5) {
    a.poll();
    b.poll();
    while (auto s = submaps.take(5ms)) {
      if (s->robot_id == one) copies_of_one.push_back(elapsed());
      if (s->robot_id == many) copies_of_many[s->sequence].push_back(elapsed());
    }
  }
  // Delays 40, 80, 160, 320, 640, 640 ms, each times [1, 1.5): 4 to 6 re-sends in 2.5 s (a fixed 40 ms
  // period would make about 60).
  EXPECT_GE(a.resends(), 4u);
  EXPECT_LE(a.resends(), 6u);
  ASSERT_GE(copies_of_one.size(), 5u);
  const double first_gap = copies_of_one[1] - copies_of_one[0];
  const double fourth_gap = copies_of_one[4] - copies_of_one[3];
  EXPECT_GT(fourth_gap, 4.0 * first_gap) << first_gap << " s then " << fourth_gap << " s";
  // The 20 submaps sent within a few ms are first re-sent over [200, 400) ms.
  ASSERT_EQ(copies_of_many.size(), static_cast<size_t>(kMany));
  double lo = 1e9, hi = 0;
  for (const auto& [seq, times] : copies_of_many) {
    ASSERT_GE(times.size(), 2u) << seq;
    lo = std::min(lo, times[1]);
    hi = std::max(hi, times[1]);
  }
  EXPECT_GE(lo, 0.19);
  EXPECT_GT(hi - lo, 0.05) << "the first re-sends of submaps sent together were not scattered";
}

}  // namespace
}  // namespace dnmap::transport
