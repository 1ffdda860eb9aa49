// Foundation smoke test: both DDS vendors link, start in the loopback profiles loaded explicitly,
// and exchange one sample each way with the content checked.
#include <gtest/gtest.h>
#include <unistd.h>

#include "../../test_domain.hpp"
#include "smoke_endpoint.hpp"

namespace dnmap::smoke {
namespace {

using namespace std::chrono_literals;

// This process's own domains (../../test_domain.hpp): concurrent test runs do not cross-talk.
int test_domain(int salt = 0) {
  return dnmap::dds_test::reserve_domain(salt);
}

Hello make_hello(int32_t id, const std::string& text, size_t bytes) {
  Hello h{id, text, std::vector<uint8_t>(bytes)};
  for (size_t i = 0; i < bytes; ++i) h.payload[i] = static_cast<uint8_t>((i * 131 + id) & 0xff);
  return h;
}

void exchange(Endpoint& a, Endpoint& b) {
  ASSERT_TRUE(a.wait_matched(10s));
  ASSERT_TRUE(b.wait_matched(10s));
  const Hello ab = make_hello(7, "a to b", 1000);
  const Hello ba = make_hello(8, "b to a", 2000);
  a.write(ab);
  b.write(ba);
  const auto got_b = b.take(10s);
  ASSERT_TRUE(got_b.has_value());
  EXPECT_EQ(got_b->id, ab.id);
  EXPECT_EQ(got_b->text, ab.text);
  EXPECT_EQ(got_b->payload, ab.payload);
  const auto got_a = a.take(10s);
  ASSERT_TRUE(got_a.has_value());
  EXPECT_EQ(got_a->id, ba.id);
  EXPECT_EQ(got_a->text, ba.text);
  EXPECT_EQ(got_a->payload, ba.payload);
}

#if defined(DNMAP_WITH_FASTDDS) && defined(DNMAP_WITH_CYCLONEDDS)
TEST(DdsSmoke, FastAndCycloneExchangeOneSampleEachWay) {
  auto fast = make_fastdds_endpoint(test_domain(), DNMAP_DDS_PROFILE_DIR, "smoke_f2c", "smoke_c2f");
  auto cyclone = make_cyclone_endpoint(test_domain(), DNMAP_DDS_PROFILE_DIR, "smoke_c2f", "smoke_f2c");
  exchange(*fast, *cyclone);
}
#endif

#if defined(DNMAP_WITH_FASTDDS)
TEST(DdsSmoke, FastToFast) {
  auto a = make_fastdds_endpoint(test_domain(), DNMAP_DDS_PROFILE_DIR, "smoke_ff_a", "smoke_ff_b");
  auto b = make_fastdds_endpoint(test_domain(), DNMAP_DDS_PROFILE_DIR, "smoke_ff_b", "smoke_ff_a");
  exchange(*a, *b);
}
#endif

#if defined(DNMAP_WITH_CYCLONEDDS)
TEST(DdsSmoke, CycloneToCyclone) {
  auto a = make_cyclone_endpoint(test_domain(1), DNMAP_DDS_PROFILE_DIR, "smoke_cc_a", "smoke_cc_b");
  auto b = make_cyclone_endpoint(test_domain(1), DNMAP_DDS_PROFILE_DIR, "smoke_cc_b", "smoke_cc_a");
  exchange(*a, *b);
}
#endif

}  // namespace
}  // namespace dnmap::smoke
