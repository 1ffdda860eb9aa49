// DDS set-up by convention: the precedence of the programs' options, the vendors' variables and
// ROS_DOMAIN_ID (dnmap/transport/dds_config.hpp), on the shipped profile folder and files of the test's own.
#include "dnmap/transport/dds_config.hpp"

#include <gtest/gtest.h>

#include <algorithm>

#include "dnmap/transport/dds_cli.hpp"
#include <unistd.h>

#include <filesystem>
#include <fstream>

namespace dnmap::transport {
namespace {

namespace fs = std::filesystem;
const std::string kDir = DNMAP_DDS_PROFILE_DIR;

DdsOptions fast(std::string profile = "", std::optional<int> domain = std::nullopt) {
  DdsOptions o;
  o.vendor = Vendor::fastdds;
  o.profile = std::move(profile);
  o.domain = domain;
  o.profile_dir = "";
  return o;
}

class DdsConfig : public testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("dnmap_dds_config_" + std::to_string(getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string write(const std::string& name, const std::string& text) {
    const fs::path p = dir_ / name;
    std::ofstream(p) << text;
    return p.string();
  }
  DdsOptions with_dir(DdsOptions o) {
    o.profile_dir = "";
    return o;
  }
  fs::path dir_;
};

ResolvedDds resolve(DdsOptions o, const DdsEnvironment& env) {
  // Named profiles from the source tree's deploy/dds, as the build tree finds them.
  if (o.profile_dir.empty() && !o.profile.empty()) o.profile_dir = kDir;
  return resolve_dds(o, env);
}

TEST_F(DdsConfig, NothingSetIsTheShippedLoopbackProfileOnDomainZero) {
  const auto r = resolve_dds(fast(), {});
  EXPECT_EQ(fs::path(r.config.profile_file).filename(), "fastdds-loopback.xml");
  EXPECT_EQ(r.config.fastdds_profile, "lo_only");
  EXPECT_EQ(r.config.domain_id, 0);
  EXPECT_EQ(r.profile_source, "default");
  EXPECT_EQ(r.domain_source, "default");
  DdsOptions c = fast();
  c.vendor = Vendor::cyclonedds;
  const auto rc = resolve_dds(c, {});
  EXPECT_EQ(fs::path(rc.config.profile_file).filename(), "cyclonedds-loopback.xml");
  EXPECT_TRUE(rc.config.cyclone_config.empty());
}

TEST_F(DdsConfig, VendorVariableBeatsTheDefaultAndTheOptionBeatsTheVariable) {
  const std::string ros = write("ros2.xml", "<profiles><participant profile_name=\"ros\" is_default_profile=\"true\"/></profiles>");
  DdsEnvironment env;
  env.fastdds_profiles_file = ros;
  env.cyclonedds_uri = "file:///somewhere/cyclone.xml,<CycloneDDS/>";
  auto r = resolve(fast(), env);
  EXPECT_EQ(r.config.profile_file, ros);
  EXPECT_EQ(r.config.fastdds_profile, "");  // Fast DDS loaded it itself: its default profile
  EXPECT_EQ(r.profile_source, "FASTRTPS_DEFAULT_PROFILES_FILE");

  DdsOptions c = fast();
  c.vendor = Vendor::cyclonedds;
  r = resolve(c, env);
  EXPECT_EQ(r.config.cyclone_config, "file:///somewhere/cyclone.xml,<CycloneDDS/>");  // as Cyclone reads it
  EXPECT_EQ(r.profile_source, "CYCLONEDDS_URI");

  r = resolve(fast("lan"), env);
  EXPECT_EQ(r.config.profile_file, kDir + "/fastdds-lan.xml");
  EXPECT_EQ(r.config.fastdds_profile, "lan");
  EXPECT_EQ(r.profile_source, "--dds-profile lan");
  c.profile = "loopback";
  r = resolve(c, env);
  EXPECT_EQ(r.config.profile_file, kDir + "/cyclonedds-loopback.xml");
  EXPECT_TRUE(r.config.cyclone_config.empty());

  // The legacy folder option names the loopback profile in it, also over the variable.
  DdsOptions legacy = fast();
  legacy.profile_dir = kDir;
  r = resolve_dds(legacy, env);
  EXPECT_EQ(r.config.profile_file, kDir + "/fastdds-loopback.xml");
}

TEST_F(DdsConfig, FilesAndUnknownNames) {
  const std::string f = write("two.xml",
                              "<profiles>\n<participant profile_name=\"first\">\n</participant>\n"
                              "<participant is_default_profile=\"true\" profile_name=\"second\"></participant></profiles>");
  const auto r = resolve(fast(f), {});
  EXPECT_EQ(r.config.profile_file, fs::absolute(f).string());
  EXPECT_EQ(r.config.fastdds_profile, "second");
  EXPECT_EQ(fastdds_participant_profile(write("one.xml", "<participant profile_name=\"only\"/>")), "only");
  EXPECT_THROW(fastdds_participant_profile(write("none.xml", "<profiles/>")), Error);

  try {
    resolve(fast("wan"), {});
    FAIL() << "an unknown name was accepted";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("--dds-profile"), std::string::npos) << m;
    EXPECT_NE(m.find("lan, loopback"), std::string::npos) << m;  // the names on offer
  }
  EXPECT_THROW(resolve(fast((dir_ / "missing.xml").string()), {}), Error);
  DdsEnvironment env;
  env.fastdds_profiles_file = (dir_ / "missing.xml").string();
  EXPECT_THROW(resolve(fast(), env), Error);
  EXPECT_EQ(profile_names(Vendor::cyclonedds, kDir), (std::vector<std::string>{"lan", "loopback"}));
}

TEST_F(DdsConfig, DomainOptionBeatsRosDomainIdWhichBeatsZero) {
  DdsEnvironment env;
  env.ros_domain_id = "42";
  auto r = resolve(fast(), env);
  EXPECT_EQ(r.config.domain_id, 42);
  EXPECT_EQ(r.domain_source, "ROS_DOMAIN_ID");
  r = resolve(fast("", 7), env);
  EXPECT_EQ(r.config.domain_id, 7);
  EXPECT_EQ(r.domain_source, "option");
  r = resolve(fast("", 0), env);  // an explicit 0 is still the option's
  EXPECT_EQ(r.config.domain_id, 0);
  for (const char* bad : {"abc", "300", "-1", "4x", " 5"}) {
    env.ros_domain_id = bad;
    try {
      resolve(fast(), env);
      ADD_FAILURE() << "ROS_DOMAIN_ID=" << bad << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("ROS_DOMAIN_ID"), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(resolve(fast("", 233), {}), Error);
}

TEST_F(DdsConfig, CommandLineSpelling) {
  // The options as the programs spell them (dds_cli.hpp), parsed by CLI11: each stands for its key.
  auto parse = [](std::vector<std::string> args) {
    CLI::App app;
    cli::KeyValues keys;
    add_dds_options(app, keys);
    std::reverse(args.begin(), args.end());  // CLI11 takes a vector in reverse order
    app.parse(args);
    DdsOptions o;
    for (const auto& [key, value] : keys) dds_config_table().set(o, key, value);
    return o;
  };
  const DdsOptions o = parse({"--vendor", "cyclonedds", "--domain", "9", "--dds-profile", "lan"});
  EXPECT_EQ(o.vendor, Vendor::cyclonedds);
  EXPECT_EQ(o.domain, 9);
  EXPECT_EQ(o.profile, "lan");
  EXPECT_FALSE(parse({"--vendor", "fastdds"}).domain.has_value());
  EXPECT_THROW(parse({"--domain", "x"}), CLI::ParseError);
  EXPECT_THROW(parse({"--domain", "233"}), CLI::ParseError);
  EXPECT_THROW(parse({"--vendor", "opensplice"}), CLI::ParseError);
  // The last one typed wins, as with --set.
  EXPECT_EQ(parse({"--domain", "3", "--domain", "4"}).domain, 4);
}

// The keys the options stand for, as a file or --set gives them.
TEST_F(DdsConfig, KeysOfTheDdsSetUp) {
  DdsOptions o;
  dds_config_table().apply_yaml(o, "dds:\n  vendor: cyclonedds\n  domain: 12\n  profile: lan\n"
                                   "security:\n  dir: /pki\n  identity: robot_3\n", "c.yaml");
  EXPECT_EQ(o.vendor, Vendor::cyclonedds);
  EXPECT_EQ(o.domain, 12);
  EXPECT_EQ(o.profile, "lan");
  EXPECT_EQ(o.security_dir, "/pki");
  EXPECT_EQ(o.identity, "robot_3");
  dds_config_table().set(o, "dds.domain", "-1");
  EXPECT_FALSE(o.domain.has_value());  // -1: ROS_DOMAIN_ID, else 0
  EXPECT_EQ(dds_config_table().get(o, "dds.domain"), "-1");
  EXPECT_THROW(dds_config_table().set(o, "dds.domain", "233"), Error);
  EXPECT_THROW(dds_config_table().set(o, "dds.vendor", "opensplice"), Error);
  DdsOptions back;
  dds_config_table().apply_yaml(back, dds_config_table().to_yaml(o), "printed.yaml");
  EXPECT_EQ(dds_config_table().to_yaml(back), dds_config_table().to_yaml(o));
}

}  // namespace
}  // namespace dnmap::transport
