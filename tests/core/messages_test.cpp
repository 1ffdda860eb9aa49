// The wire's seconds + nanoseconds stamp against dnmap::Submap's double seconds.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "dnmap/transport/messages.hpp"

namespace dnmap::msg {
namespace {

TEST(WireTime, ConvertsSecondsBothWays) {
  const Time t = to_time(1700000000.25);
  EXPECT_EQ(t.sec, 1700000000);
  EXPECT_EQ(t.nanosec, 250'000'000u);
  EXPECT_EQ(to_seconds(t), 1700000000.25);
  EXPECT_EQ(to_time(0.0).sec, 0);
  EXPECT_EQ(to_time(0.0).nanosec, 0u);
  // Rounding up to a whole second carries instead of producing nanosec == 1e9.
  const Time carry = to_time(12.9999999999);
  EXPECT_EQ(carry.sec, 13);
  EXPECT_EQ(carry.nanosec, 0u);
  const Time small = to_time(3.000000001);
  EXPECT_EQ(small.sec, 3);
  EXPECT_EQ(small.nanosec, 1u);
}

TEST(WireTime, RefusesStampsTheWireCannotCarry) {
  EXPECT_THROW(to_time(-1.0), Error);
  EXPECT_THROW(to_time(std::numeric_limits<double>::quiet_NaN()), Error);
  EXPECT_THROW(to_time(std::numeric_limits<double>::infinity()), Error);
  EXPECT_THROW(to_time(3.0e9), Error);
}

}  // namespace
}  // namespace dnmap::msg
