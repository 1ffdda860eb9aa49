// 20 % packet loss on every participant, made by each vendor's own test mechanism (Fast DDS: its test UDPv4
// transport, through DNMAP_TEST_FASTDDS_DROP_PERCENT; Cyclone DDS: Internal/Test/XmitLossiness in
// tests/dds/cyclonedds-loss.xml): a dnmap-server process, three robots and a tile follower all lose a fifth
// of what they send, and still every submap is acknowledged and stored, and the follower ends on the
// server's final tiles bit for bit (the oracle: the tiles in the server's store, decoded independently).
// The loss is shown to happen: the injectors' own counts (Fast DDS) and the "(dropped)" lines of Cyclone's
// trace of the test's participant.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <regex>
#include <sstream>

#include "dnmap/client/submap_publisher.hpp"
#include "dnmap/client/tile_follower.hpp"
#include "dnmap/server/store.hpp"
#include "dnmap/transport/fault_injection.hpp"
#include "process_util.hpp"
#include "tile_compare.hpp"

namespace dnmap {
namespace {

using namespace itest;
using Clock = std::chrono::steady_clock;

const std::string kProfiles = DNMAP_DDS_PROFILE_DIR;
const std::string kLossXml = std::string(DNMAP_SOURCE_DIR) + "/tests/dds/cyclonedds-loss.xml";

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

std::string read_text(const fs::path& file) {
  std::ifstream in(file);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Cyclone's trace lists every packet it sends as " udp/ADDRESS:PORT@N" after "nn_xpack_send", followed
// by "(dropped)" when XmitLossiness dropped it: {sent, dropped}.
std::pair<size_t, size_t> cyclone_sends(const std::string& trace) {
  size_t sent = 0, dropped = 0;
  for (size_t line = trace.find("nn_xpack_send"); line != std::string::npos;
       line = trace.find("nn_xpack_send", line + 1)) {
    const size_t end = std::min(trace.find('\n', line), trace.size());
    for (size_t at = trace.find(" udp/", line); at < end; at = trace.find(" udp/", at + 1)) {
      const size_t token_end = std::min(trace.find_first_of(" ]\n", at + 1), end);
      ++sent;
      if (trace.compare(token_end - 9, 9, "(dropped)") == 0) ++dropped;
    }
  }
  return {sent, dropped};
}

class LossyLink : public testing::TestWithParam<std::string> {};

TEST_P(LossyLink, TwentyPercentLossStillDeliversEverySubmapAndTheServersTiles) {
  const std::string vendor = GetParam();
  const auto dir = fresh_dir("lossy_" + vendor);
  const int domain = domain_for(vendor == "fastdds" ? 41 : 42);
  transport::ParticipantConfig config =
      transport::loopback_config(transport::parse_vendor(vendor), domain, kProfiles);
  const fs::path trace = dir / "cyclone-trace.log";
  if (vendor == "fastdds") {
    ASSERT_EQ(::setenv(transport::kFastddsDropPercentVariable, "20", 1), 0);  // the server inherits it
  } else {
    const std::string lossy = "file://" + kProfiles + "/cyclonedds-loopback.xml,file://" + kLossXml;
    ASSERT_EQ(::setenv("CYCLONEDDS_URI", lossy.c_str(), 1), 0);  // the server's configuration
    // The test's own participant also traces, so its drops can be counted ("(dropped)" per packet).
    config.cyclone_config = lossy + ",<Tracing><Category>trace</Category><OutputFile>" + trace.string() +
                            "</OutputFile></Tracing>";
  }
  const auto start = Clock::now();
  std::vector<Submap> all;
  for (int r = 0; r < 3; ++r)
    for (auto& s : robot_submaps(r)) all.push_back(std::move(s));
  ServerProcess server(dir / "map.db", vendor, domain);
  auto p = transport::Participant::create(config);
  auto follower = std::make_unique<client::TileFollower>(*p, RegionGrid(40.0, 0.0));
  std::map<std::string, std::unique_ptr<client::SubmapPublisher>> robots;
  client::PublisherOptions po;
  po.resend_after = 1000ms;
  for (const auto& s : all) {
    auto& robot = robots[s.robot_id];
    if (!robot) robot = std::make_unique<client::SubmapPublisher>(*p, s.robot_id, po);
    robot->publish(s);
  }
  uint64_t accepted = 0, resent = 0;
  for (auto& [id, robot] : robots) {
    ASSERT_TRUE(robot->wait_all_answered(120s)) << id << "; server log: " << (dir / "server.log");
    accepted += robot->stats().accepted;
    resent += robot->stats().resent;
    EXPECT_EQ(robot->stats().rejected, 0u);
  }
  EXPECT_EQ(accepted, all.size());
  const double acked_after = seconds_since(start);

  server::Store store(dir / "map.db");
  for (const auto& s : all)
    EXPECT_TRUE(store.has_submap(s.robot_id, s.sequence)) << s.robot_id << " " << s.sequence;
  for (int i = 0; i < 1800 && !(store.dirty_regions().empty() && !store.tiles().empty()); ++i)
    std::this_thread::sleep_for(100ms);
  ASSERT_TRUE(store.dirty_regions().empty()) << "server log: " << (dir / "server.log");
  std::string why;
  size_t tiles = 0;
  for (int i = 0; i < 1200 && (tiles = itest::identical_tiles(*follower, store, why)) == 0; ++i)
    std::this_thread::sleep_for(100ms);
  ASSERT_GT(tiles, 0u) << "the follower did not end on the server's tiles: " << why;
  EXPECT_EQ(follower->stats().tiles_rejected, 0u) << follower->stats().last_error;
  const double converged_after = seconds_since(start);
  server.stop(SIGTERM);
  robots.clear();
  follower.reset();
  p.reset();  // Cyclone's trace complete

  // The loss happened, at the rate asked for: within 4.5 binomial standard deviations of 20 %.
  const auto near_rate = [](double dropped, double messages) {
    return std::fabs(dropped / messages - 0.2) < 4.5 * std::sqrt(0.2 * 0.8 / messages);
  };
  if (vendor == "fastdds") {
    const auto own = transport::fastdds_injected_loss();
    EXPECT_GT(own.dropped, 20u);
    EXPECT_TRUE(near_rate(static_cast<double>(own.dropped), static_cast<double>(own.messages)))
        << own.dropped << " of " << own.messages;
    const std::string log = read_text(dir / "server.log");
    std::smatch m;
    ASSERT_TRUE(std::regex_search(log, m, std::regex(R"(fault injection dropped (\d+) of (\d+) outgoing)")))
        << "the server did not report its injected loss";
    EXPECT_GT(std::stoull(m[1]), 20u);
    EXPECT_TRUE(near_rate(std::stod(m[1]), std::stod(m[2]))) << m[1] << " of " << m[2];
    std::printf("lossy_link fastdds: test process dropped %llu of %llu RTPS messages, server %s of %s\n",
                static_cast<unsigned long long>(own.dropped), static_cast<unsigned long long>(own.messages),
                m[1].str().c_str(), m[2].str().c_str());
    ::unsetenv(transport::kFastddsDropPercentVariable);
  } else {
    const auto [sent, dropped] = cyclone_sends(read_text(trace));
    EXPECT_GT(dropped, 100u) << "Cyclone's trace " << trace << " shows too few dropped packets";
    EXPECT_TRUE(near_rate(static_cast<double>(dropped), static_cast<double>(std::max<size_t>(sent, 1))))
        << dropped << " of " << sent;
    std::printf("lossy_link cyclonedds: the test's participant dropped %zu of %zu packets (its trace)\n",
                dropped, sent);
  }
  std::printf(
      "lossy_link %s at 20 %% loss: %zu submaps acknowledged after %.1f s (%llu re-sent), %zu tiles "
      "bit-identical to the server's after %.1f s\n",
      vendor.c_str(), all.size(), acked_after, static_cast<unsigned long long>(resent), tiles,
      converged_after);
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Vendors, LossyLink, testing::Values("fastdds", "cyclonedds"),
                         [](const auto& param_info) { return param_info.param; });

}  // namespace
}  // namespace dnmap
