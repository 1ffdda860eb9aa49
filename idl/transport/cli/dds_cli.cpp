#include "dnmap/transport/dds_cli.hpp"

namespace dnmap::transport {

void add_dds_options(CLI::App& app, cli::KeyValues& keys, bool security) {
  const char* group = "DDS";
  cli::add_key_option(app, "--vendor", keys, "dds.vendor", "DDS implementation (default fastdds)")
      ->type_name("fastdds|cyclonedds")
      ->check(CLI::IsMember({"fastdds", "cyclonedds"}))
      ->group(group);
  cli::add_key_option(app, "--domain", keys, "dds.domain", "DDS domain (default: ROS_DOMAIN_ID, else 0)")
      ->type_name("N")
      ->check(CLI::Range(0, 232))
      ->group(group);
  cli::add_key_option(
      app, "--dds-profile", keys, "dds.profile",
      "loopback, lan, or a vendor XML file (default: FASTRTPS_DEFAULT_PROFILES_FILE or CYCLONEDDS_URI when set, "
      "else loopback; docs/deploy.md)")
      ->type_name("NAME|FILE")
      ->group(group);
  cli::add_key_option(app, "--profile-dir", keys, "dds.profile_dir",
                      "folder of the named profiles (default: the installed share/dnmap/dds)")
      ->type_name("DIR")
      ->check(CLI::ExistingDirectory)
      ->group(group);
  if (!security) return;
  cli::add_key_option(app, "--security", keys, "security.dir",
                      "DDS-Security with the PKI folder of deploy/security/dnmap-pki.sh")
      ->type_name("DIR")
      ->check(CLI::ExistingDirectory)
      ->group(group);
  cli::add_key_option(app, "--identity", keys, "security.identity",
                      "the identity in it (a robot's default: its --robot-id)")
      ->type_name("NAME")
      ->group(group);
}

}  // namespace dnmap::transport
