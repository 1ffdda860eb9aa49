// Which shard serves which region (dnmap/server/shard_peers.hpp), against the shard map's ranking and a
// clock of the test's own: liveliness, the standby taking over, the returning owner waiting until no holder
// has submaps pending for it, and the hand-off lists of the status.
#include "dnmap/server/shard_peers.hpp"

#include <gtest/gtest.h>

namespace dnmap::server {
namespace {

struct Fixture {
  double now = 100.0;
  ShardMap map{{"a", "b", "c"}};
  ShardPeers::Clock clock() {
    return [this] { return now; };
  }
  // A region whose ranking starts with `first`, then `second`.
  RegionKey region_ranked(const std::string& first, const std::string& second) const {
    for (int x = 0; x < 1000; ++x) {
      const auto r = map.ranked({x, 0});
      if (r[0] == first && r[1] == second) return {x, 0};
    }
    throw std::runtime_error("no such region");
  }
};

TEST(ShardPeers, OneHolderPerRegionIsTheStaticOwner) {
  Fixture f;
  ShardPeers a("a", f.map, 1, 3.0, f.clock());
  for (int x = 0; x < 50; ++x) {
    const RegionKey r{x, 1};
    EXPECT_EQ(a.server_of(r), f.map.owner(r)) << "no status heard, no time passed: the owner serves";
    EXPECT_EQ(a.holds(r), f.map.owner(r) == "a");
    EXPECT_EQ(a.must_hold(r), std::vector<std::string>{f.map.owner(r)});
    EXPECT_TRUE(a.down(r).empty());
  }
  EXPECT_TRUE(a.caught_up());
  EXPECT_FALSE(a.replicated());
}

TEST(ShardPeers, TheStandbyServesWhileTheOwnerIsDownAndTheOwnerWaitsForItsHandOffs) {
  Fixture f;
  const RegionKey r = f.region_ranked("a", "b");
  ShardPeers b("b", f.map, 2, 3.0, f.clock());
  ShardPeers a("a", f.map, 2, 3.0, f.clock());
  EXPECT_EQ(b.holders(r), (std::vector<std::string>{"a", "b"}));
  EXPECT_TRUE(b.holds(r));
  EXPECT_EQ(b.server_of(r), "") << "b is not caught up before it has listened for liveliness_s";
  EXPECT_TRUE(b.up("a")) << "not heard yet, but b has not listened long enough to count it down";
  EXPECT_EQ(b.must_hold(r), (std::vector<std::string>{"a", "b"}));
  EXPECT_TRUE(b.down(r).empty());
  f.now += 3.5;
  // Nothing heard of a: b serves, and a submap of r must reach b only, a getting it handed off.
  EXPECT_TRUE(b.caught_up());
  EXPECT_FALSE(b.up("a"));
  EXPECT_EQ(b.server_of(r), "b");
  EXPECT_EQ(b.must_hold(r), std::vector<std::string>{"b"});
  EXPECT_EQ(b.down(r), std::vector<std::string>{"a"});
  // a comes up, not caught up yet: b keeps serving, and submaps must reach both again.
  b.heard("a", false, "");
  EXPECT_EQ(b.server_of(r), "b");
  EXPECT_EQ(b.must_hold(r), (std::vector<std::string>{"a", "b"}));
  EXPECT_TRUE(b.down(r).empty());
  // a has listened long enough but b reports hand-offs pending for it: a does not serve.
  a.heard("b", true, "a:12");
  EXPECT_FALSE(a.caught_up());
  EXPECT_EQ(a.server_of(r), "b");
  a.heard("b", true, "a:0,c:4");
  EXPECT_TRUE(a.caught_up());
  EXPECT_EQ(a.server_of(r), "a");
  // b hears that a is caught up: a serves r in both views.
  b.heard("a", true, "");
  EXPECT_EQ(b.server_of(r), "a");
  EXPECT_FALSE(b.serves(r));
  // a's status stops: after liveliness_s b takes over again.
  f.now += 2.0;
  b.heard("c", true, "");
  EXPECT_EQ(b.server_of(r), "a");
  f.now += 1.5;
  EXPECT_EQ(b.server_of(r), "b");
  // Statuses of unknown shards or of itself change nothing.
  b.heard("zz", true, "b:3");
  b.heard("b", false, "b:3");
  EXPECT_TRUE(b.caught_up());
}

TEST(ShardPeers, HandOffListsReadWhatTheyWriteAndSkipMalformedEntries) {
  EXPECT_EQ(format_handoffs({{"a", 12}, {"b", 0}, {"c", 3}}), "a:12,c:3");
  EXPECT_EQ(parse_handoffs("a:12,c:3"), (std::map<std::string, uint64_t>{{"a", 12}, {"c", 3}}));
  EXPECT_EQ(parse_handoffs(""), (std::map<std::string, uint64_t>{}));
  EXPECT_EQ(parse_handoffs("a:,:3,b:x,c:-1,d:4,e:99999999999999999999999"),
            (std::map<std::string, uint64_t>{{"d", 4}}));
  std::string many;
  for (int i = 0; i < 1000; ++i) many += "s" + std::to_string(i) + ":1,";
  EXPECT_EQ(parse_handoffs(many).size(), ShardMap::kMaxShards);
}

}  // namespace
}  // namespace dnmap::server
