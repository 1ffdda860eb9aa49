// The vendor-independent parts of DDS-Security in the transport: the PKI folder's files (named when one is
// missing) and the robot a writer's partitions make it (the identity the server binds to the data).
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "../error_of.hpp"
#include "dnmap/transport/submap_link.hpp"

namespace dnmap::transport {
namespace {

namespace fs = std::filesystem;

using testing_support::error_of;

TEST(SecurityFiles, LayoutOfThePkiFolderAndMissingFilesNamed) {
  const fs::path dir = fs::temp_directory_path() / ("dnmap_secfiles_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "robot_0");
  for (const char* f :
       {"identity_ca.pem", "permissions_ca.pem", "governance.p7s", "robot_0/cert.pem", "robot_0/key.pem"})
    std::ofstream(dir / f) << "x";
  EXPECT_NE(error_of([&] { security_files(dir.string(), "robot_0"); })
                .find("identity's signed permissions " + (dir / "robot_0/permissions.p7s").string() +
                      " is missing or unreadable (is robot_0 enrolled?"),
            std::string::npos);
  std::ofstream(dir / "robot_0/permissions.p7s") << "x";
  SecurityFiles f = security_files(dir.string(), "robot_0");
  EXPECT_EQ(f.identity_ca, (dir / "identity_ca.pem").string());
  EXPECT_EQ(f.permissions_ca, (dir / "permissions_ca.pem").string());
  EXPECT_EQ(f.governance, (dir / "governance.p7s").string());
  EXPECT_EQ(f.identity_certificate, (dir / "robot_0/cert.pem").string());
  EXPECT_EQ(f.private_key, (dir / "robot_0/key.pem").string());
  EXPECT_EQ(f.permissions, (dir / "robot_0/permissions.p7s").string());
  EXPECT_TRUE(f.crl.empty());  // none in the folder
  EXPECT_TRUE(f.access_control);
  std::ofstream(dir / "crl.pem") << "x";
  EXPECT_EQ(security_files(dir.string(), "robot_0").crl, (dir / "crl.pem").string());
  fs::remove(dir / "governance.p7s");
  EXPECT_NE(error_of([&] { security_files(dir.string(), "robot_0"); }).find("signed governance"),
            std::string::npos);
  EXPECT_NE(error_of([&] { security_files(dir.string(), "../robot_0"); }).find("is not a folder name"),
            std::string::npos);
  EXPECT_NE(error_of([&] { security_files((dir / "nope").string(), "robot_0"); }).find("does not exist"),
            std::string::npos);
  fs::remove_all(dir);
}

TEST(SecurityFiles, RobotOfOrigin) {
  const auto origin = [](std::vector<std::string> partitions, bool known = true) {
    return SampleOrigin{std::move(partitions), known};
  };
  EXPECT_EQ(robot_of_origin(origin({"robot/robot_7"})), std::optional<std::string>("robot_7"));
  EXPECT_EQ(robot_of_origin(origin({"robot/robot_7"}, false)), std::nullopt);  // discovery data not at hand
  EXPECT_EQ(robot_of_origin(origin({})), std::nullopt);                        // the default partition
  EXPECT_EQ(robot_of_origin(origin({"robot/a", "robot/b"})), std::nullopt);    // two robots: neither
  EXPECT_EQ(robot_of_origin(origin({"robot/*"})), std::nullopt);               // a pattern is no robot
  EXPECT_EQ(robot_of_origin(origin({"robot/"})), std::nullopt);
  EXPECT_EQ(robot_of_origin(origin({"robots/robot_7"})), std::nullopt);
  EXPECT_EQ(robot_of_origin(origin({"robot/a/b"})), std::nullopt);
  EXPECT_TRUE(is_partition_name("robot_0.a-b"));
  for (const char* bad : {"", "a/b", "a*", "a?", "[a]", "a\\b"}) EXPECT_FALSE(is_partition_name(bad)) << bad;
}

}  // namespace
}  // namespace dnmap::transport
