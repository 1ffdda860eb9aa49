// Snapshots and deltas over DDS, for every vendor pair: a follower that misses deltas (never written:
// lost deliveries) notices the gap, recovers from the next snapshot and ends bit for bit on the final
// version; a late joiner gets the latest snapshot plus the delta history and ends on the same bits.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <thread>

#include "../core/growing_map.hpp"
#include "../test_domain.hpp"
#include "dnmap/client/tile_follower.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap {
namespace {

using namespace std::chrono_literals;

struct VendorPair {
  transport::Vendor writer, reader;
};

std::vector<VendorPair> pairs() {
  std::vector<VendorPair> out;
  for (const auto w : transport::available_vendors())
    for (const auto r : transport::available_vendors()) out.push_back({w, r});
  return out;
}

std::unique_ptr<transport::Participant> participant(transport::Vendor vendor, int domain) {
  return transport::Participant::create(transport::loopback_config(vendor, domain, DNMAP_DDS_PROFILE_DIR));
}

const testing_support::Stream& stream() {
  static const auto s = testing_support::delta_stream(11, 4);
  return s;
}

uint64_t held_version(const client::TileFollower& f) {
  const auto snap = f.tiles().snapshot();
  const auto it = snap->find(RegionKey{2, -1});
  return it == snap->end() ? 0 : it->second.tile_version;
}

std::vector<uint8_t> held_bytes(const client::TileFollower& f) {
  const auto snap = f.tiles().snapshot();
  const auto map = std::dynamic_pointer_cast<const BakedMap>(snap->at(RegionKey{2, -1}).field);
  return map ? encode_map(*map) : std::vector<uint8_t>{};
}

class TileStreamPair : public testing::TestWithParam<VendorPair> {};

TEST_P(TileStreamPair, LostDeltasRecoverFromSnapshotsAndLateJoinerCatchesUp) {
  const testing_support::Stream& s = stream();
  const int domain = dds_test::reserve_domain();
  auto w = participant(GetParam().writer, domain);
  auto models = w->create_writer<msg::GlobalModel>(transport::kModelTopic, transport::map_qos());
  auto tiles = w->create_writer<msg::TileUpdate>(transport::kTileTopic, transport::map_qos());
  auto deltas = w->create_writer<msg::TileUpdate>(transport::kTileDeltaTopic, transport::delta_qos());
  auto r = participant(GetParam().reader, domain);
  client::TileFollower follower(*r, RegionGrid(40.0, 0.0));
  ASSERT_TRUE(models.wait_matched(1, 20s));
  ASSERT_TRUE(tiles.wait_matched(1, 20s));
  ASSERT_TRUE(deltas.wait_matched(1, 20s));
  models.write(msg::GlobalModel{"decoder", 1, s.shared.encode()});
  ASSERT_TRUE(follower.wait_until([](const client::FollowStats& st) { return st.models_received == 1; }, 20s));
  uint64_t written = 0;
  for (size_t i = 0; i < s.published.size(); ++i) {
    const uint64_t v = i + 1;
    if (v == 3 || v == 6 || v == 7) continue;  // lost deliveries
    (s.is_delta[i] ? deltas : tiles).write(s.published[i]);
    // Paced as a server's updates are: the follower sees the versions one by one, in order (the two
    // topics are not ordered with each other, and a snapshot arriving first would hide the gaps).
    ++written;
    ASSERT_TRUE(follower.wait_until(
        [&](const client::FollowStats& st) { return st.snapshots_received + st.deltas_received == written; }, 20s))
        << "version " << v << " did not arrive";
  }
  ASSERT_TRUE(follower.wait_until([&](const client::FollowStats&) { return held_version(follower) == 11; }, 30s))
      << "held v" << held_version(follower) << ", last error: " << follower.stats().last_error;
  const auto st = follower.stats();
  EXPECT_EQ(st.tiles_rejected, 0u) << st.last_error;
  EXPECT_GE(st.delta_gaps, 1u);
  EXPECT_GE(st.deltas_applied, 3u);
  EXPECT_EQ(held_bytes(follower), encode_map(s.maps.back()));

  // A late joiner (a new participant): the latest snapshot (v9) and the delta history (v10, v11).
  auto late_participant = participant(GetParam().reader, domain);
  client::TileFollower late(*late_participant, RegionGrid(40.0, 0.0));
  ASSERT_TRUE(late.wait_until([&](const client::FollowStats&) { return held_version(late) == 11; }, 30s))
      << "late joiner held v" << held_version(late) << ", last error: " << late.stats().last_error;
  EXPECT_EQ(late.stats().tiles_rejected, 0u) << late.stats().last_error;
  EXPECT_EQ(held_bytes(late), held_bytes(follower));
}

INSTANTIATE_TEST_SUITE_P(Pairs, TileStreamPair, testing::ValuesIn(pairs()),
                         [](const testing::TestParamInfo<VendorPair>& pair) {
                           return std::string(transport::vendor_name(pair.param.writer)) + "_to_" +
                                  transport::vendor_name(pair.param.reader);
                         });

}  // namespace
}  // namespace dnmap
