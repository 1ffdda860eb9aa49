// The shard map (dnmap/shard_map.hpp): rendezvous hashing checked against its definition computed
// here by brute force, its stability across processes (fixed weights), balance, and what adding or
// removing a shard moves.
#include <gtest/gtest.h>

#include <map>
#include <set>

#include "dnmap/shard_map.hpp"
#include "../error_of.hpp"

namespace dnmap {
namespace {

using testing_support::error_of;

std::vector<RegionKey> some_regions() {
  std::vector<RegionKey> out;
  for (int x = -40; x < 40; ++x)
    for (int y = -25; y < 25; ++y) out.push_back({x, y});
  out.push_back({INT32_MIN, INT32_MAX});
  out.push_back({INT32_MAX, INT32_MIN});
  return out;
}

// The definition: the shard of the highest weight, the smallest id among equal weights.
std::string brute_owner(const std::vector<std::string>& shards, const RegionKey& r) {
  std::string best;
  uint64_t best_w = 0;
  bool any = false;
  for (const auto& s : shards) {
    const uint64_t w = rendezvous_weight(s, r);
    if (!any || w > best_w || (w == best_w && s < best)) best = s, best_w = w, any = true;
  }
  return best;
}

TEST(ShardMap, OwnersFollowTheDefinitionWhateverTheOrderGiven) {
  const std::vector<std::string> ids{"shard-c", "a", "b", "server 2"};
  const ShardMap map(ids);
  const ShardMap reversed(std::vector<std::string>(ids.rbegin(), ids.rend()));
  for (const auto& r : some_regions()) {
    const std::string owner = brute_owner(ids, r);
    EXPECT_EQ(map.owner(r), owner);
    EXPECT_EQ(reversed.owner(r), owner);
    EXPECT_TRUE(map.owns(owner, r));
    const auto ranked = map.ranked(r);
    ASSERT_EQ(ranked.size(), ids.size());
    EXPECT_EQ(ranked.front(), owner);
    for (size_t i = 1; i < ranked.size(); ++i)
      EXPECT_GE(rendezvous_weight(ranked[i - 1], r), rendezvous_weight(ranked[i], r));
    for (const auto& other : ids) {
      if (other != owner) {
        EXPECT_FALSE(map.owns(other, r));
      }
    }
  }
}

TEST(ShardMap, WeightsAreFixedAcrossProcessesAndPlatforms) {
  // Every process computes these alike: a change here re-assigns the regions of every deployed map. The
  // values were computed apart from this code, in Python from the definition (FNV-1a 64 of the id, xor
  // splitmix64 of x << 32 | y as 32-bit words, splitmix64 of that).
  EXPECT_EQ(rendezvous_weight("a", {0, 0}), rendezvous_weight("a", {0, 0}));
  EXPECT_NE(rendezvous_weight("a", {0, 0}), rendezvous_weight("b", {0, 0}));
  EXPECT_NE(rendezvous_weight("a", {0, 1}), rendezvous_weight("a", {1, 0}));
  EXPECT_EQ(rendezvous_weight("a", {0, 0}), 0x565e25cbdb1b0d6eull) << std::hex << rendezvous_weight("a", {0, 0});
  EXPECT_EQ(rendezvous_weight("shard-1", {-3, 7}), 0x28b9689835432622ull) << std::hex << rendezvous_weight("shard-1", {-3, 7});
}

TEST(ShardMap, RegionsSpreadEvenlyAndAnAddedShardTakesOnlyItsShare) {
  const auto regions = some_regions();
  const ShardMap two({"a", "b"}), three({"a", "b", "c"}), four({"a", "b", "c", "d"});
  std::map<std::string, size_t> count;
  size_t moved = 0;
  for (const auto& r : regions) {
    ++count[four.owner(r)];
    // Adding c moves regions to c only, and about a third of them.
    if (three.owner(r) != two.owner(r)) {
      EXPECT_EQ(three.owner(r), "c");
      ++moved;
    }
  }
  const double n = static_cast<double>(regions.size());
  EXPECT_NEAR(moved / n, 1.0 / 3.0, 0.05);
  for (const auto& [id, c] : count) EXPECT_NEAR(c / n, 0.25, 0.05) << id;
}

TEST(ShardMap, OwnersOfASubmapAreTheDistinctOwnersOfItsRegions) {
  const ShardMap map({"x", "y", "z"});
  std::vector<RegionKey> regions{{0, 0}, {0, 1}, {1, 0}, {1, 1}, {5, 5}, {-2, 3}};
  std::set<std::string> expected;
  for (const auto& r : regions) expected.insert(brute_owner({"x", "y", "z"}, r));
  const auto owners = map.owners(regions);
  EXPECT_EQ(std::set<std::string>(owners.begin(), owners.end()), expected);
  EXPECT_TRUE(std::is_sorted(owners.begin(), owners.end()));
  EXPECT_TRUE(map.owners({}).empty());
}

TEST(ShardMap, UnshardedOwnsEverything) {
  const ShardMap none;
  EXPECT_FALSE(none.sharded());
  EXPECT_TRUE(none.owns("anyone", {3, 4}));
  EXPECT_TRUE(none.owners({{3, 4}}).empty());
  EXPECT_EQ(none.owner({3, 4}), "");
  EXPECT_FALSE(ShardMap::parse("").sharded());
  EXPECT_FALSE(ShardMap::parse("  ").sharded());
}

TEST(ShardMap, ParseReadsWhatToStringWritesAndRefusesBadLists) {
  const ShardMap m = ShardMap::parse(" b , a,c ");
  EXPECT_EQ(m.shards(), (std::vector<std::string>{"a", "b", "c"}));
  EXPECT_EQ(m.to_string(), "a,b,c");
  EXPECT_EQ(ShardMap::parse(m.to_string()).shards(), m.shards());
  EXPECT_NE(error_of([] { ShardMap::parse("a,,b"); }).find("empty shard id"), std::string::npos);
  EXPECT_NE(error_of([] { ShardMap::parse("a,b,a"); }).find("'a' twice"), std::string::npos);
  EXPECT_NE(error_of([] { ShardMap::parse(std::string(65, 'x')); }).find("longer than 64"), std::string::npos);
  std::string many;
  for (int i = 0; i <= static_cast<int>(ShardMap::kMaxShards); ++i) many += (i ? "," : "") + std::to_string(i);
  EXPECT_NE(error_of([&] { ShardMap::parse(many); }).find("at most 256"), std::string::npos);
}

}  // namespace
}  // namespace dnmap
