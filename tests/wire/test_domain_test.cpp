// The DDS domains the tests and the demo take (../test_domain.hpp): one process's at a time.
#include "../test_domain.hpp"

#include <gtest/gtest.h>

#include <cstdlib>
#include <string>

namespace dnmap::dds_test {
namespace {

std::string lock_of(int domain) {
  return "/tmp/dnmap-dds-domains/" + std::to_string(domain) + ".lock";
}

TEST(TestDomain, AHeldDomainIsNoOtherProcesssWhileItsHolderLives) {
  const int a = reserve_domain(900), b = reserve_domain(901);
  EXPECT_NE(a, b);
  EXPECT_EQ(reserve_domain(900), a);  // the same salt, the same domain
  for (const int d : {a, b}) {
    EXPECT_GE(d, kFirst);
    EXPECT_LE(d, kLast);
    // Another process (flock(1), the tool deploy/demo.sh takes its domain with) cannot take it now...
    EXPECT_NE(std::system(("flock -n " + lock_of(d) + " true").c_str()), 0) << d;
  }
  // ...while it can take one that no process holds (other test processes may hold a few).
  bool took = false;
  for (int d = kFirst; d <= kLast && !took; ++d)
    if (d != a && d != b) took = std::system(("flock -n " + lock_of(d) + " true").c_str()) == 0;
  EXPECT_TRUE(took);
}

}  // namespace
}  // namespace dnmap::dds_test
