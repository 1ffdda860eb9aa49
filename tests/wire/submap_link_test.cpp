// The submap protocol between a robot (SubmapSender) and a server (SubmapReceiver) for every
// vendor pair: each submap is integrated exactly once, invalid ones are rejected with a reason,
// and lost deliveries are recovered by re-sending.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <map>
#include <set>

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
    return std::string(test) + "_" + vendor_name(GetParam().writer) + "_" + vendor_name(GetParam().reader);
  }
};

TEST_P(SubmapLink, EverySubmapIntegratedOnceAndInvalidOnesRejected) {
  SubmapReceiver receiver(server());
  SubmapSender sender(robot(), robot_id("once"), {300ms, 64});
  // Both directions matched before the first submap: otherwise it would just be re-sent.
  const std::string id = sender.robot_id();
  constexpr int kCount = 6, kBad = 4;
  for (int i = 0; i < kCount; ++i) {
    msg::Submap s = make_submap(id, 0, 200'000);
    if (i == kBad) s.points[5] = std::numeric_limits<float>::quiet_NaN();
    EXPECT_EQ(sender.submit(std::move(s)), static_cast<uint64_t>(i));
  }
  std::map<uint64_t, int> integrated;
  std::vector<msg::SubmapAck> acks;
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while ((sender.pending() > 0 || integrated.size() < kCount - 1) &&
         std::chrono::steady_clock::now() < deadline) {
    receiver.wait_for_data(20ms);
    for (const auto& s : receiver.poll()) {
      EXPECT_EQ(s.robot_id, id);
      ++integrated[s.seq];
    }
    for (auto& a : sender.poll()) acks.push_back(std::move(a));
  }
  EXPECT_EQ(sender.pending(), 0u);
  ASSERT_EQ(integrated.size(), static_cast<size_t>(kCount - 1));
  for (const auto& [seq, times] : integrated) {
    EXPECT_NE(seq, static_cast<uint64_t>(kBad));
    EXPECT_EQ(times, 1) << "seq " << seq;
  }
  bool saw_reject = false;
  for (const auto& a : acks) {
    if (a.seq == kBad && a.status == msg::AckStatus::rejected) {
      saw_reject = true;
      EXPECT_NE(a.reason.find("not finite"), std::string::npos) << a.reason;
    }
  }
  EXPECT_TRUE(saw_reject);
  const auto& counts = receiver.counts().at(id);
  EXPECT_EQ(counts.submaps_accepted, static_cast<uint64_t>(kCount - 1));
  EXPECT_EQ(counts.submaps_rejected, 1u);
  EXPECT_EQ(counts.last_seq, static_cast<uint64_t>(kCount - 1));
}

TEST_P(SubmapLink, LostDeliveriesAreResent) {
  // A server that silently drops the first copy of every submap, as a lost sample would.
  auto submaps = server().create_reader<msg::Submap>(kSubmapTopic, submap_qos());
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
      if (++copies[s->seq] >= 2) acks.write({id, s->seq, msg::AckStatus::accepted, ""});
    }
    sender.poll();
  }
  EXPECT_EQ(sender.pending(), 0u);
  EXPECT_GE(sender.resends(), kCount);
  ASSERT_EQ(copies.size(), kCount);
  for (const auto& [seq, n] : copies) EXPECT_GE(n, 2) << "seq " << seq;
}

INSTANTIATE_TEST_SUITE_P(Pairs, SubmapLink, testing::ValuesIn(all_pairs()), pair_name);

}  // namespace
}  // namespace dnmap::transport
