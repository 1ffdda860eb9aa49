// The transport over loopback, for every vendor pair: large submaps and tiles arrive complete and
// unchanged, late joiners get the latest sample of every key, a reader in another process gets
// byte-identical payloads.
#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/wait.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <thread>

#include "dnmap/tile_codec.hpp"
#include "wire_test_util.hpp"

extern char** environ;

namespace dnmap::transport {
namespace {

using namespace std::chrono_literals;
using wiretest::make_submap;
using wiretest::make_tile;
using wiretest::test_domain;

using wiretest::all_pairs;
using wiretest::Pair;
using wiretest::pair_name;
using wiretest::reader_side;
using wiretest::writer_side;

// Each test gets its own topic names: transient-local data must never leak between tests.
std::string unique_topic(const std::string& base) {
  static int counter = 0;
  return base + "_" + std::to_string(getpid()) + "_" + std::to_string(counter++);
}

class TransportPair : public testing::TestWithParam<Pair> {};

TEST_P(TransportPair, SubmapsOfOneAndAHalfMegabytesAllArrive) {
  constexpr int kRuns = 2, kCount = 5;
  for (int run = 0; run < kRuns; ++run) {
    auto& wp = writer_side(GetParam().writer);
    auto& rp = reader_side(GetParam().reader);
    const std::string topic = unique_topic(kSubmapTopic);
    auto reader = rp.create_reader<Submap>(topic, submap_qos());
    auto writer = wp.create_writer<Submap>(topic, submap_qos());
    ASSERT_TRUE(writer.wait_matched(1, 10s)) << "run " << run;
    ASSERT_TRUE(reader.wait_matched(1, 10s)) << "run " << run;
    std::vector<Submap> sent;
    for (int i = 0; i < kCount; ++i) {
      sent.push_back(make_submap("robot_a", static_cast<uint64_t>(i), 1'500'000));
      writer.write(sent.back());
    }
    std::map<uint64_t, Submap> got;
    const auto deadline = std::chrono::steady_clock::now() + 20s;
    while (got.size() < sent.size() && std::chrono::steady_clock::now() < deadline) {
      if (auto s = reader.take(200ms)) got[s->sequence] = std::move(*s);
    }
    ASSERT_EQ(got.size(), sent.size()) << "run " << run << ": submaps lost";
    for (const auto& s : sent)
      EXPECT_TRUE(wiretest::same(got.at(s.sequence), s)) << "run " << run << " seq " << s.sequence;
    EXPECT_TRUE(writer.wait_for_acknowledgments(10s));
  }
}

TEST_P(TransportPair, TilesOfFourMegabytesAllArrive) {
  constexpr int kRuns = 2, kCount = 5;
  for (int run = 0; run < kRuns; ++run) {
    auto& wp = writer_side(GetParam().writer);
    auto& rp = reader_side(GetParam().reader);
    const std::string topic = unique_topic(kTileTopic);
    auto reader = rp.create_reader<msg::TileUpdate>(topic, map_qos());
    auto writer = wp.create_writer<msg::TileUpdate>(topic, map_qos());
    ASSERT_TRUE(writer.wait_matched(1, 10s));
    ASSERT_TRUE(reader.wait_matched(1, 10s));
    std::vector<msg::TileUpdate> sent;
    for (int i = 0; i < kCount; ++i) {
      sent.push_back(make_tile(i, -i, 1, 4 << 20));
      writer.write(sent.back());
    }
    std::map<int32_t, msg::TileUpdate> got;
    const auto deadline = std::chrono::steady_clock::now() + 30s;
    while (got.size() < sent.size() && std::chrono::steady_clock::now() < deadline) {
      if (auto t = reader.take(200ms)) got[t->region_x] = std::move(*t);
    }
    ASSERT_EQ(got.size(), sent.size()) << "run " << run << ": tiles lost";
    for (const auto& t : sent) EXPECT_TRUE(wiretest::same(got.at(t.region_x), t)) << "region " << t.region_x;
  }
}

TEST_P(TransportPair, LateJoinerGetsLatestTileOfEveryRegion) {
  auto& wp = writer_side(GetParam().writer);
  const std::string topic = unique_topic(kTileTopic);
  auto writer = wp.create_writer<msg::TileUpdate>(topic, map_qos());
  constexpr int kRegions = 4, kVersions = 3;
  for (uint64_t v = 1; v <= kVersions; ++v) {
    for (int r = 0; r < kRegions; ++r) writer.write(make_tile(r, 2 * r, v, 64 * 1024 + r));
  }
  // A removal is state too: the late joiner must learn that region 9 is gone.
  msg::TileUpdate removed = make_tile(9, 9, 4, 0);
  removed.op = msg::TileOp::remove;
  writer.write(removed);

  auto& rp = reader_side(GetParam().reader);
  auto reader = rp.create_reader<msg::TileUpdate>(topic, map_qos());
  std::map<int32_t, msg::TileUpdate> got;
  std::vector<uint64_t> versions;
  const auto deadline = std::chrono::steady_clock::now() + 15s;
  while (got.size() < kRegions + 1 && std::chrono::steady_clock::now() < deadline) {
    if (auto t = reader.take(200ms)) {
      versions.push_back(t->tile_version);
      got[t->region_x] = std::move(*t);
    }
  }
  ASSERT_EQ(got.size(), static_cast<size_t>(kRegions + 1));
  for (int r = 0; r < kRegions; ++r)
    EXPECT_TRUE(wiretest::same(got.at(r), make_tile(r, 2 * r, kVersions, 64 * 1024 + r)));
  EXPECT_TRUE(wiretest::same(got.at(9), removed));
  // Keep-last 1 per key: no superseded version is replayed to the late joiner.
  std::this_thread::sleep_for(300ms);
  while (auto t = reader.take()) versions.push_back(t->tile_version);
  for (const uint64_t v : versions) EXPECT_GE(v, static_cast<uint64_t>(kVersions));
  EXPECT_EQ(versions.size(), static_cast<size_t>(kRegions + 1));
}

TEST_P(TransportPair, LateJoinerGetsLatestModelAndStatus) {
  auto& wp = writer_side(GetParam().writer);
  const std::string model_topic = unique_topic(kModelTopic);
  const std::string status_topic = unique_topic(kStatusTopic);
  auto model_writer = wp.create_writer<msg::GlobalModel>(model_topic, map_qos());
  auto status_writer = wp.create_writer<msg::ServerStatus>(status_topic, status_qos());
  for (uint64_t v = 1; v <= 3; ++v) {
    model_writer.write({"decoder", v, wiretest::pattern_bytes(300'000, v)});
  }
  msg::ServerStatus status;
  status.server_id = "server_0";
  status.stamp = {1700000123, 5};
  status.robots = {{"robot_a", 10, 1, 2, 123456, 12}, {"robot_b", 3, 0, 0, 999, 2}};
  status.robots[0].last_position = Vec3d(12.5, -3.25, 1.75);
  status.robots[0].last_orientation = Eigen::Quaterniond(0.5, 0.5, -0.5, 0.5);
  status.queue_depth = 4;
  status.training_rate = 37.5;
  status.model_version = 3;
  status.work = {{-2, 7, 4.25, 0}, {3, -1, 0.0, 1500}};
  status.quarantined = {{5, -6, "", 0, 3, "tile body too large"}, {1, 2, "robot_c", 77, 4, "octree range"}};
  status.shards = "a,b,server_0";
  status.region_size = 40.0;
  status.region_margin = 2.5;
  status.caught_up = false;
  status.handoffs = "a:12,b:3";
  status_writer.write(status);

  auto& rp = reader_side(GetParam().reader);
  auto model_reader = rp.create_reader<msg::GlobalModel>(model_topic, map_qos());
  auto status_reader = rp.create_reader<msg::ServerStatus>(status_topic, status_qos());
  const auto model = model_reader.take(10s);
  ASSERT_TRUE(model.has_value());
  EXPECT_EQ(model->model_id, "decoder");
  EXPECT_EQ(model->version, 3u);
  EXPECT_EQ(model->payload, wiretest::pattern_bytes(300'000, 3));
  const auto got = status_reader.take(10s);
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->server_id, status.server_id);
  EXPECT_EQ(got->stamp.sec, status.stamp.sec);
  EXPECT_EQ(got->stamp.nanosec, status.stamp.nanosec);
  ASSERT_EQ(got->robots.size(), 2u);
  EXPECT_EQ(got->robots[0].robot_id, "robot_a");
  EXPECT_EQ(got->robots[0].submaps_accepted, 10u);
  EXPECT_EQ(got->robots[0].submaps_duplicate, 1u);
  EXPECT_EQ(got->robots[0].submaps_rejected, 2u);
  EXPECT_EQ(got->robots[0].points_accepted, 123456u);
  EXPECT_EQ(got->robots[0].last_seq, 12u);
  EXPECT_EQ(got->robots[0].last_position, Vec3d(12.5, -3.25, 1.75));
  EXPECT_EQ(got->robots[0].last_orientation.coeffs(), Eigen::Quaterniond(0.5, 0.5, -0.5, 0.5).coeffs());
  EXPECT_EQ(got->robots[1].last_position, Vec3d::Zero());
  EXPECT_EQ(got->robots[1].robot_id, "robot_b");
  EXPECT_EQ(got->queue_depth, 4u);
  EXPECT_EQ(got->training_rate, 37.5);
  EXPECT_EQ(got->model_version, 3u);
  ASSERT_EQ(got->work.size(), 2u);
  EXPECT_EQ(got->work[0].region_x, -2);
  EXPECT_EQ(got->work[0].region_y, 7);
  EXPECT_EQ(got->work[0].oldest_unpublished_age_s, 4.25);
  EXPECT_EQ(got->work[1].region_x, 3);
  EXPECT_EQ(got->work[1].refine_iterations_left, 1500u);
  ASSERT_EQ(got->quarantined.size(), 2u);
  EXPECT_EQ(got->quarantined[0].region_x, 5);
  EXPECT_EQ(got->quarantined[0].region_y, -6);
  EXPECT_EQ(got->quarantined[0].robot_id, "");
  EXPECT_EQ(got->quarantined[0].failures, 3u);
  EXPECT_EQ(got->quarantined[0].reason, "tile body too large");
  EXPECT_EQ(got->quarantined[1].robot_id, "robot_c");
  EXPECT_EQ(got->quarantined[1].seq, 77u);
  EXPECT_EQ(got->quarantined[1].reason, "octree range");
  EXPECT_EQ(got->shards, "a,b,server_0");
  EXPECT_EQ(got->region_size, 40.0);
  EXPECT_EQ(got->region_margin, 2.5);
  EXPECT_FALSE(got->caught_up);
  EXPECT_EQ(got->handoffs, "a:12,b:3");
}

TEST_P(TransportPair, AcksCarryStatusAndReason) {
  auto& wp = writer_side(GetParam().writer);
  auto& rp = reader_side(GetParam().reader);
  const std::string topic = unique_topic(kSubmapAckTopic);
  auto reader = rp.create_reader<msg::SubmapAck>(topic, ack_qos());
  auto writer = wp.create_writer<msg::SubmapAck>(topic, ack_qos());
  ASSERT_TRUE(writer.wait_matched(1, 10s));
  const std::vector<msg::SubmapAck> acks = {
      {"robot_a", 0, msg::AckStatus::accepted, "", "shard-1", "shard-0,shard-1"},
      {"robot_a", 0, msg::AckStatus::duplicate, "seq 0 already integrated", "server", ""},
      {"robot_b", 7, msg::AckStatus::rejected, "point 3 is not finite", "", ""}};
  for (const auto& a : acks) writer.write(a);
  // DDS orders samples within a key (robot), not across keys.
  std::vector<msg::SubmapAck> robot_a, robot_b;
  for (size_t i = 0; i < acks.size(); ++i) {
    auto got = reader.take(10s);
    ASSERT_TRUE(got.has_value());
    (got->robot_id == "robot_a" ? robot_a : robot_b).push_back(std::move(*got));
  }
  ASSERT_EQ(robot_a.size(), 2u);
  ASSERT_EQ(robot_b.size(), 1u);
  const std::vector<const msg::SubmapAck*> got = {&robot_a[0], &robot_a[1], &robot_b[0]};
  for (size_t i = 0; i < acks.size(); ++i) {
    EXPECT_EQ(got[i]->robot_id, acks[i].robot_id);
    EXPECT_EQ(got[i]->seq, acks[i].seq);
    EXPECT_EQ(got[i]->status, acks[i].status);
    EXPECT_EQ(got[i]->reason, acks[i].reason);
    EXPECT_EQ(got[i]->server_id, acks[i].server_id);
    EXPECT_EQ(got[i]->owners, acks[i].owners);
  }
}

TEST_P(TransportPair, MatchStatusReportsMatchAndUnmatch) {
  auto& wp = writer_side(GetParam().writer);
  const std::string topic = unique_topic(kStatusTopic);
  auto writer = wp.create_writer<msg::ServerStatus>(topic, status_qos());
  EXPECT_EQ(writer.match_status().current_count, 0);
  {
    auto reader = reader_side(GetParam().reader).create_reader<msg::ServerStatus>(topic, status_qos());
    ASSERT_TRUE(writer.wait_matched(1, 10s));
    const MatchStatus s = writer.match_status();
    EXPECT_EQ(s.current_count, 1);
    EXPECT_EQ(s.current_count_change, 1);
    EXPECT_GE(s.total_count, 1);
  }
  if (GetParam().writer == Vendor::fastdds && GetParam().reader == Vendor::cyclonedds) {
    // Measured with Fast DDS 2.9.1 / Cyclone 0.10.2: the Fast writer ignores the Cyclone reader's
    // removal and unmatches only when the Cyclone participant's lease (10 s) expires.
    GTEST_SKIP() << "Fast DDS does not see a Cyclone reader leave (docs/protocol.md, Known limits)";
  }
  MatchStatus after;
  ASSERT_TRUE(wait_until(
      [&] {
        after = writer.match_status();
        return after.current_count == 0;
      },
      10s));
  EXPECT_EQ(after.current_count_change, -1);
}

INSTANTIATE_TEST_SUITE_P(Pairs, TransportPair, testing::ValuesIn(all_pairs()), pair_name);

// ---- a reader in another process ----------------------------------------------------------

class TransportProcessPair : public testing::TestWithParam<Pair> {};

TEST_P(TransportProcessPair, TilesDecodeInAnotherProcessByteIdentical) {
  auto& wp = writer_side(GetParam().writer);
  const std::string topic = unique_topic(kTileTopic);
  auto writer = wp.create_writer<msg::TileUpdate>(topic, map_qos());
  // Payloads are tile envelopes around 4 MB bodies; the peer decodes them with its own vendor.
  std::vector<msg::TileUpdate> sent;
  std::vector<std::vector<uint8_t>> bodies;
  for (int i = 0; i < 3; ++i) {
    msg::TileUpdate t = make_tile(i + 1, 40 - i, 2, (4 << 20) - 7 * i);
    bodies.push_back(t.payload);
    t.payload = encode_tile({t.region_x, t.region_y, t.tile_version, t.model_version, 0}, bodies.back());
    sent.push_back(std::move(t));
    writer.write(sent.back());
  }
  const auto dir = std::filesystem::temp_directory_path() /
                   ("dnmap_wire_peer_" + std::to_string(getpid()) + "_" + vendor_name(GetParam().reader));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);

  const std::string domain = std::to_string(test_domain());
  const std::vector<std::string> args = {
      DNMAP_WIRE_PEER, "--vendor",      vendor_name(GetParam().reader), "--domain",
      domain,          "--profile-dir", DNMAP_DDS_PROFILE_DIR,          "--topic",
      topic,           "--count",       std::to_string(sent.size()),    "--out",
      dir.string()};
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = 0;
  ASSERT_EQ(posix_spawn(&pid, DNMAP_WIRE_PEER, nullptr, nullptr, argv.data(), environ), 0);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  ASSERT_EQ(WEXITSTATUS(status), 0) << "peer reader did not receive every tile";

  for (size_t i = 0; i < sent.size(); ++i) {
    const auto& t = sent[i];
    const auto file =
        dir / (std::to_string(t.region_x) + "_" + std::to_string(t.region_y) + "_v" +
               std::to_string(t.tile_version) + "_m" + std::to_string(t.model_version) + ".bin");
    std::ifstream f(file, std::ios::binary);
    ASSERT_TRUE(f) << file;
    const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    EXPECT_EQ(bytes.size(), bodies[i].size()) << file;
    EXPECT_TRUE(bytes == bodies[i]) << file << " differs";
  }
  std::filesystem::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Pairs, TransportProcessPair, testing::ValuesIn(all_pairs()), pair_name);

// ---- configuration errors ------------------------------------------------------------------

TEST(TransportConfig, RejectsUnknownVendorAndMissingProfile) {
  EXPECT_THROW(parse_vendor("opendds"), Error);
  for (const Vendor v : available_vendors()) {
    ParticipantConfig c = loopback_config(v, test_domain(), DNMAP_DDS_PROFILE_DIR);
    c.profile_file += ".missing";
    EXPECT_THROW(Participant::create(c), Error) << vendor_name(v);
  }
}

TEST(TransportConfig, ResolvesResourceLimitsConsistently) {
  TopicQos q = map_qos();
  const ResolvedLimits l = resolve_limits(q, "t");
  EXPECT_GE(static_cast<int64_t>(l.max_samples),
            static_cast<int64_t>(l.max_instances) * l.max_samples_per_instance);
  q.max_samples = 10;
  EXPECT_THROW(resolve_limits(q, "t"), Error);
  q.depth = 0;
  q.max_samples = 0;
  EXPECT_THROW(resolve_limits(q, "t"), Error);
}

}  // namespace
}  // namespace dnmap::transport
