// Ingest against hostile robots (docs/security.md, "Hostile input"): sequence numbers, frame ids and
// stamps from the wire are range-checked before anything is stored.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "dnmap/server/ingest.hpp"

namespace dnmap::server {
namespace {

struct Fixture {
  Fixture()
      : dir(std::filesystem::temp_directory_path() / ("dnmap_hostile_ingest_" + std::to_string(::getpid()))),
        store((std::filesystem::remove_all(dir), dir / "map.db")) {}
  ~Fixture() { std::filesystem::remove_all(dir); }
  std::filesystem::path dir;
  Store store;
};

Submap good(uint64_t seq) {
  Submap s;
  s.robot_id = "r1";
  s.sequence = seq;
  s.stamp = 12.5;
  s.frame_id = "lidar";
  s.points = {{1, 0, 0}, {2, 0, 0}};
  return s;
}

TEST(HostileIngest, SequenceFrameIdAndStampAreRangeChecked) {
  Fixture f;
  Ingest ingest(f.store, RegionGrid(50.0, 5.0), SubmapLimits{});
  auto reason = [&](const Submap& s) {
    const auto ack = ingest.handle(s);
    EXPECT_TRUE(ack.has_value());
    EXPECT_EQ(ack->status, msg::AckStatus::rejected) << "seq " << s.sequence;
    return ack->reason;
  };
  Submap s = good(uint64_t{1} << 63);  // would be stored as a negative SQLite integer
  EXPECT_NE(reason(s).find("sequence number"), std::string::npos);
  s = good(1);
  s.frame_id = "lidar\n[dnmap-server] forged log line";
  EXPECT_NE(reason(s).find("frame id contains a control character"), std::string::npos);
  s.frame_id = std::string(65, 'f');
  EXPECT_NE(reason(s).find("frame id is 65 bytes"), std::string::npos);
  s = good(2);
  s.stamp = -5.0;
  EXPECT_NE(reason(s).find("stamp"), std::string::npos);
  s.stamp = 3e9;  // beyond the wire Time's int32 seconds
  EXPECT_NE(reason(s).find("stamp"), std::string::npos);
  EXPECT_EQ(f.store.submap_count(), 0u);
  // The limits themselves still pass.
  s = good((uint64_t{1} << 63) - 1);
  s.frame_id = std::string(64, 'f');
  EXPECT_EQ(ingest.handle(s)->status, msg::AckStatus::accepted);
  EXPECT_TRUE(f.store.has_submap("r1", (uint64_t{1} << 63) - 1));
  EXPECT_EQ(f.store.get_submap("r1", (uint64_t{1} << 63) - 1)->frame_id, s.frame_id);
}

}  // namespace
}  // namespace dnmap::server
